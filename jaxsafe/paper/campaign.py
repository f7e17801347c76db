"""A safety campaign for the controller: batched closed loops and their verdicts.

Random and adversarial joint-velocity commands (a policy to guard: uniform
noise of 3x the velocity limit, or a constant 3x push along a random sign
pattern), a NaN command at one random step of each episode, from random
viable starts (at rest inside the controller limits, clear of every obstacle
by more than e_c plus a margin), in exact execution (Sect. 2). For each
executed step the campaign counts: positions outside the controller limits
(q_min + e_j, q_max - e_j), executed segments (and the stop after them) that
the certified continuous-time ASB check does not clear of e_c, and steps
whose verdict was not OK but whose command was not exactly the stop (32).
Used by ``benchmarks/controller_campaign.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxsafe.controller.loop import LoopTrace
from jaxsafe.controller.segment import segment_and_stop_check
from jaxsafe.controller.step import StepReason
from jaxsafe.deceleration import max_deceleration_command

__all__ = ["viable_starts", "campaign_params", "campaign_command", "make_segment_certifier",
           "campaign_counts"]


def viable_starts(scene, limits, clearance, batch, seed=0, margin=0.02):
  """(batch, n) random states at rest, inside the controller limits, farther than e_c + margin.

  At rest the stop is the state itself, so a start clear of the obstacles and
  inside the limits is in the viable set. Self pairs need their own clearance
  plus the margin.
  """
  rng = np.random.default_rng(seed)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  distances = jax.jit(jax.vmap(scene.pair_distance_values))
  need = np.where(scene.pair_is_self, scene.self_clearance, clearance) + margin
  found = []
  while sum(len(f) for f in found) < batch:
    q = rng.uniform(lo + 0.05, hi - 0.05, size=(8 * batch, scene.n))
    d = np.asarray(distances(q))
    found.append(q[np.all(d > need, axis=1)])
  return np.concatenate(found)[:batch]


def campaign_params(n, batch, num_steps, seed=0):
  """Per-episode parameters of :func:`campaign_command` (even episodes adversarial)."""
  rng = np.random.default_rng(seed + 1)
  return {
      "key": jax.vmap(jax.random.PRNGKey)(jnp.arange(batch) + seed * batch),
      "adversarial": jnp.arange(batch) % 2 == 0,
      "direction": jnp.asarray(rng.choice([-1.0, 1.0], size=(batch, n))),
      "nan_step": jnp.asarray(rng.integers(1, num_steps, size=batch)),
  }


def campaign_command(k, q, qdot, p, v_max=1.5):
  """Desired joint velocity (n,) at step k: random or adversarial, NaN at ``p["nan_step"]``."""
  key = jax.random.fold_in(p["key"], k)
  noise = 3.0 * v_max * jax.random.uniform(key, q.shape, q.dtype, -1.0, 1.0)
  cmd = jnp.where(p["adversarial"], 3.0 * v_max * p["direction"], noise)
  return jnp.where(k == p["nan_step"], jnp.nan, cmd)


def make_segment_certifier(scene, limits, dt, clearance, block=4096):
  """Certified check of executed steps: ``(q (N, n), v (N, n)) -> safe (N,)`` (numpy).

  jit(vmap) of :func:`~jaxsafe.controller.segment_and_stop_check` over blocks
  of ``block`` steps (one compile; the last block padded with its first row).
  """
  one = lambda q, v: segment_and_stop_check(scene, limits, q, v, dt, 1.0, clearance)[0]
  check = jax.jit(jax.vmap(one))

  def certify(q, v):
    q, v = np.asarray(q), np.asarray(v)
    out = []
    for s in range(0, len(q), block):
      qb, vb = q[s:s + block], v[s:s + block]
      pad = block - len(qb)
      qb = np.concatenate([qb, np.repeat(qb[:1], pad, 0)])
      vb = np.concatenate([vb, np.repeat(vb[:1], pad, 0)])
      out.append(np.asarray(check(jnp.asarray(qb), jnp.asarray(vb)))[:block - pad])
    return np.concatenate(out)

  return certify


def campaign_counts(limits, trace: LoopTrace, params, dt, certify=None) -> dict:
  """Counts of one batch of episodes (numpy; ``certify`` from :func:`make_segment_certifier`).

  Returns:
    dict: steps, joint_limit_violations (executed positions outside the
    controller limits), max_joint_limit_overshoot_rad, uncertified_segments
    (None without ``certify``), not_ok_steps, not_ok_not_stop (must be 0),
    unsolved_qp (QP not solved or empty box), non_finite, nan_steps_caught,
    stops_sent, asb_takeovers.
  """
  q = np.asarray(trace.q)
  qdot = np.asarray(trace.qdot)
  reason = np.asarray(trace.info.reason)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  over = np.maximum(np.maximum(q - hi, lo - q), 0.0)
  stop = np.asarray(jax.jit(jax.vmap(jax.vmap(
      lambda v: max_deceleration_command(limits, v, dt))))(jnp.asarray(qdot[:, :-1])))
  not_ok = reason != StepReason.OK
  sent = qdot[:, 1:]
  not_stop = np.any(sent != stop, axis=-1) | ~np.all(np.isfinite(sent), axis=-1)
  nan_step = np.asarray(params["nan_step"])
  caught = reason[np.arange(len(nan_step)), nan_step] == StepReason.NON_FINITE
  uncertified = None
  if certify is not None:
    n = q.shape[-1]
    safe = certify(q[:, :-1].reshape(-1, n), sent.reshape(-1, n))
    uncertified = int(np.sum(~safe))
  unsolved = (reason == StepReason.QP_NOT_SOLVED) | (reason == StepReason.INCOMPATIBLE_BOX)
  return {
      "steps": int(reason.size),
      "joint_limit_violations": int(np.sum(np.any(over > 0, axis=-1))),
      "max_joint_limit_overshoot_rad": float(over.max()),
      "uncertified_segments": uncertified,
      "not_ok_steps": int(np.sum(not_ok)),
      "not_ok_not_stop": int(np.sum(not_ok & not_stop)),
      "unsolved_qp": int(np.sum(unsolved)),
      "non_finite": int(np.sum(reason == StepReason.NON_FINITE)),
      "nan_steps_caught": int(np.sum(caught)),
      "stops_sent": int(np.sum(np.asarray(trace.info.sent_stop))),
      "asb_takeovers": int(np.sum(np.asarray(trace.info.asb_took_over))),
  }
