"""Command line: ``jaxsafe <command> ...``.

Commands:
  sweep-joint   label a (q, qdot) grid of one joint as VS / IVS / viable and
                write sweep.npz, sweep.png and summary.json.
  asb-check     check maximum-deceleration stops (ASB, Sect. 4.5) of a batch of
                robot e-states in an MJCF scene; write asb.npz, asb.png and
                summary.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

__all__ = ["main"]


def _sweep_joint_parser(sub):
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
  p.set_defaults(func=_run_sweep_joint)


def _run_sweep_joint(args) -> int:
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
  from jaxsafe.sweep import ivs_boundaries, sweep_joint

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
  result = sweep_joint(limits, args.dt, nq, nv,
                       progress=big and not args.no_progress,
                       checkpoint=checkpoint if big else None)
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
      "labels": {"0": "VS", "1": "IVS", "2": "viable"},
      "timing": {"compile_s": result.compile_seconds, "run_s": result.seconds},
      "machine": {"platform": platform.platform(), "jax_backend": jax.default_backend(),
                  "devices": [str(d) for d in jax.devices()]},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  }
  with open(os.path.join(args.out, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
  print(json.dumps({"out": args.out, **summary["counts"], **summary["timing"]}))
  return 0


def _asb_check_parser(sub):
  from jaxsafe import asb
  p = sub.add_parser(
      "asb-check",
      help="check maximum-deceleration stops of robot states in a scene",
      description="For each candidate e-state (q, qdot) of the robot, decide whether its "
      "maximum-deceleration stop (ASB1; ASB2 with --alpha < 1) stays inside the joint "
      "limits and clear of the environment until rest. Random candidates unless --states.")
  asb.add_asb_arguments(p)
  for action in p._actions:
    if "--out" in action.option_strings:
      action.help = "output directory: asb.npz (per candidate), asb.png, summary.json"
  p.add_argument("--float32", action="store_true", help="compute in float32 (default float64)")
  p.set_defaults(func=_run_asb_check, out=None)


def _run_asb_check(args) -> int:
  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe import asb
  from jaxsafe.plotting import plot_asb_summary

  if args.out is None:
    raise ValueError("--out DIR is required")
  if not (args.dt > 0 and np.isfinite(args.dt)):
    raise ValueError(f"--dt must be a finite number > 0, got {args.dt}")
  if args.batch < 1:
    raise ValueError(f"--batch must be >= 1, got {args.batch}")
  out_dir = args.out
  os.makedirs(out_dir, exist_ok=True)
  args.out = os.path.join(out_dir, "asb.npz")
  summary = asb.run_asb_check_cli(args)
  data = np.load(args.out)
  clearance = summary["clearance"]
  fig = plot_asb_summary(data["min_distance"], data["reason"], asb.REASON_NAMES, clearance,
                         stop_time=data["stop_time"],
                         title=f"scene {args.scene}: {summary['safe']} of {summary['candidates']} "
                         f"stops safe, dt = {args.dt * 1e3:g} ms, alpha = {args.alpha:g}")
  fig.savefig(os.path.join(out_dir, "asb.png"), dpi=130)
  plt.close(fig)
  summary["machine"] = {"platform": platform.platform(), "jax_backend": jax.default_backend()}
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2, default=float)
  return 0


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(
      prog="jaxsafe", description="Motion safety for multibody robots (Rubrecht et al. 2012).")
  sub = parser.add_subparsers(dest="command", required=True)
  _sweep_joint_parser(sub)
  _asb_check_parser(sub)
  return parser


def main(argv=None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  try:
    return args.func(args)
  except ValueError as e:
    print(f"jaxsafe {args.command}: error: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
