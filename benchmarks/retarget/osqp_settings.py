"""OSQP settings for the retargeter's step QP, A/B on the same captured problems.

Why: OSQP is the default back-end, and its settings trade ADMM iterations against how far each
step lands from the QP's exact optimum. This script retargets a synthetic glove session on the
vendor-like mesh hand (`vendor_like.py`, imported with `dexemg hand import` defaults) once,
captures every step QP the solver builds (Hessian, gradient, box, clearance rows), then solves
the captured sequence again through one OSQP back-end per settings variant, in an order that
rotates every problem. Each variant keeps its own warm start (the sequence is the one the
retargeter produced, so a warm start sees what it would see in the loop). Per variant: wall µs
per solve, ADMM iterations, and the largest joint difference from DAQP's exact optimum of the
same problem (radians, after clipping both to the box).

    nice -n 10 .venv/bin/python benchmarks/retarget/osqp_settings.py [--duration 60]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from retarget_vendor_mesh import glove_session  # noqa: E402
from vendor_like import write_vendor_like_package  # noqa: E402

from dexemg_cli.hands.imported import import_hand  # noqa: E402
from dexemg_cli.retarget import qp  # noqa: E402
from dexemg_cli.retarget.config import load_config  # noqa: E402
from dexemg_cli.retarget.solver import Retargeter  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

DT_S = 1.0 / 90.0
# name -> (settings changed after setup, Ruiz scaling passes at setup); the first is shipped
VARIANTS: dict[str, tuple[dict, int]] = {
    "shipped (eps 1e-3, check every 5, no gap stop)": ({}, 2),
    "check_dualgap on (OSQP 1.x default)": ({"check_dualgap": True}, 2),
    "eps 3e-3": ({"eps_abs": 3e-3, "eps_rel": 3e-3}, 2),
    "polishing": ({"polishing": True}, 2),
    "polishing, eps 1e-2": ({"polishing": True, "eps_abs": 1e-2, "eps_rel": 1e-2}, 2),
    "check_termination 1": ({"check_termination": 1}, 2),
    "no warm start": ({"warm_starting": False}, 2),
    "scaling 1": ({}, 1),
}


class _Structure(qp._OsqpStructure):
    """The shipped structure with some settings changed after its setup."""

    settings: dict = {}
    scaling = 2

    def __init__(self, n: int, r: int, m: int, eps: float, max_iter: int,
                 scaling: int = 2) -> None:
        super().__init__(n, r, m, eps, max_iter, self.scaling)
        if self.settings:
            self.solver.update_settings(**self.settings)


def _backend(nv: int, settings: dict, scaling: int, capacities: tuple[int, ...]
             ) -> qp.OsqpBackend:
    structure = type("S", (_Structure,), {"settings": settings, "scaling": scaling})

    class Backend(qp.OsqpBackend):
        def _problem(self, r: int, m: int) -> qp._OsqpStructure:
            if (r, m) not in self._problems:
                self._problems[(r, m)] = structure(self.nv, r, m, self.eps, self.max_iter)
            return self._problems[(r, m)]

    return Backend(nv, capacities)


def capture(rt: Retargeter, targets: np.ndarray) -> list[tuple]:
    """Every step QP the retargeter solves on `targets` (K, 3) per frame, in order."""
    out: list[tuple] = []
    inner = rt.qp.solve

    def solve(H, c, lower, upper, hard, soft, slack_weight):
        out.append((H.copy(), c.copy(), lower.copy(), upper.copy(),
                    None if soft is None else qp.Rows(soft.A.copy(), soft.lower.copy(),
                                                       soft.upper.copy()), slack_weight))
        return inner(H, c, lower, upper, hard, soft, slack_weight)

    rt.qp.solve = solve  # type: ignore[method-assign]
    for t in targets:
        rt.solve_targets(t, DT_S)
    return out


def replay(problems: list[tuple], nv: int, capacities: tuple[int, ...]) -> list[dict]:
    """Each variant on every captured problem, the order rotating; one row per variant."""
    names = list(VARIANTS)
    backends = [_backend(nv, *VARIANTS[k], capacities) for k in names]
    daqp = qp.DaqpBackend(nv)
    n = len(problems)
    wall = np.zeros((len(names), n))
    iters = np.zeros((len(names), n))
    err = np.zeros((len(names), n))
    failed = np.zeros(len(names), int)
    for i, (H, c, lo, up, soft, w) in enumerate(problems):
        exact = np.clip(daqp.solve(H, c, lo, up, None, soft, w).dq, lo, up)
        for j in range(len(names)):
            v = (i + j) % len(names)
            t0 = time.perf_counter()
            sol = backends[v].solve(H, c, lo, up, None, soft, w)
            wall[v, i] = time.perf_counter() - t0
            iters[v, i] = sol.iterations
            failed[v] += not sol.ok
            err[v, i] = np.abs(np.clip(sol.dq, lo, up) - exact).max()
    rows = []
    for v, name in enumerate(names):
        us = wall[v] * 1e6
        rows.append({"variant": name, "settings": VARIANTS[name][0],
                     "scaling": VARIANTS[name][1],
                     "solve_us_median": float(np.median(us)), "solve_us_mean": float(us.mean()),
                     "solve_us_p99": float(np.percentile(us, 99)),
                     "iterations_median": float(np.median(iters[v])),
                     "iterations_p90": float(np.percentile(iters[v], 90)),
                     "vs_exact_rad_median": float(np.median(err[v])),
                     "vs_exact_rad_p99": float(np.percentile(err[v], 99)),
                     "vs_exact_rad_max": float(err[v].max()), "failed": int(failed[v]),
                     "time_over_shipped": float(np.median(us) / np.median(wall[0] * 1e6))})
    return rows


def run(duration_s: float, samples: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        urdf = write_vendor_like_package(root)
        import_hand(urdf, root / "hand", samples=samples)
        cfg = load_config(root / "hand" / "retarget-manus-25.toml")
        keypoints, valid, _ = glove_session(duration_s)
        ok = valid.all(axis=1) & np.isfinite(keypoints).all(axis=(1, 2))
        rt = Retargeter(cfg)
        rt.scale = rt.calibrate_scale(keypoints, valid)
        targets = np.array([rt.targets_from_keypoints(k) for k in keypoints[ok]])
        problems = capture(rt, targets)
        nv = rt.kin.nv
        m = cfg.collision.max_pairs
        capacities = (0, min(4, m), m, 3 * m)  # the retargeter's own
        load0 = common.load_average()
        rows = replay(problems, nv, capacities)
    rows_per_qp = [0 if p[4] is None else p[4].count for p in problems]
    return {"frames": int(ok.sum()), "problems": len(problems),
            "soft_rows_median": float(np.median(rows_per_qp)),
            "timer": "time.perf_counter per solve", "loadavg": (load0, common.load_average()),
            "variants": rows}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "a 20 s session, 500 ACM samples")
    ap.add_argument("--duration", type=float, default=60.0, help="glove session, seconds")
    ap.add_argument("--samples", type=int, default=2000, help="import's ACM samples")
    args = common.parse(ap, {"duration": 20.0, "samples": 500})
    result = run(args.duration, args.samples)
    print(f"{result['problems']} step QPs from {result['frames']} glove frames "
          f"(median {result['soft_rows_median']:.0f} soft rows)")
    print(f"{'variant':48s} {'µs med':>7s} {'× ship':>6s} {'iter':>5s} "
          f"{'Δ exact med':>11s} {'p99':>9s} {'max':>9s} fail")
    for r in result["variants"]:
        print(f"{r['variant']:48s} {r['solve_us_median']:7.1f} {r['time_over_shipped']:6.2f} "
              f"{r['iterations_median']:5.0f} {r['vs_exact_rad_median']:11.1e} "
              f"{r['vs_exact_rad_p99']:9.1e} {r['vs_exact_rad_max']:9.1e} {r['failed']:4d}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         result, started)


if __name__ == "__main__":
    main()
