"""What limits decoding accuracy on the synthetic operator: the same decoders (ridge, and a
non-linear one: a two-layer perceptron, over the same lagged features) given the simulated
muscles' true activations, given the 8-channel EMG envelope (raw, and after the causal 20 Hz
high-pass the ridge baseline applies: `emg_hp`), and nothing (the mean pose), on
held-out sessions, active frames (grasp, rotate, free). Targets: the operator's own joint
angles (the glove's 20; no glove noise, no retargeting), or with `--labels robot` the
retargeted robot joint targets every other benchmark scores (so its figures stand beside the
model study's, same sessions).

If the true activations decode far better than the EMG, the information lost between muscles
and electrodes (8 channels over ~20 muscles, crosstalk, noise, armband shift) bounds every
EMG decoder; if even activations decode poorly, the motion itself is not determined by the
muscles the operator simulates (co-contraction, passive stiffness, tremor and drift).

    .venv/bin/python benchmarks/train/accuracy_limits.py            # users 0-1, 4 × 60 s train
    .venv/bin/python benchmarks/train/accuracy_limits.py --seconds 120
    .venv/bin/python benchmarks/train/accuracy_limits.py --decoders ridge   # ridge rows only, short
    .venv/bin/python benchmarks/train/accuracy_limits.py --labels robot   # the study's sessions
    .venv/bin/python benchmarks/train/accuracy_limits.py --preset runs/accuracy
        # the accuracy benchmark's own sessions (9 × 120 s train), with their label floor

Writes benchmarks/results/train/accuracy_limits.json (accuracy_limits.robot.json with
--labels robot, accuracy_limits.preset.json with --preset, accuracy_limits.ridge.json with
--decoders ridge).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
ACTIVE = ("grasp", "rotate", "free")
LAGS_S = (-0.3, -0.2, -0.1, 0.0, 0.1)  # feature lags around the pose frame (non-causal bound)


def study_config(user: int, sess: int, seconds: float, physiology: dict):
    """The model study's session: grasp, rotate and free motion."""
    from dexemg_cli.synth import SynthConfig

    return SynthConfig(user=user, session=sess, duration_s=seconds,
                       protocol=("grasp", "rotate", "free"), **physiology)


def session(cfg) -> dict:
    """EMG, true activations, glove angles and active-frame mask of one synthetic session."""
    from dexemg_cli.synth.engine import SynthEngine

    eng = SynthEngine(cfg)
    n = int(cfg.duration_s * cfg.emg_rate_hz)
    blocks = [eng.next_block(min(5000, n - i)) for i in range(0, n, 5000)]
    cat = {k: np.concatenate([getattr(b, k) for b in blocks]) for k in
           ("emg_t_ns", "emg_uV", "activation", "keypoints_t_ns", "joint_angles_rad")}
    segs = eng.segments(int(cat["emg_t_ns"][-1]) + 1, int(cat["emg_t_ns"][-1]))
    t = cat["keypoints_t_ns"]
    active = np.zeros(t.shape[0], bool)
    rest = np.zeros(t.shape[0], bool)
    task = np.full(t.shape[0], "", dtype=object)
    for start, end, s in segs:
        sel = (t >= start) & (t < end)
        if s.label in ACTIVE:
            active |= sel
            task[sel] = s.label
        elif s.label == "rest":
            rest |= sel
    cat["active"] = active & ~rest
    cat["task"] = np.where(cat["active"], task, "")
    cat["valid"] = np.ones(t.shape[0], bool)
    cat["rate"] = cfg.emg_rate_hz
    return cat


POSE_RATE_HZ = 50.0  # the pose frames every benchmark scores


def robot_arrays(labelled: Path, emg_rate_hz: float) -> tuple:
    """A labelled session's arrays as training and evaluation read them (pose frames, label
    mask), and each frame's task name."""
    from dexemg_cli.train.config import DataConfig
    from dexemg_cli.train.data import TASKS, load_session_arrays

    p = int(round(emg_rate_hz / POSE_RATE_HZ))
    arrays = load_session_arrays(labelled, lambda rate: p, DataConfig(), None)
    return arrays, np.array([TASKS[i] for i in np.asarray(arrays.task)], dtype=object)


def with_robot_labels(d: dict, labelled: Path) -> dict:
    """The same session's targets replaced by what the benchmarks score: the retargeted robot
    joint angles at the pose frames, with the training code's label mask and tasks."""
    arrays, task = robot_arrays(labelled, d["rate"])
    emg = np.asarray(arrays.emg_uV)
    if emg.shape != d["emg_uV"].shape or not np.allclose(emg, d["emg_uV"], atol=1e-3):
        raise SystemExit(f"{labelled} does not hold this synthetic session's EMG")
    p = int(round(d["rate"] / POSE_RATE_HZ))
    active = np.isin(task, ACTIVE)
    return {**d, "keypoints_t_ns": d["emg_t_ns"][(np.arange(arrays.frames) + 1) * p - 1],
            "joint_angles_rad": np.asarray(arrays.labels_rad, np.float64),
            "valid": np.asarray(arrays.mask, bool), "active": active,
            "task": np.where(active, task, "")}


def features(signal: np.ndarray, signal_t_ns: np.ndarray, frame_t_ns: np.ndarray,
             window_s: float, rate: float, rms: bool) -> np.ndarray:
    """Per-channel mean (activations) or RMS (EMG) over window_s ending at each lag."""
    x = signal.astype(np.float64) ** 2 if rms else signal.astype(np.float64)
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    w = max(1, int(round(window_s * rate)))
    out = []
    for lag in LAGS_S:
        end = np.searchsorted(signal_t_ns, frame_t_ns + int(lag * 1e9))
        end = np.clip(end, w, x.shape[0])
        v = (c[end] - c[end - w]) / w
        out.append(np.log(np.sqrt(v) + 1e-3) if rms else v)
    return np.concatenate(out, axis=1)


def ridge_fit(x: np.ndarray, y: np.ndarray, groups: np.ndarray):
    """The ridge baseline's regression (penalty cross-validated, one training session out)."""
    from dexemg_cli.train.baselines import ridge_regression

    r = ridge_regression(x, y, groups)
    return lambda z: ((z - r["feature_mean"]) / r["feature_std"]) @ r["weights"] + r["bias"]


def label_noise(cfg, labelled: Path, raw: Path) -> dict:
    """How far the scored labels are from what a noise-free glove would have given: session
    `cfg` synthesised again with keypoint noise 0 (everything else identical, checked on the
    EMG) into `raw`, retargeted, against the benchmark's labels, on active valid frames (rad)."""
    import dataclasses

    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import generate, session_metadata

    clean = dataclasses.replace(cfg, keypoint_noise_m=0.0)
    out = raw.with_suffix(".labelled.mcap")
    if not out.is_file():
        with SessionWriter(raw, metadata=session_metadata(clean), force=True) as w:
            generate(clean, w)
        retarget_session(raw, out, force=True)
    (a, task), (b, _) = (robot_arrays(f, cfg.emg_rate_hz) for f in (labelled, out))
    if not np.array_equal(np.asarray(a.emg_uV), np.asarray(b.emg_uV)):
        raise SystemExit("the noise-free copy's EMG differs: not the same session")
    ok = np.asarray(a.mask, bool) & np.asarray(b.mask, bool)
    err = np.abs(np.asarray(a.labels_rad) - np.asarray(b.labels_rad)).mean(axis=1)
    return {"active": float(err[ok & np.isin(task, ACTIVE)].mean()),
            **{t: float(err[ok & (task == t)].mean()) for t in ("grasp", "rotate")}}


def mlp_fit(x: np.ndarray, y: np.ndarray, seed: int = 0, hidden: int = 256,
            epochs: int = 60, val_fraction: float = 0.2):
    """A non-linear decoder of the same features: 2 × `hidden` ReLU layers, L1 loss, Adam,
    the epoch with the lowest error on the last `val_fraction` of the frames kept."""
    import torch

    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0) + 1e-9
    ym, ys = y.mean(0), y.std(0) + 1e-9
    xt = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    yt = torch.as_tensor((y - ym) / ys, dtype=torch.float32)
    n_fit = int(len(xt) * (1 - val_fraction))
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], hidden), torch.nn.ReLU(),
                              torch.nn.Linear(hidden, hidden), torch.nn.ReLU(),
                              torch.nn.Linear(hidden, y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-5)
    gen = torch.Generator().manual_seed(seed)
    best, best_state = float("inf"), None
    for _ in range(epochs):
        net.train()
        for idx in torch.randperm(n_fit, generator=gen).split(256):
            opt.zero_grad()
            torch.nn.functional.l1_loss(net(xt[idx]), yt[idx]).backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            err = float((net(xt[n_fit:]) - yt[n_fit:]).abs().mul(
                torch.as_tensor(ys, dtype=torch.float32)).mean())
        if err < best:
            best, best_state = err, {k: v.clone() for k, v in net.state_dict().items()}
    net.load_state_dict(best_state)

    def predict(z: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = net(torch.as_tensor((z - mu) / sd, dtype=torch.float32)).numpy()
        return out * ys + ym

    return predict


def highpassed(emg_uV: np.ndarray, rate_hz: float) -> np.ndarray:
    """The EMG through the ridge baseline's causal high-pass (2nd-order Butterworth, 20 Hz,
    from rest at the session's start), as a practitioner filters before the envelope."""
    from dexemg_cli.model.features import CausalHighPass, highpass_config

    return CausalHighPass(highpass_config(20.0, rate_hz), emg_uV.shape[1])(emg_uV)


INPUTS = ("activation", "emg", "emg_hp")  # emg_hp: the EMG high-passed before the envelope


def design(sessions: list[dict], kind: str) -> tuple[np.ndarray, ...]:
    """Lagged features, targets, active mask, session index and task of the valid frames."""
    xs, ys, act, groups, tasks = [], [], [], [], []
    for i, d in enumerate(sessions):
        if kind == "activation":
            sig = d["activation"]
        elif kind == "emg_hp":
            sig = highpassed(d["emg_uV"], d["rate"])
        else:
            sig = d["emg_uV"]
        ok = d["valid"]
        xs.append(features(sig, d["emg_t_ns"], d["keypoints_t_ns"],
                           0.02 if kind == "activation" else 0.2, d["rate"],
                           rms=kind != "activation")[ok])
        ys.append(d["joint_angles_rad"][ok])
        act.append(d["active"][ok])
        groups.append(np.full(int(ok.sum()), i))
        tasks.append(d["task"][ok])
    return (np.concatenate(xs), np.concatenate(ys), np.concatenate(act),
            np.concatenate(groups), np.concatenate(tasks))


DECODERS = ("ridge", "mlp")


def decoder_row(train: list[dict], tests: dict[str, list[dict]],
                decoders: tuple[str, ...] = DECODERS) -> dict:
    """Every decoder on every input, fitted on `train`, scored on each test split."""
    row: dict = {}
    fits = {"ridge": ridge_fit, "mlp": lambda x, y, groups: mlp_fit(x, y)}
    for kind in INPUTS:
        x, y, _, groups, _ = design(train, kind)
        for decoder in decoders:
            model = fits[decoder](x, y, groups)
            for split, sessions in tests.items():
                xt, yt, at, _, tt = design(sessions, kind)
                err = np.abs(model(xt) - yt).mean(axis=1)
                row.setdefault(split, {})[f"{decoder}_on_{kind}"] = float(err[at].mean())
                for task in ("grasp", "rotate"):
                    row[split][f"{decoder}_on_{kind}_{task}"] = float(err[tt == task].mean())
                row[split]["mean_pose"] = float(np.abs(y.mean(0) - yt[at]).mean())
    xa, ya, _, ga, _ = design(train, "activation")
    row["train_in_sample_activation"] = float(np.abs(ridge_fit(xa, ya, ga)(xa) - ya).mean())
    return row


def mean_floor(parts: list[dict]) -> dict:
    return {k: float(np.mean([q[k] for q in parts])) for k in parts[0]}


def study_rows(args) -> dict:
    """Configurations A and B of the model study: users 0-1 sessions 0-1 train."""
    configs = {"A": {}, "B": {"population_seed": 1, "electromechanical_delay_s": 0.12,
                              "keypoint_noise_m": 0.006, "armband_rotation_deg": 60.0}}
    labelled: dict = {}
    if args.labels == "robot":
        from model_study import PLAN_A, PLAN_B, make_data

        for e in make_data(args.data, args.seconds, 2, PLAN_A + PLAN_B):
            labelled[e["config"], e["user"], e["session"]] = Path(e["labelled"])
    results = {}
    test_plan = {"heldout_session": [(0, 2), (1, 2)], "heldout_user": [(2, 0)]}
    for name, phys in configs.items():
        def get(u: int, s: int, name=name, phys=phys) -> dict:
            d = session(study_config(u, s, args.seconds, phys))
            return with_robot_labels(d, labelled[name, u, s]) if labelled else d

        row = decoder_row([get(u, s) for u in (0, 1) for s in (0, 1)],
                          {split: [get(u, s) for u, s in us] for split, us in test_plan.items()},
                          args.decoders)
        if labelled:
            for split, us in test_plan.items():
                row[split]["label_noise"] = mean_floor([label_noise(
                    study_config(u, s, args.seconds, phys), labelled[name, u, s],
                    args.data / f"{name}_noisefree_u{u}_s{s}.mcap") for u, s in us])
        results[name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    return results


def preset_rows(work: Path, decoders: tuple[str, ...] = DECODERS) -> dict:
    """The accuracy benchmark's own sessions (an `accuracy.py --work` folder): every training
    session trains, the held-out sessions and user test, robot targets, with their label floor."""
    from dexemg_cli.synth.preset import preset_configs

    manifest = json.loads((work / "data" / "manifest.json").read_text())
    split_of = {e["path"]: e["split"] for e in manifest["sessions"]}
    train, tests, floors = [], {}, {}
    for s, cfg in preset_configs():
        name = f"u{s.user}_s{s.session}"
        split = split_of.get(f"{name}.mcap")
        labelled = work / "data" / f"{name}.labelled.mcap"
        d = with_robot_labels(session(cfg), labelled)
        if split in ("train", "val"):
            train.append(d)
        elif split in ("heldout_session", "heldout_user"):
            tests.setdefault(split, []).append(d)
            floors.setdefault(split, []).append(
                label_noise(cfg, labelled, work / f"noisefree_{name}.mcap"))
    row = decoder_row(train, tests, decoders)
    for split, parts in floors.items():
        row[split]["label_noise"] = mean_floor(parts)
    print("benchmark", json.dumps(row, indent=1), flush=True)
    return {"benchmark": row}


def main() -> None:
    import torch

    torch.set_num_threads(1)
    started = common.start()
    ap = common.parser(__doc__, "15 s sessions, the ridge decoder alone")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--labels", choices=("human", "robot"), default="human",
                    help="decode the operator's own joint angles (human) or the retargeted "
                         "robot joint targets the benchmarks score (robot: sessions of "
                         "benchmarks/train/model_study.py, made in --data when missing)")
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    ap.add_argument("--preset", type=Path, metavar="WORK",
                    help="the accuracy benchmark's sessions instead, from an "
                         "`accuracy.py --work WORK` folder (robot targets)")
    ap.add_argument("--decoders", default=",".join(DECODERS),
                    help="comma-separated subset of ridge,mlp (ridge alone: a short run, "
                         "written as the .ridge variant)")
    args = common.parse(ap, {"seconds": 15.0, "decoders": "ridge"})
    args.decoders = tuple(d.strip() for d in args.decoders.split(",") if d.strip())
    if not args.decoders or any(d not in DECODERS for d in args.decoders):
        ap.error(f"--decoders takes a comma-separated subset of {','.join(DECODERS)}")
    t0 = time.perf_counter()
    # variants: .preset (--preset), .robot (--labels robot), .ridge (a decoder subset), .quick
    parts = []
    if args.preset:
        results, labels = preset_rows(args.preset, args.decoders), "robot"
        parts.append("preset")
    else:
        results, labels = study_rows(args), args.labels
        parts += [] if labels == "human" else ["robot"]
    if args.decoders != DECODERS:
        parts += list(args.decoders)
    variant = args.variant or ("quick" if args.quick else ".".join(parts) or None)
    common.write_results(common.results_path(__file__, variant=variant), {
        "benchmark": "accuracy_limits", "labels": labels,
        "seconds_per_session": None if args.preset else args.seconds,
        "lags_s": LAGS_S, "decoders": list(args.decoders), "inputs": list(INPUTS),
        "highpass": "emg_hp: causal 2nd-order Butterworth 20 Hz before the RMS envelope",
        "results": results, "total_s": time.perf_counter() - t0}, started)



if __name__ == "__main__":
    main()
