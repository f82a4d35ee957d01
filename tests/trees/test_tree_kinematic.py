"""The trees on the kinematic backend: seeded insertions, the baseline, the trial function, the simulator's contacts."""

import math

import fcl
import numpy as np
import pytest

from autoinsert.fixture import ReceptacleGeometry, seat_check
from autoinsert.runner import run_insertion, run_trial, simulate
from autoinsert.skills.context import KEYS, backend_params, rotation_about
from autoinsert.trials.spec import TrialSpec
from sims.kinematic import KinematicConfig, KinematicSim, box_depths, hover_pose

DEG = math.pi / 180


@pytest.mark.parametrize("misalign, seed", [
    ((0.004, -0.003, 0.002, 0.3 * DEG, -0.2 * DEG, 0.8 * DEG), 1),
    ((0.010, 0.010, 0.005, 1.0 * DEG, 1.0 * DEG, 2.0 * DEG), 2),  # a corner of the misalignment box
    ((-0.010, -0.010, -0.005, -1.0 * DEG, -1.0 * DEG, -2.0 * DEG), 3),  # the opposite corner
])
def test_exploratory_inserts_at_1mm_clearance(misalign, seed):
    rec = ReceptacleGeometry(clearance_m=0.001, misalign=misalign)
    out = simulate("exploratory", "kinematic", rec, seed=seed)
    assert out.success, out.detail
    assert out.failure_mode is None and out.tree_status == "SUCCESS"
    assert out.peak_force_n < out.force_limit_n
    assert out.sim_time_s < 30.0


def test_direct_baseline_ends_with_a_named_outcome():
    rec = ReceptacleGeometry(misalign=(0.004, -0.003, 0.002, 0.3 * DEG, -0.2 * DEG, 0.8 * DEG))
    out = simulate("direct", "kinematic", rec, seed=1)
    # seeded: the one-shot correction lands the plate on a rail's edge (the thesis' first algorithm's failure)
    assert not out.success and out.failure_mode == "hung" and out.tree_status == "FAILURE"
    assert out.detail.startswith("tree failed (hung); truth: a corner is")
    assert out.ticks == 1049 and out.peak_force_n < out.force_limit_n  # 39 of them the back-off's 20 mm lift


def test_run_trial_uses_the_backend_defaults_and_the_config():
    spec = TrialSpec("exploratory", "kinematic", 0.001, (0.003, 0.002, -0.001, 0.0, 0.0, 0.5 * DEG), 7,
                     '{"max_attempts":4}')
    r = run_trial(spec)
    assert r.success and r.failure_mode is None and r.ticks == 1083
    again = run_trial(spec)
    assert again.outcome() == r.outcome()  # seeded: the same spec gives the same trial


def test_squaring_finds_the_receptacle_heading_to_a_fraction_of_a_milliradian():
    mis = (0.002, 0.003, -0.002, 0.6 * DEG, -0.7 * DEG, -1.5 * DEG)
    rec = ReceptacleGeometry(misalign=mis)
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=4))
    errors = {}

    def watch(root, sensing, k):
        phase = sensing.bb.get(KEYS.PHASE) or ""
        if phase.startswith("SlideToRail -y") and "yaw" not in errors:
            E = np.linalg.inv(ksim.true_receptacle_pose) @ sensing.bb.get(KEYS.BELIEF)
            errors["yaw"] = math.atan2(E[1, 0], E[0, 0])
            errors["tilt"] = math.acos(min(1.0, E[2, 2]))

    out = run_insertion("exploratory", ksim, rec, lambda: seat_check(ksim.plate_pose_in_receptacle(), rec),
                        backend_params("kinematic"), observers=(watch,))
    assert out.success
    assert abs(errors["yaw"]) < 0.4e-3  # well inside c/L = 1 mrad (the misalignment was 26 mrad)
    assert errors["tilt"] < 0.2e-3  # the floor touches found the receptacle's tilt (17 mrad misaligned)


def test_separating_axis_depth_matches_fcl_near_contact():
    rec = ReceptacleGeometry(misalign=(0.003, -0.002, 0.001, 0.01, -0.01, 0.02))
    ksim = KinematicSim(KinematicConfig(receptacle=rec))
    rng = np.random.default_rng(0)
    H = hover_pose(rec.nominal())
    compared = 0
    for _ in range(1000):
        T = H.copy()
        T[:3, 3] += rng.uniform([-0.02, -0.02, -0.08], [0.02, 0.02, 0.0])
        T[:3, :3] = rotation_about(rng.normal(size=3), rng.uniform(0, 0.08)) @ T[:3, :3]
        X = ksim._R_inv @ T
        pairs = box_depths(X[None, :3, :3], X[None, :3, 3], ksim._centres, ksim._halves, ksim._fix_centres,
                           ksim._fix_halves)[0]
        W = T @ ksim._plate_in_tool
        for i, j in zip(*np.nonzero(np.abs(pairs) < 0.002)):
            _, pobj, Tb = ksim._plate_objs[i]
            _, fobj, _ = ksim._fixture_objs[j]
            Wb = W @ Tb
            pobj.setTransform(fcl.Transform(Wb[:3, :3], Wb[:3, 3]))
            res = fcl.CollisionResult()
            hit = fcl.collide(pobj, fobj, ksim._req, res) > 0
            assert hit == (pairs[i, j] > 0)  # the same verdict, touching or not
            if hit and pairs[i, j] < 2e-4:
                assert max(c.penetration_depth for c in res.contacts) == pytest.approx(pairs[i, j], abs=2e-6)
                compared += 1
    assert compared > 20


def test_kinematic_sim_never_lets_the_plate_sink_past_its_tolerance():
    rec = ReceptacleGeometry(misalign=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    ksim = KinematicSim(KinematicConfig(receptacle=rec, seed=0))
    ksim.start()
    target = ksim.tool_pose()
    target[2, 3] -= 0.2  # 20 cm straight down, through the floor
    ksim.command(target)
    for _ in range(400):
        ksim.tick()
    depth = max((c.depth_m for c in ksim.contacts), default=0.0)
    assert 0.0 < depth <= ksim.config.max_penetration_m + 1e-9
    assert abs(ksim.plate_pose_in_receptacle()[2, 3]) <= ksim.config.max_penetration_m + 1e-9
    assert not ksim.at_goal()  # the set-point did not wind up below the floor
