"""``jaxsafe sweep-joint``: label a (q, qdot) grid of one joint; sweep.npz, sweep.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

__all__ = ["add_parser"]


def add_parser(sub):
  p = sub.add_parser(
      "sweep-joint",
      help="map the IVS region of one joint over a (q, qdot) grid",
      description="Label every (q, qdot) cell of one joint: 0 = VS (violating "
      "now), 1 = IVS (inevitable violation under the maximum deceleration "
      "(32)), 2 = viable. Defaults are Experiment 1 of Rubrecht et al. 2012.")
  p.add_argument("--q-min", type=float, default=-1.0, help="minimum position [rad]")
  p.add_argument("--q-max", type=float, default=1.0, help="maximum position [rad]")
  p.add_argument("--v-max", type=float, default=1.5, help="maximum velocity [rad/s]")
  p.add_argument("--v-min", type=float, default=None, help="minimum velocity [rad/s] (default -v_max)")
  p.add_argument("--a-max", type=float, default=2.0, help="maximum acceleration [rad/s^2]")
  p.add_argument("--a-min", type=float, default=None, help="minimum acceleration [rad/s^2] (default -a_max)")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--grid", type=int, nargs=2, default=(401, 401), metavar=("NQ", "NV"),
                 help="grid points in q and in qdot")
  p.add_argument("--float32", action="store_true", help="compute in float32 (default float64)")
  p.add_argument("--out", required=True, help="output directory")
  p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
  p.add_argument("--restart", action="store_true",
                 help="start over even if DIR/sweep.partial.npz was left by a different sweep")
  p.set_defaults(func=run)


def run(args) -> int:
  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe.limits import JointLimits
  from jaxsafe.plotting import plot_sweep, region_counts_text
  from jaxsafe.sweep import LABEL_NAMES, CheckpointMismatch, Region, ivs_boundaries, sweep_joint

  nq, nv = args.grid
  if nq < 2 or nv < 2:
    raise ValueError(f"--grid needs at least 2 x 2 points, got {nq} x {nv}")
  if not (args.dt > 0 and np.isfinite(args.dt)):
    raise ValueError(f"--dt must be a finite number > 0, got {args.dt}")
  dtype = jnp.float32 if args.float32 else jnp.float64
  limits = JointLimits.create(args.q_min, args.q_max, args.v_max, args.a_max,
                              v_min=args.v_min, a_min=args.a_min,
                              names=["joint"], dtype=dtype)
  os.makedirs(args.out, exist_ok=True)
  checkpoint = os.path.join(args.out, "sweep.partial.npz")
  big = nq * nv >= 250_000
  try:
    result = sweep_joint(limits, args.dt, nq, nv,
                         progress=big and not args.no_progress,
                         checkpoint=checkpoint if big else None, resume=not args.restart)
  except CheckpointMismatch as e:
    raise ValueError(f"{e} (on the command line: --restart)") from e
  np.savez_compressed(
      os.path.join(args.out, "sweep.npz"), q=result.q, v=result.v,
      label=result.label, naive_infeasible=result.naive_infeasible,
      compatible_admissible=result.compatible_admissible,
      stop_margin=result.stop_margin)
  if os.path.exists(checkpoint):
    os.remove(checkpoint)

  bounds = ivs_boundaries(limits, args.dt, np.linspace(result.v[0], result.v[-1], 801))
  fig, ax = plt.subplots(figsize=(8, 6.5), constrained_layout=True)
  plot_sweep(result, bounds, ax=ax, title=(
      f"One joint, dt = {args.dt * 1e3:g} ms, |a| <= {args.a_max:g} rad/s², "
      f"|q̇| <= {args.v_max:g} rad/s\n{region_counts_text(result)}"))
  fig.savefig(os.path.join(args.out, "sweep.png"), dpi=130)
  plt.close(fig)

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
      "machine": {"platform": platform.platform(), "jax_backend": jax.default_backend(),
                  "devices": [str(d) for d in jax.devices()]},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  }
  with open(os.path.join(args.out, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
  print(json.dumps({"out": args.out, **summary["counts"], **summary["timing"]}))
  return 0
