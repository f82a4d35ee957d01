"""The sensing handler's contact view: the perception's estimate of the tick, computed only when asked for."""

import numpy as np
import py_trees
import pytest

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.arm import ArmSample
from autoinsert.skills.context import KEYS, NAMESPACE, InsertionParams
from autoinsert.trees.sensing import Sensing

STD = np.array([4.5, 3.7, 5.9, 0.26, 0.33, 0.16])


def _sample(rec: ReceptacleGeometry, point_P: np.ndarray, force_B: np.ndarray) -> ArmSample:
    """The plate level 1 mm over its seat, pushed at ``point_P`` (plate frame) by ``force_B`` (receptacle axes)."""
    B = rec.pose_in_base()
    P = np.eye(4)
    P[2, 3] = 0.001
    tool = B @ P @ np.linalg.inv(rec.plate.plate_in_tool())
    F_tool = tool[:3, :3].T @ (B[:3, :3] @ force_B)
    r_tool = (rec.plate.plate_in_tool() @ np.append(point_P, 1.0))[:3]  # the point in tool coordinates
    return ArmSample(0.0, 0, tool, np.concatenate([F_tool, np.cross(r_tool, F_tool)]), STD.copy())


def _view():
    return py_trees.blackboard.Blackboard.get(f"{NAMESPACE}/{KEYS.CONTACT}")


def test_the_view_names_the_corner_a_push_comes_from_and_is_computed_only_when_asked():
    py_trees.blackboard.Blackboard.clear()
    rec = ReceptacleGeometry().nominal()
    corner = np.array([-rec.plate.width_m / 2, -rec.plate.length_m / 2, 0.0])
    sensing = Sensing(InsertionParams(average_window=1), rec.pose_in_base(), receptacle=rec)
    sensing.ingest(_sample(rec, corner, np.array([0.0, 0.0, 100.0])))
    view = _view()
    assert view.computed() is None  # nobody asked: nothing paid
    est = view.estimate()
    assert est.kind == "point"
    assert np.linalg.norm(np.asarray(est.point_plate_m) - corner) < 0.005
    assert view.computed() is est  # kept for the rest of the tick (and for the trace)


def test_without_the_receptacle_there_is_no_contact_view():
    py_trees.blackboard.Blackboard.clear()
    rec = ReceptacleGeometry().nominal()
    sensing = Sensing(InsertionParams(average_window=1), rec.pose_in_base())
    sensing.ingest(_sample(rec, np.zeros(3), np.array([0.0, 0.0, 50.0])))
    assert _view() is None


@pytest.mark.parametrize("side", [(1, 0), (0, -1)])
def test_a_push_inside_a_tube_face_is_not_taken_for_one_point(side):
    """A vertical push under a tube's flat bottom could as well be the plate lying on a surface there (a
    distributed contact): the estimate says so, and the skills fall back on the centre of pressure."""
    py_trees.blackboard.Blackboard.clear()
    rec = ReceptacleGeometry().nominal()
    sx, sy = side
    point = np.array([sx * rec.plate.width_m / 2 * 0.97, sy * rec.plate.length_m / 2 * 0.97, 0.0])
    sensing = Sensing(InsertionParams(average_window=1), rec.pose_in_base(), receptacle=rec)
    sensing.ingest(_sample(rec, point, np.array([0.0, 0.0, 120.0])))
    est = _view().estimate()
    assert est.kind == "multi", est.detail
