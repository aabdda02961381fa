"""Every RL library the package's users use: each library's own checker passes,
and each example under examples/ runs one training iteration on a tiny budget.

A test whose library is not installed is skipped, except where the library is
required: under CI (``CI=true``) Stable-Baselines3 and SuperSuit always are,
and ``COVERT_INTEGRATIONS`` (comma-separated: ``sb3,supersuit,rllib,torchrl,
benchmarl,tianshou``) names the ones an interpreter must have; .ci/run sets it
in each library's venv, so a missing library there is a failure.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import covert_env

from scripts import load_script

ENV_ID = "covert_env:CovertComm-v0"
EXTRAS = {"stable_baselines3": "sb3", "supersuit": "supersuit", "ray": "rllib", "torchrl": "torchrl",
          "benchmarl": "benchmarl", "tianshou": "tianshou"}


def required_integrations() -> set[str]:
    names = os.environ.get("COVERT_INTEGRATIONS")
    if names is None:
        return {"sb3", "supersuit"} if os.environ.get("CI", "").lower() == "true" else set()
    return {name.strip() for name in names.split(",") if name.strip()}


def need(module: str):
    """Import ``module``; skip without it, unless its integration is required here (then fail)."""
    extra = EXTRAS[module.split(".")[0]]
    try:
        return importlib.import_module(module)
    except ImportError as err:
        if extra in required_integrations():
            pytest.fail(f"{module} is required here (CI / COVERT_INTEGRATIONS) but does not import: {err}")
        pytest.skip(f"{module} is not installed: pip install 'covert-uav[{extra}]'")


def load_example(name: str):
    return load_script(f"examples/{name}.py")


@pytest.fixture(autouse=True)
def one_thread():
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_required_integrations_parse_the_variable(monkeypatch):
    monkeypatch.setenv("COVERT_INTEGRATIONS", " rllib, torchrl ,")
    assert required_integrations() == {"rllib", "torchrl"}
    monkeypatch.delenv("COVERT_INTEGRATIONS")
    monkeypatch.setenv("CI", "true")
    assert required_integrations() == {"sb3", "supersuit"}
    monkeypatch.setenv("CI", "false")
    assert required_integrations() == set()


# --------------------------------------------------------------- checkers

def test_flat_observation_passes_gymnasium_and_sb3_checkers_without_warnings():
    from gymnasium.utils.env_checker import check_env as gym_check_env

    need("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(ENV_ID, flatten_observation=True).unwrapped
    assert isinstance(env.observation_space, gym.spaces.Box) and len(env.observation_space.shape) == 1
    assert np.isfinite(env.observation_space.low).all() and np.isfinite(env.observation_space.high).all()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_pettingzoo_aec_seed_test():
    """(The parallel seed test, api_test, render_test and max_cycles_test are in test_env.py.)"""
    from pettingzoo.test import seed_test

    seed_test(lambda: covert_env.env(max_cycles=30), num_cycles=40)


def test_supersuit_normalize_obs_maps_every_observation_into_the_unit_interval():
    ss = need("supersuit")
    from pettingzoo.test import parallel_api_test

    parallel_api_test(ss.normalize_obs_v0(covert_env.parallel_env(max_cycles=20)), num_cycles=30)
    env = ss.normalize_obs_v0(covert_env.parallel_env(preset="hard_flocking", max_cycles=120))
    observations, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    seen = []
    while env.agents:
        seen += list(observations.values())
        observations, *_ = env.step({a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents})
    seen = np.stack(seen)
    assert seen.min() >= 0.0 and seen.max() <= 1.0
    assert seen.std(axis=0).max() > 0.01  # the bounds are not so loose that everything collapses to a point


def test_supersuit_black_death_runs_through_the_end_of_episodes():
    """black_death_v3 steps once more after every agent is done; SB3's vector env over it autoresets."""
    ss = need("supersuit")
    from pettingzoo.test import parallel_api_test

    parallel_api_test(ss.black_death_v3(covert_env.parallel_env(max_cycles=5)), num_cycles=20)
    venv = ss.pettingzoo_env_to_vec_env_v1(ss.black_death_v3(covert_env.parallel_env(max_cycles=5)))
    venv = ss.concat_vec_envs_v1(venv, 1, num_cpus=0, base_class="stable_baselines3")
    venv.venv.reset(seed=0)
    ended = 0
    for _ in range(12):
        _, _, dones, _ = venv.step(np.zeros((venv.num_envs, 1), dtype=np.float32))
        ended += int(dones.all())
    assert ended == 2  # steps 5 and 10


def test_supersuit_frame_skip_sums_the_rewards_of_the_skipped_steps():
    ss = need("supersuit")
    from pettingzoo.test import parallel_api_test

    parallel_api_test(ss.frame_skip_v0(covert_env.parallel_env(max_cycles=20), 3), num_cycles=30)
    actions = {a: np.array([0.3], np.float32) for a in covert_env.parallel_env().possible_agents}
    skipped = ss.frame_skip_v0(covert_env.parallel_env(max_cycles=20), 3)
    plain = covert_env.parallel_env(max_cycles=20)
    skipped.reset(seed=5)
    plain.reset(seed=5)
    for _ in range(2):
        _, rewards, *_ = skipped.step(actions)
        expected = sum(plain.step(actions)[1]["node_0"] for _ in range(3))
        assert rewards["node_0"] == pytest.approx(expected, rel=1e-6)


# ------------------------------------------------------------- examples

@pytest.mark.parametrize("policy", ["MlpPolicy", "MultiInputPolicy"])
def test_sb3_central_example(policy):
    need("stable_baselines3")
    module = load_example("sb3_central")
    result = module.main(module.Args(policy=policy, tiny=True))
    assert result["timesteps"] == 128
    assert np.isfinite(result["return_mean"])


def test_sb3_pettingzoo_example_shares_one_policy_over_supersuit():
    need("stable_baselines3")
    need("supersuit")
    module = load_example("sb3_pettingzoo")
    result = module.main(module.Args(tiny=True, normalize=True))
    n_nodes = len(covert_env.parallel_env().possible_agents)
    assert result["timesteps"] == 3 * 8 * n_nodes  # three rollouts of 8 steps, one row per node
    assert result["steps"] == 20  # the evaluation episode ran to max_cycles
    assert 0.0 <= result["link_satisfaction"] <= 1.0


@pytest.mark.parametrize("mode", ["next_step", "same_step", "disabled"])
def test_gymnasium_vector_observation_wrappers_take_the_autoreset_modes_docs_integrations_says(mode):
    """docs/integrations.md, "Autoreset modes": NormalizeObservation only NEXT_STEP, FlattenObservation
    NEXT_STEP or DISABLED; NormalizeReward (not an observation wrapper) any mode."""
    from gymnasium.wrappers.vector import FlattenObservation, NormalizeObservation, NormalizeReward

    accepts = {NormalizeObservation: {"next_step"}, FlattenObservation: {"next_step", "disabled"},
               NormalizeReward: {"next_step", "same_step", "disabled"}}
    for wrapper, modes in accepts.items():
        venv = gym.make_vec(ENV_ID, num_envs=2, autoreset_mode=mode,
                            flatten_observation=wrapper is not FlattenObservation)
        try:
            wrapped = wrapper(venv)
            wrapped.reset(seed=0)
            wrapped.step(venv.action_space.sample())
        except ValueError as err:
            assert mode not in modes, f"{wrapper.__name__} refused {mode}: {err}"
            assert "autoreset" in str(err).lower()
        else:
            assert mode in modes, f"{wrapper.__name__} accepted {mode}; docs/integrations.md says it does not"
        venv.close()


def test_cleanrl_example_runs_one_update_past_the_episode_ends():
    module = load_example("cleanrl_ppo")
    result = module.main(module.Args(tiny=True))
    assert result["env_steps"] == 32
    assert result["episodes"] == 2  # each of 2 sub-envs truncated once, at step 10 of 16
    assert np.isfinite(result["loss"])


def test_rllib_pettingzoo_example():
    need("ray.rllib")
    module = load_example("rllib_pettingzoo")
    result = module.main(module.Args(tiny=True))
    assert result["iterations"] == 1 and result["env_steps"] >= 10


def test_rllib_single_agent_example_on_the_flat_observation():
    need("ray.rllib")
    module = load_example("rllib_single_agent")
    result = module.main(module.Args(tiny=True))
    assert result["iterations"] == 1 and result["env_steps"] >= 64


def test_torchrl_gym_example_gymenv_and_native_vector_env():
    need("torchrl")
    module = load_example("torchrl_gym")
    result = module.main(module.Args(tiny=True))
    assert result["batch_shape"] == [2, 16]  # (num_envs, steps): TorchRL kept the native batch
    assert np.isfinite(result["loss"])


def test_torchrl_mappo_example():
    need("torchrl")
    module = load_example("torchrl_mappo")
    result = module.main(module.Args(tiny=True))
    assert result["iterations"] == 1 and np.isfinite(result["loss"])


def test_benchmarl_task_has_one_member_per_preset_and_passes_check_env_specs():
    need("benchmarl")
    from torchrl.envs.utils import check_env_specs

    from covert_env.integrations.benchmarl import CovertCommTask

    assert sorted(task.name.lower() for task in CovertCommTask) == sorted(covert_env.PRESETS)
    task = CovertCommTask.HARD.get_task({"max_cycles": 12})
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")()
    assert env._env.config == covert_env.make_config("hard")  # the member is the preset
    check_env_specs(env)
    assert task.max_steps(env) == 12
    assert task.group_map(env) == {"node": covert_env.parallel_env().possible_agents}
    assert env.observation_spec["state"].shape == covert_env.parallel_env().state_space.shape
    with pytest.raises(ValueError, match="preset"):
        CovertCommTask.PAPER.get_task({"preset": "hard"})


def test_benchmarl_example():
    need("benchmarl")
    module = load_example("benchmarl_mappo")
    result = module.main(module.Args(tiny=True))
    assert result["iterations"] == 1 and result["frames"] == 20


def test_rllib_ray_runs_the_benchmark_episodes_as_the_local_workers_do():
    """``covert-uav benchmark --address``: the same rows from Ray tasks as from this process."""
    ray = need("ray")
    from covert_uav import results, suite
    from covert_uav.evaluation import TIMING_METRICS

    task = suite.get_task("preset_hard").replace(episodes=2, steps=15)
    rows = ["per_node+oracle", "covert_first+last_seen:speedmargin"]

    def metrics(result):
        return [{k: v for k, v in row.items() if k not in (*TIMING_METRICS, "ci", "difference")}
                for row in result.json_rows()]

    here = results.run_task(task, rows=rows, frontiers=(), progress=False)
    try:
        remote = results.run_task(task, rows=rows, frontiers=(), progress=False, address="local")
    finally:
        ray.shutdown()
    assert metrics(remote) == metrics(here) and len(metrics(here)) == 2


def test_benchmarl_module_says_how_to_install_it_when_missing(monkeypatch):
    for name in [m for m in sys.modules if m.startswith("benchmarl.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "benchmarl", None)  # import benchmarl -> ImportError
    monkeypatch.delitem(sys.modules, "covert_env.integrations.benchmarl", raising=False)
    with pytest.raises(ImportError, match=r"covert-uav\[benchmarl\]"):
        importlib.import_module("covert_env.integrations.benchmarl")


def test_tianshou_example():
    need("tianshou")
    module = load_example("tianshou_ppo")
    result = module.main(module.Args(tiny=True))
    assert result["train_step"] >= 40 and result["update_step"] >= 1


@pytest.mark.parametrize("name", ["sb3_central", "sb3_pettingzoo", "cleanrl_ppo", "rllib_pettingzoo",
                                  "rllib_single_agent", "torchrl_gym", "torchrl_mappo", "benchmarl_mappo",
                                  "tianshou_ppo"])
def test_every_example_parses_its_args_from_the_command_line(name, monkeypatch):
    """The examples import their library only in main(), so this runs without any of them."""
    module = load_example(name)
    monkeypatch.setattr(sys, "argv", [f"{name}.py", "--tiny", "--seed", "3"])
    args = module.parse_args()
    assert args == module.Args(tiny=True, seed=3)
    assert module.tiny(args).tiny  # the tiny budget keeps every other field's type
    assert all(isinstance(getattr(module.tiny(args), f), type(getattr(args, f))) for f in vars(args))
