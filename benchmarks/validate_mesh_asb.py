"""Certified ASB on the bundled 7-DOF mesh arm against a dense MuJoCo C rollout of each stop.

Random candidates (``asb.random_candidates``) in ``models/scene_mesh_clutter.xml``;
the reference is tests/test_asb.py's ``_mj_reference`` (mj_kinematics +
mj_geomDistance at every control step of an independently iterated stop).
Prints one JSON line: compile + first run, run time of the jitted check, the
reference's time, verdict counts, "safe" verdicts the reference refutes (must
be 0) and the undecided count.

  python benchmarks/validate_mesh_asb.py --batch 1024 --dt 0.01
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--batch", type=int, default=256, help="candidates")
  p.add_argument("--dt", type=float, default=0.01, help="control period [s]")
  p.add_argument("--seed", type=int, default=0)
  args = p.parse_args(argv)
  import jax
  jax.config.update("jax_enable_x64", True)
  import jax.numpy as jnp
  import numpy as np

  from jaxsafe import asb
  from jaxsafe.scene import Scene, models_dir
  from test_asb import _mj_reference

  scene = Scene.from_mjcf(os.path.join(models_dir(), "scene_mesh_clutter.xml"))
  lim = scene.limits.astype(jnp.float64)
  q, qd = asb.random_candidates(scene, lim, args.batch, args.seed)
  check = jax.jit(functools.partial(asb.asb_check, scene))
  t = time.perf_counter()
  r = jax.block_until_ready(check(lim, jnp.asarray(q), jnp.asarray(qd), args.dt))
  first = time.perf_counter() - t
  t = time.perf_counter()
  r = jax.block_until_ready(check(lim, jnp.asarray(q), jnp.asarray(qd), args.dt))
  run = time.perf_counter() - t
  safe, reason = np.asarray(r.safe), np.asarray(r.reason)
  t = time.perf_counter()
  ref = _mj_reference(scene, lim, np.asarray(q), np.asarray(qd), args.dt, scene.clearance)
  ref_s = time.perf_counter() - t
  ref_safe = np.array([x[0] for x in ref])
  print(json.dumps(dict(
      batch=args.batch, dt=args.dt, pairs=scene.num_pairs, compile_and_first_run_s=first,
      run_s=run, reference_s=ref_s, safe=int(safe.sum()), reference_safe=int(ref_safe.sum()),
      refuted_safe=int(np.sum(safe & ~ref_safe)), undecided=int(np.sum(reason == asb.Reason.UNDECIDED)),
      reasons={asb.Reason(k).name: int(c) for k, c in enumerate(np.bincount(reason, minlength=10))
               if c})))
  return 0 if not np.any(safe & ~ref_safe) else 1


if __name__ == "__main__":
  sys.exit(main())
