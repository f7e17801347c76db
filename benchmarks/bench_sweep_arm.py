"""Benchmark: an arm-wide IVS map (jaxsafe.sweep.arm.sweep_arm) in the cutter-head scene.

    python benchmarks/bench_sweep_arm.py --grid 256 --out benchmarks/results/sweep_arm.json
    # one GPU, float32, grids up to 2048 x 2048:
    python benchmarks/bench_sweep_arm.py --grid 256 1024 2048 --float32 \
        --out benchmarks/results/sweep_arm_gpu.json

Maps the (q, qdot) plane of the shoulder (other joints at 0) on an N x N grid
with the certified ASB check, on all local devices. A grid runs in chunks of
at most ``--max-chunk-cells`` cells (whole rows; one chunk for 256 x 256 and
1024 x 1024 by default). Compilation is reported apart from run time (median
of repeats); cells per second from the median.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from jaxsafe.scene import load_bundled_scene  # noqa: E402
from jaxsafe.sweep.arm import slice_axes, sweep_arm  # noqa: E402
from jaxsafe.sweep.arm.slices import joint_phase_slice  # noqa: E402


def main(argv=None):
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--grid", type=int, nargs="+", default=[256], help="grid sizes N (N x N)")
  p.add_argument("--scene", default="cutterhead")
  p.add_argument("--joint", type=int, default=1, help="swept joint (default the shoulder)")
  p.add_argument("--dt", type=float, default=0.002)
  p.add_argument("--budget", type=int, default=48)
  p.add_argument("--repeats", type=int, default=3)
  p.add_argument("--rows-per-chunk", type=int, default=None,
                 help="rows per chunk (default: as many as --max-chunk-cells allows)")
  p.add_argument("--max-chunk-cells", type=int, default=1 << 20,
                 help="cells per chunk at most when --rows-per-chunk is not given")
  p.add_argument("--devices", default="all", help="'all' local devices, or a number")
  p.add_argument("--float32", action="store_true")
  p.add_argument("--out", default=None, help="JSON file")
  args = p.parse_args(argv)

  scene = load_bundled_scene(args.scene)
  limits = scene.limits.astype(np.float32) if args.float32 else scene.limits
  sl = joint_phase_slice(np.zeros(scene.n), args.joint, names=scene.joint_names)
  devices = "all" if args.devices == "all" else int(args.devices)
  runs = []
  for n in args.grid:
    axes = slice_axes(sl, limits, (n, n))
    rows = args.rows_per_chunk or max(1, min(n, args.max_chunk_cells // n))
    run = lambda: sweep_arm(scene, sl, axes, limits=limits, dt=args.dt, budget=args.budget,
                            devices=devices, rows_per_chunk=rows)
    first = run()
    times = [first.seconds] + [run().seconds for _ in range(args.repeats - 1)]
    med = statistics.median(times)
    evaluations = int(first.evaluations.sum())
    row = {"grid": [n, n], "cells": n * n, "rows_per_chunk": rows,
           "chunks": -(-n // rows), "compile_s": first.compile_seconds,
           "run_s_median": med, "run_s_min": min(times), "run_s_all": times,
           "cells_per_s": n * n / med, "evaluations_per_s": evaluations / med,
           "counts": first.counts(), "mean_evaluations": evaluations / (n * n),
           "devices": list(first.devices)}
    print(json.dumps(row), flush=True)
    runs.append(row)
  report = {"benchmark": "sweep_arm", "scene": args.scene, "joint": scene.joint_names[args.joint],
            "dt": args.dt, "budget": args.budget, "dtype": str(np.dtype(limits.dtype)),
            "devices": [str(d) for d in jax.local_devices()],
            "device_kind": jax.local_devices()[0].device_kind, "jax": jax.__version__,
            "backend": jax.default_backend(), "platform": platform.platform(),
            "cpu_count": os.cpu_count(), "runs": runs}
  if args.out:
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
      json.dump(report, f, indent=2)
  return report


if __name__ == "__main__":
  main()
