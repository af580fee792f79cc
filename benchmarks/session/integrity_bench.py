"""What the CRC checks cost: opening, checking the data CRC and copying a session, against a
bulk EMG read of the same file measured in the same run (best of N each).

The summary CRC is checked on every open, chunk CRCs on every chunk read, and the data CRC
on whole-file copies (`retarget`, `eval --write-predictions`); this prints each as a ratio to
`Session.emg()` so the figures carry across machines. Writes
benchmarks/results/session/integrity_bench.json.

    .venv/bin/python benchmarks/session/integrity_bench.py              # a 10-minute session
    .venv/bin/python benchmarks/session/integrity_bench.py --minutes 60

`--salvage` measures `doctor --recover` instead: a real synthetic session, retargeted (so it
holds labels), gets one flipped bit in the middle of each chunk in turn, as a finished file and
as a crash's partial (no summary); the recovery scan must keep every message outside the
damaged chunk and name exactly what it dropped. Writes
benchmarks/results/session/integrity_salvage.json.

    .venv/bin/python benchmarks/session/integrity_bench.py --salvage --seconds 120
"""

from __future__ import annotations

import json
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from session_io import CHANNELS, CHUNK_SAMPLES, EMG_RATE_HZ, make_emg  # noqa: E402

from dexemg_cli.session import Session, SessionWriter  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

best_s = common.best_s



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


def _real_session(folder: Path, seconds: float) -> Path:
    """`dexemg record` (synthetic operator) then `dexemg retarget`: every topic, with labels."""
    import subprocess

    raw, labelled = folder / "raw.mcap", folder / "labelled.mcap"
    for argv in (["record", "--duration", f"{seconds:g}s", "-o", str(raw)],
                 ["retarget", str(raw), "-o", str(labelled)]):
        subprocess.run([sys.executable, "-m", "dexemg_cli", *argv], check=True,
                       capture_output=True)
    return labelled


def _chunk_table(path: Path) -> list[tuple[int, int, dict[str, int]]]:
    """(start byte, length, topic → message count) per chunk, from the intact file's index."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        data = path.read_bytes()
    table = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        held = {}
        for cid, offset in ci.message_index_offsets.items():
            (length,) = struct.unpack_from("<I", data, offset + 11)
            held[summary.channels[cid].topic] = length // 16
        table.append((ci.chunk_start_offset, ci.chunk_length, held))
    return table


def salvage(seconds: float) -> dict:
    """Kept share of intact messages and exactness of the drop report, per damaged chunk."""
    from dexemg_cli.session.recover import scan

    with tempfile.TemporaryDirectory() as tmp:
        path = _real_session(Path(tmp), seconds)
        data = path.read_bytes()
        summary_start = struct.unpack_from("<Q", data, len(data) - 28)[0]
        table = _chunk_table(path)
        total = sum(sum(held.values()) for _, _, held in table)
        out: dict = {"seconds": seconds, "file_mb": len(data) / 1e6, "chunks": len(table),
                     "messages": total}
        for kind, cut in (("finished", len(data)), ("partial", summary_start)):
            shares, exact, times = [], 0, []
            for start, length, held in table:
                damaged = bytearray(data[:cut])
                damaged[start + length // 2] ^= 0x10
                bad = Path(tmp) / "bad.mcap"
                bad.write_bytes(bytes(damaged))
                t = time.perf_counter()
                result = scan(bad)
                times.append(time.perf_counter() - t)
                intact = total - sum(held.values())
                shares.append(result.contents.message_count / intact)
                reported = {}
                for d in result.dropped:
                    for cid, n in d.messages.items():
                        reported[result.contents.channels[cid].topic] = n
                exact += reported == held
            out[kind] = {"kept_share_of_intact_min": min(shares),
                         "kept_share_of_intact_mean": sum(shares) / len(shares),
                         "drop_report_exact": f"{exact}/{len(table)}",
                         "scan_s_median": sorted(times)[len(times) // 2]}
    return out


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "a 2-minute session, 3 repeats (--salvage: 30 s)")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--salvage", action="store_true",
                        help="measure doctor --recover around one damaged chunk instead")
    parser.add_argument("--seconds", type=float, default=120.0,
                        help="length of the real session --salvage damages")
    args = common.parse(parser, {"minutes": 2.0, "repeats": 3, "seconds": 30.0})
    variant = common.default_variant(args)
    if args.salvage:
        result = salvage(args.seconds)
        print(json.dumps(result, indent=2))
        common.write_results(common.results_path(__file__, "integrity_salvage", variant),
                             result, started)
        return
    result = run(args.minutes, args.repeats)
    for key, value in result.items():
        print(f"{key:32s} {value:.4f}")
    common.write_results(common.results_path(__file__, variant=variant), result, started)



if __name__ == "__main__":
    main()
