"""Closed loops in exact execution (Sect. 2) and the batched safety filter.

Exact execution: ``q(k+1) = q(k) + dt qdot(k+1)`` and ``qdot(k+1)`` is the
command sent. :func:`closed_loop` scans one episode; :func:`closed_loop_batch`
vmaps it over episodes; :func:`filter_batch` is the step vmapped over robots,
for a policy's or planner's commands.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from jaxsafe.controller.step import Controller, StepInfo

__all__ = ["LoopTrace", "closed_loop", "closed_loop_batch", "filter_batch"]


class LoopTrace(NamedTuple):
  """One episode of ``T`` periods (leading batch axes under vmap).

  Attributes:
    q: (T + 1, n) positions, row 0 the start [rad].
    qdot: (T + 1, n) velocities, i.e. the commands sent [rad/s].
    desired: (T, m) desired commands.
    info: :class:`~jaxsafe.controller.StepInfo` with a leading (T,) axis.
  """

  q: jax.Array
  qdot: jax.Array
  desired: jax.Array
  info: StepInfo


def closed_loop(controller: Controller, q0, qdot0, desired_fn: Callable, num_steps: int,
                params=None) -> LoopTrace:
  """Runs ``num_steps`` periods in exact execution (``lax.scan``).

  Args:
    controller: from :func:`~jaxsafe.controller.make_controller`.
    q0, qdot0: (n,) start state (assumed safe: in the viable set).
    desired_fn: ``f(k, q, qdot, params) -> desired`` (a pure JAX function):
      a site velocity (3,) or a joint-velocity command (n,).
    num_steps: static number of periods.
    params: pytree passed to ``desired_fn`` (batched by :func:`closed_loop_batch`).

  Returns:
    :class:`LoopTrace`.
  """
  dt = controller.config.dt
  state0 = controller.init(q0, qdot0)
  # the controller's dtype (its limits'), whatever the start state's
  q0, qdot0 = state0.stop_q, state0.stop_qdot

  def body(carry, k):
    state, q, qdot = carry
    desired = desired_fn(k, q, qdot, params)
    command, state = controller.step(state, q, qdot, desired)
    q_next = q + dt * command  # Sect. 2, exact execution
    return (state, q_next, command), (q_next, command, desired, state.info)

  init = (state0, q0, qdot0)
  _, (qs, qdots, desired, info) = jax.lax.scan(body, init, jnp.arange(num_steps))
  return LoopTrace(jnp.concatenate([q0[None], qs]), jnp.concatenate([qdot0[None], qdots]),
                   desired, info)


def closed_loop_batch(controller: Controller, q0, qdot0, desired_fn: Callable,
                      num_steps: int, params=None) -> LoopTrace:
  """:func:`closed_loop` vmapped over episodes: q0, qdot0 (B, n), params with axis B."""
  run = lambda a, b, p: closed_loop(controller, a, b, desired_fn, num_steps, p)
  return jax.vmap(run)(q0, qdot0, params)


def filter_batch(controller: Controller):
  """The safety filter for B robots at once: ``step`` vmapped over state and inputs.

  ``filter_batch(c)(states, q (B, n), qdot (B, n), desired (B, m)) -> (commands, states)``;
  states from ``jax.vmap(c.init)(q0, qdot0)``.
  """
  return jax.vmap(controller.step)
