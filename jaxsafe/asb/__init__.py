"""Batched Alternative-Safe-Behaviour check: does a maximum-deceleration stop stay safe?

For each candidate e-state ``(q, qdot)`` the robot is stopped by the maximum
joint deceleration (32): ASB1 (Sect. 4.5.1, Algorithm 1 step 3) with the full
accelerations, ASB2 (Sect. 4.5.2, Algorithm 2 step 3) with accelerations scaled
by ``alpha``. The stop is safe when, at every time until rest (and so forever,
the scene being static), the joints stay inside the controller position limits
(q_min + e_j, q_max - e_j) (10)-(11), every (robot geom, environment geom)
pair stays at least ``clearance`` = e_c apart (17), Sect. 5.1.2, and every
self pair (two robot geoms, MuJoCo's pair rules) at least
``scene.self_clearance``. The reason is the first violation in time; a
joint-limit time is the exact crossing (q is linear between samples).

Time model (Sect. 2): the command ``qdot(k+1)`` is held over ``[k dt, (k+1) dt]``,
so ``q(t)`` is piecewise linear; under (32) every joint moves monotonically
(its velocity never changes sign), which the certified mode relies on.

Two modes of :func:`asb_check`:

* ``mode="certified"`` (default, :mod:`jaxsafe.asb.certified`) -- continuous
  time, Definition 2 (validity between samples), by conservative advancement
  with a motion bound per geom. The work is bounded statically by ``budget``
  distance evaluations; anything not certified within it is "not safe:
  undecided". Never says "safe" for a stop that violates between samples.
* ``mode="sampled"`` (:mod:`jaxsafe.asb.sampled`) -- the paper's own check: the
  state at every control sample ``k dt``, ``k = 0..num_steps``. It can miss a
  collision between two samples.

One "distance evaluation" is forward kinematics plus the distances of all
``P`` pairs at one time; ``AsbResult.evaluations`` counts them per candidate.
Every undecidable case is "not safe" with a reason (:class:`Reason`):
non-finite inputs or distances, a state already violating, a stop longer than
the sampled horizon, or an uncertified interval.

Modules: ``verdict`` (reasons, result, start and joint-limit checks, merging),
``certified`` and ``sampled`` (the distance drivers), ``check`` (the public
checks), ``report`` (reading results), ``candidates`` (random e-states).
"""

from jaxsafe.asb.candidates import random_candidates
from jaxsafe.asb.certified import default_slots
from jaxsafe.asb.check import (BothStopsResult, asb1_and_asb2_check, asb_check,
                               asb_check_one, stop_horizon_steps)
from jaxsafe.asb.report import describe_result, reason_counts, summarize_results
from jaxsafe.asb.verdict import REASON_NAMES, AsbResult, CertifierStart, Reason, certifier_start

__all__ = [
    "Reason",
    "REASON_NAMES",
    "AsbResult",
    "BothStopsResult",
    "asb_check",
    "asb_check_one",
    "CertifierStart",
    "certifier_start",
    "asb1_and_asb2_check",
    "stop_horizon_steps",
    "default_slots",
    "describe_result",
    "reason_counts",
    "summarize_results",
    "random_candidates",
]
