"""The numbers of the `wave22` hand: the Sharpa Wave joint layout with the project's own geometry.

Joint names, order, limits and efforts follow the published layout (22 revolute joints, no wrist
DoF). Link lengths are chosen to match its size: wrist to middle fingertip 203 mm at q = 0, index
to pinky MCP centres 61 mm apart. Geometry is capsules per phalanx and boxes for the palm so that
distance queries stay in microseconds. Right hand; `spec.mirror` makes the left one.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.hands.spec import (
    BodySpec,
    FrameSpec,
    GeomSpec,
    HandSpec,
    JointSpec,
    rotation_from_z,
    vec3,
)

# Limits (rad) and efforts (N·m) of the published layout.
_FE_MCP = (-0.1745, 1.5708, 1.864)
_AA_MCP = (-0.3491, 0.3491, 1.864)
_PIP = (0.0, 1.7453, 0.638)
_DIP = (0.0, 1.3963, 0.189)

_X = (1.0, 0.0, 0.0)  # flexion axis: +angle turns +z toward −y (palmar)
# Ad/abduction axis: +angle turns +z toward −x, ulnar on the right hand, for every finger and
# both thumb AA joints, as on the vendor's hand under the same joint names (a command sent by
# name must move the real finger the same way).
_AA = (0.0, -1.0, 0.0)
_I3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

# MCP centres in the wrist frame (x radial, z distal) and phalanx lengths (proximal,
# intermediate, distal), metres, plus capsule radii per phalanx.
_MCP_M = {
    "index": (0.0205, 0.0, 0.100),
    "middle": (0.0, 0.0, 0.102),  # the wrist frame's z runs along the middle metacarpal
    "ring": (-0.0205, 0.0, 0.095),
    "pinky": (-0.0405, 0.0, 0.086),
}
_LENGTHS_M = {
    "index": (0.045, 0.027, 0.021),
    "middle": (0.048, 0.030, 0.023),
    "ring": (0.045, 0.029, 0.022),
    "pinky": (0.036, 0.022, 0.019),
}
_RADII_M = {
    "index": (0.0085, 0.0080, 0.0075),
    "middle": (0.0085, 0.0080, 0.0075),
    "ring": (0.0085, 0.0080, 0.0075),
    "pinky": (0.0075, 0.0070, 0.0065),
}
_MASS_KG = (0.050, 0.030, 0.020)

# Thumb: CMC in the palm, bone direction at q = 0 and the direction flexion moves it toward.
_THUMB_CMC_M = (0.030, -0.017, 0.031)
_THUMB_DIRECTION = (0.50, -0.40, 0.77)
_THUMB_FLEX_TOWARD = (-0.80, -0.60, 0.0)
_THUMB_LENGTHS_M = (0.050, 0.034, 0.029)
_THUMB_RADII_M = (0.0100, 0.0090, 0.0085)
_THUMB_MASS_KG = (0.060, 0.040, 0.025)

_PINKY_CMC_M = (-0.0305, 0.0, 0.020)
_PALM_BOX = ((0.001, 0.0, 0.054), (0.031, 0.012, 0.040))  # centre, half extents
_PINKY_BOX = ((-0.0105, 0.0, 0.033), (0.0095, 0.011, 0.035))  # in the pinky metacarpal frame
_PALM_MASS_KG = 0.640
_PINKY_METACARPAL_MASS_KG = 0.050


def _rod_inertia(mass_kg: float, length_m: float, radius_m: float) -> tuple[float, float, float]:
    """Solid cylinder along z about its centre: a fair stand-in for a phalanx."""
    ixx = mass_kg * (3 * radius_m**2 + length_m**2) / 12.0
    return (ixx, ixx, mass_kg * radius_m**2 / 2.0)


def _box_inertia(mass_kg: float, half: tuple[float, float, float]) -> tuple[float, float, float]:
    a, b, c = (2 * h for h in half)
    m = mass_kg / 12.0
    return (m * (b * b + c * c), m * (a * a + c * c), m * (a * a + b * b))


def _phalanx(
    name: str,
    parent: str,
    position_m: tuple[float, float, float],
    joints: tuple[JointSpec, ...],
    length_m: float,
    radius_m: float,
    mass_kg: float,
    frames: tuple[FrameSpec, ...],
    tip: bool,
    rotation=_I3,
) -> BodySpec:
    # A fingertip capsule ends (hemisphere included) at the tip frame; inner bones span the joint.
    end = length_m - radius_m if tip else length_m
    return BodySpec(
        name=name,
        parent=parent,
        position_m=position_m,
        rotation=rotation,
        joints=joints,
        geoms=(GeomSpec("capsule", (0.0, 0.0, 0.0), (0.0, 0.0, end), radius_m),),
        mass_kg=mass_kg,
        com_m=(0.0, 0.0, length_m / 2),
        inertia_kg_m2=_rod_inertia(mass_kg, length_m, radius_m),
        frames=frames,
    )


def _finger(finger: str, parent: str, mcp_m: tuple[float, float, float]) -> list[BodySpec]:
    s = "right"
    lp, li, ld = _LENGTHS_M[finger]
    rp, ri, rd = _RADII_M[finger]
    mp, mi, md = _MASS_KG
    fe, aa, pip, dip = _FE_MCP, _AA_MCP, _PIP, _DIP
    return [
        _phalanx(
            f"{s}_{finger}_proximal",
            parent,
            mcp_m,
            (
                JointSpec(f"{s}_{finger}_MCP_AA", _AA, aa[0], aa[1], aa[2]),
                JointSpec(f"{s}_{finger}_MCP_FE", _X, fe[0], fe[1], fe[2]),
            ),
            lp, rp, mp,
            (FrameSpec(f"{s}_{finger}_MCP", (0.0, 0.0, 0.0)),),
            tip=False,
        ),
        _phalanx(
            f"{s}_{finger}_intermediate",
            f"{s}_{finger}_proximal",
            (0.0, 0.0, lp),
            (JointSpec(f"{s}_{finger}_PIP", _X, pip[0], pip[1], pip[2]),),
            li, ri, mi,
            (FrameSpec(f"{s}_{finger}_PIP", (0.0, 0.0, 0.0)),),
            tip=False,
        ),
        _phalanx(
            f"{s}_{finger}_distal",
            f"{s}_{finger}_intermediate",
            (0.0, 0.0, li),
            (JointSpec(f"{s}_{finger}_DIP", _X, dip[0], dip[1], dip[2]),),
            ld, rd, md,
            (
                FrameSpec(f"{s}_{finger}_DIP", (0.0, 0.0, 0.0)),
                FrameSpec(f"{s}_{finger}_fingertip", (0.0, 0.0, ld)),
            ),
            tip=True,
        ),
    ]


def _thumb() -> list[BodySpec]:
    s = "right"
    r0 = rotation_from_z(np.array(_THUMB_DIRECTION), np.array(_THUMB_FLEX_TOWARD))
    rot = tuple(tuple(float(x) for x in row) for row in r0)
    lm, lp, ld = _THUMB_LENGTHS_M
    rm, rp, rd = _THUMB_RADII_M
    mm, mp, md = _THUMB_MASS_KG
    return [
        _phalanx(
            f"{s}_thumb_metacarpal",
            f"{s}_palm",
            _THUMB_CMC_M,
            (
                JointSpec(f"{s}_thumb_CMC_FE", _X, -0.1745, 1.9199, 3.3),
                JointSpec(f"{s}_thumb_CMC_AA", _AA, -0.3491, 0.3491, 3.3),
            ),
            lm, rm, mm,
            (FrameSpec(f"{s}_thumb_CMC", (0.0, 0.0, 0.0)),),
            tip=False,
            rotation=rot,
        ),
        _phalanx(
            f"{s}_thumb_proximal",
            f"{s}_thumb_metacarpal",
            (0.0, 0.0, lm),
            (
                JointSpec(f"{s}_thumb_MCP_FE", _X, -0.5236, 1.3963, 1.864),
                JointSpec(f"{s}_thumb_MCP_AA", _AA, -0.3491, 0.3491, 1.864),
            ),
            lp, rp, mp,
            (FrameSpec(f"{s}_thumb_MCP", (0.0, 0.0, 0.0)),),
            tip=False,
        ),
        _phalanx(
            f"{s}_thumb_distal",
            f"{s}_thumb_proximal",
            (0.0, 0.0, lp),
            (JointSpec(f"{s}_thumb_IP", _X, 0.0, 1.7453, 0.638),),
            ld, rd, md,
            (
                FrameSpec(f"{s}_thumb_IP", (0.0, 0.0, 0.0)),
                FrameSpec(f"{s}_thumb_fingertip", (0.0, 0.0, ld)),
            ),
            tip=True,
        ),
    ]


def right_hand_spec() -> HandSpec:
    """The right `wave22` hand; the root body `right_palm` sits at the wrist joint centre."""
    s = "right"
    mcps = np.array([_MCP_M[f] for f in ("index", "middle", "ring", "pinky")])
    palm_center = vec3(np.vstack([np.zeros(3), mcps]).mean(axis=0))
    palm = BodySpec(
        name=f"{s}_palm",
        parent=None,
        position_m=(0.0, 0.0, 0.0),
        rotation=_I3,
        geoms=(GeomSpec("box", _PALM_BOX[0], half_extents_m=_PALM_BOX[1]),),
        mass_kg=_PALM_MASS_KG,
        com_m=_PALM_BOX[0],
        inertia_kg_m2=_box_inertia(_PALM_MASS_KG, _PALM_BOX[1]),
        frames=(
            FrameSpec(f"{s}_palm_center", palm_center),
            FrameSpec(f"{s}_wrist", (0.0, 0.0, 0.0)),
        ),
    )
    pinky_mc = BodySpec(
        name=f"{s}_pinky_metacarpal",
        parent=f"{s}_palm",
        position_m=_PINKY_CMC_M,
        rotation=_I3,
        joints=(JointSpec(f"{s}_pinky_CMC", (0.0, 0.0, 1.0), 0.0, 0.2618, 0.53),),
        geoms=(GeomSpec("box", _PINKY_BOX[0], half_extents_m=_PINKY_BOX[1]),),
        mass_kg=_PINKY_METACARPAL_MASS_KG,
        com_m=_PINKY_BOX[0],
        inertia_kg_m2=_box_inertia(_PINKY_METACARPAL_MASS_KG, _PINKY_BOX[1]),
        frames=(FrameSpec(f"{s}_pinky_CMC", (0.0, 0.0, 0.0)),),
    )
    bodies = [palm, *_thumb()]
    for finger in ("index", "middle", "ring"):
        bodies += _finger(finger, f"{s}_palm", _MCP_M[finger])
    bodies.append(pinky_mc)
    pinky_mcp = tuple(float(a - b) for a, b in zip(_MCP_M["pinky"], _PINKY_CMC_M, strict=True))
    bodies += _finger("pinky", f"{s}_pinky_metacarpal", pinky_mcp)  # type: ignore[arg-type]
    order = (
        [f"{s}_thumb_{j}" for j in ("CMC_FE", "CMC_AA", "MCP_FE", "MCP_AA", "IP")]
        + [
            f"{s}_{f}_{j}"
            for f in ("index", "middle", "ring")
            for j in ("MCP_FE", "MCP_AA", "PIP", "DIP")
        ]
        + [f"{s}_pinky_{j}" for j in ("CMC", "MCP_FE", "MCP_AA", "PIP", "DIP")]
    )
    return HandSpec("wave22", s, tuple(bodies), tuple(order))

