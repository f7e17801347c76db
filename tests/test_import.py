"""Importing jaxsafe has no JAX side effect: the backend starts at the user's first computation.

Settings that must come before JAX's backend exists (``jax.distributed.initialize``
for multi-host maps, ``jax_num_cpu_devices``, ``jax_platforms``) still work after
``import jaxsafe``. A module-level ``jnp`` array would start the backend at import.
"""

import os
import subprocess
import sys

MODULES = ("jaxsafe", "jaxsafe.cli", "jaxsafe.controller", "jaxsafe.sweep.arm",
           "jaxsafe.plotting_arm", "jaxsafe.qp", "jaxsafe.controller.experiments")


def test_import_leaves_backend_unstarted():
  code = "\n".join([f"import {m}" for m in MODULES] + [
      "import jax",
      "jax.config.update('jax_num_cpu_devices', 3)  # raises once a backend exists",
      "assert len(jax.devices('cpu')) == 3, jax.devices('cpu')",
  ])
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  env["JAX_PLATFORMS"] = "cpu"
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                        timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]
