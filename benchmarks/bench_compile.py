"""Compile time of the jitted entry points, apart from run time, on each bundled scene.

For each function and scene, in a fresh Python process (nothing cached by an
earlier measurement; the persistent compilation cache is switched off):

* ``trace_lower_s``: ``jax.jit(f).lower(*args)`` (Python tracing + StableHLO),
* ``compile_s``: ``lowered.compile()`` (XLA),
* ``first_run_s`` / ``run_s``: the first and the median of later calls of the
  compiled function (block_until_ready).

Functions: ``scene.distances`` (one configuration), ``asb_check`` (certified
and sampled, a batch of ``--batch`` random candidates) and ``sweep_joint``'s
cell kernel on a ``--grid`` grid (one joint: Experiment 1 limits and the first
joint of each scene). ``--groups`` adds ``scene.distances`` restricted to
each geom-type group of pairs, to find which kernel dominates compile time.

``--xla-flags`` adds flags to each measurement's ``XLA_FLAGS``, e.g. the
commands' ``--xla_cpu_use_fusion_emitters=false`` (``jaxsafe.cli.common``).

Examples::

  python benchmarks/bench_compile.py --out benchmarks/results/compile_cpu.json
  python benchmarks/bench_compile.py --xla-flags=--xla_cpu_use_fusion_emitters=false
  python benchmarks/bench_compile.py --only distances:cutterhead --groups
  python benchmarks/bench_compile.py --scenes cutterhead models/scene_mesh_clutter.xml \
      --functions distances asb_certified

``--scenes`` takes bundled names or MJCF paths (relative to the repository).
``--groups`` does not apply to scenes with mesh geoms (their pairs share one
kernel with per-pair hulls).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

FUNCTIONS = ("distances", "asb_certified", "asb_sampled", "sweep_joint")


def _timed_compile(fn, args, repeats=3):
  import jax
  t0 = time.perf_counter()
  lowered = jax.jit(fn).lower(*args)
  t1 = time.perf_counter()
  compiled = lowered.compile()
  t2 = time.perf_counter()
  jax.block_until_ready(compiled(*args))
  t3 = time.perf_counter()
  runs = []
  for _ in range(repeats):
    t = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    runs.append(time.perf_counter() - t)
  return {"trace_lower_s": t1 - t0, "compile_s": t2 - t1, "first_run_s": t3 - t2,
          "run_s": statistics.median(runs)}


def measure(function: str, scene_name: str, batch: int, grid: int, groups: bool) -> dict:
  """One measurement (run in its own process by :func:`main`)."""
  import jax
  jax.config.update("jax_enable_x64", True)
  jax.config.update("jax_enable_compilation_cache", False)
  import jax.numpy as jnp
  import numpy as np

  from jaxsafe import asb
  from jaxsafe.limits import JointLimits
  from jaxsafe.sweep import classify_joint_state

  out = {"function": function, "scene": scene_name, "loadavg_1min": os.getloadavg()[0]}
  if function == "sweep_joint":
    if scene_name == "experiment1":
      limits = JointLimits.create(-1.0, 1.0, 1.5, 2.0, names=["joint"])
    else:
      full = _load(scene_name).limits
      limits = JointLimits.create(float(full.q_min[0]), float(full.q_max[0]),
                                  float(full.v_max[0]), float(full.a_max[0]), names=["joint"])
    q = jnp.linspace(float(limits.q_min[0]) - 0.1, float(limits.q_max[0]) + 0.1, grid)
    v = jnp.linspace(float(limits.v_min[0]) * 1.1, float(limits.v_max[0]) * 1.1, grid)
    cell = lambda lim, qq, vv, dt: classify_joint_state(lim, qq, vv, dt)
    grid_fn = jax.vmap(jax.vmap(cell, (None, None, 0, None)), (None, 0, None, None))
    out.update(_timed_compile(grid_fn, (limits, q, v, jnp.float64(0.002))))
    out["grid"] = [grid, grid]
    return out
  scene = _load(scene_name)
  limits = scene.limits
  out["pairs"] = scene.num_pairs
  if function == "distances":
    q0 = jnp.asarray(np.clip(np.zeros(scene.n), limits.q_min, limits.q_max))
    out.update(_timed_compile(scene.distances, (q0,)))
    if groups:
      out["groups"] = _group_times(scene, q0)
    return out
  q, qdot = asb.random_candidates(scene, limits, batch, 0)
  q, qdot = jnp.asarray(q), jnp.asarray(qdot)
  mode = function.split("_")[1]
  num_steps = asb.stop_horizon_steps(limits, 0.002, 1.0) if mode == "sampled" else None
  fn = lambda lim, q, qd, dt: asb.asb_check(scene, lim, q, qd, dt, 1.0, None, mode=mode,
                                            num_steps=num_steps)
  out.update(_timed_compile(fn, (limits, q, qdot, jnp.float64(0.002))))
  out["batch"] = batch
  return out


def _load(scene_name):
  """A bundled scene by name, or any MJCF file by path (e.g. models/scene_mesh_clutter.xml)."""
  from jaxsafe.scene import Scene, load_bundled_scene
  if scene_name.endswith((".xml", ".urdf")):
    return Scene.from_mjcf(scene_name if os.path.isabs(scene_name)
                           else os.path.join(ROOT, scene_name))
  return load_bundled_scene(scene_name)


def _group_times(scene, q0):
  """Lower+compile of ``geom_distance`` vmapped over each (type_a, type_b) pair group."""
  import jax
  import jax.numpy as jnp
  import numpy as np
  from jaxsafe.distance.geometry import geom_distance
  m = scene.mj_model
  env_pos, env_mat = scene.kinematics_plan.env_pose
  gpos, gmat, *_ = scene.robot_kinematics(q0)
  res = []
  for ta, tb, idx in scene.pair_groups:
    ra, gb = scene.pair_robot_geom[idx], scene.pairs[idx, 1]
    args = (jnp.asarray(m.geom_size[scene.pairs[idx, 0]]), gpos[ra], gmat[ra],
            jnp.asarray(m.geom_size[gb]), jnp.asarray(env_pos[gb]), jnp.asarray(env_mat[gb]))
    kernel = jax.vmap(lambda sa, pa, ma, sb, pb, mb, ta=ta, tb=tb:
                      geom_distance(ta, sa, pa, ma, tb, sb, pb, mb))
    res.append({"types": [int(ta), int(tb)], "pairs": int(len(idx)),
                **_timed_compile(kernel, args, repeats=1)})
  return res


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--scenes", nargs="*", default=None,
                 help="bundled scene names or MJCF paths; default: all bundled scenes")
  p.add_argument("--functions", nargs="*", default=list(FUNCTIONS), choices=FUNCTIONS)
  p.add_argument("--batch", type=int, default=64, help="ASB candidates")
  p.add_argument("--grid", type=int, default=201, help="sweep_joint grid points per axis")
  p.add_argument("--groups", action="store_true", help="per geom-type group distance compiles")
  p.add_argument("--only", default=None, help=argparse.SUPPRESS)  # FUNCTION:SCENE, in-process
  p.add_argument("--timeout", type=float, default=900.0, help="seconds per measurement")
  p.add_argument("--xla-flags", default="", help="added to each measurement's XLA_FLAGS")
  p.add_argument("--out", default=None, help="JSON output path")
  args = p.parse_args(argv)

  if args.only:
    function, scene_name = args.only.split(":")
    print(json.dumps(measure(function, scene_name, args.batch, args.grid, args.groups)))
    return 0

  from jaxsafe.scene import BUNDLED_SCENES
  scenes = args.scenes or list(BUNDLED_SCENES)
  load_start = os.getloadavg()
  xla_flags = f"{os.environ.get('XLA_FLAGS', '')} {args.xla_flags}".strip()
  results = []
  for function in args.functions:
    for scene_name in (["experiment1"] + scenes[:1] if function == "sweep_joint" else scenes):
      cmd = [sys.executable, os.path.abspath(__file__), "--only", f"{function}:{scene_name}",
             "--batch", str(args.batch), "--grid", str(args.grid)] + (
                 ["--groups"] if args.groups else [])
      t0 = time.perf_counter()
      try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout,
                              env={**os.environ, "PYTHONPATH": ROOT, "XLA_FLAGS": xla_flags})
        line = [l for l in proc.stdout.splitlines() if l.startswith("{")]
        row = json.loads(line[-1]) if line else {
            "function": function, "scene": scene_name, "error": proc.stderr[-2000:]}
      except subprocess.TimeoutExpired:
        row = {"function": function, "scene": scene_name, "error": f"timeout {args.timeout} s"}
      row["process_s"] = time.perf_counter() - t0
      print(json.dumps(row), flush=True)
      results.append(row)
  report = {
      "results": results,
      "xla_flags": xla_flags,
      "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                  "loadavg_start": load_start, "loadavg_end": os.getloadavg()},
      "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
  }
  if args.out:
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
      json.dump(report, f, indent=2)
  return 0


if __name__ == "__main__":
  sys.exit(main())
