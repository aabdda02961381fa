"""Learned controllers: features and reward by hand, training and exact resume,
policy-file checks, the shipped policies, the shared policy on the PettingZoo env."""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from scripts import load_script
import covert_env  # noqa: F401  registers CovertComm-v0
from baselines.rl_features import central_rows, gate_action, node_rows, central_row_size, node_row_size
from baselines.rl_policy import MODELS_DIR, RLPolicy, load_policy
from baselines.rl_shared import SharedRLPolicy
from baselines.rl_training import TrainSpec, checkpoint_dir, latest_checkpoint, node_rewards, save_model, train
from covert_env.config import make_config
from covert_uav import cli

torch.set_num_threads(1)

TINY = dict(preset="hard_flocking", predictor="constant_velocity", n_envs=1, n_steps=16, episode_steps=16,
            batch_size=100, n_epochs=1)


def _weights(model):
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.fixture(scope="module")
def central_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("central") / "ppo.zip"
    train(TrainSpec(**TINY, env_steps=32), out, log_path=out.with_suffix(".csv"), note=lambda m: None)
    return out


# ------------------------------------------------------------------- by hand

def test_gate_keeps_the_closed_form_or_silences():
    required = np.array([0.3, -0.2, 0.9])
    np.testing.assert_array_equal(gate_action(np.array([0.5, -0.1, 0.0]), required), np.float32([0.3, -1.0, -1.0]))


def test_central_rows_rank_nodes_at_each_uav():
    config = make_config("paper", num_nodes=6, num_uavs=1, required_links=2)
    pdet_dbm = 10 * np.log10(config.detection.detection_threshold_w) + 30
    req = np.array([-10.0, -20.0, -30.0, -40.0, -50.0, -60.0])
    gain = np.full((1, 6), pdet_dbm + 10.0)  # contribution_db = req + 10: 0, -10, ..., -50 dB over P_det
    obs = {"required_power_dbm": req, "uav_gain_db": gain, "uav_forecast": np.array([[300.0, 400.0, 150.0]]),
           "node_xy": np.zeros((6, 2)), "forecast_age": np.array([0.5]), "required_action": np.linspace(-0.5, 0.5, 6)}
    rows = central_rows(obs, config)
    assert rows.shape == (6, central_row_size(config))
    contrib = np.array([0.0, -10.0, -20.0, -30.0, -40.0, -50.0])
    aggregate = 10 * np.log10((10 ** (contrib / 10)).sum())
    weaker = [10 * np.log10((10 ** (contrib[n:] / 10)).sum()) for n in range(6)]
    np.testing.assert_allclose(rows[:, 0], contrib / 10, atol=1e-5)
    np.testing.assert_allclose(rows[:, 1], aggregate / 10, atol=1e-5)
    np.testing.assert_allclose(rows[:, 2], np.array(weaker) / 10, atol=1e-5)
    np.testing.assert_allclose(rows[:, 3], 0.5, atol=1e-6)  # 500 m horizontal
    np.testing.assert_allclose(rows[:, 4], 0.5, atol=1e-6)  # forecast age; no warden-side column
    np.testing.assert_allclose(rows[:, 5], np.linspace(-0.5, 0.5, 6), atol=1e-6)
    # the strongest node's "weaker sum" is the aggregate; batch axes give the same rows
    assert rows[0, 2] == pytest.approx(rows[0, 1])
    batched = central_rows({k: np.stack([v, v]) for k, v in obs.items()}, config)
    np.testing.assert_array_equal(batched[1], rows)


def test_node_rows_sort_uavs_by_contribution():
    config = make_config("hard")
    env = covert_env.parallel_env(config=config, predictor="constant_velocity")
    obs, _ = env.reset(seed=3)
    raw = np.stack([obs[a] for a in env.possible_agents])
    rows = node_rows(raw, config)
    L = config.uav.num_uavs
    assert rows.shape == (25, node_row_size(config))
    assert np.all(np.diff(rows[:, :L], axis=1) <= 0)  # strongest UAV first
    np.testing.assert_array_equal(rows[:, -1], raw[:, 0])  # required_action last


def test_node_reward_blames_by_share_at_the_detecting_uav():
    config = make_config("paper", num_nodes=6, num_uavs=2, required_links=2)
    pdet = config.detection.detection_threshold_w
    # UAV 0 100 m above node 0, UAV 1 far away; node 0 sends 3 P_det*d^2 worth, node 1 one P_det*d^2 at 100 m
    nodes = np.zeros((1, 6, 3))
    nodes[0, :, 0] = [0.0, 0.0, 5000, 5000, 5000, 5000]
    nodes[0, 1, 1] = 0.0
    uav = np.array([[[0.0, 0.0, 100.0], [9e6, 9e6, 100.0]]])
    power = np.zeros((1, 6))
    power[0, 0], power[0, 1] = 3 * pdet * 1e4, 1 * pdet * 1e4
    info = {"tx_power": power, "uav_positions": uav, "node_positions": nodes, "out_links": np.array([[2, 1, 0, 0, 2, 0]])}
    r = node_rewards(config, info, detection_weight=1.0)[0]
    lam = 6 * config.reward.detection_penalty
    mu = config.reward.power_penalty * power[0] / config.ground.max_power_w
    np.testing.assert_allclose(r, np.array([1 - lam * 0.75, -lam * 0.25, 0, 0, 1, 0]) - mu, rtol=1e-9)
    power[0, 0] = 0.5 * pdet * 1e4  # aggregate 1.5 P_det -> 0.5 + 1.0: still detected; 0.5 alone at node 1 stays
    r2 = node_rewards(config, {**info, "tx_power": power}, 2.0)[0]
    assert r2[0] == pytest.approx(1 - 2 * lam / 3 - mu[0] / 6, rel=1e-9)


# ----------------------------------------------------------- train and resume

def test_resumed_run_gives_the_uninterrupted_weights(tmp_path, central_file):
    whole = load_policy(central_file, "central")[0]
    out = tmp_path / "part.zip"
    train(TrainSpec(**TINY, env_steps=16), out, note=lambda m: None)
    first = load_policy(out, "central")[0]
    assert latest_checkpoint(checkpoint_dir(out)).name == "step_000000016.zip"
    notes = []
    train(TrainSpec(**TINY, env_steps=32), out, resume=True, note=notes.append)
    assert "resuming from" in notes[0] and "at 16 env steps" in notes[0]
    resumed = load_policy(out, "central")[0]
    for key, value in _weights(whole).items():
        assert torch.equal(resumed.policy.state_dict()[key], value), key
    assert not torch.equal(first.policy.state_dict()["action_net.weight"], whole.policy.state_dict()["action_net.weight"])
    other = tmp_path / "seed.zip"
    train(TrainSpec(**{**TINY, "preset": "hard_flocking"}, env_steps=32, seed=1), other, note=lambda m: None)
    assert not torch.equal(load_policy(other, "central")[0].policy.state_dict()["action_net.weight"],
                           whole.policy.state_dict()["action_net.weight"])


def test_resume_refuses_a_checkpoint_of_another_run(tmp_path):
    out = tmp_path / "r.zip"
    train(TrainSpec(**TINY, env_steps=16), out, note=lambda m: None)
    with pytest.raises(ValueError, match="another run.*detection_weight"):
        train(TrainSpec(**TINY, env_steps=32, detection_weight=5.0), out, resume=True, note=lambda m: None)


def test_train_rl_command_writes_policy_metadata_and_curve(tmp_path):
    out = tmp_path / "cmd.zip"
    rc = cli.main(["train-rl", "--algo", "gate", "--preset", "hard", "--predictor", "constant_velocity", "--timesteps", "32",
                   "--n-envs", "1", "--n-steps", "16", "--episode-steps", "16", "--batch-size", "100",
                   "--no-progress", "--out", str(out)])
    assert rc == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert (meta["preset"], meta["predictor"], meta["env_steps_done"], meta["seed"]) == ("hard", "constant_velocity", 32, 0)
    assert meta["wall_s"] > 0 and meta["command"].startswith("covert-uav train-rl --algo gate --preset hard ")
    assert meta["command"].endswith(f"--no-progress --out {out}")  # the arguments given to cli.main, not the test runner's
    lines = out.with_suffix(".csv").read_text().splitlines()
    assert lines[0].startswith("env_steps,wall_s,reward,detection_rate,link_satisfaction")
    assert [int(line.split(",")[0]) for line in lines[1:]] == [16, 32]


# ------------------------------------------------------------ policy files

def test_policy_acts_within_the_action_space(central_file):
    config = make_config("hard_flocking")
    policy = RLPolicy(config, path=central_file)
    env = gym.make("CovertComm-v0", config=config, predictor="constant_velocity")
    obs, _ = env.reset(seed=5)
    for _ in range(5):
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action)
        assert np.all((action == -1.0) | (action == obs["required_action"]))
        obs, *_ = env.step(action)


def test_a2c_file_with_the_projects_metadata_is_refused(tmp_path, central_file):
    from stable_baselines3 import A2C

    model = A2C("MlpPolicy", "Pendulum-v1", device="cpu")
    model.covert_rl = load_policy(central_file, "central")[1]
    model.save(tmp_path / "a2c.zip", include=["covert_rl"])
    with pytest.raises(ValueError, match=r"a2c\.zip.*does not hold a PPO model"):
        RLPolicy(make_config("hard_flocking"), path=tmp_path / "a2c.zip")


def test_policy_for_another_scenario_is_refused_naming_the_fields(central_file):
    with pytest.raises(ValueError, match=r"ppo\.zip.*another scenario.*mobility: trained 'flocking', scenario 'paper'"):
        RLPolicy(make_config("hard"), path=central_file)
    with pytest.raises(ValueError, match=r"ppo\.zip.*preset 'hard_flocking', not on preset 'hard'"):
        RLPolicy(make_config("hard_flocking"), path=central_file, preset="hard")
    with pytest.raises(ValueError, match=r"ppo\.zip.*N=25 ground nodes.*num_nodes=10"):
        RLPolicy(make_config("hard_flocking", num_nodes=10), path=central_file, check_scenario=False)
    RLPolicy(make_config("hard"), path=central_file, check_scenario=False)  # deliberately elsewhere: allowed


def test_edited_weights_wrong_kind_and_bad_files_are_refused(tmp_path, central_file):
    model, meta = load_policy(central_file, "central")
    with torch.no_grad():
        model.policy.action_net.bias += 0.01
    model.covert_rl = meta  # the old digest, saved by SB3's writer: no file digest
    model.save(tmp_path / "edited.zip", include=["covert_rl"])
    config = make_config("hard_flocking")
    with pytest.raises(ValueError, match=r"edited\.zip.*no file digest"):
        RLPolicy(config, path=tmp_path / "edited.zip")
    with pytest.raises(ValueError, match=r"ppo\.zip.*is a rl_gate \(central unit\) policy.*rl_gate_shared"):
        SharedRLPolicy(config, path=central_file)
    (tmp_path / "bad.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"bad\.zip.*not a Stable-Baselines3 model zip"):
        RLPolicy(config, path=tmp_path / "bad.zip")
    with pytest.raises(FileNotFoundError, match="nope.zip"):
        RLPolicy(config, path=tmp_path / "nope.zip")
    with pytest.raises(ValueError, match="matches no preset"):
        RLPolicy(make_config("hard", target_snr_db=14.0))


SHIPPED = sorted(MODELS_DIR.glob("ppo_*.zip"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_policy_loads_and_acts_on_its_preset(path):
    assert path.stat().st_size < 500_000
    data = json.loads(zipfile.ZipFile(path).read("data"))["covert_rl"]
    assert json.loads(path.with_suffix(".json").read_text()) == data
    config = make_config(data["preset"])
    if data["kind"] == "shared":
        policy = SharedRLPolicy(config, preset=data["preset"], predictor=data["predictor"])
        env = covert_env.parallel_env(config=config, predictor=data["predictor"])
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            actions, _ = policy.predict(obs)
            assert all(env.action_space(a).contains(v) for a, v in actions.items())
            obs, *_ = env.step(actions)
    else:
        policy = RLPolicy(config, predictor=data["predictor"])  # picked for the config's preset
        assert policy.path == path
        env = gym.make("CovertComm-v0", config=config, predictor=data["predictor"])
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            action, _ = policy.predict(obs)
            assert env.action_space.contains(action)
            obs, *_ = env.step(action)


# ------------------------------------------------------------- shared policy

def test_shared_policy_acts_through_the_parallel_env_for_its_n_only(tmp_path):
    out = tmp_path / "shared.zip"
    train(TrainSpec(**{**TINY, "kind": "shared"}, env_steps=16), out, note=lambda m: None)
    config = make_config("hard_flocking")
    policy = SharedRLPolicy(config, path=out)
    assert policy.acts_on == "parallel"
    env = covert_env.parallel_env(config=config, predictor="constant_velocity")
    obs, _ = env.reset(seed=2)
    actions, _ = policy.predict(obs)
    assert set(actions) == set(env.possible_agents)
    assert all(env.action_space(a).contains(v) for a, v in actions.items())
    env.step(actions)
    small = covert_env.parallel_env(preset="hard_flocking", num_nodes=10, predictor="constant_velocity")
    obs10, _ = small.reset(seed=2)
    with pytest.raises(ValueError, match=r"trained for N=25 nodes.*got observations for 10 agent"):
        policy.predict(obs10)
    with pytest.raises(ValueError, match=r"shared\.zip.*N=25 ground nodes.*num_nodes=10"):
        SharedRLPolicy(make_config("hard_flocking", num_nodes=10), path=out, check_scenario=False)
    with pytest.raises(ValueError, match="dict of agent observations"):
        policy.predict(np.zeros(5))


# -------------------------------------------------------------------- RLlib

def test_rllib_one_iteration_writes_a_checkpoint_that_eval_rl_loads(tmp_path, capsys):
    if "rllib" in os.environ.get("COVERT_INTEGRATIONS", ""):  # CI's RLlib venv: required there
        import ray.rllib  # noqa: F401
    else:
        pytest.importorskip("ray.rllib", reason="Ray RLlib is an optional extra (CI installs it in a venv of its own)")
    out = tmp_path / "rllib_ckpt"
    rc = cli.main(["train-rl", "--engine", "rllib", "--algo", "gate", "--kind", "shared", "--preset", "hard_flocking",
                   "--predictor", "constant_velocity", "--timesteps", "20", "--n-steps", "20",
                   "--episode-steps", "20", "--batch-size", "100", "--no-progress", "--out", str(out)])
    assert rc == 0 and (out / "covert_rl.json").is_file()
    capsys.readouterr()
    rc = cli.main(["eval-rl", "--policy", str(out), "--preset", "hard_flocking", "--seeds", "1", "--steps", "5",
                   "--no-references"])
    assert rc == 0
    assert "rl_gate_shared" in capsys.readouterr().out
    # resume: restores the algorithm from the folder and trains on to the new step count
    rc = cli.main(["train-rl", "--engine", "rllib", "--algo", "gate", "--kind", "shared", "--preset", "hard_flocking",
                   "--predictor", "constant_velocity", "--timesteps", "40", "--n-steps", "20",
                   "--episode-steps", "20", "--batch-size", "100", "--no-progress", "--out", str(out), "--resume"])
    assert rc == 0
    assert "resuming from" in capsys.readouterr().err
    assert json.loads((out / "covert_rl.json").read_text())["env_steps"] == 40


def test_rllib_trains_the_plain_shared_power_policy_and_eval_rl_loads_it(tmp_path, capsys):
    if "rllib" in os.environ.get("COVERT_INTEGRATIONS", ""):  # CI's RLlib venv: required there
        import ray.rllib  # noqa: F401
    else:
        pytest.importorskip("ray.rllib", reason="Ray RLlib is an optional extra (CI installs it in a venv of its own)")
    out = tmp_path / "rllib_power"
    rc = cli.main(["train-rl", "--engine", "rllib", "--algo", "ppo", "--kind", "shared", "--preset", "hard_flocking",
                   "--predictor", "constant_velocity", "--timesteps", "20", "--n-steps", "20",
                   "--episode-steps", "20", "--batch-size", "100", "--no-progress", "--out", str(out)])
    assert rc == 0
    meta = json.loads((out / "covert_rl.json").read_text())
    assert (meta["controller"], meta["action"]) == ("rl_power_shared", "ppo")
    capsys.readouterr()
    rc = cli.main(["eval-rl", "--policy", str(out), "--preset", "hard_flocking", "--seeds", "1", "--steps", "5",
                   "--no-references", "--json", str(tmp_path / "e.json")])
    assert rc == 0 and "rl_power_shared" in capsys.readouterr().out
    row = json.loads((tmp_path / "e.json").read_text())["results"]["rl_power_shared"]
    assert 0.0 <= row["link_satisfaction"] <= 1.0


# ----------------------------------------------------------------- examples

def test_learning_curve_example_plots_training_logs(tmp_path, central_file):
    module = load_script("benchmarks/rl_learning_curves.py")
    np.testing.assert_allclose(module.running_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])
    (tmp_path / "ppo_tiny.csv").write_text(central_file.with_suffix(".csv").read_text())
    out = tmp_path / "curves.png"
    assert module.main(module.Args(models=str(tmp_path), out=str(out), window=2)) == ["ppo_tiny"]
    assert out.stat().st_size > 10_000


def test_eval_rl_runs_a_policy_file_and_the_references(central_file, tmp_path, capsys):
    out = tmp_path / "eval.json"
    rc = cli.main(["eval-rl", "--policy", str(central_file), "--preset", "hard_flocking", "--predictor",
                   "constant_velocity", "--seeds", "1", "--steps", "5", "--json", str(out)])
    assert rc == 0
    results = json.loads(out.read_text())["results"]
    assert set(results) == {"rl_gate", "per_node", "covert_first", "silence", "full_power"}
    assert results["silence"]["link_satisfaction"] == 0.0
    assert results["full_power"]["link_satisfaction"] >= results["per_node"]["link_satisfaction"]
    assert "rl_gate " in capsys.readouterr().out
