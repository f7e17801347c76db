"""Benchmark of the QP layer (jaxsafe.qp) against qpax and jaxopt, with accuracy.

Damped least-squares problems of the control law (2)-(3) (``P = A^T A +
lambda I``, ``q = -A^T b``, A a random 6 x n task Jacobian), box
``lb <= x <= ub`` around 0 and optionally ``k`` random rows ``G x <= h``
(``h > 0``, so 0 is feasible). For each size, batch and method: compile time
(``lower().compile()``), forward and forward+backward run time (median of
repeats, ``block_until_ready``; the methods' runs are interleaved round by
round and the speed-ups are medians of per-round ratios, with their range),
accuracy of x against quadprog (Goldfarb-
Idnani, ~1e-14) and of ``d(w.x)/dq`` against central differences of
quadprog. Baselines run in the same process on the same problems.

  python benchmarks/bench_qp.py --out qp_cpu.json           # CPU defaults (a few minutes)
  python benchmarks/bench_qp.py --full --out qp_full.json   # adds batch 65536
  python benchmarks/bench_qp.py --quick --out qp_gpu.json   # one GPU run within ~3 min

``jaxsafe`` is the layer with its default schedule (on CPU, batches of 128 or
more run the compiled per-lane kernel, jaxsafe.qp.native); ``jaxsafe.xla``
the same layer with its iterations in XLA (compacted lanes).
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

from jaxsafe.qp import QPStatus, solve_qp  # noqa: E402


def make_problems(rng, n, rows, batch, damping=0.05):
  A = rng.standard_normal((batch, 6, n))
  b = rng.standard_normal((batch, 6)) * 2
  P = np.einsum("bki,bkj->bij", A, A) + damping * np.eye(n)
  q = -np.einsum("bki,bk->bi", A, b)
  lb = -rng.uniform(0.2, 1.0, (batch, n))
  ub = rng.uniform(0.2, 1.0, (batch, n))
  G = rng.standard_normal((batch, rows, n))
  h = rng.uniform(0.1, 1.0, (batch, rows))
  w = rng.standard_normal((batch, n))
  return dict(P=P, q=q, lb=lb, ub=ub, G=G, h=h, w=w)


def quadprog_solve(P, q, lb, ub, G, h):
  import quadprog
  n = q.shape[0]
  C = np.concatenate([np.eye(n), -np.eye(n), -G], axis=0).T
  bb = np.concatenate([lb, -ub, -h])
  return quadprog.solve_qp(P, -q, C, bb, 0)[0]


def reference(pb, count, fd_count, eps=1e-6):
  """quadprog solutions of the first `count` problems; FD gradients d(w.x)/dq."""
  keys = ("P", "q", "lb", "ub", "G", "h")
  xs = np.stack([quadprog_solve(*(pb[k][i] for k in keys)) for i in range(count)])
  grads = []
  for i in range(fd_count):
    P, q, lb, ub, G, h = (pb[k][i] for k in keys)
    g = np.zeros_like(q)
    for j in range(q.shape[0]):
      e = np.zeros_like(q)
      e[j] = eps
      g[j] = pb["w"][i] @ (quadprog_solve(P, q + e, lb, ub, G, h)
                           - quadprog_solve(P, q - e, lb, ub, G, h)) / (2 * eps)
    grads.append(g)
  return xs, np.stack(grads)


# ------------------------------------------------------------------ methods
# Each method: solve(P, q, lb, ub, G, h) -> x for ONE problem (vmapped below).

def ours(P, q, lb, ub, G, h, schedule="auto"):
  if G.shape[0] == 0:
    return solve_qp(P, q, lb, ub, schedule=schedule).x
  return solve_qp(P, q, lb, ub, G, h, schedule=schedule).x


def ours_xla(P, q, lb, ub, G, h):
  """The same layer with its iterations in XLA (compacted lanes): the
  program jaxsafe runs where the compiled CPU kernel is not used."""
  return ours(P, q, lb, ub, G, h, schedule="compact")


def qpax_method(P, q, lb, ub, G, h):
  import qpax
  n = q.shape[0]
  Gq = jnp.concatenate([jnp.eye(n, dtype=P.dtype), -jnp.eye(n, dtype=P.dtype), G], axis=0)
  hq = jnp.concatenate([ub, -lb, h])
  return qpax.solve_qp_primal(P, q, jnp.zeros((0, n), P.dtype), jnp.zeros((0,), P.dtype), Gq, hq)


def boxcdqp_method(P, q, lb, ub, G, h):
  from jaxopt import BoxCDQP
  return BoxCDQP().run(jnp.zeros_like(q), params_obj=(P, q), params_ineq=(lb, ub)).params


def boxosqp_method(P, q, lb, ub, G, h):
  from jaxopt import BoxOSQP
  n = q.shape[0]
  A = jnp.concatenate([jnp.eye(n, dtype=P.dtype), G], axis=0)
  lo = jnp.concatenate([lb, jnp.full(h.shape, -jnp.inf, P.dtype)])
  up = jnp.concatenate([ub, h])
  return BoxOSQP().run(params_obj=(P, q), params_eq=A, params_ineq=(lo, up)).params.primal[0]


METHODS = {"jaxsafe": ours, "jaxsafe.xla": ours_xla, "qpax": qpax_method, "jaxopt.BoxCDQP": boxcdqp_method,
           "jaxopt.BoxOSQP": boxosqp_method}


def compiled(fn, args):
  """(compiled fn, compile seconds, first output, seconds of the first run)."""
  t0 = time.perf_counter()
  c = jax.jit(fn).lower(*args).compile()
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  out = jax.block_until_ready(c(*args))      # warm-up
  return c, compile_s, out, time.perf_counter() - t0


def prepare(method, solve, pb, dtype, x_ref, g_ref):
  """Compiles forward and forward+backward of one method; accuracy from the warm-up."""
  keys = ("P", "q", "lb", "ub", "G", "h")
  args = tuple(jnp.asarray(pb[k], dtype) for k in keys)
  w = jnp.asarray(pb["w"], dtype)
  fwd = jax.vmap(solve)

  def loss(*a):
    return jnp.sum(w * fwd(*a))

  # Gradient with respect to every input the method accepts.
  vg = jax.value_and_grad(loss, argnums=(0, 1, 2, 3) if method == "jaxopt.BoxCDQP"
                          else (0, 1, 2, 3, 4, 5))
  c_fwd, compile_fwd, x, first_fwd = compiled(fwd, args)
  c_vg, compile_vg, (_, grads), first_vg = compiled(vg, args)
  x = np.asarray(x, np.float64)
  k = len(x_ref)
  err = np.abs(x[:k] - x_ref)
  gq = np.asarray(grads[1], np.float64)[: len(g_ref)]
  gerr = np.abs(gq - g_ref).max(axis=1) / (1 + np.abs(g_ref).max(axis=1))
  rec = dict(forward=dict(compile_s=compile_fwd), forward_backward=dict(compile_s=compile_vg),
             x_err_max=float(np.nanmax(err)) if np.isfinite(err).any() else None,
             x_err_median=float(np.nanmedian(err.max(axis=1))),
             x_nan=int(np.isnan(x).any(axis=1).sum()),
             grad_q_rel_err_max=float(np.nanmax(gerr)),
             grad_q_rel_err_median=float(np.nanmedian(gerr)))
  if method == "jaxsafe":
    from jaxsafe.qp.schedule import batch_schedule
    rec["schedule"] = batch_schedule("auto", args[0].shape[0])
    status = np.asarray(jax.jit(jax.vmap(solve_qp))(*args).status if args[4].shape[1]
                        else jax.jit(jax.vmap(lambda *a: solve_qp(*a[:4])))(*args).status)
    rec["status_counts"] = {QPStatus(s).name: int(c) for s, c in
                            zip(*np.unique(status, return_counts=True))}
  # A baseline slower than 2 s per call is timed once.
  slow = max(first_fwd, first_vg) > 2.0
  return dict(rec=rec, args=args, forward=c_fwd, forward_backward=c_vg, slow=slow)


def time_interleaved(prepared, repeats):
  """Times every method's forward and forward+backward in turn, ``repeats`` rounds.

  Interleaving puts each round's runs of all methods within a few hundred
  milliseconds of one another, so load on a shared machine affects them
  alike; the ratios are then taken round by round.
  """
  times = {(m, kind): [] for m in prepared for kind in ("forward", "forward_backward")}
  for r in range(repeats):
    for m, prep in prepared.items():
      if prep["slow"] and r > 0:
        continue
      for kind in ("forward", "forward_backward"):
        t0 = time.perf_counter()
        jax.block_until_ready(prep[kind](*prep["args"]))
        times[(m, kind)].append((time.perf_counter() - t0) * 1e3)
  return {key: np.array(v) for key, v in times.items()}


def summary(ms):
  return dict(run_ms=float(np.median(ms)), run_ms_min=float(ms.min()),
              run_ms_p90=float(np.percentile(ms, 90)), runs=len(ms))


def main():
  parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  parser.add_argument("--sizes", default="6,7", help="numbers of variables")
  parser.add_argument("--batches", default="1,1000,4096", help="batch sizes")
  parser.add_argument("--rows", default="0,6", help="numbers of extra rows G x <= h")
  parser.add_argument("--methods", default=",".join(METHODS), help="methods to run")
  parser.add_argument("--dtype", default="float64", choices=["float32", "float64"])
  parser.add_argument("--repeats", type=int, default=10)
  parser.add_argument("--ref-count", type=int, default=1000,
                      help="problems per batch checked against quadprog")
  parser.add_argument("--fd-count", type=int, default=20,
                      help="problems per batch whose gradient is checked by finite differences")
  parser.add_argument("--full", action="store_true", help="add batch 65536")
  parser.add_argument("--quick", action="store_true",
                      help="GPU smoke run: n=7, batches 1,4096,65536, jaxsafe and qpax, 5 repeats")
  parser.add_argument("--device", default=None, help="cpu or gpu (default: JAX default)")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--out", default="bench_qp.json")
  args = parser.parse_args()
  if args.quick:
    args.sizes, args.batches, args.methods, args.repeats = "7", "1,4096,65536", "jaxsafe,qpax", 5
    args.ref_count, args.fd_count = 300, 5
  batches = [int(b) for b in args.batches.split(",")]
  if args.full and 65536 not in batches:
    batches.append(65536)
  if args.device:
    jax.config.update("jax_default_device", jax.devices(args.device)[0])
  dtype = jnp.float32 if args.dtype == "float32" else jnp.float64
  methods = args.methods.split(",")
  configs = [(int(n), int(r), b) for n in args.sizes.split(",") for r in args.rows.split(",")
             for b in batches]
  results = []
  rng = np.random.default_rng(args.seed)
  bar = tqdm(total=len(configs) * len(methods), desc="bench_qp")
  ratios = []
  for n, rows, batch in configs:
    pb = make_problems(rng, n, rows, batch)
    x_ref, g_ref = reference(pb, min(batch, args.ref_count), min(batch, args.fd_count))
    prepared = {}
    for method in methods:
      bar.set_postfix(n=n, rows=rows, batch=batch, method=method)
      bar.update()
      if method == "jaxopt.BoxCDQP" and rows:
        continue          # box constraints only
      prepared[method] = prepare(method, METHODS[method], pb, dtype, x_ref, g_ref)
    times = time_interleaved(prepared, args.repeats)
    for method, prep in prepared.items():
      rec = prep["rec"]
      for kind in ("forward", "forward_backward"):
        rec[kind].update(summary(times[(method, kind)]))
      rec.update(method=method, n=n, rows=rows, batch=batch)
      results.append(rec)
      tqdm.write(f"n={n} rows={rows} batch={batch:6d} {method:15s} "
                 f"fwd {rec['forward']['run_ms']:9.3f} ms  fwd+bwd {rec['forward_backward']['run_ms']:9.3f} ms  "
                 f"|x-x*| {rec['x_err_max'] if rec['x_err_max'] is not None else float('nan'):.1e}  grad err {rec['grad_q_rel_err_max']:.1e}")
    # Side-by-side ratios against jaxsafe, round by round (same rounds).
    if "jaxsafe" in prepared:
      for method in prepared:
        if method == "jaxsafe":
          continue
        entry = dict(method=method, n=n, rows=rows, batch=batch)
        for kind in ("forward", "forward_backward"):
          theirs, mine = times[(method, kind)], times[("jaxsafe", kind)]
          per_round = theirs / mine[: len(theirs)]
          entry[f"{kind}_speedup"] = float(np.median(per_round))
          entry[f"{kind}_speedup_min"] = float(per_round.min())
          entry[f"{kind}_speedup_max"] = float(per_round.max())
          entry[f"{kind}_speedup_rounds_at_least_10x"] = int(np.sum(per_round >= 10))
          entry[f"{kind}_rounds"] = int(len(per_round))
        ratios.append(entry)
  out = dict(device=str(jax.devices()[0]), backend=jax.default_backend(),
             jax_version=jax.__version__, cpu=platform.processor() or platform.machine(),
             dtype=args.dtype, repeats=args.repeats, results=results,
             speedup_of_jaxsafe=ratios)
  with open(args.out, "w") as f:
    json.dump(out, f, indent=1)
  for r in ratios:
    print(f"jaxsafe vs {r['method']:15s} n={r['n']} rows={r['rows']} batch={r['batch']:6d}: "
          f"fwd x{r['forward_speedup']:.1f}  fwd+bwd x{r['forward_backward_speedup']:.1f} "
          f"(rounds: {r['forward_backward_speedup_min']:.1f}-{r['forward_backward_speedup_max']:.1f}, "
          f"{r['forward_backward_speedup_rounds_at_least_10x']}/{r['forward_backward_rounds']} at >= 10 x)")
  print(f"wrote {args.out}")


if __name__ == "__main__":
  main()
