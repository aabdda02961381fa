"""Controllers: closed forms and MILPs against exhaustive search, the oracle
invariant, every controller with every predictor, malformed observations, and
the benchmark and reproduce commands end to end."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import baselines
import predictors
from baselines.base import DETECTED_AT_FORECAST, OK, OVER_PMAX
from baselines.covert_first import REDUCED
from covert_env.config import make_config
from covert_env.gym_env import CovertCommEnv
from covert_uav import cli

OFFLINE = [name for name in baselines.available() if not name.startswith("rl_")]  # the RL owner tests these
STATUSES = {OK, DETECTED_AT_FORECAST, OVER_PMAX, REDUCED}


def observations(preset: str, seed: int, steps: int, every: int = 7, **overrides) -> tuple[list[dict], object]:
    """Observations along one episode (every ``every``-th step), and the env's config."""
    env = CovertCommEnv(preset=preset, predictor="oracle", **overrides)
    obs, _ = env.reset(seed=seed)
    silent = -np.ones(env.config.ground.num_nodes, dtype=np.float32)
    out = []
    for t in range(steps):
        if t % every == 0:
            out.append({k: v.copy() for k, v in obs.items()})
        obs, *_ = env.step(silent)
    return out, env.config


@pytest.fixture(scope="module")
def small():
    """N = 6, C = 2 observations from the paper and hard presets (N^N power combinations)."""
    cases = []
    for preset in ("paper", "hard"):
        for seed in (0, 1):
            obs_list, config = observations(preset, seed, 60, every=10, num_nodes=6, required_links=2)
            cases += [(config, obs) for obs in obs_list]
    return cases


def thresholds(controller, obs):
    return controller.link_thresholds_w(controller.check_observation(obs))


def gain_and_pdet(controller, obs):
    o = controller.check_observation(obs)
    return controller.air_gain(o), controller.config.detection.detection_threshold_w


def level_grid(thr: np.ndarray, pmax: float) -> np.ndarray:
    """Every combination of per-node powers from {0} U {node's thresholds <= Pmax}: (B, N)."""
    levels = [np.concatenate([[0.0], np.sort(row[row <= pmax])]) for row in thr]
    return np.array(list(itertools.product(*levels)))


# --- closed forms ----------------------------------------------------------------------


def test_uniform_is_the_smallest_common_power_with_c_links(small):
    for config, obs in small:
        ctrl = baselines.get("uniform", config)
        power = ctrl.powers(ctrl.check_observation(obs))
        thr = thresholds(ctrl, obs)
        pmax, C = config.ground.max_power_w, config.ground.required_links
        candidates = np.sort(np.concatenate([thr[np.isfinite(thr)], [pmax]]))
        good = [p for p in candidates if ((p >= thr).sum(axis=1) >= C).all()]
        brute = min(good[0], pmax) if good else pmax
        assert np.allclose(power, brute, rtol=1e-6, atol=0), (power[0], brute)
        gain, p_det = gain_and_pdet(ctrl, obs)
        over = not good or good[0] > pmax
        detected = (gain @ power).max() > p_det
        expected = OVER_PMAX if over else (DETECTED_AT_FORECAST if detected else OK)
        assert ctrl.last_status == expected


def test_per_node_is_optimal_for_p2_by_enumeration(small):
    checked = 0
    for config, obs in small:
        ctrl = baselines.get("per_node", config)
        power = ctrl.powers(ctrl.check_observation(obs))
        thr = thresholds(ctrl, obs)
        pmax, C = config.ground.max_power_w, config.ground.required_links
        if ctrl.last_status == OVER_PMAX:
            continue
        grid = level_grid(thr, pmax)
        links = (grid[:, :, None] >= thr[None]).sum(axis=2)
        feasible = grid[(links >= C).all(axis=1)]
        gain, _ = gain_and_pdet(ctrl, obs)
        best = (feasible @ gain.T).max(axis=1).min()
        assert (gain @ power).max() == pytest.approx(best, rel=1e-9)
        # and no feasible combination is below it in any node
        assert (feasible >= power * (1 - 1e-12)).all()
        checked += 1
    assert checked >= 10


# --- MILPs -----------------------------------------------------------------------------


def test_two_way_matches_exhaustive_search(small):
    checked = 0
    for config, obs in small:
        pmax, C = config.ground.max_power_w, config.ground.required_links
        ctrl = baselines.get("two_way", config, time_limit_s=10.0)
        total = baselines.get("two_way", config, objective="total_power", time_limit_s=10.0)
        thr = thresholds(ctrl, obs)
        grid = level_grid(thr, pmax)
        reach = grid[:, :, None] >= thr[None]
        two = (reach & reach.transpose(0, 2, 1)).sum(axis=2)
        feasible = grid[(two >= C).all(axis=1)]
        if len(feasible) == 0:
            continue
        gain, p_det = gain_and_pdet(ctrl, obs)
        power = ctrl.powers(ctrl.check_observation(obs))
        reach1 = power[:, None] >= thr
        assert ((reach1 & reach1.T).sum(axis=1) >= C).all()
        best = (feasible @ gain.T).max(axis=1).min() / p_det
        got = (gain @ power).max() / p_det
        # min t + 1e-4 * sum(P / Pmax): t is within 1e-4 * N of the true minimum
        assert best * (1 - 1e-9) <= got <= best + 1e-4 * len(power) + 1e-9
        assert ctrl.last_optimal
        p_total = total.powers(total.check_observation(obs))
        assert p_total.sum() == pytest.approx(feasible.sum(axis=1).min(), rel=1e-9)
        checked += 1
    assert checked >= 10


def brute_force_worst_gain(obs, margin_m: float) -> np.ndarray:
    """Gain (L, N) from each node to the closest point within margin_m (horizontal) of each forecast UAV."""
    uav = np.asarray(obs["uav_forecast"], float)
    nodes = np.asarray(obs["node_xy"], float)
    out = np.empty((len(uav), len(nodes)))
    for l, n in itertools.product(range(len(uav)), range(len(nodes))):
        d = np.linalg.norm(uav[l, :2] - nodes[n])
        out[l, n] = 1.0 / (max(d - margin_m, 0.0) ** 2 + uav[l, 2] ** 2)
    return out


def test_worst_case_gain_is_the_forecast_gain_at_zero_margin(small):
    for config, obs in small[:6]:
        ctrl = baselines.get("covert_first", config)
        o = ctrl.check_observation(obs)
        assert np.allclose(ctrl.worst_case_gain(o, 0.0), ctrl.air_gain(o), rtol=1e-4)
        assert np.allclose(ctrl.worst_case_gain(o, 40.0), brute_force_worst_gain(obs, 40.0), rtol=1e-9)
        with pytest.raises(ValueError, match="margin_m"):
            ctrl.worst_case_gain(o, -1.0)


@pytest.mark.parametrize("margin_m, margin_db", [(0.0, 0.0), (60.0, 0.0), (0.0, 3.0)])
def test_covert_first_matches_exhaustive_search(small, margin_m, margin_db):
    reduced = 0
    for config, obs in small:
        ctrl = baselines.get("covert_first", config, margin_m=margin_m, margin_rate_mps=0.0, margin_db=margin_db)
        power = ctrl.powers(ctrl.check_observation(obs))
        need = ctrl.required_power_w(ctrl.check_observation(obs))
        pmax, p_det = config.ground.max_power_w, config.detection.detection_threshold_w
        load = brute_force_worst_gain(obs, margin_m) * need / p_det
        limit = 10 ** (-margin_db / 10)
        best = 0
        for subset in itertools.product((0, 1), repeat=len(need)):
            s = np.array(subset, dtype=bool)
            if (need[s] <= pmax).all() and (load[:, s].sum(axis=1) <= limit * (1 - 1e-5)).all():
                best = max(best, int(s.sum()))
        on = power > 0
        assert np.allclose(power[on], need[on])  # a node sends tau_n(C) or nothing
        assert on.sum() == best
        assert (load[:, on].sum(axis=1) <= limit).all()
        satisfiable = int((need <= pmax).sum())
        assert ctrl.last_silenced == satisfiable - best
        reduced += best < satisfiable
    assert reduced >= 3  # the detection constraint bound on some instances


# --- the oracle invariant ----------------------------------------------------------------


def run(controller, env, seed, steps):
    obs, _ = env.reset(seed=seed)
    records = []
    for _ in range(steps):
        action, _ = controller.predict(obs)
        status = controller.last_status
        obs, _, _, _, info = env.step(action)
        records.append((status, info["detected"], info["link_satisfaction"]))
    return records


def test_oracle_per_node_is_never_detected_when_feasible():
    env = CovertCommEnv(preset="hard", predictor="oracle")
    ctrl = baselines.get("per_node", env.config)
    records = [r for seed in (0, 1, 2) for r in run(ctrl, env, seed, 120)]
    ok = [detected for status, detected, _ in records if status == OK]
    not_ok = [detected for status, detected, _ in records if status == DETECTED_AT_FORECAST]
    assert len(ok) > 20 and len(not_ok) > 20  # both kinds of step occur on the hard preset
    assert not any(ok)
    assert all(not_ok)  # the oracle forecast is the truth: predicted detection happens


def test_oracle_covert_first_is_never_detected():
    env = CovertCommEnv(preset="hard", predictor="oracle")
    ctrl = baselines.get("covert_first", env.config, margin_m=0.0, margin_rate_mps=0.0)
    records = [r for seed in (0, 1) for r in run(ctrl, env, seed, 120)]
    assert not any(detected for _, detected, _ in records)
    assert any(status == REDUCED for status, _, _ in records)  # it had to silence nodes
    assert np.mean([sat for _, _, sat in records]) > 0.8


def test_covert_first_with_a_speed_margin_is_never_detected_on_stale_positions():
    """last_seen forecasts with a radius of (v + v_wind) * dt * (age + 1) bound every UAV: no detection."""
    env = CovertCommEnv(preset="hard", predictor="last_seen")
    speed = env.config.uav.uav_speed_mps + env.config.uav.wind_speed_mps
    ctrl = baselines.get("covert_first", env.config, margin_m=speed * env.config.dt_s, margin_rate_mps=speed)
    records = run(ctrl, env, 0, 160)
    assert not any(detected for _, detected, _ in records)
    loose = baselines.get("covert_first", env.config, margin_m=0.0, margin_rate_mps=0.0)
    assert any(detected for _, detected, _ in run(loose, env, 0, 160))  # without the margin it is caught


# --- every controller with every predictor ------------------------------------------------


def predictor_instance(name: str):
    return "oracle" if name == "oracle" else predictors.get(name)  # learned ones: the shipped models


@pytest.mark.parametrize("predictor", ["oracle", *predictors.available()])
def test_every_controller_accepts_every_predictor(predictor):
    pred = predictor_instance(predictor)
    env = CovertCommEnv(preset="hard", predictor=pred, num_nodes=10, sensing_interval=4, prediction_horizon=4)
    for name in OFFLINE:
        ctrl = baselines.get(name, env.config)
        obs, _ = env.reset(seed=3)
        for _ in range(9):  # three sensing instants
            action, state = ctrl.predict(obs)
            assert state is None
            assert action.shape == (10,) and action.dtype == np.float32
            assert np.isfinite(action).all() and (np.abs(action) <= 1).all()
            assert ctrl.last_status in STATUSES, (name, ctrl.last_status)
            obs, *_ = env.step(action)


def test_controllers_are_deterministic():
    obs_list, config = observations("hard", 4, 30, every=10)
    for name in ("two_way", "covert_first"):
        a = [baselines.get(name, config).predict(o)[0] for o in obs_list]
        b = [baselines.get(name, config).predict(o)[0] for o in obs_list]
        assert all(np.array_equal(x, y) for x, y in zip(a, b))


# --- input checking ------------------------------------------------------------------------


def test_malformed_observations_raise_clear_errors():
    obs_list, config = observations("paper", 0, 1)
    good = obs_list[0]
    for name in OFFLINE:
        ctrl = baselines.get(name, config)
        with pytest.raises(ValueError, match="Dict observation"):
            ctrl.predict([1.0, 2.0])
        missing = {k: v for k, v in good.items() if k != "uav_forecast"}
        with pytest.raises(ValueError, match="missing key.*uav_forecast"):
            ctrl.predict(missing)
        with pytest.raises(ValueError, match=r"observation\['node_xy'\] must have shape \(25, 2\), got shape \(24, 2\)"):
            ctrl.predict({**good, "node_xy": good["node_xy"][:-1]})
        bad = good["uav_gain_db"].copy()
        bad[0, 0] = np.nan
        with pytest.raises(ValueError, match=r"observation\['uav_gain_db'\] must be finite"):
            ctrl.predict({**good, "uav_gain_db": bad})
        with pytest.raises(TypeError, match=r"observation\['forecast_age'\] must hold real numbers"):
            ctrl.predict({**good, "forecast_age": "soon"})
        with pytest.raises(TypeError, match=r"observation\['forecast_age'\] must hold real numbers .* got bool"):
            ctrl.predict({**good, "forecast_age": np.array([True])})
        with pytest.raises(ValueError, match=r"observation\['forecast_age'\] must lie in \[0.0, 1.0\]"):
            ctrl.predict({**good, "forecast_age": np.array([3.0])})


def test_registry_and_options_errors():
    assert set(OFFLINE) == {"uniform", "per_node", "two_way", "covert_first", "covert_connected", "full_power", "silence"}
    assert {"rl_gate", "rl_gate_shared", "rl_power", "rl_power_shared"} <= set(baselines.available())
    with pytest.warns(DeprecationWarning, match="'rl' is now called 'rl_gate'"):
        assert baselines.canonical("rl") == "rl_gate"
    with pytest.raises(ValueError, match="unknown controller 'greedy'"):
        baselines.get("greedy", "paper")
    with pytest.raises(ValueError, match="margin_m must be >= 0.0 m, got -5"):
        baselines.get("covert_first", "paper", margin_m=-5)
    with pytest.raises(ValueError, match="objective must be one of"):
        baselines.get("two_way", "paper", objective="fast")
    with pytest.raises(ValueError, match="config must be a ScenarioConfig"):
        baselines.uniform.UniformPower({"num_nodes": 3})
    config = make_config("paper")
    assert baselines.get("full_power", config).predict(observations("paper", 0, 1)[0][0])[0].tolist() == [1.0] * 25
    assert baselines.get("silence", config).predict(observations("paper", 0, 1)[0][0])[0].tolist() == [-1.0] * 25


# --- commands end to end --------------------------------------------------------------------

REQUIRED_KEYS = {
    "controller", "preset", "predictor", "episodes", "detection_rate", "rx_ratio_max", "rx_ratio_p95",
    "link_satisfaction", "connected_fraction", "mean_power_mw", "decision_ms_median", "detection_probability_mean",
    "covertness_violation_rate", "excess_detection_probability", "detector",
}


def test_benchmark_command_writes_json_and_csv(tmp_path, capsys):
    path = tmp_path / "bench.json"
    rc = cli.main([
        "benchmark", "--controllers",
        "per_node+oracle,per_node+last_seen,covert_first+constant_velocity,covert_first+last_seen:speedmargin,silence,rl_gate",
        "--preset", "paper", "--preset", "hard", "--episodes", "2", "--steps", "6", "--seed", "5",
        "--json", str(path), "--csv", str(tmp_path / "bench.csv"), "--out", str(tmp_path),
    ])
    assert rc == 0
    rows = json.loads(path.read_text())["rows"]
    names = [(r["controller"], r["preset"]) for r in rows]
    for preset in ("paper", "hard"):
        for label in ("per_node+oracle", "per_node+last_seen", "covert_first+constant_velocity",
                      "covert_first+last_seen:speedmargin", "silence"):
            assert (label, preset) in names
    for row in rows:
        assert REQUIRED_KEYS <= set(row)
        assert row["episodes"] == 2
        assert 0.0 <= row["detection_rate"] <= 1.0
    by = {(r["controller"], r["preset"]): r for r in rows}
    # same seeds: per-node power does not depend on the forecast, so links and power agree
    for preset in ("paper", "hard"):
        a, b = by[("per_node+oracle", preset)], by[("per_node+last_seen", preset)]
        assert a["link_satisfaction"] == b["link_satisfaction"] and a["mean_power_mw"] == b["mean_power_mw"]
        assert by[("silence", preset)]["detection_rate"] == 0.0
    assert (tmp_path / "bench.csv").read_text().splitlines()[0].startswith("task,controller,role,preset,predictor")
    assert (tmp_path / "benchmark_bars.png").stat().st_size > 0
    assert "task preset_hard: hard, detector aggregate" in capsys.readouterr().out


def test_benchmark_rejects_unknown_names(capsys):
    assert cli.main(["benchmark", "--controllers", "bogus", "--quick"]) == 2
    assert "unknown controller 'bogus'" in capsys.readouterr().err
    assert cli.main(["benchmark", "--preset", "moon", "--quick"]) == 2
    assert "unknown preset 'moon'" in capsys.readouterr().err
    assert cli.main(["benchmark", "--controllers", "per_node+oracle:wide", "--quick"]) == 2
    assert "unknown variant 'wide'" in capsys.readouterr().err


def test_reproduce_command_draws_every_figure(tmp_path, capsys):
    assert cli.main(["reproduce", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for fig in ("Fig. 5a", "Fig. 5b", "Fig. 5c", "Fig. 6"):
        assert fig in out
    for name in ("fig5a_received_power.png", "fig5b_power_vs_N.png", "fig5c_power_vs_C.png", "fig6_topology.png"):
        assert (tmp_path / name).stat().st_size > 0
    results = json.loads((tmp_path / "results.json").read_text())
    power_vs_c = results["fig5bc"]["power_vs_C_w"]["10 dB"]
    assert power_vs_c[0] < power_vs_c[-1]  # C = 1 needs far less than C = 8
