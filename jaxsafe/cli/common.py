"""Helpers shared by the commands: the parser, option checks, the output directory,
memory, signals and the sweeps' checkpoint policy.

Imports nothing heavy (no JAX, no MuJoCo): ``jaxsafe --help`` stays fast, and
``main`` installs its signal handlers before any command imports JAX.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shlex
import signal
import sys

from jaxsafe._memory import GIB, available_memory_bytes

__all__ = ["InputError", "ArgumentParser", "HelpFormatter", "check_option", "check_range_option",
           "check_stop_options",
           "output_directory", "available_memory_bytes", "default_max_memory_gib",
           "check_memory", "PLOT_BYTES_PER_CELL", "command_line", "CPU_COMPILE_FLAG",
           "prefer_fast_cpu_compile", "signal_handlers", "stop_on_signal", "interrupt_name",
           "interrupt_exit_code",
           "resumable_sweep", "add_degenerate_pairs_option", "check_degenerate_pairs",
           "degenerate_pairs_refusal"]

# Host bytes per cell a map's plot needs besides the result (matplotlib's float
# copies of the label grid and its RGBA image), counted in the memory estimates.
PLOT_BYTES_PER_CELL = 40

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


class ArgumentParser(argparse.ArgumentParser):
  """argparse with every negative number an option value: ``--q-min -1e-1``,
  ``--q -0.5 0 0`` (argparse itself takes ``-1e-1`` and ``-inf`` for options)."""

  def __init__(self, *args, **kwargs):
    super().__init__(*args, **kwargs)
    self._negative_number_matcher = re.compile(
        r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
  """Shows every option's default; no "(default: None)" noise."""

  def _get_help_string(self, action):
    if action.default is None or action.default is False or "%(default)" in (action.help or ""):
      return action.help
    return super()._get_help_string(action)


def check_option(option: str, value, *, low=None, high=None, low_open=False,
                 high_open=False) -> None:
  """Raises InputError unless ``value`` is finite and in the given range."""
  from jaxsafe import validation   # imports jax: not at `jaxsafe --help`
  if value is None:
    raise InputError(f"{option} must be a finite number, got None")
  try:
    validation.real_scalar(option, value, low=low, high=high, low_open=low_open,
                           high_open=high_open)
  except ValueError as e:
    raise InputError(str(e)) from None


def check_range_option(option: str, value, name: str) -> None:
  """InputError unless ``value`` is in ``jaxsafe.validation.RANGES[name]`` (the API's range)."""
  from jaxsafe import validation
  check_option(option, value, **validation.RANGES[name]._asdict())


def check_stop_options(args) -> None:
  """--dt, --alpha, --clearance and --budget of the commands that check stops, in the
  ranges the API checks (``jaxsafe.validation.RANGES``), named as options."""
  from jaxsafe import validation
  check_range_option("--dt", args.dt, "dt")
  if args.alpha is not None:
    check_range_option("--alpha", args.alpha, "alpha")
  if args.clearance is not None:
    check_range_option("--clearance", args.clearance, "clearance")
  if args.budget < validation.RANGES["budget"].low:
    raise InputError(f"--budget must be an integer >= {validation.RANGES['budget'].low}, "
                     f"got {args.budget}")


def output_directory(path: str) -> str:
  """Creates the output directory; refuses a path that is an existing file."""
  if os.path.exists(path) and not os.path.isdir(path):
    raise InputError(f"--out {path!r} exists and is not a directory")
  try:
    os.makedirs(path, exist_ok=True)
  except OSError as e:
    raise InputError(f"--out {path!r}: cannot create the directory ({e.strerror or e})") from e
  return path


def default_max_memory_gib() -> float:
  """80 % of the memory available now [GiB] (16 GiB where unknown)."""
  available = available_memory_bytes()
  return round(0.8 * available / GIB, 1) if available else 16.0


def check_memory(grid, needed: int, max_memory_gib: float) -> None:
  """Refuses a ``--grid`` whose estimated host memory ``needed`` [bytes] exceeds --max-memory."""
  if needed > max_memory_gib * GIB:
    raise InputError(
        f"--grid {' '.join(map(str, grid))} needs about {needed / GIB:.1f} GiB of memory, more "
        f"than --max-memory {max_memory_gib:g} GiB; use a coarser grid (or raise --max-memory)")


def command_line(argv, drop=()) -> str:
  """``jaxsafe ARGS`` as a shell line, without the flags in ``drop``."""
  return shlex.join(["jaxsafe"] + [a for a in argv if a not in drop])


# The signals main() caught (SIGINT, SIGTERM) and the events to set on one.
# Python swallows a KeyboardInterrupt raised inside a garbage-collector
# callback (JAX's, "Exception ignored in ..."): the sweeps' chunk loops also
# poll an event (jaxsafe.sweep.grid.stop_requested), so a run stops anyway.
_received: list[int] = []
_stop_events: list = []
_SIGNAL_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


def _on_signal(signum, frame):
  _received.append(signum)
  for event in _stop_events:
    event.set()
  raise KeyboardInterrupt


@contextlib.contextmanager
def signal_handlers():
  """SIGINT and SIGTERM raise KeyboardInterrupt and are remembered; the
  handlers found are put back on exit (outside the main thread: left alone).

  A KeyboardInterrupt Python swallows (raised in a gc callback) is not printed
  as "Exception ignored in ...": it is remembered, the run stops at its next check.
  """
  previous = {}
  try:
    for signum in _SIGNAL_NAMES:
      previous[signum] = signal.signal(signum, _on_signal)
  except ValueError:   # not the main thread
    pass
  hook = sys.unraisablehook

  def unraisable(info):
    if not (_received and isinstance(info.exc_value, KeyboardInterrupt)):
      hook(info)

  sys.unraisablehook = unraisable
  try:
    yield _received
  finally:
    sys.unraisablehook = hook
    for signum, handler in previous.items():
      signal.signal(signum, handler)
    for event in _stop_events:
      event.clear()
    _stop_events.clear()
    _received.clear()


def stop_on_signal(event) -> None:
  """Sets ``event`` on every signal caught (now, if one was caught already)."""
  _stop_events.append(event)
  if _received:
    event.set()


def interrupt_name() -> str:
  """How the run was interrupted: "Ctrl-C" or "SIGTERM"."""
  return _SIGNAL_NAMES.get(_received[0] if _received else signal.SIGINT, "Ctrl-C")


def interrupt_exit_code() -> int:
  """130 after Ctrl-C (or a KeyboardInterrupt), 143 after SIGTERM (128 + signal)."""
  return 128 + (_received[0] if _received else signal.SIGINT)


def resumable_sweep(command: str, args, checkpoint: str | None, sweep):
  """Runs ``sweep(resume)`` under the sweep commands' one checkpoint policy.

  A checkpoint of the same map is resumed; one of another map is refused
  (``--restart`` starts over); an interrupt prints how many chunks are saved
  and the command that resumes.

  Returns:
    ``sweep``'s result, or None after an interrupt (reported; exit with
    :func:`interrupt_exit_code`).
  """
  from jaxsafe.sweep import CheckpointMismatch
  from jaxsafe.sweep.grid import stop_requested
  stop_on_signal(stop_requested)
  try:
    if stop_requested.is_set():   # a signal swallowed while JAX was imported
      raise KeyboardInterrupt
    return sweep(not args.restart)
  except CheckpointMismatch as e:
    raise InputError(f"{e} (on the command line: --restart)") from e
  except KeyboardInterrupt:
    how = interrupt_name()
    again = command_line(getattr(args, "argv", []), drop=("--restart", "--resume"))
    done = None
    if checkpoint is not None and os.path.exists(checkpoint):
      import numpy as np
      with np.load(checkpoint) as saved:
        done = saved["done"]
    if done is not None and done.any():
      print(f"jaxsafe {command}: interrupted ({how}): {int(done.sum())} of {done.size} chunks "
            f"saved in {checkpoint}; resume with: {again}", file=sys.stderr)
    else:
      print(f"jaxsafe {command}: interrupted ({how}) before any chunk was saved; nothing to "
            f"resume, run again: {again}", file=sys.stderr)
    return None


def add_degenerate_pairs_option(p) -> None:
  """``--degenerate-pairs``: Scene.from_mjcf's ``degenerate_pairs`` switch."""
  p.add_argument("--degenerate-pairs", choices=("error", "exclude", "keep"), default="error",
                 help="robot-environment pairs that can never be safe at the clearance or "
                 "never change (jaxsafe.scene.degenerate): refuse the scene (error), drop "
                 "them (exclude) or keep them")


@contextlib.contextmanager
def degenerate_pairs_refusal():
  """A scene refused for never-safe pairs, told with the option's spelling."""
  from jaxsafe.scene.degenerate import NeverSafePairsError, refusal_message
  try:
    yield
  except NeverSafePairsError as e:
    raise InputError(refusal_message(e.reports, e.clearance, "the scene",
                                     option="--degenerate-pairs {}")) from e


def check_degenerate_pairs(scene, clearance, args) -> None:
  """Refuses (InputError, one line) a clearance at which a kept pair can never be safe:
  a constant pair the scene loaded with because it cleared the model's own e_c."""
  if args.degenerate_pairs != "error":
    return
  never = scene.never_safe_pairs(clearance)
  if never:
    from jaxsafe.scene.degenerate import refusal_message
    raise InputError(refusal_message(never, clearance, "--clearance",
                                     option="--degenerate-pairs {}"))
