"""Runs one benchmark script on two source trees, interleaved, and reports ratios.

A refactor must not make jaxsafe slower; on a shared, noisy machine the only
fair comparison is side by side. This driver runs ``benchmarks/<script>`` of
each tree (``--base`` and ``--new``, e.g. a ``git worktree`` of main and the
working copy) in a subprocess with ``PYTHONPATH`` set to that tree,
alternating which goes first, for ``--rounds`` rounds. Every numeric leaf of
the scripts' JSON whose key names a time or a rate (``*_s``, ``*_ms``,
``*seconds*``, ``*per_s*``) is collected; the report gives, per leaf, the
median of each tree and the median of the per-round ratios new / base (for
rates, > 1 is faster; for times, < 1 is faster).

  git worktree add /tmp/base main
  python benchmarks/compare_revisions.py --base /tmp/base --new . --rounds 3 \\
      --out benchmarks/results/compare_sweep.json -- bench_sweep.py --n 1000 --skip-hj

Arguments after ``--`` are the script and its arguments; ``--out`` of the
script is set by this driver.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

_TIMED = re.compile(r"(_s$|_ms$|seconds|per_s|_s_median|_s_min)")


def flatten(tree, prefix=""):
  """Numeric leaves of a JSON tree as {"a/b/0/c": value}."""
  out = {}
  if isinstance(tree, dict):
    for k, v in tree.items():
      out.update(flatten(v, f"{prefix}{k}/"))
  elif isinstance(tree, list):
    for i, v in enumerate(tree):
      out.update(flatten(v, f"{prefix}{i}/"))
  elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
    out[prefix[:-1]] = float(tree)
  return out


def run_once(tree: str, script_args: list[str], out_path: str) -> tuple[dict, float]:
  env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
  script = os.path.join(os.path.abspath(tree), "benchmarks", script_args[0])
  cmd = [sys.executable, script, *script_args[1:], "--out", out_path]
  t0 = time.perf_counter()
  proc = subprocess.run(cmd, env=env, cwd=os.path.abspath(tree), capture_output=True, text=True)
  wall = time.perf_counter() - t0
  if proc.returncode != 0:
    raise SystemExit(f"{' '.join(cmd)} failed in {tree}:\n{proc.stderr[-3000:]}")
  with open(out_path) as f:
    return json.load(f), wall


def main(argv=None) -> int:
  argv = sys.argv[1:] if argv is None else argv
  if "--" not in argv:
    raise SystemExit("usage: compare_revisions.py --base DIR --new DIR [--rounds R] [--out F] -- SCRIPT [ARGS]")
  split = argv.index("--")
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--base", required=True, help="source tree of the reference revision")
  p.add_argument("--new", required=True, help="source tree of the revision under test")
  p.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
  p.add_argument("--out", default=None, help="JSON report path")
  args = p.parse_args(argv[:split])
  script_args = argv[split + 1:]
  runs = {"base": [], "new": []}
  with tempfile.TemporaryDirectory() as tmp:
    for r in range(args.rounds):
      order = ("base", "new") if r % 2 == 0 else ("new", "base")
      for which in order:
        tree = getattr(args, which)
        data, wall = run_once(tree, script_args, os.path.join(tmp, f"{which}{r}.json"))
        leaves = {k: v for k, v in flatten(data).items() if _TIMED.search(k.split("/")[-1])}
        leaves["process_wall_s"] = wall
        runs[which].append(leaves)
        print(f"round {r + 1}/{args.rounds} {which}: {wall:.1f} s", flush=True)
  keys = [k for k in runs["new"][0] if all(k in rr for rr in runs["base"] + runs["new"])]
  report = {"script": script_args, "base": os.path.abspath(args.base),
            "new": os.path.abspath(args.new), "rounds": args.rounds, "metrics": {}}
  for k in keys:
    base = [rr[k] for rr in runs["base"]]
    new = [rr[k] for rr in runs["new"]]
    ratios = [n / b for n, b in zip(new, base) if b]
    report["metrics"][k] = {
        "base_median": statistics.median(base), "new_median": statistics.median(new),
        "ratio_new_over_base_median": statistics.median(ratios) if ratios else None,
        "ratio_range": [min(ratios), max(ratios)] if ratios else None,
    }
    rat = report["metrics"][k]["ratio_new_over_base_median"]
    print(f"{k:60s} base {statistics.median(base):12.6g}  new {statistics.median(new):12.6g}"
          f"  new/base {rat if rat is None else f'{rat:.3f}'}")
  if args.out:
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
      json.dump(report, f, indent=2)
  return 0


if __name__ == "__main__":
  sys.exit(main())
