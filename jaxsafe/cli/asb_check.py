"""``jaxsafe asb-check``: ASB checks of robot e-states in a scene; asb.npz, asb.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

__all__ = ["add_parser"]


def add_parser(sub):
  p = sub.add_parser(
      "asb-check",
      help="check maximum-deceleration stops of robot states in a scene",
      description="For each candidate e-state (q, qdot) of the robot, decide whether its "
      "maximum-deceleration stop (ASB1; ASB2 with --alpha < 1) stays inside the joint "
      "limits and clear of the environment until rest. Random candidates unless --states.")
  p.add_argument("--scene", default="cutterhead",
                 help="bundled scene name (cutterhead, plane, empty) or MJCF path")
  p.add_argument("--joints", nargs="*", default=None, help="robot joint names")
  p.add_argument("--batch", type=int, default=1000, help="random candidates")
  p.add_argument("--states", default=None,
                 help=".npz with arrays q (B, n) and qdot (B, n) instead of random ones")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--alpha", type=float, default=1.0, help="ASB2 acceleration scale")
  p.add_argument("--clearance", type=float, default=None, help="e_c [m]")
  p.add_argument("--mode", choices=("certified", "sampled"), default="certified")
  p.add_argument("--budget", type=int, default=48)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", default=None,
                 help="output directory: asb.npz (per candidate), asb.png, summary.json")
  p.add_argument("--float32", action="store_true",
                 help="compute in float32 (default float64)")
  p.set_defaults(func=run)


def _load_scene(args):
  from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene
  if args.scene in BUNDLED_SCENES:
    return load_bundled_scene(args.scene, joints=args.joints)
  return Scene.from_mjcf(args.scene, joints=args.joints)


def run(args) -> int:
  import functools

  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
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

  scene = _load_scene(args)
  limits = scene.limits
  if args.states:
    data = np.load(args.states)
    q, qdot = data["q"], data["qdot"]
  else:
    q, qdot = asb.random_candidates(scene, limits, args.batch, args.seed)
  q = jnp.asarray(q, limits.dtype)
  qdot = jnp.asarray(qdot, limits.dtype)
  clearance = scene.clearance if args.clearance is None else args.clearance
  num_steps = (asb.stop_horizon_steps(limits, args.dt, args.alpha)
               if args.mode == "sampled" else None)
  # jitted here, at the edge; limits, dt, alpha and clearance stay traced
  check = jax.jit(functools.partial(asb.asb_check, scene, mode=args.mode,
                                    budget=args.budget, num_steps=num_steps))
  t0 = time.perf_counter()
  res = jax.block_until_ready(check(limits, q, qdot, args.dt, args.alpha, clearance))
  elapsed = time.perf_counter() - t0

  summary = asb.summarize_results(res)
  summary.update(scene=args.scene, mode=args.mode, dt=args.dt, alpha=args.alpha,
                 clearance=clearance, seconds_including_compile=elapsed)
  print(json.dumps(summary, indent=2))
  np.savez(os.path.join(out_dir, "asb.npz"), q=np.asarray(q), qdot=np.asarray(qdot),
           **{f: np.asarray(v) for f, v in res._asdict().items()})
  fig = plot_asb_summary(res, clearance,
                         title=f"scene {args.scene}: {summary['safe']} of {summary['candidates']} "
                         f"stops safe, dt = {args.dt * 1e3:g} ms, alpha = {args.alpha:g}")
  fig.savefig(os.path.join(out_dir, "asb.png"), dpi=130)
  plt.close(fig)
  summary["machine"] = {"platform": platform.platform(), "jax_backend": jax.default_backend()}
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2, default=float)
  return 0
