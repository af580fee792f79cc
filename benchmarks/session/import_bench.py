"""emg2pose import benchmark: convert one-minute files in the emg2pose layout to sessions.

Prints and writes (benchmarks/results/session/import_emg2pose.json) the wall time to import a file,
the baseline of reading the same file with h5py alone (measured in the same run, best of N),
their ratio, and the import speed in × real time. The emg2pose dataset is ~25 000 such files
(one per hand and stage), so the speed decides how long a full import takes.

    .venv/bin/python benchmarks/session/import_bench.py
    .venv/bin/python benchmarks/session/import_bench.py --seconds 10 --repeats 2
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

from dexemg_cli.session import Session
from dexemg_cli.train.importer import import_emg2pose

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RATE_HZ = 2000.0


def write_file(path: Path, seconds: float, seed: int = 0) -> Path:
    """A file in the published layout: 16 ch float32 EMG, 20 float64 angles, UNIX time."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE_HZ)
    dtype = np.dtype([("time", "f8"), ("emg", "f4", (16,)), ("joint_angles", "f8", (20,))])
    data = np.zeros(n, dtype)
    data["time"] = 1_650_000_000.0 + np.arange(n) / RATE_HZ
    data["emg"] = rng.normal(0, 30, (n, 16))
    data["joint_angles"] = 0.5 + 0.3 * np.sin(np.linspace(0, 20, n)[:, None] + np.arange(20))
    with h5py.File(path, "w") as f:
        g = f.create_group("emg2pose")
        g.create_dataset("timeseries", data=data)
        for key, value in {"session": "bench", "stage": "FingerPinches1", "user": "u",
                           "side": "right", "sample_rate": RATE_HZ, "num_channels": 16}.items():
            g.attrs[key] = value
    return path


def best_of(repeats: int, fn) -> float:
    return common.best_s(fn, repeats)



def run(seconds: float, repeats: int) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        src = write_file(tmp_path / "rec.hdf5", seconds)

        def read() -> None:
            with h5py.File(src, "r") as f:
                f["emg2pose/timeseries"][()]

        def convert() -> None:
            import_emg2pose(src, tmp_path, force=True)

        read_s = best_of(repeats, read)
        import_s = best_of(repeats, convert)
        session = Session(tmp_path / "rec.mcap")
        assert session.emg()[1].shape == (int(seconds * RATE_HZ), 16)
        size_ratio = (tmp_path / "rec.mcap").stat().st_size / src.stat().st_size
    return {
        "recording_s": seconds,
        "h5py_read_s": read_s,
        "import_s": import_s,
        "import_over_read": import_s / read_s,
        "x_realtime": seconds / import_s,
        "session_over_hdf5_bytes": size_ratio,
        "repeats": repeats,
    }


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "10-second files, 2 repeats")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None,
                        help="results file (default benchmarks/results/.../import_emg2pose.json)")
    args = common.parse(parser, {"seconds": 10.0, "repeats": 2})
    result = run(args.seconds, args.repeats)
    for key, value in result.items():
        print(f"{key:>26}: {value:.4g}")
    common.write_results(args.out or common.results_path(
        __file__, "import_emg2pose", common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()
