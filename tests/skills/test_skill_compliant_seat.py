"""SeatCompliant: the compliance it asks the arm for, checked against the geometry it is built from."""

import math

import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.compliance import STIFF
from autoinsert.skills.compliant_seat import SeatCompliant
from autoinsert.skills.context import backend_params
from autoinsert.trees import build_tree


def _skill() -> SeatCompliant:
    s = SeatCompliant()
    s.receptacle = ReceptacleGeometry()
    s._plate_in_tool = s.receptacle.plate.plate_in_tool()
    return s


def test_contact_frame_is_the_middle_of_the_faces_below_the_rail_tops():
    s = _skill()
    depth = 0.0254 - s.corner_height_m  # the corner is this far below the rail tops
    C = np.linalg.inv(s._plate_in_tool) @ s._contact_frame()  # in the plate frame
    along_x_face = depth / math.tan(math.radians(s.seat_roll_deg))  # the -x face dips below the rail top this long
    along_y_face = depth / math.tan(math.radians(s.seat_pitch_deg))
    assert np.allclose(C[:3, 3], [-0.1905 + along_y_face / 2, -0.508 + along_x_face / 2, 0.0], atol=1e-9)
    assert np.allclose(C[:3, :3], np.eye(3))


def test_phases_ask_for_the_compliance_the_docstring_describes():
    s = _skill()
    press = s._compliance(z=False, tilt=False)
    assert list(press.soft) == [True, True, False, False, False, True]
    assert press.wrench_n[:3] == (s.seat_side_n, s.seat_side_n, 0.0)  # the rails to push back, nothing from below
    descend = s._compliance(z=True, tilt=False)
    assert descend.wrench_n[2] == s.seat_push_n and descend.damping[3] == STIFF
    level = s._compliance(z=True, tilt=True, centred=True)
    assert all(level.soft) and level.frame_in_tool is None  # free tilt about the plate's centre


@pytest.mark.parametrize("sim, pitch, seat", [
    ("kinematic", "PitchCornerContact", "SeatCompliant"),
    ("pybullet", "PitchCornerContactByForce", "SeatCompliantByForce"),
])
def test_compliant_tree_runs_its_phases_under_the_guards(sim, pitch, seat):
    root = build_tree("compliant", backend_params(sim))
    nodes = {n.name: n for n in root.iterate()}
    ancestors = []
    node = nodes[seat]
    while node.parent is not None:
        node = node.parent
        ancestors.append(node.name)
    assert {"Force < 400 N", "Sensors sane", "Within workspace and joint limits", "Total time"} <= set(ancestors)
    sequence = nodes["Compliant placement"]
    assert [c.children[0].name for c in sequence.children] == [pitch, seat]
