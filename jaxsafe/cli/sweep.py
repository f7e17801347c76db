"""``jaxsafe sweep``: an IVS map of the whole arm over a 2-D e-state slice; sweep.npz, sweep.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import time

from jaxsafe.cli.common import (PLOT_BYTES_PER_CELL, HelpFormatter, InputError,
                                add_degenerate_pairs_option, check_degenerate_pairs, check_memory,
                                degenerate_pairs_refusal,
                                check_option, check_stop_options, default_max_memory_gib,
                                interrupt_exit_code, output_directory, resumable_sweep)

__all__ = ["add_parser", "run"]

# Host bytes per cell of the region borders (each set's indicator as floats,
# contourpy's copy), counted in the memory estimate besides the plot's.
CONTOUR_BYTES_PER_CELL = 24

_SLICE_HELP = ("phase:J (q_J against qdot_J), pair:I,J (q_I against q_J at --qdot), or "
               "speed:J (q_J against a speed along --direction); joints by name or index")


def add_parser(sub):
  p = sub.add_parser(
      "sweep", formatter_class=HelpFormatter,
      help="map the IVS regions of the arm in a scene over a 2-D e-state slice",
      description="Label every cell of a 2-D slice of the arm's e-state space by its "
      "certified maximum-deceleration stop (ASB1; ASB2 too with --alpha): violating now "
      "(which constraint), stop leaves the limits, stop collides, undecided, certified. "
      "With obstacles, 'not certified by the maximum-deceleration stop' is an inner "
      "approximation of the IVS set, not the set itself. Finished chunks are checkpointed to "
      "OUT/sweep.partial.npz: after Ctrl-C (exit code 130) or SIGTERM (143) the same command "
      "resumes.")
  p.add_argument("--scene", default="cutterhead",
                 help="bundled scene name (cutterhead, plane, empty) or MJCF path")
  p.add_argument("--slice", required=True, help=_SLICE_HELP)
  p.add_argument("--q", type=float, nargs="*", default=None,
                 help="the slice's base position, one value per joint, swept joints "
                      "included (a swept joint's value is ignored: its axis spans the grid) "
                      "[rad] (default: --keyframe's, else 0)")
  p.add_argument("--qdot", type=float, nargs="*", default=None,
                 help="the slice's base velocity, one value per joint (see --q) "
                      "[rad/s] (default: --keyframe's, else 0)")
  p.add_argument("--keyframe", default=None, metavar="NAME",
                 help="the slice's base e-state from the model's <key name=NAME> (its qpos "
                 "and qvel at the robot joints; refused if outside the joint limits); --q or "
                 "--qdot replace its part")
  p.add_argument("--direction", type=float, nargs="*", default=None,
                 help="speed:J slices: the joint-space direction of the velocity")
  p.add_argument("--grid", type=int, nargs=2, default=(128, 128), metavar=("N0", "N1"),
                 help="cells along the slice's two axes")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--alpha", type=float, default=None,
                 help="also check the ASB2 stop with accelerations scaled by alpha in (0, 1]")
  p.add_argument("--clearance", type=float, default=None, help="e_c [m] (default: the scene's)")
  p.add_argument("--budget", type=int, default=48, help="distance evaluations per stop")
  add_degenerate_pairs_option(p)
  p.add_argument("--devices", default="all", help="'all' local devices, or a number")
  p.add_argument("--rows-per-chunk", type=int, default=None,
                 help="grid rows per chunk (default about 4096 cells per chunk)")
  p.add_argument("--float32", action="store_true", help="compute in float32 (default float64)")
  p.add_argument("--out", required=True, metavar="DIR",
                 help="output directory (created): sweep.npz, sweep.png, summary.json")
  p.add_argument("--max-memory", type=float, default=default_max_memory_gib(), metavar="GIB",
                 help="refuse a grid whose estimated host memory exceeds this [GiB] "
                 "(default: 80 %% of the memory available now, %(default)s)")
  p.add_argument("--restart", action="store_true",
                 help="start over even if DIR/sweep.partial.npz was left by a different "
                 "map or cannot be read")
  p.add_argument("--resume", action="store_true",
                 help="continue from DIR/sweep.partial.npz: the default now (a checkpoint of "
                 "the same map is always resumed); kept for old command lines")
  p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
  p.add_argument("--render-cell", type=int, nargs=2, default=None, metavar=("I", "J"),
                 help="also render the arm in the scene at grid cell (I, J) to "
                 "DIR/arm_cell_I_J.png (offscreen MuJoCo; skipped with a message where "
                 "no OpenGL context can be made; MUJOCO_GL picks the backend)")
  p.set_defaults(func=run)


def _joint(scene, token):
  token = token.strip()
  if token in scene.joint_names:
    return scene.joint_names.index(token)
  try:
    i = int(token)
  except ValueError:
    raise ValueError(f"unknown joint {token!r}; joints are {scene.joint_names}") from None
  if not 0 <= i < scene.n:
    raise ValueError(f"joint index {i} out of range 0..{scene.n - 1}")
  return i


def _vector(name, value, n, default=0.0):
  import numpy as np
  if value is None or len(value) == 0:
    return np.full(n, default)
  if len(value) != n:
    raise ValueError(f"--{name} needs {n} values (one per joint), got {len(value)}")
  return np.asarray(value, float)


def build_slice(scene, spec, q, qdot, direction, keyframe=None):
  """The :class:`EStateSlice` of a ``--slice`` specification (base: ``--q``/``--qdot``,
  else the ``--keyframe``'s, else 0)."""
  from jaxsafe.sweep.arm.slices import direction_speed_slice, joint_pair_slice, joint_phase_slice
  kind, _, rest = spec.partition(":")
  key_q = key_qdot = 0.0
  if keyframe is not None:
    try:
      key_q, key_qdot = scene.keyframe(keyframe)
    except ValueError as e:
      raise InputError(f"--keyframe {keyframe!r}: {e}") from e
  q = key_q if keyframe is not None and not q else _vector("q", q, scene.n)
  qdot = key_qdot if keyframe is not None and not qdot else _vector("qdot", qdot, scene.n)
  names = scene.joint_names
  if kind == "phase":
    return joint_phase_slice(q, _joint(scene, rest), qdot, names=names)
  if kind == "pair":
    parts = rest.split(",")
    if len(parts) != 2:
      raise ValueError(f"--slice pair:I,J needs two joints, got {spec!r}")
    return joint_pair_slice(q, _joint(scene, parts[0]), _joint(scene, parts[1]), qdot,
                            names=names)
  if kind == "speed":
    if direction is None:
      raise ValueError("--slice speed:J needs --direction w_1 ... w_n")
    return direction_speed_slice(q, _joint(scene, rest), _vector("direction", direction,
                                                                  scene.n), names=names)
  raise ValueError(f"--slice {spec!r}: expected {_SLICE_HELP}")


def _render_cell(scene, slice_, res, cell, out) -> dict:
  """Renders the arm at one grid cell; a machine without OpenGL gets a one-line message."""
  from jaxsafe.plotting.arm import render_arm_state
  from jaxsafe.sweep.arm.labels import ARM_LABEL_NAMES
  i, j = cell
  q, qdot = slice_.states(res.axes[0][i], res.axes[1][j])
  path = os.path.join(out, f"arm_cell_{i}_{j}.png")
  label = ARM_LABEL_NAMES[int(res.label[i, j])]
  fmt = lambda v: "(" + ", ".join(f"{x:.3g}" for x in v) + ")"
  skipped = render_arm_state(scene, q, path, title=(
      f"cell ({i}, {j}): {label}\nq = {fmt(q)} rad, q̇ = {fmt(qdot)} rad/s"))
  print(f"render skipped: {skipped}" if skipped else f"render: wrote {path}", flush=True)
  return {"cell": [int(i), int(j)], "q": q.tolist(), "qdot": qdot.tolist(),
          "label": label, "file": None if skipped else path, "skipped": skipped}


def _check_options(args):
  """Every option checked before JAX is imported, each error naming the option."""
  if min(args.grid) < 2:
    raise InputError(f"--grid needs at least 2 x 2 points, got {args.grid[0]} x {args.grid[1]}")
  check_stop_options(args)
  check_option("--max-memory", args.max_memory, low=0.0, low_open=True)
  for option in ("q", "qdot", "direction"):
    for value in getattr(args, option) or ():
      check_option(f"--{option}", value)
  if args.rows_per_chunk is not None and args.rows_per_chunk < 1:
    raise InputError(f"--rows-per-chunk must be an integer >= 1, got {args.rows_per_chunk}")
  if not (args.devices == "all" or (args.devices.isdigit() and int(args.devices) >= 1)):
    raise InputError(f"--devices must be 'all' or a number >= 1, got {args.devices!r}")
  if args.render_cell is not None and not all(
      0 <= i < n for i, n in zip(args.render_cell, args.grid)):
    raise InputError(f"--render-cell {args.render_cell} is outside the grid {args.grid}")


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

  from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene
  from jaxsafe.plotting.arm import INNER_APPROXIMATION_NOTE, plot_arm_map
  from jaxsafe.sweep.arm import slice_axes, sweep_arm, sweep_arm_output_bytes
  from jaxsafe.sweep.arm.boundaries import region_contours
  from jaxsafe.sweep.arm.labels import ARM_LABEL_NAMES, ArmRegion

  # memory estimate before the scene is loaded: the result arrays, the borders, the plot
  dtype = jnp.float32 if args.float32 else jnp.float64
  needed = (sweep_arm_output_bytes(args.grid, dtype)
            + (PLOT_BYTES_PER_CELL + CONTOUR_BYTES_PER_CELL) * args.grid[0] * args.grid[1])
  check_memory(args.grid, needed, args.max_memory)
  devices = "all" if args.devices == "all" else int(args.devices)
  with degenerate_pairs_refusal():
    scene = (load_bundled_scene(args.scene, degenerate_pairs=args.degenerate_pairs)
             if args.scene in BUNDLED_SCENES
             else Scene.from_mjcf(args.scene, degenerate_pairs=args.degenerate_pairs))
  check_degenerate_pairs(scene, scene.clearance if args.clearance is None else args.clearance,
                         args)
  limits = scene.limits
  if args.float32:
    limits = limits.astype(jnp.float32)
  slice_ = build_slice(scene, args.slice, args.q, args.qdot, args.direction, args.keyframe)
  axes = slice_axes(slice_, limits, args.grid)
  checkpoint = os.path.join(out_dir, "sweep.partial.npz")
  rows = args.rows_per_chunk or max(1, 4096 // args.grid[1])
  res = resumable_sweep("sweep", args, checkpoint, lambda resume: sweep_arm(
      scene, slice_, axes, limits=limits, dt=args.dt, alpha=args.alpha,
      clearance=args.clearance, budget=args.budget, devices=devices, rows_per_chunk=rows,
      progress=not args.no_progress, checkpoint=checkpoint, resume=resume))
  if res is None:
    return interrupt_exit_code()

  contours = region_contours(res.axes, res.label)
  np.savez_compressed(
      os.path.join(out_dir, "sweep.npz"), axis0=res.axes[0], axis1=res.axes[1],
      label=res.label, asb1_reason=res.asb1_reason, asb2_reason=res.asb2_reason,
      min_distance=res.min_distance, stop_time=res.stop_time, evaluations=res.evaluations,
      slice_base=slice_.base, slice_directions=slice_.directions,
      label_names=np.array(ARM_LABEL_NAMES),
      **{f"boundary_{k}_{i}": line for k, lines in contours.items()
         for i, line in enumerate(lines)})
  if os.path.exists(checkpoint):
    os.remove(checkpoint)

  fig, ax = plt.subplots(figsize=(8.5, 7.5), constrained_layout=True)
  alpha = "" if args.alpha is None else f", ASB2 alpha = {args.alpha:g}"
  plot_arm_map(res, ax=ax, title=(
      f"scene {args.scene}: {slice_.description}\n"
      f"dt = {args.dt * 1e3:g} ms, e_c = {scene.clearance if args.clearance is None else args.clearance:g} m"
      f"{alpha}, {res.label.size} cells"))
  fig.savefig(os.path.join(out_dir, "sweep.png"), dpi=130)
  plt.close(fig)

  render = None
  if args.render_cell is not None:
    render = _render_cell(scene, slice_, res, args.render_cell, out_dir)

  summary = {
      "counts": res.counts(),
      "labels": {str(int(r)): ARM_LABEL_NAMES[r] for r in ArmRegion},
      "note": INNER_APPROXIMATION_NOTE,
      "parameters": {
          "scene": args.scene, "scene_file": scene.source, "slice": args.slice,
          "keyframe": args.keyframe,
          "axis_labels": list(slice_.axis_labels), "fixed": slice_.description,
          "grid": list(args.grid), "dt": args.dt, "alpha": args.alpha,
          "clearance": scene.clearance if args.clearance is None else args.clearance,
          "budget": args.budget, "dtype": str(np.dtype(limits.dtype)),
          "axis0_range": [float(res.axes[0][0]), float(res.axes[0][-1])],
          "axis1_range": [float(res.axes[1][0]), float(res.axes[1][-1])],
      },
      "timing": {"compile_s": res.compile_seconds, "run_s": res.seconds,
                 # this run's cells only: a resumed map did the rest before
                 "cells_computed": res.cells_computed,
                 "cells_resumed": int(res.label.size - res.cells_computed),
                 "cells_per_s": res.cells_computed / res.seconds if res.seconds > 0 else None},
      "devices": list(res.devices),
      "render": render,
      "machine": {"platform": platform.platform(), "jax_backend": jax.default_backend()},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  }
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2)
  print(json.dumps({"out": args.out, **summary["counts"], **summary["timing"]}))
  return 0
