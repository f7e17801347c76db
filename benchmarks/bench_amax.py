"""What a_max may a user declare? The a_max map's cost per state, and the controller step with
and without the torque-checked reserve stop (issue 34), on the heavy-payload arm of
tests/test_torque.py.

    python benchmarks/bench_amax.py --states 64 --out benchmarks/results/amax.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from test_torque import payload_arm_xml  # noqa: E402

from jaxsafe import asb  # noqa: E402
from jaxsafe.controller import ControllerConfig, make_controller  # noqa: E402
from jaxsafe.scene import Scene  # noqa: E402
from jaxsafe.sweep.torque import amax_map_states  # noqa: E402


def _map(args):
  scene = Scene.from_mjcf(payload_arm_xml())
  q, v = asb.random_candidates(scene, scene.limits, args.states, seed=0)
  opts = dict(dt=args.dt, low=0.25, high=2.0, iterations=args.iterations,
              steps_per_box=args.steps_per_box, chunk=args.states)
  t0 = time.perf_counter()
  first = amax_map_states(scene, q, v, **opts)
  total = time.perf_counter() - t0
  t0 = time.perf_counter()
  again = amax_map_states(scene, q, v, **opts)
  run = time.perf_counter() - t0
  return {"states": args.states, "dt": args.dt, "steps_per_box": args.steps_per_box,
          "iterations": args.iterations, "first_call_s": total, "second_call_s": run,
          "ms_per_state": 1e3 * run / args.states, "verify_s": again.verify_seconds,
          "summary": {k: first.summary()[k] for k in ("states", "declared_infeasible",
                                                      "no_feasible_scale", "region_scale")}}


def _controller(args):
  scene = Scene.from_mjcf(payload_arm_xml(), joints=["j2_shoulder", "j3_elbow"])
  limits = scene.limits
  rng = np.random.default_rng(1)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  q = rng.uniform(lo + 0.1, hi - 0.1, (args.steps, 2))
  v = rng.uniform(-0.9, 0.9, (args.steps, 2)) * np.asarray(limits.v_max)
  out = {}
  plain = ControllerConfig(mode="alg1", dt=args.dt, task="joint", damping=1e-6)
  for name, config in (("plain", plain),
                       ("torque", plain.replace(torque_limits="model",
                                                torque_steps_per_box=args.steps_per_box))):
    c = make_controller(scene, limits, config)
    step = jax.jit(lambda q0, v0: c.step(c.init(q0, v0), q0, v0, v0)[0])
    t0 = time.perf_counter()
    jax.block_until_ready(step(jnp.asarray(q[0]), jnp.asarray(v[0])))
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(args.steps):
      t0 = time.perf_counter()
      jax.block_until_ready(step(jnp.asarray(q[i]), jnp.asarray(v[i])))
      times.append(time.perf_counter() - t0)
    out[name] = {"compile_s": compile_s, "median_ms": 1e3 * float(np.median(times)),
                 "p90_ms": 1e3 * float(np.percentile(times, 90))}
  return out


def main():
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("--states", type=int, default=64, help="states of the a_max map")
  p.add_argument("--steps", type=int, default=50, help="controller steps timed")
  p.add_argument("--dt", type=float, default=0.01, help="control period [s]")
  p.add_argument("--steps-per-box", type=int, default=5, help="periods per torque box")
  p.add_argument("--iterations", type=int, default=6, help="bisection steps")
  p.add_argument("--out", default=None, help="JSON file for the results")
  args = p.parse_args()
  res = {"map": _map(args), "controller": _controller(args),
         "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                     "jax_backend": jax.default_backend(),
                     "load_average": os.getloadavg()}}
  print(json.dumps(res, indent=2))
  if args.out:
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
      json.dump(res, f, indent=2)


if __name__ == "__main__":
  main()
