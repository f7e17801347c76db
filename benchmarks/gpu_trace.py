"""Kernel launches, copies and busy time of one call, read from a JAX profiler trace.

``count_device_activity(fn)`` runs ``fn`` once under ``jax.profiler.trace`` and
reads the XSpace back with ``jax.profiler.ProfileData``: for each device plane
(``/device:GPU:N``), the number of kernels, memory copies and memsets, the sum
of their durations (busy time) and the span from the first to the last event.
Used by ``bench_asb.py --trace`` and ``bench_qp.py``; on a CPU-only machine
there is no device plane and the counts are empty.

  python benchmarks/gpu_trace.py            # self-test on a small jitted loop
"""

from __future__ import annotations

import glob
import os
import tempfile


def _kind(name: str) -> str:
  low = name.lower()
  if "memcpy" in low or "memcpydtod" in low or "copy" in low and "kernel" not in low:
    return "copies"
  if "memset" in low:
    return "memsets"
  return "kernels"


def count_device_activity(fn, *, repeats: int = 1) -> dict:
  """Runs ``fn()`` (already compiled and warmed) ``repeats`` times under the profiler.

  Returns per-call averages: ``kernels``, ``copies``, ``memsets``, ``busy_us``
  (sum of event durations on the device's stream lines) and ``span_us``.
  """
  try:
    return _count(fn, repeats)
  except Exception as e:  # no CUPTI, no profiler plugin: report, do not fail the benchmark
    return dict(error=repr(e))


def _count(fn, repeats):
  import jax
  from jax.profiler import ProfileData
  with tempfile.TemporaryDirectory() as d:
    with jax.profiler.trace(d):
      for _ in range(repeats):
        jax.block_until_ready(fn())
    files = glob.glob(os.path.join(d, "**", "*.xplane.pb"), recursive=True)
    if not files:
      return dict(error="no trace written")
    data = ProfileData.from_file(files[0])
    out = dict(kernels=0, copies=0, memsets=0, busy_us=0.0, planes=[])
    t_first, t_last = None, None
    for plane in data.planes:
      if not plane.name.startswith("/device:GPU"):
        continue
      out["planes"].append(plane.name)
      for line in plane.lines:
        out.setdefault("lines", []).append(line.name)
        # stream lines carry the activity; the "XLA Ops"/"XLA Modules" lines repeat it
        if not line.name.startswith("Stream"):
          continue
        for ev in line.events:
          out[_kind(ev.name)] += 1
          out["busy_us"] += ev.duration_ns / 1e3
          start, end = ev.start_ns, ev.start_ns + ev.duration_ns
          t_first = start if t_first is None else min(t_first, start)
          t_last = end if t_last is None else max(t_last, end)
    for k in ("kernels", "copies", "memsets", "busy_us"):
      out[k] = out[k] / repeats
    out["span_us"] = ((t_last - t_first) / 1e3 / repeats) if t_first is not None else 0.0
    return out


def hlo_counts(compiled) -> dict:
  """While loops, conditionals and fusions in a compiled program's optimized HLO text."""
  import re
  text = compiled.as_text()
  return dict(while_loops=len(re.findall(r"\bwhile\(", text)),
              conditionals=len(re.findall(r"\bconditional\(", text)),
              fusions=len(re.findall(r"^\s*(?:ROOT )?%?\S+ = \S+ fusion\(", text, re.M)),
              hlo_lines=text.count("\n"))


if __name__ == "__main__":
  import jax
  import jax.numpy as jnp

  @jax.jit
  def f(x):
    return jax.lax.fori_loop(0, 10, lambda i, y: jnp.sin(y) + 1.0, x)

  x = jnp.ones(1000)
  jax.block_until_ready(f(x))
  print(count_device_activity(lambda: f(x), repeats=2))
  print(hlo_counts(f.lower(x).compile()))
