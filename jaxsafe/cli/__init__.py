"""Command line: ``jaxsafe <command> ...``.

Commands:
  sweep-joint   label a (q, qdot) grid of one joint as VS / IVS / viable and
                write sweep.npz, sweep.png and summary.json.
  asb-check     check maximum-deceleration stops (ASB, Sect. 4.5) of a batch of
                robot e-states in an MJCF scene; write asb.npz, asb.png and
                summary.json.
"""

from __future__ import annotations

import argparse
import sys

from jaxsafe.cli import asb_check, sweep_joint

__all__ = ["main"]


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(
      prog="jaxsafe", description="Motion safety for multibody robots (Rubrecht et al. 2012).")
  sub = parser.add_subparsers(dest="command", required=True)
  sweep_joint.add_parser(sub)
  asb_check.add_parser(sub)
  return parser


def main(argv=None) -> int:
  parser = build_parser()
  args = parser.parse_args(argv)
  try:
    return args.func(args)
  except ValueError as e:
    print(f"jaxsafe {args.command}: error: {e}", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
