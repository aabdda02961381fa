"""Plain RL on the native action: rows and reward by hand, the network's symmetries, the
trainer's exact resume, policy-file checks, the shipped power policies, the command."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import covert_env
from baselines.power_net import central_rows, make_net, row_size
from baselines.ppo_power import PowerSpec, Rows, checkpoint_dir, latest_checkpoint, node_rewards, train
from baselines.rl_power import (MODELS_DIR, PowerPolicy, SharedPowerPolicy, load_power_policy, power_policy_path,
                                shipped_power_presets)
from covert_env.config import make_config
from covert_env.wrappers import scale_central
from covert_uav import cli

torch.set_num_threads(1)

TINY = dict(preset="hard_flocking", predictor="constant_velocity", num_envs=2, rollout_steps=8, episode_steps=16,
            minibatches=2, hidden=16, eval_envs=1, eval_steps=4, eval_every=1, checkpoint_every=1)


@pytest.fixture(scope="module")
def central_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("power") / "rl_power.pt"
    train(PowerSpec(**TINY, env_steps=64), out, note=lambda m: None)
    return out


def _weights(net):
    return {k: v.clone() for k, v in net.state_dict().items()}


# ------------------------------------------------------------------- by hand

def test_node_rewards_from_the_envs_reward_terms():
    """blame_share=0: r_n = N x the env's reward minus the other nodes' link and power terms
    (which node n's action cannot change), step by step, detected or not; blame_share=1: the
    same total detection charge, split by each node's part of what the detecting UAV hears."""
    env = gym.make_vec("covert_env:CovertComm-v0", num_envs=3, preset="hard_flocking", predictor="oracle")
    obs, _ = env.reset(seed=4)
    config = env.unwrapped.config
    rw, g = config.reward, config.ground
    detected = 0
    for step in range(30):
        action = obs["required_action"] if step % 3 else np.ones((3, 25), np.float32)  # full power: detected
        obs, reward, _, _, info = env.step(action)
        r = node_rewards(config, info, blame_share=0.0)
        own = rw.satisfaction_reward * (info["out_links"] >= g.required_links) - rw.power_penalty * info["tx_power"] / g.max_power_w
        others = own.sum(axis=1, keepdims=True) - own
        np.testing.assert_allclose(r, 25 * reward[:, None] - others, rtol=1e-9, atol=1e-9)
        blamed = node_rewards(config, info, blame_share=1.0)  # the same total charge, split differently
        np.testing.assert_allclose(blamed.sum(axis=1), r.sum(axis=1), rtol=1e-9, atol=1e-6)
        detected += int(info["detected"].sum())
    assert detected >= 10
    # by hand: two nodes under one detecting UAV, 3:1 of what it hears; the others silent
    cfg = make_config("paper", num_nodes=4, num_uavs=1, required_links=1)
    info = {"tx_power": np.array([[3e-3, 1e-3, 0.0, 0.0]]), "detection_probability": np.array([1.0]),
            "out_links": np.array([[1, 0, 1, 0]]), "uav_positions": np.array([[[0.0, 0.0, 100.0]]]),
            "node_positions": np.zeros((1, 4, 3)), "uav_detection_probability": np.array([[1.0]])}
    mu = cfg.reward.power_penalty * info["tx_power"][0] / cfg.ground.max_power_w
    exact = lambda w=1.0: node_rewards(cfg, info, w, blame_share=0.0)[0]
    np.testing.assert_allclose(exact(), np.array([1 - 4, -4, 1 - 4, -4]) - mu, rtol=1e-12)
    np.testing.assert_allclose(exact(2.0), np.array([1 - 8, -8, 1 - 8, -8]) - mu)
    np.testing.assert_allclose(node_rewards(cfg, info, blame_share=1.0)[0], np.array([1 - 16 * 0.75, -16 * 0.25, 1, 0]) - mu,
                               rtol=1e-12)
    half = node_rewards(cfg, info, blame_share=0.5)[0]  # half exact, half by blame
    np.testing.assert_allclose(half, np.array([1 - 2 - 8 * 0.75, -2 - 8 * 0.25, 1 - 2, -2]) - mu, rtol=1e-12)
    info["detection_probability"] = np.array([0.25])  # a radiometer's graded probability
    np.testing.assert_allclose(exact(), np.array([0, -1, 0, -1]) - mu, rtol=1e-12)
    with pytest.raises(ValueError, match="blame_share must be <= 1.0"):
        PowerSpec(blame_share=1.5).validate()


def test_central_rows_regroup_the_scaled_observation_per_node():
    env = covert_env.CovertCommEnv(preset="hard")
    obs, _ = env.reset(seed=0)
    config = env.config
    rows = central_rows(obs, config)
    s = scale_central(obs, config)
    N, L = 25, 4
    assert rows.shape == (N, row_size(config, "central")) == (N, 5 + 4 * L + N)
    for n in (0, 17):
        expected = np.concatenate([[s["required_action"][n], s["required_power_dbm"][n]], s["node_xy"][n],
                                   s["uav_gain_db"][:, n], s["link_threshold_dbm"][n], s["uav_forecast"].ravel(),
                                   s["forecast_age"]])
        np.testing.assert_array_equal(rows[n], expected.astype(np.float32))
    batched = central_rows({k: np.stack([v, v]) for k, v in obs.items()}, config)
    np.testing.assert_array_equal(batched[1], rows)


def test_shared_rows_are_the_parallel_envs_own_observations():
    """The trainer's batched node rows equal what each PettingZoo agent observes, over an episode."""
    spec = PowerSpec(**{**TINY, "kind": "shared"})
    rows_env = Rows(spec, 2)
    par = [covert_env.parallel_env(preset="hard_flocking", predictor="constant_velocity") for _ in range(2)]
    rows = rows_env.reset([11, 12])
    obs = [p.reset(seed=s)[0] for p, s in zip(par, (11, 12))]
    rng = np.random.default_rng(0)
    for _ in range(90):  # across a sensing instant
        for b in range(2):
            np.testing.assert_array_equal(rows[b], np.stack([obs[b][a] for a in par[b].possible_agents]))
        a = rng.uniform(-1, 1, (2, 25)).astype(np.float32)
        rows, _, _ = rows_env.step(a)
        obs = [p.step({f"node_{i}": a[b, i:i + 1] for i in range(25)})[0] for b, p in enumerate(par)]


def test_network_is_shared_over_nodes_and_the_shared_actor_sees_its_own_row_only():
    torch.manual_seed(0)
    central, shared = make_net(30, "central", 16), make_net(30, "shared", 16)
    with torch.no_grad():
        for p in list(central.parameters()) + list(shared.parameters()):
            p.normal_(0.0, 0.5)  # away from the small initial actor output
    x = torch.randn(4, 7, 30)
    perm = torch.randperm(7)
    m, v = central(x)
    m2, v2 = central(x[:, perm])
    torch.testing.assert_close(m2, m[:, perm])
    torch.testing.assert_close(v2, v[:, perm])
    changed = x.clone()
    changed[:, 3] += 1.0  # another node's row changes the central actor, not the shared one
    assert not torch.allclose(central.act_mean(changed)[:, 0], m[:, 0])
    torch.testing.assert_close(shared.act_mean(changed)[:, 0], shared.act_mean(x)[:, 0])
    torch.testing.assert_close(shared.act_mean(x[:, :1]), shared.act_mean(x)[:, :1])


# ----------------------------------------------------------- train and resume

def test_resumed_run_gives_the_uninterrupted_weights(tmp_path, central_file):
    whole, meta = load_power_policy(central_file, "central")
    out = tmp_path / "part.pt"
    train(PowerSpec(**TINY, env_steps=32), out, note=lambda m: None)
    assert latest_checkpoint(checkpoint_dir(out)).name == "episode_000001.pt"
    first = load_power_policy(out, "central")[0]
    notes = []
    train(PowerSpec(**TINY, env_steps=64), out, resume=True, note=notes.append)
    assert "resuming from" in notes[0] and "at 32 env steps" in notes[0]
    resumed, meta2 = load_power_policy(out, "central")
    for key, value in _weights(whole).items():
        assert torch.equal(resumed.state_dict()[key], value), key
    assert not torch.equal(first.state_dict()["actor.out.weight"], whole.state_dict()["actor.out.weight"])
    assert meta2["env_steps"] == meta["env_steps"] == 64
    other = tmp_path / "seed.pt"
    train(PowerSpec(**TINY, env_steps=32, seed=1), other, note=lambda m: None)
    assert not torch.equal(load_power_policy(other, "central")[0].state_dict()["encoder.0.weight"],
                           first.state_dict()["encoder.0.weight"])


def test_a_run_stopped_early_ships_the_checkpoints_policy_and_its_curve(tmp_path, central_file):
    """A run killed past a checkpoint (its CSV has later rows), resumed with a smaller budget, writes the
    policy of that checkpoint (the weights of an uninterrupted run of that budget) and the curve up to it."""
    out = tmp_path / "stopped.pt"  # episodes of 2 envs x 16 steps = 32 env steps
    train(PowerSpec(**{**TINY, "checkpoint_every": 2}, env_steps=128), out, note=lambda m: None)
    (checkpoint_dir(out) / "episode_000004.pt").unlink()  # as if killed after episode 4's log row
    assert len(out.with_suffix(".csv").read_text().splitlines()) == 1 + 4
    notes = []
    train(PowerSpec(**{**TINY, "checkpoint_every": 2}, env_steps=64), out, resume=True, note=notes.append)
    assert "at 64 env steps" in notes[0]
    lines = out.with_suffix(".csv").read_text().splitlines()
    assert [int(line.split(",")[0]) for line in lines[1:]] == [32, 64]
    for key, value in _weights(load_power_policy(central_file, "central")[0]).items():
        assert torch.equal(load_power_policy(out, "central")[0].state_dict()[key], value), key
    assert json.loads(out.with_suffix(".json").read_text())["env_steps"] == 64


def test_best_eval_selection_and_learning_rate_schedule_resume_exactly(tmp_path):
    """select="best_eval" writes the weights of the held-out evaluation with the highest reward: those
    of the same run stopped there; the learning rate falls linearly over std_decay_steps; resumed = whole."""
    spec = dict(TINY, learning_rate=1e-2, learning_rate_final=1e-4, std_decay_steps=96, log_std_init=-1.0)
    whole = tmp_path / "whole.pt"  # episodes of 2 envs x 16 steps = 32 env steps
    train(PowerSpec(**spec, env_steps=128, select="best_eval"), whole, note=lambda m: None)
    meta = json.loads(whole.with_suffix(".json").read_text())
    rows = list(csv.DictReader(whole.with_suffix(".csv").open()))
    rewards = [float(r["eval_reward"]) for r in rows]
    assert meta["selected"]["episode"] == 1 + int(np.argmax(rewards)) < 4  # here not the last (so not "last")
    assert meta["selected"]["eval_reward"] == pytest.approx(max(rewards), abs=1e-6) and meta["env_steps"] == 128
    state = torch.load(latest_checkpoint(checkpoint_dir(whole)), weights_only=False)
    done = min(1.0, (3 * 32 + 16) / 96)  # the last rollout of episode 4
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-2 + (1e-4 - 1e-2) * done)
    stopped = tmp_path / "stopped.pt"
    train(PowerSpec(**spec, env_steps=32 * meta["selected"]["episode"]), stopped, note=lambda m: None)
    for key, value in _weights(load_power_policy(stopped, "central")[0]).items():
        assert torch.equal(load_power_policy(whole, "central")[0].state_dict()[key], value), key
    part = tmp_path / "part.pt"
    train(PowerSpec(**spec, env_steps=64, select="best_eval"), part, note=lambda m: None)
    train(PowerSpec(**spec, env_steps=128, select="best_eval"), part, resume=True, note=lambda m: None)
    assert json.loads(part.with_suffix(".json").read_text())["selected"] == meta["selected"]
    for key, value in _weights(load_power_policy(whole, "central")[0]).items():
        assert torch.equal(load_power_policy(part, "central")[0].state_dict()[key], value), key


def test_the_networks_tanh_is_torchs_tanh_with_its_gradient():
    """power_net's tanh (2 sigmoid(2x) - 1, faster on CPU) against torch.tanh, values and gradients."""
    torch.manual_seed(0)
    net = make_net(12, "central", 16)
    tanh = net.encoder[1]
    n = 20_000  # a batch's size (one decision's rows use torch.tanh itself)
    x = (torch.randn(n) * torch.logspace(-4, 1.3, n)).requires_grad_(True)
    y = tanh(x)
    assert not torch.equal(y, torch.tanh(x))  # the batch path is the other implementation
    torch.testing.assert_close(y, torch.tanh(x), atol=3e-7, rtol=0)
    w = torch.rand(n)
    (g,) = torch.autograd.grad((y * w).sum(), x)
    (g_ref,) = torch.autograd.grad((torch.tanh(x) * w).sum(), x)
    torch.testing.assert_close(g, g_ref, atol=1e-6, rtol=1e-5)
    with torch.no_grad():
        torch.testing.assert_close(tanh(x), torch.tanh(x), atol=3e-7, rtol=0)
        assert torch.equal(tanh(x[:100]), torch.tanh(x[:100]))


def test_resume_refuses_a_checkpoint_of_another_run(tmp_path):
    out = tmp_path / "r.pt"
    train(PowerSpec(**TINY, env_steps=32), out, note=lambda m: None)
    with pytest.raises(ValueError, match="another run.*detection_weight"):
        train(PowerSpec(**TINY, env_steps=64, detection_weight=2.0), out, resume=True, note=lambda m: None)


def test_a_run_can_start_from_another_policys_weights(tmp_path, central_file):
    start, _ = load_power_policy(central_file, "central")
    out = tmp_path / "warm.pt"
    train(PowerSpec(**TINY, env_steps=32, learning_rate=1e-12, init_from=str(central_file)), out, note=lambda m: None)
    warm, meta = load_power_policy(out, "central")
    for key, value in start.state_dict().items():
        if key != "log_std":  # the exploration std follows this run's schedule
            torch.testing.assert_close(warm.state_dict()[key], value, atol=1e-6, rtol=0)
    assert meta["spec"]["init_from"] == str(central_file)
    start = meta["start"]  # the start's budget and curve, kept once it is replaced
    assert start["sha256"] == __import__("hashlib").sha256(central_file.read_bytes()).hexdigest()
    assert (start["env_steps"], meta["env_steps"], meta["total_env_steps"]) == (64, 32, 96)
    assert meta["total_cpu_s"] == pytest.approx(start["cpu_s"] + meta["cpu_s"], abs=0.11)
    evaluated = [r for r in csv.DictReader(central_file.with_suffix(".csv").open()) if r["eval_reward"]]
    assert [r["env_steps"] for r in start["curve"]] == [float(r["env_steps"]) for r in evaluated]
    with pytest.raises(ValueError, match="init_from=.*another size than hidden=8"):
        train(PowerSpec(**{**TINY, "hidden": 8}, env_steps=32, init_from=str(central_file)), tmp_path / "x.pt",
              note=lambda m: None)


def test_spec_errors_name_the_parameter():
    with pytest.raises(ValueError, match="episode_steps=20 must be a multiple of rollout_steps=8"):
        PowerSpec(**{**TINY, "episode_steps": 20}).validate()
    with pytest.raises(ValueError, match="kind must be one of"):
        PowerSpec(kind="both").validate()
    with pytest.raises(ValueError, match=r"gamma must be <= 1.0, got 1.5"):
        PowerSpec(gamma=1.5).validate()


# ------------------------------------------------------------ policy files

def test_policy_acts_within_the_action_space_from_its_observation_only(central_file):
    config = make_config("hard_flocking")
    policy = PowerPolicy(config, path=central_file)
    env = gym.make("CovertComm-v0", config=config, predictor="constant_velocity")
    obs, _ = env.reset(seed=5)
    for _ in range(5):
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action)
        again, _ = policy.predict({k: v.copy() for k, v in obs.items()})
        np.testing.assert_array_equal(action, again)  # deterministic
        obs, *_ = env.step(action)
    with pytest.raises(ValueError, match="missing key"):
        policy.predict({k: v for k, v in obs.items() if k != "uav_gain_db"})


def test_policy_for_another_scenario_or_kind_is_refused(central_file):
    with pytest.raises(ValueError, match=r"rl_power\.pt.*another scenario.*mobility: trained 'flocking', scenario 'paper'"):
        PowerPolicy(make_config("hard"), path=central_file)
    with pytest.raises(ValueError, match=r"rl_power\.pt.*N=25 ground nodes.*num_nodes=10"):
        PowerPolicy(make_config("hard_flocking", num_nodes=10), path=central_file, check_scenario=False)
    with pytest.raises(ValueError, match=r"rl_power\.pt' is a rl_power \(central unit\) policy.*rl_power_shared"):
        SharedPowerPolicy(make_config("hard_flocking"), path=central_file)
    PowerPolicy(make_config("hard"), path=central_file, check_scenario=False)  # deliberately elsewhere: allowed


def test_edited_or_damaged_files_are_refused_naming_the_file(tmp_path, central_file):
    data = central_file.read_bytes()
    config = make_config("hard_flocking")
    for i, offset in enumerate((100, len(data) // 2, len(data) - 70)):
        bad = tmp_path / f"flip{i}.pt"
        bad.write_bytes(data[:offset] + bytes([data[offset] ^ 1]) + data[offset + 1:])
        with pytest.raises(ValueError, match=rf"flip{i}\.pt"):
            PowerPolicy(config, path=bad)
    (tmp_path / "short.pt").write_bytes(data[:-10])
    with pytest.raises(ValueError, match=r"short\.pt.*trailer"):
        PowerPolicy(config, path=tmp_path / "short.pt")
    # re-signed by the project's own writer with edited metadata: the checksum inside disagrees
    from predictors.learned.fileio import read_payload, write_payload

    payload = read_payload(central_file)
    payload["info"]["preset"] = "hard"
    write_payload(payload, tmp_path / "edited.pt")
    with pytest.raises(ValueError, match=r"edited\.pt.*checksum"):
        PowerPolicy(config, path=tmp_path / "edited.pt")
    payload = read_payload(central_file)
    payload["extra"] = 1
    write_payload(payload, tmp_path / "extra.pt")
    with pytest.raises(ValueError, match=r"extra\.pt.*payload keys"):
        PowerPolicy(config, path=tmp_path / "extra.pt")
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        PowerPolicy(config, path=tmp_path / "nope.pt")


SHIPPED = sorted(MODELS_DIR.glob("rl_power*.pt"))


def test_power_policies_ship_for_the_target_preset_with_metadata_and_curve():
    """hard_flocking (the issue's target preset) ships both kinds; every shipped file is listed by its preset."""
    for kind in ("central", "shared"):
        presets = shipped_power_presets(kind)
        assert "hard_flocking" in presets
        assert {power_policy_path(p, kind) for p in presets} == {p for p in SHIPPED if json.loads(
            p.with_suffix(".json").read_text())["kind"] == kind}


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_power_policy_loads_acts_and_is_refused_elsewhere(path):
    assert path.stat().st_size < 500_000
    net, meta = load_power_policy(path, json.loads(path.with_suffix(".json").read_text())["kind"])
    assert json.loads(path.with_suffix(".json").read_text()) == json.loads(json.dumps(meta))  # tuples: JSON lists
    assert path.with_suffix(".csv").is_file()
    config = make_config(meta["preset"])
    other = "hard" if meta["preset"] != "hard" else "hard_flocking"
    if meta["kind"] == "shared":
        policy = SharedPowerPolicy(config, predictor=meta["predictor"])
        assert policy.path == path
        env = covert_env.parallel_env(config=config, predictor="constant_velocity")
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            actions, _ = policy.predict(obs)
            assert all(env.action_space(a).contains(v) for a, v in actions.items())
            obs, *_ = env.step(actions)
        with pytest.raises(ValueError, match="another scenario"):
            SharedPowerPolicy(make_config(other), path=path)
    else:
        policy = PowerPolicy(config, predictor=meta["predictor"])
        assert policy.path == path == power_policy_path(meta["preset"])
        env = gym.make("CovertComm-v0", config=config, predictor="constant_velocity")
        obs, _ = env.reset(seed=1)
        for _ in range(3):
            action, _ = policy.predict(obs)
            assert env.action_space.contains(action)
            obs, *_ = env.step(action)
        with pytest.raises(ValueError, match="another scenario"):
            PowerPolicy(make_config(other), path=path)


# ------------------------------------------------------------------ command

def test_train_rl_algo_ppo_writes_policy_metadata_curve_and_eval_rl_runs_it(tmp_path, capsys):
    out = tmp_path / "cmd.pt"
    rc = cli.main(["train-rl", "--algo", "ppo", "--kind", "shared", "--preset", "hard", "--predictor",
                   "constant_velocity", "--timesteps", "64", "--n-envs", "2", "--n-steps", "8", "--episode-steps", "16",
                   "--minibatches", "2", "--hidden", "8", "--eval-envs", "1", "--eval-steps", "4", "--no-progress",
                   "--out", str(out)])
    assert rc == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert (meta["controller"], meta["preset"], meta["env_steps"], meta["kind"]) == ("rl_power_shared", "hard", 64, "shared")
    assert meta["wall_s"] > 0 and meta["cpu_s"] > 0
    lines = out.with_suffix(".csv").read_text().splitlines()
    assert lines[0].startswith("env_steps,wall_s,cpu_s,episode,train_reward")
    assert [int(line.split(",")[0]) for line in lines[1:]] == [32, 64]
    capsys.readouterr()
    rc = cli.main(["eval-rl", "--policy", str(out), "--preset", "hard", "--seeds", "1", "--steps", "5",
                   "--no-references"])
    assert rc == 0 and "rl_power_shared" in capsys.readouterr().out
    assert cli.main(["train-rl", "--algo", "ppo", "--engine", "sb3", "--out", str(tmp_path / "x.pt")]) != 0
    assert "--engine sb3 trains --algo gate" in capsys.readouterr().err


def test_the_cli_parser_imports_no_heavy_library():
    """`covert-uav --help` builds every parser, train-rl's included, without torch, SB3, ray or scipy."""
    import subprocess
    import sys

    code = ("import sys, covert_uav.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('torch', 'stable_baselines3', 'ray', 'scipy', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "[]"


def test_rl_results_table_renders_intervals_differences_and_budget_by_hand():
    from tools.readme_tables import SOURCES
    from tools.rl_tables import rl_results_table

    row = {"preset": "hard_flocking", "controller": "rl_power", "predictor": "gkae", "detection_rate": 0.0125,
           "detection_rate_ci": (0.005, 0.02), "detection_rate_vs_cf": 0.0125, "detection_rate_vs_cf_ci": (0.004, 0.021),
           "link_satisfaction": 0.9, "link_satisfaction_ci": (0.89, 0.91), "link_satisfaction_vs_cf": -0.09,
           "link_satisfaction_vs_cf_ci": (-0.1, -0.08), "mean_power_mw": 0.7, "decision_ms_median": 0.123,
           "train_env_steps": 3_000_000, "train_cpu_s": 700.4, "train_wall_s": 2000.0}
    text = rl_results_table({"seeds": [0, 1, 2], "steps": 400, "rows": [row, {**row, "controller": "per_node",
                                                                             "train_env_steps": None}]})
    lines = text.splitlines()
    assert lines[2] == ("| hard_flocking | rl_power | gkae | 1.2 [0.5, 2.0] | 1.2 [0.4, 2.1] | 90.0 [89.0, 91.0] | "
                        "-9.0 [-10.0, -8.0] | 0.700 | 0.12 | 3,000,000, 700 CPU s |")
    assert lines[3].endswith("| 0.700 | 0.12 |  |")
    assert "Env seeds 0..2 (3 episodes), 400 steps each" in text
    assert SOURCES["rl_results"][0] == "rl_results.json"


def test_power_learning_curves_read_logs_whose_rows_are_evaluated_every_few_episodes(tmp_path, central_file):
    """Rows between evaluations leave the eval cells empty: they read as NaN and the figure plots the rest."""
    from scripts import load_script

    module = load_script("benchmarks/rl_learning_curves.py")
    lines = central_file.with_suffix(".csv").read_text().splitlines()
    header = lines[0].split(",")
    row = lines[1].split(",")
    for col in ("eval_reward", "eval_detection_rate", "eval_link_satisfaction", "eval_mean_power_mw"):
        row[header.index(col)] = ""
    log_path = tmp_path / "rl_power_tiny.csv"
    log_path.write_text("\n".join([lines[0], ",".join(row), *lines[2:]]) + "\n")
    log = module.read_log(log_path)
    assert np.isnan(log["eval_detection_rate"][0]) and np.isfinite(log["eval_detection_rate"][1:]).all()
    assert log["env_steps"].tolist() == [32.0, 64.0]
    out = tmp_path / "power.png"
    module.power_curves([log_path], module.Args(models=str(tmp_path), power_out=str(out), references=""))
    assert out.stat().st_size > 10_000
