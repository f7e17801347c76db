"""``jaxsafe sweep-joint``: label a (q, qdot) grid of one joint; sweep.npz, sweep.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

from jaxsafe.cli.common import (GIB, PLOT_BYTES_PER_CELL, HelpFormatter, InputError,
                                check_memory, check_option, check_range_option,
                                default_max_memory_gib,
                                interrupt_exit_code, output_directory, resumable_sweep)

__all__ = ["add_parser", "run", "CHECKPOINT_CELLS"]

# Grids of at least this many cells run in chunks with a checkpoint (resumable).
CHECKPOINT_CELLS = 250_000


def add_parser(sub):
  p = sub.add_parser(
      "sweep-joint", formatter_class=HelpFormatter,
      help="map the IVS region of one joint over a (q, qdot) grid",
      description="Label every (q, qdot) cell of one joint: 0 = VS (violating "
      "now), 1 = IVS (inevitable violation under the maximum deceleration "
      "(32)), 2 = viable. Defaults are Experiment 1 of Rubrecht et al. 2012. "
      f"Grids of {CHECKPOINT_CELLS} cells or more are checkpointed to "
      "OUT/sweep.partial.npz: after Ctrl-C (exit code 130) or SIGTERM (143) the same "
      "command resumes.")
  p.add_argument("--out", required=True, metavar="DIR",
                 help="output directory (created): sweep.npz, sweep.png, summary.json")
  p.add_argument("--q-min", type=float, default=-1.0, help="minimum position [rad]")
  p.add_argument("--q-max", type=float, default=1.0, help="maximum position [rad]")
  p.add_argument("--v-max", type=float, default=1.5, help="maximum velocity [rad/s]")
  p.add_argument("--v-min", type=float, default=None,
                 help="minimum velocity [rad/s] (default: -v_max)")
  p.add_argument("--a-max", type=float, default=2.0, help="maximum acceleration [rad/s^2]")
  p.add_argument("--a-min", type=float, default=None,
                 help="minimum acceleration [rad/s^2] (default: -a_max)")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--grid", type=int, nargs=2, default=[401, 401], metavar=("NQ", "NV"),
                 help="grid points in q and in qdot")
  p.add_argument("--max-memory", type=float, default=default_max_memory_gib(), metavar="GIB",
                 help="refuse a grid whose estimated host memory exceeds this [GiB] "
                 "(default: 80 %% of the memory available now, %(default)s)")
  p.add_argument("--float32", action="store_true", help="compute in float32 (default: float64)")
  p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
  p.add_argument("--restart", action="store_true",
                 help="start over even if OUT/sweep.partial.npz was left by a different "
                 "sweep or cannot be read")
  p.set_defaults(func=run)


def _check_options(args):
  nq, nv = args.grid
  if nq < 2 or nv < 2:
    raise InputError(f"--grid needs at least 2 x 2 points, got {nq} x {nv}")
  check_range_option("--dt", args.dt, "dt")
  check_option("--max-memory", args.max_memory, low=0.0, low_open=True)
  for option in ("q_min", "q_max", "v_max", "a_max", "v_min", "a_min"):
    value = getattr(args, option)
    if value is not None:
      check_option("--" + option.replace("_", "-"), value)


def run(args) -> int:
  _check_options(args)
  out_dir = output_directory(args.out)
  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp

  from jaxsafe import sweep
  from jaxsafe.limits import JointLimits

  nq, nv = args.grid
  dtype = jnp.float32 if args.float32 else jnp.float64
  limits = JointLimits.create(args.q_min, args.q_max, args.v_max, args.a_max,
                              v_min=args.v_min, a_min=args.a_min,
                              names=["joint"], dtype=dtype)
  # memory estimate before any work: the result arrays and the plot's copies
  needed = sweep.sweep_joint_output_bytes(limits, nq, nv) + PLOT_BYTES_PER_CELL * nq * nv
  check_memory(args.grid, needed, args.max_memory)
  big = nq * nv >= CHECKPOINT_CELLS
  partial = os.path.join(out_dir, "sweep.partial.npz")
  checkpoint = partial if big else None
  result = resumable_sweep("sweep-joint", args, checkpoint, lambda resume: sweep.sweep_joint(
      limits, args.dt, nq, nv, progress=big and not args.no_progress, checkpoint=checkpoint,
      resume=resume))
  if result is None:
    return interrupt_exit_code()
  _write_outputs(args, out_dir, limits, result, dtype, needed)
  if os.path.exists(partial):
    os.remove(partial)
  return 0


def _write_outputs(args, out_dir, limits, result, dtype, needed):
  import jax
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe.plotting import plot_sweep, region_counts_text
  from jaxsafe.sweep import LABEL_NAMES, Region, ivs_boundaries

  np.savez_compressed(
      os.path.join(out_dir, "sweep.npz"), q=result.q, v=result.v,
      label=result.label, naive_infeasible=result.naive_infeasible,
      compatible_admissible=result.compatible_admissible,
      stop_margin=result.stop_margin)
  bounds = ivs_boundaries(limits, args.dt, np.linspace(result.v[0], result.v[-1], 801))
  fig, ax = plt.subplots(figsize=(8, 6.5), constrained_layout=True)
  plot_sweep(result, bounds, ax=ax, title=(
      f"One joint, dt = {args.dt * 1e3:g} ms, |a| <= {args.a_max:g} rad/s², "
      f"|q̇| <= {args.v_max:g} rad/s\n{region_counts_text(result)}"))
  fig.savefig(os.path.join(out_dir, "sweep.png"), dpi=130)
  plt.close(fig)
  nq, nv = args.grid
  summary = {
      "counts": result.counts(),
      "naive_infeasible_cells": int(result.naive_infeasible.sum()),
      "compatible_admissible_cells": int(result.compatible_admissible.sum()),
      "parameters": {
          "q_min": args.q_min, "q_max": args.q_max,
          "v_min": float(limits.v_min[0]), "v_max": args.v_max,
          "a_min": float(limits.a_min[0]), "a_max": args.a_max,
          "dt": args.dt, "grid": [nq, nv], "dtype": str(np.dtype(dtype)),
      },
      "labels": {str(int(r)): LABEL_NAMES[r] for r in Region},
      "timing": {"compile_s": result.compile_seconds, "run_s": result.seconds},
      "memory_estimate_gib": needed / GIB,
      "machine": {"platform": platform.platform(), "jax_backend": jax.default_backend(),
                  "devices": [str(d) for d in jax.devices()]},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  }
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
  print(json.dumps({"out": args.out, **summary["counts"], **summary["timing"]}))
