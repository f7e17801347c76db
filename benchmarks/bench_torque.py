"""Benchmark of the torque-checked ASB (jaxsafe.asb.torque) against the plain certified check.

The bundled arm (models/arm6.xml) with a 40 kg payload at the tool and
force-limited actuators, random candidates, the model's limits. In one run:

* the plain certified ASB (``asb_check``), and
* the torque check alone (``torque_check``) and the combined check
  (``asb_torque_check``) for each ``--steps-per-box``,
* with ``--dense``, the same torque check with both enclosures on every box (the
  single-tier algorithm before issue 34's speed work), and whether its verdicts agree,

each with its compile time (first call minus a run) apart from the median run
time, the verdict counts, and the torque check's cost relative to the plain
check. JSON out.

Example::

  python benchmarks/bench_torque.py --batch 10000 --steps-per-box 10 --out torque_cpu.json
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

_ACTUATORS = """
  <actuator>
    <motor joint="j1_azimuth" gear="1" ctrlrange="-800 800"/>
    <motor joint="j2_shoulder" gear="100" forcerange="-22 22"/>
    <general joint="j3_elbow" forcerange="-1000 1000"/>
    <motor joint="j4_roll" forcerange="-300 300"/>
    <motor joint="j5_pitch" forcerange="-400 400"/>
    <motor joint="j6_tool" forcerange="-50 50"/>
  </actuator>
</mujoco>"""


def payload_arm_xml(models, mass=40.0):
  """arm6 with a payload sphere at the tool and force-limited actuators (as tests/test_torque.py)."""
  xml = open(os.path.join(models, "arm6.xml")).read()
  xml = xml.replace(
      '<site name="tcp" pos="0 0 0.34"/>',
      '<site name="tcp" pos="0 0 0.34"/><body name="payload" pos="0 0 0.34">'
      f'<geom name="payload" type="sphere" size="0.05" mass="{mass}" contype="0" '
      'conaffinity="0"/></body>')
  return xml.replace("</mujoco>", _ACTUATORS)


def _timed(fn, repeats):
  import jax
  t0 = time.perf_counter()
  out = jax.block_until_ready(fn())
  first = time.perf_counter() - t0
  times = []
  for _ in range(repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    times.append(time.perf_counter() - t0)
  run = statistics.median(times)
  return dict(compile_s=max(first - run, 0.0), run_s=run, runs_s=times), out


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--batch", type=int, default=10_000)
  p.add_argument("--dt", type=float, default=0.002)
  p.add_argument("--steps-per-box", type=int, nargs="+", default=[10])
  p.add_argument("--repeats", type=int, default=2)
  p.add_argument("--float64", action="store_true")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--dense", action="store_true",
                 help="also time the single-tier check (both enclosures on every box)")
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)

  import jax
  if args.float64:
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp

  from jaxsafe import asb
  from jaxsafe.asb import torque as T
  from jaxsafe.scene import Scene, models_dir

  scene = Scene.from_mjcf(payload_arm_xml(models_dir()))
  dtype = jnp.float64 if args.float64 else jnp.float32
  limits = scene.limits.astype(dtype)
  tl = T.scene_torque_limits(scene, dtype=dtype)
  q, qdot = asb.random_candidates(scene, limits, args.batch, args.seed)
  q, qdot = jnp.asarray(q, dtype), jnp.asarray(qdot, dtype)
  horizon = asb.stop_horizon_steps(limits, args.dt)
  results = dict(batch=args.batch, dt=args.dt, dtype=str(jnp.dtype(dtype)), horizon_steps=horizon,
                 machine=dict(platform=platform.platform(), cpus=os.cpu_count(),
                              backend=jax.default_backend()))
  plain = jax.jit(functools.partial(asb.asb_check, scene))
  timing, res = _timed(lambda: plain(limits, q, qdot, args.dt), args.repeats)
  results["certified"] = dict(timing, safe=int(np.asarray(res.safe).sum()))
  for spb in args.steps_per_box:
    check = jax.jit(functools.partial(T.torque_check, scene, num_steps=horizon,
                                      steps_per_box=spb))
    timing, tq = _timed(lambda: check(limits, tl, q, qdot, args.dt), args.repeats)
    both = jax.jit(functools.partial(T.asb_torque_check, scene, torque_steps=horizon,
                                     steps_per_box=spb))
    timing_b, br = _timed(lambda: both(limits, q, qdot, args.dt, torque_limits=tl), args.repeats)
    if args.dense:
      kernel = lambda a, b, spb=spb: T._check_one(scene, limits, tl, a, b, args.dt, 1.0, horizon,
                                                  spb)
      dense = jax.jit(jax.vmap(kernel))
      timing_d, dr = _timed(lambda: dense(q, qdot), args.repeats)
      same = all(np.array_equal(np.asarray(getattr(tq, f)), np.asarray(getattr(dr, f)))
                 for f in ("feasible", "reason", "violation_joint", "violation_time"))
      ok = np.isfinite(np.asarray(dr.margin))
      results[f"dense_steps_per_box_{spb}"] = dict(
          timing_d, feasible=int(np.asarray(dr.feasible).sum()), same_verdicts=bool(same),
          newly_feasible=int((np.asarray(tq.feasible) & ~np.asarray(dr.feasible)).sum()),
          newly_refused=int((~np.asarray(tq.feasible) & np.asarray(dr.feasible)).sum()),
          margin_looser_max=float(np.max(np.asarray(dr.margin)[ok] - np.asarray(tq.margin)[ok],
                                         initial=0.0)),
          torque_speedup=timing_d["run_s"] / timing["run_s"])
    results[f"steps_per_box_{spb}"] = dict(
        boxes_per_stop=-(-(horizon + 1) // spb),
        torque_check=dict(timing, feasible=int(np.asarray(tq.feasible).sum())),
        combined=dict(timing_b, safe=int(np.asarray(br.result.safe).sum()),
                      torque_limit=int((np.asarray(br.result.reason)
                                        == asb.Reason.TORQUE_LIMIT).sum())),
        combined_run_over_certified=timing_b["run_s"] / results["certified"]["run_s"],
        torque_run_over_certified=timing["run_s"] / results["certified"]["run_s"])
    print(json.dumps({k: v for k, v in results.items() if k != "machine"}, indent=1,
                     default=float), flush=True)
  if args.out:
    with open(args.out, "w") as f:
      json.dump(results, f, indent=2, default=float)
  return results


if __name__ == "__main__":
  main()
