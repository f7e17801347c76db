"""Reading ASB results: one line per candidate, counts per reason (plain Python values)."""

from __future__ import annotations

import numpy as np

from jaxsafe.asb.check import BothStopsResult
from jaxsafe.asb.verdict import REASON_NAMES, AsbResult, Reason
from jaxsafe.scene import Scene

__all__ = ["describe_result", "reason_counts", "summarize_results"]


_PAIR_FIELDS = ("violation_pair", "min_distance_pair", "min_margin_pair", "undecided_pair")


def _check_result(who: str, result) -> None:
  if not isinstance(result, AsbResult):
    raise ValueError(f"{who}: result must be an AsbResult (from asb_check; for a "
                     f"BothStopsResult pass .asb1 or .asb2), got {type(result).__name__}")


def _check_belongs(scene: Scene, result: AsbResult) -> None:
  """ValueError where the result's pair or joint indices cannot belong to ``scene``.

  AsbResult stores no scene: this catches a result of a scene with more pairs or
  joints, not one whose indices happen to fit (pass the scene the result came from).
  """
  for field, size, what in [(f, scene.num_pairs, "pairs") for f in _PAIR_FIELDS] + [
      ("violation_joint", scene.n, "joints")]:
    v = np.asarray(getattr(result, field))
    bad = (v < -1) | (v >= size)
    if bad.any():
      raise ValueError(f"describe_result: result.{field} holds {int(v[bad].flat[0])}, but the "
                       f"scene has {size} {what}: the result is not from this scene")


def _index(who: str, i, size: int) -> int:
  """Python int of candidate index ``i`` (an integer; negative from the end)."""
  if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
    arr = np.asarray(i) if not isinstance(i, (str, bytes, bool, np.bool_, float)) else None
    if arr is None or arr.ndim != 0 or arr.dtype.kind not in "iu":
      raise ValueError(f"{who}: candidate index i must be an integer, got {i!r}")
    i = int(arr)
  if not -size <= i < size:
    raise IndexError(f"{who}: candidate index {i!r} is out of range for a batch of {size}")
  return int(i)


def describe_result(scene: Scene, result: AsbResult, i: int) -> str:
  """One line saying what happened to candidate ``i`` of a batched result.

  ``result``: an :class:`AsbResult` of ``asb_check`` on ``scene``, or a
  ``BothStopsResult`` (ASB1 and ASB2, Algorithm 2), described stop by stop.
  """
  if not isinstance(scene, Scene):
    raise ValueError(f"describe_result: scene must be a jaxsafe Scene, got {type(scene).__name__}")
  if isinstance(result, BothStopsResult):
    both = [describe_result(scene, r, i) for r in (result.asb1, result.asb2)]
    verdict = "safe" if both[0].startswith("safe") and both[1].startswith("safe") else "not safe"
    return f"{verdict}: ASB1 (full deceleration) {both[0]}; ASB2 (scaled) {both[1]}"
  _check_result("describe_result", result)
  if np.ndim(result.reason) != 1:
    raise ValueError(f"describe_result: result must be batched (reason of shape (B,)), got "
                     f"shape {np.shape(result.reason)}")
  size = int(np.size(result.reason))
  i = _index("describe_result", i, size)
  _check_belongs(scene, result)
  r = Reason(int(result.reason[i]))
  if r == Reason.SAFE:
    return (f"safe: stops in {float(result.stop_time[i]):.3f} s, min distance "
            f"{float(result.min_distance[i]):.4f} m, smallest margin to a clearance "
            f"{float(result.min_margin[i]):.4f} m ({result.evaluations[i]} evaluations)")
  msg = f"not safe: {r.name.lower()}"
  if r in (Reason.COLLISION, Reason.INITIAL_COLLISION):
    a, b = scene.pair_names(int(result.violation_pair[i]))
    msg += f" of {a!r} with {b!r} at t = {float(result.violation_time[i]):.4f} s"
  elif r == Reason.TORQUE_LIMIT:
    msg += (f" at joint {scene.joint_names[int(result.violation_joint[i])]!r} in the box "
            f"from t = {float(result.violation_time[i]):.4f} s")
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
  _check_result("reason_counts", result)
  reason = np.asarray(result.reason)
  return {REASON_NAMES[r]: int((reason == r).sum()) for r in range(len(Reason))
          if (reason == r).any()}


def summarize_results(result: AsbResult) -> dict:
  """Candidates, safe ones, counts per reason and evaluation statistics (plain numbers)."""
  _check_result("summarize_results", result)
  reason = np.asarray(result.reason)
  ev = np.asarray(result.evaluations)
  return {
      "candidates": int(reason.size),
      "safe": int((reason == Reason.SAFE).sum()),
      "reasons": reason_counts(result),
      "evaluations_mean": float(ev.mean()) if ev.size else 0.0,
      "evaluations_max": int(ev.max()) if ev.size else 0,
  }
