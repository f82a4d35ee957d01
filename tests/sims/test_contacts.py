"""pybullet's contact reporting, as the testbed reads it: force on the plate, friction mu = 0.2."""

import math

import numpy as np
import pybullet as pb
import pytest

from sims.testbed import contact_forces_on_a


def _sliding_box(box_first: bool):
    """A 10 kg box pushed through its centre along a floor (40 N x, 10 N y); returns (client, box, floor)."""
    c = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setTimeStep(0.001, physicsClientId=c)

    def floor():
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[3, 3, 0.1], physicsClientId=c)
        return pb.createMultiBody(0, shape, basePosition=[0, 0, -0.1], physicsClientId=c)

    def box():
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.1, 0.1, 0.1], physicsClientId=c)
        return pb.createMultiBody(10, shape, basePosition=[0, 0, 0.1], physicsClientId=c)

    if box_first:
        b = box()
        f = floor()
    else:
        f = floor()
        b = box()
    for body in (b, f):
        pb.changeDynamics(body, -1, lateralFriction=math.sqrt(0.2), physicsClientId=c)
    for _ in range(300):
        centre = pb.getBasePositionAndOrientation(b, physicsClientId=c)[0]
        pb.applyExternalForce(b, -1, [40, 10, 0], centre, pb.WORLD_FRAME, physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
    return c, b, f


@pytest.mark.parametrize("box_first", [True, False])
def test_friction_opposes_sliding_and_has_mu_0_2(box_first):
    c, box, floor = _sliding_box(box_first)
    try:
        v = np.asarray(pb.getBaseVelocity(box, physicsClientId=c)[0])
        pts = pb.getContactPoints(box, floor, physicsClientId=c)
        total = sum(f for _, f, _ in contact_forces_on_a(pts, box, floor))
        normal = sum(n for _, _, n in contact_forces_on_a(pts, box, floor))
        assert total[2] == pytest.approx(10 * 9.81, rel=0.02)
        tangential = total[:2]
        assert np.dot(tangential, v[:2]) < 0, "friction on the box must oppose its sliding"
        assert np.linalg.norm(tangential) == pytest.approx(0.2 * normal, rel=0.03)
        reverse = sum(f for _, f, _ in contact_forces_on_a(pb.getContactPoints(floor, box, physicsClientId=c), floor, box))
        np.testing.assert_allclose(reverse, -total, atol=1e-9)
    finally:
        pb.disconnect(c)
