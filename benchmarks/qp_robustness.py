"""Robustness campaign of the QP layer against daqp / quadprog / scipy (issue 11).

Problem classes (float64): the damped least squares of a redundant arm
(7 joints, rank-6 Jacobian, velocity box, damping 1e-4 .. 1e-12 and 0, with
and without rows) against ``scipy.optimize.lsq_linear(method="bvls")`` on the
augmented system; random QPs (well conditioned, cond 1e8 and 1e12, nearly
singular, degenerate, duplicated rows, lb == ub, equalities, infeasible by
construction) against daqp. Writes a JSON summary.

Usage: python benchmarks/qp_robustness.py --count 512 --out robustness.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

_ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, _ROOT)
sys.path.insert(0, os.path.join(_ROOT, "tests"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

from jaxsafe.qp import QPStatus, solve_least_squares, solve_qp  # noqa: E402
from test_qp_problems import (CLASSES, arm_least_squares, daqp_solve,  # noqa: E402
                              lsq_reference, objective, pad_equalities, random_class)


def run_lsq(count, seed, schedules):
  out = {}
  jitted = {}
  for rows in (False, True):
    for sched in schedules:
      axes = (0, 0, 0, 0, None) + ((0, 0) if rows else ())
      jitted[rows, sched] = jax.jit(jax.vmap(
          lambda A, b, l, u, d, *gh, s=sched: solve_least_squares(A, b, l, u, d, *gh, schedule=s),
          in_axes=axes))
  for damping in (1e-4, 1e-6, 1e-8, 1e-10, 1e-12, 0.0):
    for rows in (False, True):
      pb = arm_least_squares(np.random.default_rng(seed), count, rows=rows)
      args = [jnp.asarray(pb[k]) for k in ("A", "b", "lb", "ub")]
      extra = [jnp.asarray(pb["G"]), jnp.asarray(pb["h"])] if rows else []
      entry = {}
      for sched in schedules:
        sol = jitted[rows, sched](*args, jnp.asarray(damping), *extra)
        st = np.asarray(sol.status)
        x = np.asarray(sol.x)
        ref = [lsq_reference(pb, i, damping) for i in range(count)]
        fx = np.array([objective(pb, i, damping, x[i]) for i in range(count)])
        fr = np.array([r[1] for r in ref])
        ok = st == QPStatus.SOLVED
        rel = np.abs(fx - fr) / np.maximum(1, np.abs(fr))
        entry[sched] = dict(solved=int(ok.sum()), statuses=np.bincount(st, minlength=6).tolist(),
                            worst_objective_rel=float(rel[ok & np.isfinite(fr)].max(initial=0)),
                            reference_ok=int(sum(r[0] for r in ref)))
      out[f"damping={damping:g},rows={rows}"] = entry
      print(f"lsq damping={damping:g} rows={rows}: {entry}", flush=True)
  return out


def run_classes(count, seed, schedules):
  out = {}
  jitted = {s: jax.jit(jax.vmap(lambda *a, s=s: solve_qp(*a, schedule=s))) for s in schedules}
  for name in CLASSES:
    pb = pad_equalities(random_class(name, np.random.default_rng(seed), count))
    args = [jnp.asarray(pb[k]) for k in ("P", "q", "lb", "ub", "G", "h", "A_eq", "b_eq")]
    entry = {}
    statuses = {}
    for sched in schedules:
      f = jitted[sched]
      t = time.perf_counter()
      sol = f(*args)
      st = np.asarray(sol.status)
      statuses[sched] = st
      x = np.asarray(sol.x)
      wrong = 0
      ref_status = []
      for i in range(count):
        ref_x, ref_ok = daqp_solve(pb, i)
        ref_status.append(ref_ok)
        if st[i] == QPStatus.SOLVED and ref_ok:
          fo, fr = objective(pb, i, None, x[i]), objective(pb, i, None, ref_x)
          if fo > fr + 1e-7 * (1 + abs(fr)):
            wrong += 1
      ref_status = np.array(ref_status)
      entry[sched] = dict(
          solved=int((st == QPStatus.SOLVED).sum()), daqp_solved=int(ref_status.sum()),
          statuses=np.bincount(st, minlength=6).tolist(), worse_than_daqp=wrong,
          feasible_by_construction=bool(pb["feasible"]),
          seconds=time.perf_counter() - t)
    names = list(statuses)
    entry["status_disagreements"] = int(sum(
        (statuses[a] != statuses[names[0]]).sum() for a in names[1:]))
    out[name] = entry
    print(f"{name}: {entry}", flush=True)
  return out


def main():
  ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  ap.add_argument("--count", type=int, default=256)
  ap.add_argument("--seed", type=int, default=0)
  ap.add_argument("--schedules", default="native,lockstep,compact")
  ap.add_argument("--skip-lsq", action="store_true")
  ap.add_argument("--out", default="qp_robustness.json")
  a = ap.parse_args()
  schedules = a.schedules.split(",")
  res = {}
  if not a.skip_lsq:
    res["least_squares"] = run_lsq(a.count, a.seed, schedules)
  res["classes"] = run_classes(a.count, a.seed, schedules)
  with open(a.out, "w") as fh:
    json.dump(res, fh, indent=1)


if __name__ == "__main__":
  main()
