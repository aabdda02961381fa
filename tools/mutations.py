"""The hand-written mutations of :mod:`tools.mutate`: one line each, over the physics
(covert_env/channel.py, simulator.py, mobility.py, radiometer.py), the tracker
(predictors/tracking/tracker.py) and the solvers (baselines/covert_first.py,
two_way.py, milp.py). M01-M19 are the survivors listed in issue 19; F01-F53 are a
fresh set. ``equivalent`` holds the argument for a mutation no test can tell from the
original (it is then expected to survive).

A mutation of the numpy reference path that the compiled kernels replace at run time
must be killed through the public API with the kernels both off and on; see
docs/testing.md.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Mutation:
    id: str
    path: str
    find: str  # must occur exactly once in the file
    replace: str
    tests: tuple[str, ...]
    note: str
    equivalent: str | None = None


CHANNEL = ("tests/test_pin_channel.py", "tests/test_physics.py", "tests/test_pinned_physics.py")
SENSING = ("tests/test_pin_channel.py", "tests/test_sensing.py")
MOTION = ("tests/test_pin_motion.py", "tests/test_physics.py")
RADIOMETER = ("tests/test_pin_channel.py", "tests/test_radiometer.py")
TRACKER = ("tests/test_pin_tracker.py", "tests/test_tracker.py")
SOLVERS = ("tests/test_pin_solvers.py", "tests/test_solvers.py", "tests/test_controllers.py")

_CH, _SIM, _MOB, _RAD = "covert_env/channel.py", "covert_env/simulator.py", "covert_env/mobility.py", "covert_env/radiometer.py"
_TRK = "predictors/tracking/tracker.py"
_CF, _TW, _MILP = "baselines/covert_first.py", "baselines/two_way.py", "baselines/milp.py"

MUTATIONS: tuple[Mutation, ...] = (
    # --- issue 19's survivors --------------------------------------------------------------
    Mutation("M01", _CH, "d2 ** (-eta / 2.0)", "d2 ** (-eta / 2.02)", CHANNEL, "air gain exponent for eta' != 2"),
    Mutation("M02", _SIM, "_floor_f32(power_to_dbm(power))[:, :, None] >= threshold",
             "_floor_f32(power_to_dbm(power))[:, :, None] > threshold", CHANNEL, "a node at exactly its threshold keeps its link"),
    Mutation("M03", _SIM, "self.two_way = reach & reach.transpose(0, 2, 1)", "self.two_way = reach | reach.transpose(0, 2, 1)",
             CHANNEL, "two-way links need both directions"),
    Mutation("M04", _SIM, "dbm = np.log10(np.maximum(nu[:n], np.float32(1e-30)))", "dbm = np.log(np.maximum(nu[:n], np.float32(1e-30)))",
             CHANNEL, "fading in dB (its scale)"),
    Mutation("M05", _SIM, "self._mean_threshold / -np.log1p(-g.outage_probability)",
             "self._mean_threshold / -np.log1p(-1.01 * g.outage_probability)", CHANNEL, "outage threshold, fading unknown"),
    Mutation("M06", _MOB, "cohesion = np.sin(bearing - phi)", "cohesion = np.sin(phi - bearing)", MOTION, "flocking cohesion gathers"),
    Mutation("M07", _MOB, "np.clip(error + cfg.alignment_gain_radps * align", "np.clip(error - cfg.alignment_gain_radps * align",
             MOTION, "patrol alignment steering"),
    Mutation("M08", _MOB, "np.sin(cfg.wind_direction_rad)])", "1.01 * np.sin(cfg.wind_direction_rad)])", MOTION,
             "wind displaces by its vector"),
    Mutation("M09", _RAD, "p = np.maximum.accumulate(p)", "p = p", RADIOMETER, "finite-sample table made monotone"),
    Mutation("M10", _TRK, "self._dof += 3.0 * (m - 4) * vis.sum(axis=1)", "self._dof += 3.0 * (m - 3) * vis.sum(axis=1)",
             TRACKER, "noise estimate's degrees of freedom"),
    Mutation("M11", _TRK, "m = H if first else min(H, elapsed)", "m = H if first else min(H, elapsed + 1)", TRACKER,
             "each measurement fused once"),
    Mutation("M12", _TRK, "T = np.exp(-0.5 * d**2) + 1e-9", "T = np.exp(-0.5 * d**2) + 1e-3", TRACKER, "turn-mode mixing floor"),
    Mutation("M13", _CF, "self.margin_m + self.margin_rate_mps * age_steps", "self.margin_m + self.margin_rate_mps * 0.99 * age_steps",
             SOLVERS, "margin radius growth"),
    Mutation("M14", _CF, "feasible = need <= self.max_power_w", "feasible = need < self.max_power_w", SOLVERS,
             "a node needing exactly Pmax is kept"),
    Mutation("M15", _CF, "cost = -1.0 + 0.5 * sub.sum(axis=0)", "cost = -1.0 - 0.5 * sub.sum(axis=0)", SOLVERS,
             "tie-break: the quieter set among equal ones"),
    Mutation("M16", _TW, "cost[:Z] = 1e-4 * increments", "cost[:Z] = 1e-3 * increments", SOLVERS, "two_way objective weighting"),
    Mutation("M17", _TW, "(rank < self.max_partners) | (rank.T < self.max_partners)",
             "(rank < self.max_partners) & (rank.T < self.max_partners)", SOLVERS, "max_partners keeps a pair cheap for either end"),
    Mutation("M18", _MILP, "mip_rel_gap: float = 1e-6,", "mip_rel_gap: float = 0.05,", SOLVERS, "MILP solved to optimality"),
    Mutation("M19", _MILP, "optimal=result.status == 0,", "optimal=result.status in (0, 1, 4),", SOLVERS,
             "a limit-stopped solve is not optimal"),
    # --- a fresh set: channel -----------------------------------------------------------------
    Mutation("F01", _CH, "return (gain * power[..., None, :]).sum(axis=-1)", "return (gain * power[..., None, :]).max(axis=-1)",
             CHANNEL, "aggregate received power sums the nodes"),
    Mutation("F02", _CH, "for k in range(3):  # per coordinate", "for k in range(2):  # per coordinate", CHANNEL,
             "air distance is 3-D"),
    Mutation("F03", _CH, "return (received > det.detection_threshold_w).astype(float)",
             "return (received >= det.detection_threshold_w).astype(float)", CHANNEL, "detected only above P_det"),
    Mutation("F04", _CH, "return 1.0 - np.multiply.reduce(1.0 - uav_probability, axis=-1)", "return uav_probability.max(axis=-1)",
             RADIOMETER, "network probability compounds the wardens"),
    Mutation("F05", _CH, "pairs = (sizes - 1).sum(axis=1) / (n * (n - 1))", "pairs = (sizes - 1).sum(axis=1) / (n * n)", CHANNEL,
             "connected pairs share"),
    Mutation("F06", _CH, "((gain * power[..., None, :]).max(axis=-1) > det", "((gain * power[..., None, :]).sum(axis=-1) > det",
             CHANNEL, "per_node detector: the strongest node"),
    Mutation("F53", _CH, "return reach & reach.T", "return reach | reach.T", CHANNEL, "two_way_links function"),
    # --- simulator -------------------------------------------------------------------------------
    Mutation("F07", _SIM, "* distance**g.ground_path_loss_exponent", "* distance**(g.ground_path_loss_exponent + 0.01)", CHANNEL,
             "ground path-loss exponent"),
    Mutation("F08", _SIM, "required[part] = np.partition(dense, C - 1, axis=-1)[..., C - 1]",
             "required[part] = np.partition(dense, C, axis=-1)[..., C]", CHANNEL, "tau_i(C) is the C-th smallest threshold"),
    Mutation("F09", _SIM, "(self.out_links >= cfg.ground.required_links).sum(axis=1)", "(self.out_links > cfg.ground.required_links).sum(axis=1)",
             CHANNEL, "a node with exactly C links is satisfied"),
    Mutation("F10", _SIM, "- r.detection_penalty * detection_probability", "+ r.detection_penalty * detection_probability", CHANNEL,
             "reward: detection penalised"),
    Mutation("F11", _SIM, "total_power_w / (g.num_nodes * g.max_power_w)", "total_power_w / g.max_power_w", CHANNEL,
             "reward: mean power over Pmax"),
    Mutation("F12", _SIM, "self.rx_ratio = self.received_power.max(axis=1)", "self.rx_ratio = self.received_power.mean(axis=1)",
             CHANNEL, "rx_ratio is the largest UAV's"),
    Mutation("F13", _SIM, "self.detected = self.detection_probability > 0.5", "self.detected = self.detection_probability >= 0.5",
             CHANNEL, "threshold detectors' flag",
             equivalent="under the threshold detectors every UAV's probability is exactly 0.0 or 1.0 "
                        "(channel.uav_detection_probability casts a bool), so > 0.5 and >= 0.5 agree on every input"),
    Mutation("F14", _SIM, "y[above] = np.nextafter(y[above], np.float32(-np.inf))",
             "y[above] = np.nextafter(y[above], np.float32(np.inf))", CHANNEL, "a power just below a threshold makes no link"),
    Mutation("F15", _SIM, "dbm *= np.float32(-10.0)", "dbm *= np.float32(-11.0)", CHANNEL, "fading applied in dB with factor 10"),
    Mutation("F16", _SIM, "tracks += s.sensing_noise_m * noise", "tracks += 0.9 * s.sensing_noise_m * noise", SENSING,
             "sensing noise standard deviation"),
    Mutation("F17", _SIM, "visible = draws >= s.sensing_dropout", "visible = draws >= 2.0 * s.sensing_dropout", SENSING,
             "dropout probability"),
    Mutation("F18", _SIM, "true_tracks = self._traj[:, k - d - H + 1 : k - d + 1]", "true_tracks = self._traj[:, k - H + 1 : k + 1]",
             SENSING, "sensing delay"),
    Mutation("F19", _SIM, "forecast = out[:, d : d + S].astype(float)", "forecast = out[:, :S].astype(float)", SENSING,
             "a delayed forecast starts at the next step"),
    Mutation("F20", _SIM, "self.connected = self.largest_component == 1.0", "self.connected = self.largest_component >= 0.5",
             CHANNEL, "connected means one component"),
    # --- mobility --------------------------------------------------------------------------------
    Mutation("F21", _MOB, "return (dx * dx + dy * dy <= self._d2) & self._not_self", "return (dx * dx + dy * dy < self._d2) & self._not_self",
             MOTION, "a UAV exactly D away is a neighbour"),
    Mutation("F22", _MOB, "self.x[idx] = x + dt * (v * cos_phi + self._wind[0])", "self.x[idx] = x + dt * (v * np.cos(new_phi) + self._wind[0])",
             MOTION, "positions advance with the previous heading"),
    Mutation("F23", _MOB, "align = (_row_sum(adj, sin_phi) * cos_phi - _row_sum(adj, cos_phi) * sin_phi) / n\n",
             "align = (_row_sum(adj, sin_phi) * cos_phi + _row_sum(adj, cos_phi) * sin_phi) / n\n", MOTION, "flocking alignment"),
    Mutation("F24", _MOB, "return np.where(count > 0, steer, 0.0)", "return steer", MOTION, "no steering without neighbours"),
    Mutation("F25", _MOB, "omega = _row_sum(group, omega) / group.sum(axis=2)",
             "omega = _row_sum(adj, omega) / np.maximum(adj.sum(axis=2), 1)", MOTION, "consensus includes the UAV itself"),
    Mutation("F26", _MOB, "error = np.angle(np.exp(1j * (bearing - phi)))", "error = np.angle(np.exp(1j * (phi - bearing)))", MOTION,
             "patrol steers towards its waypoint"),
    Mutation("F27", _MOB, "align, -cfg.max_turn_rate_radps, cfg.max_turn_rate_radps)",
             "align, -2 * cfg.max_turn_rate_radps, 2 * cfg.max_turn_rate_radps)", MOTION, "patrol turn rate bound"),
    Mutation("F28", _MOB, "(dt * np.arange(m))[None, :, None]", "(dt * np.arange(1, m + 1))[None, :, None]", MOTION,
             "closed-form consensus flight"),
    # --- radiometer ------------------------------------------------------------------------------
    Mutation("F29", _RAD, "return np.minimum(1.0, np.log1p(s) / _log_span(rho))", "return np.minimum(1.0, s / _log_span(rho))",
             RADIOMETER, "closed-form detection probability"),
    Mutation("F30", _RAD, "return 2.0 * math.log(rho)", "return 2.0 * math.log10(rho)", RADIOMETER, "width of the noise support"),
    Mutation("F31", _RAD, "return 10.0 ** ((det.warden_noise_dbm - 30.0) / 10.0) / rho",
             "return 10.0 ** ((det.warden_noise_dbm - 30.0) / 10.0) * rho", RADIOMETER, "noise support's lower end"),
    Mutation("F32", _RAD, "return -math.expm1(math.log1p(-eps) / int(num_uavs))", "return eps / int(num_uavs)", RADIOMETER,
             "per-UAV budget"),
    Mutation("F33", _RAD, "return 1.0 - np.prod(1.0 - p, axis=axis)", "return p.max(axis=axis)", RADIOMETER,
             "radiometer network probability"),
    # --- tracker ---------------------------------------------------------------------------------
    Mutation("F34", _TRK, "is not None or m < 5:", "is not None or m < 6:", TRACKER, "noise estimated from 5 positions on"),
    Mutation("F35", _TRK, "self._qv = (self.config.accel_std_mps2 * dt * dt) ** 2", "self._qv = (self.config.accel_std_mps2 * dt) ** 2",
             TRACKER, "process noise per step"),
    Mutation("F36", _TRK, "C, R = C_all[:, n], np.exp(1j * turn * n)", "C, R = C_all[:, n], np.exp(1j * turn * (n - 1))", TRACKER,
             "n-step turn of the velocity"),
    Mutation("F37", _TRK, "    b2 = b + Qvv\n", "    b2 = b\n", TRACKER, "velocity variance grows"),
    Mutation("F38", _TRK, "loglik = -m * np.log(np.pi * s2)", "loglik = -m * np.log(s2)", TRACKER,
             "the Kalman update's log-likelihood (the bank's weights do not see the constant; update() returns it)"),
    Mutation("F39", _TRK, "powers[..., 1:] = np.exp(1j * self.turn)[..., None]", "powers[..., 1:] = np.exp(-1j * self.turn)[..., None]",
             TRACKER, "forecast turns the right way"),
    Mutation("F40", _TRK, "np.where(curv < 0, 0.5 * (lm - lp)", "np.where(curv < 0, 0.5 * (lp - lm)", TRACKER,
             "mode refined by the parabola's vertex"),
    Mutation("F41", _TRK, "pos_std = np.sqrt(np.maximum((w * (self.a + spread)).sum(-1), 0.0) / 2.0)",
             "pos_std = np.sqrt(np.maximum((w * (self.a + spread)).sum(-1), 0.0))", TRACKER, "position std per coordinate"),
    Mutation("F54", _TRK, "(w * (self.a + spread)).sum(-1)", "(w * self.a).sum(-1)", TRACKER,
             "position std includes the bank's spread"),
    # --- solvers ---------------------------------------------------------------------------------
    Mutation("F42", _CF, "feasible &= (load <= limit).all(axis=0)", "feasible &= (load <= limit).any(axis=0)", SOLVERS,
             "per_node covert_first: every UAV"),
    Mutation("F43", _CF, "np.count_nonzero(need <= self.max_power_w)) - len(on)", "np.count_nonzero(need < self.max_power_w)) - len(on)",
             SOLVERS, "last_silenced counts a node at exactly Pmax"),
    Mutation("F44", _CF, "limit = 10.0 ** (-self.margin_db / 10.0)", "limit = 10.0 ** (-self.margin_db / 20.0)", SOLVERS,
             "margin_db in power dB"),
    Mutation("F45", _CF, "age_steps = float(obs[\"forecast_age\"][0]) * self.config.sensing.sensing_interval",
             "age_steps = float(obs[\"forecast_age\"][0])", SOLVERS, "forecast age in steps"),
    Mutation("F46", _TW, "pair_cost = np.maximum(thr, thr.T)", "pair_cost = np.minimum(thr, thr.T)", SOLVERS,
             "a two-way pair needs both ends"),
    Mutation("F47", _TW, "cost[t] = 1.0", "cost[t] = 0.0", SOLVERS, "max_received minimises the received power"),
    Mutation("F48", _TW, "lower[np.flatnonzero(z_node == n)[: need[n]]] = 1.0", "lower[np.flatnonzero(z_node == n)[: need[n] - 1]] = 1.0",
             SOLVERS, "first need_n levels fixed",
             equivalent="a node with need_n links has y_p = 1 for need_n pairs, each forcing its own level z_nk = 1; the chain "
                        "z_n,k-1 >= z_nk then forces every cheaper level, so its first need_n levels are 1 in every feasible "
                        "point: the bounds only tell the solver so (the feasible set and the optimum are the same)"),
    Mutation("F49", _TW, "        cost[:Z] = increments\n", "        cost[:Z] = levels\n", SOLVERS, "total_power objective"),
    Mutation("F50", _MILP, "options[\"node_limit\"] = int(node_limit)", "options[\"node_limit\"] = int(node_limit) + 10**6", SOLVERS,
             "node_limit reaches HiGHS"),
    Mutation("F51", _MILP, "offsets = np.cumsum([0] + [len(b.lo) for b in blocks[:-1]])", "offsets = np.zeros(len(blocks), dtype=int)",
             SOLVERS, "constraint blocks stacked"),
    Mutation("F52", _MILP, "lo = np.array([r[1] for r in rows], dtype=float)", "lo = np.array([r[2] for r in rows], dtype=float)",
             SOLVERS, "dict rows' lower bounds"),
)
