"""docs/extending.md, each recipe as a test: your own predictor (only ``predict``), your own
controller (central and per node), your own GKAE file."""

from __future__ import annotations

import json

import numpy as np
import pytest

import baselines
import predictors
from predictors.classical.constant_velocity import ConstantVelocity
from covert_uav import cli
from covert_uav.evaluation import run_episodes


# --- your own predictor: a Predictor subclass that defines only predict ----------------------

class MyConstantVelocity(predictors.Predictor):
    """Straight lines with the last velocity (the recipe of docs/extending.md)."""

    def predict(self, track, horizon):
        track = np.asarray(track, dtype=float)
        velocity = track[-1] - track[-2]
        steps = np.arange(1, horizon + 1)[:, None, None]
        return track[-1] + steps * velocity


def test_a_predictor_with_only_predict_works_batched_and_in_the_env():
    mine, reference = MyConstantVelocity(), predictors.get("constant_velocity")
    rng = np.random.default_rng(0)
    heading = rng.uniform(0, 2 * np.pi, size=(3, 1, 4))  # 3 swarms of 4 UAVs flying at 20 m/s, 0.1 s steps
    t = np.arange(10)[None, :, None]
    tracks = np.stack([500 + 2.0 * t * np.cos(heading), 500 + 2.0 * t * np.sin(heading), np.full((3, 10, 4), 300.0)], -1)
    np.testing.assert_allclose(mine.predict_batch(tracks, 7), reference.predict_batch(tracks, 7), rtol=1e-12)
    controller = baselines.get("covert_first", "hard")
    a = run_episodes(controller, "hard", [0, 1], 100, predictor=mine)
    # the registry's constant_velocity fuses every instant in a tracker; without it, it is the same model
    b = run_episodes(controller, "hard", [0, 1], 100, predictor=ConstantVelocity(tracker=False))
    for key in ("rx_ratio", "link_satisfaction", "mean_power_w"):
        np.testing.assert_allclose(getattr(a.records, key), getattr(b.records, key), rtol=1e-9, err_msg=key)


# --- your own controller ---------------------------------------------------------------------

class CappedPerNode(baselines.Controller):
    """Each node at its required power, capped so that it alone sends at most P_det / N to
    every forecast UAV: the sum at a UAV stays below P_det at the forecast."""

    name = "capped_per_node"

    def powers(self, obs):
        need = self.required_power_w(obs)
        gain = self.air_gain(obs)  # (L, N), node n to forecast UAV l
        cap = 0.999 * self.detection_threshold_w / (len(need) * gain.max(axis=0))  # 0.1%: float32 observations
        return np.minimum(np.minimum(need, cap), self.max_power_w)


class EveryNodeAtItsRequiredPower:
    """A controller that acts per node on the PettingZoo env (``acts_on = "parallel"``)."""

    acts_on = "parallel"

    def predict(self, observations, deterministic=True):
        return {agent: obs[:1] for agent, obs in observations.items()}, None  # column 0: required_action


def test_an_own_controller_runs_in_the_evaluation_and_the_benchmark(tmp_path, monkeypatch):
    result = run_episodes(CappedPerNode(baselines.get("per_node", "hard").config), "hard", [0, 1], 200, predictor="oracle")
    assert result.metrics.detection_rate == 0.0  # with the true positions the cap is a guarantee
    assert 0.0 < result.metrics.link_satisfaction < 1.0  # and it costs links on the hard preset
    monkeypatch.setitem(baselines.REGISTRY, "capped_per_node", "test_extending:CappedPerNode")
    path = tmp_path / "rows.json"
    assert cli.main(["benchmark", "--quick", "--preset", "hard", "--controllers", "capped_per_node+oracle",
                     "--no-progress", "--json", str(path)]) == 0
    (row,) = json.loads(path.read_text())["rows"]
    assert row["controller"] == "capped_per_node+oracle" and row["detection_rate"] == 0.0


def test_an_own_per_node_controller_acts_on_the_pettingzoo_env():
    per_node = run_episodes(EveryNodeAtItsRequiredPower(), "paper", [3], 50, predictor="oracle")
    assert per_node.metrics.steps == 50 and per_node.metrics.link_satisfaction > 0.9


# --- your own GKAE file ----------------------------------------------------------------------

def test_an_own_gkae_file_loads_by_path_in_python_and_on_the_command_line(tmp_path, capsys):
    from predictors.learned.gkae import GKAEPredictor

    path = tmp_path / "my_gkae.pt"
    mine = GKAEPredictor.untrained(seed=3)
    mine.save(path)
    loaded = predictors.get("gkae", path=path)
    track = np.cumsum(np.full((10, 4, 3), [20.0, 1.0, 0.0]), axis=0)
    np.testing.assert_allclose(loaded.predict(track, 20), mine.predict(track, 20), rtol=1e-6)
    assert not np.allclose(loaded.predict(track, 20), predictors.get("gkae").predict(track, 20))
    with pytest.raises(ValueError, match="'last_seen' has no model file"):
        predictors.get("last_seen", path=path)
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        predictors.get("gkae", path=tmp_path / "nope.pt")

    assert cli.main(["simulate", "--steps", "5", "--predictor", f"gkae:{path}", "--no-plot",
                     "--json", str(tmp_path / "sim.json")]) == 0
    assert json.loads((tmp_path / "sim.json").read_text())["args"]["predictor"] == f"gkae:{path}"
    rows_path = tmp_path / "rows.json"
    assert cli.main(["benchmark", "--quick", "--preset", "paper", "--controllers", "covert_first+gkae",
                     "--model", f"gkae={path}", "--no-progress", "--json", str(rows_path)]) == 0
    (row,) = json.loads(rows_path.read_text())["rows"]
    assert row["predictor"] == "gkae"
    eval_path = tmp_path / "errors.json"
    assert cli.main(["eval-predictors", "--flights", "1", "--predictors", "gkae", "--model", f"gkae={path}",
                     "--json", str(eval_path), "--no-sensed"]) == 0
    scores = json.loads(eval_path.read_text())["rows"]
    assert [r["status"] for r in scores] == ["ok"] * 3
    assert cli.main(["benchmark", "--quick", "--controllers", "covert_first+gkae", "--model",
                     f"gkae={tmp_path / 'nope.pt'}", "--no-progress", "--json", str(rows_path)]) == 2
    assert "nope.pt does not exist" in capsys.readouterr().err
