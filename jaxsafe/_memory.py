"""The host memory available now: light (standard library only), for the
command line's --max-memory default and the sweeps' refusal of grids beyond it."""

from __future__ import annotations

import os

GIB = 2 ** 30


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
