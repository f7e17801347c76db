"""Benchmark of the batched ASB check (jaxsafe.asb) against the baselines a user would write.

Measures, for the 6-DOF arm in the cutter-head scene (stops up to 1.5 s at
dt = 2 ms with the model's limits):

* jaxsafe certified mode: candidate states per second and distance
  evaluations per second at each batch size (compile time reported apart);
* baseline 1, MuJoCo C in a Python loop: mj_kinematics + mj_geomDistance for
  every pair at every control sample of the stop;
* baseline 2, plain MJX: vmap over candidates, lax.scan over the samples,
  mjx.kinematics + mjx.collision (geom margins raised so contacts carry the
  distances of all pairs).

Optionally (``--validate N``) the verdicts of N random candidates are compared
with the C reference loop (sampled mode must agree exactly; certified "safe"
must never be a reference "not safe").

Examples::

  python benchmarks/bench_asb.py --out benchmarks/results/asb_cpu.json          # small, CPU
  python benchmarks/bench_asb.py --full --out asb_cpu_full.json                 # B = 1k, 10k, 100k
  python benchmarks/bench_asb.py --gpu --out asb_gpu.json                       # GPU sizes, ~3 min
  python benchmarks/bench_asb.py --validate 10000 --batches 1000 --out val.json # 10^4 agreement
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
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def _median_time(fn, repeats):
  import jax
  times = []
  out = None
  for _ in range(repeats):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    times.append(time.perf_counter() - t0)
  return statistics.median(times), times, out


def c_loop_baseline(scene, limits, q, qdot, dt, clearance):
  """Baseline 1: MuJoCo C, per candidate, per sample, every pair."""
  import mujoco
  from tqdm import tqdm
  m = scene.mj_model
  d = mujoco.MjData(m)
  a_min, a_max = np.asarray(limits.a_min), np.asarray(limits.a_max)
  samples = 0
  safe = []
  t0 = time.perf_counter()
  for i in tqdm(range(len(q)), desc="C loop", leave=False):
    qk, v = q[i].copy(), qdot[i].copy()
    ok = True
    while True:
      d.qpos[scene.qpos_adr] = qk
      mujoco.mj_kinematics(m, d)
      samples += 1
      for a, b in scene.pairs:
        if mujoco.mj_geomDistance(m, d, a, b, 10.0, None) < clearance:
          ok = False
      if not np.any(v != 0):
        break
      v = np.where(v >= -a_min * dt, v + a_min * dt,
                   np.where(v <= -a_max * dt, v + a_max * dt, 0.0))
      qk = qk + dt * v
    safe.append(ok)
  elapsed = time.perf_counter() - t0
  return dict(candidates=len(q), state_samples=samples, seconds=elapsed,
              state_samples_per_s=samples / elapsed, candidates_per_s=len(q) / elapsed,
              pair_distances_per_s=samples * len(scene.pairs) / elapsed)


def mjx_baseline(scene, limits, q, qdot, dt, clearance, num_steps, repeats):
  """Baseline 2: plain MJX (vmap candidates, scan samples, kinematics + collision)."""
  import jax
  import jax.numpy as jnp
  import mujoco
  from mujoco import mjx
  from jaxsafe import deceleration
  m = scene.mj_model.__copy__()
  m.geom_margin[:] = 10.0  # every pair within margin: contacts carry its distance
  mx = mjx.put_model(m)
  d0 = mjx.make_data(mx)
  adr = jnp.asarray(scene.qpos_adr)
  qpos0 = jnp.asarray(m.qpos0)

  def one(qi, vi):
    def step(carry, k):
      qk, _ = deceleration.stop_state(limits, qi, vi, dt, k)
      d = d0.replace(qpos=qpos0.at[adr].set(qk))
      d = mjx.kinematics(mx, d)
      d = mjx.collision(mx, d)
      return jnp.minimum(carry, jnp.min(d._impl.contact.dist)), None
    dmin, _ = jax.lax.scan(step, jnp.inf, jnp.arange(num_steps + 1))
    return dmin >= clearance

  fn = jax.jit(jax.vmap(one))
  t0 = time.perf_counter()
  compiled = fn.lower(q, qdot).compile()
  compile_s = time.perf_counter() - t0
  run_s, times, safe = _median_time(lambda: compiled(q, qdot), repeats)
  samples = len(q) * (num_steps + 1)
  return dict(candidates=len(q), num_steps=num_steps, compile_s=compile_s, run_s=run_s,
              times=times, state_samples_per_s=samples / run_s,
              candidates_per_s=len(q) / run_s, safe_fraction=float(np.mean(safe)))


def flops_per_evaluation(scene, limits, dt, alpha, clearance, exact_per_group, batch=256,
                         bound="local"):
  """XLA's flop count of ONE certifier step (a distance evaluation plus the
  next-interval search), per candidate: from the compiled step over a batch."""
  import jax
  import jax.numpy as jnp
  from jaxsafe import asb
  from jaxsafe.asb import certified, verdict
  q, qdot = asb.random_candidates(scene, limits, batch, 0)
  ctx = jax.vmap(lambda a, b: verdict.prepare_candidate(scene, limits, a, b, dt, alpha,
                                                        clearance, None))(
      jnp.asarray(q, limits.dtype), jnp.asarray(qdot, limits.dtype))
  cert = certified.Certifier(scene, limits, 1.0, exact_per_group, bound=bound)
  st = jax.vmap(cert.init)(ctx)
  try:
    cost = jax.jit(jax.vmap(cert.step)).lower(ctx, st).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return float(cost["flops"]) / batch
  except Exception:  # cost analysis is not offered by every backend
    return None


def _known_peak_tflops(device):
  kind = getattr(device, "device_kind", "")
  # dense fp32 (non-tensor-core) peaks of the SXM parts
  for name, tflops in (("H100", 66.9), ("H200", 66.9), ("A100", 19.5)):
    if name in kind:
      return tflops
  return None


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--scene", default="cutterhead")
  p.add_argument("--batches", type=int, nargs="*", default=[1000],
                 help="batch sizes for jaxsafe (default 1000; --full: 1k 10k 100k)")
  p.add_argument("--full", action="store_true", help="B = 1000, 10000, 100000")
  p.add_argument("--gpu", action="store_true",
                 help="GPU run (~3 min): B = 1k, 10k, 100k, float32, 5 repeats "
                      "(add --batches 1000000 for 1M)")
  p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
  p.add_argument("--dt", type=float, default=0.002, help="control period [s]")
  p.add_argument("--alpha", type=float, default=1.0)
  p.add_argument("--decel-scale", type=float, default=1.0,
                 help="multiply the model's accelerations (shorter stops)")
  p.add_argument("--budget", type=int, default=48)
  p.add_argument("--slots", type=int, nargs="*", default=[0],
                 help="candidates evaluated at once; 0 = jaxsafe.asb.default_slots "
                      "(several values: one run per value)")
  p.add_argument("--exact-per-group", type=int, default=2)
  p.add_argument("--motion-bound", choices=("local", "directional", "global"), default="local",
                 help="certified mode's motion bound (asb_check's motion_bound)")
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--speed-fraction", type=float, default=1.0,
                 help="candidate speeds uniform in fraction * [v_min, v_max]")
  p.add_argument("--c-candidates", type=int, default=10, help="candidates for the C loop")
  p.add_argument("--mjx-candidates", type=int, default=8, help="candidates for plain MJX")
  p.add_argument("--skip-baselines", action="store_true")
  p.add_argument("--validate", type=int, default=0,
                 help="compare N candidates with the C reference loop")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--peak-tflops", type=float, default=0.0,
                 help="device's fp32 peak for the fraction-of-peak column "
                      "(default: known value for H100 / H200, else none)")
  p.add_argument("--trace", action="store_true",
                 help="per batch: kernels, copies and device busy time of one call "
                      "(jax.profiler trace, benchmarks/gpu_trace.py) and the compiled "
                      "program's while loops and fusions")
  p.add_argument("--out", default=None, help="JSON output path")
  args = p.parse_args(argv)
  if args.full:
    args.batches = [1000, 10000, 100000]
  if args.gpu:
    if args.batches == [1000]:
      args.batches = [1000, 10000, 100000]
    args.repeats = max(args.repeats, 5)
    args.dtype = "float32"

  import jax
  if args.dtype == "float64":
    jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
  from tqdm import tqdm
  from jaxsafe import asb
  from jaxsafe.scene import BUNDLED_SCENES, Scene, load_bundled_scene

  scene = (load_bundled_scene(args.scene) if args.scene in BUNDLED_SCENES
           else Scene.from_mjcf(args.scene))
  dtype = jnp.float32 if args.dtype == "float32" else jnp.float64
  limits = scene.limits.astype(dtype)
  limits = limits.replace(a_min=limits.a_min * args.decel_scale,
                          a_max=limits.a_max * args.decel_scale)
  clearance = scene.clearance
  num_steps = asb.stop_horizon_steps(limits, args.dt, args.alpha)
  report = dict(
      scene=args.scene, pairs=scene.num_pairs, joints=scene.n, dt=args.dt, alpha=args.alpha,
      clearance=clearance, dtype=args.dtype, decel_scale=args.decel_scale, max_stop_time_s=num_steps * args.dt,
      samples_per_stop_max=num_steps + 1, budget=args.budget, motion_bound=args.motion_bound,
      device=str(jax.devices()[0]), platform=platform.platform(),
      cpu_count=os.cpu_count(), jax=jax.__version__, results=[])

  report["flops_per_evaluation"] = flops_per_evaluation(scene, limits, args.dt, args.alpha,
                                                        clearance, args.exact_per_group,
                                                        bound=args.motion_bound)
  peak = args.peak_tflops if args.peak_tflops else _known_peak_tflops(jax.devices()[0])
  report["peak_tflops_fp32"] = peak
  runs = [(B, s) for B in args.batches for s in args.slots]
  for B, slots in tqdm(runs, desc="jaxsafe batches"):
    slots = asb.default_slots(B) if slots <= 0 else min(slots, B)
    check = jax.jit(functools.partial(asb.asb_check, scene, budget=args.budget, slots=slots,
                                      exact_per_group=args.exact_per_group,
                                      motion_bound=args.motion_bound))
    q, qdot = asb.random_candidates(scene, limits, B, args.seed, args.speed_fraction)
    qj, vj = jnp.asarray(q, dtype), jnp.asarray(qdot, dtype)
    t0 = time.perf_counter()
    compiled = check.lower(limits, qj, vj, args.dt, args.alpha, clearance).compile()
    compile_s = time.perf_counter() - t0
    run_s, times, res = _median_time(
        lambda: compiled(limits, qj, vj, args.dt, args.alpha, clearance), args.repeats)
    summ = asb.summarize_results(res)
    ev = int(np.asarray(res.evaluations).sum())
    report["results"].append(dict(
        batch=B, slots=slots, compile_s=compile_s, run_s=run_s, times=times,
        candidates_per_s=B / run_s, distance_evaluations_per_s=ev / run_s,
        pair_distances_per_s=ev * scene.num_pairs / run_s,
        evaluations_mean=summ["evaluations_mean"], evaluations_max=summ["evaluations_max"],
        reasons=summ["reasons"], safe_fraction=summ["safe"] / B,
        undecided_fraction=summ["reasons"].get("undecided", 0) / B))
    if report["flops_per_evaluation"] and peak:
      achieved = ev * report["flops_per_evaluation"] / run_s / 1e12
      report["results"][-1].update(achieved_tflops=achieved, fraction_of_peak=achieved / peak)
    if args.trace:
      from gpu_trace import count_device_activity, hlo_counts, kernel_table, peak_bandwidth
      activity = count_device_activity(
          lambda: compiled(limits, qj, vj, args.dt, args.alpha, clearance), repeats=2)
      report["results"][-1]["kernels"] = kernel_table(
          activity, compiled, peak_bytes_per_s=peak_bandwidth(jax.devices()[0].device_kind))
      activity.pop("per_kernel", None)
      report["results"][-1]["trace"] = activity
      report["results"][-1]["hlo"] = hlo_counts(compiled)
    print(json.dumps(report["results"][-1]), flush=True)
    _write(args.out, report)       # after every batch: a run cut short keeps what it measured

  if not args.skip_baselines:
    q, qdot = asb.random_candidates(scene, limits, max(args.c_candidates, args.mjx_candidates),
                                    args.seed + 1, args.speed_fraction)
    report["baseline_c_loop"] = c_loop_baseline(
        scene, limits, q[:args.c_candidates], qdot[:args.c_candidates], args.dt, clearance)
    print("C loop:", json.dumps(report["baseline_c_loop"]), flush=True)
    try:
      report["baseline_mjx"] = mjx_baseline(
          scene, limits, jnp.asarray(q[:args.mjx_candidates], dtype),
          jnp.asarray(qdot[:args.mjx_candidates], dtype), args.dt, clearance, num_steps,
          args.repeats)
      print("plain MJX:", json.dumps({k: v for k, v in report["baseline_mjx"].items()
                                      if k != "times"}), flush=True)
    except Exception as e:  # report, do not hide
      report["baseline_mjx"] = dict(error=repr(e))
      print("plain MJX failed:", repr(e), flush=True)
    for r in report["results"]:
      for base in ("baseline_c_loop", "baseline_mjx"):
        if "candidates_per_s" in report.get(base, {}):
          r[f"speedup_vs_{base[9:]}"] = r["candidates_per_s"] / report[base]["candidates_per_s"]

  if args.validate:
    report["validation"] = validate(scene, limits, args.validate, args.dt, args.seed + 2,
                                    args.budget, args.exact_per_group)
    print("validation:", json.dumps(report["validation"]), flush=True)

  _write(args.out, report)
  return report


def _write(path, report):
  if path:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
      json.dump(report, f, indent=2)


def validate(scene, limits, count, dt, seed, budget, exact_per_group, chunk=1000):
  """Verdicts vs the MuJoCo C reference loop on ``count`` candidates."""
  import jax
  import jax.numpy as jnp
  from tqdm import tqdm
  from jaxsafe import asb
  sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
  from test_asb import _mj_reference  # the reference of the test suite
  q, qdot = asb.random_candidates(scene, limits, count, seed)
  num_steps = asb.stop_horizon_steps(limits, dt)
  cert = jax.jit(functools.partial(asb.asb_check, scene, budget=budget,
                                   exact_per_group=exact_per_group))
  samp = jax.jit(functools.partial(asb.asb_check, scene, mode="sampled", num_steps=num_steps,
                                   exact_per_group=exact_per_group))
  c_safe, s_safe, ref_safe, c_reason = [], [], [], []
  for i in tqdm(range(0, count, chunk), desc="validate"):
    qq, vv = jnp.asarray(q[i:i + chunk], limits.dtype), jnp.asarray(qdot[i:i + chunk], limits.dtype)
    rc = cert(limits, qq, vv, dt)
    rs = samp(limits, qq, vv, dt)
    ref = _mj_reference(scene, limits, q[i:i + chunk], qdot[i:i + chunk], dt, scene.clearance)
    c_safe += list(np.asarray(rc.safe))
    s_safe += list(np.asarray(rs.safe))
    c_reason += list(np.asarray(rc.reason))
    ref_safe += [r[0] for r in ref]
  c_safe, s_safe, ref_safe = map(np.asarray, (c_safe, s_safe, ref_safe))
  c_reason = np.asarray(c_reason)
  return dict(
      candidates=count, reference_safe=int(ref_safe.sum()),
      sampled_disagreements=int((s_safe != ref_safe).sum()),
      certified_safe_but_reference_unsafe=int((c_safe & ~ref_safe).sum()),
      certified_unsafe_reference_safe=int((~c_safe & ref_safe).sum()),
      of_which_undecided=int((~c_safe & ref_safe & (c_reason == 7)).sum()),
      of_which_between_sample_collision=int((~c_safe & ref_safe & (c_reason == 6)).sum()))


if __name__ == "__main__":
  main()
