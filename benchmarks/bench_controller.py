"""Benchmark of the safe reactive controller (jaxsafe.controller), JSON out.

1. Latency of ONE step of Algorithm 2 (``--latency-modes``: also other modes)
   (6 DOF arm, cutter-head scene, float64,
   ``jax.jit``, one robot): compile time apart (``lower().compile()``), then
   median and 99th percentile of ``--latency-steps`` calls along a closed loop
   in exact execution (desired site velocity toward the cutter head, so the
   F_O rows, the SAT rows and ASB take-overs all occur), ``block_until_ready``
   after each call. Configuration: experiment 2's limits (±1 rad, 1.5 rad/s,
   1.0 rad/s^2, e_j = 0.1 rad, e_c = 0.1 m), ASB1 at full deceleration, ASB2
   with alpha = 0.9, SAT on (d_i = 0.2 m, d_s = 0.12 m: experiment 3's distances
   above its e_c, 0.1 m and 0.02 m, kept above this e_c), certified checks.
   Every ``--motion-bounds`` controller is timed on the same states (the loop
   follows the first one's commands), with its ASB evaluations and take-overs.
2. The batched safety filter: ``filter_batch`` over B robots (joint-velocity
   commands from a random policy, same scene and limits) inside a rollout of
   ``--rollout-steps`` periods (``lax.scan``), the environment stepped with
   plain ``mjx.step`` (gravity off, contacts off, timestep = dt, qvel set to
   the command: semi-implicit Euler is then exact execution). Control steps
   per second ``B * T / run time`` (median of ``--repeats``), and the cost of
   safety: run time with the filter / run time of the same rollout without
   it (the policy's command straight into ``mjx.step``).

  JAX_PLATFORMS=cpu python benchmarks/bench_controller.py --out ctrl_cpu.json
  JAX_PLATFORMS=cpu python benchmarks/bench_controller.py --batches 64 256 --rollout-steps 2 \\
      --repeats 2 --out ctrl_cpu_small.json                       # small CPU run
  python benchmarks/bench_controller.py --batches 4096 65536 --out ctrl_gpu.json   # GPU
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

jax.config.update("jax_enable_x64", True)

# jaxsafe before mujoco.mjx: it silences mjx's "Failed to import warp" lines
import jaxsafe  # noqa: E402, F401
import mujoco  # noqa: E402
from mujoco import mjx  # noqa: E402
from jaxsafe.controller import ControllerConfig, filter_batch, make_controller  # noqa: E402
from jaxsafe.limits import JointLimits  # noqa: E402
from jaxsafe.scene import load_bundled_scene  # noqa: E402
from jaxsafe.scene.kinematics import cast_floats  # noqa: E402

DT = 0.004  # experiment 2's control period [s]
Q0 = np.array([0.0, 0.2, 0.5, 0.0, 0.5, 0.0])  # experiment 2's start [rad]


def setup(mode, task, motion_bound=ControllerConfig.motion_bound):
  scene = load_bundled_scene("cutterhead")
  limits = JointLimits.create([-1.0] * scene.n, 1.0, 1.5, 1.0, envelope=0.1,
                              names=scene.joint_names)
  config = ControllerConfig(mode=mode, dt=DT, task=task, clearance=0.1, stop_alpha=1.0,
                            alpha=0.9, smooth_avoidance=(mode == "alg2"),
                            influence_distance=0.2, security_distance=0.12,
                            damping=1e-2 if task == "site" else 1e-6,
                            motion_bound=motion_bound)
  return scene, limits, make_controller(scene, limits, config)


def compiled(fn, *args):
  t0 = time.perf_counter()
  lowered = jax.jit(fn).lower(*args)
  t1 = time.perf_counter()
  exe = lowered.compile()
  return exe, t1 - t0, time.perf_counter() - t1


def bench_latency(mode, steps, motion_bounds=("directional",)):
  """One closed loop driven by the first motion bound's controller; every bound's
  step is timed on the same states (side by side, same process)."""
  ctrls = {mb: setup(mode, "site", mb) for mb in motion_bounds}
  scene = ctrls[motion_bounds[0]][0]
  q = jnp.asarray(Q0)
  qdot = jnp.zeros_like(q)
  desired = jnp.asarray([0.4, 0.0, 0.1])  # toward the cutter head [m/s]
  state = ctrls[motion_bounds[0]][2].init(q, qdot)
  exe = {mb: compiled(c[2].step, state, q, qdot, desired) for mb, c in ctrls.items()}
  times = {mb: [] for mb in motion_bounds}
  evals = {mb: [] for mb in motion_bounds}
  takeovers = {mb: 0 for mb in motion_bounds}
  not_ok = 0
  for _ in tqdm(range(steps), desc=f"latency {mode}"):
    out = {}
    for mb in motion_bounds:
      t0 = time.perf_counter()
      command, new_state = exe[mb][0](state, q, qdot, desired)
      command.block_until_ready()
      times[mb].append(time.perf_counter() - t0)
      evals[mb].append(int(new_state.info.asb_evaluations))
      takeovers[mb] += int(new_state.info.asb_took_over)
      out[mb] = (command, new_state)
    command, state = out[motion_bounds[0]]
    not_ok += int(state.info.reason != 0)
    q, qdot = q + DT * command, command  # exact execution (Sect. 2)
  result = {"mode": mode, "scene": "cutterhead", "n": scene.n, "dtype": "float64",
            "driven_by": motion_bounds[0], "steps_not_ok": not_ok,
            "final_q": np.asarray(q).tolist(), "by_motion_bound": {}}
  for mb in motion_bounds:
    t = np.asarray(times[mb][1:]) * 1e3  # first call after compile apart
    result["by_motion_bound"][mb] = {
        "lower_s": exe[mb][1], "compile_s": exe[mb][2], "steps": len(t),
        "median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
        "min_ms": float(t.min()), "max_ms": float(t.max()),
        "first_call_ms": times[mb][0] * 1e3, "asb_takeovers": takeovers[mb],
        "asb_evaluations_mean": float(np.mean(evals[mb])),
        "asb_evaluations_max": int(np.max(evals[mb]))}
  # the driving bound's figures at the top level (as before)
  result.update(result["by_motion_bound"][motion_bounds[0]])
  return result


def physics_model(scene):
  """The scene's model for a plain ``mjx.step``: exact execution of a velocity command."""
  m = copy.copy(scene.mj_model)
  m.opt.timestep = DT
  m.opt.gravity[:] = 0.0
  m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
  m.dof_damping[:] = 0.0
  m.dof_armature[:] = 0.0
  m.geom_contype[:] = 0
  m.geom_conaffinity[:] = 0
  return cast_floats(mjx.put_model(m), jnp.float64)


def rollout_fn(scene, limits, ctrl, steps, with_filter):
  mx = physics_model(scene)
  qpos_adr = jnp.asarray(scene.qpos_adr)
  dof_adr = jnp.asarray(scene.mj_model.jnt_dofadr[scene.joint_ids])
  v = jnp.asarray(limits.v_max)
  step_all = filter_batch(ctrl)
  env_step = jax.vmap(lambda d, cmd: mjx.step(mx, d.replace(qvel=d.qvel.at[dof_adr].set(cmd))))

  def run(data, states, key):
    def body(carry, k):
      data, states = carry
      q = data.qpos[:, qpos_adr]
      qdot = data.qvel[:, dof_adr]
      # a random policy (uniform in twice the velocity box: it must be filtered)
      desired = 2.0 * v * jax.random.uniform(jax.random.fold_in(key, k), q.shape, q.dtype, -1, 1)
      if with_filter:
        command, states = step_all(states, q, qdot, desired)
      else:
        command = desired
      return (env_step(data, command), states), jnp.sum(states.info.sent_stop)

    (data, states), stops = jax.lax.scan(body, (data, states), jnp.arange(steps))
    return data.qpos, jnp.sum(stops)

  return run, mx


def bench_filter(mode, batch, steps, repeats, trace=False):
  scene, limits, ctrl = setup(mode, "joint")
  run, mx = rollout_fn(scene, limits, ctrl, steps, True)
  run_plain, _ = rollout_fn(scene, limits, ctrl, steps, False)
  rng = np.random.default_rng(0)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  # starts at rest around experiment 2's start (clear of the cutter head)
  q0 = np.clip(Q0 + rng.uniform(-0.2, 0.2, (batch, scene.n)), lo, hi)
  qpos = np.tile(scene.mj_model.qpos0, (batch, 1))
  qpos[:, np.asarray(scene.qpos_adr)] = q0
  d0 = mjx.make_data(mx)
  data = jax.vmap(lambda p: d0.replace(qpos=jnp.asarray(p)))(jnp.asarray(qpos))
  states = jax.vmap(ctrl.init)(jnp.asarray(q0), jnp.zeros((batch, scene.n)))
  key = jax.random.PRNGKey(0)
  out = {"mode": mode, "batch": batch, "rollout_steps": steps, "repeats": repeats}
  for name, fn in (("filter", run), ("plain", run_plain)):
    exe, lower_s, compile_s = compiled(fn, data, states, key)
    jax.block_until_ready(exe(data, states, key))  # warm-up
    ts = []
    for _ in tqdm(range(repeats), desc=f"{name} B={batch}"):
      t0 = time.perf_counter()
      _, stops = jax.block_until_ready(exe(data, states, key))
      ts.append(time.perf_counter() - t0)
    t = float(np.median(ts))
    out[name] = {"lower_s": lower_s, "compile_s": compile_s, "run_s": t, "runs_s": ts,
                 "control_steps_per_s": batch * steps / t, "stops_sent": int(stops)}
    if trace:
      from gpu_trace import count_device_activity, hlo_counts, kernel_table, peak_bandwidth
      activity = count_device_activity(lambda: exe(data, states, key), repeats=1)
      out[name]["kernels"] = kernel_table(
          activity, exe, peak_bytes_per_s=peak_bandwidth(jax.devices()[0].device_kind))
      activity.pop("per_kernel", None)
      out[name]["trace"] = activity
      out[name]["hlo"] = hlo_counts(exe)
    print(name, json.dumps(out[name]), flush=True)
  out["cost_of_safety_ratio"] = out["filter"]["run_s"] / out["plain"]["run_s"]
  return out


def main():
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--mode", default="alg2", choices=("naive", "compatible", "alg1", "alg2"),
                 help="mode of the batched filter")
  p.add_argument("--latency-steps", type=int, default=1000)
  p.add_argument("--latency-modes", nargs="+", default=["alg2"],
                 choices=("naive", "compatible", "alg1", "alg2"),
                 help="modes whose one-step latency is measured (the issue's is alg2; "
                 "compatible and alg1 show what the QP part and ASB1 cost)")
  p.add_argument("--motion-bounds", nargs="+", default=["directional", "local"],
                 choices=("directional", "local", "global"),
                 help="certified ASB motion bounds timed on the same states (the first drives "
                      "the loop)")
  p.add_argument("--batches", type=int, nargs="*", default=[4096, 65536])
  p.add_argument("--rollout-steps", type=int, default=10)
  p.add_argument("--repeats", type=int, default=5)
  p.add_argument("--skip-latency", action="store_true")
  p.add_argument("--trace", action="store_true",
                 help="per batch and rollout: kernels, copies, busy time and the costliest "
                      "kernels with their bytes (benchmarks/gpu_trace.py)")
  p.add_argument("--out", default="bench_controller.json")
  args = p.parse_args()
  dev = jax.devices()[0]
  result = {"platform": platform.platform(), "machine": platform.machine(),
            "jax": jax.__version__, "mujoco": mujoco.__version__, "device": str(dev),
            "device_kind": getattr(dev, "device_kind", ""), "dt_s": DT, "args": vars(args)}

  def save():
    with open(args.out, "w") as f:
      json.dump(result, f, indent=2)

  if not args.skip_latency:
    result["latency_by_mode"] = {}
    for mode in args.latency_modes:
      result["latency_by_mode"][mode] = bench_latency(mode, args.latency_steps,
                                                      tuple(args.motion_bounds))
      print(json.dumps(result["latency_by_mode"][mode], indent=2))
      save()
    result["latency"] = result["latency_by_mode"][args.latency_modes[0]]
    save()
  result["filter"] = []
  for b in args.batches:
    result["filter"].append(bench_filter(args.mode, b, args.rollout_steps, args.repeats,
                                         args.trace))
    print(json.dumps(result["filter"][-1], indent=2))
    save()
  save()


if __name__ == "__main__":
  main()
