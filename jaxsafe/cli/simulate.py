"""``jaxsafe simulate``: the experiments of Sect. 5 in closed loop; figures and results.json."""

from __future__ import annotations

import json
import os
import time

from jaxsafe.cli.common import InputError, check_option, check_range_option, output_directory

__all__ = ["add_parser", "run"]

# --execution mjx's options, their defaults (None on the parser: given or not).
_MJX_DEFAULTS = {"servo_time_constant": 0.02, "substeps": 4}


def add_parser(sub):
  p = sub.add_parser(
      "simulate",
      help="run an experiment of Sect. 5 in closed loop (figures, results.json)",
      description="Closed-loop run of experiment 1 (fold-up to the joint limits), 2 "
      "(cutter head, Algorithm 1) or 3 (plane, Algorithm 2 + SAT) of Rubrecht et al. 2012.")
  p.add_argument("--experiment", type=int, choices=(1, 2, 3), required=True)
  p.add_argument("--mode", choices=("naive", "compatible", "alg1", "alg2"), default=None,
                 help="default: the paper's (1: naive and compatible, 2: alg1, 3: alg2 and alg1)")
  p.add_argument("--execution", choices=("exact", "mjx"), default="exact",
                 help="exact: q(k+1) = q(k) + dt qdot(k+1); mjx: MJX dynamics, the command as "
                 "the setpoint of joint velocity servos (mjx.step, --substeps per period)")
  p.add_argument("--servo-time-constant", type=float, default=None,
                 help="--execution mjx only: time constant tau of each joint's velocity servo "
                 f"[s] (default {_MJX_DEFAULTS['servo_time_constant']})")
  p.add_argument("--substeps", type=int, default=None,
                 help="--execution mjx only: physics steps per control period "
                 f"(default {_MJX_DEFAULTS['substeps']})")
  p.add_argument("--smooth-policy", choices=("relax", "drop"), default=None,
                 help="experiment 3 with Algorithm 2 only: when the maximum deceleration "
                 "violates the SAT rows F_C, loosen them just enough (relax, the default) or "
                 "drop them as Algorithm 2 prints (drop)")
  p.add_argument("--dt", type=float, default=None,
                 help="control period [s] (default: the experiment's, 0.002 for 1, 0.004 for "
                      "2 and 3)")
  p.add_argument("--duration", type=float, default=None,
                 help="length of the run [s] (default: the experiment's, 7.5 for 1, 20 for 2, "
                      "8 for 3)")
  p.add_argument("--out", required=True, metavar="DIR",
                 help="output directory (created): results.json, a figure and a trace per mode")
  p.set_defaults(func=run)


_DEFAULT_MODES = {1: ("naive", "compatible"), 2: ("alg1",), 3: ("alg2", "alg1")}


def _check_options(args, modes):
  """Options refused before any run, each named; none is silently ignored."""
  if args.dt is not None:
    check_range_option("--dt", args.dt, "dt")
  if args.duration is not None:
    check_option("--duration", args.duration, low=0.0, low_open=True)
  for option, value in (("--servo-time-constant", args.servo_time_constant),
                        ("--substeps", args.substeps)):
    if value is not None and args.execution != "mjx":
      raise InputError(f"{option} applies to --execution mjx only (this run: "
                       f"--execution {args.execution})")
  if args.servo_time_constant is not None:
    check_option("--servo-time-constant", args.servo_time_constant, low=0.0, low_open=True)
  if args.substeps is not None and not 1 <= args.substeps <= 1000:
    raise InputError(f"--substeps must be an integer in 1..1000, got {args.substeps}")
  if args.smooth_policy is not None and (args.experiment != 3 or "alg2" not in modes):
    raise InputError(f"--smooth-policy applies to experiment 3 with Algorithm 2 only (this run: "
                     f"experiment {args.experiment}, modes {', '.join(modes)})")


def run(args) -> int:
  modes = (args.mode,) if args.mode else _DEFAULT_MODES[args.experiment]
  _check_options(args, modes)
  servo_time_constant, substeps = (
      _MJX_DEFAULTS[k] if getattr(args, k) is None else getattr(args, k) for k in _MJX_DEFAULTS)
  smooth_policy = args.smooth_policy or "relax"
  import jax
  jax.config.update("jax_enable_x64", True)
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  import numpy as np

  from jaxsafe.paper.experiments import (experiment, run_experiment, run_experiment_mjx,
                                              trace_metrics)
  from jaxsafe.controller.servo import predicted_clearance_envelope, predicted_joint_envelope
  from jaxsafe.plotting.controller import plot_run

  # every setting refused (--dt vs --duration) before any run or output
  experiments = {mode: experiment(args.experiment, mode, dt=args.dt, duration=args.duration,
                                  smooth_policy=smooth_policy) for mode in modes}
  for exp in experiments.values():
    if exp.config.dt > exp.duration:   # the run would be one period, its figures meaningless
      raise InputError(f"--dt {exp.config.dt:g} s is longer than the run ({exp.duration:g} s): "
                       "pass a shorter --dt or a longer --duration")
  out_dir = output_directory(args.out)
  runs = {}
  for mode, exp in experiments.items():
    t0 = time.perf_counter()
    if args.execution == "mjx":
      trace, tracking = run_experiment_mjx(exp, servo_time_constant, substeps)
    else:
      trace = run_experiment(exp)
    metrics = trace_metrics(exp, trace)
    if args.execution == "mjx":
      metrics["servo_time_constant_s"] = servo_time_constant
      metrics["max_tracking_error_rad"] = float(np.abs(np.asarray(tracking.tracking_error)).max())
      metrics["predicted_joint_envelope_rad"] = float(np.max(np.asarray(
          predicted_joint_envelope(exp.limits, servo_time_constant))))
      metrics["joint_envelope_rad"] = float(np.max(np.asarray(exp.limits.envelope)))
      metrics["predicted_clearance_envelope_m"] = predicted_clearance_envelope(
          exp.scene, exp.limits, servo_time_constant)
    metrics["seconds_including_compile"] = time.perf_counter() - t0
    distance, self_distance = metrics.pop("_distance"), metrics.pop("_self_distance")
    fig = plot_run(exp, trace, distance, title=f"experiment {args.experiment}, mode {mode}",
                   self_distance=self_distance)
    fig.savefig(os.path.join(out_dir, f"experiment{args.experiment}_{mode}.png"), dpi=110)
    plt.close(fig)
    np.savez(os.path.join(out_dir, f"experiment{args.experiment}_{mode}.npz"),
             q=np.asarray(trace.q), qdot=np.asarray(trace.qdot), distance=distance,
             self_distance=self_distance,
             asb_took_over=np.asarray(trace.info.asb_took_over),
             reason=np.asarray(trace.info.reason))
    runs[mode] = metrics
  keys = ("max_joint_limit_overshoot_rad", "min_distance_m", "collisions", "infeasible_steps",
          "asb_takeovers", "chatter")
  summary = {m: {k: r[k] for k in keys} for m, r in runs.items()}
  results = dict(experiment=args.experiment, execution=args.execution,
                 smooth_policy=smooth_policy, paper=runs[modes[0]]["paper"], modes=list(modes),
                 summary=summary, runs=runs)
  if len(modes) == 1:   # one run: its numbers at the top as well (several: only per mode)
    results.update(summary[modes[0]], mode=modes[0])
  print(json.dumps(summary, indent=2))
  with open(os.path.join(out_dir, "results.json"), "w") as f:
    json.dump(results, f, indent=2, default=float)
  return 0
