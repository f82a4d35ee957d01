"""The tree parameters: what every skill may be tuned by, checked when made, and each backend's defaults.

:class:`InsertionParams` holds lengths in m, angles in deg, forces in N,
speeds in m/s and times in s. ``contact_sensing`` is the backend's declared
capability ("motion+force": its measured pose tracks the command, so "the
plate stopped following" is a contact signal; "force": only the averaged
wrench is). No skill reads it: the tree builders (:mod:`autoinsert.trees`)
choose the behaviours for it when the tree is built
(:data:`autoinsert.skills.SENSING_VARIANTS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from ..robot.model import ModelError

__all__ = ["InsertionParams", "KINEMATIC_DEFAULTS", "backend_params", "CONTACT_SENSING", "MOTION_AND_FORCE",
           "FORCE_ONLY", "ModelError"]

MOTION_AND_FORCE = "motion+force"
FORCE_ONLY = "force"
CONTACT_SENSING = (FORCE_ONLY, MOTION_AND_FORCE)


@dataclass(frozen=True)
class InsertionParams:
    """Tunable parameters of the insertion trees (lengths m, angles deg, forces N, speeds m/s, times s).

    The speeds are those of contact-seeking motion; free-space moves go at the
    arm's slew limits. :data:`KINEMATIC_DEFAULTS` are the faster defaults the
    kinematic backend runs with (see :func:`backend_params`).
    """

    roll_deg: float = 3.0  # approach tilt raising the plate's +y end (above the +y rails, whatever the floor's roll)
    pitch_deg: float = 6.0  # approach tilt raising the plate's +x side (above the +x rails)
    yaw_bias_deg: float = 2.5  # approach yaw turning the far end of the long edge away from the x rail
    corner_inset_m: float = 0.040  # where the low corner first lands, inside the believed x rail
    corner_inset_y_m: float = 0.045  # ... and inside the believed y rail
    approach_height_m: float = 0.045  # corner height above the believed floor before descending
    floor_probe_m: float = 0.120  # the floor is touched again this far along x and along y (its tilt)
    free_speed_m_s: float = 0.020  # moving towards a contact that cannot be nearer than the search margin
    # how far a surface may be from where the initial belief puts it, at the corner: the misalignment bounds
    # (x 10 mm + 2 deg yaw x 0.51 m, y 10 mm + 2 deg x 0.19 m, z 5 mm + 1 deg x 0.51 m + 1 deg x 0.19 m) plus,
    # on the real (or testbed) arm, its own error at the plate that GEC leaves: GEC corrects the tool
    # position, not its orientation, and a few degrees of wrist error over the grip's lever is 10-15 mm
    search_margin_x_m: float = 0.045
    search_margin_y_m: float = 0.040
    search_margin_z_m: float = 0.030
    approach_speed_m_s: float = 0.003
    slide_speed_m_s: float = 0.002
    rotate_speed_deg_s: float = 0.2
    touch_speed_m_s: float = 0.0005  # the slow end of a touch that measures a floor height
    probe_speed_m_s: float = 0.001  # verification probes
    creep_m: float = 0.000005  # per tick, into a surface that is to stay touched (the plate follows it)
    touch_force_n: float = 15.0
    rail_force_n: float = 25.0  # above the floor's sliding friction (0.2 x 50 N) and the noise
    force_limit_n: float = 400.0
    max_descent_m: float = 0.060
    max_slide_m: float = 0.110
    max_square_deg: float = 10.0  # squaring turns at most this far before it gives up (yaw bias + misalignment)
    lift_clearance_m: float = 0.005  # the lowest point clears the rail tops by this before levelling
    max_attempts: int = 3
    average_window: int = 10  # wrench readings averaged for decisions
    phase_timeout_s: float = 150.0
    total_timeout_s: float = 480.0
    probe_m: float = 0.002  # verification probe beyond the clearance
    # what the backend can tell contact by, which picks the tree's behaviours when it is built (no skill reads
    # it): "force" (the averaged wrench alone, motion integrated on the commanded set-point: what a hydraulic
    # arm with 12-bit resolvers allows) or "motion+force" (also "the plate stopped following its last step",
    # exact only where the measured pose tracks the command)
    contact_sensing: str = "force"
    friction_guess: float = 0.2  # aluminium on aluminium: a slide's drag on the floor is not a rail
    square_turn_deg: float = 4.0  # force-only sensing: the x rail is touched again turned this far back ...
    square_search_m: float = 0.010  # ... each within this of where the slide put the rail
    slide_hover_m: float = 0.006  # force-only sensing: slides keep the lowest point this far above the floor
    seat_step_m: float = 0.001  # a plate hung on a rail's edge moves this far away from it (a resolver count)
    floor_tol_m: float = 0.002  # a plate measured this close to the found floor is down on it (resolver counts)
    pushed_ticks: int = 5  # ticks a rail must push back above rail_force_n before it counts as met

    def __post_init__(self) -> None:
        limits = {
            "roll_deg": (0.2, 10.0),
            "pitch_deg": (0.2, 15.0),
            "yaw_bias_deg": (0.0, 10.0),
            "corner_inset_m": (0.0, 0.1),
            "corner_inset_y_m": (0.0, 0.15),
            "approach_height_m": (0.0, 0.1),
            "floor_probe_m": (0.005, 0.3),
            "free_speed_m_s": (1e-4, 0.1),
            "search_margin_x_m": (0.0, 0.2),
            "search_margin_y_m": (0.0, 0.2),
            "search_margin_z_m": (0.0, 0.2),
            "approach_speed_m_s": (1e-4, 0.1),
            "slide_speed_m_s": (1e-4, 0.1),
            "rotate_speed_deg_s": (0.01, 10.0),
            "touch_speed_m_s": (1e-5, 0.01),
            "probe_speed_m_s": (1e-4, 0.05),
            "creep_m": (0.0, 0.0005),
            "touch_force_n": (1.0, 200.0),
            "rail_force_n": (1.0, 300.0),
            "force_limit_n": (20.0, 5000.0),
            "max_descent_m": (0.005, 0.3),
            "max_slide_m": (0.005, 0.5),
            "max_square_deg": (0.5, 20.0),
            "lift_clearance_m": (0.001, 0.05),
            "max_attempts": (1, 20),
            "average_window": (1, 500),
            "phase_timeout_s": (1.0, 3600.0),
            "total_timeout_s": (1.0, 36000.0),
            "probe_m": (0.0, 0.02),
            "friction_guess": (0.0, 1.0),
            "pushed_ticks": (1, 200),
            "floor_tol_m": (0.0001, 0.01),
            "seat_step_m": (0.00005, 0.005),
            "slide_hover_m": (0.0, 0.02),
            "square_turn_deg": (0.5, 15.0),
            "square_search_m": (0.001, 0.05),
        }
        if self.contact_sensing not in CONTACT_SENSING:
            raise ModelError(f"InsertionParams.contact_sensing: expected one of {', '.join(CONTACT_SENSING)}, "
                             f"got {self.contact_sensing!r}")
        for f in fields(self):
            if f.name == "contact_sensing":
                continue
            v = getattr(self, f.name)
            lo, hi = limits[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise ModelError(f"InsertionParams.{f.name}: expected a number in [{lo:g}, {hi:g}], got {v!r}")
        for name in ("max_attempts", "average_window", "pushed_ticks"):
            if not isinstance(getattr(self, name), int):
                raise ModelError(f"InsertionParams.{name}: expected an integer, got {getattr(self, name)!r}")
        if self.force_limit_n <= max(self.touch_force_n, self.rail_force_n):
            raise ModelError(f"InsertionParams.force_limit_n: {self.force_limit_n:g} N must exceed the working forces")

    @classmethod
    def from_mapping(cls, raw: object, base: "InsertionParams | None" = None) -> "InsertionParams":
        """Parameters from a parsed config file, over ``base`` (default: the defaults); unknown keys are
        refused with the list of known ones."""
        start = base if base is not None else cls()
        if raw is None:
            return start
        if not isinstance(raw, dict):
            raise ModelError(f"tree parameters must be a mapping, got {type(raw).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ModelError(f"unknown tree parameter {unknown[0]!r}; known: {', '.join(sorted(known))}")
        return replace(start, **raw)


#: The kinematic backend's defaults. Contact-seeking speeds are raised to half the arm's slew limits (50 mm/s,
#: 0.1 rad/s), moves that cannot meet anything at the slew limit: the kinematic simulator has no impact
#: dynamics (a blocked step is cut at first contact, the force has a constant magnitude), so the faster speeds
#: change no contact outcome it can model. Its plate tracks the command exactly, so "it stopped following"
#: is a contact signal, and the search margins need to cover only the drawn misalignment. On the dynamic
#: (pybullet) testbed and on hardware the conservative :class:`InsertionParams` defaults apply.
KINEMATIC_DEFAULTS: dict[str, object] = {
    "contact_sensing": "motion+force",
    "free_speed_m_s": 0.050,
    "approach_speed_m_s": 0.025,
    "slide_speed_m_s": 0.025,
    "rotate_speed_deg_s": 3.0,
    "probe_speed_m_s": 0.010,
    "creep_m": 0.00002,
    "search_margin_x_m": 0.030,
    "search_margin_y_m": 0.020,
    "search_margin_z_m": 0.020,
    "floor_probe_m": 0.020,
    "max_square_deg": 6.0,
    "pushed_ticks": 3,
    "floor_tol_m": 0.001,
    "seat_step_m": 0.0003,
    "phase_timeout_s": 60.0,
    "total_timeout_s": 240.0,
}


def backend_params(sim: str | None, raw: object = None) -> InsertionParams:
    """The tree parameters for backend ``sim`` ("kinematic", "pybullet", or None for the plain defaults),
    with the config mapping ``raw`` (if any) applied over that backend's defaults."""
    base = InsertionParams(**KINEMATIC_DEFAULTS) if sim == "kinematic" else InsertionParams()  # type: ignore[arg-type]
    return InsertionParams.from_mapping(raw, base)
