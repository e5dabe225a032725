"""`python -m dfm_jax.experiments.latency` on the committed bundle, a few steps: its summary.json and refusals."""

import json

import pytest

from dfm_jax.experiments import latency


def test_latency_writes_its_summary(tmp_path):
  assert latency.main(["--out", str(tmp_path / "lat"), "--steps", "120"]) == 0
  summary = json.loads((tmp_path / "lat" / "summary.json").read_text())
  assert summary["steps"] == 120 and summary["bundle"].endswith("dfm_dance.npz")
  for part in ("dancing", "transition", "all"):
    assert 0 < summary[part]["median_ms"] <= summary[part]["p99_ms"] <= summary[part]["max_ms"]
  assert summary["dancing"]["samples"] + summary["transition"]["samples"] == summary["all"]["samples"] == 120


def test_latency_refuses_bad_input(tmp_path, capsys):
  with pytest.raises(SystemExit):
    latency.main(["--out", str(tmp_path / "o"), "--steps", "0"])
  assert "at least 1" in capsys.readouterr().err
  with pytest.raises(SystemExit) as e:
    latency.main(["--out", str(tmp_path / "o"), "--bundle", str(tmp_path / "missing.npz")])
  assert e.value.code == 2 and "missing.npz" in capsys.readouterr().err and not (tmp_path / "o").exists()
