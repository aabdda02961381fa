"""The radiometer warden: the closed form and the finite-sample radiometer against Monte Carlo
runs of the noise-uncertainty model, the calibration p(P_det) = epsilon, the configuration's
checks, and the controllers' constraint p_l <= epsilon against R_l <= bound."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

import baselines
from baselines.base import detection_limits_w
from scripts import load_script
from covert_env import radiometer
from covert_env.config import MAX_RADIOMETER_SAMPLES, make_config
from covert_env.gym_env import CovertCommEnv


def radiometer_config(preset: str = "hard", **overrides):
    return make_config(preset, detector="radiometer", **overrides)


# --- Monte Carlo of the model (independent of the module's formulas) ---------------------------

def monte_carlo_error(stat0: np.ndarray, stat1: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Empirical P_FA + P_MD of "detect when the statistic > t" for each t."""
    fa = 1.0 - np.searchsorted(np.sort(stat0), thresholds, side="right") / len(stat0)
    md = np.searchsorted(np.sort(stat1), thresholds, side="left") / len(stat1)
    return fa + md


def draw_statistics(rng, a: float, rho: float, s: float, m: int, n: int | None):
    """Radiometer statistics under H0 and H1: noise log-uniform on [a, a rho^2] (ln x uniform),
    times the mean of n unit-power complex Gaussian samples' powers when n is finite."""
    x0 = a * np.exp(rng.uniform(0.0, 2.0 * math.log(rho), m))
    x1 = a * np.exp(rng.uniform(0.0, 2.0 * math.log(rho), m))
    if n is None:
        return x0, x1 + s

    def sample_power():  # the samples themselves for small n, their chi-square (Gamma) law beyond
        if n <= 8:
            z = rng.standard_normal((m, n)) + 1j * rng.standard_normal((m, n))
            return (np.abs(z) ** 2 / 2).mean(axis=1)
        return rng.gamma(n, 1.0 / n, m)

    return x0 * sample_power(), (x1 + s) * sample_power()


def best_monte_carlo_probability(stat0, stat1) -> float:
    """1 - the smallest empirical detection error over thresholds (optimised numerically)."""
    pooled = np.sort(np.concatenate([stat0, stat1]))[::20]
    return float(1.0 - monte_carlo_error(stat0, stat1, pooled).min())


# --- closed form --------------------------------------------------------------------------------

@pytest.mark.parametrize("uncertainty_db", [0.5, 2.0, 5.0])
def test_closed_form_matches_monte_carlo_with_optimised_threshold(uncertainty_db):
    config = radiometer_config(noise_uncertainty_db=uncertainty_db)
    a, rho = radiometer.noise_lower_w(config), radiometer.uncertainty_factor(config)
    rng = np.random.default_rng(1)
    for s_over_a in (0.02, 0.2, 0.8, 0.5 * (rho * rho - 1.0), 0.95 * (rho * rho - 1.0)):
        stat0, stat1 = draw_statistics(rng, a, rho, s_over_a * a, 200_000, None)
        expected = best_monte_carlo_probability(stat0, stat1)
        got = float(radiometer.uav_detection_probability(np.array([s_over_a * a]), config)[0])
        assert abs(got - expected) < 0.01, (uncertainty_db, s_over_a, got, expected)
        # the optimal threshold is a + s: there the error is the whole of xi* = 1 - p
        at_optimum = monte_carlo_error(stat0, stat1, np.array([a + s_over_a * a]))[0]
        assert abs(at_optimum - (1.0 - got)) < 0.01


@pytest.mark.parametrize("epsilon", [0.01, 0.1, 0.5])
@pytest.mark.parametrize("uncertainty_db", [0.5, 2.0, 6.0])
@pytest.mark.parametrize("samples", [None, 20])
def test_default_noise_puts_epsilon_at_p_det(epsilon, uncertainty_db, samples):
    config = radiometer_config(covertness_epsilon=epsilon, noise_uncertainty_db=uncertainty_db, radiometer_samples=samples)
    p_det = config.detection.detection_threshold_w
    p = radiometer.uav_detection_probability(np.array([p_det, p_det * (1 - 1e-6), p_det * (1 + 1e-6)]), config)
    assert p[0] == pytest.approx(epsilon, rel=1e-9, abs=1e-12)
    assert p[1] < epsilon < p[2]
    assert radiometer.received_power_bound(epsilon, config) == p_det
    if samples is None:  # a = P_det / (rho^(2 eps) - 1), by hand
        rho = 10 ** (uncertainty_db / 10)
        assert radiometer.noise_lower_w(config) == pytest.approx(p_det / (rho ** (2 * epsilon) - 1), rel=1e-12)
        assert radiometer.nominal_noise_w(config) == pytest.approx(rho * p_det / (rho ** (2 * epsilon) - 1), rel=1e-12)


def test_design_example_numbers():
    """docs/model.md section 4: rho = 2 dB, epsilon = 0.1: 0.10 at P_det, 0.43 at 5 P_det, 1 from ~16 P_det."""
    config = radiometer_config()
    p_det = config.detection.detection_threshold_w
    p = radiometer.uav_detection_probability(np.array([1.0, 5.0, 15.0, 17.0]) * p_det, config)
    assert np.round(p[:2], 2).tolist() == [0.10, 0.43]
    assert p[2] < 1.0 and p[3] == 1.0


@pytest.mark.parametrize("overrides", [{}, {"noise_uncertainty_db": 4.0, "warden_noise_dbm": -25.0}])
def test_probability_is_monotone_and_one_from_the_support_width(overrides):
    config = radiometer_config(**overrides)
    a, rho = radiometer.noise_lower_w(config), radiometer.uncertainty_factor(config)
    full = a * (rho * rho - 1.0)  # b - a
    R = np.concatenate([[0.0], np.geomspace(1e-6, 10.0, 4000)]) * full
    p = radiometer.uav_detection_probability(R, config)
    assert p[0] == 0.0 and (np.diff(p) >= 0).all()
    assert (np.diff(p[R < full]) > 0).all()  # strictly increasing below saturation
    assert (p[R >= full] == 1.0).all() and (p[R < full * (1 - 1e-9)] < 1.0).all()


def test_explicit_warden_noise_by_hand():
    config = radiometer_config(warden_noise_dbm=-30.0, noise_uncertainty_db=3.0)
    rho = 10 ** 0.3
    s0 = 1e-6  # -30 dBm
    assert radiometer.nominal_noise_w(config) == pytest.approx(s0, rel=1e-12)
    assert radiometer.noise_lower_w(config) == pytest.approx(s0 / rho, rel=1e-12)
    bound = radiometer.received_power_bound(0.1, config)
    assert bound == pytest.approx(s0 / rho * (rho ** 0.2 - 1), rel=1e-12)
    assert radiometer.uav_detection_probability(np.array(bound), config) == pytest.approx(0.1, rel=1e-9)
    # batch-first: any leading shape, elementwise
    R = np.random.default_rng(0).uniform(0, 3 * bound, (3, 5, 4))
    p = radiometer.uav_detection_probability(R, config)
    assert p.shape == R.shape
    assert np.allclose(p, np.minimum(1, np.log1p(R / (s0 / rho)) / (2 * math.log(rho))), rtol=1e-12)


# --- finite samples -----------------------------------------------------------------------------

@pytest.mark.parametrize("samples", [1, 4, 50])
def test_finite_sample_radiometer_matches_monte_carlo(samples):
    config = radiometer_config(radiometer_samples=samples)
    a, rho = radiometer.noise_lower_w(config), radiometer.uncertainty_factor(config)
    rng = np.random.default_rng(2)
    for s_over_a in (0.1, 0.6, 2.0, 8.0):
        stat0, stat1 = draw_statistics(rng, a, rho, s_over_a * a, 200_000, samples)
        p, t = radiometer.finite_sample_probability(np.array([s_over_a]), rho, samples)
        # the error at the module's threshold, against the empirical one at the same threshold
        assert abs(monte_carlo_error(stat0, stat1, t * a)[0] - (1 - p[0])) < 0.006
        # and no threshold does better by more than Monte Carlo noise: the threshold is optimal
        best = best_monte_carlo_probability(stat0, stat1)
        assert abs(best - p[0]) < 0.01, (samples, s_over_a, best, p[0])
        table = radiometer.uav_detection_probability(np.array([s_over_a * a]), config)[0]
        assert table == pytest.approx(p[0], abs=1e-3)


def test_finite_sample_radiometer_converges_to_the_closed_form():
    closed = radiometer_config(warden_noise_dbm=-20.0)
    R = np.linspace(0.0, 1.5, 301) * radiometer.noise_lower_w(closed)
    p_inf = radiometer.uav_detection_probability(R, closed)
    gaps = []
    for n in (3, 30, 300, 3000, 30000):
        p_n = radiometer.uav_detection_probability(R, radiometer_config(warden_noise_dbm=-20.0, radiometer_samples=n))
        assert (p_n <= p_inf + 2e-3).all()  # fewer samples never help the warden
        assert (np.diff(p_n) >= 0).all()
        gaps.append(np.abs(p_n - p_inf).max())
    assert all(later < earlier for earlier, later in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < 0.02


# --- network probability and the per-UAV budget ------------------------------------------------

def test_network_probability_and_per_uav_budget_by_hand():
    assert radiometer.network_detection_probability(np.array([0.1, 0.2])) == pytest.approx(0.28)
    batch = radiometer.network_detection_probability(np.array([[0.0, 0.0, 0.5], [1.0, 0.0, 0.0]]))
    assert batch.tolist() == [0.5, 1.0]
    budget = radiometer.per_uav_budget(0.1, 4)
    assert (1 - budget) ** 4 == pytest.approx(0.9, rel=1e-12)
    assert radiometer.network_detection_probability(np.full(4, 0.1)) == pytest.approx(1 - 0.9 ** 4)  # 0.34


@pytest.mark.parametrize("overrides", [{}, {"noise_uncertainty_db": 8.0}, {"radiometer_samples": 10}])
def test_network_bound_holds_the_network_at_epsilon(overrides):
    config = radiometer_config(**overrides)
    eps = config.detection.covertness_epsilon
    r_net = radiometer.network_received_power_bound(eps, config)
    r_uav = radiometer.received_power_bound(eps, config)
    assert 0 < r_net <= r_uav
    rng = np.random.default_rng(3)
    share = rng.dirichlet(np.full(4, 0.3), size=20_000)  # random splits of the whole budget
    p = radiometer.uav_detection_probability(share * r_net, config)
    net = radiometer.network_detection_probability(p)
    assert (net <= eps + 1e-12).all()
    assert net.max() > 0.8 * eps  # and it is not far from tight
    if not overrides:  # 2 ln rho < 1: h convex, the whole budget can go to one UAV
        assert r_net == pytest.approx(r_uav, rel=1e-6)


# --- configuration -----------------------------------------------------------------------------

@pytest.mark.parametrize(
    "field, value",
    [("noise_uncertainty_db", 0.0), ("noise_uncertainty_db", -1.0), ("noise_uncertainty_db", math.nan),
     ("noise_uncertainty_db", "2"), ("covertness_epsilon", 0.0), ("covertness_epsilon", 0.51),
     ("covertness_epsilon", -0.1), ("covertness_epsilon", math.nan), ("warden_noise_dbm", math.nan),
     ("warden_noise_dbm", math.inf), ("warden_noise_dbm", -math.inf), ("warden_noise_dbm", "loud"),
     ("radiometer_samples", 0), ("radiometer_samples", -3), ("radiometer_samples", 2.5),
     ("radiometer_samples", True), ("radiometer_samples", MAX_RADIOMETER_SAMPLES + 1)],
)
def test_bad_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        radiometer_config(**{field: value})


def test_good_values_are_accepted():
    config = radiometer_config(covertness_epsilon=0.5, noise_uncertainty_db=0.1, warden_noise_dbm=-100.0, radiometer_samples=1)
    assert config.detection.radiometer_samples == 1
    assert radiometer_config(radiometer_samples=MAX_RADIOMETER_SAMPLES).detection.radiometer_samples == MAX_RADIOMETER_SAMPLES
    with pytest.raises(ValueError, match="epsilon"):
        radiometer.received_power_bound(1.5, config)


# --- controllers: p_l <= epsilon is R_l <= the limit ------------------------------------------

@pytest.mark.parametrize(
    "overrides", [{}, {"warden_noise_dbm": -28.0}, {"noise_uncertainty_db": 5.0, "covertness_epsilon": 0.3},
                  {"radiometer_samples": 8}, {"radiometer_samples": 8, "warden_noise_dbm": -18.0}],
)
def test_controller_limit_is_the_constraint_p_le_epsilon(overrides):
    config = radiometer_config(**overrides)
    eps = config.detection.covertness_epsilon
    limit, network = detection_limits_w(config)
    assert network == math.inf
    if "warden_noise_dbm" not in overrides:
        assert limit == config.detection.detection_threshold_w
    R = limit * np.random.default_rng(7).uniform(0.0, 3.0, (5000, 4))
    p = radiometer.uav_detection_probability(R, config)
    assert ((p <= eps) == (R <= limit)).all()
    assert (R <= limit).any() and (R > limit).any()


def observations(preset: str, seeds=(0, 1), steps: int = 200, every: int = 20, **overrides):
    out = []
    for seed in seeds:
        env = CovertCommEnv(preset=preset, predictor="oracle", **overrides)
        obs, _ = env.reset(seed=seed)
        silent = -np.ones(env.config.ground.num_nodes, dtype=np.float32)
        for t in range(steps):
            if t % every == 0:
                out.append({k: v.copy() for k, v in obs.items()})
            obs, *_ = env.step(silent)
    return out, env.config


@pytest.fixture(scope="module")
def hard_observations():
    return observations("hard_flocking")


def forecast_received(ctrl, obs, power):
    return ctrl.air_gain(ctrl.check_observation(obs)) @ power


def test_covert_first_plans_the_same_under_the_default_radiometer(hard_observations):
    obs_list, config = hard_observations
    aggregate = baselines.get("covert_first", config.replace(detector="aggregate"))
    radio = baselines.get("covert_first", config.replace(detector="radiometer"))
    # an explicit nominal noise whose bound is 2 P_det plans as the aggregate detector at 2 P_det
    p_det = config.detection.detection_threshold_w
    probe = config.replace(detector="radiometer", warden_noise_dbm=0.0)
    s0_w = 1e-3 * 2 * p_det / radiometer.received_power_bound(0.1, probe)
    loud = baselines.get("covert_first", config.replace(detector="radiometer", warden_noise_dbm=10 * math.log10(s0_w / 1e-3)))
    doubled = baselines.get("covert_first", config.replace(detector="aggregate", detection_threshold_w=2 * p_det))
    assert loud.uav_limit_w == pytest.approx(2 * p_det, rel=1e-9)
    silenced = 0
    for obs in obs_list:
        p_agg = aggregate.powers(aggregate.check_observation(obs))
        p_rad = radio.powers(radio.check_observation(obs))
        assert (p_agg == p_rad).all() and aggregate.last_status == radio.last_status
        assert (loud.powers(loud.check_observation(obs)) == doubled.powers(doubled.check_observation(obs))).all()
        silenced += radio.last_silenced
        p = radiometer.uav_detection_probability(forecast_received(radio, obs, p_rad), radio.config)
        assert (p <= config.detection.covertness_epsilon).all()
    assert silenced > 0  # the constraint binds on these instances


def test_covert_first_network_option_holds_the_network_at_epsilon(hard_observations):
    obs_list, config = hard_observations
    config = config.replace(detector="radiometer")
    eps = config.detection.covertness_epsilon
    options = {"margin_m": 0.0, "margin_rate_mps": 0.0}  # oracle forecasts: plan on them exactly
    per_uav = baselines.get("covert_first", config, **options)
    network = baselines.get("covert_first", config, covertness="network", **options)
    worse = 0
    worst_per_uav = 0.0
    for obs in obs_list:
        p_uav = per_uav.powers(per_uav.check_observation(obs))
        p_net = network.powers(network.check_observation(obs))
        net = radiometer.network_detection_probability(
            radiometer.uav_detection_probability(forecast_received(network, obs, p_net), config))
        assert net <= eps
        assert not network.forecast_detected(network.check_observation(obs), p_net)
        assert np.count_nonzero(p_net) <= np.count_nonzero(p_uav)
        worse += np.count_nonzero(p_net) < np.count_nonzero(p_uav)
        worst_per_uav = max(worst_per_uav, float(radiometer.network_detection_probability(
            radiometer.uav_detection_probability(forecast_received(per_uav, obs, p_uav), config))))
    assert worst_per_uav > eps  # per-UAV covertness lets the network exceed epsilon here
    assert worse > 0


def test_covert_first_network_option_is_optimal_for_its_constraint():
    """N = 8: the network option's node count against every subset meeting the same linear rows."""
    obs_list, config = observations("hard", seeds=(0, 1, 2), steps=120, every=30, num_nodes=8, required_links=2,
                                    uav_altitude_m=100.0)
    config = config.replace(detector="radiometer")
    ctrl = baselines.get("covert_first", config, covertness="network", margin_m=0.0, margin_rate_mps=0.0)
    subsets = np.array(list(itertools.product([0, 1], repeat=8)), dtype=float)
    binding = 0
    for obs in obs_list:
        o = ctrl.check_observation(obs)
        power = ctrl.powers(o)
        need = ctrl.required_power_w(o)
        gain = ctrl.air_gain(o)
        ok_nodes = need <= ctrl.max_power_w
        load = (subsets * np.where(ok_nodes, need, 0.0)) @ gain.T  # (S, L) received power per subset
        limit = (1 - 1e-5) * ctrl.uav_limit_w
        fits = (load <= limit).all(axis=1) & (load.sum(axis=1) <= limit * ctrl.network_limit_w / ctrl.uav_limit_w)
        fits &= (subsets[:, ~ok_nodes] == 0).all(axis=1)
        assert np.count_nonzero(power) == int(subsets[fits].sum(axis=1).max())
        binding += np.count_nonzero(power) < ok_nodes.sum()
    assert binding > 0


def test_threshold_detectors_ignore_the_covertness_option(hard_observations):
    obs_list, config = hard_observations
    a = baselines.get("covert_first", config)
    b = baselines.get("covert_first", config, covertness="network")
    assert detection_limits_w(config, "network") == (config.detection.detection_threshold_w, math.inf)
    for obs in obs_list[:4]:
        assert (a.powers(a.check_observation(obs)) == b.powers(b.check_observation(obs))).all()
    with pytest.raises(ValueError, match="covertness"):
        baselines.get("per_node", config, covertness="both")


# --- through the environment (the core draws; here: one definition of p, and the example) -------

@pytest.mark.parametrize("overrides", [{"warden_noise_dbm": -24.0}, {"radiometer_samples": 6}])
def test_env_reports_the_radiometer_probability_of_the_received_power(overrides):
    import gymnasium as gym

    env = gym.make("covert_env:CovertComm-v0", preset="hard_flocking", detector="radiometer", **overrides)
    config = env.unwrapped.config
    controller = baselines.get("per_node", config)
    obs, _ = env.reset(seed=5)
    probabilities = []
    for _ in range(120):
        obs, _, _, _, info = env.step(controller.predict(obs)[0])
        p_l = radiometer.uav_detection_probability(info["received_power"], config)
        np.testing.assert_allclose(info["uav_detection_probability"], p_l, rtol=1e-12, atol=1e-15)
        assert info["detection_probability"] == pytest.approx(float(radiometer.network_detection_probability(p_l)), abs=1e-12)
        probabilities.append(info["detection_probability"])
    assert 0.0 < np.mean(probabilities) < 1.0
    env.close()


def test_detection_probability_example_runs(tmp_path):
    module = load_script("benchmarks/detection_probability.py")
    runs = tuple(r for r in module.RUNS if r[2] in ("oracle", "last_seen"))
    out = tmp_path / "p.png"
    summary = module.main(module.Args(steps=30, out=str(out), runs=runs))
    assert out.exists() and set(summary) == {"per_uav", "network"}
    assert set(summary["network"]) == {r[0] for r in runs}
    for row in [*summary["per_uav"].values(), *summary["network"].values()]:
        assert 0.0 <= row["covertness_violation_rate"] <= 1.0
        assert 0.0 <= row["excess_detection_probability"] <= row["detection_probability_mean"] + 1e-12


def test_radiometer_readme_line_compares_gkae_with_the_baselines():
    from tools import readme_tables
    from covert_uav.benchmark import RESULT_KEYS

    def row(label, violations, excess):
        r = {k: 0.5 for k in RESULT_KEYS}
        r.update(controller=label, preset="hard", predictor=label.split("+")[1].split(":")[0], detector="radiometer",
                 episodes=3, steps_per_episode=800, seed=0, detected_when_feasible=None, decision_ms_median=0.1,
                 covertness_violation_rate=violations, excess_detection_probability=excess)
        return r

    rows = [row("covert_first+gkae", 0.1, 0.01), row("covert_first+last_seen", 0.2, 0.04),
            row("covert_first+constant_velocity", 0.05, 0.01),
            row("covert_first+gkae:network", 0.0, 0.0), row("covert_first+last_seen:network", 0.04, 0.001)]
    text = readme_tables.radiometer_table(rows)
    assert "| covert_first+gkae:network | hard |" in text
    assert ("* hard, per-UAV covertness: with GKAE forecasts P > epsilon on 10.0% of steps, excess 0.01; "
            "last_seen 20.0% and 0.04 (violations 50% lower, excess 75% lower); "
            "constant_velocity 5.0% and 0.01 (violations 100% higher, excess 0% lower).") in text
    assert "* hard, network covertness: with GKAE forecasts P > epsilon on 0.0% of steps, excess 0; " \
           "last_seen 4.0% and 0.001 (violations 100% lower, excess 100% lower)." in text
