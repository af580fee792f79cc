"""The simulator on any hand: names read from the hand, plans retargeted onto imported hands,
the vendor's own MJCF, and the grasp table on an imported vendor-style package."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli import sim  # noqa: F401  (chooses the headless GL backend before mujoco loads)
from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.bench import BenchConfig, run_trial, script_for, trial_setup
from dexemg_cli.sim.hand import sim_hand
from dexemg_cli.sim.intent import human_posture, operator_hand, retarget_posture
from dexemg_cli.sim.scene import SceneConfig, build_scene
from dexemg_cli.sim.script import hand_kinematics
from tests.mesh_support import mesh_hand, mesh_urdf  # noqa: F401

runner = CliRunner()
SIM_SOURCES = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli" / "sim"
UNIFORM_CONFIG = str(Path(__file__).resolve().parents[1] / "benchmarks" / "sim" / "configs"
                     / "wave22-manus-25.uniform_squeeze.toml")


def test_no_sim_module_names_a_wave22_geometry() -> None:
    # geometry, body and site names of the built-in hand (right_palm_box0, …_fingertip, …)
    pattern = re.compile(r"right_|left_|palm_box|_fingertip\b|palm_center")
    for path in SIM_SOURCES.glob("*.py"):
        if path.name == "hand.py":  # the one place that describes the built-in hand
            continue
        hits = [line for line in path.read_text().splitlines() if pattern.search(line)]
        assert not hits, (path.name, hits)


def _palm_by_ray(kin) -> float:
    """The palm's palmar surface under its centre, found independently: a ray cast up (+y)
    from well below the palm through the compiled hand (the first geometry it meets)."""
    cx, _, cz = kin.palm_centre_m
    geom = np.array([-1], np.int32)
    kin.data.qpos[:] = 0.0
    mujoco.mj_kinematics(kin.model, kin.data)
    dist = mujoco.mj_ray(kin.model, kin.data, np.array([cx, -0.3, cz]), np.array([0, 1.0, 0]),
                         None, 1, -1, geom)
    assert kin.model.body(kin.model.geom_bodyid[geom[0]]).name == kin.hand.palm_body
    return -0.3 + dist


def test_wave22_is_described_from_its_own_model() -> None:
    hand = sim_hand("wave22", "right")
    kin = hand_kinematics(hand)
    assert kin.palm_surface_y_m == pytest.approx(_palm_by_ray(kin), abs=1e-9)
    for finger, frame in hand.fingertips:
        assert mujoco.mj_name2id(kin.model, mujoco.mjtObj.mjOBJ_SITE, frame) >= 0, finger
    assert hand.native_plans


def test_a_folder_that_is_not_a_hand_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(DexemgError, match="dexemg hand import"):
        sim_hand(tmp_path)
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--hand", str(tmp_path)])
    assert r.exit_code == 2 and "dexemg hand import" in r.output
    assert "Traceback" not in r.output
    r = runner.invoke(app, ["sim", "render", "-o", str(tmp_path / "x.png"), "--hand",
                            str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and "imported hand folder" in r.output


def test_imported_hand_is_read_from_its_description(mesh_hand: Path) -> None:  # noqa: F811
    hand = sim_hand(mesh_hand, "right")
    assert not hand.native_plans and hand.mjcf == (mesh_hand / "hand.xml").resolve()
    assert hand.palm_body == "right_palm"  # the anatomy's root link of the tessellated wave22
    assert {f for f, _ in hand.fingertips} == {"thumb", "index", "middle", "ring", "pinky"}
    assert hand.retarget_config.endswith("retarget-manus-25.toml")
    kin = hand_kinematics(hand)
    # the convex proxy of the palm mesh (with its thenar pad) is the palm the physics sees
    assert kin.palm_surface_y_m == pytest.approx(_palm_by_ray(kin), abs=1e-6)
    wave = hand_kinematics(sim_hand("wave22", "right"))
    assert kin.palm_surface_y_m < wave.palm_surface_y_m


def test_plans_on_an_imported_hand_are_the_retargeted_intent(mesh_hand: Path) -> None:  # noqa: F811
    config = BenchConfig(trials=1, conditions=("trained",), hand=str(mesh_hand))
    setup = trial_setup(config, "trained", "cylinder", 0)
    scene = build_scene(SceneConfig(hand=str(mesh_hand)))
    script = script_for(setup, scene)
    wave = sim_hand("wave22", "right")
    names, plan_open, plan_closed = script.plan(scene.joint_names)
    assert names == wave.joint_names  # the operator's plan stays in the planning hand's joints
    assert script.closed_rad.shape == (len(scene.joint_names),)
    # the human intent of that plan, retargeted by the real retargeter: under its meshes the
    # imported hand has wave22's kinematics, so wave22's retargeter gives the same posture at
    # the same settings (an imported hand's config squeezes every wrapping finger alike)
    human = operator_hand("right")
    open_h = human_posture(plan_open, names, human)
    closed_h = human_posture(plan_closed, names, human, seed_rad=open_h)
    for got, intent in ((script.open_rad, open_h), (script.closed_rad, closed_h)):
        expected = retarget_posture(intent, scene.joint_names, human,
                                    config=UNIFORM_CONFIG)
        assert np.max(np.abs(got - expected)) < 0.02
    # ... and it is not the plan itself (the glove-level gap the glove row measures)
    index = {n: i for i, n in enumerate(names)}
    assert np.max(np.abs(script.closed_rad - plan_closed[[index[n] for n in scene.joint_names]])
                  ) > 0.1


def test_grasp_table_runs_on_an_imported_vendor_package(mesh_hand: Path,  # noqa: F811
                                                        tmp_path: Path) -> None:
    out = tmp_path / "bench"
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--conditions", "trained",
                            "--categories", "cylinder", "--hand", str(mesh_hand), "-o", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads((out / "bench.json").read_text())
    assert set(report["table"]) == {"oracle", "glove"}
    assert report["loop"]["controls"] == ["glove"]
    oracle = next(t for t in report["trials"] if t["controller"] == "oracle")
    assert oracle["grasped"]  # the retargeted plan lifts the can on the imported hand
    glove = report["loop"]["trials"][0]
    assert glove["commands"]["commands"] > 100 and glove["commands"]["nonfinite"] == 0
    assert glove["commands"]["max_limit_excess_rad"] <= 1e-9
    cell = report["table"]["glove"]["trained"]["overall"]
    assert 0.0 <= cell["sr_ci95"][0] <= cell["success_rate"] <= cell["sr_ci95"][1] <= 1.0
    assert any(c["a"] == "glove" and c["b"] == "oracle" for c in report["comparisons"])
    assert "Wilson" in (out / "bench.md").read_text()


def write_vendor_mjcf(urdf: Path, out: Path, shift_m: float = 0.0) -> Path:
    """A vendor-style MJCF of the mesh package, as a vendor ships it beside the URDF: dense
    meshes, calibrated-looking joint dynamics (armature, friction loss, damping, force ranges),
    soft contacts, and no actuators. `shift_m` moves the index finger (a mismatched file)."""
    meshes = urdf.parent.parent / "meshes"
    text = urdf.read_text().replace("package://wave22_description/meshes/", "")
    text = re.sub(r"(<robot\b[^>]*>)", rf'\1<mujoco><compiler meshdir="{meshes}" '
                  'fusestatic="false" discardvisual="true" angle="radian"/></mujoco>', text,
                  count=1)
    spec = mujoco.MjSpec.from_string(text)
    for j in spec.joints:
        j.armature = 0.002
        j.frictionloss = 0.01
        j.damping = [0.05, 0.0, 0.0]
        j.actfrcrange = [-1.5, 1.5]
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for g in spec.geoms:
        g.solref = [0.005, 1.0]
    for m in spec.meshes:
        m.file = Path(m.file).name
    if shift_m:
        body = spec.body("right_index_proximal")
        body.pos = np.asarray(body.pos) + [shift_m, 0.0, 0.0]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(spec.to_xml().replace(f'meshdir="{meshes}', 'meshdir="../meshes'))
    return out


def _with_mjcf(hand_dir: Path, mjcf: Path, name: str) -> Path:
    """A copy of the imported folder (beside it, so its relative paths hold) whose [hand] mjcf
    names `mjcf`."""
    folder = hand_dir.parent / name
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(hand_dir, folder)
    toml = (folder / "hand.toml").read_text()
    rel = os.path.relpath(mjcf, folder)
    (folder / "hand.toml").write_text(toml.replace('mjcf = "hand.xml"', f'mjcf = "{rel}"'))
    return folder


def test_the_vendor_mjcf_is_used_with_the_project_servos(mesh_urdf: Path,  # noqa: F811
                                                         mesh_hand: Path) -> None:  # noqa: F811
    mjcf = write_vendor_mjcf(mesh_urdf, mesh_urdf.parent.parent / "mjcf" / "vendor.xml")
    folder = _with_mjcf(mesh_hand, mjcf, "vendor_mjcf_hand")
    hand = sim_hand(folder, "right")
    assert hand.mjcf == mjcf.resolve() and hand.reference_mjcf is not None
    scene = build_scene(SceneConfig(hand=str(folder)))
    model = scene.model
    assert model.nu == len(hand.joint_names)
    for name in hand.joint_names:
        j = model.joint("hand/" + name)
        a = model.actuator("hand/" + name)
        assert model.dof_armature[j.dofadr[0]] == pytest.approx(0.002)  # the vendor's dynamics
        assert model.dof_frictionloss[j.dofadr[0]] == pytest.approx(0.01)
        assert model.actuator_gainprm[a.id][0] == pytest.approx(1.5 / 0.15)  # the project's servo
        assert model.actuator_forcerange[a.id][1] == pytest.approx(1.5)
    meshes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
              and model.body(model.geom_bodyid[g]).name.startswith("hand/")]
    assert meshes and all(model.geom_solref[g][0] == pytest.approx(0.005) for g in meshes)
    setup = trial_setup(BenchConfig(trials=1, hand=str(folder)), "trained", "cylinder", 0)
    assert run_trial(setup, hand=str(folder)).grasped


def test_a_vendor_mjcf_of_another_hand_is_refused(mesh_urdf: Path,  # noqa: F811
                                                  mesh_hand: Path) -> None:  # noqa: F811
    mjcf = write_vendor_mjcf(mesh_urdf, mesh_urdf.parent.parent / "mjcf" / "moved.xml",
                             shift_m=0.004)
    folder = _with_mjcf(mesh_hand, mjcf, "moved_mjcf_hand")
    with pytest.raises(DexemgError, match=r"does not match the URDF: joint right_index_\w+ sits "
                                          r"4\.0 mm"):
        build_scene(SceneConfig(hand=str(folder)))


def test_what_runs_on_wave22_only_says_so(mesh_hand: Path, tmp_path: Path) -> None:  # noqa: F811
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--task", "packaging", "--hand",
                            str(mesh_hand)])
    assert r.exit_code == 2 and "wave22 only" in r.output
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--model", str(tmp_path / "m.pt"),
                            "--hand", str(mesh_hand)])
    assert r.exit_code == 2 and "add --loop" in r.output


SAMPLE_MODEL = Path(__file__).resolve().parents[1] / "sample_data" / "emg2pose-synthetic.pt"


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_the_emg_loop_runs_on_an_imported_hand(mesh_hand: Path) -> None:  # noqa: F811
    """The EMG loop on the imported hand: the teleop loop loads that hand (limits, proxies)
    and drives its scene; the operator's intent is the one it has on wave22."""
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.loop_trial import run_loop_trial

    config = BenchConfig(trials=1, hand=str(mesh_hand))
    setup = trial_setup(config, "trained", "cylinder", 0)
    r = run_loop_trial(setup, LoopBench(model=SAMPLE_MODEL, hand=str(mesh_hand)), until_s=2.0)
    assert r.teleop.ticks > 100 and r.teleop.frames > 0
    assert r.commands.nonfinite == 0 and r.commands.max_limit_excess_rad <= 1e-9
