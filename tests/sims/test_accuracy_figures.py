"""``bench accuracy``'s figures: the keys it reports, wired to the right experiments (doubles, no physics)."""

import numpy as np

import sims.accuracy as accuracy
from autoinsert.robot.bsc import BaseSensorControl
from autoinsert.robot.pi import JointPI


def test_the_figures_keep_their_keys_and_add_bsc_without_its_torque_loop(monkeypatch):
    runs = []

    def repeatability(make, **kw):
        ctrl = make()
        runs.append(ctrl)
        if isinstance(ctrl, JointPI):
            rms = 14.0
        else:
            rms = 3.0 if any(ctrl.gains.estimate_weight) else 6.0
        return {"rms_mm": rms, "max_mm": 2 * rms, "final_error_counts_rms": [], "q_ref_rad": np.zeros(6)}

    result = type("R", (), dict(uncorrected_rms_mm=34.0, uncorrected_max_mm=55.0, gec0_rms_mm=13.0, gec2_rms_mm=7.0,
                                gec2_max_mm=10.0, gec2_rank=165, gec2_condition=1e4))
    monkeypatch.setattr(accuracy, "repeatability", repeatability)
    monkeypatch.setattr(accuracy, "absolute_accuracy", lambda *a, **k: (result, None, None))
    monkeypatch.setattr(accuracy, "plane_points", lambda *a, **k: np.full((3, 3), 0.004))
    out = accuracy.accuracy_figures(quick=True)
    assert list(out) == [
        "repeatability_pi_rms_mm", "repeatability_pi_max_mm", "repeatability_bsc_rms_mm", "repeatability_bsc_max_mm",
        "repeatability_ratio", "repeatability_bsc_no_torque_loop_rms_mm", "resolver_limit_rms_mm",
        "accuracy_uncorrected_rms_mm", "accuracy_uncorrected_max_mm", "accuracy_gec0_rms_mm", "accuracy_gec2_rms_mm",
        "accuracy_gec2_max_mm", "gec2_rank", "gec2_condition_number", "plane_bsc_rms_mm", "plane_bsc_gec0_rms_mm",
        "plane_bsc_gec2_rms_mm", "returns", "poses", "held_out", "plane_points",
    ]
    assert (out["repeatability_bsc_rms_mm"], out["repeatability_bsc_no_torque_loop_rms_mm"]) == (3.0, 6.0)
    assert out["repeatability_ratio"] == round(14.0 / 3.0, 2)
    # the third run is BSC's cascade with every joint's base-sensor estimate weighted 0
    assert isinstance(runs[2], BaseSensorControl) and runs[2].gains.estimate_weight == (0.0,) * 6
