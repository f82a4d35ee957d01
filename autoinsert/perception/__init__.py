"""Perception: the wrist force/torque sensor and contact estimation (thesis 2.2.2 and 5.2).

- :mod:`.wrist`: bridges -> combination vector (eq. 2-2) -> calibrated wrench
  (eq. 2-3/2-4), zeroing, averaging, Table-2 noise, payload identification and
  gravity compensation.
- :mod:`.wrist_experiment`: the hung-mass and payload experiments on the testbed.
- :mod:`.contact`: the contact estimate from one contact wrench and the geometry
  (eq. 5-12 to 5-15), with candidates, likelihoods and multi-contact verdicts.
- :mod:`.records`: :class:`~.records.ContactEstimate`, what the skills read.
- :mod:`.contact_bench`: the contact benchmark; :mod:`.commands`: CLI entry points.

Nothing is imported here, so ``import autoinsert.perception`` costs nothing.
"""
