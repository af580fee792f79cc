"""Write the trained benchmark objects' grasps the recording protocol uses (its `objects` block).

    .venv/bin/python scripts/make_protocol_grasps.py

Reruns the simulator's operator intent for every trained object (`sim.protocol_grasps`) and
writes src/dexemg_cli/synth/data/benchmark_objects.json. Run it whenever the objects, their
grasp plans, the retargeter or the operator's hand change; tests/test_synth_objects.py fails
until the table matches again.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main() -> None:
    from dexemg_cli.sim.protocol_grasps import write_object_grasps
    from dexemg_cli.synth.benchmark_objects import TABLE_PATH

    path = write_object_grasps(TABLE_PATH)
    print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
