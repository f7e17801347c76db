"""Command line: ``jaxsafe <command> ...``.

Commands:
  sweep-joint   label a (q, qdot) grid of one joint as VS / IVS / viable and
                write sweep.npz, sweep.png and summary.json.
  sweep         map a 2-D slice of the whole arm's e-state space in a scene
                (certified ASB checks per cell); sweep.npz, sweep.png, summary.json.
  asb-check     check maximum-deceleration stops (ASB, Sect. 4.5) of a batch of
                robot e-states in an MJCF scene; write asb.npz, asb.png and
                summary.json.
  torque-map    the largest a_max whose stops the motors can make (torque limits)
                over a 2-D slice or random viable states, against the declared
                a_max; amax.npz, amax.png, summary.json.
  simulate      run one of the paper's experiments (Sect. 5) in closed loop
                with the safe controller; figures and results.json.

Bad input never gives a traceback: one line ``jaxsafe <command>: error: ...``
on stderr and exit code 2 (so does running out of memory). Ctrl-C gives exit
code 130 and SIGTERM 143, at any time: the sweeps stop before their next chunk
(their checkpoint holds every finished one) and print the command that
resumes. Importing this package imports neither JAX nor MuJoCo (the commands
import them inside ``run``), so ``--help`` is fast and ``main`` installs its
signal handlers before JAX is imported. On CPU the commands compile with XLA's
classic emitters (``common.CPU_COMPILE_FLAG``; an ``XLA_FLAGS`` that names the
setting is left alone).
"""

from __future__ import annotations

import argparse
import os
import sys
import zipfile

from jaxsafe.cli import asb_check, common, simulate, sweep, sweep_joint, torque_map

__all__ = ["main", "build_parser"]

# Errors that mean "bad input or environment", reported in one line (exit 2).
_INPUT_ERRORS = (ValueError, OSError, zipfile.BadZipFile, EOFError, common.InputError)


def build_parser() -> argparse.ArgumentParser:
  parser = common.ArgumentParser(
      prog="jaxsafe", description="Motion safety for multibody robots (Rubrecht et al. 2012).",
      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
  sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
  sweep_joint.add_parser(sub)
  sweep.add_parser(sub)
  asb_check.add_parser(sub)
  torque_map.add_parser(sub)
  simulate.add_parser(sub)
  return parser


def _one_line(error: BaseException) -> str:
  text = str(error) or type(error).__name__
  if isinstance(error, KeyError) and error.args:
    text = str(error.args[0])
  return " ".join(text.split())


def main(argv=None) -> int:
  """Runs one command; returns the exit code (0 done, 2 bad input, 130 Ctrl-C, 143 SIGTERM)."""
  argv = list(sys.argv[1:] if argv is None else argv)
  with common.signal_handlers() as received:
    args = build_parser().parse_args(argv)
    args.argv = argv
    common.prefer_fast_cpu_compile()
    out = getattr(args, "out", None)
    new_out = isinstance(out, str) and not os.path.exists(out)
    try:
      code = _run(args, received)
    finally:
      if new_out:
        _remove_if_empty(out)
    return code


def _remove_if_empty(path: str) -> None:
  """A run refused or stopped before it wrote anything leaves no empty --out directory."""
  try:
    os.rmdir(path)       # only ever removes an empty directory
  except OSError:
    pass


def _run(args, received) -> int:
  """The command, with bad input, memory and signals turned into exit codes."""
  try:
    code = args.func(args)
  except Exception as e:   # KeyboardInterrupt is not an Exception: see below
    # a signal's KeyboardInterrupt raised inside a C extension's import (numpy's,
    # while JAX loads) surfaces as an ImportError or another error: still Ctrl-C
    if received:
      print(f"jaxsafe {args.command}: interrupted ({common.interrupt_name()})",
            file=sys.stderr)
      return common.interrupt_exit_code()
    if isinstance(e, MemoryError):
      print(f"jaxsafe {args.command}: error: out of memory ({_one_line(e)}); use a coarser "
            "grid or a smaller batch", file=sys.stderr)
      return 2
    if isinstance(e, _INPUT_ERRORS):
      print(f"jaxsafe {args.command}: error: {_one_line(e)}", file=sys.stderr)
      return 2
    raise
  except KeyboardInterrupt:
    print(f"jaxsafe {args.command}: interrupted ({common.interrupt_name()})", file=sys.stderr)
    return common.interrupt_exit_code()
  # a signal whose KeyboardInterrupt was swallowed never ends with exit code 0
  if received and code == 0:
    print(f"jaxsafe {args.command}: interrupted ({common.interrupt_name()}); the outputs may "
          "be incomplete, run the command again", file=sys.stderr)
    return common.interrupt_exit_code()
  return code


if __name__ == "__main__":
  sys.exit(main())
