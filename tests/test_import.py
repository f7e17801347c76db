"""Importing jaxsafe has no JAX side effect: the backend starts at the user's first computation.

Settings that must come before JAX's backend exists (``jax.distributed.initialize``
for multi-host maps, ``jax_num_cpu_devices``, ``jax_platforms``) still work after
``import jaxsafe``. A module-level ``jnp`` array would start the backend at import.
"""

import os
import subprocess
import sys

MODULES = ("jaxsafe", "jaxsafe.cli", "jaxsafe.controller", "jaxsafe.sweep.arm",
           "jaxsafe.plotting.arm", "jaxsafe.qp", "jaxsafe.paper.experiments")


def _run_fresh(code: str) -> None:
  """Runs ``code`` in a fresh interpreter (CPU, no inherited XLA_FLAGS); fails with its stderr."""
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  env["JAX_PLATFORMS"] = "cpu"
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                        timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]


def test_import_leaves_backend_unstarted():
  code = "\n".join([f"import {m}" for m in MODULES] + [
      "import jax",
      "jax.config.update('jax_num_cpu_devices', 3)  # raises once a backend exists",
      "assert len(jax.devices('cpu')) == 3, jax.devices('cpu')",
  ])
  _run_fresh(code)


def test_import_is_lazy_and_every_public_name_resolves():
  """`import jaxsafe.cli` imports neither JAX nor MuJoCo (the command line's signal
  handler is installed before they are, --help is fast); every public name and
  submodule is still one attribute access away."""
  code = "\n".join([
      "import sys, jaxsafe, jaxsafe.cli",
      "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'mujoco', 'numpy'))",
      "assert not heavy, heavy[:5]",
      "assert set(jaxsafe.__all__) <= set(dir(jaxsafe))",
      "for name in jaxsafe.__all__:",
      "  getattr(jaxsafe, name)",
      "from jaxsafe.limits import JointLimits",
      "assert jaxsafe.JointLimits is JointLimits and jaxsafe.__version__",
      "assert callable(jaxsafe.asb.random_candidates) and callable(jaxsafe.validation.real_scalar)",
      "try:",
      "  jaxsafe.no_such_name",
      "except AttributeError as e:",
      "  assert 'no_such_name' in str(e)",
      "else:",
      "  raise AssertionError('no AttributeError')",
  ])
  _run_fresh(code)


def test_every_package_folder_is_installed():
  """pyproject.toml names every package folder of jaxsafe/ (a wheel would miss one it omits)."""
  import pathlib
  import tomllib
  root = pathlib.Path(__file__).resolve().parents[1]
  listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
  found = {".".join(p.parent.relative_to(root).parts)
           for p in (root / "jaxsafe").rglob("__init__.py") if "__pycache__" not in p.parts}
  assert found <= listed, sorted(found - listed)
