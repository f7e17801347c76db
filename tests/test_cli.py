"""The asb-check command: files written, verdicts consistent, bad input named in one line."""

import json
import pathlib
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jaxsafe import cli
from jaxsafe.cli import asb_check as asb_check_cli
from jaxsafe.scene import BUNDLED_SCENES

# One hinge with a range, a capsule link and a sphere obstacle; no jaxsafe tags.
UNTAGGED_XML = textwrap.dedent("""\
  <mujoco>
    <worldbody>
      <geom name="post" type="sphere" size="0.05" pos="0 0.8 0"/>
      <body name="link">
        <joint name="swing" axis="0 0 1" range="-3 3"/>
        <geom name="rod" type="capsule" size="0.01" fromto="0.1 0 0 1 0 0"/>
      </body>
    </worldbody>
  </mujoco>""")


def _refused(capsys, argv, *words):
  """Runs the CLI; asserts exit code 2 and ONE stderr line naming the problem."""
  rc = cli.main(argv)
  err = capsys.readouterr().err
  assert rc == 2, err
  assert "Traceback" not in err
  lines = [line for line in err.splitlines() if line.strip()]
  assert len(lines) == 1, err
  assert lines[0].startswith("jaxsafe asb-check: error: ")
  for word in words:
    assert word in lines[0], (word, lines[0])
  return lines[0]


def test_asb_check_writes_npz_png_summary(tmp_path):
  out = tmp_path / "asb"
  rc = cli.main(["asb-check", "--scene", "plane", "--batch", "64", "--out", str(out)])
  assert rc == 0
  data = np.load(out / "asb.npz")
  summary = json.loads((out / "summary.json").read_text())
  assert summary["candidates"] == 64 == data["safe"].shape[0]
  assert summary["safe"] == int(data["safe"].sum())
  # safe only with reason 0 and a clearance above e_c along the evaluated stop
  assert np.all(data["reason"][data["safe"]] == 0)
  # ... of the closest pair's own kind: e_c for environment pairs, the self clearance for self pairs
  from jaxsafe.scene import load_bundled_scene
  scene = load_bundled_scene("plane")
  pair = data["min_distance_pair"][data["safe"]]
  needed = np.where(scene.pair_is_self[pair], scene.self_clearance, summary["clearance"])
  assert np.all(data["min_distance"][data["safe"]] >= needed)
  assert summary["clearance_source"].startswith("model")
  assert (out / "asb.png").stat().st_size > 10_000


def test_asb_check_rejects_bad_dt(tmp_path, capsys):
  rc = cli.main(["asb-check", "--scene", "plane", "--dt", "-1", "--out", str(tmp_path)])
  assert rc == 2
  assert "--dt must be a finite number > 0" in capsys.readouterr().err


@pytest.mark.parametrize("option, value", [
    ("--dt", "0"), ("--dt", "nan"), ("--alpha", "0"), ("--alpha", "1.5"),
    ("--clearance", "-0.01"), ("--budget", "0"), ("--batch", "0"), ("--v-max", "-1"),
    ("--envelope", "-0.1"), ("--seed", "-1"),
])
def test_bad_options_are_refused_before_any_work(tmp_path, capsys, option, value):
  _refused(capsys, ["asb-check", "--scene", "plane", option, value, "--out", str(tmp_path)],
           option, value)


def test_unknown_scene_lists_the_bundled_ones(tmp_path, capsys):
  line = _refused(capsys, ["asb-check", "--scene", "cutterhed", "--out", str(tmp_path)],
                  "cutterhed")
  assert all(name in line for name in BUNDLED_SCENES)
  assert asb_check_cli.BUNDLED == BUNDLED_SCENES


def test_a_refused_run_leaves_no_empty_out_directory(tmp_path, capsys):
  """Refused after the scene loads: the --out directory it made is gone; one that
  existed before, or holds files, stays."""
  new = tmp_path / "new"
  assert cli.main(["sweep", "--scene", "plane", "--slice", "phase:no_such_joint",
                   "--out", str(new)]) == 2
  assert "no_such_joint" in capsys.readouterr().err
  assert not new.exists()
  kept = tmp_path / "kept"
  kept.mkdir()
  (kept / "notes.txt").write_text("mine")
  assert cli.main(["sweep", "--scene", "plane", "--slice", "phase:no_such_joint",
                   "--out", str(kept)]) == 2
  assert (kept / "notes.txt").read_text() == "mine"


def test_out_pointing_at_a_file_is_refused(tmp_path, capsys):
  f = tmp_path / "taken"
  f.write_text("x")
  _refused(capsys, ["asb-check", "--scene", "plane", "--out", str(f)], "--out", "taken",
           "not a directory")


def _states_case(tmp_path, kind):
  path = tmp_path / "states.npz"
  if kind == "missing":
    return tmp_path / "nowhere.npz", ("--states", "nowhere.npz", "no such file")
  if kind == "keys":
    np.savez(path, pos=np.zeros((2, 1)), vel=np.zeros((2, 1)))
    return path, ("--states", "no array q", "qdot", "pos")
  if kind == "empty":
    np.savez(path, q=np.zeros((0, 1)), qdot=np.zeros((0, 1)))
    return path, ("--states", "0 states")
  if kind == "text":
    path.write_text("q = 1, 2, 3\n")
    return path, ("--states", "states.npz", "not a NumPy .npz file")
  if kind == "corrupt":
    path.write_bytes(b"PK\x03\x04 not really a zip")
    return path, ("--states", "states.npz", "not a NumPy .npz file")
  if kind == "columns":
    np.savez(path, q=np.zeros((2, 3)), qdot=np.zeros((2, 3)))
    return path, ("--states", "q must have shape (B, 1)", "got (2, 3)")
  if kind == "xml":        # np.load would call it pickled data
    path = tmp_path / "scene.xml"
    path.write_text("<mujoco/>\n")
    return path, ("--states", "scene.xml", "not a NumPy .npz file", "q (B, n)")
  if kind == "complex":
    np.savez(path, q=np.zeros((2, 1), complex), qdot=np.zeros((2, 1)))
    return path, ("--states", "q must be a real", "complex")
  raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing", "keys", "empty", "text", "corrupt", "columns",
                                  "complex", "xml"])
def test_bad_states_file_is_named_in_one_line(tmp_path, capsys, kind):
  path, words = _states_case(tmp_path, kind)
  _refused(capsys, ["asb-check", "--scene", "plane", "--joints", "j1_azimuth",
                    "--states", str(path), "--out", str(tmp_path / "out")], *words)


def test_untagged_model_needs_limits_options_and_notes_the_clearance(tmp_path, capsys):
  model = tmp_path / "untagged.xml"
  model.write_text(UNTAGGED_XML)
  base = ["asb-check", "--scene", str(model), "--batch", "8", "--mode", "sampled",
          "--out", str(tmp_path / "out")]
  _refused(capsys, base, "--v-max", "--a-max")
  _refused(capsys, base + ["--v-max", "1.0"], "--a-max")
  _refused(capsys, base + ["--v-max", "1", "2", "--a-max", "1"], "--v-max takes one value", "got 2")
  rc = cli.main(base + ["--v-max", "1.0", "--a-max", "2.0"])
  captured = capsys.readouterr()
  assert rc == 0, captured.err
  assert "clearance e_c = 0 m" in captured.err
  summary = json.loads((tmp_path / "out" / "summary.json").read_text())
  assert summary["clearance"] == 0.0 and summary["clearance_source"].startswith("default 0")
  assert summary["candidates"] == 8


def test_ctrl_c_exits_130_without_traceback(tmp_path, capsys, monkeypatch):
  def interrupt(args):
    raise KeyboardInterrupt
  monkeypatch.setattr(asb_check_cli, "_load_scene", interrupt)
  rc = cli.main(["asb-check", "--scene", "plane", "--out", str(tmp_path)])
  err = capsys.readouterr().err
  assert rc == 130 and "interrupted" in err and "Traceback" not in err


def test_a_swallowed_ctrl_c_never_exits_0(tmp_path, capsys, monkeypatch):
  # JAX's gc callback swallows a KeyboardInterrupt raised inside it; main remembers the signal
  def swallowed(args):
    try:
      signal.raise_signal(signal.SIGINT)
    except KeyboardInterrupt:
      pass
    return 0
  monkeypatch.setattr(asb_check_cli, "run", swallowed)
  # the handler main found is put back (default_int_handler in a terminal, SIG_IGN
  # in a job started in the background by a non-interactive shell)
  before = signal.getsignal(signal.SIGINT)
  rc = cli.main(["asb-check", "--out", str(tmp_path)])
  assert rc == 130 and "interrupted" in capsys.readouterr().err
  assert signal.getsignal(signal.SIGINT) is before


def test_help_shows_defaults_and_out_is_required(capsys):
  with pytest.raises(SystemExit) as e:
    cli.main(["asb-check", "--help"])
  assert e.value.code == 0
  text = capsys.readouterr().out
  assert "(default: 48)" in text and "(default: certified)" in text
  assert "random seed" in text and "(default: None)" not in text
  with pytest.raises(SystemExit) as e:
    cli.main(["asb-check"])
  assert e.value.code == 2 and "--out" in capsys.readouterr().err


def test_quiet_drops_only_the_warp_import_lines():
  code = textwrap.dedent("""\
    import importlib.util, sys
    spec = importlib.util.spec_from_file_location("quiet", "jaxsafe/_quiet.py")
    quiet = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(quiet)
    assert "jax" not in sys.modules and "mujoco" not in sys.modules
    import mujoco.mjx
    print("still printed")
    """)
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, check=True, cwd=pathlib.Path(__file__).parents[1])
  assert "Failed to import" not in out.stdout + out.stderr
  assert "still printed" in out.stdout


def test_commands_prefer_the_fast_cpu_compile_unless_xla_flags_name_it():
  from jaxsafe.cli.common import CPU_COMPILE_FLAG, prefer_fast_cpu_compile
  env = {}
  prefer_fast_cpu_compile(env)
  assert env["XLA_FLAGS"] == CPU_COMPILE_FLAG
  env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
  prefer_fast_cpu_compile(env)
  assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=4 {CPU_COMPILE_FLAG}"
  env = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}   # the user's choice stays
  prefer_fast_cpu_compile(env)
  assert env["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"


def test_simulate_writes_results_figures_and_refuses_bad_input(tmp_path, capsys):
  """``jaxsafe simulate`` (experiment 1, compatible F_P', 0.3 s): results.json with
  the issue's keys and the paper's figures, a PNG and the trace per mode; bad
  options are refused in one line."""
  out = tmp_path / "sim"
  rc = cli.main(["simulate", "--experiment", "1", "--mode", "compatible", "--duration", "0.3",
                 "--out", str(out)])
  assert rc == 0
  results = json.loads((out / "results.json").read_text())
  for key in ("max_joint_limit_overshoot_rad", "min_distance_m", "collisions",
              "infeasible_steps", "asb_takeovers", "chatter", "paper"):
    assert key in results, key
  assert results["mode"] == "compatible" and results["experiment"] == 1
  assert results["modes"] == ["compatible"]
  assert results["summary"]["compatible"]["collisions"] == results["collisions"]
  assert results["max_joint_limit_overshoot_rad"] == 0.0 and results["collisions"] == 0
  assert set(results["chatter"]) == {"acceleration_total_variation_per_s",
                                     "asb_takeovers_per_s", "task_stop_switches_per_s"}
  assert (out / "experiment1_compatible.png").stat().st_size > 10_000
  trace = np.load(out / "experiment1_compatible.npz")
  assert trace["q"].shape == (151, 3) and trace["self_distance"].shape == (151,)
  capsys.readouterr()
  for argv, word in ((["--dt", "-1"], "--dt"), (["--duration", "0"], "--duration"),
                     (["--substeps", "0"], "--substeps"), (["--substeps", "100000000"], "--substeps"),
                     (["--dt", "1e10"], "at least one control period"),
                     (["--duration", "1e12"], "shorten the run"),
                     (["--duration", "inf"], "--duration")):
    rc = cli.main(["simulate", "--experiment", "1", "--out", str(tmp_path / "bad")] + argv)
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and word in err, err


@pytest.mark.parametrize("argv, words", [
    (["sweep", "--slice", "phase:1", "--q", "nan", "0", "0", "0", "0", "0"], ("--q", "nan")),
    (["sweep", "--slice", "phase:1", "--alpha", "2"], ("--alpha", "2")),
    (["sweep", "--slice", "phase:1", "--budget", "0"], ("--budget", "0")),
    (["sweep", "--slice", "phase:1", "--dt", "-1"], ("--dt", "-1")),
    (["sweep", "--slice", "phase:1", "--max-memory", "0"], ("--max-memory",)),
    (["sweep", "--slice", "phase:1", "--grid", "100000", "100000", "--max-memory", "4"],
     ("--grid 100000 100000 needs about", "GiB", "--max-memory 4")),
    (["simulate", "--experiment", "1", "--dt", "10"], ("--dt 10", "longer than the run")),
    (["simulate", "--experiment", "1", "--substeps", "8"], ("--substeps", "--execution mjx")),
    (["simulate", "--experiment", "2", "--servo-time-constant", "0.05"],
     ("--servo-time-constant", "--execution mjx")),
    (["simulate", "--experiment", "1", "--smooth-policy", "drop"],
     ("--smooth-policy", "experiment 3")),
    (["simulate", "--experiment", "3", "--mode", "alg1", "--smooth-policy", "drop"],
     ("--smooth-policy", "Algorithm 2")),
    (["simulate", "--experiment", "1", "--execution", "mjx", "--substeps", "0"], ("--substeps",)),
])
def test_options_are_named_and_none_is_silently_ignored(tmp_path, capsys, argv, words):
  rc = cli.main(argv + ["--out", str(tmp_path / "out")])
  err = capsys.readouterr().err
  lines = [line for line in err.splitlines() if line.strip()]
  assert rc == 2 and len(lines) == 1 and lines[0].startswith(f"jaxsafe {argv[0]}: error: "), err
  for word in words:
    assert word in lines[0], (word, lines[0])
  assert "base_q" not in err and "asb_check" not in err


@pytest.mark.parametrize("command", [["sweep", "--slice", "phase:1", "--grid", "6", "6"],
                                     ["simulate", "--experiment", "1"]])
def test_out_pointing_at_a_file_is_refused_by_every_command(tmp_path, capsys, command):
  f = tmp_path / "taken"
  f.write_text("x")
  rc = cli.main(command + ["--out", str(f)])
  err = capsys.readouterr().err
  assert rc == 2 and "--out" in err and "not a directory" in err and "Errno" not in err, err
