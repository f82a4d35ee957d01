"""SeatCompliant: let the rails and the floor align the plate, with the arm yielding to them (active accommodation).

The earlier phases leave the plate's (-x, -y) corner inside the rails, the
receptacle located by touches to a few millimetres and its heading to a few
milliradians: not the 0.5 mm and 1 mrad a 1 mm clearance needs, and the arm
(12-bit resolvers, 30 % stiction) cannot place the plate that well even when
told the truth. So the last phase does not place the plate: contact does.

1. **Lift and re-tilt** (stiff): the corner is raised so that only it, and
   the parts of the -x and -y faces near it, stay below the rail tops, and
   the plate is turned to a small tilt (``seat_pitch_deg`` raising +x,
   ``seat_roll_deg`` raising +y), so its +x and +y edges clear the rails.
2. **Press into the corner** (compliant in x, y and yaw, the compliance
   frame where the rails' pushes act): the admittance moves the plate
   towards -x and -y until the rails push back with ``seat_side_n`` each;
   free in yaw, the -x face lines up with its rail.
3. **Level in the air** (still compliant in x, y and yaw): the plate is
   turned level about its corner. Pivoting about a corner just below the
   rail tops, its +x edge passes the +x rail's top while the -x face is
   barely in, so it sits almost at the -x rail: the +x edge clears by
   nearly the whole clearance (pivoting about the floor would leave about
   0.15 mm at 1 mm).
4. **Descend** (z force-regulated too, the rails hardly pushed): the level
   plate sinks along the -x and -y rails until the floor pushes back with
   ``seat_push_n``.
5. **Press flush** (free in roll and pitch as well), then **release**: the
   arm goes stiff where the floor put the plate and holds.

A descent that stops high (on a rail top: the corner was not inside the
rails) lifts and starts again with the corner 3 mm further in, up to
``max_attempts`` (then ``hung``). The judge, not this skill, says whether
the plate is seated.

The stages stay inside the skill (``stage``, one method each): a high
descent starts the attempt again from the lift, a loop through four of
them that a ``Retry`` over a sequence of steps would restart a tick later.
:class:`SeatCompliant` plans its stiff moves from where the plate is
measured to be, :class:`SeatCompliantByForce` from the last commanded pose;
the tree builder picks one.
"""

from __future__ import annotations

import math

import numpy as np
from py_trees.common import Status

from ..fixture import ReceptacleGeometry
from ..robot.arm import CartesianArm
from ..robot.compliance import STIFF, Compliance
from .base import ArmSkill, ForceOnly, MotionAndForce
from .geometry import lowest_corner, lowest_z, tilted_plate_pose

__all__ = ["SeatCompliant", "SeatCompliantByForce"]

SETTLE_TICKS = 30  # after a stiff move, before the next stage
D_XY = 10000.0  # N s/m: a 15 N bias moves the free plate at 1.5 mm/s
D_Z = 15000.0  # N s/m: a 30 N push sinks the free plate at 2 mm/s
D_YAW = 1500.0  # Nm s/rad
K_YAW = 20.0  # Nm/rad: a wrench-sensor bias of 0.1 Nm turns the free plate 5 mrad, a rail's push far more
D_TILT = 500.0  # Nm s/rad
DESCENT_SIDE_N = 5.0  # descending: enough to follow the rails down, little friction on them
LEVEL_SIDE_N = 3.0  # levelling: the rails hardly pushed, so that the plate can centre between them
MAX_OFFSET_M = 0.12
PRESSED_TICKS = 30  # both rails pushing back this long: the plate is in the rails' corner
LANDED_TICKS = 100  # the floor's push, averaged over this many ticks, says the descent is over
FLUSH_TICKS = 400
HUNG_M = 0.012  # a descent that ends with the lowest point this high is on a rail top (25.4 mm)
MAX_OFFSET_RAD = 0.08


class _SeatCompliant(ArmSkill):
    def __init__(self, name: str | None = None) -> None:
        super().__init__(name or type(self).__name__)
        self.seat_pitch_deg = 1.2
        self.seat_roll_deg = 0.7
        self.seat_side_n = 15.0
        self.seat_push_n = 40.0
        self.corner_height_m = 0.021  # of the corner above the floor, re-tilted: the +x and +y edges clear the rails
        self.inset_m = 0.0

    def initialise(self) -> None:
        """Called by py_trees on the skill's first tick: the first attempt, from lifting to re-tilt."""
        assert self.arm is not None
        self.attempt = 0
        self.inset = np.array([self.inset_m, self.inset_m])
        self._begin()

    def _begin(self) -> None:
        assert self.arm is not None and self.receptacle is not None
        self.arm.comply(None)
        P = self.motion_base()
        up = P.copy()
        up[2, 3] += max(0.0, self.corner_height_m + 0.004 - lowest_z(P, self.receptacle))
        self.command_plate(up)
        self.stage, self.wait = "lift", 0
        self.phase(f"lifting to re-tilt, attempt {self.attempt + 1}")

    def _compliance(self, z: bool, tilt: bool, centred: bool = False) -> Compliance:
        """Soft in x, y and yaw; with ``z`` force-regulated down; with ``tilt`` free in roll and pitch. Unless
        ``centred`` (about the plate's centre), the frame sits where the rails' pushes act on the tilted plate:
        the middle of the parts of the -x and -y faces below the rail tops, so the bias forces turn nothing but
        the contact does."""
        d = (D_XY, D_XY, D_Z if z else STIFF, D_TILT if tilt else STIFF, D_TILT if tilt else STIFF, D_YAW)
        side = LEVEL_SIDE_N if tilt else (DESCENT_SIDE_N if z else self.seat_side_n)
        return Compliance(damping=d, stiffness=(0, 0, 0, 0, 0, K_YAW), wrench_n=(side, side, self.seat_push_n if z else 0.0, 0, 0, 0),
                          max_offset_m=MAX_OFFSET_M, max_offset_rad=MAX_OFFSET_RAD, filter_s=0.05,
                          frame_in_tool=None if centred else self._contact_frame())

    def _contact_frame(self) -> np.ndarray:
        """The compliance frame (tool frame) at the middle of the -x and -y faces' parts below the rail tops."""
        assert self.receptacle is not None
        plate = self.receptacle.plate
        depth = max(self.receptacle.rail_m - self.corner_height_m, 0.0)
        along_x_face = min(plate.length_m, depth / math.tan(math.radians(self.seat_roll_deg)))
        along_y_face = min(plate.width_m, depth / math.tan(math.radians(self.seat_pitch_deg)))
        C = np.eye(4)
        C[:3, 3] = [-plate.width_m / 2 + along_y_face / 2, -plate.length_m / 2 + along_x_face / 2, 0.0]
        return self._plate_in_tool @ C

    @property
    def _arm(self) -> CartesianArm:
        assert self.arm is not None, "setup() first"
        return self.arm

    @property
    def _rec(self) -> ReceptacleGeometry:
        assert self.receptacle is not None, "setup() first"
        return self.receptacle

    def update(self) -> Status:
        """Called by py_trees on every tick the skill runs: the current stage's tick (``_lift``, ``_tilt``, ...)."""
        self.wait += 1
        return getattr(self, f"_{self.stage}")()  # type: ignore[no-any-return]

    def _settled(self) -> bool:
        return self._arm.at_goal() and self.wait >= SETTLE_TICKS

    def _lift(self) -> Status:
        """Raised clear: turn to the small tilt, the corner just below the rail tops."""
        if self._settled():
            P = self.motion_base()
            corner = P[:3, :3] @ lowest_corner(self._rec) + P[:3, 3]
            corner[:2] += self.inset
            corner[2] = self.corner_height_m
            self.command_plate(tilted_plate_pose(corner, math.radians(self.seat_roll_deg),
                                                 math.radians(self.seat_pitch_deg), lowest_corner(self._rec)))
            self._next("tilt", "re-tilting over the rails' corner")
        return Status.RUNNING

    def _tilt(self) -> Status:
        if self._settled():
            self._arm.comply(self._compliance(z=False, tilt=False))
            self.met = 0
            self._next("press", "pressing into the rails' corner")
        return Status.RUNNING

    def _press(self) -> Status:
        """Until both rails push back: then level the plate in the air, about its corner, still pressed."""
        F = self.force_B()
        met = F[0] > 0.7 * self.seat_side_n and F[1] > 0.7 * self.seat_side_n
        self.met = self.met + 1 if met else 0
        if self.met >= PRESSED_TICKS:
            self._arm.comply(self._compliance(z=False, tilt=False, centred=True))
            P = self.motion_base()
            corner = P[:3, :3] @ lowest_corner(self._rec) + P[:3, 3]
            self.command_plate(tilted_plate_pose(corner, 0.0, 0.0, lowest_corner(self._rec)))
            self._next("level_air", f"levelling in the rails' corner ({F[0]:.0f} N, {F[1]:.0f} N)")
        return Status.RUNNING

    def _level_air(self) -> Status:
        if self._settled():
            self._arm.comply(self._compliance(z=True, tilt=False, centred=True))
            self.fz: list[float] = []
            self._next("descend", "descending level, pressed into the corner")
        return Status.RUNNING

    def _descend(self) -> Status:
        self.fz.append(float(self.force_B()[2]))
        if len(self.fz) >= LANDED_TICKS and np.mean(self.fz[-LANDED_TICKS:]) > 0.8 * self.seat_push_n:
            P = self.plate_pose()
            z = lowest_z(P, self._rec)
            if z > HUNG_M:
                return self._retry(P, z)
            self._arm.comply(self._compliance(z=True, tilt=True, centred=True))
            self._next("flush", f"pressing flush on the floor ({z * 1e3:.1f} mm)")
        elif self.wait > 3000:
            return self.fail("lost_contact", "the descent met nothing")
        return Status.RUNNING

    def _flush(self) -> Status:
        if self.wait > FLUSH_TICKS:
            self._arm.comply(None)  # the push is released: the arm holds where the floor put the plate
            self._next("release", "releasing the push")
        return Status.RUNNING

    def _release(self) -> Status:
        if self.wait > 100:
            self.hold()
            P = self.plate_pose()
            self.phase(f"seated? lowest {lowest_z(P, self._rec) * 1e3:.1f} mm, "
                       f"tilt {np.degrees(math.acos(min(1.0, P[2, 2]))):.2f} deg")
            return Status.SUCCESS
        return Status.RUNNING

    def _next(self, stage: str, text: str) -> None:
        self.stage, self.wait = stage, 0
        self.phase(text)

    def _retry(self, P: np.ndarray, z: float) -> Status:
        self.attempt += 1
        if self.attempt >= self.params.max_attempts:
            return self.fail("hung", f"the descent stopped {z * 1e3:.1f} mm above the floor: on a rail top")
        self.inset = self.inset + 0.003
        self._begin()
        return Status.RUNNING

    def terminate(self, new_status: Status) -> None:
        """Called by py_trees when the skill stops running: failed or interrupted, the arm goes stiff and holds."""
        if self.arm is not None and self.stopped_running(new_status):
            self.arm.comply(None)
        super().terminate(new_status)


class SeatCompliant(MotionAndForce, _SeatCompliant):
    """Seat the plate compliantly (see the module), each move planned from where the plate is measured to be."""


class SeatCompliantByForce(ForceOnly, _SeatCompliant):
    """Seat the plate compliantly (see the module), each move planned from the last commanded pose."""
