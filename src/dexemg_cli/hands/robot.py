"""Load a robot hand (built-in name or any URDF) as a pinocchio model addressed by names.

Why a wrapper: pinocchio orders joints by tree traversal, the controller (and every session
file) orders them by name list; frames named after links can clash with joint names. This class
owns both mappings so nothing else in the package touches pinocchio indices.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from dexemg_cli.errors import DexemgError

log = logging.getLogger(__name__)

BUILTIN_HANDS = ("wave22",)
HAND_FILE = "hand.toml"

# A cylinder with a same-radius sphere at each end is a capsule written in plain URDF. Exporters
# round to 6 decimals or fewer, so the match is relative to the shape's size (with a floor).
_FUSE_RELATIVE = 1e-3
_FUSE_FLOOR_M = 1e-6


@dataclass
class Robot:
    """A hand model: pinocchio kinematics + coal collision geometry, joints in `joint_names` order.

    `q` vectors everywhere outside this class are in `joint_names` order (controller order for
    built-in hands, URDF order for others); `to_pin`/`from_pin` convert.
    """

    name: str
    side: str
    urdf_path: Path
    model: pin.Model
    collision_model: pin.GeometryModel
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    pin_index: np.ndarray  # (n,) pinocchio q index of each joint in `joint_names` order
    frames: dict[str, int]
    package_dirs: tuple[str, ...] = ()
    # link-name pairs whose contact is allowed (an imported hand's SRDF), sorted within a pair
    allowed_pairs: frozenset[tuple[str, str]] = frozenset()
    fused: tuple[str, ...] = ()  # cylinder+sphere triples read back as capsules
    proxied: tuple[str, ...] = ()  # mesh objects replaced by convex/capsule proxies
    geometry_digest: str = ""  # what the collision shapes came from, beyond the URDF bytes
    hand_dir: Path | None = None  # an imported hand's folder (`dexemg hand import`)
    mesh_scale: float = 1.0  # factor on every URDF mesh scale (an imported hand's correction)
    # mimic joints kept as couplings (`hands.coupling.Coupling`); q vectors satisfy them
    couplings: tuple = ()

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of a named frame; a clear error listing valid names otherwise."""
        try:
            return self.frames[name]
        except KeyError:
            raise DexemgError(
                f"robot {self.name!r} has no frame {name!r}; valid frames: "
                + ", ".join(sorted(self.frames))
            ) from None

    def to_pin(self, q_rad: np.ndarray) -> np.ndarray:
        """Controller-order joint vector (n,) → pinocchio configuration (nq,)."""
        out = pin.neutral(self.model)
        out[self.pin_index] = q_rad
        return out

    def from_pin(self, q_pin: np.ndarray) -> np.ndarray:
        return np.asarray(q_pin)[self.pin_index].copy()

    def neutral(self) -> np.ndarray:
        """Zero pose clipped into the limits (controller order), mimic joints coupled."""
        q = np.clip(np.zeros(self.n_joints), self.lower_rad, self.upper_rad)
        if self.couplings:
            from dexemg_cli.hands.coupling import coupler

            coupler(self).project(q)
        return q

    def couple(self, q_rad: np.ndarray) -> np.ndarray:
        """A copy of `q_rad` (controller order) with every mimic joint set from its parent
        (the parent clipped so both stay in their limits); the same values without couplings."""
        q = np.array(q_rad, float)
        if self.couplings:
            from dexemg_cli.hands.coupling import coupler

            coupler(self).project(q)
        return q

    def geom_link(self, index: int) -> str:
        """Link name of collision object `index` (what allowed pairs are written in)."""
        return self.model.frames[self.collision_model.geometryObjects[index].parentFrame].name

    def frame_positions(self, q_rad: np.ndarray, names: Sequence[str]) -> np.ndarray:
        """Positions (len(names), 3) in the hand base frame at configuration `q_rad`."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.to_pin(np.asarray(q_rad, float)))
        return np.array([data.oMf[self.frame_id(n)].translation for n in names])


def _frame_table(model: pin.Model) -> dict[str, int]:
    """Frame name → id, preferring link/operational frames over joint frames of the same name."""
    rank = {pin.FrameType.OP_FRAME: 0, pin.FrameType.BODY: 1, pin.FrameType.FIXED_JOINT: 2,
            pin.FrameType.JOINT: 3}
    best: dict[str, tuple[int, int]] = {}
    for i, f in enumerate(model.frames):
        if f.name == "universe":
            continue
        r = rank.get(f.type, 4)
        if f.name not in best or r < best[f.name][0]:
            best[f.name] = (r, i)
    return {name: i for name, (_, i) in best.items()}


def _fuse_capsules(geom: pin.GeometryModel) -> tuple[pin.GeometryModel, list[str]]:
    """Replace each cylinder+two-end-spheres triple on one frame by a single exact capsule.

    Returns the new model and the names of the cylinders that were fused.
    """
    objects = list(geom.geometryObjects)
    used: set[int] = set()
    fused = pin.GeometryModel()
    names = []
    for i, obj in enumerate(objects):
        if i in used or not isinstance(obj.geometry, coal.Cylinder):
            continue
        r, h = obj.geometry.radius, obj.geometry.halfLength
        tol = max(_FUSE_FLOOR_M, _FUSE_RELATIVE * (r + h))
        ends = [obj.placement.act(np.array([0.0, 0.0, s * h])) for s in (-1.0, 1.0)]
        caps: list[tuple[int, int]] = []  # (sphere geometry, end of the cylinder it caps)
        for k, other in enumerate(objects):
            if k == i or k in used or other.parentJoint != obj.parentJoint:
                continue
            if other.parentFrame != obj.parentFrame or not isinstance(other.geometry, coal.Sphere):
                continue
            if abs(other.geometry.radius - r) > tol:
                continue
            c = other.placement.translation
            taken = [x[1] for x in caps]
            for e in range(2):
                if np.linalg.norm(c - ends[e]) < tol and e not in taken:
                    caps.append((k, e))
        if len(caps) == 2:
            used.update([i, caps[0][0], caps[1][0]])
            capsule = pin.GeometryObject(
                obj.name, obj.parentJoint, obj.parentFrame, obj.placement, coal.Capsule(r, 2 * h)
            )
            fused.addGeometryObject(capsule)
            names.append(obj.name)
    for i, obj in enumerate(objects):
        if i not in used:
            fused.addGeometryObject(obj)
    return fused, names


def package_search_dirs(urdf: Path, package_dirs: Sequence[str | os.PathLike[str]] = ()
                        ) -> list[str]:
    """Where `package://PKG/…` resolves: the given folders, then every folder above the URDF.

    A ROS package path is the folder *above* the package (`…/src` for `…/src/PKG/urdf/x.urdf`);
    searching the URDF's ancestors finds it without configuration.
    """
    dirs = [str(Path(d)) for d in package_dirs]
    for parent in Path(urdf).resolve().parents:
        if str(parent) not in dirs:
            dirs.append(str(parent))
    return dirs


def urdf_load_error(path: Path, exc: Exception, dirs: list[str], printed: str = ""
                    ) -> DexemgError:
    """One line for a URDF the parsers refuse: the first useful line of the error (or of what
    the C++ parser printed), with the mesh folders searched."""
    lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    # assimp starts with "From file: …cpp"; the reason is further down
    useful = [ln for ln in lines if not ln.startswith(("From file", "in ", "at line"))]
    first = (useful or lines or [type(exc).__name__])[0]
    said = [ln.removeprefix("Error:").strip() for ln in printed.splitlines()
            if ln.strip().startswith("Error:")]
    if said:
        first = f"{first} ({said[0]})"
    if "could not be found" in first or "package://" in first:
        return DexemgError(
            f"cannot load URDF {path}: {first} Searched (package_dirs, then the URDF's parent "
            f"folders): {', '.join(dirs)}. For package://PKG/… pass the folder that contains "
            "PKG (--package-dir / [robot].package_dirs)"
        )
    return DexemgError(f"cannot load URDF {path}: {first}")


def _builtin(name: str, side: str) -> tuple[Path, tuple[str, ...] | None]:
    if name == "wave22":
        from dexemg_cli.hands import wave22

        return wave22.urdf_path(side), wave22.joint_names(side)
    raise DexemgError(f"unknown robot {name!r}; built-in hands: {', '.join(BUILTIN_HANDS)}")


def read_urdf(path: Path, package_dirs: Sequence[str | os.PathLike[str]] = (),
              mesh_scale: float = 1.0) -> tuple[pin.Model, pin.GeometryModel]:
    """pinocchio model and raw collision geometry (meshes as BVH, nothing fused).

    The URDF is read as shipped: its own `<mujoco>` block is ignored, `package://` paths of a
    `package.xml` found upward resolve to that folder (`hands.package`), and every mesh scale
    is multiplied by `mesh_scale`.
    """
    from dexemg_cli.hands.package import resolved_urdf_text

    dirs = package_search_dirs(path, package_dirs)
    text = resolved_urdf_text(Path(path), package_dirs, mesh_scale)
    with parser_messages() as messages:
        try:
            model = pin.buildModelFromXML(text)
            geom = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION,
                                               package_dirs=dirs)
        except (ValueError, RuntimeError, OSError) as exc:
            raise urdf_load_error(path, exc, dirs, messages()) from None
        except MemoryError:
            raise DexemgError(f"cannot load URDF {path}: out of memory reading its "
                              "meshes") from None
    return model, geom


@contextlib.contextmanager
def parser_messages():
    """Catch what the C++ URDF parser prints on stderr (several lines per problem) so a failure
    is one line that quotes its first message; yields a function returning the text so far."""
    import tempfile

    try:
        saved = os.dup(2)
    except OSError:  # no usable fd 2 (embedded interpreters): leave stderr alone
        yield lambda: ""
        return
    with tempfile.TemporaryFile(mode="w+b") as buf:
        os.dup2(buf.fileno(), 2)

        def read() -> str:
            buf.seek(0)
            return buf.read().decode("utf-8", "replace")

        try:
            yield read
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            text = read().strip()
            if text:
                log.debug("URDF parser: %s", text)


def load_mesh_geometry(robot: Robot) -> pin.GeometryModel:
    """The URDF's own collision geometry (meshes as BVH, unfused) — for judging, not the loop."""
    return read_urdf(robot.urdf_path, robot.package_dirs, robot.mesh_scale)[1]


def load_robot(
    name_or_urdf: str | os.PathLike[str],
    side: str = "right",
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    joint_names: Sequence[str] | None = None,
) -> Robot:
    """A built-in hand by name (`wave22`), an imported hand's folder, or any URDF file with
    revolute/prismatic joints.

    `joint_names` fixes the joint order for a URDF (default: every movable joint, URDF tree
    order); built-in hands always use their controller order. Mesh collision geometry never
    reaches the collision checks as meshes: an imported hand brings its fitted proxies and
    allowed pairs; a bare mesh URDF gets convex proxies fitted on load.
    """
    text = str(name_or_urdf)
    if Path(text).is_dir():
        from dexemg_cli.hands.imported import load_imported

        return load_imported(Path(text), side, joint_names)
    if text in BUILTIN_HANDS:
        path, order = _builtin(text, side)
        label = text
    else:
        path = Path(text)
        order = tuple(joint_names) if joint_names else None
        label = path.stem
        if not path.is_file():
            raise DexemgError(
                f"robot {text!r} is neither a built-in hand ({', '.join(BUILTIN_HANDS)}), "
                f"an imported hand folder (with {HAND_FILE}) nor an existing URDF file"
            )
    return load_urdf_robot(path, label, side, package_dirs, order)


def load_urdf_robot(
    path: Path,
    label: str,
    side: str = "right",
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    order: Sequence[str] | None = None,
    proxies: dict | None = None,
    allowed_pairs: frozenset[tuple[str, str]] = frozenset(),
    geometry_digest: str = "",
    hand_dir: Path | None = None,
    mesh_scale: float = 1.0,
    couplings: Sequence | None = None,
    loaded: tuple[pin.Model, pin.GeometryModel] | None = None,
) -> Robot:
    """Load a URDF; `proxies` (name → `hands.proxies.Proxy`) replace its mesh objects.

    `couplings` (default: the URDF's `<mimic>` joints) are checked against the joints and
    their limits. `loaded`: this URDF's `read_urdf` result, when the caller already has it
    (the meshes of a vendor hand take seconds to read).
    """
    from dexemg_cli.hands.package import read_couplings

    model, geom = loaded if loaded is not None else read_urdf(path, package_dirs, mesh_scale)
    order, pin_index = _joint_order(model, path, order)
    lower = model.lowerPositionLimit[pin_index].astype(float)
    upper = model.upperPositionLimit[pin_index].astype(float)
    if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper)):
        raise DexemgError(f"URDF {path}: every joint needs finite <limit lower/upper>")
    geom, fused, meshes, geometry_digest = _collision_geometry(geom, path, proxies,
                                                               geometry_digest)
    couplings = tuple(read_couplings(path) if couplings is None else couplings)
    if couplings:
        from dexemg_cli.hands.coupling import check_couplings

        check_couplings(couplings, tuple(order), lower, upper, str(path))
    return Robot(
        name=label,
        side=side,
        urdf_path=path,
        model=model,
        collision_model=geom,
        joint_names=tuple(order),
        lower_rad=lower,
        upper_rad=upper,
        pin_index=pin_index,
        frames=_frame_table(model),
        package_dirs=tuple(str(d) for d in package_dirs),
        allowed_pairs=allowed_pairs,
        fused=tuple(fused),
        proxied=tuple(meshes),
        geometry_digest=geometry_digest,
        hand_dir=hand_dir,
        mesh_scale=mesh_scale,
        couplings=couplings,
    )


def _joint_order(model: pin.Model, path: Path, order: Sequence[str] | None
                 ) -> tuple[tuple[str, ...], np.ndarray]:
    """(the joint order: `order` checked to list every movable joint, else the URDF's, and
    each joint's index into pinocchio's q). Only one-coordinate joints are supported."""
    movable = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != 1 or jm.nv != 1:
            raise DexemgError(
                f"URDF {path}: joint {model.names[j]!r} has {jm.nq} coordinates; only revolute "
                "and prismatic joints are supported (continuous/floating joints are not)"
            )
        movable.append(model.names[j])
    if not movable:
        raise DexemgError(f"URDF {path} has no movable joints")
    names = tuple(order) if order else tuple(movable)
    unknown = [n for n in names if n not in movable]
    if unknown:
        raise DexemgError(
            f"URDF {path} has no joint(s) {', '.join(unknown)}; its joints: {', '.join(movable)}"
        )
    if sorted(names) != sorted(movable):
        missing = [n for n in movable if n not in names]
        raise DexemgError(f"joint order for {path} must list every joint; missing: {missing}")
    return names, np.array([model.joints[model.getJointId(n)].idx_q for n in names])


def _collision_geometry(geom: pin.GeometryModel, path: Path, proxies: dict | None,
                        geometry_digest: str
                        ) -> tuple[pin.GeometryModel, list[str], list[str], str]:
    """(the collision model with cylinder+sphere triples fused into capsules and meshes
    replaced by convex proxies, the fused names, the proxied mesh names, the geometry digest).
    Proxies are fitted here when none are given."""
    from dexemg_cli.hands import proxies as px  # scipy.spatial: only when a URDF is loaded

    geom, fused = _fuse_capsules(geom)
    if fused:
        log.info("URDF %s: fused %d cylinder+sphere triples into capsules: %s", path.name,
                 len(fused), ", ".join(fused))
    meshes = [o.name for o in geom.geometryObjects if px.is_mesh(o.geometry)]
    if meshes:
        if proxies is None:
            log.info("URDF %s: fitting convex proxies to %d collision meshes (save them with "
                     "`dexemg hand import`)", path.name, len(meshes))
            proxies = px.fit_proxies(geom, "convex")
            geometry_digest = geometry_digest or f"fitted-convex-{px.DEFAULT_MAX_VERTICES}"
        geom = px.apply_proxies(geom, proxies)
    for obj in geom.geometryObjects:
        obj.geometry.computeLocalAABB()
    return geom, fused, meshes, geometry_digest


def require_same_joints(trained_joint_names: Sequence[str], robot: Robot,
                        what: str = "the model") -> None:
    """Refuse to drive `robot` with outputs labelled for another hand (one clear line).

    A model's outputs are joint angles of the hand its labels were retargeted to; the same
    numbers on another hand mean another pose, so the joint sets must match exactly.
    """
    trained = set(trained_joint_names)
    own = set(robot.joint_names)
    if trained == own:
        return
    missing = sorted(own - trained)
    extra = sorted(trained - own)
    raise DexemgError(
        f"{what} was trained on another hand's labels ({len(trained)} joints, e.g. "
        f"{sorted(trained)[0]!r}) and cannot drive {robot.name!r} ({len(own)} joints; "
        f"{len(missing)} missing, {len(extra)} unknown); retarget this hand's sessions and "
        "train on those labels"
    )
