"""The evaluation library: metrics against hand-computed answers, the episode loop on both
envs, determinism, and its errors."""

from __future__ import annotations

import numpy as np
import pytest

import baselines
import covert_env
from covert_uav.evaluation import METRIC_NAMES, SharedPolicy, StepRecords, run_episodes, summarise


def records(**columns) -> StepRecords:
    n = len(columns["rx_ratio"])
    base = dict(episode=np.zeros(n, int), seed=np.zeros(n, int), step=np.arange(n), reward=np.zeros(n),
                connected_pairs=np.ones(n), largest_component=np.ones(n), sink_reach=np.ones(n))
    return StepRecords(**{**base, **{k: v if v is None or isinstance(v, dict) else np.asarray(v) for k, v in columns.items()}})


def test_metrics_of_hand_made_records():
    r = records(
        detected=[False, False, False, True],
        detection_probability=[0.0, 0.05, 0.2, 1.0],
        rx_ratio=[0.1, 0.5, 0.9, 2.0],
        link_satisfaction=[1.0, 0.5, 1.0, 1.0],
        connected=[True, False, True, True],
        connected_pairs=[1.0, 0.25, 1.0, 1.0],
        largest_component=[1.0, 0.5, 1.0, 1.0],
        sink_reach=[1.0, 0.25, 0.5, 1.0],
        mean_power_w=[1e-3, 2e-3, 3e-3, 4e-3],
        decision_s=[1e-3, 3e-3, 2e-3, 10e-3],
        status_ok=[True, True, False, True],
        reward=[1.0, 0.5, 1.0, -1.0],
    )
    m = summarise(r, covertness_epsilon=0.1)
    assert m.detection_rate == 0.25
    assert m.detection_probability_mean == pytest.approx(1.25 / 4)
    assert m.covertness_violation_rate == 0.5  # 0.2 and 1.0 exceed 0.1
    assert m.excess_detection_probability == pytest.approx((0.1 + 0.9) / 4)
    assert m.rx_ratio_max == 2.0
    assert m.rx_ratio_median == pytest.approx(0.7)
    assert m.rx_ratio_p95 == pytest.approx(0.9 + 0.85 * 1.1)  # rank 0.95 * 3 = 2.85, linear
    assert m.link_satisfaction == 0.875
    assert m.connected_fraction == 0.75
    assert m.connected_pairs == pytest.approx(3.25 / 4) and m.largest_component == pytest.approx(3.5 / 4)
    assert m.sink_reach == pytest.approx(2.75 / 4)
    assert m.episode_detection_rate == 1.0  # the one episode has a detected step
    assert m.mean_power_mw == pytest.approx(2.5)
    assert m.decision_ms_median == pytest.approx(2.5)
    assert m.feasible_fraction == 0.75
    assert m.detected_when_feasible == pytest.approx(1 / 3)
    assert m.mean_reward == pytest.approx(0.375)
    assert m.steps == 4
    assert tuple(m.as_dict()) == METRIC_NAMES
    no_status = summarise(records(**{**r.__dict__, "status_ok": None, "extra": {}}), 0.1)
    assert no_status.feasible_fraction is None and no_status.detected_when_feasible is None


def test_silence_and_full_power_give_the_bounds():
    seeds, steps = [3, 4], 30
    silent = run_episodes(baselines.get("silence", "paper"), "paper", seeds, steps, predictor="oracle")
    m = silent.metrics
    assert (m.detection_rate, m.detection_probability_mean, m.covertness_violation_rate) == (0.0, 0.0, 0.0)
    assert (m.link_satisfaction, m.connected_fraction, m.mean_power_mw, m.rx_ratio_max) == (0.0, 0.0, 0.0, 0.0)
    assert m.feasible_fraction == 1.0 and m.detected_when_feasible == 0.0
    assert len(silent.records) == 60
    assert silent.records.seed.tolist() == [3] * 30 + [4] * 30
    assert silent.records.step.tolist() == list(range(30)) * 2
    loud = run_episodes(baselines.get("full_power", "paper"), "paper", seeds, steps, predictor="oracle").metrics
    # every node at Pmax = 0.1 W; on the paper preset every UAV hears it (threshold detector: P is 0 or 1)
    assert loud.mean_power_mw == pytest.approx(100.0)
    assert loud.detection_rate == 1.0 and loud.detection_probability_mean == 1.0
    assert loud.covertness_violation_rate == 1.0
    assert loud.excess_detection_probability == pytest.approx(1.0 - 0.1)
    assert loud.link_satisfaction == 1.0 and loud.rx_ratio_max > 1.0


def test_same_seeds_give_identical_metrics_and_other_seeds_do_not():
    def run(seeds):
        result = run_episodes(baselines.get("covert_first", "hard"), "hard", seeds, 40, predictor="last_seen")
        return {k: v for k, v in result.metrics.as_dict().items() if k != "decision_ms_median"}, result.records

    a, ra = run([0, 1])
    b, rb = run([0, 1])
    c, _ = run([5, 6])
    assert a == b
    np.testing.assert_array_equal(ra.rx_ratio, rb.rx_ratio)
    assert a["rx_ratio_max"] != c["rx_ratio_max"]


class RequiredAction:
    """Each node at the power the observation says it needs (central form)."""

    def predict(self, obs, deterministic=True):
        return obs["required_action"], None


class OwnColumn:
    """The same per node: column 0 of a node's observation is its required_action."""

    def predict(self, rows, deterministic=True):
        return rows[:, :1], None


def test_a_parallel_controller_on_the_pettingzoo_env_equals_its_central_form():
    central = run_episodes(RequiredAction(), "paper", [2, 7], 90, predictor="constant_turn")
    shared = SharedPolicy(OwnColumn())
    assert shared.acts_on == "parallel"
    parallel = run_episodes(shared, "paper", [2, 7], 90, predictor="constant_turn")
    for key in ("rx_ratio", "link_satisfaction", "connected", "mean_power_w", "reward"):
        np.testing.assert_allclose(getattr(parallel.records, key), getattr(central.records, key), rtol=1e-6, err_msg=key)
    assert central.records.status_ok is None and central.metrics.feasible_fraction is None


def test_env_instances_keep_info_and_stop_at_truncation():
    import gymnasium as gym

    env = gym.make("covert_env:CovertComm-v0", preset="paper", predictor="oracle", max_episode_steps=25)
    result = run_episodes(RequiredAction(), env, [0], 100, keep_info=("received_power",))
    assert len(result.records) == 25  # the TimeLimit wrapper truncates first
    assert result.records.extra["received_power"].shape == (25, env.unwrapped.config.uav.num_uavs)
    ratio = result.records.extra["received_power"].max(axis=1) / env.unwrapped.config.detection.detection_threshold_w
    np.testing.assert_allclose(ratio, result.records.rx_ratio, rtol=1e-12)


def test_bad_arguments_are_errors_naming_them():
    silence = baselines.get("silence", "paper")
    with pytest.raises(ValueError, match="steps must be at least 1, got 0"):
        run_episodes(silence, "paper", [0], 0)
    with pytest.raises(ValueError, match="seeds must hold at least one"):
        run_episodes(silence, "paper", [], 5)
    with pytest.raises(ValueError, match="no predict"):
        run_episodes(object(), "paper", [0], 5)
    with pytest.raises(ValueError, match="acts_on='nodes'"):
        run_episodes(type("C", (), {"acts_on": "nodes", "predict": None})(), "paper", [0], 5)
    with pytest.raises(ValueError, match="needs the PettingZoo parallel env, got CovertCommEnv"):
        run_episodes(SharedPolicy(OwnColumn()), covert_env.CovertCommEnv(), [0], 5)
    with pytest.raises(ValueError, match="keep_info: 'nope' is not an info key"):
        run_episodes(silence, "paper", [0], 2, keep_info=("nope",))
    with pytest.raises(ValueError, match="unknown preset 'moon'"):
        run_episodes(silence, "moon", [0], 2)
    with pytest.raises(ValueError, match="no steps were recorded"):
        summarise(records(**{k: [] for k in ("detected", "detection_probability", "rx_ratio", "link_satisfaction",
                                             "connected", "mean_power_w", "decision_s")}, status_ok=None), 0.1)
