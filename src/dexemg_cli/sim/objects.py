"""The benchmark's object sets: seven categories, a trained and an unseen set each.

The published evaluation uses everyday objects of five geometric categories; the unseen set
differs from the trained one in size, mass and aspect ratio. Two force categories join them:
`fragile` (light objects counted as crushed when the contact force on them stays above their
`crush_force_n`) and `heavy` (more mass than the default retargeted grip holds); they test grip
force, which the five geometric categories do not, and are run by naming them
(`--categories fragile,heavy`) so the five-category table stays comparable with the published
one. Here every object is a small frozen
record that knows how to write itself as MJCF, so the scene, the trial script (which reads
the grasp height and the horizontal radius) and the docs all draw from one table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError

PUBLISHED_CATEGORIES = ("tiny", "cylinder", "sphere", "irregular", "deformable")
FORCE_CATEGORIES = ("fragile", "heavy")
# Appended, so the trial seeds of the published five (their index here) do not change.
CATEGORIES = PUBLISHED_CATEGORIES + FORCE_CATEGORIES
# The grasp the operator uses, and the recorded grasp trials the EMG error replay draws from,
# for a force category: its objects have the shape of that geometric category.
GRASP_CATEGORY = {"fragile": "sphere", "heavy": "sphere"}
OBJECT_SETS = ("trained", "unseen")

# Contact parameters shared by every rigid object (documented in docs/sim.md). Objects and the
# table use condim 3 (sliding friction); the hand's pads use condim 4, so hand-object contacts
# also resist twisting (MuJoCo takes the larger condim). Torsional friction between a light
# object and the table made squeezed objects squirt out at the 2 ms step.
OBJECT_FRICTION = (1.0, 0.02, 0.0005)
OBJECT_CONDIM = 3
OBJECT_SOLREF = (0.004, 1.0)
OBJECT_SOLIMP = (0.95, 0.99, 0.001)
# Where an object that rolls (`SimObject.rolls`) rests on a surface (the table, the tray's
# floor), the contact also resists rolling: condim 6 with the objects' own rolling
# coefficient (OBJECT_FRICTION[2], a length: the resisting torque is it times the normal
# force, so a ball of radius R decelerates at about 5/7 g coefficient / R: a 22 mm bead
# pushed at 10 cm/s stops within 16 mm, a 65 mm ball within about 50 mm). Without it a
# sphere on the table rolled on at its speed for the rest of a trial. Torsional friction
# there stays negligible (see above); `scene._surface_pairs_mjcf` writes these contacts as
# explicit pairs, so hand–object and hand–table contacts are unchanged.
SURFACE_CONDIM = 6
ROLLING_SHAPES = ("sphere", "ellipsoid", "cylinder")
SURFACE_TORSION = 1e-5  # MuJoCo's smallest friction coefficient (mjMINMU)
SURFACE_ROLLING_M = OBJECT_FRICTION[2]
FLEX_COUNT = (3, 2, 2)
# Fragile objects: crushed above this grip force (N, summed normal force of the hand's
# contacts, held for `placement.CRUSH_WINDOW_S`): above every normal grip measured on the eggs
# (the plan's, the retargeted one) and below every grip over-closed by 0.3 rad beyond the
# plan (`benchmarks/sim/sim_force_objects.py`; docs/sim.md "Fragile and heavy objects").
FRAGILE_CRUSH_N = 160.0
# Heavy objects: the grip of the default retargeted spherical grasp lets a 65 mm ball of this
# mass slip out during the lift; 0.1 rad more closure holds it (docs/sim.md, measured).
HEAVY_MASS_KG = 2.3


@dataclass(frozen=True)
class SimObject:
    """One graspable object.

    `shape` picks the MJCF generator: "box" (size_m = half extents x, y, z), "sphere" (radius),
    "cylinder" (radius, half height), "compound" (an L of two boxes: long half-length, half
    width, half height), "hull" (a seeded random convex polytope: radius, half height),
    "flex" (a soft box from a flexcomp grid: half extents x, y, z), "ellipsoid" (radii x, y,
    z). `crush_force_n`: a fragile object is crushed when the summed normal force of its
    contacts stays above it for `sim.placement.CRUSH_WINDOW_S`; None: it cannot be crushed.
    """

    name: str
    category: str
    object_set: str
    shape: str
    size_m: tuple[float, ...]
    mass_kg: float
    rgba: tuple[float, float, float, float]
    description: str
    seed: int = 0
    edge_timeconst_s: float = 0.0
    crush_force_n: float | None = None

    @property
    def grasp_category(self) -> str:
        """The geometric category whose grasp (and recorded EMG trials) this object uses."""
        return GRASP_CATEGORY.get(self.category, self.category)

    @property
    def half_height_m(self) -> float:
        """Half the object's height: where its centre sits above the table when it rests."""
        if self.shape == "sphere":
            return self.size_m[0]
        if self.shape in ("cylinder", "hull"):
            return self.size_m[1]
        return self.size_m[2]  # box, compound, flex, ellipsoid

    @property
    def radius_m(self) -> float:
        """Horizontal half-extent along the grasp axis (how wide the hand must open)."""
        if self.shape in ("sphere", "cylinder", "hull"):
            return self.size_m[0]
        return max(self.size_m[0], self.size_m[1])

    @property
    def com_offset_m(self) -> tuple[float, float]:
        """Where along its own x the operator grasps: the bar of a bracket under its centre of
        mass (so it does not swing out), on the bar's centre line; 0 for other shapes."""
        if self.shape != "compound":
            return (0.0, 0.0)
        long_m, half_w_m, _ = self.size_m
        return (0.35 * (long_m - half_w_m), 0.0)

    @property
    def rolls(self) -> bool:
        """Whether it has a curved face to roll on (a sphere, an egg, a can on its side).
        Flat-faced objects (boxes, brackets, the rock's facets) get no rolling resistance:
        on a face or an edge MuJoCo's rolling term only resists tipping, which a rigid edge
        does not do (a die pinched against the table was held back from turning into the
        pinch)."""
        return self.shape in ROLLING_SHAPES

    def geom_names(self, body_name: str) -> tuple[str, ...]:
        """The names `mjcf` gives this object's rigid geoms in body `body_name` (none for a
        soft block: its contacts are its flex's)."""
        if self.shape == "flex":
            return ()
        count = 2 if self.shape == "compound" else 1
        return tuple(_geom_name(body_name, k) for k in range(count))

    def mjcf(self, body_name: str, pos_m: np.ndarray, yaw_rad: float) -> tuple[str, str]:
        """(asset XML, worldbody XML) for this object resting at `pos_m` turned by `yaw_rad`."""
        pos = " ".join(f"{v:.5f}" for v in pos_m)
        euler = f"0 0 {yaw_rad:.5f}"
        rgba = " ".join(f"{v:.3f}" for v in self.rgba)
        contact = (
            f'friction="{mjcf_numbers(OBJECT_FRICTION)}" condim="{OBJECT_CONDIM}" '
            f'solref="{mjcf_numbers(OBJECT_SOLREF)}" solimp="{mjcf_numbers(OBJECT_SOLIMP)}" '
            f'rgba="{rgba}"'
        )
        if self.shape == "flex":
            return "", self._flex_mjcf(body_name, pos, euler, rgba)
        asset = ""
        name0, name1 = _geom_name(body_name, 0), _geom_name(body_name, 1)
        if self.shape == "box":
            geoms = (f'<geom name="{name0}" type="box" size="{mjcf_numbers(self.size_m)}" '
                     f'mass="{self.mass_kg}" {contact}/>')
        elif self.shape == "sphere":
            geoms = (f'<geom name="{name0}" type="sphere" size="{self.size_m[0]}" '
                     f'mass="{self.mass_kg}" {contact}/>')
        elif self.shape == "ellipsoid":
            geoms = (f'<geom name="{name0}" type="ellipsoid" size="{mjcf_numbers(self.size_m)}" '
                     f'mass="{self.mass_kg}" {contact}/>')
        elif self.shape == "cylinder":
            geoms = (f'<geom name="{name0}" type="cylinder" size="{mjcf_numbers(self.size_m)}" '
                     f'mass="{self.mass_kg}" {contact}/>')
        elif self.shape == "compound":
            long_m, half_w_m, half_h_m = self.size_m
            leg_m = 0.6 * long_m
            # An L: a long bar plus a shorter leg at one end, centred so the COM is near the
            # bar's middle (the operator grasps the bar).
            geoms = (
                f'<geom name="{name0}" type="box" '
                f'size="{long_m:.4f} {half_w_m:.4f} {half_h_m:.4f}" '
                f'mass="{0.65 * self.mass_kg:.4f}" {contact}/>'
                f'<geom name="{name1}" type="box" size="{half_w_m:.4f} {leg_m:.4f} {half_h_m:.4f}" '
                f'pos="{long_m - half_w_m:.4f} {leg_m + half_w_m:.4f} 0" '
                f'mass="{0.35 * self.mass_kg:.4f}" {contact}/>'
            )
        elif self.shape == "hull":
            mesh_name = f"{body_name}_hull"
            vertices = hull_vertices(self.size_m[0], self.size_m[1], self.seed)
            vert = " ".join(f"{v:.5f}" for v in vertices.ravel())
            asset = f'<mesh name="{mesh_name}" vertex="{vert}"/>'
            geoms = (f'<geom name="{name0}" type="mesh" mesh="{mesh_name}" '
                     f'mass="{self.mass_kg}" {contact}/>')
        else:
            raise DexemgError(f"object {self.name}: unknown shape {self.shape!r}")
        body = (
            f'<body name="{body_name}" pos="{pos}" euler="{euler}">'
            f'<freejoint name="{body_name}_free"/>{geoms}</body>'
        )
        return asset, body

    def _flex_mjcf(self, body_name: str, pos: str, euler: str, rgba: str) -> str:
        """A soft block: a flexcomp grid of `FLEX_COUNT` nodes with soft edge constraints.

        Softness comes from soft edge-length equality constraints (time constant
        `edge_timeconst_s`: larger is squishier) because flex elasticity is not integrated
        under the implicitfast integrator the rest of the scene needs. The grid is coarse
        (3 x 2 x 2 nodes: it bends along its length and squashes across) because every node
        adds three dofs to the contact solve; finer grids cost the ≥ 10x real-time target.
        """
        count = " ".join(str(c) for c in FLEX_COUNT)
        spacing = " ".join(
            f"{2 * h / (c - 1):.4f}" for h, c in zip(self.size_m, FLEX_COUNT, strict=True)
        )
        return (
            f'<body name="{body_name}" pos="{pos}" euler="{euler}">'
            f'<flexcomp name="{body_name}" type="grid" count="{count}" spacing="{spacing}" '
            f'dim="3" radius="0.003" mass="{self.mass_kg}" rgba="{rgba}">'
            f'<edge equality="true" solref="{self.edge_timeconst_s:.4f} 1"/>'
            f'<contact condim="{OBJECT_CONDIM}" friction="{mjcf_numbers(OBJECT_FRICTION)}" '
            f'solref="{mjcf_numbers(OBJECT_SOLREF)}" solimp="{mjcf_numbers(OBJECT_SOLIMP)}" '
            f'selfcollide="none"/>'
            f"</flexcomp></body>"
        )


def hull_vertices(radius_m: float, half_height_m: float, seed: int) -> np.ndarray:
    """Points of a seeded irregular polytope (MuJoCo takes their convex hull), shape (24, 3).

    Why generated: the package ships no mesh files; a seeded point cloud gives a repeatable
    "rock" whose faces are not aligned with the grasp axes.
    """
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0.0, 2.0 * np.pi, 12))
    radii = radius_m * rng.uniform(0.7, 1.0, 12)
    rings = []
    for z_frac, scale in ((-1.0, 0.85), (1.0, 0.75)):
        jitter = rng.uniform(-0.15, 0.15, 12) * half_height_m
        ring = np.stack(
            [
                scale * radii * np.cos(angles),
                scale * radii * np.sin(angles),
                np.clip(z_frac * half_height_m + jitter, -half_height_m, half_height_m),
            ],
            axis=1,
        )
        rings.append(ring)
    vertices = np.concatenate(rings)
    vertices[:12, 2] = -half_height_m  # a flat base so the object rests stably on the table
    return vertices


def _geom_name(body_name: str, k: int) -> str:
    return f"{body_name}_geom{k}"


def mjcf_numbers(values: tuple[float, ...]) -> str:
    """Numbers as an MJCF attribute value (space-separated, shortest form)."""
    return " ".join(f"{v:g}" for v in values)


OBJECTS: tuple[SimObject, ...] = (
    # tiny: beads and small cubes, pinched between thumb and index.
    SimObject("cube_20mm", "tiny", "trained", "box", (0.010, 0.010, 0.010), 0.012,
              (0.85, 0.25, 0.2, 1), "small wooden cube, 20 mm"),
    SimObject("bead_22mm", "tiny", "unseen", "sphere", (0.011,), 0.008,
              (0.9, 0.6, 0.1, 1), "plastic bead, 22 mm"),
    SimObject("die_16mm", "tiny", "unseen", "box", (0.008, 0.008, 0.008), 0.006,
              (0.95, 0.95, 0.95, 1), "die, 16 mm"),
    # cylinder: cans and bottles, power wrap from the side.
    SimObject("can_66mm", "cylinder", "trained", "cylinder", (0.033, 0.060), 0.18,
              (0.8, 0.1, 0.1, 1), "soda can, 66 x 120 mm"),
    SimObject("bottle_56mm", "cylinder", "unseen", "cylinder", (0.028, 0.085), 0.22,
              (0.2, 0.5, 0.9, 1), "slim bottle, 56 x 170 mm"),
    SimObject("jar_76mm", "cylinder", "unseen", "cylinder", (0.038, 0.045), 0.25,
              (0.5, 0.35, 0.2, 1), "squat jar, 76 x 90 mm"),
    # sphere: balls, spherical grasp from above.
    SimObject("ball_65mm", "sphere", "trained", "sphere", (0.0325,), 0.06,
              (0.8, 0.9, 0.2, 1), "tennis ball, 65 mm"),
    SimObject("orange_80mm", "sphere", "unseen", "sphere", (0.040,), 0.15,
              (1.0, 0.55, 0.0, 1), "orange, 80 mm"),
    SimObject("ball_50mm", "sphere", "unseen", "sphere", (0.025,), 0.045,
              (0.3, 0.8, 0.4, 1), "rubber ball, 50 mm"),
    # irregular: compound and convex-hull shapes, tripod / lateral grasps.
    SimObject("bracket_L", "irregular", "trained", "compound", (0.045, 0.014, 0.020), 0.09,
              (0.5, 0.5, 0.55, 1), "L-shaped bracket, 90 x 28 x 40 mm"),
    SimObject("rock_A", "irregular", "unseen", "hull", (0.032, 0.026), 0.12,
              (0.55, 0.5, 0.45, 1), "irregular stone, ~64 mm", seed=7),
    SimObject("bracket_long", "irregular", "unseen", "compound", (0.055, 0.012, 0.016), 0.07,
              (0.4, 0.4, 0.6, 1), "long bracket, 110 x 24 x 32 mm"),
    # deformable: soft boxes (flexcomp grids), squeezed.
    SimObject("sponge", "deformable", "trained", "flex", (0.028, 0.020, 0.016), 0.03,
              (0.95, 0.85, 0.3, 1), "kitchen sponge, 56 x 40 x 32 mm", edge_timeconst_s=0.02),
    SimObject("foam_block", "deformable", "unseen", "flex", (0.024, 0.024, 0.020), 0.025,
              (0.3, 0.8, 0.9, 1), "soft foam block, 48 x 48 x 40 mm", edge_timeconst_s=0.04),
    SimObject("soft_pouch", "deformable", "unseen", "flex", (0.032, 0.018, 0.012), 0.04,
              (0.9, 0.4, 0.7, 1), "filled pouch, 64 x 36 x 24 mm", edge_timeconst_s=0.01),
    # fragile: light, crushed when the grip's summed normal force stays above `crush_force_n`
    # (`FRAGILE_CRUSH_N`: between the normal grips and an over-closure far beyond contact).
    # Eggs lie on their side and are a little flatter than round across (a free egg standing
    # on end, or one with a round cross-section, topples or rolls away before the grasp).
    SimObject("egg", "fragile", "trained", "ellipsoid", (0.028, 0.025, 0.023), 0.06,
              (0.96, 0.92, 0.82, 1), "hen's egg, 56 x 50 x 46 mm",
              crush_force_n=FRAGILE_CRUSH_N),
    SimObject("egg_large", "fragile", "unseen", "ellipsoid", (0.030, 0.028, 0.026), 0.07,
              (0.85, 0.7, 0.55, 1), "large brown egg, 60 x 56 x 52 mm",
              crush_force_n=FRAGILE_CRUSH_N),
    SimObject("egg_small", "fragile", "unseen", "ellipsoid", (0.026, 0.0225, 0.021), 0.045,
              (0.95, 0.95, 0.9, 1), "small white egg, 52 x 45 x 42 mm",
              crush_force_n=FRAGILE_CRUSH_N),
    # heavy: the trained can's shape at several times its mass; more than the default grip.
    SimObject("boule_65mm", "heavy", "trained", "sphere", (0.0325,), HEAVY_MASS_KG,
              (0.6, 0.6, 0.65, 1), "weighted ball, 65 mm"),
    SimObject("boule_72mm", "heavy", "unseen", "sphere", (0.036,), HEAVY_MASS_KG,
              (0.5, 0.5, 0.55, 1), "weighted ball, 72 mm"),
    SimObject("paperweight_58mm", "heavy", "unseen", "sphere", (0.029,), HEAVY_MASS_KG,
              (0.3, 0.5, 0.7, 1), "weighted paperweight ball, 58 mm"),
)

_BY_NAME = {o.name: o for o in OBJECTS}


def get_object(name: str) -> SimObject:
    """The object called `name`; a clear error listing the choices otherwise."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise DexemgError(
            f"unknown object {name!r}; known objects: {', '.join(sorted(_BY_NAME))} "
            "(see `dexemg sim show`)"
        ) from None


def objects_for(category: str, object_set: str) -> tuple[SimObject, ...]:
    """The objects of one category in the trained or unseen set, in table order."""
    check_category(category)
    if object_set not in OBJECT_SETS:
        raise DexemgError(f"unknown object set {object_set!r}; use one of {', '.join(OBJECT_SETS)}")
    return tuple(o for o in OBJECTS if o.category == category and o.object_set == object_set)


def check_category(category: str) -> None:
    """Raise a clear error for a category name that is not one of the seven."""
    if category not in CATEGORIES:
        raise DexemgError(
            f"unknown object category {category!r}; use one of {', '.join(CATEGORIES)}"
        )
