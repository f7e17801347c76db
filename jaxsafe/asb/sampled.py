"""Sampled distance check of a stop: the paper's own check (Sect. 4.5).

The state at every control sample ``k dt``, ``k = 0..num_steps``, of the
maximum-deceleration stop (32). It can miss a collision between two samples
(``jaxsafe.asb.certified`` exists for that) and certifies nothing between them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsafe import deceleration
from jaxsafe.asb.verdict import CandidateContext, PairOutcome, Reason, evaluate_pairs
from jaxsafe.limits import JointLimits
from jaxsafe.scene import Scene

__all__ = ["check_samples"]


def check_samples(scene: Scene, limits: JointLimits, ctx: CandidateContext, num_steps: int,
                  exact_per_group: int = 2) -> PairOutcome:
  """Distances at every control sample k = 0..num_steps of ONE candidate's stop.

  Samples after the end of the stop (``ctx.tau_end``: rest, or a joint-limit
  violation) do not count; ``num_steps`` is static.
  """
  dtype = ctx.q.dtype

  def step(carry, k):
    first_k, first_p, dmin, pmin, mmin, mpair, nonfinite, unsure, u_k, u_p = carry
    qk, _ = deceleration.stop_state(limits, ctx.q, ctx.qdot, ctx.dt, k, ctx.alpha)
    e = evaluate_pairs(scene, qk, ctx.c_eff, exact_per_group)
    active = k.astype(dtype) <= ctx.tau_end
    new_unsure = active & e.unsure & (first_k < 0) & ~unsure
    u_k = jnp.where(new_unsure, k, u_k)
    u_p = jnp.where(new_unsure, e.unsure_pair, u_p)
    unsure = unsure | new_unsure
    hit = active & e.hit & (first_k < 0)
    first_p = jnp.where(hit, e.worst, first_p)
    first_k = jnp.where(hit, k, first_k)
    better = active & (e.dmin < dmin)
    dmin = jnp.where(better, e.dmin, dmin)
    pmin = jnp.where(better, e.pmin, pmin)
    closer = active & (e.margin < mmin)
    mmin = jnp.where(closer, e.margin, mmin)
    mpair = jnp.where(closer, e.worst, mpair)
    nonfinite = nonfinite | (active & ~jnp.all(jnp.isfinite(e.d)))
    return (first_k, first_p, dmin, pmin, mmin, mpair, nonfinite, unsure, u_k, u_p), None

  init = (jnp.int32(-1), jnp.int32(-1), jnp.asarray(jnp.inf, dtype), jnp.int32(-1),
          jnp.asarray(jnp.inf, dtype), jnp.int32(-1), jnp.asarray(False), jnp.asarray(False), jnp.int32(-1), jnp.int32(-1))
  (first_k, first_p, dmin, pmin, mmin, mpair, nonfinite, unsure, u_k, u_p), _ = jax.lax.scan(
      step, init, jnp.arange(num_steps + 1, dtype=jnp.int32))
  hit = first_k >= 0
  status = jnp.where(nonfinite, Reason.NON_FINITE_DISTANCE,
                     jnp.where(hit & (first_k == 0), Reason.INITIAL_COLLISION,
                               jnp.where(hit, Reason.COLLISION,
                                         jnp.where(unsure, Reason.UNDECIDED,
                                                   Reason.SAFE)))).astype(jnp.int32)
  vtime = jnp.where(hit, first_k.astype(dtype) * ctx.dt, jnp.inf)
  # samples only: nothing is certified between samples
  cert_until = jnp.zeros((), dtype)
  evals = jnp.full((), num_steps + 1, jnp.int32)
  u_time = jnp.where(u_k >= 0, u_k.astype(dtype) * ctx.dt, jnp.inf)
  return PairOutcome(status, vtime, first_p, cert_until, dmin, pmin, mmin, mpair, evals, u_p,
                     u_time)
