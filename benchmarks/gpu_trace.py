"""Kernel launches, copies and busy time of one call, read from a JAX profiler trace.

``count_device_activity(fn)`` runs ``fn`` once under ``jax.profiler.trace`` and
reads the XSpace back with ``jax.profiler.ProfileData``: for each device plane
(``/device:GPU:N``), the number of kernels, memory copies and memsets, the sum
of their durations (busy time) and the span from the first to the last event.
Used by ``bench_asb.py --trace``, ``bench_controller.py --trace`` and
``bench_qp.py``; on a CPU-only machine there is no device plane and the counts
are empty.

``kernel_table(activity, compiled)`` joins the trace's per-kernel times with
the compiled program's fusions: for each of the costliest kernels its launches,
time, and the bytes it touches per launch (its operands and results, from the
optimized HLO's shapes; an upper bound where a fusion reads a slice of an
operand, a lower one where it re-reads), and the totals against the card's
memory bandwidth: which one bounds the call.

  python benchmarks/gpu_trace.py            # self-test on a small jitted loop
"""

from __future__ import annotations

import glob
import os
import re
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
  (sum of event durations on the device's stream lines) and ``span_us``, and
  ``per_kernel`` (name -> [launches, us] per call).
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
    by_name: dict[str, list] = {}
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
          entry = by_name.setdefault(ev.name, [0, 0.0])
          entry[0] += 1
          entry[1] += ev.duration_ns / 1e3
          start, end = ev.start_ns, ev.start_ns + ev.duration_ns
          t_first = start if t_first is None else min(t_first, start)
          t_last = end if t_last is None else max(t_last, end)
    for k in ("kernels", "copies", "memsets", "busy_us"):
      out[k] = out[k] / repeats
    out["span_us"] = ((t_last - t_first) / 1e3 / repeats) if t_first is not None else 0.0
    out["per_kernel"] = {k: [c / repeats, us / repeats] for k, (c, us) in by_name.items()}
    return out


def hlo_counts(compiled) -> dict:
  """While loops, conditionals and fusions in a compiled program's optimized HLO text."""
  import re
  text = compiled.as_text()
  return dict(while_loops=len(re.findall(r"\bwhile\(", text)),
              conditionals=len(re.findall(r"\bconditional\(", text)),
              fusions=len(re.findall(r"^\s*(?:ROOT )?%?\S+ = \S+ fusion\(", text, re.M)),
              hlo_lines=text.count("\n"))


_DTYPE_BYTES = dict(pred=1, s8=1, u8=1, s16=2, u16=2, f16=2, bf16=2, s32=4, u32=4, f32=4,
                    s64=8, u64=8, f64=8, c64=8, c128=16)
_SHAPE = re.compile(r"\b(pred|[suf]\d+|bf16|c64|c128)\[([\d,]*)\]")


def _shape_bytes(text: str) -> int:
  total = 0
  for dtype, dims in _SHAPE.findall(text):
    n = 1
    for d in filter(None, dims.split(",")):
      n *= int(d)
    total += n * _DTYPE_BYTES.get(dtype, 4)
  return total


def fusion_bytes(compiled) -> dict:
  """Bytes each fusion / custom call of the optimized HLO touches per launch
  (its results and operands), keyed by its name with '.' as '_' (the kernel's name)."""
  text = compiled.as_text().splitlines()
  define = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = (\(.*?\)|\S+) ")
  result_bytes = {}
  for line in text:
    m = define.match(line)
    if m:
      result_bytes[m.group(1)] = _shape_bytes(m.group(2))
  call = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = (?:\(.*?\)|\S+) (?:fusion|custom-call)\(([^)]*)\)")
  out = {}
  for line in text:
    m = call.match(line)
    if m:
      name, operands = m.groups()
      ops = [o.strip().split(" ")[-1].lstrip("%") for o in operands.split(",") if o.strip()]
      out[name.replace(".", "_")] = result_bytes.get(name, 0) + sum(
          result_bytes.get(o, 0) for o in ops)
  return out


def kernel_table(activity: dict, compiled, *, top: int = 12,
                 peak_bytes_per_s: float | None = None) -> dict:
  """The costliest kernels of ``activity`` (:func:`count_device_activity`) with their
  bytes per launch; totals, achieved bandwidth and its fraction of ``peak_bytes_per_s``."""
  per = activity.get("per_kernel") or {}
  sizes = fusion_bytes(compiled)
  rows, moved, matched_us = [], 0.0, 0.0
  for name, (count, us) in per.items():
    b = sizes.get(name.replace(".", "_"))
    if b is not None:
      moved += b * count
      matched_us += us
    rows.append((us, name, count, b))
  rows.sort(reverse=True)
  busy = activity.get("busy_us", 0.0) or 0.0
  out = dict(top=[dict(name=n, launches=c, us=round(us, 1),
                       share=round(us / busy, 4) if busy else None,
                       bytes_per_launch=b) for us, n, c, b in rows[:top]],
             distinct_kernels=len(rows), bytes_moved=moved,
             busy_us_with_sizes=matched_us)
  if matched_us > 0:
    out["achieved_bytes_per_s"] = moved / (matched_us * 1e-6)
    if peak_bytes_per_s:
      out["fraction_of_bandwidth"] = out["achieved_bytes_per_s"] / peak_bytes_per_s
  return out


# HBM bandwidth of the cards these benchmarks ran on (vendor figures, bytes/s).
PEAK_BYTES_PER_S = {"H100": 3.35e12, "H200": 4.8e12}


def peak_bandwidth(device_kind: str) -> float | None:
  """The card's HBM bandwidth by its ``device_kind`` (None where unknown)."""
  for key, value in PEAK_BYTES_PER_S.items():
    if key in device_kind:
      return value
  return None


if __name__ == "__main__":
  import jax
  import jax.numpy as jnp

  @jax.jit
  def f(x):
    return jax.lax.fori_loop(0, 10, lambda i, y: jnp.sin(y) + 1.0, x)

  x = jnp.ones(1000)
  jax.block_until_ready(f(x))
  act = count_device_activity(lambda: f(x), repeats=2)
  compiled = f.lower(x).compile()
  print({k: v for k, v in act.items() if k != "per_kernel"})
  print(hlo_counts(compiled))
  print(kernel_table(act, compiled, peak_bytes_per_s=peak_bandwidth(jax.devices()[0].device_kind)))
