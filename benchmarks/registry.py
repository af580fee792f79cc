"""Every benchmark in one list: what it measures, what a quick and a full run cost, which results
files it writes and under which variants. `make bench` runs them all with --quick, `make
bench-full` the full set, and the table in docs/benchmarks.md is generated from this list (a
test keeps the two equal and checks that every script in benchmarks/ is listed).

    .venv/bin/python benchmarks/registry.py --markdown          # the docs table
    .venv/bin/python benchmarks/registry.py --run quick         # make bench
    .venv/bin/python benchmarks/registry.py --run full --only sim_bench

Costs are wall time on the project's 2-core machine; each says whether it was measured (from a
run's own record or a timed run) or estimated (from the work the run does).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root
from benchmarks import common  # noqa: E402

# Modules in benchmarks/ that are not benchmarks: shared helpers.
HELPERS = ("common.py", "registry.py", "retarget/vendor_like.py", "sim/replot.py")
# The areas, in the order of the pipeline: one folder each in benchmarks/ and its results/.
AREAS = ("record", "session", "retarget", "train", "teleop", "sim", "export", "cli")


@dataclass(frozen=True)
class Cost:
    """Wall time of a run in seconds, and whether it was measured or estimated."""

    seconds: float
    measured: bool

    def text(self) -> str:
        s = self.seconds
        shown = f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h"
        return f"{shown} ({'measured' if self.measured else 'estimated'})"


@dataclass(frozen=True)
class Benchmark:
    """One benchmark script. `results` are the names (no suffix) it writes in its results
    folder; a variant NAME writes `<name>.NAME.<suffix>` instead. `runs` are the argument sets
    of a full run (one command each), `quick_runs` those of a quick run (--quick added).
    `requires` are project-relative paths every run needs (made by another benchmark),
    `requires_full` those only a full run needs; without them the run is skipped."""

    script: str
    measures: str
    quick: Cost
    full: Cost
    results: tuple[str, ...]
    variants: tuple[tuple[str, str], ...] = ()
    runs: tuple[tuple[str, ...], ...] = ((),)
    quick_runs: tuple[tuple[str, ...], ...] = ((),)
    requires: tuple[str, ...] = ()
    requires_full: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return Path(self.script).stem

    @property
    def area(self) -> str:
        return Path(self.script).parent.as_posix()

    @property
    def path(self) -> Path:
        return common.BENCHMARKS / self.script

    @property
    def results_dir(self) -> Path:
        return common.RESULTS / Path(self.script).parent


def _m(minutes: float, measured: bool) -> Cost:
    return Cost(minutes * 60.0, measured)


def _s(seconds: float, measured: bool) -> Cost:
    return Cost(seconds, measured)


BENCHMARKS: tuple[Benchmark, ...] = (
    # record: the synthetic operator
    Benchmark("record/synth_bench.py",
              "synthetic generation speed (× real time, one core), EMG physiology "
              "statistics, LSL loopback sample loss at 500 Hz × 8 ch for 60 s",
              _s(34, True), _m(5, False), ("synth_bench",)),
    Benchmark("record/synth_realism.py",
              "the synthetic operator against published physiology, physiology v1 "
              "beside v2: amplitude–force exponent, median frequency and its "
              "fatigue drift, grasp-type LDA within and across sessions, "
              "crosstalk",
              _s(113, True), _s(126, True), ("synth_realism",)),
    Benchmark("record/protocol_coverage.py",
              "whether the recording protocol covers the benchmark's trained objects and "
              "only those: distance from each benchmark object's operator intent to the "
              "nearest grasp hold of the benchmark preset's training sessions, before and "
              "with the `objects` block, beside the operator's trial-to-trial spread",
              _s(5, True), _s(22, True), ("protocol_coverage",)),
    # session: the MCAP session file
    Benchmark("session/session_io.py",
              "write/read throughput of a 1-hour session, `Session.emg()` vs "
              "`np.load`, file size vs raw float32",
              _s(2, True), _m(2, False), ("session_io",)),
    Benchmark("session/integrity_bench.py",
              "`kill -9` loss, and `doctor --recover` around one flipped bit per "
              "chunk (`--salvage`): share of intact messages kept",
              _s(24, True), _m(3, False),
              ("integrity_bench", "integrity_salvage"), runs=((), ("--salvage",)),
              quick_runs=((), ("--salvage",))),
    Benchmark("session/import_bench.py",
              "emg2pose import speed against reading the HDF5 alone", _s(1, True),
              _s(30, False), ("import_emg2pose",)),
    # retarget: glove keypoints to robot joints
    Benchmark("retarget/retarget_bench.py",
              "ms per frame, residual and frames in collision against pink and "
              "dex-retargeting on the same targets, and for each installed "
              "qpsolvers back-end against the default OSQP",
              _m(2, False), _m(8, False), ("retarget_bench",),
              (("quick", "600 + 480 frames"),)),
    Benchmark("retarget/retarget_grasp.py",
              "grasp pair terms and smoothness against the retargeter without "
              "them on a synthetic grasp session: thumb–index gap at pinches, "
              "residuals, per-frame joint steps vs the glove's, ms per frame",
              _s(8, True), _m(5, False), ("retarget_grasp",),
              (("wrap", "--duration 20 --weights 500: with the grasp terms' wrapping fingers"),
               ("wrap_before", "the same run on the commit before the wrapping fingers"))),
    Benchmark("retarget/retarget_mesh_bench.py",
              "the same on a mesh-collision URDF after `hand import` (convex / "
              "capsule / auto proxies): import time, proxy fidelity, collisions "
              "judged on the original meshes",
              _m(2, False), _m(10, False), ("retarget_mesh_bench",),
              (("quick", "600 + 480 frames, 500 ACM samples"),)),
    Benchmark("retarget/retarget_vendor_mesh.py",
              "retargeting on a vendor-like mesh hand "
              "(`benchmarks/retarget/vendor_like.py`: 542 k triangles, fingers ~2 mm "
              "apart): CPU ms per frame, held frames on a contact-rich stream, "
              "largest per-frame step vs the glove's, beside pink and "
              "dex-retargeting",
              _m(2, False), _m(15, False), ("retarget_vendor_mesh",),
              (("before", "the code before the mesh-speed work (--judge-every 6)"),)),
    Benchmark("retarget/finger_proportions.py",
              "each finger's wrist-to-knuckle distance and knuckle-to-tip length on wave22 "
              "against the human's at the retargeter's one scale (the simulator's operator "
              "hand and the sample session's glove)",
              _s(4, True), _s(4, True), ("finger_proportions",)),
    Benchmark("retarget/label_change.py",
              "how far a retarget config change moves the training labels: two preset sessions "
              "retargeted by the config before and after, the share of frames moved, the size, "
              "the joints, per protocol block",
              _s(14, True), _s(28, True), ("label_change",),
              (("contact_40mm", "--before wave22-manus-25 --after "
                "benchmarks/sim/configs/wave22-manus-25.contact_40mm.toml: what a 40 mm "
                "pinch-contact threshold does to the labels"),
               ("contact_45mm", "the same for 45 mm"),
               ("contact_45mm_escape50", "the same for 45 mm with the shipped 50 mm escape "
                "(a 5 mm hysteresis band)"))),
    Benchmark("retarget/osqp_settings.py",
              "OSQP settings for the step QP, replayed on the step QPs of a glove session on "
              "the vendor-like hand: µs per solve, ADMM iterations, distance from DAQP's "
              "exact optimum",
              _s(30, False), _s(62, True), ("osqp_settings",)),
    Benchmark("retarget/coupling_bench.py",
              "retargeting a hand with mimic joints with its couplings kept vs "
              "freed: ms per frame, residual, largest coupling violation",
              _s(8, True), _m(2, False), ("coupling_bench",)),
    Benchmark("retarget/import_mesh_memory.py",
              "`hand import` peak RSS and time against the triangle count (20 k / "
              "100 k / 500 k; spread over the links or in one sphere-like mesh)",
              _s(8, True), _m(10, False), ("import_mesh_memory",),
              (("before", "another checkout's src/ (--src OLD/src)"),)),
    # train: decoders and their accuracy
    Benchmark("train/train_bench.py",
              "training throughput and batch-1 inference against a plain eager "
              "reference implementation; accuracy after a fixed budget",
              _m(2, False), _m(25, False), ("train_bench",), (("quick", "short speed run"),)),
    Benchmark("train/accuracy.py",
              "synth → retarget → train → eval on the held-out session and "
              "held-out user: EMG2Pose window/stream, ridge, mean; the model "
              "targets on active frames; eval speed",
              _m(5, True), _m(8, True), ("accuracy",),
              (("quick", "7 sessions of 60 s, 120 s budget"),
               ("v2", "--budget 300 --work runs/accuracy: physiology v2 (the default world)"),
               ("wrap", "--budget 300 --work runs/accuracy_wrap: v2, labels of the wrapping "
                        "grasp term"),
               ("wrap_no_plateau", "the same with --optim lr_patience=0 (no learning-rate "
                                   "halving)"))),
    Benchmark("train/accuracy_limits.py",
              "what bounds accuracy: ridge and a two-layer perceptron on the "
              "simulated muscles' true activations and on the EMG envelope, the "
              "mean pose, and (`--labels robot`) the label floor a noisy glove "
              "leaves in the retargeted targets",
              _m(1, False), _s(97, True), ("accuracy_limits",),
              (("robot", "--labels robot: the retargeted joint targets"),
               ("preset", "--preset WORK: the accuracy benchmark's sessions"),
               ("ridge", "--decoders ridge"),
               ("preset.v2", "--preset runs/accuracy after the accuracy benchmark's v2 run"),
               ("v2", "physiology v2, no option"),
               ("preset.wrap", "--preset runs/accuracy_wrap after the accuracy benchmark's "
                               "wrap run")),
              runs=((), ("--labels", "robot"))),
    Benchmark("train/model_study.py",
              "window, width, depth, augmentations, fingertip loss, learning "
              "rate, training time: active-frame MAE vs ridge on held-out session "
              "/ user, fresh users and a second physiology",
              _m(5, False), _m(32, True), ("model_study",),
              (("budget", "a training-time budget instead of --epochs (the default)"),
               ("v2", "--variants default,window_200 --configs A,B --epochs 40 --seeds 1: "
                      "physiology v2, reduced"),
               ("wrap", "--epochs 40 --data runs/model_study_wrap, the v1 study's ten A and "
                        "two B variants, seed 0, then the defaults with seeds 1-2 (--append): "
                        "v2, labels of the wrapping grasp term")),
              runs=(("--epochs", "40", "--seeds", "3"), ())),
    Benchmark("train/user_scaling.py",
              "held-out-user MAE against the number of training users, with "
              "training time",
              _m(5, False), _m(60, False), ("user_scaling",),
              (("v2", "--users 1,3,6 --seeds 1, then --users 12 --append: physiology v2, "
                      "one seed"),
               ("wrap", "--users 1,3,6,12 --seeds 3 --data runs/model_study_wrap: v2, labels "
                        "of the wrapping grasp term"))),
    Benchmark("train/calibration.py",
              "new-user MAE vs minutes of labelled calibration (fine-tuned, from "
              "scratch, ridge) and the EMG-only donning adaptation",
              _m(3, False), _m(23, True), ("calibration",),
              (("v2", "--base runs/model_study/A_default_seed0_e40/best.pt (the model "
                      "study's v2 run) --epochs 30: physiology v2, the v1 run's options"),
               ("v2_e10", "--base runs/model_study/A_default_seed0_e40/best.pt (the model "
                          "study's v2 run) --minutes 0.5,1,5 --epochs 10: physiology v2, "
                          "reduced"),
               ("wrap", "--base runs/model_study_wrap/A_default_seed0_e40/best.pt --epochs 30 "
                        "--data runs/model_study_wrap: v2, labels of the wrapping grasp "
                        "term")),
              runs=(("--base", "runs/model_study/A_default_seed0/best.pt"),),
              requires_full=("runs/model_study/A_default_seed0/best.pt",)),
    Benchmark("train/donning_adaptation.py",
              "the EMG-only donning step on the accuracy benchmark's held-out "
              "sessions and user, EMG2Pose and ridge (reads an `accuracy.py "
              "--work` folder)",
              _m(2, False), _m(5, False), ("donning_adaptation",),
              requires=("runs/accuracy/run_emg2pose/best.pt", "runs/accuracy/run_ridge/best.pt")),
    Benchmark("train/sample_model.py",
              "the shipped sample models (and an older pair) on held-out user 3, "
              "held-out session 3 and fresh users 7-8, EMG2Pose vs ridge",
              _m(3, False),
              _m(5, False), ("sample_model",),
              (("seeds", "--also seed1=runs/seed1 seed2=runs/seed2: the default recipe "
                "trained with seeds 1 and 2 (make_sample_model.py --seed) beside the shipped "
                "models"),
               ("ema5", "the same with the three draws of the recipe with a weight average "
                "(make_sample_model.py --ema-epochs 5 --seed N, runs/ema5_seedN) beside "
                "them"),
               ("users6", "the same with the three draws of the recipe on users 0-2 and 4-6 "
                "(make_sample_model.py --data runs/users6 --seed N, runs/users6_seedN)"),
               ("ensemble", "the shipped models and the shipped ensemble "
                "(emg2pose-synthetic-ensemble.pt: draws 3, 0 and 1 decoding together, scored "
                "on their mean), on freshly labelled sessions"))),
    Benchmark("train/recipe_draws.py",
              "a change of the training recipe on three draws of each recipe (a weight "
              "average, twice the people, no windows started from the true pose) against "
              "the default's: kept epoch, offline "
              "accuracy and the closed-loop grasp table's emg-closed row on users 3 and 7, "
              "the spread between draws and Fisher's test of the pooled trials (reads stored "
              "results)",
              _s(2, True), _s(2, True), ("recipe_draws",)),
    Benchmark("train/sample_model_conversion.py",
              "the sample models' conversion to wave22's current joint convention "
              "(both sides from git history, the models have since been retrained): "
              "prediction difference against the old files, window and stream",
              _s(44, True), _s(44, False), ("sample_model_conversion",)),
    Benchmark("train/grasp_discrimination.py",
              "decoded hold-posture distance between grasp categories as a share "
              "of their planned distance, offline and in the loop",
              _s(24, True), _m(8, True), ("grasp_discrimination",),
              (("v2", "the retrained (v2) sample models, whole held-out session and the loop"),
               ("wrap", "the sample models retrained on labels of the wrapping grasp term"))),
    Benchmark("train/grasp_trace.py",
              "where grasp discrimination is lost, physiology v1 beside v2: category "
              "distances of the hold labels, LDA on hold-window EMG, the protocol's "
              "trials per category, old and new sample models on both worlds",
              _m(2, True), _m(9, True), ("grasp_trace",),
              runs=(("--also", "acc emg2pose=runs/accuracy/run_emg2pose/best.pt",
                     "--also", "acc ridge=runs/accuracy/run_ridge/best.pt"),),
              requires_full=("runs/accuracy/run_emg2pose/best.pt",
                             "runs/accuracy/run_ridge/best.pt")),
    Benchmark("train/effort.py",
              "grip effort decoded from EMG on a held-out session (effort MAE and "
              "Pearson r, overall and per task; EMG2Pose's effort head, ridge, mean; "
              "physiology v1 and v2) and what the effort head costs the teleop model "
              "update and a predictor push",
              _m(4, False), _m(11, False), ("effort",),
              (("quick_budget180",
                "--quick --budget 180 --physiology v1 --only accuracy: a 180 s budget"),)),
    # teleop: the real-time loop
    Benchmark("teleop/teleop_latency.py",
              "per-tick model update (stream and window), sample-to-command "
              "latency, missed ticks over real-time replay",
              _s(146, True), _m(10, False), ("teleop_latency",)),
    Benchmark("teleop/teleop_hostile.py",
              "hostile EMG (NaN, saturation, drop-outs): no unsafe command, recovery time",
              _s(62, True), _m(5, False), ("teleop_hostile",)),
    Benchmark("teleop/teleop_projector.py",
              "the safety projector's QP (daqp against osqp): time and fallbacks",
              _s(2, True), _s(5, False), ("teleop_projector",)),
    Benchmark("teleop/teleop_effort.py",
              "the grip-effort mapping: the teleop model update with it on and off (the "
              "shipped sample model, a stand-in effort from the EMG amplitude), the "
              "mapping alone, and in the sim the extra closure, servo torque share, "
              "contact force and hold for constant efforts on a trained object per "
              "category",
              _s(10, True), _m(3, True), ("teleop_effort",),
              (("wrap_distal", "the grip runs with today's retargeter, distal joints closing "
                               "in a wrap (the default)"),
               ("wrap_all", "--wrap-closes all: every finger joint closing in a wrap")),
              runs=((), ("--variant", "wrap_distal"),
                    ("--wrap-closes", "all", "--variant", "wrap_all"))),
    Benchmark("teleop/torque_bound.py",
              "the effort's grip-torque bound: free closing speed of every flexion joint "
              "under the floor's lead (the damping lead's source), and the egg over-closed by "
              "0.3 rad and the heavy ball held by the bound at constant efforts and damping "
              "leads (outcome, peak grip force, crushes)",
              _s(30, True), _m(2, False), ("torque_bound",)),
    Benchmark("teleop/ensemble_cost.py",
              "what teleop --ensemble costs per tick: the model update of the sample model "
              "alone against it with two more draws beside it, streamed stacked as teleop "
              "runs it and one predictor per member as before, alternating rounds (draws 1 "
              "and 2 from make_sample_model.py --seed N in runs/, not shipped)",
              _s(20, True), _m(2, False), ("ensemble_cost",),
              (("draws5", "--models with runs/seed3 and runs/seed4 added: five draws"),
               ("shipped", "--models sample_data/emg2pose-synthetic-ensemble.pt --one "
                "sample_data/emg2pose-synthetic.pt: the shipped ensemble file against the "
                "single draw")),
              requires=("runs/seed1/emg2pose-synthetic.pt", "runs/seed2/emg2pose-synthetic.pt")),
    # sim: the MuJoCo grasp benchmark
    Benchmark("sim/sim_bench.py",
              "simulation speed and the grasp-and-place table: oracle, EMG error "
              "replay, and EMG in the loop through the real teleop loop (open loop "
              "and with a reacting operator; one-shot and with retry)",
              _m(15, False), _m(45, False),
              ("sim_bench", "sim_packaging", "sim_wiping", "sim_packaging_loop",
               "sim_wiping_loop"),
              (("quick", "4 trials per cell"),
               ("cross_user", "--model sample_data/emg2pose-synthetic-cross-user.pt"),
               ("cross_user_w200", "the cross-user recipe with a 200-sample window"),
               ("retrained", "--only grasp --effort --loop-trials 10: the retrained sample "
                "model, with the emg-closed+effort row"),
               ("retrained.categories", "--categories fragile,heavy --effort --loop-trials 6 "
                "--trials 10 --variant retrained: the force categories, crush rates"),
               ("retrained_wrap", "--only grasp --effort --loop-trials 10 --jobs 1: the sample "
                "models retrained on labels of the wrapping grasp term"),
               ("retrained_pinky", "the same on the sample models retrained on labels with the "
                "pinky's 40 mm wrap squeeze (also --only wiping and --only packaging)"),
               ("wrap_vs_pinky", "the retrained_wrap and retrained_pinky figures redrawn from "
                "their stored trials and stacked (benchmarks/sim/replot.py; the PNG only)"),
               ("retrained_pinky_seed1", "--only grasp --loop-trials 10 --jobs 1 --no-glove "
                "--model runs/seed1/emg2pose-synthetic.pt: the default recipe trained with "
                "seed 1 (make_sample_model.py --seed 1)"),
               ("retrained_pinky_seed2", "the same with seed 2"),
               ("val_u7_seed0", "--only grasp --loop-trials 10 --trials 4 --jobs 1 --no-glove "
                "--emg-user 7:0: the shipped model's loop rows on a person the table does not "
                "test (user 7), to choose between draws without the test user"),
               ("val_u7_seed1", "the same for seed 1"),
               ("val_u7_seed2", "the same for seed 2"),
               ("ema5_seed0", "--only grasp --loop-trials 10 --trials 4 --jobs 1 --no-glove "
                "--loop-controls emg-closed --model runs/ema5_seed0/emg2pose-synthetic.pt: the "
                "recipe with a 5-epoch weight average, seed 0 (make_sample_model.py "
                "--ema-epochs 5)"),
               ("ema5_seed1", "the same for seed 1"),
               ("ema5_seed2", "the same for seed 2"),
               ("ema5_val_u7_seed0", "the same with --emg-user 7:0 (user 7), seed 0"),
               ("ema5_val_u7_seed1", "the same for seed 1"),
               ("ema5_val_u7_seed2", "the same for seed 2"),
               ("users6_seed0", "--only grasp --loop-trials 10 --trials 4 --jobs 1 "
                "--no-glove --loop-controls emg-closed --model "
                "runs/users6_seed0/emg2pose-synthetic.pt: the recipe on twice the people "
                "(users 0-2 and 4-6), seed 0"),
               ("users6_seed1", "the same for seed 1"),
               ("users6_seed2", "the same for seed 2"),
               ("users6_val_u7_seed0", "the same with --emg-user 7:0 (user 7), seed 0"),
               ("users6_val_u7_seed1", "the same for seed 1"),
               ("users6_val_u7_seed2", "the same for seed 2"),
               ("truth0_seed0", "--only grasp --loop-trials 10 --trials 4 --jobs 1 "
                "--no-glove --loop-controls emg-closed --model "
                "runs/truth0_seed0/emg2pose-synthetic.pt: the recipe with every training "
                "window started from rest (make_sample_model.py --truth-start-prob 0), seed 0"),
               ("truth0_seed1", "the same for seed 1"),
               ("truth0_seed2", "the same for seed 2"),
               ("truth0_val_u7_seed0", "the same with --emg-user 7:0 (user 7), seed 0"),
               ("truth0_val_u7_seed1", "the same for seed 1"),
               ("truth0_val_u7_seed2", "the same for seed 2"),
               ("bound", "--only grasp --effort --torque-bound --loop-trials 10 --no-glove "
                "--loop-controls emg-closed+effort+bound: the effort row with the grip-torque "
                "bound (its other rows are retrained_pinky's, trial for trial)"),
               ("ensemble3", "--only packaging --no-glove --ensemble runs/seed1/... "
                "runs/seed2/...: packaging's EMG loop rows decoded by three draws together"),
               ("ensemble5", "the same with runs/seed3/... and runs/seed4/... too: five "
                "draws, streamed stacked"),
               ("shipped_ensemble", "--model sample_data/emg2pose-synthetic-ensemble.pt "
                "--no-glove --jobs 1: the shipped ensemble file (draws 3, 0 and 1) on the grasp "
                "table (--only grasp --effort --loop-trials 10 --trials 4) and on packaging "
                "(--only packaging)"),
               ("shipped_ensemble_wait", "the same once the operator waits for the hand to "
                "let go before withdrawing (--loop-controls emg-closed emg-closed+effort on "
                "the grasp table; packaging with its glove row)"),
               ("shipped_ensemble_aim", "the same once the operator also aims the set-down at "
                "the object seen in the hand (ReactionConfig.aim_set_down)"),
               ("shipped_ensemble_aim_u7", "--only grasp --effort --loop-trials 10 --trials 4 "
                "--jobs 1 --no-glove --loop-controls emg-closed+effort --emg-user 7:0: the "
                "shipped ensemble with the aimed set-down on user 7"),
               ("shipped_ensemble_wait_u7", "the same with --no-aim (the set-down not aimed), "
                "its paired control"),
               ("shipped_ensemble_aim_effort", "--only packaging and --only wiping --effort "
                "--no-glove --jobs 1 --model sample_data/emg2pose-synthetic-ensemble.pt: the "
                "long-horizon tasks with teleop's default effort mapping, the set-down aimed"),
               ("shipped_ensemble_aim_hand", "the grasp table (--loop-controls emg-closed "
                "emg-closed+effort) and packaging (--only packaging --effort) once the aimed "
                "set-down also watches the free digits hanging below the object"),
               ("shipped_ensemble_aim_hand_u7", "--only grasp --effort --loop-trials 10 --trials "
                "4 --jobs 2 --no-glove --loop-controls emg-closed+effort --emg-user 7:0: the "
                "free-digit set-down on user 7, against shipped_ensemble_aim_u7"),
               ("shipped_ensemble_aim_push", "--only packaging --effort --jobs 2 with its glove "
                "row, once the push is planned at the foot of the box's wall and aimed at it "
                "(ReactionConfig.aim_push); --only wiping --effort --no-glove --jobs 1 on the "
                "same code (run at fd0ae6d, the paired control of fall_watch)"),
               ("fall_watch", "the grasp table (--only grasp --effort --loop-trials 10 --trials 4 "
                "--jobs 1 --no-glove --loop-controls emg-closed emg-closed+effort), packaging "
                "(--only packaging --effort --jobs 1, with its glove row) and wiping (--only "
                "wiping --effort --no-glove --jobs 1) once the operator watches the set-down for "
                "an object falling out of the hand and picks it up again"),
               ("fall_watch_u7", "--only grasp --effort --loop-trials 10 --trials 4 --jobs 2 "
                "--no-glove --loop-controls emg-closed+effort --emg-user 7:0: the set-down "
                "watched for a fall on user 7, against shipped_ensemble_aim_hand_u7"),
               ("rolling", "the grasp table (--only grasp --effort --loop-trials 10 --trials 4 "
                "--jobs 1 --no-glove --loop-controls emg-closed emg-closed+effort), packaging "
                "(--only packaging --effort --jobs 1, its oracle, error-replay and glove rows "
                "too) and wiping (--only wiping --effort --no-glove --jobs 1) once objects that "
                "roll meet the table and the tray with rolling resistance"),
               ("rolling_u7", "--only grasp --effort --loop-trials 10 --trials 4 --jobs 1 "
                "--no-glove --loop-controls emg-closed+effort --emg-user 7:0 with rolling "
                "resistance, against fall_watch_u7"),
               ("oracle_before_rolling", "--only grasp --no-loop --no-glove --trials 20: the "
                "oracle rows, 20 trials per cell, on the world without rolling resistance"),
               ("rolling_oracle", "the same with rolling resistance"),
               ("rolling_single_draw", "--only grasp --model sample_data/emg2pose-synthetic.pt "
                "--effort --loop-trials 10 --trials 4 --jobs 1 --no-glove --loop-controls "
                "emg-closed+effort: the single draw with today's operator and rolling "
                "resistance, beside the shipped ensemble's rolling run"),
               ("fall_watch_vs_rolling", "the fall_watch and rolling grasp tables redrawn "
                "from their stored trials and stacked, the world before above the world with "
                "rolling resistance (benchmarks/sim/replot.py; the PNG only)"),
               ("reaim", "the grasp table as in rolling (--loop-controls emg-closed "
                "emg-closed+effort) with a re-grasp re-aimed at where the object lies as the "
                "hand comes over it (measured, not landed)"),
               ("reaim2", "the same re-aimed by the point the plan grasps (measured, not "
                "landed)"),
               ("retrained_pinky_wait", "--only grasp --effort --loop-trials 10 --trials 4 "
                "--jobs 1 --no-glove --loop-controls emg-closed emg-closed+effort: the single "
                "draw once the operator waits for the hand to let go"),
               ("retrained_pinky_aim", "the same once the operator also aims the set-down at the "
                "object seen in the hand"),
               ("draw_seed3", "--only grasp --loop-trials 10 --trials 4 --jobs 1 --no-glove "
                "--loop-controls emg-closed --model runs/seed3/emg2pose-synthetic.pt: the "
                "default recipe trained with seed 3"),
               ("draw_seed3_val_u7", "the same with --emg-user 7:0 (user 7)"),
               ("draw_seed4", "the same as draw_seed3 for seed 4"),
               ("draw_seed4_val_u7", "the same with --emg-user 7:0 (user 7)"),
               ("glove_tasks", "--only wiping and --only packaging: the long-horizon tables "
                "with the glove row through the loop beside the EMG rows"),
               ("contact_40mm", "--only wiping --glove-only --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.contact_40mm.toml: the wiping task's "
                "glove row with a 40 mm pinch-contact threshold (and its oracle table)"),
               ("contact_45mm", "the same with the 45 mm config"))),
    Benchmark("sim/sim_ensemble.py",
              "three trained draws of the default recipe decoding together (teleop "
              "--ensemble) against each draw alone: the grasp table's emg-closed row on the "
              "held-out user and on user 7 (draws 1-4 from make_sample_model.py --seed N "
              "in runs/, not shipped)",
              _m(2, True), _m(40, False), ("sim_ensemble",),
              (("stacked", "the same once teleop streams the draws stacked (model/stacked.py; "
                           "frames equal to the separate members' to float32 rounding)"),
               ("draws5", "--models with runs/seed3/... and runs/seed4/... added: five "
                          "draws, against each alone (sim_bench.draw_seed{3,4}*)"),
               ("chosen3", "--models runs/seed3/... sample_data/... runs/seed1/...: the three "
                           "draws that place the most on the other person's table (the same "
                           "three for either person)"),
               ("file_float32", "--models ENS.pt, the same three draws packed into one "
                                "ensemble file with float32 weights (dexemg model ensemble): "
                                "chosen3 trial for trial"),
               ("shipped", "--models sample_data/emg2pose-synthetic-ensemble.pt: the shipped "
                           "ensemble file, the same three draws with float16-stored weights")),
              requires=("runs/seed1/emg2pose-synthetic.pt", "runs/seed2/emg2pose-synthetic.pt")),
    Benchmark("sim/loop_discrimination.py",
              "grasp discrimination of a stored grasp table's EMG loop rows (commanded hold "
              "postures per category against the plans), read off its per-trial holds",
              _s(2, True), _s(2, True), ("loop_discrimination",)),
    Benchmark("sim/sim_emg_loop_speed.py",
              "the EMG closed loop's speed per CPU second against the oracle",
              _s(19, True), _m(3, False), ("sim_emg_loop_speed",)),
    Benchmark("sim/sim_glove.py",
              "the glove row (the operator's glove retargeted through the teleop "
              "loop) beside the oracle and the intent replay, with `--model` the "
              "EMG row, on wave22 and an imported hand, SR with 95 % intervals",
              _m(2, False), _m(20, False), ("sim_glove",),
              (("before", "--trials 10 --conditions trained,unseen,novel --imported-trials 0 "
                "on the commit before the retargeter's wrapping fingers"),
               ("wrap", "the same with the wrapping fingers"),
               ("wrap_ramp_off", "--glove-only --trials 10 --conditions trained,unseen,novel "
                "--imported-trials 0: the glove row alone on the shipped retarget config"),
               ("wrap_ramp", "the same with --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.wrap_ramp.toml (the wrap's squeeze "
                "ramped with the human pair distance, an opt-in)"),
               ("pinky_squeeze", "the same with --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.pinky_squeeze.toml (a 40 mm wrap "
                "squeeze for the pinky, wave22's default since)"),
               ("release_wait", "--glove-only --trials 10 --conditions trained,unseen,novel "
                "--imported-trials 0 once the operator waits for the hand to let go before "
                "withdrawing (ReactionConfig.release_wait_s)"),
               ("aim_set_down", "the same once the operator also aims the set-down at the "
                "object seen in the hand (ReactionConfig.aim_set_down)"),
               ("aim_hand", "the same once the aimed set-down also watches the free digits "
                "hanging below the object (Observation.hand_low_points_m)"),
               ("fall_watch", "the same once the operator also watches the set-down for an "
                "object falling out of the hand (a drop, picked up again)"),
               ("rolling", "the same once objects that roll meet the table and the tray "
                "with rolling resistance (SceneConfig.rolling_resistance)"),
               ("reaim", "the same with a re-grasp re-aimed at where the object lies as the "
                "hand comes over it (measured, not landed)"),
               ("pinky_squeeze_30mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.pinky_squeeze_30mm.toml (30 mm: the "
                "sensitivity of the pinky squeeze)"),
               ("pinky_squeeze_50mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.pinky_squeeze_50mm.toml (50 mm)"),
               ("pinch_5mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.pinch_5mm.toml (a pinch pair sent 5 mm "
                "beyond the human's distance, not to contact: [grasp] pinch_squeeze_m, an "
                "opt-in)"),
               ("pinch_10mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.pinch_10mm.toml (10 mm)"),
               ("pinch_15mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.pinch_15mm.toml (15 mm)"),
               ("contact_40mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.contact_40mm.toml (a thumb-finger pair "
                "enters contact below 40 mm instead of 30: [grasp] project_dist_m, an opt-in)"),
               ("contact_45mm", "the same with "
                "benchmarks/sim/configs/wave22-manus-25.contact_45mm.toml (45 mm)")),
              runs=(("--model", "sample_data/emg2pose-synthetic.pt"),)),
    Benchmark("sim/sim_glove_grasp.py",
              "the glove row's grasp against the oracle's, finger by finger, in the "
              "failing cells: contact force, over-command, closure against the plan, "
              "slip time, free-space thumb-finger gaps",
              _m(1, False), _m(3, False), ("sim_glove_grasp",),
              (("before", "--trials 5 on the commit before the retargeter's wrapping fingers "
                "(pinch pairs only)"),
               ("failing", "--trials 5 on the glove row's failing objects (jar_76mm, bead_22mm, "
                "bracket_long, sponge, soft_pouch, novel cube_20mm) and unseen ball_50mm, with the "
                "closing trace"),
               ("failing_wrap_ramp", "the same with --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.wrap_ramp.toml, and the retargeter's "
                "ms per frame on both configs"),
               ("failing_pinky_squeeze", "the same with --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.pinky_squeeze.toml"),
               ("failing_pinch_off", "--trials 5 --cell unseen:tiny --cell novel:tiny --objects "
                "bead_22mm,cube_20mm --retarget-config wave22-manus-25: the tiny pinches on the "
                "shipped config"),
               ("failing_pinch_5mm", "the same with --retarget-config "
                "benchmarks/sim/configs/wave22-manus-25.pinch_5mm.toml (the pinch's depth "
                "bounded to 5 mm beyond the human's)"),
               ("failing_pinch_10mm", "the same with wave22-manus-25.pinch_10mm.toml"),
               ("failing_pinch_15mm", "the same with wave22-manus-25.pinch_15mm.toml"),
               ("die_pinch_off", "--trials 5 --cell unseen:tiny --objects die_16mm "
                "--retarget-config wave22-manus-25: the 16 mm die on the shipped config"),
               ("die_pinch_10mm", "the same with wave22-manus-25.pinch_10mm.toml"))),
    Benchmark("sim/sim_glove_pinch.py",
              "the pinch's bounded depth ([grasp] pinch_squeeze_m) from the stored runs: the "
              "tiny pinches' closing traces per depth, and the glove rows against the shipped "
              "config's per condition and object, with Fisher's and the paired sign test",
              _s(4, True), _s(4, True), ("sim_glove_pinch",),
              requires=("benchmarks/results/sim/sim_glove.pinky_squeeze.json",
                        "benchmarks/results/sim/sim_glove_grasp.failing_pinch_off.json")),
    Benchmark("sim/sim_paired.py",
              "two stored loop runs of the same trials compared trial by trial: per row the "
              "successes per condition, the trials only one run placed with the sign test, the "
              "outcome transitions, the objects that moved and (fragile rows) the crushes",
              _s(3, True), _s(3, True), ("sim_paired",),
              variants=(("aim_set_down", "--pair grasp=... --pair glove=sim_glove.release_wait."
                         "json:sim_glove.aim_set_down.json --pair fragile_heavy=sim_force_objects."
                         "shipped_ensemble.json:sim_force_objects.shipped_ensemble_aim.json --pair "
                         "packaging=sim_packaging_loop.shipped_ensemble_wait.json:"
                         "sim_packaging_loop.shipped_ensemble_aim.json --pair single_draw="
                         "sim_bench.retrained_pinky_wait.json:sim_bench.retrained_pinky_aim.json "
                         "--pair user7=sim_bench.shipped_ensemble_wait_u7.json:"
                         "sim_bench.shipped_ensemble_aim_u7.json: "
                         "the operator aiming the set-down at the object seen in the hand against "
                         "the stored runs before it, every reacting row"),
                        ("aim_hand", "--pair fragile_heavy=sim_force_objects.shipped_ensemble_"
                         "aim_10.json:sim_force_objects.shipped_ensemble_aim_hand_10.json --pair "
                         "glove=sim_glove.aim_set_down.json:sim_glove.aim_hand.json --pair grasp="
                         "sim_bench.shipped_ensemble_aim.json:sim_bench.shipped_ensemble_aim_hand."
                         "json --pair packaging=sim_packaging_loop.shipped_ensemble_aim_effort."
                         "json:sim_packaging_loop.shipped_ensemble_aim_hand.json --pair "
                         "fragile_heavy_u7=sim_force_objects.shipped_ensemble_aim_10_u7.json:"
                         "sim_force_objects.shipped_ensemble_aim_hand_10_u7.json --pair "
                         "grasp_u7=sim_bench.shipped_ensemble_aim_u7.json:sim_bench.shipped_"
                         "ensemble_aim_hand_u7.json: the aimed "
                         "set-down watching the free digits too, against the object-only aim"),
                        ("aim_push", "--pair packaging=sim_packaging_loop.shipped_ensemble_aim_"
                         "hand.json:sim_packaging_loop.shipped_ensemble_aim_push.json --pair "
                         "packaging_glove=sim_packaging_loop.shipped_ensemble_aim.json:"
                         "sim_packaging_loop.shipped_ensemble_aim_push.json: the push planned at "
                         "the foot of the wall and aimed at it"),
                        ("fall_watch", "--pair grasp=sim_bench.shipped_ensemble_aim_hand.json:"
                         "sim_bench.fall_watch.json --pair glove=sim_glove.aim_hand.json:"
                         "sim_glove.fall_watch.json --pair packaging=sim_packaging_loop.shipped_"
                         "ensemble_aim_push.json:sim_packaging_loop.fall_watch.json --pair wiping="
                         "sim_wiping_loop.shipped_ensemble_aim_push.json:sim_wiping_loop.fall_"
                         "watch.json --pair grasp_u7=sim_bench.shipped_ensemble_aim_hand_u7.json:"
                         "sim_bench.fall_watch_u7.json: the set-down watched for a fall"),
                        ("rolling", "--pair grasp=sim_bench.fall_watch.json:sim_bench.rolling.json "
                         "--pair glove=sim_glove.fall_watch.json:sim_glove.rolling.json --pair "
                         "force=sim_force_objects.fall_watch_10.json:sim_force_objects.rolling_10"
                         ".json --pair packaging=sim_packaging_loop.fall_watch.json:sim_packaging_"
                         "loop.rolling.json --pair wiping=sim_wiping_loop.fall_watch.json:sim_"
                         "wiping_loop.rolling.json --pair grasp_u7=sim_bench.fall_watch_u7.json:"
                         "sim_bench.rolling_u7.json: rolling resistance between objects that roll "
                         "and the table, every row"),
                        ("reaim", "--pair grasp=sim_bench.rolling.json:sim_bench.reaim.json --pair "
                         "grasp_point=sim_bench.rolling.json:sim_bench.reaim2.json --pair glove="
                         "sim_glove.rolling.json:sim_glove.reaim.json --pair force=sim_force_"
                         "objects.rolling_10.json:sim_force_objects.reaim_10.json: the re-grasp "
                         "re-aimed, measured and not landed"),),
              runs=(("--pair", "grasp=sim_bench.shipped_ensemble_wait.json:"
                     "sim_bench.shipped_ensemble_aim.json"),),
              quick_runs=(("--pair", "grasp=sim_bench.shipped_ensemble_wait.json:"
                           "sim_bench.shipped_ensemble_aim.json"),),
              requires=("benchmarks/results/sim/sim_bench.shipped_ensemble_wait.json",
                        "benchmarks/results/sim/sim_bench.shipped_ensemble_aim.json")),
    Benchmark("sim/sim_rolling.py",
              "how far each object that rolls goes on the table when pushed at 10 cm/s or "
              "dropped 85 mm, without and with rolling resistance, against the stopping "
              "distance the rolling coefficient predicts",
              _s(15, True), _s(35, True), ("sim_rolling",)),
    Benchmark("sim/sim_wipe_grasp.py",
              "why the glove wipes 1 of 20: the operator's sponge hold as the retargeter reads "
              "it (human thumb-finger distances, contact, wrap, free-space gaps against the "
              "plan) per contact threshold, the share of the training sessions' frames each "
              "threshold catches, and the stored glove rows of the wiping task and the grasp "
              "table on those thresholds",
              _s(5, True), _s(5, True), ("sim_wipe_grasp",),
              requires=("benchmarks/results/sim/sim_wiping_loop.glove_tasks.json",
                        "benchmarks/results/sim/sim_glove.pinky_squeeze.json")),
    Benchmark("sim/sim_oracle_cells.py",
              "oracle success in the hardest cells, per MuJoCo build",
              _s(7, True), _m(5, False), ("sim_oracle_cells",),
              (("mujoco3.17", "the same cells under MuJoCo 3.17"),)),
    Benchmark("sim/sim_force_objects.py",
              "the fragile and heavy categories: grip force held over the crush "
              "window for the plan, the plan over-closed and the retargeted grip, and "
              "how many the crush judge counts; SR, DR and crush rate with 95 % "
              "intervals for the oracle, the glove, the error replay and (variant "
              "`emg`) the EMG loop rows, latched too (the shipped sample model)",
              _s(27, True), _m(16, True), ("sim_force_objects",),
              (("emg", "--no-margins --latch: the EMG loop rows, latch on too"),
               ("emg_wrap", "--no-margins --latch --effort: the EMG loop rows, latched and "
                            "with effort, on the sample model retrained on wrapping grasps"),
               ("emg_pinky", "the same on the sample model retrained on labels with the "
                             "pinky's 40 mm wrap squeeze"),
               ("bound", "--no-margins --effort --torque-bound: the EMG loop rows with the "
                         "effort row also run with the grip-torque bound"),
               ("shipped_ensemble", "--no-margins --effort --torque-bound --jobs 1 --model "
                "sample_data/emg2pose-synthetic-ensemble.pt: the shipped ensemble file"),
               ("shipped_ensemble_aim", "the same once the operator aims the set-down at the "
                "object seen in the hand (ReactionConfig.aim_set_down)"),
               ("shipped_ensemble_aim_10", "--no-margins --effort --trials 10 --jobs 1 --model "
                "sample_data/emg2pose-synthetic-ensemble.pt with the aimed set-down: 30 trials "
                "per category and row"),
               ("shipped_ensemble_aim_hand_10", "the same once the aimed set-down also watches "
                "the free digits hanging below the object"),
               ("shipped_ensemble_aim_10_u7", "--emg-user 7:0 with the object-only aim (run "
                "on commit 6c32eb1's code): another person's EMG, the paired control"),
               ("shipped_ensemble_aim_hand_10_u7", "--emg-user 7:0, the free digits watched too"),
               ("fall_watch_10", "--no-margins --effort --trials 10 --jobs 1 --model "
                "sample_data/emg2pose-synthetic-ensemble.pt once the operator also watches the "
                "set-down for a fall"),
               ("rolling_10", "the same with rolling resistance between the eggs and balls and "
                "the table"),
               ("reaim_10", "the same with a re-grasp re-aimed at where the object lies "
                "(measured, not landed)")),
              runs=(("--margin-trials", "6", "--trials", "4", "--model",
                     "sample_data/emg2pose-synthetic.pt", "--no-emg-loop"),
                    ("--no-margins", "--trials", "4", "--model",
                     "sample_data/emg2pose-synthetic.pt", "--latch", "--variant", "emg"),
                    ("--no-margins", "--trials", "4", "--model",
                     "sample_data/emg2pose-synthetic.pt", "--latch", "--effort", "--variant",
                     "emg_wrap"),
                    ("--no-margins", "--trials", "4", "--model",
                     "sample_data/emg2pose-synthetic.pt", "--latch", "--effort", "--variant",
                     "emg_pinky"))),
    Benchmark("sim/sim_effort_cause.py",
              "why the decoded grip effort adds nothing: the stored grasp tables' "
              "emg-closed and emg-closed+effort trials paired (sign test), the effort head "
              "against the operator's effort label on a held-out user, and closed-loop "
              "trials of chosen cells at several mapping gains and wrap rules, with a "
              "sub-milliradian gain as the noise floor (the shipped sample model)",
              _s(95, True), _m(30, True), ("sim_effort_cause",),
              (("all_cells", "--part loop --cells all --trials 10 --mappings 1/all,1/distal: "
                             "the effort row, old and new wrap rule, on the 15 cells"),),
              runs=(("--trials", "6"),
                    ("--part", "loop", "--cells", "all", "--trials", "10", "--mappings",
                     "1/all,1/distal", "--variant", "all_cells"))),
    Benchmark("sim/sim_latch.py",
              "the teleop grasp latch: per-finger commanded flexion during holds "
              "against free motion (thresholds, spike runs) with EMG in the open loop, "
              "and the grasp table with EMG in the closed loop latch off vs on (SR "
              "one-shot and with retry, DR, Fisher's exact test; the shipped sample "
              "model)",
              _m(7, False), _m(29, True), ("sim_latch",)),
    # export: interchange formats
    Benchmark("export/export_bench.py",
              "export speed of a 5-minute teleop log as a ROS 2 bag and as a "
              "LeRobot dataset, × real time (target ≥ 50×)",
              _s(6, True), _m(3, False), ("export_bench",)),
    # cli: the command line as a user meets it
    Benchmark("cli/cli_startup.py",
              "wall time, CPU and memory of `dexemg --help`, `info` and `doctor` "
              "against `python -c \"import typer, rich\"`",
              _s(26, True), _m(1, False), ("cli_startup",),
              (("before", "another checkout's src/ (--src OLD/src)"),)),
    Benchmark("cli/config_load.py",
              "start-up cost of the config loader and of each config module "
              "against `import typer, rich`; validation time per file",
              _s(11, True), _s(40, False), ("config_load",)),
    Benchmark("cli/bad_input_matrix.py",
              "175 bad invocations over every command and subcommand (wrong "
              "files, out-of-range and non-numeric options, unknown names, "
              "conflicting options, existing outputs, missing parents, non-finite "
              "EMG, a model for another hand): each must exit 2 with one `error:` "
              "line, leave nothing behind and change no input",
              _s(14, True), _m(3, True), ("bad_input_matrix",)),
    Benchmark("cli/output_faults.py",
              "every writing command under a small file-size limit and two racing "
              "writers per output kind: runs that end in one clean line",
              _m(1, False), _m(9, True), ("output_faults",),
              (("before", "the code before the output rules (--src OLD/src --label REV)"),)),
)

# Files in results/ that a `dexemg` command wrote rather than a script: path → command.
ARTEFACTS: dict[str, str] = {
    "sim/placement_judge_oracle.json":
        "dexemg sim bench --trials 4 --conditions trained,unseen,novel",
    "sim/sim_render_cylinder.png": "dexemg sim render --category cylinder",
    "sim/sim_render_sphere.png": "dexemg sim render --category sphere",
    "sim/sim_emg_loop_sphere.gif": "dexemg sim render --loop --category sphere (docs/sim.md)",
    "sim/sim_emg_loop_sphere_vs_oracle.png": "dexemg sim render --loop --still (docs/sim.md)",
}


def by_name(name: str) -> Benchmark:
    for b in BENCHMARKS:
        if b.name == name:
            return b
    raise SystemExit(f"no benchmark {name!r}; `registry.py --list` names them")


def markdown() -> str:
    """The benchmarks table of docs/benchmarks.md."""
    lines = ["| benchmark | area | measures | quick run | full run | results | variants |",
             "|---|---|---|---|---|---|---|"]
    for b in BENCHMARKS:
        variants = ", ".join(f"`{v}` ({what})" for v, what in b.variants) or "–"
        results = ", ".join(f"`{r}`" for r in b.results)
        needs = (f" Needs {', '.join(f'`{p}`' for p in b.requires)}." if b.requires else "") + (
            f" A full run needs {', '.join(f'`{p}`' for p in b.requires_full)}."
            if b.requires_full else "")
        lines.append(f"| `benchmarks/{b.script}` | {b.area} | {b.measures}.{needs} | "
                     f"{b.quick.text()} | {b.full.text()} | {results} | {variants} |")
    return "\n".join(lines) + "\n"


DOCS = common.ROOT / "docs" / "benchmarks.md"
BEGIN = ("<!-- generated by benchmarks/registry.py --markdown; edit the registry, not this "
         "table -->\n")
END = "<!-- end of generated table -->\n"


def docs_with_table(text: str) -> str:
    """docs/benchmarks.md's text with the generated table between its markers replaced."""
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    if not rest or not tail and END not in rest:
        raise SystemExit(f"{common.project_path(DOCS)} lacks the generated-table markers")
    return head + BEGIN + markdown() + END + tail


def commands(b: Benchmark, quick: bool) -> list[list[str]]:
    """The command lines of a quick or full run of `b`."""
    if quick:
        return [[sys.executable, str(b.path), "--quick", *args] for args in b.quick_runs]
    return [[sys.executable, str(b.path), *args] for args in b.runs]


def run(mode: str, only: list[str] | None) -> int:
    """Run the benchmarks one after the other; the exit status says whether all passed."""
    chosen = [by_name(n) for n in only] if only else list(BENCHMARKS)
    failed, skipped = [], []
    for b in chosen:
        needs = b.requires + (b.requires_full if mode == "full" else ())
        missing = [p for p in needs if not (common.ROOT / p).exists()]
        if missing:
            print(f"== {b.name}: skipped, needs {', '.join(missing)}", flush=True)
            skipped.append(b.name)
            continue
        for cmd in commands(b, mode == "quick"):
            shown = " ".join(common.project_path(c) if c.startswith("/") else c for c in cmd[1:])
            print(f"== {shown}", flush=True)
            t0 = time.perf_counter()
            rc = subprocess.run(cmd, cwd=common.ROOT).returncode
            print(f"== {b.name}: exit {rc} in {time.perf_counter() - t0:.0f} s", flush=True)
            if rc:
                failed.append(b.name)
    print(f"== {len(chosen) - len(failed) - len(skipped)} ran, {len(skipped)} skipped"
          + (f", failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", action="store_true", help="print the docs table")
    ap.add_argument("--update-docs", action="store_true",
                    help="rewrite the table in docs/benchmarks.md from this list")
    ap.add_argument("--list", action="store_true", help="print the benchmarks' names")
    ap.add_argument("--run", choices=("quick", "full"), help="run the benchmarks")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="with --run: these benchmarks")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(), end="")
    elif args.update_docs:
        common.write_text(DOCS, docs_with_table(DOCS.read_text()))
    elif args.list:

        print("\n".join(b.name for b in BENCHMARKS))
    elif args.run:
        sys.exit(run(args.run, args.only))
    else:
        ap.print_help()


if __name__ == "__main__":
    main()
