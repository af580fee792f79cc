"""Self-collision of a robot hand: pair pruning, the exact check, constraint pair selection.

Three layers, each where it is cheapest:
- pruning (once per model, cached on disk): drop neighbours in the tree, the hand's allowed
  pairs (an imported hand's SRDF), pairs that overlap in every sampled pose (structural) and
  pairs that never come near;
- the exact check, signed for every shape (triangle meshes are refused: coal's mesh-mesh
  distance is unsigned): coal distances of every checked pair in pinocchio's C++ loop (~10 µs
  for the whole hand), or, when convex proxies make most pairs, branch and bound over the
  pairs' bounding capsules; only the minimum crosses into Python;
- constraint rows: one vectorised numpy pass bounds every pair's distance from below (exact for
  capsules, whose witness points then follow in closed form; conservative for boxes, cylinders
  and convex shapes), and coal is asked for the witness points of the close non-capsule pairs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.proxies import fit_capsule, is_mesh
from dexemg_cli.hands.robot import Robot
from dexemg_cli.io_utils import write_text_atomic

log = logging.getLogger(__name__)

_PRUNE_VERSION = 2
_CANDIDATE_STEPS = 8
_CANDIDATE_BUFFER_M = 0.005
# With convex proxies the exact check asks coal only for pairs whose bounding capsules come
# this close; beyond it the returned minimum is the (smaller) bound itself.
EXACT_WITHIN_M = 0.03


@dataclass(frozen=True)
class PairSets:
    """Geometry index pairs: `checked` (exact post-check) ⊇ `active` (QP constraints)."""

    checked: np.ndarray  # (P, 2) int
    active: np.ndarray  # (A, 2) int
    always: np.ndarray  # (B, 2) int, structural overlaps that are ignored
    adjacent: int  # number of pairs dropped as neighbours in the tree


def _bounding_capsules(geom: pin.GeometryModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per shape: bounding-capsule segment ends (G, 2, 3) in its joint frame, radius (G,), joint."""
    ends = np.zeros((len(geom.geometryObjects), 2, 3))
    radius = np.zeros(len(geom.geometryObjects))
    joints = np.zeros(len(geom.geometryObjects), dtype=np.int64)
    for i, obj in enumerate(geom.geometryObjects):
        g = obj.geometry
        placement = obj.placement
        joints[i] = obj.parentJoint
        if isinstance(g, coal.Capsule | coal.Cylinder):
            local = np.array([[0.0, 0.0, -g.halfLength], [0.0, 0.0, g.halfLength]])
            r = g.radius
        elif isinstance(g, coal.Sphere):
            local = np.zeros((2, 3))
            r = g.radius
        elif isinstance(g, coal.ConvexBase):  # a bounding capsule of its vertices (tight)
            a, b, r = fit_capsule(np.asarray(g.points(), float))
            local = np.stack([a, b])
        elif isinstance(g, coal.Box):
            half = np.asarray(g.halfSide, float)
            k = int(np.argmax(half))
            local = np.zeros((2, 3))
            local[0, k], local[1, k] = -half[k], half[k]
            r = float(np.linalg.norm(np.delete(half, k)))
        else:  # meshes, convexes, anything else: the bounding sphere of its local AABB
            g.computeLocalAABB()
            centre = np.asarray(g.aabb_center, float)
            local = np.stack([centre, centre])
            r = float(g.aabb_radius)
        ends[i] = [placement.act(p) for p in local]
        radius[i] = r
    return ends, radius, joints


def segment_closest(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segment pairs: (distance (P,), point on a (P, 3), point on b (P, 3))."""
    d1 = a1 - a0
    d2 = b1 - b0
    r = a0 - b0
    a = (d1 * d1).sum(axis=1)
    e = (d2 * d2).sum(axis=1)
    b = (d1 * d2).sum(axis=1)
    c = (d1 * r).sum(axis=1)
    f = (d2 * r).sum(axis=1)
    eps = 1e-12
    # closest parameters of the infinite lines, clamped to the segments (Ericson, RTCD 5.1.9)
    denom = np.maximum(a * e - b * b, 0.0)
    s = np.clip((b * f - c * e) / np.maximum(denom, eps), 0.0, 1.0)
    s[denom <= eps] = 0.0  # parallel: any s works, take the start
    t = (b * s + f) / np.maximum(e, eps)
    tc = np.clip(t, 0.0, 1.0)
    s = np.where(t != tc, np.clip((b * tc - c) / np.maximum(a, eps), 0.0, 1.0), s)
    s[a <= eps] = 0.0  # a is a point
    tc[e <= eps] = 0.0  # b is a point
    pa = a0 + d1 * s[:, None]
    pb = b0 + d2 * tc[:, None]
    diff = pa - pb
    return np.sqrt((diff * diff).sum(axis=1)), pa, pb


def _adjacent(model: pin.Model, has_geom: set[int], ja: int, jb: int) -> bool:
    """Neighbours in the tree once links without collision shapes are collapsed."""

    def geom_parent(j: int) -> int:
        p = model.parents[j]
        while p > 0 and p not in has_geom:
            p = model.parents[p]
        return p

    return ja == jb or geom_parent(ja) == jb or geom_parent(jb) == ja


def _cache_dir() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "dexemg" / "collision_pairs"


class CollisionModel:
    """Collision queries for one robot, in world (= hand base) coordinates.

    Call `update(oMi_rotation, oMi_translation)` with the joint placements of a configuration,
    then `lower_bounds()`, `closest(k)` and `in_collision()`.
    """

    def __init__(self, robot: Robot, samples: int = 2000, keep_within_m: float = 0.02,
                 seed: int = 0, use_cache: bool = True) -> None:
        self.robot = robot
        geom = robot.collision_model
        meshes = [o.name for o in geom.geometryObjects if is_mesh(o.geometry)]
        if meshes:
            # coal's mesh-mesh distance is unsigned (0 inside contact, > 0 when one mesh lies
            # inside the other): a check on it could pass interpenetrating poses.
            raise DexemgError(
                f"robot {robot.name!r}: collision meshes ({', '.join(meshes[:3])}…) have no "
                "signed distance; load the hand with convex/capsule proxies "
                "(`dexemg hand import`)"
            )
        self.n_geoms = len(geom.geometryObjects)
        self.ends_local, self.radius, self.joint = _bounding_capsules(geom)
        self.shapes = [obj.geometry for obj in geom.geometryObjects]
        self._place_R = np.array([obj.placement.rotation for obj in geom.geometryObjects])
        self._place_t = np.array([obj.placement.translation for obj in geom.geometryObjects])
        self.names = [obj.name for obj in geom.geometryObjects]
        # Capsules and spheres are exactly their bounding capsule: closed-form witness points.
        self.exact = np.array(
            [isinstance(o.geometry, coal.Capsule | coal.Sphere) for o in geom.geometryObjects]
        )
        # Boxes also get a tighter bound: the gap between the box and the other shape's
        # segment AABB in the box frame (still a lower bound, much closer for a flat palm).
        self.is_box = np.array([isinstance(o.geometry, coal.Box) for o in geom.geometryObjects])
        self.box_half = np.array([np.asarray(o.geometry.halfSide, float) if b else np.zeros(3)
                                  for o, b in zip(geom.geometryObjects, self.is_box, strict=True)])
        self._tf = [coal.Transform3s() for _ in range(self.n_geoms)]
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self.update(np.tile(np.eye(3), (robot.model.njoints, 1, 1)),
                    np.zeros((robot.model.njoints, 3)))
        self.pairs = self._pairs(samples, keep_within_m, seed, use_cache)
        active = {tuple(p) for p in self.pairs.active.tolist()}
        self._active_checked = np.array(
            [tuple(p) in active for p in self.pairs.checked.tolist()], bool)
        self.set_pairs(self.pairs.checked, self._active_checked)
        self.version = -1  # Kinematics.version of the placements in use
        # The exact check runs in pinocchio's C++ loop over every checked pair (coal distance
        # per pair, ~10 µs for the whole hand); only its minimum crosses into Python.
        # Convex pairs cost ~1 µs each in GJK and tens in EPA: when they are most of the
        # checked pairs, check only those the vectorised bound cannot clear (branch and
        # bound); otherwise pinocchio's C++ pass over every pair is cheaper (measured on the
        # mesh benchmark: auto proxies 0.20 vs 0.28 ms/frame, convex-only a tie or better).
        convex = np.array([isinstance(o.geometry, coal.ConvexBase)
                           for o in geom.geometryObjects])
        checked = self.pairs.checked
        self.narrow = bool(len(checked) and np.mean(convex[checked].any(axis=1)) > 0.5)
        self._near: dict[int, tuple[float, coal.DistanceResult]] = {}
        self._geom = geom.copy()
        self._geom.removeAllCollisionPairs()
        for a, b in self.pairs.checked:
            self._geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
        self._gdata = pin.GeometryData(self._geom)
        # Per-pair exact queries (branch and bound, witness points) run in pinocchio's C++ on
        # their own data, placed once per configuration: ~0.7 µs a pair against ~6 µs through
        # Python-built coal transforms. Its requests start GJK from coal's default guess, as
        # `coal.distance` does, so the answers are bitwise those of `distance()` (a guess
        # cached from the last query converges to other, equally valid, witness points).
        self._pair_gdata = pin.GeometryData(self._geom)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            for req in self._pair_gdata.distanceRequests:
                req.enable_cached_gjk_guess = False
                req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
        self._kin = None  # the Kinematics snapshot the current placements came from
        self._placed_version = -1  # its version last written into _pair_gdata
        self._exact_version = -2
        self._exact: tuple[float, tuple[str, str] | None] = (np.inf, None)
        self._exact_k = -1
        # Contact candidates: pairs near at the last vectorised pass. While fingers stay in
        # contact, their coal results are read straight from the exact pass (a few µs) and the
        # vectorised pass only runs every _CANDIDATE_STEPS steps or when a new pair comes close.
        self._cand: np.ndarray | None = None
        self._cand_set: set[int] = set()
        self._cand_age = 0

    def reset(self) -> None:
        """Forget the frame-to-frame caches (contact candidates, the last exact pass): a
        retargeter reset between trials then solves each trial as a new one would."""
        self._cand, self._cand_age = None, 0
        self._exact_version, self._exact, self._exact_k = -2, (np.inf, None), -1
        self._near = {}
        self.version = -1

    # ---- pair pruning ----------------------------------------------------------------------
    def _candidate_pairs(self) -> tuple[np.ndarray, int]:
        has_geom = set(int(j) for j in self.joint)
        allowed = self.robot.allowed_pairs
        links = [self.robot.geom_link(i) for i in range(self.n_geoms)] if allowed else []
        pairs, adjacent = [], 0
        for i in range(self.n_geoms):
            for k in range(i + 1, self.n_geoms):
                if _adjacent(self.robot.model, has_geom, int(self.joint[i]), int(self.joint[k])):
                    adjacent += 1
                    continue
                if allowed and tuple(sorted((links[i], links[k]))) in allowed:
                    adjacent += 1  # allowed by the hand's SRDF
                    continue
                pairs.append((i, k))
        return np.array(pairs, dtype=np.int64).reshape(-1, 2), adjacent

    def _cache_key(self, samples: int, keep_within_m: float, seed: int) -> str:
        h = hashlib.sha256()
        h.update(self.robot.urdf_path.read_bytes())
        h.update(json.dumps([_PRUNE_VERSION, samples, keep_within_m, seed, self.names,
                             sorted(self.robot.allowed_pairs),
                             self.robot.geometry_digest]).encode())
        return h.hexdigest()[:24]

    def _pairs(self, samples: int, keep_within_m: float, seed: int, use_cache: bool) -> PairSets:
        candidates, adjacent = self._candidate_pairs()
        key = self._cache_key(samples, keep_within_m, seed)
        path = _cache_dir() / f"{key}.json"
        if use_cache and path.is_file():
            try:
                data = json.loads(path.read_text())
                return PairSets(
                    np.array(data["checked"], dtype=np.int64).reshape(-1, 2),
                    np.array(data["active"], dtype=np.int64).reshape(-1, 2),
                    np.array(data["always"], dtype=np.int64).reshape(-1, 2),
                    int(data["adjacent"]),
                )
            except (OSError, ValueError, KeyError):
                log.debug("ignoring unreadable collision-pair cache %s", path)
        sets = self._prune(candidates, adjacent, samples, keep_within_m, seed)
        if use_cache:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                write_text_atomic(path, json.dumps({
                    "checked": sets.checked.tolist(), "active": sets.active.tolist(),
                    "always": sets.always.tolist(), "adjacent": sets.adjacent,
                }), force=True)
            except (OSError, DexemgError):  # a cache only: never fail the solve over it
                log.debug("cannot write collision-pair cache %s", path)
        return sets

    def _prune(self, candidates: np.ndarray, adjacent: int, samples: int, keep_within_m: float,
               seed: int) -> PairSets:
        """Drop pairs that overlap in every sampled pose (structural) or never come near."""
        robot = self.robot
        data = robot.model.createData()
        rng = np.random.default_rng(seed)
        qs = rng.uniform(robot.lower_rad, robot.upper_rad, size=(samples, robot.n_joints))
        qs[0] = robot.neutral()
        self.set_pairs(candidates)
        near = np.zeros(len(candidates), dtype=bool)
        always = np.ones(len(candidates), dtype=bool)
        for n, q in enumerate(qs):
            pin.forwardKinematics(robot.model, data, robot.to_pin(q))
            self.update_from_data(data)
            lb = self.lower_bounds()
            near |= lb < keep_within_m
            always &= lb < 0.0
            if n < 200 and always.any():  # exact test on the few structural candidates
                for p in np.flatnonzero(always):
                    if self.distance(int(p))[0] >= 0.0:
                        always[p] = False
        checked = candidates[~always]
        active = candidates[near & ~always]
        self._lb: np.ndarray | None = None
        return PairSets(checked, active, candidates[always], adjacent)

    # ---- per-configuration queries ---------------------------------------------------------
    def set_pairs(self, pairs: np.ndarray, active: np.ndarray | None = None) -> None:
        """Choose the pairs queries run over (after pruning: every checked pair) and which of
        them may become QP constraints (`active`, default all)."""
        self.current = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        self._ga = self.current[:, 0]
        self._gb = self.current[:, 1]
        self._rsum = self.radius[self._ga] + self.radius[self._gb]
        self._exact_pair = self.exact[self._ga] & self.exact[self._gb]
        self._active = np.ones(len(self.current), bool) if active is None else active
        checked = getattr(self, "pairs", None)
        # pair p of the queries is pair p of _geom (built from the checked pairs) only then
        self._current_is_checked = (checked is not None
                                    and np.array_equal(self.current, checked.checked))
        self._lb = None
        box_a = self.is_box[self._ga]
        box_b = self.is_box[self._gb] & ~box_a
        self._bp = np.flatnonzero(box_a | box_b)
        self._bbox = np.where(box_a, self._ga, self._gb)[self._bp]
        self._bother = np.where(box_a, self._gb, self._ga)[self._bp]

    def pair_joints(self, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parent joints (pinocchio ids) of both shapes of current pairs."""
        return self.joint[self._ga[pairs]], self.joint[self._gb[pairs]]

    def sync(self, kin) -> None:
        """Take the placements of a `Kinematics` snapshot unless they are already in use."""
        if kin.version != self.version:
            self.update(kin.rotations, kin.translations)
            self.version = kin.version
            self._kin = kin

    def update(self, rotations: np.ndarray, translations: np.ndarray) -> None:
        """Set joint placements (njoints, 3, 3), (njoints, 3) of the configuration to query."""
        self._R = rotations
        self._t = translations
        R = rotations[self.joint]
        t = translations[self.joint]
        self._ends_world = self.ends_local @ R.transpose(0, 2, 1) + t[:, None, :]
        self._geom_R = None
        self._geom_t = None
        self._near = {}  # exact results at these placements only
        self._tf_fresh = np.zeros(self.n_geoms, dtype=bool)
        self._lb = None
        self.version = -1
        self._kin = None
        self._placed_version = -1

    def update_from_data(self, data: pin.Data) -> None:
        """Read joint placements from pinocchio data after forwardKinematics."""
        h = np.array([m.homogeneous for m in data.oMi])
        self.update(h[:, :3, :3], h[:, :3, 3])

    def lower_bounds(self) -> np.ndarray:
        """Lower bounds (P,) of the distances of the current pairs (negative ⇒ maybe touching).

        Computed once per configuration; later calls return the cached array."""
        if self._lb is not None:
            return self._lb
        ea = self._ends_world[self._ga]
        eb = self._ends_world[self._gb]
        d, self._wa, self._wb = segment_closest(ea[:, 0], ea[:, 1], eb[:, 0], eb[:, 1])
        self._axis_d = d
        lb = d - self._rsum
        if self._bp.size:
            jb = self.joint[self._bbox]
            Rj = self._R[jb]
            R = Rj @ self._place_R[self._bbox]
            t = (Rj @ self._place_t[self._bbox][:, :, None])[:, :, 0] + self._t[jb]
            local = (self._ends_world[self._bother] - t[:, None, :]) @ R  # Rᵀ(p − t), row form
            half = self.box_half[self._bbox]
            gap = np.maximum(np.maximum(local.min(axis=1) - half, -half - local.max(axis=1)), 0.0)
            box_lb = np.sqrt((gap * gap).sum(axis=1)) - self.radius[self._bother]
            lb[self._bp] = np.maximum(lb[self._bp], box_lb)
        self._lb = lb
        return lb

    def _transform(self, g: int) -> coal.Transform3s:
        tf = self._tf[g]
        if not self._tf_fresh[g]:
            if self._geom_R is None:  # all shapes at once: one batched matmul
                R = self._R[self.joint]
                self._geom_R = R @ self._place_R
                self._geom_t = (R @ self._place_t[:, :, None])[:, :, 0] + self._t[self.joint]
            tf.setRotation(self._geom_R[g])
            tf.setTranslation(self._geom_t[g])
            self._tf_fresh[g] = True
        return tf

    def distance(self, p: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """Exact coal distance of current pair p: (d, witness on a, witness on b, normal a→b)."""
        ga, gb = int(self._ga[p]), int(self._gb[p])
        res = self._res
        res.clear()
        coal.distance(self.shapes[ga], self._transform(ga), self.shapes[gb], self._transform(gb),
                      self._req, res)
        return res.min_distance, res.getNearestPoint1(), res.getNearestPoint2(), res.normal

    def _near_result(self, p: int) -> tuple[float, coal.DistanceResult]:
        """`distance(p)` at the current placements as (distance, coal result), computed once per
        configuration (cached in `_near`); after pruning, from a `Kinematics` snapshot, through
        pinocchio's C++. Witness points stay in the result until a caller needs them (branch
        and bound reads only the distance)."""
        r = self._near.get(p)
        if r is not None:
            return r
        kin = self._kin
        if kin is not None and kin.version == self.version and self._current_is_checked:
            if self._placed_version != self.version:
                pin.updateGeometryPlacements(kin.model, kin.data, self._geom, self._pair_gdata)
                self._placed_version = self.version
            # pair p's own result in _pair_gdata: rewritten only by the next query of pair p,
            # which comes after the next update() has emptied _near
            res = pin.computeDistance(self._geom, self._pair_gdata, p)
        else:
            ga, gb = int(self._ga[p]), int(self._gb[p])
            res = coal.DistanceResult()
            coal.distance(self.shapes[ga], self._transform(ga), self.shapes[gb],
                          self._transform(gb), self._req, res)
        r = self._near[p] = (res.min_distance, res)
        return r

    def closest(self, activation_m: float, capacity: int) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray, np.ndarray,
                                                                  np.ndarray]:
        """Up to `capacity` current pairs closer than `activation_m`, closest first:
        (pair (C,), distance (C,), witness on a (C, 3), witness on b (C, 3), normal a→b (C, 3)).

        Capsule/sphere pairs use the closed form (the bound is then exact); every other shape
        pair, and capsules whose axes cross, ask coal.
        """
        lb = self.lower_bounds()
        idx = np.flatnonzero((lb < activation_m) & self._active)
        if idx.size > capacity:
            idx = idx[np.argsort(lb[idx])[:capacity]]
        axis_d = self._axis_d[idx]
        closed = self._exact_pair[idx] & (axis_d > 1e-9)
        dist = lb[idx]
        if closed.any():
            normal = (self._wb[idx] - self._wa[idx]) / np.maximum(axis_d, 1e-9)[:, None]
            wa = self._wa[idx] + normal * self.radius[self._ga[idx]][:, None]
            wb = self._wb[idx] - normal * self.radius[self._gb[idx]][:, None]
        else:  # convex proxies: every pair below asks coal (no closed form to start from)
            normal, wa, wb = np.empty((3, len(idx), 3))
        ask = np.flatnonzero(~closed)
        if ask.size:  # the exact pass may have asked coal already; one array write per field
            found = [self._near_result(p) for p in idx[ask].tolist()]
            dist[ask] = [d for d, _ in found]
            wa[ask] = [res.getNearestPoint1() for _, res in found]
            wb[ask] = [res.getNearestPoint2() for _, res in found]
            normal[ask] = [res.normal for _, res in found]
        keep = dist < activation_m
        return idx[keep], dist[keep], wa[keep], wb[keep], normal[keep]

    def close_pairs(self, kin, activation_m: float, capacity: int) -> tuple[
            np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`closest()` at `kin`'s configuration, reusing the exact pass's coal results for
        the current contact candidates when they are still valid."""
        d_min, _ = self.exact_min_distance(kin)
        cand = self._cand
        # with convex proxies the exact pass only looked at a few pairs: always the bound
        fresh = (self.narrow or cand is None or self._cand_age >= _CANDIDATE_STEPS
                 or self._exact_k not in self._cand_set)
        if fresh:
            self.sync(kin)
            out = self.closest(activation_m, capacity)
            lb = self.lower_bounds()
            near = np.flatnonzero((lb < activation_m + _CANDIDATE_BUFFER_M) & self._active)
            self._cand = near[np.argsort(lb[near])[: 2 * capacity]]
            self._cand_set = set(self._cand.tolist())
            self._cand_age = 0
            return out
        self._cand_age += 1
        assert cand is not None  # else `fresh`
        keep, dist, wa, wb, normal = [], [], [], [], []
        results = self._gdata.distanceResults
        for p in cand:
            r = results[int(p)]
            d = r.min_distance
            if d < activation_m:
                keep.append(p)
                dist.append(d)
                wa.append(r.getNearestPoint1())
                wb.append(r.getNearestPoint2())
                normal.append(r.normal)
        if not keep:
            z = np.zeros((0, 3))
            return np.zeros(0, np.int64), np.zeros(0), z, z, z
        order = np.argsort(dist)[:capacity]
        return (np.asarray(keep, np.int64)[order], np.asarray(dist)[order],
                np.asarray(wa)[order], np.asarray(wb)[order], np.asarray(normal)[order])

    def exact_min_distance(self, kin) -> tuple[float, tuple[str, str] | None]:
        """Exact minimum distance over every checked pair at `kin`'s configuration (coal, via
        pinocchio's C++ loop, or branch and bound for convex proxies) and the names of the
        closest pair (None without pairs)."""
        if kin.version == self._exact_version:
            return self._exact
        if len(self.pairs.checked) == 0:
            self._exact = (np.inf, None)
        elif self.narrow:
            self._exact = self._narrow_min_distance(kin)
        else:
            pin.updateGeometryPlacements(kin.model, kin.data, self._geom, self._gdata)
            k = pin.computeDistances(self._geom, self._gdata)
            pair = self._geom.collisionPairs[k]
            d = float(self._gdata.distanceResults[k].min_distance)
            self._exact = (d, (self.names[pair.first], self.names[pair.second]))
            self._exact_k = int(k)
        self._exact_version = kin.version
        return self._exact

    def _narrow_min_distance(self, kin) -> tuple[float, tuple[str, str] | None]:
        """Exact signed minimum by branch and bound: pairs in increasing order of their lower
        bound, coal (or the closed form for capsule pairs) until the next bound cannot beat
        the best distance found. Leaves the exact results it computed in `self._near`."""
        self.sync(kin)  # queries run over every checked pair once pruning is done
        lb = self.lower_bounds()
        best, k_best = np.inf, -1
        for p in np.argsort(lb):
            p = int(p)
            if lb[p] >= best:
                break
            d = self._exact_distance(p)
            if d < best:
                best, k_best = d, p
        self._exact_k = k_best
        a, b = self.pairs.checked[k_best]
        return float(best), (self.names[a], self.names[b])

    def _exact_distance(self, p: int) -> float:
        """Signed distance of current pair p (closed form for capsule pairs), cached in _near."""
        if self._exact_pair[p] and self._axis_d[p] > 1e-9:
            return float(self.lower_bounds()[p])  # this configuration's, already computed
        return self._near_result(p)[0]
