"""The README's code runs as written.

* every ```python block is executed, in order, in one namespace (the blocks
  build on each other, as a reader would run them);
* the quickstart's main command runs (its install step is what this suite
  runs in);
* every other ``jaxsafe ...`` command line of a ```bash block is parsed by the
  real argument parser (each command also has its own tests in test_cli*.py),
  and every ``python benchmarks/...`` line names a script whose ``--help``
  lists each option used.
"""

import os
import re
import shlex
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()


def _blocks(language):
  return re.findall(rf"```{language}\n(.*?)```", README, re.S)


def _command_lines():
  lines = []
  for block in _blocks("bash"):
    for line in block.splitlines():
      line = line.split("  #")[0].strip()
      if line:
        lines.append(line)
  return lines


def test_readme_has_code():
  assert len(_blocks("python")) >= 3
  assert any(line.startswith("pip install -e .") for line in _command_lines())


@pytest.mark.slow
def test_python_blocks_run_as_written(tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)          # blocks may write figures
  namespace = {}
  for i, block in enumerate(_blocks("python")):
    exec(compile(block, f"README.md python block {i}", "exec"), namespace)


@pytest.mark.slow
def test_quickstart_main_command_runs(tmp_path):
  first = next(line for line in _command_lines() if line.startswith("pip install -e . &&"))
  command = first.split("&&", 1)[1].strip()
  assert command.startswith("jaxsafe ")
  from jaxsafe import cli
  cwd = os.getcwd()
  os.chdir(tmp_path)
  try:
    assert cli.main(shlex.split(command)[1:]) == 0
  finally:
    os.chdir(cwd)
  out = tmp_path / shlex.split(command)[-1]
  for name in ("sweep.npz", "sweep.png", "summary.json"):
    assert (out / name).is_file(), name


def test_command_lines_parse():
  from jaxsafe import cli
  parser = cli.build_parser()
  commands = [line for line in _command_lines() if line.startswith("jaxsafe ")]
  assert commands, "the README shows no jaxsafe command"
  for line in commands:
    try:
      parser.parse_args(shlex.split(line)[1:])
    except SystemExit as e:   # argparse exits on an unknown option
      pytest.fail(f"README command does not parse ({e}): {line}")


def test_benchmark_lines_name_real_options():
  lines = [line for line in _command_lines() if line.startswith("python benchmarks/")]
  assert lines
  scripts = sorted({shlex.split(line)[1] for line in lines})
  for script in scripts:
    assert os.path.isfile(os.path.join(ROOT, script)), script
  # one --help per script, all at once (each imports jax: seconds apiece)
  procs = {script: subprocess.Popen([sys.executable, os.path.join(ROOT, script), "--help"],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT))
           for script in scripts}
  helps = {}
  for script, proc in procs.items():
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, (script, err[-2000:])
    helps[script] = out
  for line in lines:
    words = shlex.split(line)
    for word in words[2:]:
      if word.startswith("--"):
        assert word.split("=")[0] in helps[words[1]], f"{word} is not an option of {words[1]}"