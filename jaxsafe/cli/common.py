"""Helpers shared by the commands: option checks, the output directory, memory.

Imports nothing heavy (no JAX, no MuJoCo): ``jaxsafe --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex

__all__ = ["InputError", "HelpFormatter", "check_option", "output_directory",
           "available_memory_bytes", "default_max_memory_gib", "command_line",
           "CPU_COMPILE_FLAG", "prefer_fast_cpu_compile"]

GIB = 2 ** 30

# XLA CPU's classic elemental emitters instead of its MLIR fusion emitters: the
# commands' programs compile in ~2/3 of the time (the cutter-head map 38 -> 24 s,
# the certified check 4.4 -> 3.3 s on 2 cores) and run as fast
# (benchmarks/RESULTS.md, "CPU compile with the classic emitters").
CPU_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"


def prefer_fast_cpu_compile(environ=os.environ) -> None:
  """Adds :data:`CPU_COMPILE_FLAG` to ``XLA_FLAGS`` unless it names the setting.

  Read when JAX's backend starts (importing jaxsafe does not start it), so it
  acts on this process's computations only if called before the first one.
  """
  flags = environ.get("XLA_FLAGS", "")
  if CPU_COMPILE_FLAG.split("=")[0] not in flags:
    environ["XLA_FLAGS"] = f"{flags} {CPU_COMPILE_FLAG}".strip()


class InputError(ValueError):
  """Bad command-line input; the message is the one line the user sees."""


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
  """Shows every option's default; no "(default: None)" noise."""

  def _get_help_string(self, action):
    if action.default is None or action.default is False or "%(default)" in (action.help or ""):
      return action.help
    return super()._get_help_string(action)


def check_option(option: str, value, *, low=None, high=None, low_open=False,
                 high_open=False) -> None:
  """Raises InputError unless ``value`` is finite and in the given range."""
  bad = value is None or not math.isfinite(value)
  if not bad and low is not None:
    bad = value <= low if low_open else value < low
  if not bad and high is not None:
    bad = value >= high if high_open else value > high
  if bad:
    parts = []
    if low is not None:
      parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
      parts.append(f"{'<' if high_open else '<='} {high:g}")
    expected = " ".join(["a finite number"] + [" and ".join(parts)] * bool(parts))
    raise InputError(f"{option} must be {expected}, got {value}")


def output_directory(path: str) -> str:
  """Creates the output directory; refuses a path that is an existing file."""
  if os.path.exists(path) and not os.path.isdir(path):
    raise InputError(f"--out {path!r} exists and is not a directory")
  try:
    os.makedirs(path, exist_ok=True)
  except OSError as e:
    raise InputError(f"--out {path!r}: cannot create the directory ({e.strerror or e})") from e
  return path


def available_memory_bytes() -> int:
  """MemAvailable of /proc/meminfo, else the physical memory; 0 if unknown."""
  try:
    with open("/proc/meminfo") as f:
      for line in f:
        if line.startswith("MemAvailable:"):
          return int(line.split()[1]) * 1024
  except (OSError, ValueError, IndexError):
    pass
  try:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
  except (ValueError, OSError, AttributeError):
    return 0


def default_max_memory_gib() -> float:
  """80 % of the memory available now [GiB] (16 GiB where unknown)."""
  available = available_memory_bytes()
  return round(0.8 * available / GIB, 1) if available else 16.0


def command_line(argv, drop=()) -> str:
  """``jaxsafe ARGS`` as a shell line, without the flags in ``drop``."""
  return shlex.join(["jaxsafe"] + [a for a in argv if a not in drop])
