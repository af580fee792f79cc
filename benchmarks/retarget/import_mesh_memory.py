"""`hand import` on vendor-sized meshes: peak memory and time against the triangle count.

Two layouts per target size, both vendor-style STL packages of wave22 (millimetre meshes,
`scale="0.001 …"`, one mesh per link):
- `spread`: every link tessellated finer until the package has that many triangles in all;
- `one_dense_link`: the same package at the default tessellation, with the palm's mesh replaced
  by an ellipsoid of that many triangles filling the palm's box. Every vertex of it is on its
  convex hull: the worst case for proxy fitting (the old fitting held a hull-vertices ×
  hull-facets matrix, quadratic in that one mesh).
Each import runs in a fresh subprocess, which reports its own peak RSS (`resource.getrusage`,
so the parent's memory is not counted) and the import's wall time. Writes
benchmarks/results/retarget/import_mesh_memory.json.

    .venv/bin/python benchmarks/retarget/import_mesh_memory.py            # 20 k, 100 k, 500 k
    .venv/bin/python benchmarks/retarget/import_mesh_memory.py --triangles 20000 --src OTHER/src
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
LIMIT_MB = 2048.0

_CHILD = r"""
import json, resource, sys, time
from dexemg_cli.hands.imported import import_hand
t0 = time.perf_counter()
r = import_hand(sys.argv[1], sys.argv[2], samples=int(sys.argv[3]))
print(json.dumps({"seconds": time.perf_counter() - t0,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "proxies": r.proxy_kinds, "gap_max_mm": r.proxy_gap_max_mm}))
"""


def sections_for(triangles: int) -> tuple[int, int]:
    """(sections, total triangles) of the tessellation closest to `triangles`."""
    from dexemg_cli.hands import wave22
    from dexemg_cli.hands.tessellate import body_mesh

    bodies = [b for b in wave22.spec("right").bodies if b.geoms]

    def count(s: int) -> int:
        return sum(len(body_mesh(b, (), s).faces) for b in bodies)

    lo, hi = 6, 400
    while hi - lo > 1:  # triangles grow monotonically with the sections
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if count(mid) < triangles else (lo, mid)
    best = min((lo, hi), key=lambda s: abs(count(s) - triangles))
    return best, count(best)


def dense_palm(urdf: Path, triangles: int) -> int:
    """Overwrite the palm's STL with an ellipsoid of about `triangles` triangles (mm)."""
    import numpy as np
    import trimesh

    from dexemg_cli.hands import wave22

    palm = next(b for b in wave22.spec("right").bodies if b.parent is None)
    g = palm.geoms[0]
    n = max(8, int(round(np.sqrt(triangles / 4))))  # a UV sphere has 4n² triangles
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[n, n])
    mesh.apply_scale(np.asarray(g.half_extents_m) * 1000.0)
    mesh.apply_translation(np.asarray(g.from_m) * 1000.0)
    mesh.export(urdf.parents[1] / "meshes" / f"{palm.name}.stl")
    return len(mesh.faces)


def measure(triangles: int, samples: int, src: Path, layout: str) -> dict:
    import trimesh

    from dexemg_cli.hands import wave22
    from dexemg_cli.hands.tessellate import write_mesh_package

    sections, total = sections_for(triangles) if layout == "spread" else (36, 0)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        urdf = write_mesh_package(wave22.spec("right"), tmp, sections=sections,
                                  units_per_m=1000.0)
        if layout == "one_dense_link":
            dense_palm(urdf, triangles)
        faces = [len(trimesh.load(p).faces) for p in Path(tmp).rglob("*.stl")]
        total, largest = sum(faces), max(faces)
        write_s = time.perf_counter() - t0
        mesh_mb = sum(p.stat().st_size for p in Path(tmp).rglob("*.stl")) / 2**20
        env = dict(os.environ, PYTHONPATH=str(src))
        out = subprocess.run([sys.executable, "-c", _CHILD, str(urdf), str(Path(tmp) / "hand"),
                              str(samples)], capture_output=True, text=True, env=env)
    head = {"layout": layout, "triangles": total, "largest_mesh_triangles": largest,
            "sections": sections}
    if out.returncode != 0:
        return {**head, "failed": True, "returncode": out.returncode,
                "error": (out.stderr.strip().splitlines() or ["?"])[-1]}
    child = json.loads(out.stdout.strip().splitlines()[-1])
    return {**head, "stl_mb": round(mesh_mb, 1),
            "write_package_s": round(write_s, 2), "import_s": round(child["seconds"], 2),
            "peak_rss_mb": round(child["peak_rss_mb"], 1),
            "within_2gb": child["peak_rss_mb"] <= LIMIT_MB, "proxies": child["proxies"],
            "proxy_gap_max_mm": round(child["gap_max_mm"], 3)}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "20 000 triangles, the spread layout")
    ap.add_argument("--triangles", type=int, nargs="+", default=[20_000, 100_000, 500_000])
    ap.add_argument("--samples", type=int, default=200, help="allowed-collision samples "
                    "(independent of mesh size; kept small)")
    ap.add_argument("--src", type=Path, default=ROOT / "src", help="package source to import "
                    "with (another checkout's src/ measures a baseline)")
    ap.add_argument("--layouts", nargs="+", default=["spread", "one_dense_link"],
                    choices=["spread", "one_dense_link"])
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../import_mesh_memory.json)")
    args = common.parse(ap, {"triangles": [20_000], "layouts": ["spread"]})
    rows = []
    for layout in args.layouts:
        for n in args.triangles:
            row = measure(n, args.samples, args.src, layout)
            print(json.dumps(row))
            rows.append(row)
    doc = {"benchmark": "import_mesh_memory", "limit_mb": LIMIT_MB, "samples": args.samples,
           "cpu_count": os.cpu_count(), "rows": rows}
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), doc, started, indent=1)



if __name__ == "__main__":
    main()
