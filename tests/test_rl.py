"""PPO controller: training through make_vec_env, the train-rl command, resume,
the shipped policy, wrong-N errors and determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import covert_env  # noqa: F401  registers CovertComm-v0
from baselines.rl_policy import DEFAULT_MODEL_PATH, RLEnvWrapper, RLPolicy, load_model
from covert_env.config import make_config
from covert_uav import cli
from covert_uav.cmd_rl import checkpoint_dir, latest_checkpoint

torch.set_num_threads(1)

TINY = ["--n-envs", "1", "--n-steps", "128", "--batch-size", "64", "--no-progress", "--log-dir", "none"]


def _train(tmp_path, name, *extra):
    out = tmp_path / f"{name}.zip"
    rc = cli.main(["train-rl", "--out", str(out), *TINY, *extra])
    assert rc == 0
    return out


def _rollout(policy, config, seed=3, steps=20):
    env = gym.make("CovertComm-v0", config=config, predictor="constant_velocity")
    obs, _ = env.reset(seed=seed)
    actions = []
    for _ in range(steps):
        a, _ = policy.predict(obs, deterministic=True)
        actions.append(a)
        obs, *_ = env.step(a)
    return np.array(actions)


def test_ppo_trains_through_make_vec_env_and_round_trips(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env("CovertComm-v0", n_envs=2, seed=0, env_kwargs={"preset": "paper"},
                        wrapper_class=RLEnvWrapper)
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=256, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    model.save(tmp_path / "m.zip")
    loaded = PPO.load(tmp_path / "m.zip", device="cpu")
    obs = venv.reset()
    action, _ = loaded.predict(obs, deterministic=True)
    assert action.shape == (2, 25)
    assert all(venv.action_space.contains(a.astype(np.float32)) for a in action)
    np.testing.assert_array_equal(action, model.predict(obs, deterministic=True)[0])


def test_train_rl_command_writes_a_loadable_policy(tmp_path):
    out = _train(tmp_path, "cmd", "--timesteps", "256")
    model = load_model(out)
    assert model.num_timesteps == 256
    config = make_config("paper")
    actions = _rollout(RLPolicy(config, path=out), config, steps=5)
    assert actions.shape == (5, 25) and actions.dtype == np.float32
    assert np.all(actions >= -1) and np.all(actions <= 1)


def test_resume_continues_from_the_latest_checkpoint(tmp_path, capsys):
    out = _train(tmp_path, "res", "--timesteps", "256", "--checkpoint-every", "128")
    ckpt = latest_checkpoint(checkpoint_dir(out))
    assert ckpt is not None and ckpt.name == "step_000000256.zip"
    saved = load_model(ckpt).policy.state_dict()["action_net.weight"]
    # nothing left to train: the result is the checkpoint itself (a fresh run with seed 5 would differ)
    _train(tmp_path, "res", "--timesteps", "256", "--seed", "5", "--resume")
    assert "resuming from" in capsys.readouterr().err
    assert torch.equal(load_model(out).policy.state_dict()["action_net.weight"], saved)
    # more steps: training continues from the checkpoint's step count
    _train(tmp_path, "res", "--timesteps", "512", "--checkpoint-every", "128", "--resume")
    assert "at 256 steps" in capsys.readouterr().err
    resumed = load_model(out)
    assert resumed.num_timesteps == 512
    assert latest_checkpoint(checkpoint_dir(out)).name == "step_000000512.zip"
    assert not torch.equal(resumed.policy.state_dict()["action_net.weight"], saved)


def test_resume_refuses_a_checkpoint_for_another_n(tmp_path):
    out = _train(tmp_path, "n", "--timesteps", "128", "--checkpoint-every", "128", "--num-nodes", "10")
    assert latest_checkpoint(checkpoint_dir(out)) is not None
    rc = cli.main(["train-rl", "--out", str(out), *TINY, "--timesteps", "256", "--resume"])
    assert rc == 2  # ValueError naming num_nodes


def test_shipped_policy_loads_and_acts():
    assert DEFAULT_MODEL_PATH.stat().st_size < 2_000_000
    config = make_config("paper")
    policy = RLPolicy.load_default(config)
    actions = _rollout(policy, config, steps=10)
    assert actions.shape == (10, 25)
    assert np.all(actions >= -1.0) and np.all(actions <= 1.0)
    import baselines

    assert isinstance(baselines.get("rl", "paper"), RLPolicy)
    # it also runs on another preset with the same N and L
    hard = make_config("hard")
    assert _rollout(RLPolicy.load_default(hard), hard, steps=3).shape == (3, 25)


def test_wrong_n_policy_raises_naming_both(tmp_path):
    out = _train(tmp_path, "n10", "--timesteps", "128", "--num-nodes", "10")
    with pytest.raises(ValueError, match=r"N=10.*num_nodes=25"):
        RLPolicy(make_config("paper"), path=out)
    with pytest.raises(ValueError, match=r"N=25.*num_nodes=10"):
        RLPolicy.load_default(make_config("paper", num_nodes=10))


def test_missing_and_corrupt_files_name_the_file(tmp_path):
    config = make_config("paper")
    missing = tmp_path / "nope.zip"
    with pytest.raises(FileNotFoundError, match="nope.zip"):
        RLPolicy(config, path=missing)
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="bad.zip"):
        RLPolicy(config, path=bad)


def test_same_seed_gives_identical_actions(tmp_path):
    config = make_config("paper")
    a = _rollout(RLPolicy(config, path=_train(tmp_path, "s1", "--timesteps", "256", "--seed", "7")), config)
    b = _rollout(RLPolicy(config, path=_train(tmp_path, "s2", "--timesteps", "256", "--seed", "7")), config)
    c = _rollout(RLPolicy(config, path=_train(tmp_path, "s3", "--timesteps", "256", "--seed", "8")), config)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_multi_agent_trains_and_is_refused_by_rl_policy(tmp_path):
    out = tmp_path / "ma.zip"
    rc = cli.main(["train-rl", "--multi-agent", "--timesteps", "256", "--n-envs", "1", "--n-steps", "16",
                   "--batch-size", "100", "--no-progress", "--log-dir", "none", "--out", str(out)])
    assert rc == 0
    model = load_model(out)
    assert model.num_timesteps >= 256 and model.action_space.shape == (1,)
    with pytest.raises(ValueError, match="multi-agent"):
        RLPolicy(make_config("paper"), path=out)
