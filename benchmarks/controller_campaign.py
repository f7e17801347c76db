"""The 10^6-control-step safety campaign of Algorithms 1 and 2 (issue 13), JSON out.

Batched closed loops in exact execution (``closed_loop_batch``), joint-velocity
commands from a policy to guard: random (uniform, 3x the velocity limit) or
adversarial (a constant 3x push), a NaN at one random step of each episode,
random viable starts (:func:`jaxsafe.paper.campaign.viable_starts`).
Counts per mode (:func:`jaxsafe.paper.campaign.campaign_counts`):
joint-limit violations, executed segments (and their stops) not certified
clear of e_c by the continuous-time ASB check, and steps not OK that sent
anything but the stop (32). The naive mode runs in the same harness and must
violate (else the harness could not fail).

  python benchmarks/controller_campaign.py --out campaign.json
      # alg1 + alg2: 2 x 4 chunks x 256 episodes x 500 steps = 1,024,000 control steps
  python benchmarks/controller_campaign.py --episodes 16 --steps 100 --chunks 1   # quick
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

jax.config.update("jax_enable_x64", True)

from jaxsafe.controller import ControllerConfig, closed_loop_batch, make_controller  # noqa: E402
from jaxsafe.paper.campaign import (campaign_command, campaign_counts,  # noqa: E402
                                         campaign_params, make_segment_certifier, viable_starts)
from jaxsafe.limits import JointLimits  # noqa: E402
from jaxsafe.scene import load_bundled_scene  # noqa: E402

JOINTS = ("j2_shoulder", "j3_elbow", "j5_pitch")


def setup(scene_name):
  if scene_name == "plane":
    scene = load_bundled_scene("plane", joints=JOINTS)
    limits = JointLimits.create(scene.limits.q_min, scene.limits.q_max, 1.5, 1.0, envelope=0.1,
                                names=scene.joint_names)
    return scene, limits, 0.05
  scene = load_bundled_scene("cutterhead")
  limits = JointLimits.create([-1.0] * scene.n, 1.0, 1.5, 1.0, envelope=0.1,
                              names=scene.joint_names)
  return scene, limits, 0.1


def run_mode(mode, scene, limits, clearance, args, chunks):
  config = ControllerConfig(mode=mode, dt=args.dt, task="joint", clearance=clearance,
                            damping=1e-6, smooth_avoidance=(mode == "alg2"), alpha=0.9)
  controller = make_controller(scene, limits, config)
  v_max = float(np.asarray(limits.v_max)[0])
  command = lambda k, q, qdot, p: campaign_command(k, q, qdot, p, v_max)
  run = jax.jit(lambda q0, p: closed_loop_batch(controller, q0, jnp.zeros_like(q0), command,
                                                args.steps, p))
  certify = None if args.no_certify else make_segment_certifier(scene, limits, args.dt,
                                                                clearance)
  total, times = {}, {"loop_s": 0.0, "certify_s": 0.0, "first_chunk_s": None}
  for c in tqdm(range(chunks), desc=mode):
    seed = args.seed + 1000 * c
    q0 = viable_starts(scene, limits, clearance, args.episodes, seed=seed)
    params = campaign_params(scene.n, args.episodes, args.steps, seed=seed)
    t0 = time.perf_counter()
    trace = jax.block_until_ready(run(jnp.asarray(q0), params))
    t1 = time.perf_counter()
    counts = campaign_counts(limits, trace, params, args.dt,
                             certify if mode != "naive" else None)
    t2 = time.perf_counter()
    if c == 0:
      times["first_chunk_s"] = t2 - t0  # includes the compiles
    else:
      times["loop_s"] += t1 - t0
      times["certify_s"] += t2 - t1
    for k, v in counts.items():
      if v is None:
        total[k] = None
      elif k.startswith("max_"):
        total[k] = max(total.get(k, 0.0), v)
      else:
        total[k] = total.get(k, 0) + v
  total.update(times)
  if chunks > 1:
    total["control_steps_per_s_after_compile"] = (
        (chunks - 1) * args.episodes * args.steps / max(times["loop_s"], 1e-9))
  return total


def main():
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--scene", default="plane", choices=("plane", "cutterhead"))
  p.add_argument("--modes", nargs="*", default=["alg1", "alg2"])
  p.add_argument("--episodes", type=int, default=256, help="episodes per chunk (one compile)")
  p.add_argument("--steps", type=int, default=500, help="control steps per episode")
  p.add_argument("--chunks", type=int, default=4, help="chunks per mode (new starts, seeds)")
  p.add_argument("--naive-chunks", type=int, default=1, help="chunks of the naive mode (0: skip)")
  p.add_argument("--dt", type=float, default=0.01)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--no-certify", action="store_true", help="skip the certified segment check")
  p.add_argument("--out", default="controller_campaign.json")
  args = p.parse_args()
  scene, limits, clearance = setup(args.scene)
  result = {"platform": platform.platform(), "device": str(jax.devices()[0]),
            "jax": jax.__version__, "args": vars(args), "clearance_m": clearance, "modes": {}}

  def save():
    with open(args.out, "w") as f:
      json.dump(result, f, indent=2)

  for mode in args.modes:
    result["modes"][mode] = run_mode(mode, scene, limits, clearance, args, args.chunks)
    print(mode, json.dumps(result["modes"][mode]))
    save()
  if args.naive_chunks:
    result["modes"]["naive"] = run_mode("naive", scene, limits, clearance, args,
                                        args.naive_chunks)
    print("naive", json.dumps(result["modes"]["naive"]))
  safe = [result["modes"][m] for m in args.modes if m != "naive"]
  result["totals"] = {
      "control_steps": sum(m["steps"] for m in safe),
      "joint_limit_violations": sum(m["joint_limit_violations"] for m in safe),
      "uncertified_segments": (None if args.no_certify
                               else sum(m["uncertified_segments"] for m in safe)),
      "not_ok_not_stop": sum(m["not_ok_not_stop"] for m in safe),
      "unsolved_qp": sum(m["unsolved_qp"] for m in safe),
      "naive_joint_limit_violations": result["modes"].get("naive", {}).get(
          "joint_limit_violations"),
  }
  print(json.dumps(result["totals"], indent=2))
  save()


if __name__ == "__main__":
  main()
