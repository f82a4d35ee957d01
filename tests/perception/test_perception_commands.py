"""The perception commands (``calibrate wrist``, ``bench contact``) and a small benchmark run."""

import json

import pytest

from autoinsert.cli import build_parser
from autoinsert.perception.wrist import WristCalibration
from sims.contact_bench import BenchConfig, run_benchmark


def _run(argv):
    """``calibrate wrist`` is the CLI's own; ``bench contact`` comes from the pybullet backend's commands."""
    args = build_parser().parse_args(argv)
    return args.func(args)


def test_calibrate_wrist_writes_a_versioned_file(tmp_path, capsys):
    out = tmp_path / "wrist.json"
    assert _run(["calibrate", "wrist", "-o", str(out), "--readings", "10", "--json", "--seed", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["condition_number"] < 50
    assert report["residual_rms"]["Fz_n"] < 3.0  # ~ Table 2 / sqrt(10)
    assert report["residual_rms_nominal_gravity"]["Fz_n"] > report["residual_rms"]["Fz_n"]
    assert report["payload"]["mass_kg"] == pytest.approx(18.0, abs=0.2)
    cal = WristCalibration.load(out)
    assert cal.fit.n_samples == report["n_samples"] and cal.payload is not None
    assert report["provenance"]["source"] == "testbed" and cal.provenance.source == "testbed"


def test_bench_contact_refuses_bad_calibrations(tmp_path, small_calibration):
    with pytest.raises(ValueError, match="cannot read wrist calibration"):
        _run(["bench", "contact", "--calibration", str(tmp_path / "missing.json")])
    bare = tmp_path / "bare.json"
    small_calibration.with_payload(None).save(bare)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="has no payload model"):
        _run(["bench", "contact", "--calibration", str(bare)])
    with pytest.raises(ValueError, match="BenchConfig.windows"):
        BenchConfig(windows=(0,))


def test_a_small_benchmark_run(small_calibration):
    cfg = BenchConfig(forces_n=(100.0,), windows=(100,), n_drop=3, n_side=1, n_probe=3, n_flush=2, n_pivot=1,
                      n_jam=1, belief="nominal", seed=4)
    r = run_benchmark(cfg, calibration=small_calibration)
    for key in ("median_point_error_mm", "face_accuracy", "multi_contact_recall", "multi_contact_false_rate"):
        assert key in r
    assert r["cases"]["single"] >= 5 and r["cases"]["multi"] >= 3
    assert r["median_point_error_mm"] < 8.0
    assert r["face_accuracy"] >= 0.8
    assert r["sweep"][0]["force_n"] == 100.0


@pytest.mark.slow
def test_quick_benchmark_meets_the_targets(capsys):
    assert _run(["bench", "contact", "--quick", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["median_point_error_mm"] <= 5.0
    assert r["face_accuracy"] >= 0.99
    assert r["multi_contact_recall"] >= 0.95
    assert r["multi_contact_false_rate"] <= 0.01
