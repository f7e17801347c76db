"""Test configuration: float64 available everywhere; tests pass explicit dtypes.

Tests marked ``@pytest.mark.slow`` (long compiles or long runs; CI runs them
with ``-m slow`` after the README command) are left out of a plain
``python -m pytest`` run. They run whenever the command line selects tests
itself: ``-m`` (``-m slow``, ``-m ""`` for everything), ``-k`` or test ids
(``tests/test_pinned.py::test_scenes_and_asb_pinned``).

The plain run (the README's test command) compiles with XLA's backend
optimization level 0 (``--xla_backend_optimization_level=0``) and XLA CPU's
classic elemental emitters instead of its MLIR fusion emitters
(``--xla_cpu_use_fusion_emitters=false``): code generation is most of a test's
compile time on 2 cores, and the suite runs each program a few times only (the
whole set: 9.0 -> 5.7 min on the 2-core VM with the first flag; the second
halves what is left of the certified check's compile, 3.3-3.7 -> 1.8-1.9 s,
and takes ``tests/test_asb.py`` from 98 to 56 s). The HLO passes (fusion,
simplification) are the same; results may differ in the last bits where a sum
is fused or reassociated differently, which no test may depend on. Runs that
select tests themselves (the slow set, a test id) keep XLA's defaults, so CI
compiles both ways. An ``XLA_FLAGS`` that names either flag itself is left
alone.
"""

import os
import shutil

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
os.environ.setdefault("MPLBACKEND", "Agg")

import tempfile  # noqa: E402
import uuid  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jaxsafe.cli.common import CPU_COMPILE_FLAG  # noqa: E402  (starts no JAX backend)

FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=0", CPU_COMPILE_FLAG)


def pytest_configure(config):
  """The plain run's optimization level (module docstring), and a compilation
  cache for this run only (fresh each run; pytest-xdist's workers share it
  through the run's id): tests that build the same program through new jit
  wrappers compile it once."""
  # before any backend exists (test modules are imported later); xdist's
  # workers, started after this, inherit the environment
  if (not hasattr(config, "workerinput") and not _selects_itself(config)
      and not any(flag.split("=")[0] in os.environ["XLA_FLAGS"] for flag in FAST_COMPILE_FLAGS)):
    os.environ["XLA_FLAGS"] += " " + " ".join(FAST_COMPILE_FLAGS)
  if hasattr(config, "workerinput"):
    run_id = config.workerinput["testrunuid"]
  elif getattr(config.option, "numprocesses", None):
    config.option.testrunuid = config.option.testrunuid or uuid.uuid4().hex
    run_id = config.option.testrunuid
  else:
    run_id = uuid.uuid4().hex
  config._jaxsafe_cache_dir = os.path.join(tempfile.gettempdir(), f"jaxsafe-test-xla-{run_id}")
  jax.config.update("jax_compilation_cache_dir", config._jaxsafe_cache_dir)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)


def _selects_itself(config) -> bool:
  """Whether the command line chose tests by marker, keyword or test id."""
  explicit_ids = any("::" in str(arg) for arg in config.args)
  return bool(config.option.markexpr or config.option.keyword or explicit_ids
              or "-m" in config.invocation_params.args)


def pytest_collection_modifyitems(config, items):
  if _selects_itself(config):
    return
  slow = [item for item in items if item.get_closest_marker("slow") is not None]
  if slow:
    config.hook.pytest_deselected(items=slow)
    items[:] = [item for item in items if item.get_closest_marker("slow") is None]
    config._jaxsafe_slow_deselected = len(slow)


def pytest_unconfigure(config):
  if not hasattr(config, "workerinput"):  # the main process, after every worker finished
    shutil.rmtree(config._jaxsafe_cache_dir, ignore_errors=True)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
  used = [flag for flag in FAST_COMPILE_FLAGS if flag in os.environ.get("XLA_FLAGS", "")]
  if used:
    terminalreporter.write_line(f"compiled with {' '.join(used)} (tests/conftest.py says why)")
  n = getattr(config, "_jaxsafe_slow_deselected", 0)
  if n:
    terminalreporter.write_line(f"{n} slow tests left out; run them with: python -m pytest -m slow")


@pytest.fixture
def interrupt_after_saves(monkeypatch):
  """``install(chunks, interrupt) -> saves``: wraps the sweep checkpoint writer so that
  ``interrupt()`` is called once the checkpoint holds ``chunks`` chunks; ``saves`` gets
  one entry per write (writes go on after the interrupt, for the resumed run)."""
  from jaxsafe.sweep import grid
  save = grid._save_checkpoint

  def install(chunks, interrupt):
    saves = []

    def save_then_interrupt(*args, **kwargs):
      save(*args, **kwargs)
      saves.append(1)
      if len(saves) == chunks:
        interrupt()
    monkeypatch.setattr(grid, "_save_checkpoint", save_then_interrupt)
    return saves
  return install
