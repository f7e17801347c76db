"""Fixed-trip-count loops: rolled on the CPU, partly unrolled on accelerators.

On a GPU an XLA ``while`` loop is driven from the host: every trip launches
each kernel of its body and reads the predicate back, so a 16-step bisection
inside a distance evaluation inside the certifier's walk costs tens of
launches and a device-to-host round trip per trip. Unrolled by a factor k,
k trips run per loop iteration, fused into the kernels of one body. On the
CPU the rolled loop compiles several times faster and runs as fast, so it
stays rolled there. Fully unrolled bodies are not used: XLA's fusion then
duplicates the chained producers of each trip and compiles for minutes.

The one policy is :func:`loop_unroll`; every fixed-trip loop of the kernels
(bisections, GJK, the ascent, golden sections, pivots, refinements) goes
through :func:`fixed_loop`. The results are the same computation either way
(up to the rounding of differently fused programs); the tests compare both.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any, Callable

import jax

__all__ = ["fixed_loop", "loop_unroll", "forced_unroll", "ACCELERATOR_UNROLL"]

# Trips per loop iteration on accelerators (benchmarks/RESULTS.md: GPU side by side).
ACCELERATOR_UNROLL = 4
_ENV = "JAXSAFE_LOOP_UNROLL"
_forced: list[int | None] = [None]


def loop_unroll() -> int:
  """Trips per loop iteration of :func:`fixed_loop`, decided at trace time.

  ``JAXSAFE_LOOP_UNROLL=k`` (an integer >= 1; 1 keeps loops rolled) forces it;
  otherwise (or ``auto``) 1 where JAX's default backend is the CPU, else
  :data:`ACCELERATOR_UNROLL`. :func:`forced_unroll` overrides both inside a
  ``with`` block (tests).
  """
  if _forced[0] is not None:
    return _forced[0]
  env = os.environ.get(_ENV, "auto").strip().lower()
  if env in ("", "auto"):
    return 1 if jax.default_backend() == "cpu" else ACCELERATOR_UNROLL
  try:
    value = int(env)
  except ValueError:
    value = 0
  if value < 1:
    raise ValueError(f"{_ENV} must be an integer >= 1 or 'auto', got {env!r}")
  return value


@contextlib.contextmanager
def forced_unroll(value: int):
  """Traces inside the block use ``value`` trips per loop iteration."""
  if int(value) < 1:
    raise ValueError(f"forced_unroll: value must be >= 1, got {value!r}")
  old = _forced[0]
  _forced[0] = int(value)
  try:
    yield
  finally:
    _forced[0] = old


def fixed_loop(trips: int, body: Callable[[Any, Any], Any], init: Any) -> Any:
  """``lax.fori_loop(0, trips, body, init)`` for a static ``trips``, unrolled per policy."""
  trips = int(trips)
  if trips <= 0:
    return init
  return jax.lax.fori_loop(0, trips, body, init, unroll=min(loop_unroll(), trips))
