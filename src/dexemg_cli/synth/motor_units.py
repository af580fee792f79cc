"""Motor-unit pools: recruitment, rate coding, spike trains and summed MUAP trains per muscle.

Each muscle is a pool of ~100–120 motor units (Fuglevand et al. 1993): recruitment thresholds
spread exponentially over a range of 30, the last unit recruited at ~50 % of maximal drive in
small muscles and ~80 % in large ones (Kukulka & Clamann 1981; De Luca & Hostage 2010);
firing rates from 8 Hz at recruitment to a peak of 35 Hz (early units) down to 25 Hz (late
units, the "onion skin" order); inter-spike intervals with near-Gaussian jitter of CV 0.1–0.2.
Twitch forces span a range of 100 and contraction times a range of 3 (small units slow), with a
sigmoidal force–frequency relation, so the pool's force is a non-linear function of its drive;
the generator inverts that relation, so a muscle asked for a force fraction receives the drive
that produces it. MUAPs are Hermite–Rodriguez waveforms (first and second order mixed per
unit; Lo Conte et al. 1994) whose amplitude grows with unit size and whose width grows with
depth (the tissue acts as a low-pass filter) and with fatigue (conduction velocity falls).

Cheap, vectorised formulation: the drive is held over 20 ms control steps on a global grid;
each unit integrates its rate into a phase and fires when the phase crosses its next jittered
threshold, found for all units at once with one `searchsorted`; the jitter of the k-th spike of
unit u is a counter-based hash of (seed, u, k), so spike trains do not depend on how the
session is cut into blocks; MUAPs are placed at sub-sample spike times by evaluating the
analytic waveform, and their tails carry into the next block.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

UNITS_SMALL, UNITS_LARGE = 100, 120
RECRUITMENT_RANGE = 30.0
TWITCH_RANGE = 100.0
MIN_RATE_HZ = 8.0
PEAK_RATE_FIRST_HZ, PEAK_RATE_LAST_HZ = 35.0, 25.0
CONTRACTION_TIME_S = (0.090, 0.030)  # first (small, slow) → last (large, fast) unit
CONTROL_STEP_S = 0.020  # drive held per step: shorter than any inter-spike interval (≥ 28 ms)
MUAP_HALF_SPAN = 2.5  # MUAP waveform kept within ±2.5 widths of its centre (tail < 0.2 %)
MUAP_SIZE_EXPONENT = (1.0, 1.4)  # MUAP amplitude ∝ twitch force^γ: small, large muscles
_QUANTUM_INV = float(2**20)
_QUANTUM = 1.0 / _QUANTUM_INV
_MASK64 = np.uint64(0xFFFFFFFFFFFFFFFF)


@dataclass(frozen=True)
class PoolLayout:
    """Every unit of every muscle, flattened; arrays are (U,) unless noted.

    muscle: owning muscle index; threshold: drive at recruitment (fraction of maximal drive);
    peak_rate_hz; slope_hz: rate gain per unit of drive above threshold; muap_uV: peak MUAP
    amplitude before the electrode gains; width_s: Hermite–Rodriguez scale λ; mix2: share of
    the second-order (triphasic) waveform; polarity: ±1; drive_grid (G,) and force_grid (M, G):
    the steady-state pool force (fraction of maximal) at each drive, for the inversion.
    """

    muscle: np.ndarray
    threshold: np.ndarray
    peak_rate_hz: np.ndarray
    slope_hz: np.ndarray
    muap_uV: np.ndarray
    width_s: np.ndarray
    mix2: np.ndarray
    polarity: np.ndarray
    isi_cv: float
    drive_grid: np.ndarray
    force_grid: np.ndarray

    @property
    def n_units(self) -> int:
        return len(self.muscle)


def rates_hz(drive: np.ndarray, layout: PoolLayout,
             units: np.ndarray | slice = slice(None)) -> np.ndarray:
    """Firing rate (…, U) of every unit (or of `units`) for muscle drives (…, M) in [0, 1]."""
    e = drive[..., layout.muscle[units]]
    above = e - layout.threshold[units]
    rate = np.minimum(MIN_RATE_HZ + layout.slope_hz[units] * above, layout.peak_rate_hz[units])
    return np.where(above >= 0.0, rate, 0.0)


def _force_frequency(rate_hz: np.ndarray, contraction_s: np.ndarray) -> np.ndarray:
    """Fraction of tetanic force at a firing rate: sigmoidal, half force at 1/(π·T)."""
    x = rate_hz * np.pi * contraction_s
    return x * x / (1.0 + x * x)


def build_layout(large: np.ndarray, depth_mm: np.ndarray, rng: np.random.Generator,
                 isi_cv: float) -> PoolLayout:
    """Pools for M muscles. large (M,) bool: recruitment ends at 80 % (else 50 %) of drive;
    depth_mm (M,): centre depth incl. fat (deeper → wider MUAPs)."""
    muscle, thr, peak, slope, amp, width, mix2, pol, twitch, t_c = ([] for _ in range(10))
    for m, (is_large, depth) in enumerate(zip(large, depth_mm, strict=True)):
        n = UNITS_LARGE if is_large else UNITS_SMALL
        frac = np.arange(n) / (n - 1)
        end = 0.8 if is_large else 0.5
        r = end * RECRUITMENT_RANGE ** (frac - 1.0)
        pk = PEAK_RATE_FIRST_HZ + (PEAK_RATE_LAST_HZ - PEAK_RATE_FIRST_HZ) * frac
        muscle.append(np.full(n, m))
        thr.append(r)
        peak.append(pk)
        slope.append((pk - MIN_RATE_HZ) / np.maximum(1.0 - r, 0.05))
        p = TWITCH_RANGE ** frac
        twitch.append(p / p.sum())
        t_c.append(CONTRACTION_TIME_S[0] * (CONTRACTION_TIME_S[1] / CONTRACTION_TIME_S[0]) ** frac)
        # MUAP amplitude grows with the unit's fibre count (∝ twitch force, exponent 1); the
        # large late units of big muscles also have wide territories that reach the skin
        # (exponent 1.4: the one value set to reproduce the published amplitude–force
        # curvature). Per-unit spread: territories lie at different depths in the muscle.
        gamma = MUAP_SIZE_EXPONENT[1] if is_large else MUAP_SIZE_EXPONENT[0]
        amp.append(p**gamma * np.exp(rng.normal(0.0, 0.3, n)))
        # tissue low-pass: λ ≈ 2 ms near the skin (MUAP phases of a few ms, total duration
        # ~10–15 ms), +4 % per mm of depth beyond 10 mm
        lam = 2.0e-3 * (1.0 + 0.04 * max(depth - 10.0, 0.0)) * rng.uniform(0.85, 1.2, n)
        width.append(lam)
        mix2.append(rng.uniform(0.0, 0.6, n))
        pol.append(rng.choice((-1.0, 1.0), n))
    layout_m = np.concatenate(muscle)
    thr_a, peak_a, slope_a = map(np.concatenate, (thr, peak, slope))
    drive_grid = np.linspace(0.0, 1.0, 201)
    m_count = len(large)
    force_grid = np.zeros((m_count, len(drive_grid)))
    for m in range(m_count):
        sel = layout_m == m
        e = drive_grid[:, None]
        above = e - thr_a[sel]
        rate = np.where(above >= 0,
                        np.minimum(MIN_RATE_HZ + slope_a[sel] * above, peak_a[sel]), 0.0)
        f = (twitch[m] * _force_frequency(rate, t_c[m])).sum(axis=1)
        force_grid[m] = f / f[-1]
    amp_a = np.concatenate(amp)
    # normalise each pool: RMS of the summed train at full drive ∝ 1 (scaled by the muscle's
    # MVC amplitude later). Incoherent sum: RMS² ≈ Σ rate · energy of one MUAP.
    width_a, mix2_a = np.concatenate(width), np.concatenate(mix2)
    z = np.linspace(0.0, 2 * MUAP_HALF_SPAN, 801)
    shape = hermite_muap(z[None, :], np.ones((1, 1)), mix2_a[:, None])
    energy = amp_a**2 * width_a * (shape**2).sum(axis=1) * (z[1] - z[0])  # ∫ MUAP² dt
    full = np.zeros(m_count)
    np.add.at(full, layout_m, peak_a * energy)
    amp_a = amp_a / np.sqrt(full[layout_m])
    return PoolLayout(layout_m, thr_a, peak_a, slope_a, amp_a, width_a, mix2_a,
                      np.concatenate(pol), isi_cv, drive_grid, force_grid)


def drive_for_force(force_frac: np.ndarray, layout: PoolLayout) -> np.ndarray:
    """Neural drive (n, M) that makes each pool produce the force fraction (n, M) asked for."""
    out = np.empty_like(force_frac)
    for m in range(force_frac.shape[1]):
        out[:, m] = np.interp(force_frac[:, m], layout.force_grid[m], layout.drive_grid)
    return out


def _hash_normal(seed: int, unit: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Near-Gaussian draws (mean 0, SD 1, within ±3.5), a pure function of (seed, unit, spike
    number): a splitmix64 hash split into four 16-bit uniforms, summed (Irwin–Hall)."""
    with np.errstate(over="ignore"):
        x = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)
             + (unit.astype(np.uint64) << np.uint64(40)) + k.astype(np.uint64)) & _MASK64
        x = (x + np.uint64(0x9E3779B97F4A7C15)) & _MASK64
        x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & _MASK64
        x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & _MASK64
        x = x ^ (x >> np.uint64(31))
    low = np.uint64(0xFFFF)
    total = ((x & low) + ((x >> np.uint64(16)) & low) + ((x >> np.uint64(32)) & low)
             + (x >> np.uint64(48))).astype(np.float64)
    return ((total + 2.0) * (1.0 / 65536.0) - 2.0) * np.sqrt(3.0)


def hermite_muap(t_s: np.ndarray, width_s: np.ndarray, mix2: np.ndarray) -> np.ndarray:
    """Causal MUAP waveform (unit peak scale) at times t_s after the spike (onset at 0)."""
    z = (t_s - MUAP_HALF_SPAN * width_s) / width_s
    g = np.exp(-z * z)
    hr1 = 2.33 * z * g  # peak ≈ 1
    hr2 = (1.0 - 2.0 * z * z) * g
    return (1.0 - mix2) * hr1 + mix2 * hr2


class MotorUnitSpikes:
    """Stateful spike trains and MUAP sums of every pool, block by block."""

    def __init__(self, layout: PoolLayout, rate_hz: float, seed: int) -> None:
        self.layout, self.rate_hz, self.seed = layout, rate_hz, seed
        self.step = max(1, round(CONTROL_STEP_S * rate_hz))
        u = layout.n_units
        self._phase = np.zeros(u)  # operational time (spikes' worth) since the session start
        self._k = np.zeros(u, dtype=np.int64)  # spikes fired so far
        # absolute phase of each unit's next spike
        self._next = 1.0 + layout.isi_cv * np.clip(
            _hash_normal(seed, np.arange(u), self._k), -2.5, 2.5)
        self._step_drive: np.ndarray | None = None  # drive held in the current control step
        self._step_start = 0  # sample where that step began
        self._pending_t = np.zeros(0)  # spikes computed beyond the last block (sample time)
        self._pending_u = np.zeros(0, dtype=np.int64)
        self._pending_fat = np.zeros(0)
        bounds = np.flatnonzero(np.diff(layout.muscle)) + 1
        edges = np.concatenate([[0], bounds, [layout.n_units]])
        self._pool_ranges = list(zip(edges[:-1], edges[1:], strict=True))
        # samples each unit's MUAP spans (± MUAP_HALF_SPAN widths about its centre, at the
        # widest fatigue widening 1/(1 − 0.25)), in a few length classes
        need = np.ceil(2 * MUAP_HALF_SPAN / 0.75 * layout.width_s * rate_hz).astype(np.int64) + 2
        self._muap_len = int(need.max())
        classes = np.unique(np.minimum(-(-need // 4) * 4, self._muap_len))
        self._unit_len = classes[np.searchsorted(classes, need)]
        self._tail = np.zeros((self._muap_len, int(layout.muscle.max()) + 1))
        self.spike_count = 0

    def block(self, i0: int, drive: np.ndarray, widening: np.ndarray) -> np.ndarray:
        """Summed MUAP trains (n, M) for samples i0 … i0+n−1.

        drive: (n, M) neural drive in [0, 1]; widening: (n, M) MUAP width factor ≥ 1 (fatigue).
        """
        n, m = drive.shape
        i1 = i0 + n
        # control steps starting inside this block take their drive from their first sample
        first = -(-i0 // self.step) * self.step
        starts = np.arange(first, i1, self.step)
        t_spk, u_spk, f_spk = [self._pending_t], [self._pending_u], [self._pending_fat]
        if len(starts):
            held = drive[starts - i0]  # (S, M)
            wid = widening[starts - i0]
            # the step already running at i0 (begun in an earlier block) is complete: its
            # spikes were computed then. Steps here: [s, s + step).
            t, u, step_idx = self._fire(starts, held)
            t_spk.append(t)
            u_spk.append(u)
            f_spk.append(wid[step_idx, self.layout.muscle[u]])
        t_all, u_all, f_all = (np.concatenate(parts) for parts in (t_spk, u_spk, f_spk))
        now = t_all < i1
        self._pending_t, self._pending_u, self._pending_fat = (
            t_all[~now], u_all[~now], f_all[~now])
        return self._muaps(i0, n, m, t_all[now], u_all[now], f_all[now])

    def _fire(self, starts: np.ndarray, held: np.ndarray):
        """Spike times (sample units, float), units and control-step index of every spike over
        the control steps `starts` (each `step` samples long, drive `held` (S, M)).

        Every sum runs in the same order whatever the block boundaries (phases and thresholds
        are accumulated sequentially from the carried state), so blocks cut anywhere give the
        same spikes.
        """
        lay = self.layout
        dt = self.step / self.rate_hz
        # only units recruited at some step can fire (the others' phase stays put exactly);
        # thresholds rise within each pool, so those are the first units of each pool
        top = held.max(axis=0)
        n_live = np.array([np.searchsorted(lay.threshold[a:b], top[m], side="right")
                           for m, (a, b) in enumerate(self._pool_ranges)])
        empty = np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        if n_live.sum() == 0:
            return empty
        live = np.concatenate([np.arange(a, a + k)
                               for (a, _), k in zip(self._pool_ranges, n_live, strict=True)])
        # unit-major layout (L, S): each unit's steps contiguous
        above = (np.repeat(held.T.astype(np.float32), n_live, axis=0)
                 - lay.threshold[live].astype(np.float32)[:, None])
        inc = np.minimum(above * lay.slope_hz[live].astype(np.float32)[:, None] + MIN_RATE_HZ,
                         lay.peak_rate_hz[live].astype(np.float32)[:, None])
        inc[above < 0.0] = 0.0
        inc *= np.float32(dt)  # phase gained per step
        cum = np.cumsum(np.hstack([self._phase[live][:, None], inc]), axis=1,
                        dtype=np.float64)  # (L, S+1), summed in order from the carried phase
        self._phase[live] = cum[:, -1]
        end = self._phase
        # every threshold up to the end phase fires. Candidates per unit: about Δphase/(1 − cv)
        # + 1 (intervals average 1); a unit that fires all of its candidates may have more,
        # so it gets another round
        fired_u, fired_thr = [], []
        todo = np.flatnonzero(end >= self._next)
        while len(todo):
            room = end[todo] - self._next[todo]
            count = np.floor(room / (1.0 - lay.isi_cv)).astype(np.int64) + 1
            width = int(count.max())
            k = self._k[todo][:, None] + np.arange(width)  # spike numbers (A, W)
            z = np.clip(_hash_normal(self.seed, np.repeat(todo[:, None], width, 1), k + 1),
                        -2.5, 2.5)
            thr = np.cumsum(np.hstack([self._next[todo][:, None], 1.0 + lay.isi_cv * z]),
                            axis=1)  # (A, W+1): thresholds of spikes k, k+1, …
            fired = thr[:, :width] <= end[todo][:, None]
            n_fired = fired.sum(axis=1)  # thresholds increase, so fired ones come first
            self._next[todo] = thr[np.arange(len(todo)), n_fired]
            self._k[todo] += n_fired
            rows, _ = np.nonzero(fired)
            fired_u.append(todo[rows])
            fired_thr.append(thr[:, :width][fired])
            todo = todo[(n_fired == width) & (end[todo] >= self._next[todo])]
        if not fired_u:
            return empty
        u_f, thr_f = np.concatenate(fired_u), np.concatenate(fired_thr)
        # the control step in which each unit's phase crosses each threshold: one
        # searchsorted over all units' (increasing) phase sequences laid end to end
        s_count = len(starts)
        c_f = np.searchsorted(live, u_f)  # the firing units' rows in cum / inc
        rel = cum[:, 1:] - cum[:, :1]  # (L, S) phase gained since the block start
        big = float(rel[:, -1].max()) + 2.0
        rel += big * np.arange(len(live))[:, None]
        key = (thr_f - cum[c_f, 0]) + big * c_f
        pos = np.searchsorted(rel.ravel(), key, side="left")
        step_idx = np.minimum(pos - c_f * s_count, s_count - 1)
        prev = cum[c_f, step_idx]
        gain = inc[c_f, step_idx].astype(np.float64)
        frac = np.clip((thr_f - prev) / np.maximum(gain, 1e-12), 0.0, 1.0)
        return starts[step_idx] + frac * self.step, u_f, step_idx

    def _muaps(self, i0: int, n: int, m: int, t: np.ndarray, u: np.ndarray,
               widen: np.ndarray) -> np.ndarray:
        length = self._muap_len
        out = np.zeros((n + length, m))
        out[:length] += self._tail
        self.spike_count += len(t)
        if len(t):
            for length_u in np.unique(self._unit_len[u]):
                sel = self._unit_len[u] == length_u
                out += self._muap_sum(i0, n + length, m, t[sel], u[sel], widen[sel],
                                      int(length_u))
        self._tail = out[n:].copy()
        return out[:n]

    def _muap_sum(self, i0: int, rows: int, m: int, t: np.ndarray, u: np.ndarray,
                  widen: np.ndarray, length: int) -> np.ndarray:
        """(rows, M): MUAPs of `length` samples of spikes (t, u) added up per muscle."""
        lay = self.layout
        base = np.floor(t).astype(np.int64) + 1  # first sample after the spike
        j = np.arange(length, dtype=np.float32)
        # the waveform in its own time unit z = (lag − 2.5λ)/λ, one row per spike
        inv = (1.0 / (self.rate_hz * lay.width_s[u] * widen)).astype(np.float32)
        z = ((base - t) * inv - MUAP_HALF_SPAN).astype(np.float32)[:, None] + j * inv[:, None]
        scale = lay.polarity[u] * lay.muap_uV[u] * _QUANTUM_INV
        a1 = (2.33 * (1.0 - lay.mix2[u]) * scale).astype(np.float32)[:, None]
        a2 = (lay.mix2[u] * scale).astype(np.float32)[:, None]
        wave = np.exp(-z * z) * (a2 + z * (a1 - 2.0 * a2 * z))  # HR1 and HR2 mixed
        # in integer steps of 2⁻²⁰ (exact in float32 below 2²⁴) every partial sum is exact:
        # the order in which spikes of this and earlier blocks add up cannot change a bit
        np.rint(wave, out=wave)
        flat = ((base - i0) * m + lay.muscle[u])[:, None] + np.arange(length) * m
        return np.bincount(flat.ravel(), weights=wave.ravel(),
                           minlength=rows * m).reshape(rows, m) * _QUANTUM
