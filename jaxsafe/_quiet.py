"""Silences mujoco-mjx's "Failed to import warp / mujoco_warp" lines (nothing else).

``mujoco.mjx.warp`` PRINTS (``print``, not ``logging``) these two lines when the
optional ``warp`` package is missing, on every import of ``mujoco.mjx``. This
module installs an import hook that drops exactly those lines while that one
module executes; it imports nothing heavy, so it must be imported before
``mujoco.mjx`` is (first line of ``jaxsafe/__init__.py``).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import io
import sys

_MODULE = "mujoco.mjx.warp"
_DROPPED = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _FilteredStdout(io.TextIOBase):
  """Passes every line to ``target`` but those starting with ``_DROPPED``."""

  def __init__(self, target):
    self._target, self._line = target, ""

  def write(self, s):
    self._line += s
    *lines, self._line = self._line.split("\n")
    for line in lines:
      if not line.startswith(_DROPPED):
        self._target.write(line + "\n")
    return len(s)

  def flush(self):
    if self._line and not self._line.startswith(_DROPPED):
      self._target.write(self._line)
    self._line = ""
    self._target.flush()


class _QuietLoader(importlib.abc.Loader):
  def __init__(self, loader):
    self._loader = loader

  def create_module(self, spec):
    return self._loader.create_module(spec)

  def exec_module(self, module):
    out = _FilteredStdout(sys.stdout)
    try:
      with contextlib.redirect_stdout(out):
        self._loader.exec_module(module)
    finally:
      out.flush()


class _QuietFinder(importlib.abc.MetaPathFinder):
  """Wraps the loader of ``mujoco.mjx.warp`` only; removes itself once used."""

  def find_spec(self, fullname, path, target=None):
    if fullname != _MODULE:
      return None
    sys.meta_path.remove(self)
    for finder in sys.meta_path:
      spec = getattr(finder, "find_spec", lambda *a: None)(fullname, path, target)
      if spec is not None:
        if spec.loader is not None:
          spec.loader = _QuietLoader(spec.loader)
        return spec
    return None


def install() -> None:
  """Installs the hook (idempotent; no effect once ``mujoco.mjx.warp`` is imported)."""
  if _MODULE in sys.modules or any(isinstance(f, _QuietFinder) for f in sys.meta_path):
    return
  sys.meta_path.insert(0, _QuietFinder())


install()
