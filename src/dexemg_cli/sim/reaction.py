"""The operator in the loop: plans a grasp-and-place, watches the scene late, corrects by intent.

The operator's output is a *human* intent, never robot joints: finger postures of the human hand
(`sim.intent`), fingertip forces and the wrist path, evaluated at any times by the synthetic
physiology that turns them into EMG. The operator acts on the scene one visuomotor delay
after seeing it: a correction is a change of that intent from then on (`action_time`):

- squeeze: the grasp phase is over and the hand still does not touch the object, or the object
  does not rise with the hand → more flexion intent (closure gain up) and more grip force
  (grip-force gain up);
- tighten: the object slips in the hand while it is carried (it moved `slip_m` from where it
  sat when the carrying began, or since the last tighten) → closure and grip-force gain up;
- retry: the object was dropped while carried (it moved `SLIP_DISTANCE_M` from where it sat
  when the carrying began) or was not up by the end of the lift (as the benchmark judges) →
  open, back off, re-plan the approach to where the object now lies and grasp again, within a
  retry budget, keeping the tighter grip;
- wait: the object is set down and the operator has opened their hand, but the robot hand
  still touches it when the withdrawal is due → the wrist stays where it is (the hand open in
  intent) until the hand is seen to have let go, then withdraws one visuomotor delay later;
  at most `release_wait_s`. A person does not pull the hand away while it visibly still holds
  what it has just set down; with a delayed view of a remote hand, teleoperators move and
  wait (Sheridan 1993, IEEE Trans. Robot. Autom. 9:592).
- aim: one delay before the place begins, the object is seen elsewhere in the hand than the
  grasp put it (slid aside, slipped down) → the place and what follows shift so that the object,
  not the hand, is set down where the plan sets it, onto the surface (never downward); and
  higher still if a digit that does not touch the object hangs below it (a thumb curled under
  an egg), so that the digit, not the wrist's full descent, meets the surface. A person places
  an object by watching it and the hand around it; a remote hand gives no touch to feel the
  surface with.

Carried means a grasp's transport, and every step of a long-horizon task taken with the object
in the hand (`Attempt.holds`: the wiping strokes). Such a step takes the slip reference where
the previous held step left it, or where the object sits when the first held step begins (the
sponge sits elsewhere in the hand once pressed onto the region than during the transport). One
watcher serves the grasp benchmark and the long-horizon tasks.

Corrections are discrete (one per `correction_interval_s`, the time a person needs to see the
effect of the last one) and ramp in over `ramp_s` with a minimum-jerk profile.

Grip force has its own gain. A person who sees the object slip squeezes mostly by force: the
fingers already rest on the object, so the posture barely changes while the fingertip forces
rise. Each squeeze or tighten adds half the holding force (`squeeze_force_gain`,
`tighten_force_gain`), up to 3× it (`max_force_gain`; people hold objects at about twice the
slip force, Johansson & Westling 1984, Exp. Brain Res. 56:550, and raise the margin after a
slip). The forces only feed the synthetic physiology: the EMG is the one way they reach the
robot (EMG → model's effort output → teleop's effort mapping).

Visuomotor delay: 0.25 s by default. Visually guided corrections of an ongoing hand movement
start 150–300 ms after the visual change in reaching and grasping experiments (Paulignan et al.
1991, Exp. Brain Res. 83:502; Saunders & Knill 2004, Exp. Brain Res. 154:344); reacting to an
object slipping seen on a screen, without touch, sits at the slow end of that range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD, HumanHand
from dexemg_cli.rotations import quat_xyzw_to_matrix
from dexemg_cli.sim.intent import human_posture
from dexemg_cli.sim.judges import GRASPED_HEIGHT_M, SLIP_DISTANCE_M
from dexemg_cli.sim.objects import SimObject
from dexemg_cli.sim.scene import TABLE_TOP_Z_M
from dexemg_cli.sim.script import (
    PLACE_CLEARANCE_M,
    PUSH_TIP_CLEARANCE_M,
    TrialScript,
    grasp_plan,
)
from dexemg_cli.synth.numeric import min_jerk

GRAVITY_M_S2 = 9.81
FRICTION = 0.8  # assumed finger–object friction for the intended grip force


@dataclass(frozen=True)
class ReactionConfig:
    """How the operator reacts; `enabled=False` is the open-loop operator (plan only)."""

    enabled: bool = True
    visuomotor_delay_s: float = 0.25
    squeeze_gain: float = 0.15  # closure gain added when the fingers have not closed on it
    tighten_gain: float = 0.2  # closure gain added on a slip (grasp transport, wiping strokes)
    max_gain: float = 1.6  # more flexion than this is beyond the human joint range anyway
    squeeze_force_gain: float = 0.5  # grip force added by a squeeze, × the holding force
    tighten_force_gain: float = 0.5  # grip force added by a tighten, × the holding force
    max_force_gain: float = 3.0  # at most this × the holding force
    correction_interval_s: float = 0.4  # about the time to see the last correction's effect
    ramp_s: float = 0.3  # a deliberate change of grip force builds up over a few 100 ms
    slip_m: float = 0.012  # a third of the drop distance: creep visible well before a loss
    retries: int = 2  # attempts after the first (the long-horizon tasks cap it at 1)
    open_s: float = 0.5  # opening and backing off before a re-approach
    # the longest the wrist waits, still, for the hand to let go of what it set down before
    # withdrawing (0: never waits)
    release_wait_s: float = 1.0
    # aim the set-down at the object as seen in the hand, not at the plan's hand position:
    # seen one delay before the place begins, the place shifts by how far the object has moved
    # in the hand since the hand closed on it (slid aside, slipped down), so that it is set
    # down where the plan sets it and onto the surface; never lower than planned
    aim_set_down: bool = True
    aim_min_m: float = 0.005  # a smaller offset is not seen on the operator's view, nor aimed
    # aim a push (packaging's) at the foot of the box's wall: the open hand seen coming down
    # behind the box with its lowest point higher than the plan's is lowered
    aim_push: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.visuomotor_delay_s <= 2.0:
            raise DexemgError("visuomotor delay must be within 0-2 s")
        if self.retries < 0:
            raise DexemgError("the retry budget cannot be negative")
        if min(self.squeeze_force_gain, self.tighten_force_gain) < 0 or self.max_force_gain < 1:
            raise DexemgError("grip-force gains must be ≥ 0 and max_force_gain ≥ 1")
        if not 0.0 <= self.release_wait_s <= 10.0:
            raise DexemgError("release_wait_s must be within 0-10 s")
        if not 0.0 <= self.aim_min_m <= SLIP_DISTANCE_M:
            raise DexemgError(f"aim_min_m must be within 0-{SLIP_DISTANCE_M} m")


@dataclass(frozen=True)
class Observation:
    """What the scene looked like at `t_s` (trial time), as the operator can see it."""

    t_s: float
    touching: bool
    object_m: np.ndarray  # (3,) world
    object_in_wrist_m: np.ndarray  # (3,) the object's centre in the wrist frame
    object_yaw_rad: float
    wrist_m: np.ndarray | None = None  # (3,) world: where the robot's wrist is, as seen
    # (n, 3) world: the lowest point of each part of the robot hand, as seen, and (n,) which
    # of those parts touch the object
    hand_low_points_m: np.ndarray | None = None
    hand_touching: np.ndarray | None = None


@dataclass(eq=False)
class Attempt:
    """One reach-grasp-lift-place; `t0_s` is trial time at script time 0."""

    script: TrialScript
    t0_s: float
    open_h: np.ndarray  # (20,) human open posture
    closed_h: np.ndarray  # (20,) human grasp posture
    force_n: np.ndarray  # (5,) intended fingertip forces at closure 1
    opening_from_s: float | None = None  # retries: open the previous grasp from this time
    rest_m: np.ndarray | None = None  # (3,) where the object lay when the attempt began
    grasp_wrist_m: np.ndarray | None = None  # (3,) the robot's wrist seen as the lift began
    held_offset_m: np.ndarray | None = None  # object in wrist frame when the lift ended
    lift_offset_m: np.ndarray | None = None  # the same, reset after each tighten (slip ref.)
    held_in_hand_m: np.ndarray | None = None  # (3,) world: object less wrist as seen, then
    failed: bool = False
    holds: bool = False  # a task step taken with the object in the hand (wiping strokes)
    # the wait before withdrawing (trial times): the script stands still from `wait_from_s`
    # until `wait_until_s`, then goes on where it stopped
    wait_from_s: float | None = None
    wait_until_s: float | None = None
    # the aimed set-down: a world shift (3,) of the wrist path, ramped in from trial time
    # `aim_s` (`ReactiveOperator.aim_shift_m`); `aimed` once the aim was decided (a shift or none)
    aim_m: np.ndarray | None = None
    aim_s: float = np.inf
    aimed: bool = False

    @property
    def rest_z_m(self) -> float | None:
        """The object's height where it lay when the attempt began."""
        return None if self.rest_m is None else float(self.rest_m[2])

    def script_time(self, t_s: float | np.ndarray) -> np.ndarray:
        """Script time at trial time(s) `t_s`: since `t0_s`, less the wait when past it."""
        t = np.asarray(t_s, np.float64) - self.t0_s
        if self.wait_from_s is None or self.wait_until_s is None:
            return t
        w0, w1 = self.wait_from_s - self.t0_s, self.wait_until_s - self.t0_s
        return np.where(t < w0, t, np.where(t < w1, w0, t - (w1 - w0)))

    @property
    def waited_s(self) -> float:
        if self.wait_from_s is None or self.wait_until_s is None:
            return 0.0
        return self.wait_until_s - self.wait_from_s

    def phase(self, t_s: float) -> str:
        i, _ = self.script.phase_at(float(self.script_time(t_s)))
        return self.script.phase_names[i]

    def wrist_at_start_of(self, phase: str) -> np.ndarray:
        """(3,) the script's wrist where `phase` begins (its waypoint; no aim, no wait)."""
        return self.script.waypoints_m[self.script.phase_names.index(phase)]

    def start_of(self, phase: str) -> float:
        return self.t0_s + self.script.phase_starts_s[self.script.phase_names.index(phase)]

    @property
    def end_s(self) -> float:
        return self.t0_s + self.script.duration_s + self.waited_s


@dataclass(eq=False)
class ReactiveOperator:
    """Intent over trial time for `dexemg_cli.synth` (`evaluate`), corrections from `watch`.

    `replan(object_xy_m, yaw_rad, start_m)` gives the TrialScript of a new attempt (the
    benchmark's planner); `joint_names` is the scene's order.
    """

    first: TrialScript
    obj: SimObject
    joint_names: tuple[str, ...]
    hand: HumanHand
    replan: Callable[[tuple[float, float], float, np.ndarray], TrialScript]
    config: ReactionConfig = field(default_factory=ReactionConfig)
    lead_in_s: float = 1.0
    emg_lookahead_s: float = 0.0  # how far ahead of the clock the intent is already used
    attempts: list[Attempt] = field(default_factory=list)
    corrections: list[tuple[float, str, float]] = field(default_factory=list)  # (t_s, kind, Δ)
    events: list[tuple[float, str, str]] = field(default_factory=list)  # (t_s, kind, phase seen)
    segments: list = field(default_factory=list)  # no /task/segment annotations
    _history: list[Observation] = field(default_factory=list)
    _last_correction_s: float = -1e9

    def __post_init__(self) -> None:
        self.attempts.append(self._attempt(self.first, 0.0))
        self._wrist_rotvec = np.zeros(3)

    # -- planning ---------------------------------------------------------------------------
    def _attempt(self, script: TrialScript, t0_s: float) -> Attempt:
        plan = grasp_plan(self.obj.category)
        # the intent comes from the plan (on a hand other than wave22: its wave22 plan)
        names, plan_open, plan_closed = script.plan(self.joint_names)
        open_h = human_posture(plan_open, names, self.hand)
        closed_h = human_posture(plan_closed, names, self.hand, seed_rad=open_h)
        n = len(plan.fingers)
        # Hold the weight with friction on n fingertips, with a safety margin of 2 (people
        # grip about twice the slip force) and at least 1.5 N per finger.
        per_finger = max(1.5, 2.0 * self.obj.mass_kg * GRAVITY_M_S2 / (FRICTION * n))
        force = np.array([per_finger if f in plan.fingers else 0.3
                          for f in ("thumb", "index", "middle", "ring", "pinky")])
        return Attempt(script, t0_s, open_h, closed_h, force)

    def append(self, script: TrialScript, t0_s: float, grip: bool = False) -> Attempt:
        """Follow `script` from trial time `t0_s` on (the next step of a long-horizon task);
        `grip`: the object stays in the hand (wiping strokes: the grasp's force kept, slips and
        drops watched as in a transport), else none (an open-hand push)."""
        attempt = self._attempt(script, t0_s)
        attempt.holds = grip
        if not grip:
            attempt.force_n = np.zeros(5)
        self.attempts.append(attempt)
        return attempt

    @property
    def end_s(self) -> float:
        """Trial time at which the operator is done (the last attempt's end)."""
        return self.attempts[-1].end_s

    # -- intent -----------------------------------------------------------------------------
    def gain(self, t_s: np.ndarray) -> np.ndarray:
        """Closure gain (n,) at trial times t_s: 1 plus every correction ramped in."""
        g = np.ones_like(t_s)
        for t_k, _, delta in self.corrections:
            g += delta * min_jerk((t_s - t_k) / self.config.ramp_s)
        return np.minimum(g, self.config.max_gain)

    def force_gain(self, t_s: np.ndarray) -> np.ndarray:
        """Grip-force gain (n,) at trial times t_s: 1 plus every squeeze and tighten's force
        step ramped in (the same ramp as the posture), capped at `max_force_gain`."""
        cfg = self.config
        step = {"squeeze": cfg.squeeze_force_gain, "tighten": cfg.tighten_force_gain}
        g = np.ones_like(t_s)
        for t_k, kind, _ in self.corrections:
            g += step.get(kind, 0.0) * min_jerk((t_s - t_k) / cfg.ramp_s)
        return np.minimum(g, cfg.max_force_gain)

    def wrist(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Wrist position (3,) and quaternion wxyz (4,) the operator intends at trial time t_s.

        While opening before a retry the wrist backs off from where the grasp failed to the
        new plan's start (minimum jerk)."""
        a = self._attempt_at(t_s)
        if a.opening_from_s is not None and t_s < a.t0_s:
            prev = self.attempts[self.attempts.index(a) - 1]
            p0, q0 = self.planned_wrist(prev, a.opening_from_s)
            p1, q1 = a.script.wrist(0.0)
            s = float(min_jerk((t_s - a.opening_from_s) / max(a.t0_s - a.opening_from_s, 1e-9)))
            q1 = q1 if np.dot(q0, q1) >= 0 else -q1
            quat = (1 - s) * q0 + s * q1
            return (1 - s) * p0 + s * p1, quat / np.linalg.norm(quat)
        return self.planned_wrist(a, t_s)

    def planned_wrist(self, a: Attempt, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Wrist position (3,) and quaternion wxyz (4,) of attempt `a` at trial time `t_s`:
        its script (less any wait) plus the aimed set-down's shift."""
        position, quat = a.script.wrist(max(0.0, float(a.script_time(t_s))))
        return position + self.aim_shift_m(a, t_s)[0], quat

    def aim_shift_m(self, a: Attempt, t_s: float | np.ndarray) -> np.ndarray:
        """(n, 3) world shift of attempt `a`'s wrist at trial times `t_s`: its aim ramped in
        over `ramp_s` from when it acts (zeros before, and without an aim)."""
        t = np.atleast_1d(np.asarray(t_s, np.float64))
        if a.aim_m is None:
            return np.zeros((len(t), 3))
        return min_jerk((t - a.aim_s) / self.config.ramp_s)[:, None] * a.aim_m[None]

    def _attempt_at(self, t_s: float) -> Attempt:
        for a in reversed(self.attempts):
            start = a.opening_from_s if a.opening_from_s is not None else a.t0_s
            if t_s >= start:
                return a
        return self.attempts[0]

    def evaluate(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Intent at times since the stream start (s): q (n, 20), force_n (n, 5), wrist_pos_m
        (n, 3), wrist_rotvec (n, 3) — the keys the synthetic physiology reads. Vectorised per
        attempt (the physiology asks for a few hundred samples at a time)."""
        t = np.asarray(t_s, np.float64) - self.lead_in_s  # trial time
        n = len(t)
        closure = np.zeros(n)
        open_h = np.zeros((n, 20))
        span = np.zeros((n, 20))
        force = np.zeros((n, 5))
        pos = np.zeros((n, 3))
        starts = [-np.inf] + [a.opening_from_s if a.opening_from_s is not None else a.t0_s
                              for a in self.attempts[1:]] + [np.inf]
        for k, a in enumerate(self.attempts):
            m = (t >= starts[k]) & (t < starts[k + 1])
            if not m.any():
                continue
            tk = np.maximum(a.script_time(t[m]), 0.0)
            c = script_closure(a.script, tk)
            p = script_wrist_m(a.script, tk) + self.aim_shift_m(a, t[m])
            o_h = np.tile(a.open_h, (len(tk), 1))
            sp = np.tile(a.closed_h - a.open_h, (len(tk), 1))
            f = np.tile(a.force_n, (len(tk), 1))
            if a.opening_from_s is not None:  # opening the failed grasp, backing off
                opening = t[m] < a.t0_s
                if opening.any():
                    prev = self.attempts[k - 1]
                    frac = (t[m][opening] - a.opening_from_s) / max(a.t0_s - a.opening_from_s,
                                                                    1e-9)
                    c0 = prev.script.closure(a.opening_from_s - prev.t0_s)
                    c[opening] = c0 * (1.0 - min_jerk(frac))
                    p[opening] = [self.wrist(float(x))[0] for x in t[m][opening]]
                    o_h[opening] = prev.open_h
                    sp[opening] = prev.closed_h - prev.open_h
                    f[opening] = prev.force_n
            closure[m], pos[m], open_h[m], span[m], force[m] = c, p, o_h, sp, f
        level = closure * self.gain(t)
        q = np.clip(open_h + level[:, None] * span, HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD)
        grip = closure * self.force_gain(t)
        return {"q": q, "force_n": force * grip[:, None], "wrist_pos_m": pos,
                "wrist_rotvec": np.tile(self._wrist_rotvec, (n, 1))}

    # -- watching ---------------------------------------------------------------------------
    def see(self, obs: Observation) -> None:
        """Record what the scene shows now (the operator acts on it one delay later)."""
        self._history.append(obs)
        a = self._attempt_at(obs.t_s)
        if a.rest_m is None and obs.t_s >= a.t0_s:
            a.rest_m = np.array(obs.object_m, np.float64)
        if (a.grasp_wrist_m is None and obs.wrist_m is not None and "lift" in a.script.phase_names
                and obs.t_s >= a.start_of("lift")):
            a.grasp_wrist_m = np.array(obs.wrist_m, np.float64)

    def action_time(self, seen_s: float, now_s: float) -> float:
        """When a reaction to what was seen at `seen_s` changes the intent: one visuomotor
        delay later, and never before the intent not yet generated (`emg_lookahead_s` past
        `now_s`; only a delay shorter than the lookahead makes this later)."""
        return max(seen_s + self.config.visuomotor_delay_s, now_s + self.emg_lookahead_s)

    def watch(self, t_s: float) -> str | None:
        """Look at the newest observation at trial time t_s and decide on a correction; it
        changes the intent from `action_time` on (the physiology generates EMG ahead of the
        clock, so the decision is taken as soon as the scene is seen and scheduled exactly one
        visuomotor delay after it). Returns its kind (also logged in `events` at the time it
        acts, with the phase it was seen in)."""
        if not self.config.enabled or not self._history:
            return None
        obs = self._history[-1]
        if obs.t_s < 0:
            return None
        a = self._attempt_at(obs.t_s)
        if a is not self.attempts[-1] or a.failed or obs.t_s < a.t0_s or a.rest_z_m is None:
            return None
        act_s = self.action_time(obs.t_s, t_s)
        if a.holds:
            kind = self._watch_held(act_s, obs, a)
        elif "transport" in a.script.phase_names:
            kind = self._watch_grasp(act_s, obs, a)
        elif "push" in a.script.phase_names:
            kind = self._aim_push(act_s, obs, a)  # nothing held: only the hand to watch
        else:
            return None
        if kind is not None:
            self.events.append((round(act_s, 3), kind, a.phase(obs.t_s)))
        return kind

    def _watch_grasp(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """Lift: squeeze when the fingers have not closed on it; transport: carried."""
        phase = a.phase(obs.t_s)
        assert a.rest_z_m is not None  # the caller watches only attempts with a rest height
        risen = float(obs.object_m[2]) - a.rest_z_m
        if phase == "lift":
            # During the lift an object that lags the hand is not yet lost (soft ones come up
            # late): that calls for a squeeze.
            if t_s - self._last_correction_s < self.config.correction_interval_s:
                return None
            if not obs.touching or risen < 0.5 * self._wrist_risen_m(a, obs.t_s) - 0.005:
                return self._correct(t_s, "squeeze", self.config.squeeze_gain)
            return None
        if phase in ("release", "retreat", "settle"):
            return self._watch_release(t_s, obs, a)
        if phase in ("transport", "place") and not a.aimed and self._aim_due(obs.t_s, a):
            aimed = self._aim_set_down(t_s, obs, a, risen)
            if aimed is not None:
                return aimed  # else this tick is watched as any other: a drop is still seen
        if phase == "place":
            return self._watch_set_down(t_s, obs, a)
        if phase != "transport":
            return None
        if a.held_offset_m is None:
            a.held_offset_m = obs.object_in_wrist_m.copy()  # where it sits in the hand, lifted
            a.lift_offset_m = a.held_offset_m.copy()
            a.held_in_hand_m = _seen_in_hand_m(obs)
        if risen < GRASPED_HEIGHT_M:  # not up when the lift is over: a miss, as judged
            return self.retry(t_s, obs)
        return self._watch_carried(t_s, obs, a)

    def _watch_set_down(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """The place, until the release begins: an object that falls out of the hand on the
        way down is a drop (as the judge has it), and a person who sees it fall picks it up
        again where it lies. Fallen means it hangs `SLIP_DISTANCE_M` lower under the wrist than
        when it was carried: an object set onto the surface, or a sponge pressed up into the
        hand, only rises in the hand and is never taken for one."""
        seen_m = _seen_in_hand_m(obs)
        if a.held_in_hand_m is None or seen_m is None:
            return None
        if a.held_in_hand_m[2] - seen_m[2] >= SLIP_DISTANCE_M:
            return self.retry(t_s, obs)
        return None

    def _aim_due(self, seen_s: float, a: Attempt) -> bool:
        """Whether the set-down is to be aimed on what is seen at `seen_s`: one delay before the
        place begins, on a grasp that sets its object down (a wiping pick presses it instead)."""
        names = a.script.phase_names
        if not self.config.aim_set_down or "place" not in names or "release" not in names:
            return False
        return seen_s >= a.start_of("place") - self.config.visuomotor_delay_s

    def looks_at_hand(self, t_s: float) -> bool:
        """Whether the look at trial time `t_s` takes in the hand around the object (the
        set-down is about to be aimed): only then is the hand's pose worth measuring for
        `Observation.hand_low_points_m` / `hand_touching`."""
        a = self._attempt_at(t_s)
        return self.config.enabled and not a.aimed and (self._aim_due(t_s, a)
                                                        or self._push_aim_due(t_s, a))

    def _push_aim_due(self, seen_s: float, a: Attempt) -> bool:
        """Whether a push is to be aimed on what is seen at `seen_s`: as the hand comes down
        behind the box, so that the aim (one delay later, ramped in over `ramp_s`) is in full
        when the push begins."""
        if not self.config.aim_push or "push" not in a.script.phase_names:
            return False
        cfg = self.config
        return seen_s >= a.start_of("push") - cfg.visuomotor_delay_s - cfg.ramp_s

    def _aim_push(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """Aim the push at the foot of the box's wall: the plan puts the open hand's lowest
        point (its straight fingertips) `PUSH_TIP_CLEARANCE_M` above the table. Decoded fingers
        that curl hold it higher, and the push rides over the wall into what lies in the box (a
        can pushed over inside an unmoved box). Seen as the hand comes down, the push and what
        follows are lowered by how much higher than planned the hand's lowest point would be;
        never raised (the plan's straight fingers reach lowest), at most by the drop distance."""
        if a.aimed or not self._push_aim_due(obs.t_s, a):
            return None
        a.aimed = True
        if obs.hand_low_points_m is None or obs.wrist_m is None:
            return None
        push_z_m = float(a.wrist_at_start_of("push")[2])
        high_m = push_z_m - _hang_below_wrist_m(obs) - (TABLE_TOP_Z_M + PUSH_TIP_CLEARANCE_M)
        if high_m < self.config.aim_min_m:
            return None
        a.aim_m = np.array([0.0, 0.0, -min(high_m, SLIP_DISTANCE_M)])
        a.aim_s = t_s
        return "aim"

    def _aim_set_down(self, t_s: float, obs: Observation, a: Attempt,
                      risen_m: float) -> str | None:
        """Aim the set-down at the object seen in the hand: the plan sets the object down where
        it lay, moved by the wrist's path from where the hand closed on it; it will be set down
        where it is seen, moved by what is left of that path. So the place (and what follows)
        shifts by how far the object has moved in the hand since the hand closed on it (both
        seen on the robot's wrist). Upward by what the object hangs lower than the plan's
        clearance above the surface, so that it is set onto the surface, not released above
        it (a tall bottle let go 6 mm up topples); never downward (an object seen higher in the
        hand than planned is let go a little higher, not pushed, fingers first, into it).

        A person sets an object down by watching it, not their hand; with a remote hand and no
        touch, the view is all there is. Without this, an object that slipped down in the hand
        during the transport is driven into the surface by the rest of the planned descent,
        with the fingers under it pinned there (a 76 mm jar at 600 N of hand–object force,
        its pinky held against the jar until the wrist withdrew). The hand around the object is
        watched too: a digit that does not touch the object but hangs below it (a decoded thumb
        curled under an egg) meets the surface first, and the rest of the descent pushes it up
        into the object against the palm (256 N on a 70 g egg, on a wrist this stiff); the
        set-down is raised until that digit comes down onto the surface, no lower."""
        a.aimed = True
        if not obs.touching or risen_m < GRASPED_HEIGHT_M or a.rest_m is None \
                or a.grasp_wrist_m is None or obs.wrist_m is None:
            return None  # nothing held to aim with (the transport's watcher decides)
        # both on the robot's wrist as seen, not on the intent, which the arm follows late
        # (1-3 mm as the transport ends)
        planned_in_hand = a.rest_m - a.grasp_wrist_m
        seen_in_hand = _seen_in_hand_m(obs)
        assert seen_in_hand is not None  # the wrist is seen (checked above)
        # the plan lets go PLACE_CLEARANCE_M above the surface: an object hanging lower in the
        # hand than that is set down onto the surface, no lower
        shift = planned_in_hand - seen_in_hand
        shift[2] = max(shift[2] - PLACE_CLEARANCE_M, _free_digit_below_surface_m(obs, a), 0.0)
        size = float(np.linalg.norm(shift))
        if size < self.config.aim_min_m:
            return None
        a.aim_m = shift * min(1.0, SLIP_DISTANCE_M / size)
        a.aim_s = t_s
        return "aim"

    def _watch_release(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """Set down: seen still touched by the hand when the withdrawal is due (from one delay
        before it) → wait, the wrist still; seen let go while waiting → withdraw (acting, as
        every reaction, one delay after seen), at most `release_wait_s` after the wait began."""
        cfg = self.config
        if cfg.release_wait_s <= 0 or "retreat" not in a.script.phase_names:
            return None
        if a.wait_from_s is None:
            retreat_s = a.start_of("retreat")
            if obs.touching and obs.t_s >= retreat_s - cfg.visuomotor_delay_s:
                a.wait_from_s = max(t_s, retreat_s)
                a.wait_until_s = a.wait_from_s + cfg.release_wait_s
                return "wait"
            return None
        assert a.wait_until_s is not None
        if obs.touching or obs.t_s < a.wait_from_s or t_s >= a.wait_until_s:
            return None
        a.wait_until_s = t_s  # the intent up to now has been generated as still waiting
        return "withdraw"

    def _watch_held(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """A task step with the object in the hand: carried from the previous held step's
        references, or from where it sits when the first held step begins."""
        if a.held_offset_m is None:
            prev = self.attempts[self.attempts.index(a) - 1]
            if prev.holds and prev.held_offset_m is not None:
                a.held_offset_m, a.lift_offset_m = prev.held_offset_m, prev.lift_offset_m
            else:
                a.held_offset_m = obs.object_in_wrist_m.copy()
                a.lift_offset_m = a.held_offset_m.copy()
        return self._watch_carried(t_s, obs, a)

    def _watch_carried(self, t_s: float, obs: Observation, a: Attempt) -> str | None:
        """Dropped (moved the benchmark's drop distance in the hand) → retry; slipping (moved
        `slip_m` since the last reference) → tighten."""
        lost = float(np.linalg.norm(obs.object_in_wrist_m - a.held_offset_m))
        if lost >= SLIP_DISTANCE_M:
            return self.retry(t_s, obs)
        if t_s - self._last_correction_s < self.config.correction_interval_s:
            return None
        if float(np.linalg.norm(obs.object_in_wrist_m - a.lift_offset_m)) >= self.config.slip_m:
            a.lift_offset_m = obs.object_in_wrist_m.copy()  # judge the next slip from here
            return self._correct(t_s, "tighten", self.config.tighten_gain)
        return None

    @staticmethod
    def _wrist_risen_m(a: Attempt, t_s: float) -> float:
        """How far the planned wrist has risen since the lift began (only asked mid-lift)."""
        lift_s = a.start_of("lift")
        return float(a.script.wrist(t_s - a.t0_s)[0][2] - a.script.wrist(lift_s - a.t0_s)[0][2])

    def _correct(self, t_s: float, kind: str, delta: float) -> str | None:
        later = np.array([t_s + self.config.ramp_s])
        if (float(self.gain(later)[0]) >= self.config.max_gain
                and float(self.force_gain(later)[0]) >= self.config.max_force_gain):
            return None  # nothing left to add: posture and grip force both at their caps
        self.corrections.append((t_s, kind, delta))
        self._last_correction_s = t_s
        return kind

    def grasps(self) -> int:
        """Grasp attempts so far (task steps such as pushes and strokes are not attempts)."""
        return sum("transport" in a.script.phase_names for a in self.attempts)

    def retry(self, t_s: float, obs: Observation) -> str | None:
        """Give up the current attempt: open, back off and re-grasp where the object lies, if
        the retry budget allows (returns "retry") — else "give-up"."""
        a = self.attempts[-1]
        a.failed = True
        if not self.config.enabled or self.grasps() > self.config.retries:
            return "give-up"
        if not np.isfinite(obs.object_m).all() or obs.object_m[2] < 0.0:
            return "give-up"  # off the table: nothing to re-approach
        start, _ = self.planned_wrist(a, t_s)
        lifted = np.asarray(start) + np.array([0.0, 0.0, 0.03])  # back off upward while opening
        script = self.replan((float(obs.object_m[0]), float(obs.object_m[1])),
                             obs.object_yaw_rad, lifted)
        retry = self._attempt(script, t_s + self.config.open_s)
        retry.opening_from_s = t_s
        self.attempts.append(retry)
        self._last_correction_s = t_s
        return "retry"


def _seen_in_hand_m(obs: Observation) -> np.ndarray | None:
    """(3,) world: where the object is seen relative to the robot's wrist (its position less
    the wrist's, not turned into the wrist frame); None when the view has no wrist."""
    if obs.wrist_m is None:
        return None
    return np.asarray(obs.object_m, np.float64) - np.asarray(obs.wrist_m, np.float64)


def _phase_index(script: TrialScript, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised `TrialScript.phase_at`: (phase index, fraction) per time."""
    starts = np.asarray(script.phase_starts_s)
    ends = np.append(starts[1:], script.duration_s)
    i = np.clip(np.searchsorted(starts, t_s, side="right") - 1, 0, len(starts) - 1)
    frac = np.clip((t_s - starts[i]) / np.maximum(ends[i] - starts[i], 1e-9), 0.0, 1.0)
    return i, frac


def script_closure(script: TrialScript, t_s: np.ndarray) -> np.ndarray:
    """Vectorised `TrialScript.closure` (n,)."""
    i, frac = _phase_index(script, t_s)
    names = np.asarray(script.phase_names)[i]
    out = np.ones(len(t_s))
    out[np.isin(names, ("reach", "approach", "retreat", "settle"))] = 0.0
    g = names == "grasp"
    out[g] = min_jerk(frac[g])
    r = names == "release"
    out[r] = 1.0 - min_jerk(frac[r])
    return out


def script_wrist_m(script: TrialScript, t_s: np.ndarray) -> np.ndarray:
    """Vectorised wrist position of `TrialScript.wrist` (n, 3)."""
    i, frac = _phase_index(script, t_s)
    a = min_jerk(frac)[:, None]
    return (1 - a) * script.waypoints_m[i] + a * script.waypoints_m[i + 1]


def yaw_of(quat_wxyz: np.ndarray) -> float:
    """Heading (rad) of a body's x axis in the world xy plane."""
    w, x, y, z = np.asarray(quat_wxyz, float)
    r = quat_xyzw_to_matrix(np.array([x, y, z, w]))
    return float(np.arctan2(r[1, 0], r[0, 0]))


def _free_digit_below_surface_m(obs: Observation, a: Attempt) -> float:
    """How far the lowest part of the hand that does not touch the object, posed as seen now,
    would go below the surface at the planned set-down (negative: it stays above; -inf: none
    seen). A part that holds the object slides along it when the surface pushes it up; a free
    one, hanging below what the hand holds, is pushed up into it. The plan sets the wrist down
    at its grasp height plus the place's floor and `PLACE_CLEARANCE_M`, and the floor is under
    the set-down too, so what counts is the hand as it hangs now below the wrist, put at the
    planned grasp height plus the clearance, against the table it was grasped from."""
    if obs.hand_low_points_m is None or obs.hand_touching is None or obs.wrist_m is None \
            or "lift" not in a.script.phase_names:
        return -np.inf
    free = ~np.asarray(obs.hand_touching, bool)
    if not free.any():
        return -np.inf
    grasp_z_m = float(a.wrist_at_start_of("lift")[2])
    return TABLE_TOP_Z_M - (grasp_z_m + PLACE_CLEARANCE_M - _hang_below_wrist_m(obs, free))


def _hang_below_wrist_m(obs: Observation, parts: np.ndarray | None = None) -> float:
    """How far the lowest of the hand's parts (all, or those `parts` selects) is seen below
    the wrist."""
    assert obs.hand_low_points_m is not None and obs.wrist_m is not None
    low_z = np.asarray(obs.hand_low_points_m)[:, 2]
    return float(obs.wrist_m[2]) - float(np.min(low_z if parts is None else low_z[parts]))
