"""Synthetic-operator and recording benchmark.

Figures (issue: `dexemg record`):
- generation speed: seconds of session synthesised per second of wall time on one core
  (target ≥ 100×), `measure_generation_speed()`; physiology v1 against v2 in one run,
  `measure_version_speed()` (`--only versions`); and the synthetic EMG's physiological
  statistics (median frequency, measured EMG lead over torque, neighbour crosstalk),
  `measure_physiology()`;
- LSL end-to-end sample loss: a separate process pushes 500 Hz × 8-channel EMG (a sample
  counter in the values) through a real LSL outlet on loopback for 60 s; the recorder writes
  it to an MCAP session; the session is read back and every counter accounted for (target 0
  lost), `measure_lsl_loss()`. Also reports how far the recorded host timestamps sit from the
  sender's own wall clock (clock mapping + push jitter).

    .venv/bin/python benchmarks/record/synth_bench.py            # full (60 s LSL run)
    .venv/bin/python benchmarks/record/synth_bench.py --quick    # 10 s LSL run
    .venv/bin/python benchmarks/record/synth_bench.py --only lsl
"""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

LSL_RATE_HZ = 500
LSL_CHANNELS = 8


# ----------------------------------------------------------------------- LSL sample loss
def _lsl_sender(source_id: str, seconds: float, start_at: float, pushed, wall0) -> None:
    """Outlet process: push counter-valued samples in real time, in 10-sample chunks."""
    import pylsl

    info = pylsl.StreamInfo("BenchEMG", "EMG", LSL_CHANNELS, LSL_RATE_HZ, "float32", source_id)
    outlet = pylsl.StreamOutlet(info, chunk_size=10)
    while time.time() < start_at:
        time.sleep(0.001)
    t0 = time.monotonic()
    wall0.value = time.time()
    sent = 0
    total = int(seconds * LSL_RATE_HZ)
    chans = np.arange(LSL_CHANNELS, dtype=np.float64)
    while sent < total:
        due = min(total, int((time.monotonic() - t0) * LSL_RATE_HZ))
        if due > sent:
            idx = np.arange(sent, due, dtype=np.float64)
            outlet.push_chunk((idx[:, None] * LSL_CHANNELS + chans).astype(np.float32))
            sent = due
            pushed.value = sent
        time.sleep(0.002)
    time.sleep(1.0)  # keep the outlet alive while the inlet drains


def measure_lsl_loss(duration_s: float = 60.0) -> dict[str, float]:
    """Record `duration_s` of loopback LSL EMG and count samples that did not reach the file."""
    from dexemg_cli.devices.recorder import device_metadata, open_sources, record_session
    from dexemg_cli.session import Session

    source_id = f"bench-{uuid.uuid4().hex}"
    ctx = mp.get_context("spawn")
    pushed, wall0 = ctx.Value("q", 0), ctx.Value("d", 0.0)
    start_at = time.time() + 3.0  # the inlet resolves the stream before the first sample
    sender = ctx.Process(target=_lsl_sender,
                         args=(source_id, duration_s, start_at, pushed, wall0), daemon=True)
    sender.start()
    try:
        specs = {"emg": f"lsl:source_id={source_id}"}
        sources = open_sources(specs, emg={"resolve_timeout_s": 10.0})
        meta = device_metadata(specs, sources, subject_id="bench", session_id="lsl-loss")
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "lsl.mcap"
            wait_s = max(0.0, start_at - time.time())
            final = record_session(path, sources, meta, duration_s=wait_s + duration_s + 1.0)
            t_ns, samples = Session(path).emg()
    finally:
        sender.join(timeout=10)
    counters = np.round(samples[:, 0] / LSL_CHANNELS).astype(np.int64)
    expected = int(pushed.value)
    unique = np.unique(counters)
    channel_ok = bool(np.all(samples - samples[:, :1] == np.arange(LSL_CHANNELS)))
    ideal_s = wall0.value + counters / LSL_RATE_HZ
    stamp_error_ms = (t_ns / 1e9 - ideal_s) * 1e3
    emg = next(s for s in final.streams if s.name == "emg")
    return {
        "lsl_duration_s": duration_s,
        "lsl_samples_pushed": expected,
        "lsl_samples_recorded": int(len(counters)),
        "lsl_samples_lost": int(expected - np.isin(np.arange(expected), unique).sum()),
        "lsl_duplicates": int(len(counters) - len(unique)),
        "lsl_out_of_order": int(np.sum(np.diff(counters) < 0)),
        "lsl_channels_intact": channel_ok,
        "lsl_recorder_dropped": int(emg.dropped_samples),
        "lsl_stamp_error_median_ms": float(np.median(stamp_error_ms)),
        "lsl_stamp_error_p99_abs_ms": float(np.percentile(np.abs(stamp_error_ms), 99)),
    }


# ------------------------------------------------------------------ generation speed
_ONE_THREAD = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _one_core() -> None:
    """Pin this process to one CPU (BLAS threads are limited by `_spawn_one_core`)."""
    import os

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})


def _spawn_one_core(target, args):
    """Start `target` in a fresh process whose BLAS is single-threaded from its first import."""
    import os

    saved = {v: os.environ.get(v) for v in _ONE_THREAD}
    os.environ.update({v: "1" for v in _ONE_THREAD})
    try:
        proc = mp.get_context("spawn").Process(target=target, args=args)
        proc.start()
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old
    return proc


def _synthesis_s(cfg) -> tuple[float, float]:
    """Wall and CPU seconds to synthesise the whole of `cfg` in generation-sized blocks (the
    engine alone, no writer)."""
    from dexemg_cli.synth.engine import SynthEngine
    from dexemg_cli.synth.generate import BLOCK_S

    t0, c0 = time.perf_counter(), time.process_time()
    engine = SynthEngine(cfg)
    block = round(BLOCK_S * cfg.emg_rate_hz)
    total = round(cfg.duration_s * cfg.emg_rate_hz)
    while engine.samples_done < total:
        engine.next_block(min(block, total - engine.samples_done))
    return time.perf_counter() - t0, time.process_time() - c0


def _speed_v2_worker(seconds: float, queue) -> None:
    """Physiology v1 and v2 synthesis speed in one process, interleaved, so both see the same
    machine load (this shared machine's load varies by minutes)."""
    _one_core()
    import os

    from dexemg_cli.synth import SynthConfig
    from dexemg_cli.synth.engine import SynthEngine

    out: dict[str, float] = {}
    for version in ("v1", "v2"):  # warm imports and caches
        SynthEngine(SynthConfig(duration_s=2.0, physiology=version)).next_block(1000)
    for _ in range(2):
        for version in ("v1", "v2"):
            cfg = SynthConfig(duration_s=seconds, protocol=("grasp", "rotate", "free", "rest"),
                              physiology=version)
            wall, cpu = _synthesis_s(cfg)
            for key, value in ((f"synth_{version}_speed_x_realtime", seconds / wall),
                               (f"synth_{version}_speed_x_realtime_cpu_time", seconds / cpu)):
                out[key] = max(out.get(key, 0.0), value)  # the less disturbed of two runs
    out["synth_versions_seconds_generated"] = seconds
    out["synth_versions_load_average_1min"] = os.getloadavg()[0]
    queue.put(out)


def measure_version_speed(quick: bool = False) -> dict[str, float]:
    """Seconds of session per second on one core for physiology v1 and v2 (synthesis only)."""
    queue = mp.get_context("spawn").Queue()
    proc = _spawn_one_core(_speed_v2_worker, (60.0 if quick else 180.0, queue))
    result = queue.get(timeout=900)
    proc.join()
    return result


def _speed_worker(seconds: float, queue) -> None:
    _one_core()
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata
    from dexemg_cli.synth.engine import SynthEngine

    cfg = SynthConfig(duration_s=seconds, protocol=("grasp", "rotate", "free", "rest"))
    SynthEngine(SynthConfig(duration_s=2.0)).next_block(1000)  # warm imports and caches
    import os

    wall, cpu = _synthesis_s(cfg)
    # wall-clock speed is what a user waits; CPU-time speed is the one-core throughput when
    # other processes share the core (load average recorded alongside).
    out = {"synth_seconds_generated": seconds, "synth_speed_x_realtime": seconds / wall,
           "synth_speed_x_realtime_cpu_time": seconds / cpu,
           "synth_load_average_1min": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        for compact in (True, False):
            path = Path(tmp) / f"s{int(compact)}.mcap"
            t0, c0 = time.perf_counter(), time.process_time()
            with SessionWriter(path, metadata=session_metadata(cfg), compact=compact) as w:
                generate(cfg, w)
            key = "to_mcap" if compact else "to_mcap_uncompacted"
            out[f"synth_{key}_speed_x_realtime"] = seconds / (time.perf_counter() - t0)
            out[f"synth_{key}_speed_x_realtime_cpu_time"] = seconds / (time.process_time() - c0)
            if compact:
                out["synth_mcap_mb_per_min"] = path.stat().st_size / 1e6 / (seconds / 60.0)
    queue.put(out)


def measure_generation_speed(quick: bool = False) -> dict[str, float]:
    """Seconds of session per wall second on one core: synthesis alone and written to MCAP.

    Runs in a fresh process pinned to one CPU with single-threaded BLAS, so the figure is a
    one-core figure on any machine. "to_mcap" includes the SessionWriter's serialisation and
    its compaction on close; "uncompacted" skips the compaction pass.
    """
    queue = mp.get_context("spawn").Queue()
    proc = _spawn_one_core(_speed_worker, (60.0 if quick else 300.0, queue))
    result = queue.get(timeout=600)
    proc.join()
    return result


def _physiology_worker(queue, version: str = "v1") -> None:
    _one_core()
    from scipy import signal

    from dexemg_cli.synth import SynthConfig
    from dexemg_cli.synth.engine import SynthEngine

    fs = 500.0
    mdf, leads, delays, neighbours, opposite = [], [], [], [], []
    for user in range(4):
        engine = SynthEngine(SynthConfig(user=user, session=1, protocol=("grasp",),
                                         physiology=version))
        b = engine.next_block(int(40 * fs))
        held = np.zeros(len(b.emg_t_ns), bool)
        for start, end, seg in engine.segments(int(b.emg_t_ns[-1]) + 1):
            if seg.phase in ("lift", "transport"):
                held |= (b.emg_t_ns >= start) & (b.emg_t_ns < end)
        x = b.emg_uV.astype(float)
        f, p = signal.welch(x[held], fs=fs, nperseg=256, axis=0)
        c = np.cumsum(p, axis=0)
        mdf.extend(f[np.argmax(c >= c[-1] / 2, axis=0)])
        r = np.corrcoef(x[held].T)
        neighbours.append(np.mean([r[i, (i + 1) % 8] for i in range(8)]))
        opposite.append(np.mean([r[i, (i + 4) % 8] for i in range(8)]))
        bb, aa = signal.butter(2, 4.0, fs=fs)
        env = signal.filtfilt(bb, aa, np.abs(x), axis=0).sum(axis=1)
        torque = np.maximum(b.torque_nm, 0.0).sum(axis=1)
        env, torque = env - env.mean(), torque - torque.mean()
        m = len(env) - 200
        cc = [np.dot(env[100 - k:100 - k + m], torque[100:100 + m]) for k in range(100)]
        leads.append(int(np.argmax(cc)) / fs)
        delays.append(engine.delay_s)
    tag = "" if version == "v1" else f"_{version}"
    queue.put({f"{k}{tag}": v for k, v in {
        "emg_median_frequency_hz_min": float(np.min(mdf)),
        "emg_median_frequency_hz_median": float(np.median(mdf)),
        "emg_median_frequency_hz_max": float(np.max(mdf)),
        "emd_configured_ms_mean": 1e3 * float(np.mean(delays)),
        "emd_measured_emg_lead_ms_mean": 1e3 * float(np.mean(leads)),
        "crosstalk_corr_neighbours": float(np.mean(neighbours)),
        "crosstalk_corr_opposite": float(np.mean(opposite)),
    }.items()})


def measure_physiology() -> dict[str, float]:
    """Spectrum, delay and crosstalk statistics of synthetic EMG (4 users, grasp blocks), for
    physiology v1 (keys as before) and v2 (keys ending in _v2)."""
    out: dict[str, float] = {}
    for version in ("v1", "v2"):
        queue = mp.get_context("spawn").Queue()
        proc = _spawn_one_core(_physiology_worker, (queue, version))
        out.update(queue.get(timeout=600))
        proc.join()
    return out


# ---------------------------------------------------------------------------- main
def _measurements(quick: bool) -> dict[str, object]:
    """name → zero-argument callable; each owner registers theirs here."""
    out: dict[str, object] = {
        "lsl": lambda: measure_lsl_loss(10.0 if quick else 60.0),
    }
    speed = globals().get("measure_generation_speed")
    if callable(speed):
        out["speed"] = lambda: speed(quick=quick)
    out["versions"] = lambda: measure_version_speed(quick=quick)
    physiology = globals().get("measure_physiology")
    if callable(physiology):
        out["physiology"] = physiology
    return out


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "short runs (LSL: 10 s)")
    parser.add_argument("--only", choices=("lsl", "speed", "versions", "physiology"),
                        help="run one measurement")
    args = common.parse(parser)
    out = common.results_path(__file__, variant=common.default_variant(args))
    # --only updates one measurement in the stored file; the others stay as they were
    results: dict = json.loads(out.read_text()) if out.exists() else {}
    for name, run in _measurements(args.quick).items():
        if args.only and name != args.only:
            continue
        results.update(run())  # type: ignore[operator]
    results["quick"] = args.quick
    results.pop("provenance", None)
    common.write_results(out, results, started)
    width = max(len(k) for k in results)
    print(f"{'measure':<{width}}  value")
    for key, value in results.items():
        shown = f"{value:.3f}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {shown}")



if __name__ == "__main__":
    main()
