"""Reading ASB results: one line per candidate, counts per reason (plain Python values)."""

from __future__ import annotations

import numpy as np

from jaxsafe.asb.verdict import REASON_NAMES, AsbResult, Reason
from jaxsafe.scene import Scene

__all__ = ["describe_result", "reason_counts", "summarize_results", "describe", "summarize"]


def describe_result(scene: Scene, result: AsbResult, i: int) -> str:
  """One line saying what happened to candidate ``i`` of a batched result."""
  size = int(np.size(result.reason))
  if np.ndim(result.reason) != 1:
    raise ValueError(f"describe_result: result must be batched (reason of shape (B,)), got "
                     f"shape {np.shape(result.reason)}")
  if not isinstance(i, (int, np.integer)) or isinstance(i, bool) or not -size <= i < size:
    raise IndexError(f"describe_result: candidate index {i!r} is out of range for a batch of "
                     f"{size}")
  r = Reason(int(result.reason[i]))
  if r == Reason.SAFE:
    return (f"safe: stops in {float(result.stop_time[i]):.3f} s, min distance "
            f"{float(result.min_distance[i]):.4f} m, smallest margin to a clearance "
            f"{float(result.min_margin[i]):.4f} m ({result.evaluations[i]} evaluations)")
  msg = f"not safe: {r.name.lower()}"
  if r in (Reason.COLLISION, Reason.INITIAL_COLLISION):
    a, b = scene.pair_names(int(result.violation_pair[i]))
    msg += f" of {a!r} with {b!r} at t = {float(result.violation_time[i]):.4f} s"
  elif r == Reason.POSITION_LIMIT:
    msg += (f" of joint {scene.joint_names[int(result.violation_joint[i])]!r} at "
            f"t = {float(result.violation_time[i]):.4f} s")
  elif r == Reason.UNDECIDED:
    msg += f" (certified up to {float(result.certified_until[i]):.4f} s"
    p = int(result.undecided_pair[i])
    if p >= 0:
      a, b = scene.pair_names(p)
      msg += (f"; waiting on {a!r} with {b!r} up to "
              f"t = {float(result.undecided_time[i]):.4f} s")
    msg += ")"
  return msg


def reason_counts(result: AsbResult) -> dict:
  """``{reason name: candidates}`` for the reasons present, in :class:`Reason` order."""
  reason = np.asarray(result.reason)
  return {REASON_NAMES[r]: int((reason == r).sum()) for r in range(len(Reason))
          if (reason == r).any()}


def summarize_results(result: AsbResult) -> dict:
  """Candidates, safe ones, counts per reason and evaluation statistics (plain numbers)."""
  reason = np.asarray(result.reason)
  ev = np.asarray(result.evaluations)
  return {
      "candidates": int(reason.size),
      "safe": int((reason == Reason.SAFE).sum()),
      "reasons": reason_counts(result),
      "evaluations_mean": float(ev.mean()) if ev.size else 0.0,
      "evaluations_max": int(ev.max()) if ev.size else 0,
  }


# Old names, kept for one release.
describe = describe_result
summarize = summarize_results
