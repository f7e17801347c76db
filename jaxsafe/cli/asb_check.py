"""``jaxsafe asb-check``: ASB checks of robot e-states in a scene; asb.npz, asb.png, summary.json."""

from __future__ import annotations

import json
import os
import platform
import sys
import time

from jaxsafe.cli.common import (HelpFormatter, InputError, add_degenerate_pairs_option,
                                check_degenerate_pairs, check_option, check_stop_options,
                                degenerate_pairs_refusal, output_directory)

__all__ = ["add_parser", "run", "BUNDLED"]

# The bundled scene names (jaxsafe.scene.BUNDLED_SCENES, repeated here so that
# --help does not import MuJoCo; test_cli checks that they agree).
BUNDLED = ("cutterhead", "plane", "empty")


def add_parser(sub):
  p = sub.add_parser(
      "asb-check", formatter_class=HelpFormatter,
      help="check maximum-deceleration stops of robot states in a scene",
      description="For each candidate e-state (q, qdot) of the robot, decide whether its "
      "maximum-deceleration stop (ASB1; ASB2 with --alpha < 1) stays inside the joint "
      "limits and clear of the environment until rest. Random candidates unless --states. "
      "Joint limits and the clearance come from the model's <numeric name=\"jaxsafe/...\"> "
      "tags; --v-max, --a-max, --envelope and --clearance give or override them (the "
      "position limits are the joints' range).")
  p.add_argument("--out", required=True, metavar="DIR",
                 help="output directory (created): asb.npz (per candidate), asb.png, summary.json")
  p.add_argument("--scene", default="cutterhead",
                 help=f"bundled scene name ({', '.join(BUNDLED)}) or MJCF path")
  p.add_argument("--joints", nargs="*", default=None,
                 help="robot joint names (default: every hinge and slide joint)")
  p.add_argument("--batch", type=int, default=1000,
                 help="number of random candidates (ignored with --states)")
  p.add_argument("--states", default=None, metavar="NPZ",
                 help=".npz with arrays q (B, n) and qdot (B, n) instead of random ones")
  p.add_argument("--keyframe", default=None, metavar="NAME",
                 help="centre the random candidates on the model's <key name=NAME>: positions "
                 "within --spread of its q, velocities about its qvel (refused if its q is "
                 "outside the joint limits)")
  p.add_argument("--spread", type=float, default=None, metavar="RAD",
                 help="with --keyframe: half-width of the positions about the key [rad or m] "
                 "(default 0.1)")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--alpha", type=float, default=1.0,
                 help="acceleration scale in (0, 1] (1: ASB1, < 1: ASB2)")
  p.add_argument("--clearance", type=float, default=None,
                 help="clearance e_c [m] (default: the model's jaxsafe/clearance; 0 if it "
                 "has none, noted in the summary)")
  p.add_argument("--v-max", type=float, nargs="+", default=None, metavar="V",
                 help="velocity limit [rad/s or m/s], one value or one per joint "
                 "(default: the model's jaxsafe/v_max)")
  p.add_argument("--a-max", type=float, nargs="+", default=None, metavar="A",
                 help="acceleration limit [rad/s^2 or m/s^2], one value or one per joint "
                 "(default: the model's jaxsafe/a_max)")
  p.add_argument("--envelope", type=float, nargs="+", default=None, metavar="E",
                 help="position envelope e_j [rad or m], one value or one per joint "
                 "(default: the model's jaxsafe/envelope, else 0)")
  p.add_argument("--mode", choices=("certified", "sampled"), default="certified",
                 help="certified: continuous-time stop (Definition 2); sampled: control "
                 "samples only")
  p.add_argument("--budget", type=int, default=48,
                 help="certified mode: distance evaluations per candidate; a candidate not "
                 "decided within them is undecided (not safe)")
  p.add_argument("--torque", action="store_true",
                 help="also certify that the stop's joint torques stay inside the actuators' "
                 "range (jaxsafe.asb.torque; limits from the model's actuators, joint "
                 "actuatorfrcrange or <numeric name=\"jaxsafe/tau_max\">, or --tau-max): a "
                 "stop the motors cannot make is not safe, reason torque_limit")
  p.add_argument("--tau-max", type=float, nargs="+", default=None, metavar="T",
                 help="with --torque: torque limit [N m or N], one value or one per joint, "
                 "intersected with the model's")
  p.add_argument("--steps-per-box", type=int, default=1,
                 help="with --torque: control periods per torque-enclosure box (more: faster, "
                 "looser, still conservative)")
  add_degenerate_pairs_option(p)
  p.add_argument("--seed", type=int, default=0, help="random seed of the candidates")
  p.add_argument("--float32", action="store_true",
                 help="compute in float32 (default: float64)")
  p.set_defaults(func=run)


def _check_options(args):
  check_stop_options(args)
  for option, values, low_open in (("--v-max", args.v_max, True), ("--a-max", args.a_max, True),
                                   ("--envelope", args.envelope, False)):
    for v in values or ():
      check_option(option, v, low=0.0, low_open=low_open)
  if args.batch < 1:
    raise InputError(f"--batch must be >= 1, got {args.batch}")
  for v in args.tau_max or ():
    check_option("--tau-max", v, low=0.0, low_open=True)
  if (args.tau_max is not None or args.steps_per_box != 1) and not args.torque:
    raise InputError("--tau-max and --steps-per-box need --torque")
  if args.steps_per_box < 1:
    raise InputError(f"--steps-per-box must be >= 1, got {args.steps_per_box}")
  if args.keyframe is not None and args.states is not None:
    raise InputError("--keyframe centres random candidates; --states gives them: pass one")
  if args.spread is not None:
    if args.keyframe is None:
      raise InputError("--spread needs --keyframe (the centre of the candidates)")
    check_option("--spread", args.spread, low=0.0)
  if args.seed < 0:
    raise InputError(f"--seed must be an integer >= 0, got {args.seed}")
  if args.states is not None and not os.path.isfile(args.states):
    raise InputError(f"--states {args.states!r}: no such file")
  if args.scene not in BUNDLED and not os.path.isfile(args.scene):
    raise InputError(f"--scene {args.scene!r} is neither a bundled scene "
                     f"({', '.join(BUNDLED)}) nor an MJCF file")


def _load_scene(args):
  from jaxsafe.scene import Scene, load_bundled_scene
  if args.scene in BUNDLED:
    return load_bundled_scene(args.scene, joints=args.joints,
                              degenerate_pairs=args.degenerate_pairs)
  if args.scene.lower().endswith(".urdf"):   # the URDF's velocity limits; a_max from the options
    return Scene.from_urdf(args.scene, joints=args.joints, a_max=args.a_max, v_max=args.v_max,
                           envelope=args.envelope, degenerate_pairs=args.degenerate_pairs)
  return Scene.from_mjcf(args.scene, joints=args.joints, degenerate_pairs=args.degenerate_pairs)


def _has_numeric(scene, key):
  import mujoco
  return mujoco.mj_name2id(scene.mj_model, mujoco.mjtObj.mjOBJ_NUMERIC, key) >= 0


def _limits(scene, args):
  """The model's limits, with --v-max / --a-max / --envelope given or overriding them."""
  import numpy as np

  from jaxsafe.limits import JointLimits
  if args.v_max is None and args.a_max is None and args.envelope is None:
    try:
      return scene.limits
    except ValueError as e:
      unlimited = [name for name, j in zip(scene.joint_names, scene.joint_ids)
                   if not scene.mj_model.jnt_limited[j]]
      hint = ("set range= on those joints in the model (position limits come only from it)"
              if unlimited else "or pass --v-max and --a-max")
      raise InputError(f"{e}; {hint}") from e
  try:
    base, base_error = scene.limits, None
  except ValueError as e:
    base, base_error = None, str(e)
  m, ids = scene.mj_model, scene.joint_ids
  unlimited = [name for name, j in zip(scene.joint_names, ids) if not m.jnt_limited[j]]
  if unlimited:
    raise InputError(f"joints {unlimited} have no range in the model: asb-check needs "
                     "position limits (set range= on the joints)")

  def per_joint(option, values, fallback):
    if values is None:
      if fallback is None:
        if scene.source and scene.source.lower().endswith(".urdf"):
          raise InputError(f"{base_error} (on the command line: pass {option})")
        raise InputError(f"the model has no <numeric name='jaxsafe/{option[2:].replace('-', '_')}'>: "
                         f"pass {option}")
      return fallback
    if len(values) not in (1, scene.n):
      counts = "one value" + ("" if scene.n == 1 else f" or {scene.n} (one per joint)")
      raise InputError(f"{option} takes {counts} for joints {scene.joint_names}, "
                       f"got {len(values)}")
    return np.broadcast_to(np.asarray(values, float), (scene.n,))

  v_max = per_joint("--v-max", args.v_max, None if base is None else np.asarray(base.v_max))
  a_max = per_joint("--a-max", args.a_max, None if base is None else np.asarray(base.a_max))
  envelope = per_joint("--envelope", args.envelope,
                       np.asarray(base.envelope) if base is not None else np.zeros(scene.n))
  return JointLimits.create(q_min=m.jnt_range[ids, 0], q_max=m.jnt_range[ids, 1],
                            v_max=v_max, a_max=a_max, envelope=envelope,
                            names=scene.joint_names)


def _load_states(path, scene):
  """(q, qdot) from an .npz, every problem named in one line."""
  import zipfile

  import numpy as np

  from jaxsafe import validation
  with open(path, "rb") as f:
    magic = f.read(6)
  # np.load takes anything else for a pickle and says so: name the format instead
  if not magic.startswith((b"PK", b"\x93NUMPY")):
    raise InputError(f"--states {path!r} is not a NumPy .npz file; it must hold arrays q (B, n) "
                     "and qdot (B, n) (np.savez(path, q=q, qdot=qdot))")
  try:
    data = np.load(path, allow_pickle=False)
  except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
    raise InputError(f"--states {path!r} is not a NumPy .npz file ({' '.join(str(e).split())})") from e
  if not isinstance(data, np.lib.npyio.NpzFile):
    raise InputError(f"--states {path!r} is a single .npy array; it must be an .npz with "
                     "arrays q and qdot (np.savez(path, q=q, qdot=qdot))")
  with data:
    missing = [k for k in ("q", "qdot") if k not in data.files]
    if missing:
      raise InputError(f"--states {path!r} has no array {' and no '.join(missing)} "
                       f"(it has {data.files}); it must hold q (B, n) and qdot (B, n)")
    try:
      q, qdot = data["q"], data["qdot"]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
      raise InputError(f"--states {path!r}: cannot read its arrays ({e})") from e
  who = f"--states {path!r}"
  for name, x in (("q", q), ("qdot", qdot)):
    validation.joint_positions(scene, name, x, who, batched=True)
  if q.shape != qdot.shape:
    raise InputError(f"{who}: q and qdot shapes differ: {q.shape} vs {qdot.shape}")
  if q.shape[0] == 0:
    raise InputError(f"{who} has 0 states (q has shape {q.shape}); give at least one")
  return q, qdot


def run(args) -> int:
  _check_options(args)
  out_dir = output_directory(args.out)
  import functools

  import jax
  if not args.float32:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
  import numpy as np

  from jaxsafe import asb

  with degenerate_pairs_refusal():
    scene = _load_scene(args)
  limits = _limits(scene, args)
  if args.states:
    q, qdot = _load_states(args.states, scene)
  elif args.keyframe is not None:
    try:
      q, qdot = asb.random_candidates(scene, limits, args.batch, args.seed, base=args.keyframe,
                                      spread=0.1 if args.spread is None else args.spread)
    except ValueError as e:
      raise InputError(f"--keyframe {args.keyframe!r}: {e}") from e
  else:
    q, qdot = asb.random_candidates(scene, limits, args.batch, args.seed)
  q = jnp.asarray(q, limits.dtype)
  qdot = jnp.asarray(qdot, limits.dtype)
  if args.clearance is not None:
    clearance, clearance_source = args.clearance, "--clearance"
  elif _has_numeric(scene, "jaxsafe/clearance"):
    clearance, clearance_source = scene.clearance, "model (jaxsafe/clearance)"
  else:
    clearance = scene.clearance
    clearance_source = "default 0: the model has no jaxsafe/clearance and no --clearance was given"
    print(f"jaxsafe asb-check: note: clearance e_c = 0 m ({clearance_source})", file=sys.stderr)
  check_degenerate_pairs(scene, clearance, args)
  num_steps = (asb.stop_horizon_steps(limits, args.dt, args.alpha)
               if args.mode == "sampled" else None)
  torque = None
  if args.torque:
    from jaxsafe.asb import torque as asb_torque
    tau_max = args.tau_max
    if tau_max is not None and len(tau_max) not in (1, scene.n):
      raise InputError(f"--tau-max takes one value or {scene.n} (one per joint) for joints "
                       f"{scene.joint_names}, got {len(tau_max)}")
    try:
      torque_limits = asb_torque.scene_torque_limits(scene, tau_max=tau_max, dtype=limits.dtype)
      asb_torque.torque_model(scene)
    except ValueError as e:
      raise InputError(f"--torque: {e}") from e
    horizon = asb.stop_horizon_steps(limits, args.dt, args.alpha)
    # jitted here, at the edge; limits, torque limits, dt, alpha and clearance stay traced
    checked = jax.jit(functools.partial(
        asb_torque.asb_torque_check, scene, mode=args.mode, budget=args.budget,
        num_steps=num_steps, torque_steps=horizon, steps_per_box=args.steps_per_box))
    t0 = time.perf_counter()
    both = jax.block_until_ready(checked(limits, q, qdot, args.dt, args.alpha, clearance,
                                         torque_limits=torque_limits))
    elapsed = time.perf_counter() - t0
    res, torque = both.result, both.torque
  else:
    check = jax.jit(functools.partial(asb.asb_check, scene, mode=args.mode,
                                      budget=args.budget, num_steps=num_steps))
    t0 = time.perf_counter()
    res = jax.block_until_ready(check(limits, q, qdot, args.dt, args.alpha, clearance))
    elapsed = time.perf_counter() - t0
  _write_outputs(args, out_dir, scene, q, qdot, res, clearance, clearance_source, elapsed,
                 torque)
  return 0


def _write_outputs(args, out_dir, scene, q, qdot, res, clearance, clearance_source, elapsed,
                   torque=None):
  import jax
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe import asb
  from jaxsafe.plotting import plot_asb_summary

  summary = asb.summarize_results(res)
  summary.update(scene=args.scene, keyframe=args.keyframe,
                 spread=(None if args.keyframe is None else
                         0.1 if args.spread is None else args.spread), mode=args.mode, dt=args.dt, alpha=args.alpha,
                 clearance=clearance, clearance_source=clearance_source,
                 seconds_including_compile=elapsed)
  extra = {}
  if torque is not None:
    margin = np.asarray(torque.margin)
    summary["torque"] = {
        "feasible": int(np.asarray(torque.feasible).sum()),
        "steps_per_box": args.steps_per_box,
        "smallest_margin_per_joint": {
            name: (float(np.nanmin(margin[:, j])) if np.isfinite(margin[:, j]).any() else None)
            for j, name in enumerate(scene.joint_names)}}
    extra = {f"torque_{f}": np.asarray(v) for f, v in torque._asdict().items()}
  print(json.dumps(summary, indent=2))
  np.savez(os.path.join(out_dir, "asb.npz"), q=np.asarray(q), qdot=np.asarray(qdot),
           **{f: np.asarray(v) for f, v in res._asdict().items()}, **extra)
  fig = plot_asb_summary(res, clearance, scene=scene,
                         title=f"scene {args.scene}: {summary['safe']} of {summary['candidates']} "
                         f"stops safe, dt = {args.dt * 1e3:g} ms, alpha = {args.alpha:g}")
  fig.savefig(os.path.join(out_dir, "asb.png"), dpi=130)
  plt.close(fig)
  summary["machine"] = {"platform": platform.platform(), "jax_backend": jax.default_backend()}
  with open(os.path.join(out_dir, "summary.json"), "w") as f:
    json.dump(summary, f, indent=2, default=float)
