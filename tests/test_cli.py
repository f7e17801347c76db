"""The asb-check command: files written, verdicts consistent, bad input named."""

import json

import numpy as np

from jaxsafe import cli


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
  assert np.all(data["min_distance"][data["safe"]] >= summary["clearance"])
  assert (out / "asb.png").stat().st_size > 10_000


def test_asb_check_rejects_bad_dt(tmp_path, capsys):
  rc = cli.main(["asb-check", "--scene", "plane", "--dt", "-1", "--out", str(tmp_path)])
  assert rc == 2
  assert "--dt must be a finite number > 0" in capsys.readouterr().err
