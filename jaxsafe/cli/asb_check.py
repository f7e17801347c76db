"""``jaxsafe asb-check``: ASB checks of robot e-states in a scene; asb.npz, asb.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

__all__ = ["add_parser"]


def add_parser(sub):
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
  p.set_defaults(func=run, out=None)


def run(args) -> int:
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
