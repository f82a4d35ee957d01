"""Shared fixtures of the perception tests: one small hung-mass calibration on the testbed per session."""

import pytest

from sims.wrist_experiment import HungMassDesign, calibrate_wrist

# A lighter experiment than the default (two masses, 20 readings per sample): about a second.
SMALL_DESIGN = HungMassDesign(masses_kg=(15.0, 40.0), readings_per_sample=20, zero_readings=200)


@pytest.fixture(scope="session")
def small_calibration():
    """Wrist calibration (and plate payload model) identified on the default testbed, seeded."""
    return calibrate_wrist(SMALL_DESIGN, seed=3)
