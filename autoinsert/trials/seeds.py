"""Seeds of a campaign's trials: one campaign seed spawns them all (numpy ``SeedSequence``).

Trial ``i`` owns ``SeedSequence(campaign_seed, spawn_key=(i,))``, which is
exactly ``SeedSequence(campaign_seed).spawn(i + 1)[i]``, so it is a pure
function of the campaign seed and ``i``: no trial's seed depends on how many
trials there are, on which ran before, or on the sweep point. That child is
split once more into two independent streams:

- ``(i, 0)`` draws the trial's initial misalignment;
- ``(i, 1)`` gives the integer :attr:`TrialSpec.seed` the trial function seeds
  its own noise from.

Every sweep point uses the same trial seeds (common random numbers): trial
``i`` at 0.5 mm and at 2 mm clearance starts from the same misalignment, which
sharpens comparisons between points.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_SEED", "check_campaign_seed", "misalign_rng", "trial_seed"]

#: Trial seeds are in ``[0, MAX_SEED)`` (fit a signed 64-bit SQLite integer).
MAX_SEED = 2**63


def check_campaign_seed(seed: int) -> int:
    """The campaign seed, if it is a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"--seed: expected a non-negative integer, got {seed!r}")
    return seed


def _child(campaign_seed: int, index: int, stream: int) -> np.random.SeedSequence:
    check_campaign_seed(campaign_seed)
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"trial index: expected a non-negative integer, got {index!r}")
    return np.random.SeedSequence(campaign_seed, spawn_key=(index, stream))


def trial_seed(campaign_seed: int, index: int) -> int:
    """Trial ``index``'s own integer seed (63 bits)."""
    hi, lo = _child(campaign_seed, index, 1).generate_state(2, np.uint32)
    return ((int(hi) << 32) | int(lo)) & (MAX_SEED - 1)


def misalign_rng(campaign_seed: int, index: int) -> np.random.Generator:
    """The generator trial ``index``'s misalignment is drawn from."""
    return np.random.default_rng(_child(campaign_seed, index, 0))
