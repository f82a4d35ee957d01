"""The kinematic backend's compliant mode: the same admittance as the position layer, on its own contacts."""

import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry
from autoinsert.robot.compliance import STIFF, Compliance
from sims.kinematic import KinematicConfig, KinematicSim

PRESS = Compliance(damping=(STIFF, STIFF, 1e3, STIFF, STIFF, STIFF), wrench_n=(0, 0, 50.0, 0, 0, 0), filter_s=0.0,
                   max_offset_m=0.1)


def test_a_force_regulated_plate_descends_in_free_space_and_stops_on_a_surface():
    rec = ReceptacleGeometry(clearance_m=-0.004)  # the plate lands on the rail tops
    sim = KinematicSim(KinematicConfig(receptacle=rec, noise=False))
    z0 = sim.start().tool_pose[2, 3]
    sim.comply(PRESS)
    z1 = sim.tick().tool_pose[2, 3]  # nothing pushes back yet
    assert z0 - z1 == pytest.approx(50.0 / 1e3 * 0.01, rel=1e-9)  # 50 N / 1e3 N s/m for one 10 ms tick
    for _ in range(400):  # 60 mm hover less the 25.4 mm rails: about 0.7 s at 50 mm/s, then the rails hold it
        s = sim.tick()
    assert s.wrench_tool[2] > 0  # the rail tops push up
    assert sim.plate_pose_in_receptacle()[2, 3] == pytest.approx(rec.rail_m, abs=2e-4)


def test_leaving_the_compliant_mode_keeps_the_plate_where_the_offset_put_it():
    sim = KinematicSim(KinematicConfig(noise=False))
    sim.start()
    sim.comply(PRESS)
    for _ in range(20):
        sim.tick()
    here = sim.tool_pose()
    sim.comply(None)
    for _ in range(20):
        sim.tick()
    np.testing.assert_allclose(sim.tool_pose(), here, atol=1e-12)
