"""`dexemg teleop export`: TorchScript for window mode, kept only where it measurably helps.

Why window mode only: streaming already costs well under a millisecond per tick in eager
PyTorch, and its state (a dataclass of ring buffers and counters) does not trace. Window mode
re-runs the whole network on a fixed-size window every tick; with the window's start on the
feature grid there are only `feature_stride / samples_per_frame` distinct input shapes, so one
trace per phase covers steady state, with the Python per-op overhead of the LSTM loop gone.

The export is written beside the checkpoint (`CKPT.window.ts`), tagged with the checkpoint's
SHA-256; `load_window_export` swaps it in when `teleop --mode window` starts and the tag
matches. Shapes it does not cover (the first ticks of a run) fall back to eager PyTorch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import check_output_path, write_buffered

if TYPE_CHECKING:
    from dexemg_cli.model.network import EMG2Pose

_TAG = "dexemg_checkpoint_sha256"


def checkpoint_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def export_path(checkpoint: Path) -> Path:
    return Path(str(checkpoint) + ".window.ts")


def _phases(module: EMG2Pose) -> list[tuple[int, int]]:
    """(context_samples, input length) of every steady-state window WindowPredictor runs."""
    from dexemg_cli.model.inference import context_samples_for

    cfg = module.config
    tw, p = cfg.window_frames, cfg.samples_per_frame
    start = tw + 4 * cfg.frames_per_feature  # far enough that history is never padded
    out = []
    for f0 in range(start, start + cfg.frames_per_feature):
        ctx = context_samples_for(module, f0)
        out.append((ctx, ctx + tw * p))
    return out


class _Fixed(nn.Module):
    """The network at one (context, length), with the rest pose as θ₀, for tracing."""

    def __init__(self, module: nn.Module, context_samples: int) -> None:
        super().__init__()
        self.module = module
        self.context_samples = context_samples

    def forward(self, emg: torch.Tensor) -> torch.Tensor:
        return self.module(emg, context_samples=self.context_samples)


class _Dispatch(nn.Module):
    """One scripted file holding every phase's trace, selected by input length."""

    def __init__(self, traced: list[torch.jit.ScriptModule], lengths: list[int]) -> None:
        super().__init__()
        self.phases = nn.ModuleList(traced)
        self.lengths = lengths

    def forward(self, emg: torch.Tensor) -> torch.Tensor:
        n = emg.shape[-1]
        for i, phase in enumerate(self.phases):
            if self.lengths[i] == n:
                return phase(emg)
        raise RuntimeError("no traced phase for this window length")


class TracedWindowModule(nn.Module):
    """Drop-in for EMG2Pose in `WindowPredictor`: traced phases where they apply, else eager."""

    def __init__(self, eager: nn.Module, scripted: torch.jit.ScriptModule,
                 phases: list[tuple[int, int]]) -> None:
        super().__init__()
        self.eager = eager
        self.scripted = scripted
        self.config = eager.config
        self._phases = set(phases)

    def forward(self, emg: torch.Tensor, theta0: torch.Tensor | None = None,
                context_samples: int = 0, with_effort: bool = False):
        if with_effort:  # the traces hold the poses only; effort models run eager
            return self.eager(emg, theta0=theta0, context_samples=context_samples,
                              with_effort=True)
        if theta0 is None and (context_samples, emg.shape[-1]) in self._phases:
            return self.scripted(emg)
        return self.eager(emg, theta0=theta0, context_samples=context_samples)


def trace_window(module: EMG2Pose) -> tuple[torch.jit.ScriptModule, list[tuple[int, int]]]:
    """Trace every steady-state phase; checks each trace against eager on random input."""
    phases = _phases(module)
    cfg = module.config
    traced = []
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad(), warnings.catch_warnings():
        # torch.jit is deprecated in favour of torch.compile, which needs a C++ toolchain at
        # run time; TorchScript still runs everywhere, so it is what this export uses.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        for ctx, length in phases:
            example = torch.randn(1, cfg.channels, length, generator=gen)
            t = torch.jit.trace(_Fixed(module, ctx).eval(), (example,), check_trace=False)
            probe = torch.randn(1, cfg.channels, length, generator=gen)
            err = float((t(probe) - module(probe, context_samples=ctx)).abs().max())
            if not err < 1e-4:
                raise DexemgError(f"the traced window differs from eager by {err:.2e} rad; "
                                  "this model cannot be exported")
            traced.append(t)
        scripted = torch.jit.script(_Dispatch(traced, [length for _, length in phases]))
        scripted = torch.jit.freeze(scripted.eval())
    return scripted, phases


def _time_ms(fn, inputs: list[torch.Tensor], ticks: int) -> tuple[float, float]:
    with torch.inference_mode():
        for x in inputs[:10]:
            fn(x)
        times = np.empty(ticks)
        for i in range(ticks):
            x = inputs[i % len(inputs)]
            t0 = time.perf_counter_ns()
            fn(x)
            times[i] = (time.perf_counter_ns() - t0) / 1e6
    return float(np.median(times)), float(np.percentile(times, 99))


@dataclass(frozen=True)
class ExportResult:
    timings_ms: dict[str, tuple[float, float]]  # variant → (p50, p99) per window update
    path: Path | None  # written file, None when not worth keeping
    message: str


def export_checkpoint(checkpoint: Path, out: Path | None = None, force: bool = False,
                      ticks: int = 500, keep_slower: bool = False,
                      min_speedup: float = 1.1) -> ExportResult:
    """Trace, verify, time eager vs traced on this machine; write only if ≥ `min_speedup`."""
    from dexemg_cli.model import EMG2Pose, load_checkpoint
    from dexemg_cli.teleop.loop import choose_threads

    out = Path(out) if out is not None else export_path(checkpoint)
    check_output_path(out, force)  # before the minute of tracing and timing
    ckpt = load_checkpoint(checkpoint)
    if ckpt.kind != "emg2pose" or ckpt.module is None:
        raise DexemgError(f"{checkpoint} is a {ckpt.kind!r} baseline; only EMG2Pose networks "
                          "have anything to export")
    if ticks < 20:
        raise DexemgError("--ticks must be at least 20")
    choose_threads(0)
    module = ckpt.module
    assert isinstance(module, EMG2Pose)  # what load_checkpoint builds for kind "emg2pose"
    scripted, phases = trace_window(module)
    gen = torch.Generator().manual_seed(1)
    inputs = [torch.randn(1, ckpt.config.channels, length, generator=gen) for _, length in phases]
    ctx_of = {length: ctx for ctx, length in phases}
    eager = _time_ms(lambda x: module(x, context_samples=ctx_of[x.shape[-1]]), inputs, ticks)
    traced = _time_ms(scripted, inputs, ticks)
    timings = {"eager (window)": eager, "TorchScript (window)": traced}
    speedup = eager[0] / traced[0]
    if speedup < min_speedup and not keep_slower:
        return ExportResult(timings, None, f"TorchScript is {speedup:.2f}× eager here (below "
                            f"{min_speedup:.2f}×); nothing written (--keep-slower to write "
                            "it anyway)")
    extra = {_TAG: checkpoint_sha256(checkpoint),
             "phases": ";".join(f"{c},{n}" for c, n in phases)}

    def fill(buffer) -> None:
        # Into memory, then to disk: torch.jit.save aborts the process on a full disk.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.save(scripted, buffer, _extra_files=extra)

    write_buffered(out, fill, force)
    used = ("teleop --mode window uses it automatically" if out == export_path(checkpoint)
            else f"teleop uses it only as {export_path(checkpoint).name} beside the checkpoint")
    return ExportResult(timings, out, f"wrote {out} ({speedup:.2f}× eager); {used}")


def _read_tag(path: Path) -> str | None:
    """The checkpoint hash an export was made from, read from its archive without loading
    it, so a foreign or damaged file never reaches the TorchScript loader. None if absent."""
    try:
        with zipfile.ZipFile(path) as archive:
            name = next((n for n in archive.namelist() if n.endswith(f"/extra/{_TAG}")), None)
            return None if name is None else archive.read(name).decode()
    except (zipfile.BadZipFile, OSError, UnicodeDecodeError, EOFError):
        return None


def load_window_export(checkpoint: Path, ckpt):
    """`ckpt` with its network swapped for the traced export when one matches, else as is."""
    path = export_path(checkpoint)
    if not path.exists() or ckpt.module is None:
        return ckpt, False
    redo = f"re-run `dexemg teleop export {checkpoint} --force` or delete it"
    if _read_tag(path) != checkpoint_sha256(checkpoint):
        raise DexemgError(f"{path} was exported from a different checkpoint; {redo}")
    extra = {_TAG: "", "phases": ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            scripted = torch.jit.load(str(path), _extra_files=extra)
        extra = {k: v.decode() if isinstance(v, bytes) else v for k, v in extra.items()}
        phases = [tuple(int(v) for v in p.split(",")) for p in extra["phases"].split(";")]
    except (RuntimeError, ValueError, UnicodeDecodeError) as exc:
        raise DexemgError(f"{path} is a damaged export ({type(exc).__name__}); {redo}") from None
    wrapped = TracedWindowModule(ckpt.module, scripted, phases)  # type: ignore[arg-type]
    return dataclasses.replace(ckpt, module=wrapped), True
