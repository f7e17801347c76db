"""Grid sweeps: a generic chunked, checkpointed driver and the 1-joint IVS maps.

* :mod:`jaxsafe.sweep.grid`: :func:`sweep_grid` runs any cell kernel over an
  N-D grid (chunks, progress bar, checkpoint + resume, fingerprint);
* :mod:`jaxsafe.sweep.joint`: the 1-joint kernel :func:`classify_joint_state`
  and :func:`sweep_joint` over (q, qdot);
* :mod:`jaxsafe.sweep.labels`: :class:`Region` (VS / IVS / VIABLE);
* :mod:`jaxsafe.sweep.boundaries`: continuous and discrete IVS boundaries;
* :mod:`jaxsafe.sweep.torque`: what a_max may a user declare? torque-feasible
  deceleration maps (import it from there: it loads the dynamics).
"""

from jaxsafe.sweep.boundaries import Boundaries, ivs_boundaries
from jaxsafe.sweep.grid import (CheckpointMismatch, GridResult, grid_fingerprint,
                                grid_output_bytes, sweep_grid)
from jaxsafe.sweep.joint import (CellVerdict, SweepResult, classify_joint_state,
                                 sweep_joint,
                                 sweep_joint_output_bytes)
from jaxsafe.sweep.labels import LABEL_NAMES, Region

__all__ = [
    "Region", "LABEL_NAMES",
    "CellVerdict", "SweepResult", "classify_joint_state", "sweep_joint",
    "sweep_joint_output_bytes",
    "Boundaries", "ivs_boundaries",
    "CheckpointMismatch", "GridResult", "grid_fingerprint", "grid_output_bytes",
    "sweep_grid",
]
