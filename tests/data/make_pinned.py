"""Regenerates tests/data/pinned.npz: results of jaxsafe pinned before a refactor.

Run from the repository root: ``python tests/data/make_pinned.py`` (all groups)
or ``python tests/data/make_pinned.py qp`` (one group, the others kept). The arrays
are compared bitwise by tests/test_pinned.py, so a change that alters any
verdict, distance, QP solution or sweep label must say why and regenerate them.
Each entry is computed through the public API only.
"""

import os
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsafe  # noqa: E402

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "pinned.npz")


def states(limits, batch, seed, speed=1.0, pad=0.0):
  rng = np.random.default_rng(seed)
  lo, hi = (np.asarray(x) for x in limits.controller_position_limits())
  span = hi - lo
  q = rng.uniform(lo - pad * span, hi + pad * span, size=(batch, limits.n))
  v = rng.uniform(np.asarray(limits.v_min), np.asarray(limits.v_max), size=(batch, limits.n))
  return q, speed * v


def scene_entries(out):
  for name in ("cutterhead", "plane"):
    scene = jaxsafe.load_bundled_scene(name)
    limits = scene.limits
    q, qdot = states(limits, 24, seed=1)
    dist = jax.jit(jax.vmap(scene.distances))(jnp.asarray(q))
    for f, v in dist._asdict().items():
      out[f"{name}/distances/{f}"] = np.asarray(v)
    J, d = jax.jit(jax.vmap(scene.obstacle_rows))(jnp.asarray(q))
    out[f"{name}/obstacle_rows/J"] = np.asarray(J)
    out[f"{name}/obstacle_rows/d"] = np.asarray(d)
    c, ex = jax.jit(jax.vmap(scene.clearance_values))(jnp.asarray(q))
    out[f"{name}/clearance_values/d"] = np.asarray(c)
    out[f"{name}/clearance_values/exact"] = np.asarray(ex)
    for i, v in enumerate(jax.jit(jax.vmap(scene.robot_kinematics))(jnp.asarray(q))):
      out[f"{name}/robot_kinematics/{i}"] = np.asarray(v)
    out[f"{name}/q"] = q

    # ASB: certified (ASB1, ASB2) and sampled, float64; certified float32.
    qa, va = states(limits, 160, seed=2, speed=1.0, pad=0.02)
    out[f"{name}/asb/q"], out[f"{name}/asb/qdot"] = qa, va
    runs = {
        "certified": dict(alpha=1.0, mode="certified"),
        "certified_alpha": dict(alpha=0.8, mode="certified"),
        "sampled": dict(alpha=1.0, mode="sampled"),
    }
    for key, kw in runs.items():
      res = jaxsafe.asb_check(scene, limits, jnp.asarray(qa), jnp.asarray(va), 0.002,
                              kw["alpha"], mode=kw["mode"])
      for f, v in res._asdict().items():
        out[f"{name}/asb/{key}/{f}"] = np.asarray(v)
    l32 = limits.astype(jnp.float32)
    res = jaxsafe.asb_check(scene, l32, jnp.asarray(qa, jnp.float32),
                            jnp.asarray(va, jnp.float32), 0.002)
    for f, v in res._asdict().items():
      out[f"{name}/asb/float32/{f}"] = np.asarray(v)


def qp_entries(out):
  rng = np.random.default_rng(3)
  B, n, m = 96, 6, 4
  A = rng.normal(size=(B, n, n))
  P = np.einsum("bij,bkj->bik", A, A) + 0.1 * np.eye(n)
  q = rng.normal(size=(B, n))
  lb = -rng.uniform(0.2, 1.5, size=(B, n))
  ub = rng.uniform(0.2, 1.5, size=(B, n))
  G = rng.normal(size=(B, m, n))
  h = rng.uniform(-0.2, 1.0, size=(B, m))
  out["qp/P"], out["qp/q"], out["qp/lb"], out["qp/ub"], out["qp/G"], out["qp/h"] = P, q, lb, ub, G, h
  for key, args in (("box", (P, q, lb, ub)), ("rows", (P, q, lb, ub, G, h))):
    for sched in ("lockstep", "compact", "native"):
      sol = jax.jit(jax.vmap(lambda *a: jaxsafe.solve_qp(*a, schedule=sched)))(
          *map(jnp.asarray, args))
      out[f"qp/{key}/{sched}/x"] = np.asarray(sol.x)
      out[f"qp/{key}/{sched}/status"] = np.asarray(sol.status)
  Jt = rng.normal(size=(B, 3, n))
  b = rng.normal(size=(B, 3))
  out["qp/lsq/A"], out["qp/lsq/b"] = Jt, b
  sol = jax.jit(jax.vmap(lambda A_, b_, l_, u_: jaxsafe.solve_least_squares(A_, b_, l_, u_, 1e-3)))(
      jnp.asarray(Jt), jnp.asarray(b), jnp.asarray(lb), jnp.asarray(ub))
  out["qp/lsq/x"], out["qp/lsq/status"] = np.asarray(sol.x), np.asarray(sol.status)
  g = jax.jit(jax.vmap(jax.grad(lambda b_, A_, l_, u_: jaxsafe.solve_least_squares(
      A_, b_, l_, u_, 1e-3).x.sum())))(jnp.asarray(b), jnp.asarray(Jt), jnp.asarray(lb),
                                       jnp.asarray(ub))
  out["qp/lsq/grad_b"] = np.asarray(g)

  # The control law (2)-(3) on the cutter-head arm's limits, with F_O rows.
  scene = jaxsafe.load_bundled_scene("cutterhead")
  limits = scene.limits
  qs, vs = states(limits, 48, seed=4, pad=0.01)
  Jrows, d = jax.vmap(scene.obstacle_rows)(jnp.asarray(qs))
  Jt = rng.normal(size=(48, 3, limits.n))
  xd = rng.normal(size=(48, 3))
  cmd = jax.jit(jax.vmap(lambda q_, v_, J_, x_, G_, d_: jaxsafe.project_command(
      limits, q_, v_, 0.002, J_, x_, 1e-3, obstacle_rows=(G_, d_ / 0.002))))(
      jnp.asarray(qs), jnp.asarray(vs), jnp.asarray(Jt), jnp.asarray(xd), Jrows, d)
  out["law/q"], out["law/qdot"], out["law/J"], out["law/xdot"] = qs, vs, Jt, xd
  out["law/command"] = np.asarray(cmd.command)
  out["law/status"] = np.asarray(cmd.status)
  out["law/lb"], out["law/ub"] = np.asarray(cmd.lb), np.asarray(cmd.ub)


def joint_entries(out):
  limits = jaxsafe.JointLimits.create(q_min=-1.0, q_max=1.0, v_max=1.5, a_max=2.0)
  res = jaxsafe.sweep_joint(limits, 0.002, 61, 67)
  for f in ("q", "v", "label", "stop_margin", "naive_infeasible", "compatible_admissible"):
    out[f"sweep/{f}"] = np.asarray(getattr(res, f))
  l32 = limits.astype(jnp.float32)
  res = jaxsafe.sweep_joint(l32, 0.002, 41, 43)
  out["sweep32/label"] = np.asarray(res.label)
  out["sweep32/stop_margin"] = np.asarray(res.stop_margin)

  scene = jaxsafe.load_bundled_scene("cutterhead")
  limits = scene.limits
  qs, vs = states(limits, 64, seed=5, pad=0.05)
  out["bounds/q"], out["bounds/qdot"] = qs, vs
  for pos in ("compatible", "naive"):
    for past in ("infeasible", "deny"):
      lb, ub = jax.vmap(lambda q_, v_: jaxsafe.joint_command_bounds(
          limits, q_, v_, 0.002, position=pos, past_limit=past))(jnp.asarray(qs), jnp.asarray(vs))
      out[f"bounds/{pos}/{past}/lb"], out[f"bounds/{pos}/{past}/ub"] = np.asarray(lb), np.asarray(ub)
  prof = jax.vmap(lambda q_, v_: jaxsafe.stop_profile(limits, q_, v_, 0.002))(
      jnp.asarray(qs), jnp.asarray(vs))
  for f, v in prof._asdict().items():
    out[f"stop_profile/{f}"] = np.asarray(v)
  tr = jaxsafe.joint_closed_loop(limits, jnp.asarray(qs[0]), jnp.asarray(vs[0]) * 0, 0.002, 300,
                                 jaxsafe.push_toward_limit(limits))
  out["joint_loop/q"], out["joint_loop/infeasible"] = np.asarray(tr.q), np.asarray(tr.infeasible)


def main(argv=None):
  """``make_pinned.py`` regenerates every group; ``make_pinned.py qp`` (or
  ``joint``, ``scenes``) only that group's arrays, keeping the others."""
  groups = {"joint": joint_entries, "qp": qp_entries, "scenes": scene_entries}
  argv = sys.argv[1:] if argv is None else argv
  out = {}
  if argv:
    with np.load(OUT) as data:
      out = {k: data[k] for k in data.files}
  for name in argv or groups:
    groups[name](out)
  np.savez_compressed(OUT, **out)
  print(f"wrote {len(out)} arrays to {OUT} ({os.path.getsize(OUT) / 1e3:.0f} kB)")


if __name__ == "__main__":
  sys.exit(main())
