"""Benchmark: 1-joint IVS sweep, and hj-reachability on the same double integrator.

    python benchmarks/bench_sweep.py --out benchmarks/results/sweep.json

Times ``jaxsafe.sweep_joint`` on an N x N grid (compile reported apart from
run, median of repeats) and, in the same process, hj-reachability (a grid
Hamilton-Jacobi solver) computing the backward reachable tube of the
position-limit failure set for the same double integrator on a 201 x 201
grid. Reports the ratio and how many cells the two classify differently
(hj is continuous-time, jaxsafe's labels are exact for the discrete time
model with period dt, so some disagreement near the boundary is expected).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxsafe.limits import JointLimits  # noqa: E402
from jaxsafe.sweep import Region, sweep_joint  # noqa: E402

VS, IVS, VIABLE = Region.VS, Region.IVS, Region.VIABLE

LIMITS = dict(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)   # Experiment 1


def time_sweep(n, dt, repeats, dtype):
  limits = JointLimits.create(**LIMITS, dtype=dtype)
  first = sweep_joint(limits, dt, n, n)
  runs = [sweep_joint(limits, dt, n, n).seconds for _ in range(repeats)]
  return first, {
      "grid": [n, n], "dtype": str(np.dtype(dtype)),
      "compile_s": first.compile_seconds,
      "run_s_median": statistics.median(runs), "run_s_min": min(runs),
      "cells_per_s": n * n / statistics.median(runs),
      "counts": first.counts(),
  }


def hj_brt(n, horizon, accuracy):
  import hj_reachability as hj

  class DoubleIntegrator(hj.ControlAndDisturbanceAffineDynamics):
    """qddot = u, |u| <= a; the control keeps the joint inside its limits."""

    def __init__(self, a):
      super().__init__(control_mode="max", disturbance_mode="min",
                       control_space=hj.sets.Box(jnp.array([-a]), jnp.array([a])),
                       disturbance_space=hj.sets.Box(jnp.zeros(1), jnp.zeros(1)))

    def open_loop_dynamics(self, state, time):
      return jnp.array([state[1], 0.0])

    def control_jacobian(self, state, time):
      return jnp.array([[0.0], [1.0]])

    def disturbance_jacobian(self, state, time):
      return jnp.zeros((2, 1))

  q_min, q_max, a = LIMITS["q_min"], LIMITS["q_max"], LIMITS["a_max"]
  pad_q = 0.1 * (q_max - q_min)
  pad_v = 0.1 * 2 * LIMITS["v_max"]
  grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
      hj.sets.Box(np.array([q_min - pad_q, -LIMITS["v_max"] - pad_v]),
                  np.array([q_max + pad_q, LIMITS["v_max"] + pad_v])), (n, n))
  failure = jnp.minimum(grid.states[..., 0] - q_min, q_max - grid.states[..., 0])
  settings = hj.SolverSettings.with_accuracy(
      accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube)
  dynamics = DoubleIntegrator(a)
  solve = lambda: hj.step(settings, dynamics, grid, 0.0, failure, -horizon,
                          progress_bar=False).block_until_ready()
  t0 = time.perf_counter()
  values = solve()
  first = time.perf_counter() - t0
  t0 = time.perf_counter()
  values = solve()
  run = time.perf_counter() - t0
  return grid, np.asarray(values), {"first_call_s": first, "run_s": run,
                                    "compile_s_estimate": max(first - run, 0.0)}


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--n", type=int, default=1000, help="jaxsafe grid size N (N x N)")
  parser.add_argument("--hj-n", type=int, default=201, help="hj-reachability grid size")
  parser.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  parser.add_argument("--repeats", type=int, default=5)
  parser.add_argument("--hj-accuracy", default="high", choices=["low", "medium", "high", "very_high"])
  parser.add_argument("--out", default="benchmarks/results/sweep.json")
  args = parser.parse_args()

  report = {"machine": {"platform": platform.platform(), "backend": jax.default_backend(),
                        "devices": [str(d) for d in jax.devices()],
                        "cpu_count": os.cpu_count()}}
  _, report["jaxsafe_float64"] = time_sweep(args.n, args.dt, args.repeats, jnp.float64)
  _, report["jaxsafe_float32"] = time_sweep(args.n, args.dt, args.repeats, jnp.float32)

  horizon = LIMITS["v_max"] / LIMITS["a_max"] + 0.25   # longer than any stop
  grid, values, report["hj_reachability"] = hj_brt(args.hj_n, horizon, args.hj_accuracy)
  q_axis = np.asarray(grid.coordinate_vectors[0])
  v_axis = np.asarray(grid.coordinate_vectors[1])
  limits = JointLimits.create(**LIMITS)
  ours = sweep_joint(limits, args.dt, q_axis, v_axis)
  ours_same_grid = sweep_joint(limits, args.dt, q_axis, v_axis)   # timing on hj's grid
  inside = ours.label != VS
  hj_viable = values >= 0
  differ = inside & (hj_viable != (ours.label == VIABLE))
  report["hj_reachability"].update({
      "grid": [args.hj_n, args.hj_n], "accuracy": args.hj_accuracy, "horizon_s": horizon,
      "instant_safe_cells": int(inside.sum()),
      "cells_classified_differently": int(differ.sum()),
      "hj_viable_jaxsafe_ivs": int((inside & hj_viable & (ours.label == IVS)).sum()),
      "hj_ivs_jaxsafe_viable": int((inside & ~hj_viable & (ours.label == VIABLE)).sum()),
      "jaxsafe_run_s_same_grid": ours_same_grid.seconds,
  })
  report["ratio_hj_run_over_jaxsafe_run_1000x1000"] = (
      report["hj_reachability"]["run_s"] / report["jaxsafe_float64"]["run_s_median"])
  report["ratio_hj_run_over_jaxsafe_run_same_grid"] = (
      report["hj_reachability"]["run_s"] / max(ours_same_grid.seconds, 1e-9))
  os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
  with open(args.out, "w") as f:
    json.dump(report, f, indent=2)
  print(json.dumps(report, indent=2))


if __name__ == "__main__":
  main()
