"""Compile time of the QP layer against the problem size (issue 11).

Times ``jax.jit(jax.vmap(solve_qp)).lower(...).compile()`` (value, and value
and gradient) for sizes (n, m), float64, batch 64, and the first call (which
adds the numba kernel's compile where it is not cached on disk).

Usage: python benchmarks/qp_compile_time.py --sizes 7x0,16x30,30x40
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxsafe.qp import solve_qp  # noqa: E402


def main():
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--sizes", default="7x0,16x30,30x40")
  ap.add_argument("--batch", type=int, default=64)
  ap.add_argument("--schedule", default="auto")
  ap.add_argument("--out", default=None)
  a = ap.parse_args()
  rows = []
  for size in a.sizes.split(","):
    n, m = (int(v) for v in size.split("x"))
    rng = np.random.default_rng(0)
    B = rng.normal(size=(a.batch, n + 1, n))
    args = [jnp.asarray(np.einsum("bki,bkj->bij", B, B) + 0.1 * np.eye(n)),
            jnp.asarray(rng.normal(size=(a.batch, n))), -jnp.ones((a.batch, n)),
            jnp.ones((a.batch, n)), jnp.asarray(rng.normal(size=(a.batch, m, n))),
            jnp.asarray(rng.uniform(0.1, 1, size=(a.batch, m)))]
    value = jax.jit(jax.vmap(lambda *x: solve_qp(*x, schedule=a.schedule)))
    grad = jax.jit(jax.grad(lambda *x: jnp.sum(jax.vmap(
        lambda *y: solve_qp(*y, schedule=a.schedule))(*x).x), argnums=(0, 1)))
    entry = dict(n=n, m=m)
    for name, f in (("value", value), ("value_and_grad", grad)):
      t = time.perf_counter()
      compiled = f.lower(*args).compile()
      entry[f"{name}_compile_s"] = time.perf_counter() - t
      t = time.perf_counter()
      jax.block_until_ready(compiled(*args))
      entry[f"{name}_first_call_s"] = time.perf_counter() - t
    rows.append(entry)
    print(json.dumps(entry), flush=True)
  if a.out:
    with open(a.out, "w") as fh:
      json.dump(rows, fh, indent=1)


if __name__ == "__main__":
  main()
