"""Collision proxies fitted to link meshes: bounded convex polytopes or capsules.

Why: coal's distance between two BVH meshes is unsigned (0 when they intersect, positive when
one lies inside the other) and costs milliseconds; a guarantee "never in collision" cannot rest
on it. A convex shape gives a signed distance (penetration depth) in microseconds, and a capsule
in closed form. Every proxy *contains* its mesh, so a proxy pose that is collision-free is
collision-free for the mesh as well; `gap_m` says how much larger than the mesh it is.

- convex: the mesh's convex hull, bounded by planes of its own supporting directions chosen
  greedily (each new plane cuts the proxy's corner that sticks out furthest) until one more
  would exceed `max_vertices`;
- capsule: a segment along the principal axis and the smallest radius that covers every vertex
  about it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from dexemg_cli.errors import DexemgError

PROXY_KINDS = ("convex", "capsule")
DEFAULT_MAX_VERTICES = 32
_FORMAT = 1


@dataclass(frozen=True)
class Proxy:
    """One proxy, in the frame of the geometry object it replaces.

    convex: `vertices_m` (V, 3). capsule: segment `a_m` → `b_m`, `radius_m`.
    gap_m: fidelity, the largest distance to the mesh surface from the proxy's vertices
        (convex) or from points sampled over its surface (capsule).
    """

    name: str
    kind: str
    vertices_m: np.ndarray
    a_m: np.ndarray
    b_m: np.ndarray
    radius_m: float
    gap_m: float


def _std_vec(points: np.ndarray) -> coal.StdVec_Vec3s:
    out = coal.StdVec_Vec3s()
    for p in np.asarray(points, float):
        out.append(p)
    return out


def convex_shape(vertices_m: np.ndarray) -> coal.Convex:
    """A coal convex (with its triangles, so support queries walk neighbours) of the points."""
    return coal.Convex.convexHull(_std_vec(vertices_m), True, None)


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5**0.5) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


# Planes are tested against the proxy's corners this many at a time: memory stays linear in
# the mesh (the hull's vertices × facets matrix this once needed took 1.8 GB at 20 k triangles).
_CHUNK = 16384


def support(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """max over points of points · d, per direction (D,); memory O(chunk × D), not O(N × D)."""
    out = np.full(len(directions), -np.inf)
    for k in range(0, len(points), _CHUNK):
        np.maximum(out, (points[k:k + _CHUNK] @ directions.T).max(axis=0), out=out)
    return out


def _worst_corner(poly: np.ndarray, normals: np.ndarray, offsets: np.ndarray
                  ) -> tuple[int, float]:
    """(index of the corner furthest outside the hull, by how much), streaming over planes."""
    best = np.full(len(poly), -np.inf)
    for k in range(0, len(normals), _CHUNK):
        ex = poly @ normals[k:k + _CHUNK].T - offsets[k:k + _CHUNK]
        np.maximum(best, ex.max(axis=1), out=best)
    worst = int(np.argmax(best))
    return worst, float(best[worst])


def fit_convex(vertices_m: np.ndarray, max_vertices: int = DEFAULT_MAX_VERTICES) -> np.ndarray:
    """Vertices (≤ max_vertices, 3) of a convex polytope that contains every input vertex.

    Every plane is a supporting plane of the points (offset = their support along it), so the
    polytope contains them. A hull facet's support is its own offset (qhull's equation), so
    only the few spread directions need a pass over the points; memory is linear in the mesh.
    """
    from scipy.spatial import ConvexHull, HalfspaceIntersection  # slow import: when fitting

    pts = np.asarray(vertices_m, float)
    hull = ConvexHull(pts)
    hv = pts[hull.vertices]
    if len(hv) <= max_vertices:
        return hv
    centre = hv.mean(axis=0)
    normals = hull.equations[:, :3]
    offsets = -hull.equations[:, 3]
    spread = _fibonacci(64)
    candidates = np.vstack([normals, spread])
    cand_support = np.concatenate([offsets, support(hv, spread)])
    # start from an axis-aligned box in the principal frame (8 vertices), then cut greedily
    _, _, vt = np.linalg.svd(hv - centre, full_matrices=False)
    dirs = [s * v for v in vt for s in (1.0, -1.0)]
    offs = list(support(hv, np.array(dirs)))
    best = None
    for _ in range(4 * max_vertices):
        hs = HalfspaceIntersection(np.column_stack([np.array(dirs), -np.array(offs)]), centre)
        poly = hs.intersections
        poly = poly[ConvexHull(poly).vertices]
        if len(poly) > max_vertices:
            break
        best = poly
        # the proxy corner furthest outside the hull
        worst, excess = _worst_corner(poly, normals, offsets)
        if excess < 1e-5:
            break
        # cut along the candidate direction that removes most of that corner
        k = int(np.argmax(candidates @ poly[worst] - cand_support))
        dirs.append(candidates[k])
        offs.append(cand_support[k])
    if best is None:  # cannot happen for max_vertices ≥ 8; keep the box
        raise DexemgError(f"cannot fit a convex proxy with at most {max_vertices} vertices")
    return best


def fit_capsule(vertices_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(a (3,), b (3,), radius): a capsule about the principal axis containing every vertex."""
    pts = np.asarray(vertices_m, float)
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    axis, u, v = vt
    local = (pts - centre) @ vt.T
    # centre the cross-section on its bounding box (close to the smallest enclosing circle)
    mid = (local[:, 1:].max(axis=0) + local[:, 1:].min(axis=0)) / 2
    centre = centre + mid[0] * u + mid[1] * v
    local = (pts - centre) @ vt.T
    t, rho = local[:, 0], np.linalg.norm(local[:, 1:], axis=1)
    r = float(rho.max())
    reach = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
    lo, hi = float((t + reach).min()), float((t - reach).max())
    if lo > hi:
        lo = hi = (lo + hi) / 2
    return centre + lo * axis, centre + hi * axis, r


def capsule_points(a: np.ndarray, b: np.ndarray, radius_m: float, n: int = 12) -> np.ndarray:
    """Points on a capsule's surface (for fidelity checks)."""
    d = b - a
    length = float(np.linalg.norm(d))
    z = d / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    out = []
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    for s in np.linspace(0, 1, 5):
        c = a + s * d
        out += [c + radius_m * (np.cos(t) * x + np.sin(t) * y) for t in ang]
    for end, sign in ((a, -1.0), (b, 1.0)):
        for el in np.linspace(0.3, np.pi / 2, 4):
            for t in ang:
                out.append(end + radius_m * (np.cos(el) * (np.cos(t) * x + np.sin(t) * y)
                                             + sign * np.sin(el) * z))
    return np.array(out)


def surface_gap_m(points_m: np.ndarray, mesh: coal.CollisionGeometry) -> float:
    """Largest distance from any of the points to the mesh's surface (coal, exact per point)."""
    probe = coal.Sphere(1e-9)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    tf, eye = coal.Transform3s(), coal.Transform3s()
    worst = 0.0
    for p in np.asarray(points_m, float):
        tf.setTranslation(p)
        res.clear()
        coal.distance(probe, tf, mesh, eye, req, res)
        worst = max(worst, abs(res.min_distance))
    return worst


def mesh_vertices(geometry: coal.CollisionGeometry) -> np.ndarray:
    """Vertices (V, 3) of a coal BVH mesh (metres, its own frame, scale applied)."""
    return np.array([np.asarray(v, float) for v in geometry.vertices()])


def fit_proxy(name: str, geometry: coal.CollisionGeometry, kind: str = "convex",
              max_vertices: int = DEFAULT_MAX_VERTICES) -> Proxy:
    """Fit one proxy to a BVH mesh."""
    if kind not in PROXY_KINDS:
        raise DexemgError(f"unknown proxy kind {kind!r}; use one of {', '.join(PROXY_KINDS)}")
    pts = mesh_vertices(geometry)
    if len(pts) < 4:
        raise DexemgError(f"collision mesh {name!r} has {len(pts)} vertices; a proxy needs ≥ 4")
    z = np.zeros(3)
    if np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=1e-6) < 3:
        raise DexemgError(f"collision mesh {name!r} is flat (no volume); a proxy needs a solid")
    if kind == "convex":
        from scipy.spatial import QhullError

        try:
            verts = fit_convex(pts, max_vertices)
        except QhullError as exc:
            raise DexemgError(f"cannot fit a convex proxy to mesh {name!r}: "
                              f"{str(exc).splitlines()[0]}") from None
        return Proxy(name, kind, verts, z, z, 0.0, surface_gap_m(verts, geometry))
    a, b, r = fit_capsule(pts)
    gap = surface_gap_m(capsule_points(a, b, r), geometry)
    return Proxy(name, kind, np.zeros((0, 3)), a, b, r, gap)


def is_mesh(geometry: coal.CollisionGeometry) -> bool:
    """A BVH triangle mesh: unsigned distances only."""
    return isinstance(geometry, coal.BVHModelBase)


def fit_proxies(geom: pin.GeometryModel, kind: str = "convex",
                max_vertices: int = DEFAULT_MAX_VERTICES) -> dict[str, Proxy]:
    """A proxy per mesh geometry object of a collision model, by object name."""
    return {o.name: fit_proxy(o.name, o.geometry, kind, max_vertices)
            for o in geom.geometryObjects if is_mesh(o.geometry)}


def apply_proxies(geom: pin.GeometryModel, proxies: dict[str, Proxy]) -> pin.GeometryModel:
    """A copy of `geom` with every mesh replaced by its proxy (same joint, frame, placement)."""
    out = pin.GeometryModel()
    for o in geom.geometryObjects:
        if not is_mesh(o.geometry):
            out.addGeometryObject(o)
            continue
        p = proxies.get(o.name)
        if p is None:
            raise DexemgError(
                f"no collision proxy for mesh {o.name!r}; re-run `dexemg hand import`"
            )
        if p.kind == "convex":
            shape, placement = convex_shape(p.vertices_m), o.placement
        else:
            d = p.b_m - p.a_m
            length = float(np.linalg.norm(d))
            z = d / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
            helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            x = np.cross(helper, z)
            x /= np.linalg.norm(x)
            local = pin.SE3(np.column_stack([x, np.cross(z, x), z]), (p.a_m + p.b_m) / 2)
            shape, placement = coal.Capsule(p.radius_m, length), o.placement * local
        out.addGeometryObject(pin.GeometryObject(p.name, o.parentJoint, o.parentFrame,
                                                 placement, shape))
    return out


def save_proxies(proxies: dict[str, Proxy], path: str | Path, max_vertices: int) -> None:
    """Write proxies as JSON (readable, editable: one entry per mesh object)."""
    items = []
    for p in proxies.values():
        item = {"name": p.name, "kind": p.kind, "gap_mm": round(p.gap_m * 1e3, 3)}
        if p.kind == "convex":
            item["vertices_m"] = np.round(p.vertices_m, 7).tolist()
        else:
            item.update(a_m=np.round(p.a_m, 7).tolist(), b_m=np.round(p.b_m, 7).tolist(),
                        radius_m=round(p.radius_m, 7))
        items.append(item)
    doc = {"format": _FORMAT, "max_vertices": max_vertices, "proxies": items}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def load_proxies(path: str | Path) -> dict[str, Proxy]:
    """Read a proxies JSON file written by `save_proxies` (or edited by hand)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        out = {}
        for item in doc["proxies"]:
            z = np.zeros(3)
            kind = item["kind"]
            if kind == "convex":
                verts = np.asarray(item["vertices_m"], float).reshape(-1, 3)
                if len(verts) < 4:
                    raise ValueError(f"{item['name']}: a convex proxy needs ≥ 4 vertices")
                p = Proxy(item["name"], kind, verts, z, z, 0.0, item.get("gap_mm", 0.0) / 1e3)
            elif kind == "capsule":
                p = Proxy(item["name"], kind, np.zeros((0, 3)), np.asarray(item["a_m"], float),
                          np.asarray(item["b_m"], float), float(item["radius_m"]),
                          item.get("gap_mm", 0.0) / 1e3)
            else:
                raise ValueError(f"{item['name']}: unknown kind {kind!r}")
            out[p.name] = p
        return out
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DexemgError(f"cannot read collision proxies {path}: {exc}") from None
