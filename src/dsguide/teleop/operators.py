"""Simulated human operators of the master device (documented models, seeded).

Every operator couples to the device through a *hand impedance*: the force on the device is

    u_h = K_h (x_int - x_m) - B_h xdot_m + n(t)

where ``x_int`` is the hand's intended position. The intention comes from the operator's
own plan of the path (in the robot frame, mapped to the master), pursued at a preferred
speed but never more than ``lead`` ahead of where the operator *sees* the robot (perception is
delayed by ``delay``; with the ideal follower the robot is where the device is, with a
:class:`~dsguide.teleop.trial.LaggedFollower` it trails it): the operator waits for what they see
and does not run on a clock. The plan is kept :data:`~dsguide.teleop.plans.PLAN_MARGIN` inside the device's end stops.
An operator who *yields* gives way to the guidance: the hand's pull toward its own intention drops,
``x_int <- (1 - y) x_int + y x_m`` (at ``y = 1`` the hand holds the device without steering it: the
"relax task" of Abbink & Mulder 2009, people lowering their arm's admittance to let a haptic
guidance lead), where ``y`` starts at ``yield_``, is scaled down while the felt guidance force,
low-passed with ``cocontraction_time``, is below ``YIELD_FORCE`` (nothing to give way to in free
mode), and grows toward 1 (time constant ``adapt_time``) for as long as they push against the
guidance. The hand never re-emits the force it felt: a delayed copy of a stiff guidance spring
would ring.
``n(t)`` is motor noise: Gaussian,
low-pass filtered (1st-order, ``noise_cutoff``), standard deviation ``noise`` per axis.

Behaviours of real operators, each off by default (the textbook novice) and switched on by a
population (``dsguide study --population calibrated``; ``docs/study.md`` has the table with the
evidence for each):

* **start latency and pauses**: the intention does not advance before ``start_delay`` (the reaction
  to the go signal and getting started: 0.3-1.4 s in the real study's free-mode logs) nor during
  pauses, which start at random (a Poisson process, ``pause_rate`` per second of movement) and last
  ``pause_time`` on average (exponential): the hesitations and corrections of a person unsure of the
  path (intermittent control, Gawthrop, Loram, Lakie & Gollee 2011, Biol. Cybern. 104);
* **submovements**: the intention advances in back-to-back minimum-jerk strokes of
  ``submovement_time`` (Doeringer & Hogan 1998; Novak, Miller & Houk 2002), its speed swinging
  between 0 and 1.875 times the preferred one;
* **being carried**: progress the device (where the hand holds it, not the robot seen) makes along
  the plan ahead of the intention is taken (``carry``, first order with :data:`CARRY_TIME`), not
  pulled back (the minimal intervention principle, Todorov & Jordan 2002);
* **co-contraction**: the hand stiffens and damps itself against a force it feels. Its stiffness and
  damping are ``K_h g``, ``B_h g`` with ``g = min(1 + cocontraction * a, COCONTRACTION_MAX)`` and
  ``a`` the felt force's magnitude low-passed with time constant ``cocontraction_time``: people
  raise their arm's endpoint stiffness two- to four-fold by co-contracting (Gomi & Osu 1998,
  J. Neurosci. 18) and learn to do so against forces that disturb them (Burdet, Osu, Franklin,
  Milner & Kawato 2001, Nature 414); stiffness and viscosity rise together with activation (Tsuji
  et al. 1995, here one factor);
* **a homing phase**: once they see the robot within ``homing_distance`` of where their plan ends,
  the operator makes the final approach themselves, at ``homing_pace`` times their own speed, neither giving way
  to a guidance nor carried by it (both off from then on). Reaches end in a slower, visually guided
  homing phase (the two-component model: Woodworth 1899; Elliott, Helsen & Chua 2001, Psychol.
  Bull. 127), and what is task-relevant is controlled most tightly (Todorov & Jordan 2002): near the
  target, the progress along the path is the task (where to stop). Free mode shows the pace (the
  time spent near the goal), hardly the distance; that a guidance is not given way to there is the
  literature's part;
* **a stop rule**: the operator presses stop when their progress has stalled — their intention has
  reached the end of their plan and what they see has stayed within :data:`STOP_RADIUS` of one place
  for ``stop_dwell`` seconds (arrived where they meant to, or stuck short of it). A novice who
  misremembers where the goal is
  (``goal_error``) therefore stops short of it in free mode, as the real participants who failed
  did (16-178 mm short, no wall touched), while a guidance that pulls to the goal can take them
  there before they stop.

Typical human values (the defaults below lie in these ranges):

* hand/arm endpoint stiffness while holding a stylus: 100-1000 N/m (Mussa-Ivaldi, Hogan &
  Bizzi 1985, J. Neurosci. 5: 300-1000 N/m for the arm in posture; lower for a relaxed
  grasp of a haptic handle);
* endpoint damping: 5-20 N s/m (Tsuji, Morasso, Goto & Ito 1995, Biol. Cybern. 72);
* reaction time to haptic and visual cues: 150-250 ms (e.g. Jeka & Lackner; the classic
  visual simple reaction time ~200 ms);
* hand path speeds in reaching: 0.1-0.5 m/s with bell-shaped profiles (Flash & Hogan 1985);
* motor noise grows with force (Harris & Wolpert 1998); here a constant 0.1-0.5 N band-limited
  noise, a deliberate simplification.

Models: :class:`Expert` (accurate plan, stiff hand, no noise: demonstrates),
:class:`Novice` (perturbed plan and timing, compliant hand, noise, delay, partial yielding),
:class:`Escaper` (sees where the guidance leads; if the reference path collides, pushes out
of the tunnel and demonstrates their own collision-free path).
"""

from __future__ import annotations

import bisect
import math
import numbers
from dataclasses import dataclass, fields

import numpy as np
from scipy import signal

from ..errors import UserError
from ..filtering import butterworth
from ..native import SNAPSHOT, native_core
from ..scene import Scene
from .planner import plan_path
from .plans import keep_clear, waypoint_path, within_reach

__all__ = [
    "CARRY_TIME",
    "COCONTRACTION_MAX",
    "RESCAN_RADIUS",
    "STOP_RADIUS",
    "YIELD_FORCE",
    "Escaper",
    "Expert",
    "HandParameters",
    "Novice",
    "Operator",
    "trial_rng",
]

NOVICE_PLAN_ERROR = 0.02
"""Scale of the random bend of a novice's remembered path [m] (robot side)."""
NOVICE_CORNER_CUT = 0.6
"""Largest share by which a novice's remembered path is pulled toward the straight line."""
EXIT_MARGIN = 0.7
"""An escaping operator aims this far below the tunnel threshold (a clear exit)."""
YIELD_FORCE = 1.0
"""Guidance forces below this [N] are yielded to proportionally less (none in free mode)."""
RESCAN_RADIUS = 0.02
"""Where the operator judges their progress along their plan: the nearest plan point, found by a local
search from the last one; when that point is farther than this [m, robot side] (the robot or the device
is off the plan, as when a guidance takes it along another path), the rest of the plan ahead is searched
too, so a plan that bends away and back does not trap the judged progress behind (a detour's inside)."""
STOP_RADIUS = 0.01
"""The stop rule's "it does not move any more": the device stays within this distance of one place [m],
robot side (the task's goal tolerance). A distance, not a speed: a hand's tremor keeps a device moving."""
CARRY_TIME = 0.3
"""Time constant [s] with which a carried operator's intention catches up with the progress the device has
made ahead of it (``HandParameters.carry``): a voluntary update, as slow as a reaction, not a reflex (an
intention that jumped to the seen, delayed position would close a delayed position loop through the hand's
spring, which a lightly damped hand cannot hold)."""
COCONTRACTION_MAX = 4.0
"""The largest factor by which co-contraction raises the hand's stiffness and damping (Gomi & Osu
1998 measured two- to four-fold rises of endpoint stiffness)."""


def trial_rng(seed: int) -> np.random.Generator:
    """The operator's random numbers in the trial seeded ``seed`` (:func:`~dsguide.teleop.trial.run_trial`):
    the plan is their first draw, so :meth:`Operator.preview_plan` sees the trial's plan."""
    return np.random.default_rng(np.random.default_rng(seed).integers(2**63))


@dataclass
class HandParameters:
    """Parameters of the hand model (see the module docstring for sources).

    Attributes
    ----------
    stiffness : float
        ``K_h`` [N/m] (master side).
    damping : float
        ``B_h`` [N s/m].
    speed : float
        Preferred path speed on the robot side [m/s].
    lead : float
        How far ahead of the perceived device position the intention may run, robot side [m].
    delay : float
        Perception (reaction) delay [s].
    noise : float
        Motor noise, standard deviation per axis [N].
    noise_cutoff : float
        Cut-off of the motor-noise low-pass filter [Hz].
    noise_at_rest : float
        The motor noise's share left when the intention does not move (before the go, in pauses, at
        the end; 1: constant noise). In between it scales with the intention's speed: signal-dependent
        noise, which grows with the motor command (Harris & Wolpert 1998, Nature 394).
    yield_ : float
        How far the hand gives way to a felt guidance: its pull toward its own intention drops to ``1 - y``
        (0: steer as if unguided, 1: hold the device without steering; see the module docstring).
    adapt_time : float
        While the operator pushes against the guidance, their yield grows toward 1 with this
        time constant [s] (they give in to a guidance they keep fighting); ``inf``: never.
    start_delay : float
        The intention starts to advance this long after the trial's start [s].
    pause_rate : float
        Pauses per second while the intention advances [1/s] (0: none).
    pause_time : float
        Mean length of a pause [s] (exponentially distributed).
    cocontraction : float
        Gain of the co-contraction: stiffness and damping rise by this factor per newton of felt
        force [1/N] (0: a hand that never stiffens), at most :data:`COCONTRACTION_MAX`.
    cocontraction_time : float
        Time constant of the co-contraction's rise and fall [s].
    stop_dwell : float
        The operator presses stop after their intention has reached its end and the device has stayed
        within :data:`STOP_RADIUS` of one place for this long [s]; ``inf``: never (the trial runs to an event).
    submovement_time : float
        Duration of one submovement [s] (0: a steady pace). The intention advances in back-to-back
        strokes, each with the minimum-jerk speed profile ``30 p^2 (1 - p)^2`` over its phase ``p``
        (mean 1, peak 1.875; Flash & Hogan 1985, J. Neurosci. 5): slow and accurate movements are
        made of submovements (Doeringer & Hogan 1998, Exp. Brain Res. 121; Novak, Miller & Houk
        2002, Exp. Brain Res. 146), so the speed swings while the mean pace stays ``speed``.
    carry : float
        How much of the progress along their plan that the device makes ahead of their intention the
        operator accepts (0: the intention keeps its own pace and pulls a device that runs ahead back
        to it; 1: it catches up with the device). A person corrects the deviations that matter for the
        task and lets the others be (the minimal intervention principle of optimal feedback control,
        Todorov & Jordan 2002, Nat. Neurosci. 5): being carried ahead along one's own path is not an error.
    homing_distance : float
        The homing phase begins when the robot is seen this close to the end of the plan [m, robot side]
        and lasts to the trial's end (0: none). In it the intention advances at ``homing_pace`` times the
        preferred ``speed`` (not slowed toward the end), the hand does not yield to the guidance and is not
        carried.
    homing_pace : float
        The intention's path speed in the homing phase relative to ``speed`` (a slow person homes slowly).
    """

    stiffness: float = 250.0
    damping: float = 6.0
    speed: float = 0.12
    lead: float = 0.04
    delay: float = 0.15
    noise: float = 0.3
    noise_cutoff: float = 2.0
    yield_: float = 0.5
    adapt_time: float = 3.0
    noise_at_rest: float = 1.0
    start_delay: float = 0.0
    pause_rate: float = 0.0
    pause_time: float = 0.5
    cocontraction: float = 0.0
    cocontraction_time: float = 0.25
    stop_dwell: float = math.inf
    submovement_time: float = 0.0
    carry: float = 0.0
    homing_distance: float = 0.0
    homing_pace: float = 0.5

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise UserError(f"HandParameters: {f.name} must be a number, got {value!r}")
            if math.isnan(value):
                raise UserError(f"HandParameters: {f.name} must be a number, got nan")
        for name in ("yield_", "noise_at_rest", "carry"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise UserError(f"HandParameters: {name} must lie in [0, 1] (a share), got {getattr(self, name)!r}")
        for name in ("stiffness", "speed", "lead", "noise_cutoff", "pause_time", "cocontraction_time", "homing_pace"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UserError(f"HandParameters: {name} must be a finite number > 0, got {value!r}")
        for name in ("damping", "delay", "noise", "start_delay", "pause_rate", "cocontraction", "submovement_time",
                     "homing_distance"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"HandParameters: {name} must be a finite number >= 0, got {value!r}")
        for name in ("adapt_time", "stop_dwell"):  # inf: never
            value = getattr(self, name)
            if not (value > 0):
                raise UserError(f"HandParameters: {name} must be positive (inf: never), got {value!r}")


class Operator:
    """Base class: a hand pursuing a plan (module docstring). Subclasses choose the plan and the hand.

    Use: :meth:`reset` at the trial's start (the runner passes the scene, the mapping, the
    rate, the trial length, the controller and a seeded generator), then :meth:`force`
    every tick.

    Parameters
    ----------
    hand : HandParameters, optional
        The hand model (default :class:`HandParameters`).
    """

    name = "operator"

    NATIVE_POLICY = SNAPSHOT
    NATIVE_COPIES = ("hand", "_plan", "_s", "_noise_rows", "_pace", "_speed", "_lead", "_dt", "_delay_ticks", "_stop_radius",
                     "_carry", "_homing2", "_homing_speed")  # fmt: skip
    """What :meth:`native_twin` copies (after each :meth:`reset`)."""

    def __init__(self, hand: HandParameters | None = None):
        self.hand = hand or HandParameters()
        self.plan_remote: np.ndarray | None = None

    # --------------------------------------------------------------- plan
    def make_plan(self, scene: Scene, start: np.ndarray, rng: np.random.Generator, controller) -> np.ndarray:
        """The operator's intended path, robot frame, from ``start`` to the goal."""
        raise NotImplementedError

    def preview_plan(self, scene: Scene, start, seed: int = 0, controller=None) -> np.ndarray:
        """The plan the operator makes in the trial seeded ``seed`` (for centring the master workspace
        before it): the same draws as :meth:`reset` with :func:`trial_rng` ``(seed)``, before the device's
        limits shape it."""
        return self.make_plan(scene, np.asarray(start, dtype=float), trial_rng(seed), controller)

    # --------------------------------------------------------------- trial
    def reset(self, scene: Scene, mapping, rate: float, n_ticks: int, controller, rng: np.random.Generator, start=None) -> None:
        start = mapping.x_r0 if start is None else np.asarray(start, dtype=float)
        self.scene, self.mapping, self.controller = scene, mapping, controller
        plan = within_reach(mapping.to_master(self.make_plan(scene, start, rng, controller)), scene, mapping)
        self.plan_remote = mapping.to_remote(plan)
        seg = np.linalg.norm(np.diff(plan, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        self._plan, self._s = np.ascontiguousarray(plan, dtype=float), s
        self._lists: tuple | None = None  # the plan, arc lengths and noise as Python floats: made by the first force()
        self._length = float(s[-1])
        self._dt = 1.0 / rate
        h = self.hand
        self._speed = mapping.beta * h.speed
        self._lead = mapping.beta * h.lead
        self._delay_ticks = max(0, round(h.delay * rate))
        self._hist_x: list = []  # perceived positions and felt forces, for the reaction delay
        self._hist_u: list = []
        self._k = 0
        self._opposed = 0.0  # accumulated time spent pushing against the guidance [s]
        self._s_int = 0.0
        self._seg = [0, 0]  # the projections' search cursors: the robot seen, the device held
        self._activation = 0.0  # the felt force, low-passed: drives the co-contraction [N]
        self._still = 0.0  # how long the device has stayed put with the intention at its end [s]
        self._anchor: list | None = None  # where the device was seen when it began to stay put
        self._stop_radius = mapping.beta * STOP_RADIUS  # master side [m]
        self._rescan2 = (mapping.beta * RESCAN_RADIUS) ** 2  # master side [m^2]
        self._carry = h.carry * self._dt / CARRY_TIME  # the share of the device's lead taken per tick
        self._homing2 = (mapping.beta * h.homing_distance) ** 2  # master side [m^2]; 0: no homing phase
        self._homing = False  # in the homing phase (from the first tick the robot is seen within its distance)
        self.stopped = False
        if h.noise > 0:
            b, a = butterworth(1, float(min(h.noise_cutoff, 0.45 * rate)), float(rate))
            white = rng.standard_normal((n_ticks + 50, scene.dim))
            colored = signal.lfilter(b, a, white, axis=0)[49:]
            colored *= h.noise / max(float(colored.std()), 1e-12)
        else:
            colored = np.zeros((n_ticks + 2, scene.dim))
        self._noise_rows = np.ascontiguousarray(colored)
        self._extra_reset(rng)
        self._homing_speed = self._speed * h.homing_pace  # master side [m/s], of this trial's speed
        self._pace = self._pace_rows(self._noise_rows.shape[0], rate, rng)

    def _pace_rows(self, rows: int, rate: float, rng: np.random.Generator) -> np.ndarray:
        """Per tick, the intention's speed relative to ``speed``: 0 before the start latency and in pauses,
        else 1, or the submovements' speed profile (:class:`HandParameters` ``submovement_time``).

        Pauses start as a Poisson process in moving time and last an exponential time; the draws come
        after every other draw of the trial, and only when pauses are on (a textbook hand's stream of
        random numbers is unchanged). The submovements' phase runs in moving time (a pause holds it)."""
        h = self.hand
        pace = np.ones(rows)
        k = min(rows, round(h.start_delay * rate))
        pace[:k] = 0.0
        if h.pause_rate > 0:
            while k < rows:
                k += round(rng.exponential(1.0 / h.pause_rate) * rate)  # moving ticks to the next pause
                length = max(1, round(rng.exponential(h.pause_time) * rate))
                pace[k : k + length] = 0.0
                k += length
        if h.submovement_time > 0:
            moving = np.cumsum(pace) - pace  # moving ticks before each tick
            p = np.mod(moving / (h.submovement_time * rate), 1.0)
            pace *= 30.0 * p * p * (1.0 - p) ** 2
        return np.ascontiguousarray(pace)

    def _extra_reset(self, rng) -> None:
        """Subclass hook."""

    def native_twin(self):
        """The hand of this trial in the native core (``dsguide._core.OperatorCore``), or None.

        Call right after :meth:`reset`: the plan, the motor noise and the random draws are
        made there, in Python; the core steps the same hand model tick by tick (tested equal
        to :meth:`force`). None on the Python backend and for subclasses that override
        :meth:`force` or :meth:`_hand_force` (they run in the Python trial loop).
        """
        core = native_core()
        cls = type(self)
        if core is None or cls.force is not Operator.force or cls._hand_force is not Operator._hand_force:
            return None
        if self.plan_remote is None or self._k != 0:
            raise RuntimeError(f"{cls.__name__}.native_twin: call it right after reset(), before the first force()")
        h = self.hand
        return core.OperatorCore(
            self._plan,
            self._s,
            self._noise_rows,
            self._pace,
            float(h.stiffness),
            float(h.damping),
            float(self._speed),
            float(self._lead),
            float(self._dt),
            int(self._delay_ticks),
            float(h.yield_),
            float(h.adapt_time),
            YIELD_FORCE,
            float(h.cocontraction),
            float(h.cocontraction_time),
            COCONTRACTION_MAX,
            float(self._stop_radius),
            float(h.stop_dwell),
            float(h.noise_at_rest),
            float(self._carry),
            float(math.sqrt(self._rescan2)),
            float(math.sqrt(self._homing2)),
            float(self._homing_speed),
        )

    def _project(self, x: list, cursor: int = 0) -> float:
        """Arc length of the plan point nearest to ``x``: a local search from the last one found with the same
        ``cursor`` (0: where the robot is seen, 1: where the hand holds the device; plans are dense), and, when
        that point is farther than :data:`RESCAN_RADIUS`, the nearest of the plan's points ahead if nearer."""
        P, j = self._lists[0], self._seg[cursor]
        n = len(P) - 1

        def d2(i):
            p = P[i]
            return sum((p[m] - x[m]) ** 2 for m in range(len(x)))

        best = d2(j)
        while j < n and d2(j + 1) <= best:
            j += 1
            best = d2(j)
        while j > 0 and d2(j - 1) < best:
            j -= 1
            best = d2(j)
        if best > self._rescan2 and j < n:  # off the plan: look along the rest of it (numpy: the same sums)
            ahead = ((self._plan[j + 1 :] - np.asarray(x)) ** 2).sum(axis=1)
            k = int(np.argmin(ahead))
            if ahead[k] < best:
                j += 1 + k
        self._seg[cursor] = j
        return self._lists[1][j]

    def _point(self, s: float) -> list:
        P, S = self._lists[0], self._lists[1]
        j = bisect.bisect_left(S, s)
        if j <= 0:
            return list(P[0])
        if j >= len(S):
            return list(P[-1])
        a = (s - S[j - 1]) / max(S[j] - S[j - 1], 1e-15)
        p, q = P[j - 1], P[j]
        return [(1 - a) * p[m] + a * q[m] for m in range(len(p))]

    def force(self, t: float, x: np.ndarray, v: np.ndarray, u_c: np.ndarray, seen=None) -> np.ndarray:
        """The human force on the device this tick [N].

        ``seen``: where the operator sees the robot, mapped to the master frame (they steer by looking at the
        robot; perceived with their reaction delay); default the device position ``x`` (a robot that is where it
        is commanded, :class:`~dsguide.teleop.trial.IdealFollower`)."""
        k = self._k
        if k >= self._noise_rows.shape[0]:
            raise RuntimeError(
                f"{self.name}: the trial has run longer than the {self._noise_rows.shape[0] - 1} ticks reset() prepared"
            )
        if self._lists is None:  # Python floats are cheaper than numpy per tick for 2-3 axes
            self._lists = (self._plan.tolist(), self._s.tolist(), self._noise_rows.tolist(), self._pace.tolist())
        xs, us = x.tolist(), u_c.tolist()
        self._hist_x.append(xs if seen is None else list(seen))
        self._hist_u.append(us)
        kd = max(k - self._delay_ticks, 0)
        self._k = k + 1
        return np.array(self._hand_force(k, xs, v.tolist(), self._hist_x[kd], self._hist_u[kd]))

    def _hand_force(self, k, x, v, seen_x, felt_u) -> list:
        h = self.hand
        n = len(x)
        s_seen = self._project(seen_x)
        if not self._homing and self._homing2 > 0.0:  # the robot seen close to the plan's end: the homing phase
            end = self._lists[0][-1]
            self._homing = sum((seen_x[m] - end[m]) ** 2 for m in range(n)) < self._homing2
        # the intention advances at the preferred speed (slowing near the ends; the homing speed in that phase),
        # but waits for the device, for the go signal and during pauses
        if self._homing:
            step = self._lists[3][k] * self._homing_speed * self._dt
        else:
            ramp = min(1.0, 0.2 + (self._length - self._s_int) / (4 * self._lead + 1e-12))
            step = self._lists[3][k] * ramp * self._speed * self._dt
        before = self._s_int
        self._s_int = min(self._s_int + step, s_seen + self._lead, self._length)
        if h.carry and not self._homing:  # carried ahead along the plan by the device the hand holds: take the progress
            s_held = self._project(x, 1)
            if s_held > self._s_int:
                self._s_int += self._carry * (min(s_held, self._length) - self._s_int)
        full = self._speed * self._dt
        motion = min(1.0, (self._s_int - before) / full) if full > 0.0 else 0.0  # the intention's speed, relative
        target = self._point(self._s_int)
        felt = math.sqrt(sum(u * u for u in felt_u))
        # co-contraction: stiffness and damping rise with the felt force (first order), capped
        self._activation += self._dt / h.cocontraction_time * (felt - self._activation)
        g = min(1.0 + h.cocontraction * self._activation, COCONTRACTION_MAX)
        stiffness, damping = h.stiffness * g, h.damping * g
        if sum(felt_u[m] * (target[m] - x[m]) for m in range(n)) < 0.0:
            self._opposed += self._dt
        y = h.yield_
        if math.isfinite(h.adapt_time) and self._opposed > 0.0:
            y = 1.0 - (1.0 - y) * math.exp(-self._opposed / h.adapt_time)
        if self._homing:  # the final approach is the person's own
            y = 0.0
        if y:  # give way: the hand's pull toward its own intention drops to (1 - y)
            y *= min(1.0, self._activation / YIELD_FORCE)  # as much as the (low-passed) felt guidance; none without
            target = [(1.0 - y) * target[m] + y * x[m] for m in range(n)]
        # the stop rule: at the end of the plan, the device seen to stay put (within the radius) for stop_dwell
        if self._s_int >= self._length:
            a = self._anchor
            if a is not None and sum((seen_x[m] - a[m]) ** 2 for m in range(n)) < self._stop_radius**2:
                self._still += self._dt
                if self._still >= h.stop_dwell:
                    self.stopped = True
            else:
                self._anchor, self._still = list(seen_x), 0.0
        else:
            self._anchor, self._still = None, 0.0
        noise = self._lists[2][k]
        scale = h.noise_at_rest + (1.0 - h.noise_at_rest) * motion  # signal-dependent noise (1 for a textbook hand)
        return [stiffness * (target[m] - x[m]) - damping * v[m] + noise[m] * scale for m in range(n)]


class Expert(Operator):
    """Demonstrates a safe path: the scene's demonstration waypoints (or a planned path), stiff hand, no noise.

    Parameters
    ----------
    hand : HandParameters, optional
        Default: 400 N/m, 15 N s/m, 0.1 m/s, 150 ms delay, no noise, no yielding.
    use_waypoints : bool
        Follow the scene's demonstration waypoints when starting at the default start.
    """

    name = "expert"

    def __init__(self, hand: HandParameters | None = None, use_waypoints: bool = True):
        super().__init__(
            hand
            or HandParameters(stiffness=400.0, damping=15.0, speed=0.1, lead=0.03, noise=0.0, yield_=0.0, adapt_time=math.inf)
        )
        self.use_waypoints = use_waypoints

    def make_plan(self, scene, start, rng, controller):
        if self.use_waypoints and np.allclose(start, scene.waypoints[0]):
            return waypoint_path(scene.waypoints)
        return plan_path(scene, start)


class Novice(Operator):
    """An inexperienced operator: an imperfect plan and timing, a compliant noisy hand, partial yielding.

    The plan is the path they were shown — the scene's demonstration when starting at its
    start, else a collision-free path (``plan_path``) — remembered imperfectly: pulled
    toward the straight line from start to goal by a random share ``c ~ U(0, corner_cut)``
    (novices underestimate detours: this is what makes free-mode trials hit the wall) and
    bent by a smooth random offset ``sum_k a_k sin(k pi s)`` per axis with
    ``a_k ~ N(0, (plan_error / k)^2)``, k = 1..3, zero at both ends. The preferred speed is
    scaled by a random factor in ``speed_spread``.

    Parameters
    ----------
    hand : HandParameters, optional
        Default: 250 N/m, 6 N s/m, 0.12 m/s, 150 ms delay, 0.3 N noise at 2 Hz, yield 0.5
        growing toward 1 over ~3 s of fighting the guidance.
    plan_error : float
        Scale of the plan's random bend [m] (robot side).
    corner_cut : float
        Largest share of the pull toward the straight line.
    speed_spread : (float, float)
        Range of the random speed factor.
    goal_error : float
        Scale of where they remember the goal [m] (robot side): the plan's end is moved by
        ``N(0, goal_error^2)`` per axis, blended in over the plan's last third (0: the true goal).
    clearance : float
        The margin they keep from the walls and obstacles they see [m] (robot side, beyond the
        end-effector's radius): plan points closer than that to a collider are pushed away from it
        (fading in over ``3 clearance`` from the start and the goal, which stay where they are).
        People plan hand paths that stay clear of obstacles, farther than needed (Sabes & Jordan 1997,
        J. Neurosci. 17); 0: none (the textbook novice).
    """

    name = "novice"

    def __init__(
        self,
        hand: HandParameters | None = None,
        plan_error: float = NOVICE_PLAN_ERROR,
        corner_cut: float = NOVICE_CORNER_CUT,
        speed_spread=(0.7, 1.3),
        goal_error: float = 0.0,
        clearance: float = 0.0,
    ):
        super().__init__(hand)
        self.plan_error = float(plan_error)
        self.corner_cut = float(corner_cut)
        self.speed_spread = speed_spread
        for name, value in (("goal_error", goal_error), ("clearance", clearance)):
            if not (math.isfinite(value) and value >= 0):
                raise UserError(f"Novice: {name} must be a finite number of metres >= 0, got {value!r}")
        self.goal_error = float(goal_error)
        self.clearance = float(clearance)

    def make_plan(self, scene, start, rng, controller):
        shown = np.allclose(start, scene.waypoints[0])
        path = waypoint_path(scene.waypoints) if shown else plan_path(scene, start)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        u = s / s[-1]
        c = self.corner_cut * rng.random()  # U(0, corner_cut), the same draw as rng.uniform; < 0: a wider detour
        path = (1.0 - c) * path + c * (path[0] + np.outer(u, path[-1] - path[0]))
        offset = np.zeros_like(path)
        for k in range(1, 4):
            offset += np.outer(np.sin(k * np.pi * u), rng.normal(0.0, self.plan_error / k, scene.dim))
        if self.goal_error > 0:  # the goal as they remember it: drawn after the plan's other draws
            w = np.clip((u - 2.0 / 3.0) * 3.0, 0.0, 1.0)
            offset += np.outer(w * w * (3.0 - 2.0 * w), rng.normal(0.0, self.goal_error, scene.dim))  # smoothstep
        path = path + offset
        return keep_clear(scene, path, self.clearance) if self.clearance > 0 else path

    def _extra_reset(self, rng):
        self._speed *= rng.uniform(*self.speed_spread)


class Escaper(Operator):
    """An operator who checks where the guidance leads and overrules it when it would collide.

    At the start they look at the controller's reference path (``controller.curve_remote``
    for VSDS). If it touches a wall or an obstacle, they push straight out of the tunnel —
    sideways from the reference, toward the side of their own collision-free path
    (``plan_path``), to a point where the closeness is ``EXIT_MARGIN`` times the threshold —
    and from there follow their own planned path to the goal, with a stiffer hand that does
    not yield. The guidance holds them back until they leave its tunnel, where it lets go;
    the rest is their demonstration. If the reference is safe they follow it like a
    yielding novice would, without noise.

    Parameters
    ----------
    hand : HandParameters, optional
        Default: 1500 N/m (a stiffened, co-contracted arm that means to overrule: co-contraction
        raises endpoint stiffness several-fold, Gomi & Osu 1998, J. Neurosci. 18), 15 N s/m,
        0.1 m/s, may run 0.1 m ahead, 200 ms delay, 0.1 N noise, no yielding, no giving in.
    """

    name = "escaper"

    def __init__(self, hand: HandParameters | None = None):
        super().__init__(
            hand
            or HandParameters(
                stiffness=1500.0, damping=15.0, speed=0.1, lead=0.10, delay=0.2, noise=0.1, yield_=0.0, adapt_time=math.inf
            )
        )
        self.overrules = False

    def make_plan(self, scene, start, rng, controller):
        reference = getattr(controller, "curve_remote", None)
        self.overrules = reference is not None and scene.path_collides(reference)
        if reference is None:
            return plan_path(scene, start)
        if not self.overrules:
            return reference
        own = plan_path(scene, start)
        # push straight out of the tunnel first, sideways from the reference toward the own path
        exit_point = self._exit_point(scene, start, reference, own, controller)
        if exit_point is None:
            return own
        rest = plan_path(scene, exit_point)
        leg = start + np.linspace(0.0, 1.0, 30)[:, None] * (exit_point - start)
        return np.vstack([leg[:-1], rest])

    def _exit_point(self, scene, start, reference, own, controller):
        """A point just outside the tunnel, reached sideways from the start (None if it would collide)."""
        closeness = getattr(controller, "closeness", None)
        threshold = getattr(controller, "threshold", None)
        mapping = getattr(controller, "mapping", None)
        if closeness is None or threshold is None or mapping is None:
            return None
        k = min(len(reference) - 1, max(1, len(reference) // 20))
        d = reference[k] - reference[0]
        d /= np.linalg.norm(d) + 1e-12
        side = own[min(len(own) - 1, len(own) // 4)] - start
        normal = side - (side @ d) * d
        if np.linalg.norm(normal) < 1e-9:
            return None
        normal /= np.linalg.norm(normal)
        for step in np.arange(0.01, 0.3, 0.005):
            q = start + step * normal
            if scene.collides(q):
                return None
            # closeness is evaluated at the master image of q under the controller's current anchor
            if closeness(mapping.to_master(q)) < EXIT_MARGIN * threshold:
                return q
        return None
