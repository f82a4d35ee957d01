"""Shared fixtures of the VME tests."""

import pytest


@pytest.fixture(scope="session")
def sim_calibration_files(tmp_path_factory):
    """The testbed's own calibrations (identified on the simulator, and recorded so), as files: (wrist, gec)."""
    from sims.testbed_arm import default_gec, default_wrist_calibration

    d = tmp_path_factory.mktemp("simcal")
    default_wrist_calibration().save(d / "wrist.json")
    default_gec().save(d / "gec.json")
    return str(d / "wrist.json"), str(d / "gec.json")
