"""The common base of the insertion skills: handles from ``setup``, blackboard access, plate-pose helpers.

A skill never blocks: each ``update()`` looks at the latest sensing on the
blackboard, moves the arm's goal a little and returns RUNNING until its
contact condition holds. ``terminate()`` stops motion whenever a skill is
interrupted or fails (a guard, a timeout, a failure), so the strong arm never
keeps pushing on its own.

py_trees calls the lifecycle methods of every behaviour here as follows:

- ``setup(**kwargs)`` once, before the first tick (``py_trees.trees.setup``):
  the arm, the receptacle as the planner is told it is, and the parameters;
- ``initialise()`` on the tick the behaviour starts running (its first tick,
  and the first tick of every new attempt: a retry, a restarted sequence);
- ``update()`` on every tick while it runs, right after ``initialise()`` on
  its first; it returns at once, never waits for the arm;
- ``terminate(new_status)`` when it stops running: it succeeded or failed,
  or a guard, a timeout or a higher priority interrupted it (INVALID).

Contact-seeking motion is commanded one small step per tick. How contact is
known depends on what the backend can sense, and the tree builders choose
the behaviours for it when they build the tree (from the backend's declared
``contact_sensing``; :data:`autoinsert.skills.SENSING_VARIANTS`): every
sensing-dependent behaviour exists in two classes (or, where the procedure
differs as a whole, a behaviour of one mode stands for a sub-tree of the
other: ``SquareToRail``), each derived from one of

- :class:`MotionAndForce` (``"motion+force"``: the kinematic simulator, whose
  plate tracks the command exactly): each step starts *from where the plate
  is* (the arm's believed tool pose), never accumulated on a set-point that
  could run away from a blocked plate, and a plate that did not follow the
  last step (:meth:`~MotionAndForce.followed`) was stopped by a surface; the
  wrench counts too;
- :class:`ForceOnly` (``"force"``: the hydraulic arm, simulated or real): its
  pose is read through 12-bit resolvers (about 1-2 mm at the plate) and lags
  the command, so "did it follow" means nothing at the scale of one step.
  Each step starts from the last *commanded* pose
  (:meth:`~ForceOnly.motion_base`), a blocked plate shows as a growing push
  on the wrist sensor, and only the averaged wrench says "contact".

No behaviour reads ``params.contact_sensing``. Behaviours that need neither
(the back-off, a free-space move to a planned pose) derive from
:class:`ArmSkill` alone and serve both.

A phase whose stages a reviewer should see is a ``Sequence`` of
:class:`PhaseStep` behaviours sharing a :class:`StepContext`
(:func:`link_steps`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar, Iterator, Sequence

import numpy as np
import pinocchio as pin
import py_trees
from py_trees.common import Access, Status

from ..fixture import ReceptacleGeometry
from ..robot.arm import ArmSample, CartesianArm, TargetError
from .geometry import edge_heading
from .keys import KEYS, NAMESPACE
from .params import FORCE_ONLY, MOTION_AND_FORCE, InsertionParams

if TYPE_CHECKING:
    from ..perception.records import ContactEstimate

__all__ = ["ArmSkill", "MotionAndForce", "ForceOnly", "PhaseStep", "StepContext", "link_steps", "Z"]

Z = np.array([0.0, 0.0, 1.0])
_STORAGE = py_trees.blackboard.Blackboard.storage  # cleared in place by Blackboard.clear(), never replaced
_STATUSES = tuple(Status)  # membership by identity first: no enum hashing
_DEFAULT_PARAMS = InsertionParams()
_SAMPLE_KEY, _BELIEF_KEY, _WRENCH_KEY, _COMMAND_KEY, _CONTACT_KEY = (
    f"{NAMESPACE}/{k}" for k in (KEYS.SAMPLE, KEYS.BELIEF, KEYS.WRENCH, KEYS.COMMAND, KEYS.CONTACT))


class StepContext:
    """What the behaviours of one phase share: a skill alone has its own, the steps of a phase one between them.

    ``smaller_step_tried``: :meth:`ArmSkill.command_plate`'s once-per-attempt
    half step has been used; ``handover``: the arm sample of the tick a step
    of the phase last succeeded on; ``values``: what a step leaves for the
    next (a home pose, ...).
    """

    __slots__ = ("smaller_step_tried", "handover", "values")

    def __init__(self) -> None:
        self.smaller_step_tried = False
        self.handover: object = None
        self.values: dict[str, Any] = {}


class ArmSkill(py_trees.behaviour.Behaviour):
    """Base class: ``setup(arm=..., receptacle=..., params=...)`` hands over the hardware and geometry."""

    #: the contact sensing this behaviour is written for ("motion+force", "force"), None when it needs neither
    SENSING: ClassVar[str | None] = None

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.arm: CartesianArm | None = None
        self.receptacle: ReceptacleGeometry | None = None
        self.params = _DEFAULT_PARAMS  # frozen: one instance serves every skill until setup() hands theirs
        self.bb = self.attach_blackboard_client(name=name, namespace=NAMESPACE)
        for key in (KEYS.SAMPLE, KEYS.WRENCH, KEYS.T_S, KEYS.CONTACT):
            self.bb.register_key(key=key, access=Access.READ)
        for key in (KEYS.BELIEF, KEYS.COMMAND, KEYS.PHASE, KEYS.FAILURE, KEYS.WORKSPACE_OK):
            self.bb.register_key(key=key, access=Access.WRITE)
        self._B_seen: np.ndarray | None = None
        self._now_sample: object = None  # the sample and the belief this tick's values below are for
        self._now_B: object = None
        self._now_P: np.ndarray | None = None  # this tick's plate pose, tool rotation, tool origin, force (believed)
        self._now_R: np.ndarray | None = None
        self._now_origin: np.ndarray | None = None
        self._now_F: np.ndarray | None = None
        self._B_inv = np.eye(4)
        self._tool_from_plate = np.eye(4)
        self._plate_in_tool = np.eye(4)
        self._last_step: tuple[np.ndarray, float] | None = None  # (translation, turn about the vertical) last commanded
        self._prev_P: np.ndarray | None = None
        self.context = StepContext()  # shared with the other steps of a phase by link_steps
        self.param_overrides: dict[str, object] = {}  # this node's own parameters (a tree file's ports), over setup's

    def setup(self, **kwargs: object) -> None:
        """Called once before the first tick (``py_trees.trees.setup(root, arm=..., receptacle=..., params=...)``):
        keeps the arm (the hardware handle), the receptacle as the planner knows it and the parameters (with
        this node's own :attr:`param_overrides` over them)."""
        arm = kwargs.get("arm")
        receptacle = kwargs.get("receptacle")
        if arm is None or receptacle is None:
            raise KeyError(f"{self.name}: setup() needs arm= and receptacle=")
        self.arm = arm  # type: ignore[assignment]
        self.receptacle = receptacle  # type: ignore[assignment]
        self._plate_in_tool = self.receptacle.plate.plate_in_tool()  # type: ignore[union-attr]
        self._tool_from_plate = np.linalg.inv(self._plate_in_tool)
        params = kwargs.get("params")
        if isinstance(params, InsertionParams):
            self.params = replace(params, **self.param_overrides) if self.param_overrides else params  # type: ignore[arg-type]

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        """py_trees' ``Behaviour.tick()``, step for step (initialise when not running, ``update()``, stop on a
        terminal status, yield itself), without its per-tick costs: the debug message only when py_trees logs
        them, the status checked against a tuple instead of a fresh list of the enum (as in
        :mod:`autoinsert.trees.ticking`)."""
        if py_trees.logging.level < py_trees.logging.Level.INFO:
            self.logger.debug(f"{self.__class__.__name__}.tick()")
        if self.status != Status.RUNNING:
            self.initialise()
        new_status = self.update()
        if new_status not in _STATUSES:
            self.logger.error(f"A behaviour returned an invalid status, setting to INVALID [{new_status}][{self.name}]")
            new_status = Status.INVALID
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    @property
    def dt(self) -> float:
        """The arm's control period [s]: one tick."""
        return float(getattr(self.arm, "period_s", 0.01))

    # -- sensing ----------------------------------------------------------------------------
    # The per-tick reads go straight to the blackboard's storage (keys this client registered for reading in
    # __init__): the client's access checks parse the key's name on every read, a fifth of a kinematic tick.
    @property
    def sample(self) -> ArmSample:
        return _STORAGE[_SAMPLE_KEY]

    @property
    def belief(self) -> np.ndarray:
        return _STORAGE[_BELIEF_KEY]

    def _belief_inv(self) -> np.ndarray:
        B = self.belief
        if B is not self._B_seen:
            self._B_inv = np.linalg.inv(B)
            self._B_seen = B  # held, so its identity cannot be reused by another array
        return self._B_inv

    def set_belief(self, B: np.ndarray) -> None:
        self.bb.set(KEYS.BELIEF, np.asarray(B, dtype=float).copy())

    def _this_tick(self) -> ArmSample:
        """This tick's sample; the values derived from it and the belief (below) are forgotten when either changed,
        and each is computed on first use, once a tick."""
        sample, B = _STORAGE[_SAMPLE_KEY], _STORAGE[_BELIEF_KEY]
        if sample is not self._now_sample or B is not self._now_B:
            self._now_sample, self._now_B = sample, B
            self._now_P = self._now_R = self._now_origin = self._now_F = None
        return sample

    def _plate_now(self) -> np.ndarray:
        """This tick's believed plate pose (not a copy: callers must not change it)."""
        sample = self._this_tick()
        if self._now_P is None:
            self._now_P = self._belief_inv() @ sample.tool_pose @ self._plate_in_tool
        return self._now_P

    def _rotation_now(self) -> np.ndarray:
        """This tick's tool rotation in the believed frame."""
        sample = self._this_tick()
        if self._now_R is None:
            self._now_R = self._belief_inv()[:3, :3] @ sample.tool_pose[:3, :3]
        return self._now_R

    def _now(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This tick's plate pose, tool rotation and tool origin (believed frame) and averaged wrench."""
        P, R = self._plate_now(), self._rotation_now()
        if self._now_origin is None:
            Binv, tool = self._belief_inv(), self._now_sample.tool_pose  # type: ignore[attr-defined]
            self._now_origin = Binv[:3, :3] @ tool[:3, 3] + Binv[:3, 3]
        return P, R, self._now_origin, _STORAGE[_WRENCH_KEY]

    def contact_estimate(self) -> "ContactEstimate | None":
        """The perception's contact estimate for this tick's averaged wrench (None when the sensing handler was
        not given the receptacle). It costs 10-40 ms in contact: ask at decision points, not every tick."""
        view = _STORAGE.get(_CONTACT_KEY)
        return None if view is None else view.estimate()

    def plate_pose(self) -> np.ndarray:
        """The plate pose the arm believes, in the believed receptacle frame."""
        return self._plate_now().copy()

    def force_B(self) -> np.ndarray:
        """Averaged contact force on the plate [N], in the believed receptacle axes."""
        R = self._rotation_now()
        if self._now_F is None:
            self._now_F = R @ _STORAGE[_WRENCH_KEY][:3]
        return self._now_F.copy()

    def moment_B_about(self, point_B: np.ndarray) -> np.ndarray:
        """Averaged contact moment [Nm] about ``point_B`` (believed frame), in believed axes."""
        _, R, origin_B, w = self._now()
        F, M = R @ w[:3], R @ w[3:]
        return M + np.cross(origin_B - point_B, F)

    def pushback_n(self, axis: int, sign: float = 1.0) -> float:
        """The force [N] a surface ahead pushes back with, along ``sign * axis`` (believed frame), beyond what
        sliding friction on the floor explains (the floor's push times the friction coefficient)."""
        F = self.force_B()
        return float(sign * F[axis] - self.params.friction_guess * max(float(F[2]), 0.0)) if axis != 2 \
            else float(sign * F[2])

    # -- what the sensing mode decides (MotionAndForce, ForceOnly) ----------------------------
    def motion_base(self) -> np.ndarray:
        """The pose the next relative move starts from (believed frame); see :class:`MotionAndForce` and
        :class:`ForceOnly`."""
        raise NotImplementedError(f"{type(self).__name__}: derive from MotionAndForce or ForceOnly for motion_base()")

    def followed(self, P: np.ndarray, axis: int | None = None, min_fraction: float = 0.3) -> bool | None:
        """Did the plate (now at ``P``) follow the last :meth:`step`? See :class:`MotionAndForce`."""
        raise NotImplementedError(f"{type(self).__name__}: derive from MotionAndForce or ForceOnly for followed()")

    def press(self, axes: tuple[int, ...]) -> np.ndarray:
        """A creep that keeps the surfaces along ``axes`` touched; see :class:`MotionAndForce`, :class:`ForceOnly`."""
        raise NotImplementedError(f"{type(self).__name__}: derive from MotionAndForce or ForceOnly for press()")

    def step_start(self, P: np.ndarray) -> np.ndarray:
        """Where :meth:`step` starts from, the plate being at ``P``; see :class:`MotionAndForce`, :class:`ForceOnly`."""
        raise NotImplementedError(f"{type(self).__name__}: derive from MotionAndForce or ForceOnly for step()")

    # -- motion -----------------------------------------------------------------------------
    def command_plate(self, P_B: np.ndarray) -> None:
        """Send the arm towards the plate pose ``P_B`` (believed frame).

        A pose the arm refuses (outside the workspace or the joint limits) is
        not an exception here. Once per attempt the skill tries half the way
        from its last command instead (a smaller step may stop short of the
        limit); when that is refused too, or it was already tried, the arm
        holds and the skill leaves ``unreachable``, so the workspace guard fails the tree.
        (An attempt is the skill's run; for the steps of a phase, the phase's: :class:`StepContext`.)
        """
        refused = self._send(P_B)
        if refused is None:
            return
        last = _STORAGE.get(_COMMAND_KEY)
        if not self.context.smaller_step_tried and last is not None:
            self.context.smaller_step_tried = True
            start = self._belief_inv() @ last @ self._plate_in_tool
            if self._send(_halfway(start, P_B)) is None:
                self.feedback_message = f"half a step short of a refused pose ({refused})"
                return
        self.bb.set(KEYS.WORKSPACE_OK, False)
        self.bb.set(KEYS.FAILURE, "unreachable")
        self.feedback_message = refused

    def try_command_plate(self, P_B: np.ndarray) -> bool:
        """Like :meth:`command_plate`, but a pose the arm refuses is only reported (False), for a skill that
        has another way to go: the arm holds, and nothing is failed."""
        return self._send(P_B) is None

    def _send(self, P_B: np.ndarray) -> str | None:
        """Command the tool pose for ``P_B``; on a refusal hold and return why (else None)."""
        assert self.arm is not None
        T = self.belief @ P_B @ self._tool_from_plate
        self._last_step = None
        try:
            self.arm.command(T)
        except TargetError as exc:
            self.arm.hold()
            return str(exc)
        if py_trees.blackboard.Blackboard.activity_stream is None:
            _STORAGE[_COMMAND_KEY] = T  # what the client's write ends in, without its per-write checks
        else:  # someone records blackboard activity: write through the client so that it is logged
            setattr(self.bb, KEYS.COMMAND, T)
        return None

    def step(self, P: np.ndarray, translation: np.ndarray, turn_rad: float = 0.0,
             about: np.ndarray | None = None) -> None:
        """Command one tick's motion: a turn about the vertical through ``about``, then ``translation`` (believed
        frame), from :meth:`step_start` (the plate's pose ``P``, or under force-only sensing the last command).
        :meth:`followed` checks it next tick."""
        start = self.step_start(P)
        cmd = start.copy()
        if turn_rad:
            c, s = math.cos(turn_rad), math.sin(turn_rad)
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            p = about if about is not None else start[:3, 3]
            cmd[:3, :3] = Rz @ start[:3, :3]
            cmd[:3, 3] = p + Rz @ (start[:3, 3] - p)
        cmd[:3, 3] += translation
        self.command_plate(cmd)
        self._last_step = (np.asarray(translation, dtype=float).copy(), float(turn_rad))
        self._prev_P = P.copy()

    def phase(self, text: str) -> None:
        self.bb.set(KEYS.PHASE, f"{self.name}: {text}")

    def fail(self, mode: str, why: str) -> Status:
        """Leave ``mode`` (a failure word) and a reason on the blackboard and fail."""
        self.bb.set(KEYS.FAILURE, mode)
        self.feedback_message = why
        if self.arm is not None:
            self.arm.hold()
        return Status.FAILURE

    def hold(self) -> None:
        if self.arm is not None:
            self.arm.hold()
        self._last_step = None

    def terminate(self, new_status: Status) -> None:
        """Called by py_trees when the behaviour stops running: it succeeded or failed (``new_status``), or it
        was interrupted (INVALID: a guard, a timeout, a higher priority). A failed or interrupted skill stops
        the arm; the next attempt may again try a smaller step."""
        self.context.smaller_step_tried = False
        self._stop_motion(new_status)

    def _stop_motion(self, new_status: Status) -> None:
        """Hold the arm when the behaviour failed or was interrupted while it ran (:meth:`stopped_running`)."""
        if self.stopped_running(new_status) and self.arm is not None:
            self.arm.hold()

    def stopped_running(self, new_status: Status) -> bool:
        """Whether this ``terminate(new_status)`` ends the behaviour's own run by failure or interruption.

        Not when a parent only resets a behaviour that had already finished (INVALID after SUCCESS or
        FAILURE): the tree's selector does so to the failed placement on the tick after the back-off started,
        and holding then would cancel the back-off's lift and leave the plate pushing where it failed.
        py_trees sets ``status`` after ``terminate``, so it still says how the behaviour was.
        """
        if new_status is Status.FAILURE:
            return True
        return new_status is Status.INVALID and self.status is Status.RUNNING


class MotionAndForce(ArmSkill):
    """The behaviour for a backend whose measured pose tracks the command (``contact_sensing`` "motion+force"):
    steps start from the measured plate, and a plate that stopped following them met something."""

    SENSING: ClassVar[str | None] = MOTION_AND_FORCE

    def motion_base(self) -> np.ndarray:
        """Where the plate is measured to be (believed frame): the next relative move starts there."""
        return self.plate_pose()

    def followed(self, P: np.ndarray, axis: int | None = None, min_fraction: float = 0.3) -> bool | None:
        """Did the plate (now at ``P``) follow the last :meth:`step`?

        With ``axis`` (0-2), along that axis of the believed frame; with None,
        the last turn about the vertical. None when no such motion was
        commanded last tick. A plate that moved less than ``min_fraction`` of
        the step was stopped by something.
        """
        if self._last_step is None or self._prev_P is None:
            return None
        d, turn = self._last_step
        if axis is None:
            if turn == 0.0:
                return None
            got = (edge_heading(P[:3, :3]) - edge_heading(self._prev_P[:3, :3])) * math.copysign(1.0, turn)
            return bool(got >= min_fraction * abs(turn))
        if d[axis] == 0.0:
            return None
        return bool((P[axis, 3] - self._prev_P[axis, 3]) * math.copysign(1.0, d[axis]) >= min_fraction * abs(d[axis]))

    def press(self, axes: tuple[int, ...]) -> np.ndarray:
        """A creep (believed frame) towards ``-axis`` for each of ``axes`` whose surface is not felt pushing back:
        contact is kept, never forced deeper than it already is (each step starts from the measured plate)."""
        F = self.force_B()
        d = np.zeros(3)
        for k in axes:
            if F[k] < 0.5 * self.params.touch_force_n:
                d[k] = -self.params.creep_m
        return d

    def step_start(self, P: np.ndarray) -> np.ndarray:
        """The plate's measured pose ``P``."""
        return P


class ForceOnly(ArmSkill):
    """The behaviour for a backend that tells contact by the wrench alone (``contact_sensing`` "force"): motion
    accumulates on the commanded set-point, and "did it follow" is never asked."""

    SENSING: ClassVar[str | None] = FORCE_ONLY

    def motion_base(self) -> np.ndarray:
        """The last commanded plate pose (believed frame; the measured one before any command): the measured
        pose lags it and is quantized by the resolvers."""
        P = self.plate_pose()
        T = _STORAGE.get(_COMMAND_KEY)
        if T is None:
            return P
        return self._belief_inv() @ T @ self._plate_in_tool

    def followed(self, P: np.ndarray, axis: int | None = None, min_fraction: float = 0.3) -> bool | None:
        """Always None: a lagging, resolver-quantized pose cannot say whether one small step was followed."""
        return None

    def press(self, axes: tuple[int, ...]) -> np.ndarray:
        """A creep (believed frame) towards ``-axis`` for each of ``axes`` whose surface is not felt pushing back,
        and away from a surface pushing back harder than three times the touch force (the steps accumulate on
        the set-point): a push kept between the two."""
        F = self.force_B()
        d = np.zeros(3)
        for k in axes:
            if F[k] < 0.5 * self.params.touch_force_n:
                d[k] = -self.params.creep_m
            elif F[k] > 3.0 * self.params.touch_force_n:
                d[k] = self.params.creep_m
        return d

    def step_start(self, P: np.ndarray) -> np.ndarray:
        """The last commanded pose (:meth:`motion_base`)."""
        return self.motion_base()

    def clear_floor(self) -> np.ndarray:
        """Hovering: a rise (believed frame) while the floor is felt pushing up, which it does only when the arm's
        error at this pose puts the floor nearer than the hover height."""
        d = np.zeros(3)
        if self.force_B()[2] > self.params.touch_force_n:
            d[2] = self.params.slide_speed_m_s * self.dt
        return d


class PhaseStep(ArmSkill):
    """One step of a phase that is tree structure: a ``Sequence`` of steps sharing a :class:`StepContext`.

    The steps hand over as the stage machine they replace changed stage: a
    step that succeeds leaves the tick's arm sample in the context, and the
    step the sequence then starts in the same tick only starts (its
    ``initialise()`` commands what it needs) and waits for the next sample
    (:meth:`taking_over`), so that each sample is decided on once. A step
    started any other way (the phase's first, a retry) starts a new attempt
    at the phase: the once-per-attempt half step of :meth:`command_plate` is
    available again. The attempt's state is the context's, not any one step's.
    """

    _taking_over = False

    def initialise(self) -> None:
        """Called by py_trees on the tick the step starts: is this a hand-over within the phase, or its start?"""
        ctx = self.context
        self._taking_over = ctx.handover is not None and ctx.handover is self.sample
        if not self._taking_over:
            ctx.smaller_step_tried = False
            ctx.values.clear()

    def taking_over(self) -> bool:
        """True once, on the first ``update()`` of a step started by a hand-over: that tick's sample was decided
        on by the step before."""
        if self._taking_over:
            self._taking_over = False
            return True
        return False

    def terminate(self, new_status: Status) -> None:
        """Called by py_trees when the step stops running: on success it hands over to the next step (the
        tick's sample); failed or interrupted, it stops the arm."""
        if new_status is Status.SUCCESS:
            self.context.handover = self.sample
        self._stop_motion(new_status)


def link_steps(children: Sequence[py_trees.behaviour.Behaviour]) -> None:
    """Give the :class:`PhaseStep` behaviours among ``children`` (one sequence's) a shared :class:`StepContext`."""
    ctx = StepContext()
    for c in children:
        if isinstance(c, PhaseStep):
            c.context = ctx


def _halfway(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The pose half-way from ``A`` to ``B`` (4x4): the mid-point and half the relative rotation."""
    out = A.copy()
    out[:3, 3] = 0.5 * (A[:3, 3] + B[:3, 3])
    out[:3, :3] = A[:3, :3] @ pin.exp3(0.5 * pin.log3(A[:3, :3].T @ B[:3, :3]))
    return out
