"""AlignAndRotate: square the plate's long edge against the x rail, then rotate it down level into place.

Stages (each a few seconds, all contact-driven):

1. ``square``: with the low corner in the receptacle corner, turn the plate
   about a vertical axis through its x-rail contact until a second contact
   along the edge shows (the moment about the pivot jumps): the edge is flush,
   which fixes yaw to the rail far better than positioning can (c/L).
2. ``relocate``: take the flush plate's yaw, x and y as the receptacle's.
3. ``untilt``: reduce roll and pitch to zero about the corner, still pressing
   lightly into the corner, so the plate swings down into the opening.
4. ``level``: lower onto the floor; while the floor force acts off-centre,
   rotate about the touching side to bring the other side down, until the
   force comes from the plate's centre.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from py_trees.common import Status

from .base import ArmSkill
from .context import extreme_below, extreme_point_below, lowest_corner, pivot
from .slide_to_rail import TICK_S, regulate

__all__ = ["AlignAndRotate"]

Z = np.array([0.0, 0.0, 1.0])


def _yaw(R: np.ndarray) -> float:
    """Heading of the plate's long edge (its y axis) in the horizontal plane, from +y [rad]."""
    return math.atan2(-R[0, 1], R[1, 1])


def _apart(A: np.ndarray, B: np.ndarray, lever_m: float = 0.5) -> float:
    """How far two poses are apart [m]: translation plus rotation times a typical lever arm."""
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3]) + lever_m * np.linalg.norm(pin.log3(A[:3, :3].T @ B[:3, :3])))


def _about(point: np.ndarray, R: np.ndarray) -> np.ndarray:
    """4x4 rotation ``R`` about ``point``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = point - R @ point
    return T


def _face_heading(R: np.ndarray) -> float:
    """Heading of the line where the plate's -x face meets a horizontal plane (a rail's top edge).

    On a rolled and pitched plate this differs from the edge's own heading by
    about tan(roll) tan(pitch): the face touches the rail along that line.
    """
    d = np.cross(R @ np.array([-1.0, 0.0, 0.0]), Z)
    return math.atan2(-d[0], d[1])


class AlignAndRotate(ArmSkill):
    def __init__(self, name: str = "AlignAndRotate") -> None:
        super().__init__(name)

    def initialise(self) -> None:
        assert self.receptacle is not None
        self.corner_P = lowest_corner(self.receptacle)
        self.cmd = self.plate_pose()
        self.stage = "square"
        self.turned = 0.0
        self.flush_ticks = 0
        self.level_ticks = 0
        self._far_only = False
        self._pivot_along = 0.0
        self._sign = 1.0
        self._baseline = []
        self._pass = 0
        self._level_turn = 0.0
        self.phase("squaring the long edge to the x rail")

    # -- helpers -----------------------------------------------------------------------------
    def _corner_B(self, P: np.ndarray) -> np.ndarray:
        return P[:3, :3] @ self.corner_P + P[:3, 3]

    def _rail_corner(self) -> np.ndarray:
        """The top of the receptacle's (-x, -y) rail corner, believed frame: the tilted plate leans on it."""
        assert self.receptacle is not None
        ox, oy = self.receptacle.opening_m
        return np.array([-ox / 2, -oy / 2, self.receptacle.rail_m])

    def _keep_corner(self, F: np.ndarray) -> np.ndarray:
        """Set-point correction that keeps light contact with the floor and both rails."""
        p = self.params
        return np.array([regulate(F[0], p.light_force_n), regulate(F[1], p.light_force_n), regulate(F[2], p.light_force_n)])

    def update(self) -> Status:
        stages = {"square": self._square, "touch_y": self._touch_y, "flatten": self._flatten, "untilt": self._untilt,
                  "level": self._level}
        return stages[self.stage]()

    # -- stage 1: square the edge against the x rail ----------------------------------------
    def _start_square(self) -> None:
        """Pivot about the part touching the x rail; swing the other end of the edge towards the rail."""
        assert self.receptacle is not None
        P = self.plate_pose()
        corner = self._corner_B(P)
        touch = extreme_point_below(P, self.receptacle, 0, -1.0, self.receptacle.rail_m)
        along = 0.0 if touch is None else float(np.min(touch[:, 1]) - corner[1])  # nearest touching part
        self._far_only = along > 0.05  # the far part of the edge touches, not the corner
        self._pivot_along = along if self._far_only else 0.0
        self._sign = -1.0 if self._far_only else 1.0
        self._baseline: list[float] = []

    def _square(self) -> Status:
        p = self.params
        F = self.force_B()
        if self.turned == 0.0 and not self._baseline:
            self._start_square()
        pivot_B = self._corner_B(self.cmd) + np.array([0.0, self._pivot_along, 0.0])
        m = float(self.moment_B_about(pivot_B)[2])
        if len(self._baseline) < 10:
            self._baseline.append(m)
        else:
            lag = abs(_yaw(self.cmd[:3, :3]) - _yaw(self.plate_pose()[:3, :3]))
            # flush: the rotation is blocked, the arm no longer follows it (a moment rule is fooled by
            # contacts at the corner coming and going as it turns)
            blocked = lag > math.radians(0.03)
            self.flush_ticks = self.flush_ticks + 1 if blocked else 0
            if self.flush_ticks >= 3:
                return self._squared()
        if abs(self.turned) > math.radians(4.0):
            return self.fail("jammed", "the long edge did not square against the rail within 4 deg")
        rate = math.radians(p.rotate_speed_deg_s) * TICK_S * 0.2
        self.cmd = pivot(self.cmd, pivot_B, Z, self._sign * rate)
        self.turned += rate
        self.command_plate(self.cmd)
        return Status.RUNNING

    def _squared(self) -> Status:
        """First squaring (coarse, short contact span): take it as the rail's heading, flatten, square finely."""
        self._relocate()
        self.stage = "touch_y"
        self._pushed = 0
        self._touch_start = self.cmd[1, 3]
        self.phase("heading known: touching the y rail again")
        return Status.RUNNING

    def _touch_y(self) -> Status:
        """Slide along the (now squared) x rail to the y rail; locate it with the heading right."""
        assert self.receptacle is not None
        p = self.params
        F = self.force_B()
        self._pushed = self._pushed + 1 if F[1] > p.rail_force_n else 0
        if self._pushed >= 5:
            P = self.plate_pose()
            shift = np.zeros(3)
            shift[1] = extreme_below(P, self.receptacle, 1, -1.0, self.receptacle.rail_m) + self.receptacle.opening_m[1] / 2
            B = self.belief.copy()
            B[:3, 3] += B[:3, :3] @ shift
            self.set_belief(B)
            self.cmd = self.plate_pose()
            if self._pass == 0:
                self._pass = 1
                self.stage = "flatten"
                self.phase("corner located: flattening the tilt")
            else:
                self.stage = "untilt"
                self.phase("square and located: rotating down")
            return Status.RUNNING
        if abs(self.cmd[1, 3] - self._touch_start) > p.max_slide_m:
            return self.fail("lost_contact", "the y rail was not found again")
        step = np.array([regulate(F[0], p.light_force_n), 0.0 if self._pushed else -p.slide_speed_m_s * TICK_S * 0.5, 0.0])
        self.cmd[:3, 3] += step
        self.command_plate(self.cmd)
        return Status.RUNNING

    def _flatten(self) -> Status:
        """Reduce roll and pitch about the corner: the whole long edge below the rail top, little coupling."""
        R = self.cmd[:3, :3]
        roll = math.atan2(R[2, 1], R[2, 2])
        pitch = -math.asin(max(-1.0, min(1.0, -R[2, 0])))  # positive: +x side raised
        rate = math.radians(self.params.rotate_speed_deg_s) * TICK_S
        corner = self._rail_corner()
        excess_pitch = pitch - math.radians(self.params.flat_pitch_deg)
        excess_roll = roll - math.radians(self.params.flat_roll_deg)
        if excess_pitch > 1e-6:
            self.cmd = pivot(self.cmd, corner, np.array([0.0, 1.0, 0.0]), min(rate, excess_pitch))
            self.command_plate(self.cmd)
            return Status.RUNNING
        if excess_roll > 1e-6:
            self.cmd = pivot(self.cmd, corner, np.array([1.0, 0.0, 0.0]), -min(rate, excess_roll))
            self.command_plate(self.cmd)
            return Status.RUNNING
        self.stage = "square"
        self.turned = 0.0
        self.flush_ticks = 0
        self._baseline = []
        self.phase("squaring the long edge finely")
        return Status.RUNNING

    # -- stage 2: the flush plate says where the receptacle is ------------------------------
    def _relocate(self) -> Status:
        assert self.receptacle is not None
        P = self.plate_pose()
        corner = self._corner_B(P)
        psi = _face_heading(P[:3, :3])
        B = self.belief.copy()
        B = B @ pivot(np.eye(4), corner, Z, psi)  # the rail runs along the plate's edge
        self.set_belief(B)
        P = self.plate_pose()
        F = self.force_B()
        shift = np.zeros(3)
        for axis in (0, 1):
            if axis == 1:
                continue  # squaring turned the plate about the corner: keep what SlideToRail -y found
            extent = extreme_below(P, self.receptacle, axis, -1.0, self.receptacle.rail_m)
            shift[axis] = extent + self.receptacle.opening_m[axis] / 2
        B[:3, 3] += B[:3, :3] @ shift
        self.set_belief(B)
        self.cmd = self.plate_pose()
        self.phase(f"edge flush: rail heading {math.degrees(psi):+.3f} deg from belief")
        return Status.RUNNING

    # -- stage 3: rotate down about the corner -------------------------------------------
    def _untilt(self) -> Status:
        p = self.params
        F = self.force_B()
        R = self.cmd[:3, :3]
        roll = math.atan2(R[2, 1], R[2, 2])
        pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
        rate = math.radians(p.rotate_speed_deg_s) * TICK_S
        corner = self._rail_corner()
        if abs(pitch) > 1e-6:
            self.cmd = pivot(self.cmd, corner, np.array([0.0, 1.0, 0.0]), -math.copysign(min(rate, abs(pitch)), pitch))
        elif abs(roll) > 1e-6:
            self.cmd = pivot(self.cmd, corner, np.array([1.0, 0.0, 0.0]), -math.copysign(min(rate, abs(roll)), roll))
        else:
            self.stage = "level"
            self.phase("lowering level onto the floor")
            return Status.RUNNING
        keep = self._keep_corner(F)  # stay against both rails: contact, not the belief, places the plate
        self.cmd[:3, 3] += np.array([keep[0], keep[1], 0.0])
        self.command_plate(self.cmd)
        return Status.RUNNING

    # -- stage 4: level on the floor ------------------------------------------------------
    def _level(self) -> Status:
        assert self.receptacle is not None
        p = self.params
        F = self.force_B()
        P = self.plate_pose()
        centre = P[:3, 3]
        if F[2] < p.touch_force_n:
            self.level_ticks = 0
            keep = self._keep_corner(F)  # light pressure into the rails' corner while going down
            self.cmd[:2, 3] += keep[:2]
            self.cmd[2, 3] -= p.approach_speed_m_s * TICK_S * 0.2
            self.command_plate(self.cmd)
            return Status.RUNNING
        M = self.moment_B_about(centre)
        r = np.array([-M[1] / F[2], M[0] / F[2], 0.0])  # where the floor force acts, from the centre
        plate = self.receptacle.plate
        off = max(abs(r[0]) / (plate.width_m / 2), abs(r[1]) / (plate.length_m / 2))
        if off < 0.25:
            self.level_ticks += 1
            if self.level_ticks >= 10:
                self._take_floor_tilt(P)
                self.phase("level: the floor pushes at the plate's centre")
                if self.arm is not None:
                    self.arm.hold()
                return Status.SUCCESS
            return Status.RUNNING
        self.level_ticks = 0
        if self.turned_level() > math.radians(3.0):
            return self.fail("wedged", "could not bring the plate level on the floor")
        # turn about the touching edge of the lower face (plate axes: the plate is tilted to the belief),
        # the long way first: it lowers the far side and moves nothing sideways
        R = P[:3, :3]
        r_p = R.T @ r
        r_p[2] = 0.0
        if abs(r_p[1]) / (plate.length_m / 2) >= abs(r_p[0]) / (plate.width_m / 2):
            axis = R @ np.array([math.copysign(1.0, r_p[1]), 0.0, 0.0])  # right-handed turn lowers the far end
            edge = np.array([0.0, math.copysign(plate.length_m / 2, r_p[1]), 0.0])  # the touching end's edge
        else:
            axis = R @ np.array([0.0, -math.copysign(1.0, r_p[0]), 0.0])
            edge = np.array([math.copysign(plate.width_m / 2, r_p[0]), 0.0, 0.0])
        rate = math.radians(p.rotate_speed_deg_s) * TICK_S * 0.1
        if _apart(self.cmd, P) > 0.0005:  # the last turns were blocked: start again from where the plate is
            self.cmd = P.copy()
        self.cmd = pivot(self.cmd, R @ edge + centre, axis, rate)
        self._level_turn += rate
        self.command_plate(self.cmd)
        return Status.RUNNING

    def _take_floor_tilt(self, P: np.ndarray) -> None:
        """The plate lies flat on the floor now: tilt the belief about the corner so the floor is level in it."""
        corner = self._corner_B(P)
        tilt = np.eye(4)
        tilt[:3, :3] = P[:3, :3]
        tilt[:3, :3] = pivot(np.eye(4), corner, Z, -_yaw(P[:3, :3]))[:3, :3] @ P[:3, :3]  # keep the heading
        B = self.belief @ _about(corner, tilt[:3, :3])
        self.set_belief(B)

    def turned_level(self) -> float:
        return self._level_turn
