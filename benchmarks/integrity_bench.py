"""What the CRC checks cost: opening, checking the data CRC and copying a session, against a
bulk EMG read of the same file measured in the same run (best of N each).

The summary CRC is checked on every open, chunk CRCs on every chunk read, and the data CRC
on whole-file copies (`retarget`, `eval --write-predictions`); this prints each as a ratio to
`Session.emg()` so the figures carry across machines. Writes
benchmarks/results/integrity_bench.json.

    .venv/bin/python benchmarks/integrity_bench.py              # a 10-minute session
    .venv/bin/python benchmarks/integrity_bench.py --minutes 60
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from session_io import CHANNELS, CHUNK_SAMPLES, EMG_RATE_HZ, make_emg  # noqa: E402

from dexemg_cli.session import Session, SessionWriter  # noqa: E402


def best_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def write_s(path: Path, emg: np.ndarray, data_crcs: bool, repeats: int) -> float:
    """Best time to write the EMG as 20 ms messages through the mcap writer the session
    writer uses, with or without the data-section CRC."""
    from mcap.writer import CompressionType, Writer

    from dexemg_cli.session.encode import encode_emg_chunk

    payloads = [encode_emg_chunk(i, EMG_RATE_HZ, emg[i:i + CHUNK_SAMPLES], i)
                for i in range(0, len(emg), CHUNK_SAMPLES)]

    def write() -> None:
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD,
                       enable_data_crcs=data_crcs)
            w.start()
            sid = w.register_schema("x", "protobuf", b"")
            cid = w.register_channel("/emg/raw", "protobuf", sid)
            for i, data in enumerate(payloads):
                w.add_message(cid, i, data, i)
            w.finish()

    return best_s(write, repeats)


def run(minutes: float, repeats: int) -> dict[str, float]:
    n = int(minutes * 60 * EMG_RATE_HZ)
    emg = make_emg(n, np.random.default_rng(0))
    t0 = 1_700_000_000_000_000_000
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.mcap"
        with SessionWriter(path, {"session_id": "bench", "emg_sample_rate_hz": EMG_RATE_HZ,
                                  "emg_channel_count": CHANNELS}) as w:
            for i in range(0, n, CHUNK_SAMPLES):
                w.write_emg(t0 + round(i * 1e9 / EMG_RATE_HZ), emg[i:i + CHUNK_SAMPLES],
                            EMG_RATE_HZ)

        def read() -> None:
            with Session(path) as s:
                s.emg()

        def open_checked() -> None:
            Session(path).close()

        def open_unchecked() -> None:
            Session(path, validate_crcs=False).close()

        def data_crc() -> None:
            with Session(path) as s:
                s.check_data_crc()

        def copy() -> None:
            with Session(path) as s:
                for _ in s.iter_raw():
                    pass

        def copy_unchecked() -> None:
            with Session(path, validate_crcs=False) as s:
                for _ in s.iter_raw():
                    pass

        write_plain_s = write_s(Path(tmp) / "w.mcap", emg, False, repeats)
        write_crc_s = write_s(Path(tmp) / "w.mcap", emg, True, repeats)
        read_s = best_s(read, repeats)
        out = {
            "minutes": minutes, "file_mb": path.stat().st_size / 1e6,
            "emg_read_s": read_s,
            "write_without_data_crc_s": write_plain_s, "write_with_data_crc_s": write_crc_s,
            "open_checked_s": best_s(open_checked, repeats),
            "open_unchecked_s": best_s(open_unchecked, repeats),
            "data_crc_s": best_s(data_crc, repeats),
            "copy_checked_s": best_s(copy, max(1, repeats // 2)),
            "copy_unchecked_s": best_s(copy_unchecked, max(1, repeats // 2)),
        }
    out["data_crc_over_emg_read"] = out["data_crc_s"] / read_s
    out["write_data_crc_over_plain"] = write_crc_s / write_plain_s
    out["copy_checked_over_unchecked"] = out["copy_checked_s"] / out["copy_unchecked_s"]
    out["summary_crc_open_overhead_s"] = out["open_checked_s"] - out["open_unchecked_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    result = run(args.minutes, args.repeats)
    for key, value in result.items():
        print(f"{key:32s} {value:.4f}")
    out = Path(__file__).parent / "results" / "integrity_bench.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
