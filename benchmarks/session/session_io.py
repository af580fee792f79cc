"""Session I/O benchmark: write and read an hour of 8-channel 500 Hz EMG plus 100 Hz glove.

Prints write/read throughput, the ratio of `Session.emg()` to `np.load` of the same array from
`.npy` (measured in the same run, best of N), and the file size against the raw float32 bytes.
Targets: read ≥ 0.5× `.npy` speed, file ≤ 1.1× raw float32 bytes.

    .venv/bin/python benchmarks/session/session_io.py            # 1 hour
    .venv/bin/python benchmarks/session/session_io.py --minutes 5
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dexemg_cli.session import Session, SessionWriter

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

EMG_RATE_HZ = 500.0
CHANNELS = 8
GLOVE_RATE_HZ = 100.0
KEYPOINTS = 25
CHUNK_SAMPLES = 10  # 20 ms per message, as a device packet
LSB_UV = 0.6  # 12-bit quantisation step, as the armband delivers


def make_emg(n: int, rng: np.random.Generator) -> np.ndarray:
    """Band-limited, amplitude-modulated noise quantised to 12 bits: compresses like real EMG."""
    noise = rng.standard_normal((n, CHANNELS)).astype(np.float32)
    noise[1:] -= 0.6 * noise[:-1]
    envelope = 20 + 180 * (0.5 + 0.5 * np.sin(np.arange(n)[:, None] / 700.0 + np.arange(CHANNELS)))
    q = np.clip(np.round(noise * envelope / LSB_UV), -2048, 2047)
    return (q * LSB_UV).astype(np.float32)


def run(minutes: float, repeats: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    n = int(minutes * 60 * EMG_RATE_HZ)
    n_glove = int(minutes * 60 * GLOVE_RATE_HZ)
    emg = make_emg(n, rng)
    glove = (0.1 * rng.standard_normal((n_glove, KEYPOINTS, 3))).astype(np.float32)
    t0 = 1_700_000_000_000_000_000
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "hour.mcap"
        start = time.perf_counter()
        with SessionWriter(path, {"session_id": "bench", "emg_sample_rate_hz": EMG_RATE_HZ,
                                  "emg_channel_count": CHANNELS}) as w:
            glove_i = 0
            for i in range(0, n, CHUNK_SAMPLES):
                t_ns = t0 + round(i * 1e9 / EMG_RATE_HZ)
                w.write_emg(t_ns, emg[i : i + CHUNK_SAMPLES], EMG_RATE_HZ)
                while glove_i < n_glove and glove_i / GLOVE_RATE_HZ <= i / EMG_RATE_HZ:
                    w.write_keypoints(t0 + round(glove_i * 1e9 / GLOVE_RATE_HZ), glove[glove_i])
                    glove_i += 1
            for j in range(glove_i, n_glove):
                w.write_keypoints(t0 + round(j * 1e9 / GLOVE_RATE_HZ), glove[j])
        write_s = time.perf_counter() - start
        size = path.stat().st_size
        npy = Path(tmp) / "emg.npy"
        np.save(npy, emg)

        read_s, npy_s, read_nocrc_s = [], [], []
        for _ in range(repeats):
            start = time.perf_counter()
            arr = np.load(npy)
            npy_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            with Session(path) as s:
                _, samples = s.emg()
            read_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            with Session(path, validate_crcs=False) as s:
                s.emg()
            read_nocrc_s.append(time.perf_counter() - start)
        if not np.array_equal(samples, emg) or not np.array_equal(arr, emg):
            raise SystemExit("read-back mismatch")
        start = time.perf_counter()
        with Session(path) as s:
            kp = s.keypoints()
        glove_read_s = time.perf_counter() - start
        assert kp.positions_m.shape == glove.shape
    raw_bytes = emg.nbytes + glove.nbytes
    return {
        "minutes": minutes,
        "emg_samples": n,
        "glove_frames": n_glove,
        "write_s": write_s,
        "write_x_realtime": minutes * 60 / write_s,
        "file_mb": size / 1e6,
        "raw_float32_mb": raw_bytes / 1e6,
        "size_ratio": size / raw_bytes,
        "emg_read_s": min(read_s),
        "emg_read_nocrc_s": min(read_nocrc_s),
        "npy_load_s": min(npy_s),
        "emg_read_mb_s": emg.nbytes / 1e6 / min(read_s),
        "speed_vs_npy": min(npy_s) / min(read_s),
        "speed_vs_npy_nocrc": min(npy_s) / min(read_nocrc_s),
        "glove_read_s": glove_read_s,
    }


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "5 minutes, 2 repeats")
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = common.parse(parser, {"minutes": 5.0, "repeats": 2})
    r = run(args.minutes, args.repeats)
    print(f"session I/O, {r['minutes']:.0f} min of 8 ch × 500 Hz EMG + 25-point glove at 100 Hz")
    print(f"  write              {r['write_s']:8.2f} s   ({r['write_x_realtime']:.0f}× real time)")
    print(f"  file size          {r['file_mb']:8.1f} MB  ({r['size_ratio']:.2f}× raw float32 "
          f"{r['raw_float32_mb']:.1f} MB; target ≤ 1.10×)")
    print(f"  np.load(.npy)      {r['npy_load_s'] * 1e3:8.1f} ms")
    print(f"  Session.emg()      {r['emg_read_s'] * 1e3:8.1f} ms  ({r['emg_read_mb_s']:.0f} MB/s, "
          f"{r['speed_vs_npy']:.2f}× .npy speed; target ≥ 0.50×)")
    print(f"  … without CRC check{r['emg_read_nocrc_s'] * 1e3:8.1f} ms  "
          f"({r['speed_vs_npy_nocrc']:.2f}× .npy speed)")
    print(f"  Session.keypoints(){r['glove_read_s']:8.2f} s")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), r,
                         started)



if __name__ == "__main__":
    main()
