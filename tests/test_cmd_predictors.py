"""make-dataset, train-gkae and eval-family end to end on a tiny budget."""

from __future__ import annotations

import json

import pytest

from covert_uav import cli
from predictors.training.datasets import dataset_meta


def test_make_dataset_train_and_eval_family_end_to_end(tmp_path):
    data = tmp_path / "d.npz"
    assert cli.main(["make-dataset", "--out", str(data), "--members", "circles,flock:2", "--flights", "1",
                     "--val-flights", "1", "--test-flights", "1", "--flight-steps", "120", "--max-uavs", "4"]) == 0
    meta = dataset_meta(data)
    assert meta["config"]["members"] == ["circles", "flock"] and meta["config"]["weights"] == [1.0, 2.0]
    model = tmp_path / "g.pt"
    assert cli.main(["train-gkae", "--dataset", str(data), "--out", str(model), "--epochs", "1", "--hidden", "8",
                     "--koopman-dim", "4", "--batch-uavs", "32", "--quiet"]) == 0
    out = tmp_path / "r.json"
    assert cli.main(["eval-family", "--dataset", str(data), "--predictors", f"constant_turn,gkae={model}",
                     "--preset-flights", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    rows = {(r["member"], r["predictor"]): r for r in result["rows"]}
    assert set(rows) == {(m, p) for m in ("circles", "flock", "preset:flocking") for p in ("constant_turn", "gkae")}
    flock = rows[("flock", "constant_turn")]
    assert flock["ratio_to_constant_turn"]["80"] == pytest.approx(1.0)
    lo, hi = flock["ci95_m"]["80"]
    assert lo <= flock["rmse_m"]["80"] <= hi
    assert result["training"]["gkae"]["epochs_done"] == 1


def test_bad_member_weight_is_an_error(tmp_path, capsys):
    assert cli.main(["make-dataset", "--out", str(tmp_path / "d.npz"), "--members", "circles:x"]) == 2
    assert "weight of 'circles'" in capsys.readouterr().err
