"""sweep-joint: bad input in one line, memory refused up front, Ctrl-C saves and resumes."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxsafe.sweep
from jaxsafe import cli
from jaxsafe.sweep import grid as grid_module

FIELDS = ("label", "stop_margin", "naive_infeasible", "compatible_admissible", "q", "v")


def _refused(capsys, argv, *words):
  rc = cli.main(argv)
  err = capsys.readouterr().err
  assert rc == 2, err
  assert "Traceback" not in err
  lines = [line for line in err.splitlines() if line.strip()]
  assert len(lines) == 1 and lines[0].startswith("jaxsafe sweep-joint: error: "), err
  for word in words:
    assert word in lines[0], (word, lines[0])
  return lines[0]


def test_cli_refuses_a_foreign_checkpoint_and_restarts_on_request(tmp_path, capsys):
  out = tmp_path / "sweep"
  out.mkdir()
  partial = out / "sweep.partial.npz"
  np.savez(partial, fingerprint=json.dumps({"kernel": "another sweep"}), done=np.zeros(8, bool))
  args = ["sweep-joint", "--grid", "500", "500", "--no-progress", "--out", str(out)]
  assert cli.main(args) == 2
  err = capsys.readouterr().err
  assert "differ" in err and "--restart" in err and "kernel" in err
  assert partial.exists()                           # refused: nothing overwritten
  assert cli.main(args + ["--restart"]) == 0
  assert not partial.exists()                       # the CLI removes its own partial file
  assert np.load(out / "sweep.npz")["label"].shape == (500, 500)


@pytest.mark.parametrize("content", [b"PK\x03\x04 truncated zip", b"plain text, not npz\n"])
def test_unreadable_checkpoint_is_named_with_the_restart_hint(tmp_path, capsys, content):
  out = tmp_path / "sweep"
  out.mkdir()
  (out / "sweep.partial.npz").write_bytes(content)
  _refused(capsys, ["sweep-joint", "--grid", "500", "500", "--no-progress", "--out", str(out)],
           "sweep.partial.npz", "not a readable sweep checkpoint", "--restart")


def test_grid_beyond_memory_is_refused_with_the_estimate(tmp_path, capsys):
  line = _refused(capsys, ["sweep-joint", "--grid", "100000", "100000", "--out", str(tmp_path)],
                  "--grid 100000 100000", "GiB", "--max-memory")
  gib = float(line.split("needs about ")[1].split()[0])
  assert gib > 100   # 1e10 cells x (11 bytes of results + the plot's copies)
  _refused(capsys, ["sweep-joint", "--grid", "401", "401", "--max-memory", "0.0001",
                    "--out", str(tmp_path)], "--max-memory 0.0001")


@pytest.mark.parametrize("argv, words", [
    (["--grid", "1", "50"], ("--grid", "1 x 50")),
    (["--dt", "0"], ("--dt", "> 0")),
    (["--v-max", "inf"], ("--v-max",)),
    (["--q-min", "2"], ("q_min",)),
    (["--float32", "--dt", "1e-50"], ("dt = 1e-50 is 0.0 in float32",)),
    (["--q-min=-1e308", "--q-max=1e308"], ("q_grid", "too wide to grid")),
])
def test_bad_options_are_one_line(tmp_path, capsys, argv, words):
  _refused(capsys, ["sweep-joint", *argv, "--out", str(tmp_path)], *words)


def test_out_pointing_at_a_file_is_refused(tmp_path, capsys):
  f = tmp_path / "file"
  f.write_text("")
  _refused(capsys, ["sweep-joint", "--out", str(f)], "--out", "not a directory")


def test_ctrl_c_saves_the_checkpoint_prints_the_resume_command_and_resumes(
    tmp_path, capsys, interrupt_after_saves):
  args = ["sweep-joint", "--grid", "500", "500", "--no-progress"]

  def ctrl_c():
    raise KeyboardInterrupt     # Ctrl-C inside the sweep loop, after chunk 3 is saved
  interrupt_after_saves(3, ctrl_c)
  out = tmp_path / "resumed"
  rc = cli.main(args + ["--out", str(out)])
  err = capsys.readouterr().err
  assert rc == 130 and "Traceback" not in err
  assert "3 of 8 chunks saved" in err and "resume with: jaxsafe sweep-joint" in err
  assert str(out) in err
  with np.load(out / "sweep.partial.npz") as partial:
    assert int(partial["done"].sum()) == 3
  assert cli.main(args + ["--out", str(out)]) == 0
  assert cli.main(args + ["--out", str(tmp_path / "whole")]) == 0
  resumed, whole = np.load(out / "sweep.npz"), np.load(tmp_path / "whole" / "sweep.npz")
  for f in FIELDS:
    np.testing.assert_array_equal(resumed[f], whole[f])


def test_a_swallowed_ctrl_c_stops_before_the_next_chunk(tmp_path, capsys, interrupt_after_saves):
  # Python swallows a KeyboardInterrupt raised inside a gc callback (JAX's): the
  # handler's flag still stops the loop, as a normal Ctrl-C does
  def swallowed():
    try:
      signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
      pass
  saved = interrupt_after_saves(3, swallowed)
  out = tmp_path / "sweep"
  rc = cli.main(["sweep-joint", "--grid", "500", "500", "--no-progress", "--out", str(out)])
  err = capsys.readouterr().err
  assert rc == 130 and len(saved) == 3, err
  assert "3 of 8 chunks saved" in err and "resume with: jaxsafe sweep-joint" in err
  assert not (out / "sweep.npz").exists()
  assert not grid_module.stop_requested.is_set()     # main clears it for the next run


def _wait_for_sigterm_handler(pid, timeout=60.0):
  """Until the process catches SIGTERM (main's handlers are installed; Linux /proc)."""
  end = time.monotonic() + timeout
  while time.monotonic() < end:
    try:
      with open(f"/proc/{pid}/status") as f:
        caught = next(int(line.split()[1], 16) for line in f if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
      time.sleep(1.0)     # no /proc: a second is enough on an idle machine
      return
    if caught >> (signal.SIGTERM - 1) & 1:
      return
    time.sleep(0.01)


def test_ctrl_c_while_jax_is_imported_is_one_line_and_exit_130(tmp_path):
  """A real SIGINT while the command imports JAX (before the fix: a traceback, or
  swallowed in a gc callback and the run finished with exit code 0)."""
  proc = subprocess.Popen([sys.executable, "-m", "jaxsafe.cli", "sweep-joint", "--grid", "600",
                           "600", "--no-progress", "--out", str(tmp_path / "out")],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env={k: v for k, v in os.environ.items() if k != "XLA_FLAGS"})
  _wait_for_sigterm_handler(proc.pid)
  time.sleep(0.5)       # into `import jax` (seconds)
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=300)
  lines = [line for line in err.splitlines() if line.strip()]
  assert proc.returncode == 130, err
  assert len(lines) == 1 and lines[0].startswith("jaxsafe sweep-joint: interrupted (Ctrl-C)"), err


@pytest.mark.parametrize("surfaced_as", [ImportError, RuntimeError])
def test_ctrl_c_surfacing_as_another_error_is_still_one_line_and_exit_130(
    surfaced_as, monkeypatch, capsys):
  """A SIGINT whose KeyboardInterrupt a C extension turns into another error (numpy's
  import raises ImportError): at any moment of the run, the same one line and 130."""
  from jaxsafe.cli import sweep_joint

  def run(args):
    try:
      signal.raise_signal(signal.SIGINT)   # through main's real handler
    except KeyboardInterrupt as e:
      raise surfaced_as("during import of numpy._core") from e
  monkeypatch.setattr(sweep_joint, "run", run)
  assert cli.main(["sweep-joint", "--no-progress", "--out", "unused"]) == 130
  err = capsys.readouterr().err.strip().splitlines()
  assert err == ["jaxsafe sweep-joint: interrupted (Ctrl-C)"]


def test_an_error_without_a_signal_is_not_called_an_interrupt(monkeypatch):
  from jaxsafe.cli import sweep_joint

  def run(args):
    raise RuntimeError("a real bug")
  monkeypatch.setattr(sweep_joint, "run", run)
  with pytest.raises(RuntimeError, match="a real bug"):
    cli.main(["sweep-joint", "--no-progress", "--out", "unused"])


def test_an_interrupted_checkpoint_write_leaves_no_temporary_file(tmp_path, capsys, monkeypatch):
  replace = os.replace

  def interrupted(src, dst):
    if str(src).endswith(".tmp.npz"):
      raise KeyboardInterrupt
    return replace(src, dst)
  monkeypatch.setattr(grid_module.os, "replace", interrupted)
  out = tmp_path / "sweep"
  rc = cli.main(["sweep-joint", "--grid", "500", "500", "--no-progress", "--out", str(out)])
  assert rc == 130 and "before any chunk was saved" in capsys.readouterr().err
  assert not out.exists()     # nothing saved: no temporary file, and no empty --out left


def test_a_tampered_checkpoint_is_called_invalid(tmp_path, capsys, interrupt_after_saves):
  args = ["sweep-joint", "--grid", "500", "500", "--no-progress", "--out", str(tmp_path)]
  def interrupt():
    raise KeyboardInterrupt
  interrupt_after_saves(2, interrupt)
  assert cli.main(args) == 130
  partial = tmp_path / "sweep.partial.npz"
  with np.load(partial) as saved:
    arrays = dict(saved)
  arrays["label"] = arrays["label"][:2]          # same fingerprint, a short array
  np.savez(partial, **arrays)
  capsys.readouterr()
  _refused(capsys, args, "sweep.partial.npz", "is invalid", "label", "--restart")


def test_out_of_memory_is_one_line(tmp_path, capsys, monkeypatch):
  # what numpy raises when --max-memory is set above the memory there is
  def allocate(*a, **k):
    raise MemoryError("Unable to allocate 74.5 GiB for an array with shape (100000, 100000) "
                      "and data type float64")
  monkeypatch.setattr(jaxsafe.sweep, "sweep_joint", allocate)
  _refused(capsys, ["sweep-joint", "--grid", "1000", "1000", "--max-memory", "1e9",
                    "--out", str(tmp_path)], "out of memory", "74.5 GiB")


@pytest.mark.parametrize("value", ["-1e-1", "-1e300", "-.5", "-2"])
def test_negative_numbers_are_option_values(value):
  args = cli.build_parser().parse_args(["sweep-joint", "--q-min", value, "--out", "x"])
  assert args.q_min == float(value)
  args = cli.build_parser().parse_args(["sweep", "--slice", "phase:0", "--q", value, "0",
                                        "--out", "x"])
  assert args.q == [float(value), 0.0]


def test_help_is_complete(capsys):
  with pytest.raises(SystemExit):
    cli.main(["sweep-joint", "--help"])
  text = capsys.readouterr().out
  assert "(default: 0.002)" in text and "--max-memory" in text and "resumes" in text
