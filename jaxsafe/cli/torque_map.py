"""``jaxsafe torque-map``: the largest torque-feasible a_max over a slice or random viable
states, against the declared one; amax.npz, amax.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

from jaxsafe.cli.common import (HelpFormatter, InputError, check_option, interrupt_exit_code,
                                output_directory, resumable_sweep)

__all__ = ["add_parser", "run"]

_SLICE_HELP = ("phase:J (q_J against qdot_J) or pair:I,J (q_I against q_J at --qdot); joints "
               "by name or index")


def add_parser(sub):
  p = sub.add_parser(
      "torque-map", formatter_class=HelpFormatter,
      help="map the largest a_max whose stops the motors can make (torque limits)",
      description="For each state of a 2-D slice (--slice) or of random states of the viable "
      "set (--random N: uniform in the controller limits, kept where the certified ASB "
      "certifies the declared stop), find the largest common scale s of the declared a_max "
      "whose maximum-deceleration stop (32) is certified inside the actuators' torque range "
      "(jaxsafe.sweep.torque), check the declared a_max, and give the scale verified for "
      "every state of the region. Torque limits from the model's actuators, joint "
      "actuatorfrcrange or <numeric name=\"jaxsafe/tau_max\">, or --tau-max. Finished chunks "
      "are checkpointed to OUT/amax.partial.npz: the same command resumes.")
  p.add_argument("--out", required=True, metavar="DIR",
                 help="output directory (created): amax.npz, amax.png, summary.json")
  p.add_argument("--scene", default="plane",
                 help="bundled scene name (cutterhead, plane, empty) or MJCF path")
  p.add_argument("--joints", nargs="*", default=None,
                 help="robot joint names (default: every hinge and slide joint)")
  p.add_argument("--tau-max", type=float, nargs="+", default=None, metavar="T",
                 help="torque limit [N m or N], one value or one per joint, intersected with "
                 "the model's (the bundled scenes have none: give it)")
  region = p.add_mutually_exclusive_group(required=True)
  region.add_argument("--slice", default=None, help=_SLICE_HELP)
  region.add_argument("--random", type=int, default=None, metavar="N",
                      help="N random states drawn in the controller limits, kept where the "
                      "certified ASB certifies the declared stop (the viable set)")
  p.add_argument("--q", type=float, nargs="*", default=None,
                 help="--slice: the base position, one value per joint [rad] (default 0)")
  p.add_argument("--qdot", type=float, nargs="*", default=None,
                 help="--slice: the base velocity, one value per joint [rad/s] (default 0)")
  p.add_argument("--grid", type=int, nargs=2, default=(24, 24), metavar=("N0", "N1"),
                 help="--slice: cells along the slice's two axes")
  p.add_argument("--seed", type=int, default=0, help="--random: the random seed")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--low", type=float, default=0.1,
                 help="smallest scale of the declared a_max tried (> 0)")
  p.add_argument("--high", type=float, default=2.0, help="largest scale tried (> --low)")
  p.add_argument("--iterations", type=int, default=8, help="bisection steps per state")
  p.add_argument("--steps-per-box", type=int, default=5,
                 help="control periods per torque-enclosure box (more: faster, looser, still "
                 "conservative)")
  p.add_argument("--rows-per-chunk", type=int, default=None,
                 help="grid rows (or states) per chunk (default about 256 states per chunk)")
  p.add_argument("--float32", action="store_true", help="compute in float32 (default float64)")
  p.add_argument("--restart", action="store_true",
                 help="start over even if DIR/amax.partial.npz was left by a different map")
  p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
  p.set_defaults(func=run)


def _check_options(args):
  check_option("--dt", args.dt, low=0.0, low_open=True)
  check_option("--low", args.low, low=0.0, low_open=True)
  check_option("--high", args.high, low=args.low, low_open=True)
  for v in args.tau_max or ():
    check_option("--tau-max", v, low=0.0, low_open=True)
  for option in ("q", "qdot"):
    for value in getattr(args, option) or ():
      check_option(f"--{option}", value)
  if min(args.grid) < 2:
    raise InputError(f"--grid needs at least 2 x 2 points, got {args.grid[0]} x {args.grid[1]}")
  if args.random is not None and args.random < 1:
    raise InputError(f"--random must be an integer >= 1, got {args.random}")
  for option, value, low in (("--iterations", args.iterations, 0),
                             ("--steps-per-box", args.steps_per_box, 1),
                             ("--seed", args.seed, 0)):
    if not low <= value <= 2**31 - 1 or (option == "--iterations" and value > 64):
      raise InputError(f"{option} must be an integer >= {low}"
                       f"{' and <= 64' if option == '--iterations' else ''}, got {value}")
  if args.rows_per_chunk is not None and args.rows_per_chunk < 1:
    raise InputError(f"--rows-per-chunk must be an integer >= 1, got {args.rows_per_chunk}")
  from jaxsafe.cli.asb_check import BUNDLED
  if args.scene not in BUNDLED and not os.path.isfile(args.scene):
    raise InputError(f"--scene {args.scene!r} is neither a bundled scene "
                     f"({', '.join(BUNDLED)}) nor an MJCF file")


def _viable_random_states(scene, limits, args):
  """--random: uniform states in the controller limits, those the certified ASB certifies."""
  import functools

  import jax
  import numpy as np

  from jaxsafe import asb
  q, qdot = asb.random_candidates(scene, limits, args.random, args.seed)
  check = jax.jit(functools.partial(asb.asb_check, scene, dt=args.dt))
  safe = np.asarray(check(limits, q, qdot).safe)
  if not safe.any():
    raise InputError(f"--random {args.random}: none of the states is certified viable by the ASB "
                     "(more states, or another scene)")
  return q[safe], qdot[safe]


def run(args) -> int:
  _check_options(args)
  out_dir = output_directory(args.out)
  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe.asb import torque as asb_torque
  from jaxsafe.cli.sweep import build_slice
  from jaxsafe.plotting.torque import plot_amax_map
  from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene
  from jaxsafe.sweep.arm import slice_axes
  from jaxsafe.sweep.torque import amax_map_slice, amax_map_states

  scene = (load_bundled_scene(args.scene, joints=args.joints) if args.scene in BUNDLED_SCENES
           else Scene.from_mjcf(args.scene, joints=args.joints))
  limits = scene.limits
  if args.float32:
    limits = limits.astype(jnp.float32)
  if args.tau_max is not None and len(args.tau_max) not in (1, scene.n):
    raise InputError(f"--tau-max takes one value or {scene.n} (one per joint) for joints "
                     f"{scene.joint_names}, got {len(args.tau_max)}")
  try:
    torque_limits = asb_torque.scene_torque_limits(scene, tau_max=args.tau_max,
                                                   dtype=limits.dtype)
    asb_torque.torque_model(scene)
  except ValueError as e:
    hint = "; give --tau-max" if "no torque limit" in str(e) else ""
    raise InputError(f"torque limits: {e}{hint}") from e
  checkpoint = os.path.join(out_dir, "amax.partial.npz")
  opts = dict(limits=limits, torque_limits=torque_limits, dt=args.dt, low=args.low,
              high=args.high, iterations=args.iterations, steps_per_box=args.steps_per_box,
              progress=not args.no_progress, checkpoint=checkpoint)
  if args.slice is not None:
    slice_ = build_slice(scene, args.slice, args.q, args.qdot, None)
    if args.slice.startswith("speed"):
      raise InputError("--slice: torque-map takes phase:J or pair:I,J")
    axes = slice_axes(slice_, limits, args.grid)
    rows = args.rows_per_chunk or max(1, 256 // args.grid[1])
    res = resumable_sweep("torque-map", args, checkpoint, lambda resume: amax_map_slice(
        scene, slice_, axes, rows_per_chunk=rows, resume=resume, **opts))
  else:
    q, qdot = _viable_random_states(scene, limits, args)
    res = resumable_sweep("torque-map", args, checkpoint, lambda resume: amax_map_states(
        scene, q, qdot, chunk=args.rows_per_chunk or 256, resume=resume, **opts))
  if res is None:
    return interrupt_exit_code()

  c = res.cells
  arrays = {f"cell_{f}": np.asarray(v) for f, v in c._asdict().items()}
  if res.slice is not None:
    arrays.update(axis0=res.axes[0], axis1=res.axes[1], slice_base=res.slice.base,
                  slice_directions=res.slice.directions)
  else:
    arrays.update(q=res.q, qdot=res.qdot)
  np.savez_compressed(os.path.join(out_dir, "amax.npz"), declared_a_max=res.declared_a_max,
                      declared_a_min=res.declared_a_min,
                      tau_min=np.asarray(torque_limits.tau_min),
                      tau_max=np.asarray(torque_limits.tau_max), **arrays)
  for path in (checkpoint, os.path.join(out_dir, "amax.partial.declared.npz")):
    if os.path.exists(path):
      os.remove(path)
  fig = plot_amax_map(scene, res, title=(
      f"scene {args.scene}: the largest a_max the motors can make, dt = {args.dt * 1e3:g} ms"))
  fig.savefig(os.path.join(out_dir, "amax.png"), dpi=130)
  plt.close(fig)
  summary = res.summary()
  summary.update({
      "parameters": {
          "scene": args.scene, "scene_file": scene.source, "slice": args.slice,
          "random": args.random, "seed": args.seed, "grid": list(args.grid) if args.slice else None,
          "dt": args.dt, "iterations": args.iterations, "steps_per_box": args.steps_per_box,
          "dtype": str(np.dtype(limits.dtype)),
          "tau_min": dict(zip(scene.joint_names, map(float, np.asarray(torque_limits.tau_min)))),
          "tau_max": dict(zip(scene.joint_names, map(float, np.asarray(torque_limits.tau_max)))),
      },
      "timing": {"compile_s": res.compile_seconds, "run_s": res.seconds,
                 "verify_s": res.verify_seconds, "cells_computed": res.cells_computed},
      "machine": {"platform": platform.platform(), "jax_backend": jax.default_backend()},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  })
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
  print(json.dumps({"out": args.out, "states": res.states,
                    "declared_infeasible": res.declared_infeasible,
                    "region_scale": summary["region_scale"], **summary["timing"]}))
  return 0
