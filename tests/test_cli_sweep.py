"""sweep-joint: a checkpoint left by another sweep is refused by name; --restart starts over."""

import json

import numpy as np

from jaxsafe import cli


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
