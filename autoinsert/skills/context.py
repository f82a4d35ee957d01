"""What every insertion skill shares, by one import: parameters, blackboard keys, and the pose maths of the plate.

A thin module over the three it is made of:

- :mod:`.params`: :class:`InsertionParams`, :data:`KINEMATIC_DEFAULTS`, :func:`backend_params`;
- :mod:`.keys`: the blackboard's :data:`NAMESPACE` and :class:`KEYS`;
- :mod:`.geometry`: the plate's pose maths and geometry, pure functions of numpy arrays.

Everything that was importable from here still is.
"""

from __future__ import annotations

from .geometry import (_plate_geometry, edge_heading, extreme_below, extreme_point_below, face_heading, floor_frame,
                       lowest_corner, lowest_z, pivot, plate_pose_in, plate_solid, points_below, rotation_about,
                       tilted_plate_pose, tool_target)
from .keys import KEYS, NAMESPACE
from .params import CONTACT_SENSING, FORCE_ONLY, KINEMATIC_DEFAULTS, MOTION_AND_FORCE, InsertionParams, ModelError, \
    backend_params

__all__ = [
    "InsertionParams",
    "KINEMATIC_DEFAULTS",
    "backend_params",
    "CONTACT_SENSING",
    "MOTION_AND_FORCE",
    "FORCE_ONLY",
    "KEYS",
    "NAMESPACE",
    "rotation_about",
    "pivot",
    "tool_target",
    "plate_pose_in",
    "lowest_corner",
    "tilted_plate_pose",
    "plate_solid",
    "extreme_below",
    "extreme_point_below",
    "points_below",
    "lowest_z",
    "face_heading",
    "edge_heading",
    "floor_frame",
    "ModelError",
    "_plate_geometry",
]
