"""Vendor packages import as shipped: their own <mujoco> block, package:// paths through
package.xml, millimetre meshes with the scale stated (and refused when it is implausible),
implausible inertials refused, mimic joints kept as couplings that retargeting and the teleop
safety layer respect, and the package's own MJCF checked against the URDF."""

from __future__ import annotations

import re
import struct
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.coupling import Coupler, Coupling, coupler
from dexemg_cli.hands.imported import import_hand, read_hand_file
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.retarget.config import load_config
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import load_config as load_teleop_config
from dexemg_cli.teleop.projector import SafetyProjector
from dexemg_cli.teleop.safety import SafetyLayer
from tests.mesh_support import MeshJudge
from tests.test_retarget_cli import _glove_session
from tests.vendor_hand_support import MIMIC, VendorPackage, write_vendor_package

runner = CliRunner()
COUPLING_TOL_RAD = 1e-6


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def vendor(tmp_path_factory: pytest.TempPathFactory) -> VendorPackage:
    return write_vendor_package(tmp_path_factory.mktemp("vendor"), sections=24)


@pytest.fixture(scope="module")
def mimic_hand(tmp_path_factory: pytest.TempPathFactory) -> tuple[VendorPackage, Path]:
    pkg = write_vendor_package(tmp_path_factory.mktemp("vendor_mimic"), mimic=True,
                               sections=24)
    out = tmp_path_factory.mktemp("hands") / "mimic"
    import_hand(pkg.urdf, out, samples=200)
    return pkg, out


def _one_line_exit_2(r) -> None:
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1, r.output


def test_vendor_package_imports_as_shipped(vendor: VendorPackage, tmp_path: Path) -> None:
    root = ET.parse(vendor.urdf).getroot()
    assert root.find("mujoco") is not None  # the vendor's own block stays in their file
    assert vendor.package_dir.name != "vendorwave_description"  # found through package.xml
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(vendor.urdf), "-o", str(out),
                            "--samples", "200"])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "0.001 as written in the URDF, 17 meshes" in text
    assert re.search(r"meshes span 2\d\d mm, joints 2\d\d mm", text)
    assert "22 / right" in text and "2 Default" in text  # the designed overlaps, nothing more
    spec = mujoco.MjModel.from_xml_path(str(out / "hand.xml"))  # one <mujoco>, compiles
    assert spec.nu == 22
    hand = read_hand_file(out)
    assert hand.mesh_scale == 1.0 and hand.couplings == ()
    robot = load_robot(out)
    assert len(robot.proxied) == 17
    assert not MeshJudge(robot)(robot.neutral())


def test_retarget_on_the_vendor_package(vendor: VendorPackage, tmp_path: Path) -> None:
    out = tmp_path / "hand"
    import_hand(vendor.urdf, out, samples=200)
    src = _glove_session(tmp_path / "s.mcap", n=60)
    r = runner.invoke(app, ["retarget", str(src), "-o", str(tmp_path / "o.mcap"), "--robot",
                            str(out)])
    assert r.exit_code == 0, r.output
    jt = Session(tmp_path / "o.mcap").joint_targets()
    assert np.nanmedian(jt.residual_m) < 0.01


def test_meshes_1000x_too_large_are_refused_with_the_fix(tmp_path: Path) -> None:
    pkg = write_vendor_package(tmp_path / "v", unscaled=True, sections=16)
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(pkg.urdf), "-o", str(out)])
    _one_line_exit_2(r)
    assert "--mesh-scale 0.001" in r.output and "millimetres" in r.output
    assert not out.exists() and not list(tmp_path.glob(".*partial"))
    r = runner.invoke(app, ["hand", "import", str(pkg.urdf), "-o", str(out), "--samples", "100",
                            "--mesh-scale", "0.001"])
    assert r.exit_code == 0, r.output
    assert "--mesh-scale 0.001" in " ".join(r.output.split())
    assert "2 Default" in r.output  # the same pairs leave checking as with scaled meshes
    assert read_hand_file(out).mesh_scale == 0.001
    robot = load_robot(out)  # every later load applies the same factor
    assert not MeshJudge(robot)(robot.neutral())
    spans = [np.ptp(p.vertices_m, axis=0).max() if p.kind == "convex"
             else np.linalg.norm(p.b_m - p.a_m) + 2 * p.radius_m
             for p in __import__("dexemg_cli.hands.proxies", fromlist=["x"])
             .load_proxies(out / "proxies.json").values()]
    assert max(spans) < 0.15


def _edit_urdf(pkg: VendorPackage, edit) -> Path:
    root = ET.parse(pkg.urdf).getroot()
    edit(root)
    path = pkg.urdf.with_name("edited_right.urdf")
    path.write_text(ET.tostring(root, encoding="unicode"))
    return path


def _link(root: ET.Element, name: str) -> ET.Element:
    return next(link for link in root.iter("link") if link.get("name") == name)


def _set_mass(value: str):
    def edit(root):
        _link(root, "right_index_distal").find("inertial/mass").set("value", value)
    return edit


def _not_pd(root):
    _link(root, "right_index_distal").find("inertial/inertia").set("ixx", "-1e-6")


def _mimic(parent: str, offset: str = "0"):
    def edit(root):
        j = next(e for e in root.iter("joint") if e.get("name") == "right_index_DIP")
        ET.SubElement(j, "mimic", joint=parent, multiplier="1", offset=offset)
    return edit


def _bad_origin(root):
    j = next(e for e in root.iter("joint") if e.get("name") == "right_index_DIP")
    j.find("origin").set("xyz", "a b c")


def _distal_mesh(file: str, content: bytes | None = None):
    def edit(root):
        m = _link(root, "right_index_distal").find("collision/geometry/mesh")
        m.set("filename", f"package://vendorwave_description/meshes/{file}")
    edit.stl = (file, content)
    return edit


_NAN_STL = b"\0" * 80 + struct.pack("<I", 4) + struct.pack("<12fH", *[float("nan")] * 12, 0) * 4


def _sphere_mesh(root):
    """One link's mesh replaced by a dense sphere (every vertex on the hull)."""
    m = _link(root, "right_index_distal").find("collision/geometry/mesh")
    m.set("filename", "package://vendorwave_description/meshes/ball.STL")


@pytest.mark.parametrize(("edit", "args", "message"), [
    (_set_mass("0"), [], "moves a body with no mass"),
    (_set_mass("-0.01"), [], "mass -0.01 kg"),
    (_set_mass("nan"), [], "must be finite"),
    (_not_pd, [], "not positive definite"),
    (_mimic("nope"), [], "not a movable joint"),
    (_mimic("right_index_PIP", "2"), [], "cannot stay inside both joints' limits"),
    (_bad_origin, [], "Unable to parse"),
    (_distal_mesh("missing.STL"), [], "not found: package vendorwave_description is"),
    (_distal_mesh("empty.STL", b""), [], "Could not load resource"),
    (_distal_mesh("nan.STL", _NAN_STL), [], "non-finite"),
    (None, ["--wrist-rpy", "nan", "0", "0"], "--wrist-rpy needs three finite"),
    (None, ["--samples", "-1"], "--samples must be"),
    (None, ["--mesh-scale", "0"], "--mesh-scale must be a positive"),
    (None, ["--mesh-scale", "inf"], "--mesh-scale must be a positive"),
])
def test_bad_vendor_inputs_are_one_line_exit_2_and_leave_nothing(
        vendor: VendorPackage, tmp_path: Path, edit, args, message) -> None:
    file, content = getattr(edit, "stl", (None, None))
    if content is not None:
        (vendor.package_dir / "meshes" / file).write_bytes(content)
    urdf = _edit_urdf(vendor, edit) if edit else vendor.urdf
    before = urdf.read_bytes()
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(urdf), "-o", str(out), "--samples", "50",
                            *args] if "--samples" not in args else
                      ["hand", "import", str(urdf), "-o", str(out), *args])
    _one_line_exit_2(r)
    assert message in r.output
    assert not out.exists() and not list(tmp_path.glob(".*"))
    assert urdf.read_bytes() == before


def test_a_sphere_like_mesh_imports(vendor: VendorPackage, tmp_path: Path) -> None:
    from tests.vendor_hand_support import dense_sphere_stl

    dense_sphere_stl(vendor.package_dir / "meshes" / "ball.STL", 6000, 10.0)  # mm, r = 10 mm
    urdf = _edit_urdf(vendor, _sphere_mesh)
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(urdf), "-o", str(out), "--samples", "50"])
    assert r.exit_code == 0, r.output
    ball = next(p for n, p in __import__("dexemg_cli.hands.proxies", fromlist=["x"])
                .load_proxies(out / "proxies.json").items() if "index_distal" in n)
    assert ball.gap_m < 0.002


def test_mimic_joints_are_kept_as_couplings(mimic_hand) -> None:
    pkg, out = mimic_hand
    hand = tomllib.loads((out / "hand.toml").read_text())["hand"]
    kept = {c["joint"]: (c["parent"], c["multiplier"], c["offset"]) for c in hand["couplings"]}
    assert kept == pkg.mimic and len(kept) == len(MIMIC)
    robot = load_robot(out)
    assert robot.n_joints == 22  # every joint stays in the q vectors (sessions, models)
    assert coupler(robot).violation_rad(robot.neutral()).max() == 0.0
    m = mujoco.MjModel.from_xml_path(str(out / "hand.xml"))
    assert m.neq == len(MIMIC)  # the simulator holds them by joint equalities
    assert m.eq_type.tolist() == [int(mujoco.mjtEq.mjEQ_JOINT)] * len(MIMIC)


def test_retargeting_keeps_every_coupling(mimic_hand, tmp_path: Path) -> None:
    _, out = mimic_hand
    src = _glove_session(tmp_path / "s.mcap", n=60)
    r = runner.invoke(app, ["retarget", str(src), "-o", str(tmp_path / "o.mcap"), "--robot",
                            str(out)])
    assert r.exit_code == 0, r.output
    jt = Session(tmp_path / "o.mcap").joint_targets()
    robot = load_robot(out)
    c = coupler(robot)
    assert c.violation_rad(jt.positions_rad).max() < COUPLING_TOL_RAD
    assert np.nanmedian(jt.residual_m) < 0.012
    # targets that pull DIP and PIP apart (random free poses) and through each other
    rt = Retargeter(load_config(out / "retarget-manus-25.toml"), use_cache=False)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(40):
        q = rng.uniform(robot.lower_rad, robot.upper_rad)  # uncoupled on purpose
        res = rt.solve_targets(robot.frame_positions(q, rt.frames), 1 / 90)
        worst = max(worst, float(c.violation_rad(res.q_rad).max()))
        assert np.all(res.q_rad >= robot.lower_rad - 1e-12)
        assert np.all(res.q_rad <= robot.upper_rad + 1e-12)
    assert worst < COUPLING_TOL_RAD
    rt.reset(np.full(robot.n_joints, 0.3))  # an uncoupled start is coupled first
    res = rt.solve_targets(robot.frame_positions(robot.neutral(), rt.frames), 1 / 90)
    assert c.violation_rad(res.q_rad).max() < COUPLING_TOL_RAD


def test_teleop_safety_never_breaks_a_coupling(mimic_hand) -> None:
    _, out = mimic_hand
    robot = load_robot(out)
    cfg = load_teleop_config(None)
    layer = SafetyLayer(robot.joint_names, robot.lower_rad, robot.upper_rad, robot.neutral(),
                        cfg.safety, cfg.watchdog, SafetyProjector(robot), robot.couplings)
    c = coupler(robot)
    rng = np.random.default_rng(0)
    t_ns = 0
    worst = 0.0
    for k in range(300):
        t_ns += 10_000_000
        layer.watchdog.feed(t_ns)
        target = rng.uniform(robot.lower_rad, robot.upper_rad) if k % 20 < 10 else None
        layer.step(target, t_ns, 0.01)
        worst = max(worst, float(c.violation_rad(layer.command_rad).max()))
    assert worst < COUPLING_TOL_RAD


def test_coupling_chains_cycles_and_impossible_limits() -> None:
    names = ("a", "b", "c")
    lo, hi = np.zeros(3), np.ones(3)
    chain = Coupler([Coupling("b", "a", 0.5, 0.1), Coupling("c", "b", 2.0, -0.2)], names, lo, hi)
    q = chain.project(np.array([0.8, 0.0, 0.0]))
    np.testing.assert_allclose(q, [0.8, 0.5, 0.8])
    assert chain.n_free == 1
    with pytest.raises(DexemgError, match="cycle"):
        Coupler([Coupling("a", "b", 1, 0), Coupling("b", "a", 1, 0)], names, lo, hi)
    with pytest.raises(DexemgError, match="cannot stay inside"):
        Coupler([Coupling("b", "a", 1.0, 2.0)], names, lo, hi)
    with pytest.raises(DexemgError, match="not a movable joint"):
        Coupler([Coupling("b", "z", 1.0, 0.0)], names, lo, hi)


def test_the_package_mjcf_is_recorded_after_a_kinematics_check(mimic_hand,
                                                               tmp_path: Path) -> None:
    pkg, out = mimic_hand
    table = read_hand_file(out).vendor_mjcf
    assert table is not None and table.kinematics_match
    assert (out / table.path).resolve() == pkg.mjcf.resolve()
    assert table.joints_compared == 22 and table.poses_compared >= 5
    assert table.max_frame_error_m < 1e-4 and table.max_axis_error_rad < 1e-3
    m = mujoco.MjModel.from_xml_path(str(pkg.mjcf))  # the calibrated dynamics it points to
    assert m.dof_armature.min() > 0 and m.dof_frictionloss.min() > 0
    # a vendor MJCF whose index abduction axis is flipped does not match: not used, warned
    bad = write_vendor_package(tmp_path / "v", sections=16)
    text = bad.mjcf.read_text()
    root = ET.fromstring(text)
    j = next(e for e in root.iter("joint") if e.get("name") == "right_index_MCP_AA")
    j.set("axis", " ".join(str(-float(x)) for x in (j.get("axis") or "0 0 1").split()))
    bad.mjcf.write_text(ET.tostring(root, encoding="unicode"))
    r = runner.invoke(app, ["hand", "import", str(bad.urdf), "-o", str(tmp_path / "h"),
                            "--samples", "50"])
    assert r.exit_code == 0, r.output
    assert "does not match the URDF" in " ".join(r.output.split())
    assert read_hand_file(tmp_path / "h").vendor_mjcf.kinematics_match is False


def test_teleop_in_the_simulator_keeps_the_couplings(mimic_hand, tmp_path: Path) -> None:
    """import → teleop --sim --hand: a model whose predictions ignore the couplings (trained
    with free DIPs) still only ever commands coupled poses, in the simulator with the hand's
    joint equalities."""
    from tests.teleop_support import write_checkpoint, write_session

    _, out = mimic_hand
    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "run.mcap"
    r = runner.invoke(app, ["teleop", "--sim", "--hand", str(out), "--model", str(ckpt),
                            "--emg", f"replay:{session}", "--duration", "0.6s", "--no-panel",
                            "--log", str(log)])
    assert r.exit_code == 0, r.output
    cmd = Session(log).joint_positions("/teleop/command")
    robot = load_robot(out)
    q = np.asarray(cmd.positions_rad)[:, [cmd.names.index(n) for n in robot.joint_names]]
    assert len(q) > 10 and np.isfinite(q).all()
    assert coupler(robot).violation_rad(q).max() < COUPLING_TOL_RAD


def test_a_failure_while_writing_leaves_nothing(vendor: VendorPackage, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from dexemg_cli.hands import proxies as px

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(px, "save_proxies", full)
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(vendor.urdf), "-o", str(out),
                            "--samples", "50"])
    _one_line_exit_2(r)
    assert "No space left on device" in r.output
    assert not out.exists() and not list(tmp_path.glob(".*"))
