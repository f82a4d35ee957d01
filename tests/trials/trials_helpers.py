"""Shared helpers of the campaign tests: the scripted double by path, small campaign configs, stored outcomes."""

from __future__ import annotations

from pathlib import Path

from autoinsert.trials.campaign import CampaignConfig
from autoinsert.trials.spec import Misalignment, parse_misalign

HERE = Path(__file__).resolve().parent
DOUBLE = f"{HERE / 'doubles.py'}:scripted_trial"
FAULTY = f"{HERE / 'doubles.py'}:faulty_trial"


def make_cfg(n: int = 40, *, seed: int = 7, trial_fn: str = DOUBLE, clearances_m=(0.001,), sleep_s: float = 0.001,
             tree: str = "exploratory", dist: str = "uniform", sweep=()) -> CampaignConfig:
    return CampaignConfig(tree=tree, sim="kinematic", n=n, clearances_m=tuple(clearances_m),
                          misalignment=Misalignment(parse_misalign("x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg"),
                                                    dist),
                          seed=seed, config_json=f'{{"sleep_s": {sleep_s}}}', sweep=tuple(sweep), trial_fn=trial_fn)


def outcomes(store_path, campaign_id=None) -> dict[tuple[int, int], tuple]:
    """(point, index) -> (seed, misalignment, outcome) of a stored campaign (the only one if not given)."""
    from autoinsert.trials.store import TrialStore

    with TrialStore.open(store_path, readonly=True) as st:
        cid = campaign_id if campaign_id is not None else st.campaigns()[-1].id
        return {(r.point, r.trial_index): (r.spec.seed, r.spec.misalign, r.result.outcome()) for r in st.trials(cid)}
