"""The hand-written mutations of :mod:`tools.mutate`: one line each, over the physics
(covert_env/channel.py, simulator.py, mobility.py, radiometer.py), the tracker
(predictors/tracking/tracker.py) and the solvers (baselines/covert_first.py and its
forecast margin in base.py, two_way.py, milp.py), and the step's kernels (covert_env/kernels.py, the numpy
reference, run with ``backend="numpy"``; covert_env/_numba_kernels.py, the compiled
ones, the default). M01-M19 are the survivors listed in issue 19, a suffix ``n`` the same
mutation of the compiled kernel, ``s`` of the simulator's on-demand link matrices, ``k``
of the numpy kernel where the channel function is no longer on the env's path; F01-F55
are a fresh set. ``equivalent`` holds the argument for a mutation no test can tell from
the original (it is then expected to survive). The tests kill every mutation through the
public API (envs, channel, swarm, tracker, controller and solver functions), never by
comparing the two kernel backends.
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
    backend: str | None = None  # COVERT_BACKEND for the run: "numpy" or "numba" (None: the default)


CHANNEL = ("tests/test_pin_channel.py", "tests/test_physics.py", "tests/test_pinned_physics.py")
SENSING = ("tests/test_pin_channel.py", "tests/test_sensing.py")
MOTION = ("tests/test_pin_motion.py", "tests/test_physics.py")
RADIOMETER = ("tests/test_pin_channel.py", "tests/test_radiometer.py")
TRACKER = ("tests/test_pin_tracker.py", "tests/test_tracker.py")
SOLVERS = ("tests/test_pin_solvers.py", "tests/test_solvers.py", "tests/test_controllers.py")

_CH, _SIM, _MOB, _RAD = "covert_env/channel.py", "covert_env/simulator.py", "covert_env/mobility.py", "covert_env/radiometer.py"
_KNP, _KNB = "covert_env/kernels.py", "covert_env/_numba_kernels.py"  # the numpy reference kernels, the compiled ones
_DNB = "covert_env/_numba_dense.py"  # the compiled dense threshold matrices
NP, NB = "numpy", "numba"
_TRK = "predictors/tracking/tracker.py"
_KAL = "predictors/tracking/kalman.py"
_CF, _TW, _MILP = "baselines/covert_first.py", "baselines/two_way.py", "baselines/milp.py"
_BASE = "baselines/base.py"  # covert_first's forecast margin (ForecastMargin)

MUTATIONS: tuple[Mutation, ...] = (
    # --- issue 19's survivors --------------------------------------------------------------
    Mutation("M01", _CH, "d2 ** (-eta / 2.0)", "d2 ** (-eta / 2.02)", CHANNEL, "air gain exponent for eta' != 2"),
    Mutation("M02", _KNP, "reach = floor_f32(power_dbm)[:, :, None] >= thr", "reach = floor_f32(power_dbm)[:, :, None] > thr",
             CHANNEL, "a node at exactly its threshold keeps its link", backend=NP),
    Mutation("M02n", _KNB, "there = fi >= t", "there = fi > t", CHANNEL, "(compiled) a node at its threshold keeps its link",
             backend=NB),
    Mutation("M02s", _SIM, "return kernels.floor_f32(power_to_dbm(self.tx_power))[:, :, None] >= thr",
             "return kernels.floor_f32(power_to_dbm(self.tx_power))[:, :, None] > thr", CHANNEL,
             "(on-demand link matrix) a node at its threshold keeps its link"),
    Mutation("M03", _KNP, "two_way = reach & reach.transpose(0, 2, 1)", "two_way = reach | reach.transpose(0, 2, 1)", CHANNEL,
             "two-way links need both directions", backend=NP),
    Mutation("M03n", _KNB, "column[q] |= np.uint64(there & back) << bit_i", "column[q] |= np.uint64(there | back) << bit_i", CHANNEL,
             "(compiled) two-way links need both directions", backend=NB),
    Mutation("M03s", _SIM, "return reach & reach.transpose(0, 2, 1)", "return reach | reach.transpose(0, 2, 1)", CHANNEL,
             "(on-demand two-way matrix) both directions"),
    Mutation("M04", _KNP, "DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))", "DB_PER_NEPER = np.float32(-10.0)", CHANNEL,
             "fading in dB (its scale): ln taken for log10", backend=NP),
    Mutation("M04n", _KNB, "_DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))", "_DB_PER_NEPER = np.float32(-10.0)", CHANNEL,
             "(compiled) fading in dB: ln taken for log10", backend=NB),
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
    Mutation("M13", _BASE, "self.margin_m + self.margin_rate_mps * age_steps", "self.margin_m + self.margin_rate_mps * 0.99 * age_steps",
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
             CHANNEL, "aggregate received power sums the nodes (channel function)"),
    Mutation("F01k", _KNP, "received[...] = contribution.sum(axis=-1)", "received[...] = contribution.max(axis=-1)", CHANNEL,
             "aggregate received power sums the nodes", backend=NP),
    Mutation("F01n", _KNB, "r = 0.0 + _pairwise_sum(term, 0, N)", "r = strongest", CHANNEL,
             "(compiled) aggregate received power sums the nodes", backend=NB),
    Mutation("F02", _CH, "for k in range(3):  # per coordinate", "for k in range(2):  # per coordinate", CHANNEL,
             "air distance is 3-D (channel function, the observation's gains)"),
    Mutation("F02k", _KNP, "    for k in range(3):\n", "    for k in range(2):\n", CHANNEL, "air distance is 3-D", backend=NP),
    Mutation("F02n", _KNB, "out[b, s, l, i] = d2 + dz * dz", "out[b, s, l, i] = d2", CHANNEL, "(compiled) air distance is 3-D",
             backend=NB),
    Mutation("F03", _CH, "return (received > det.detection_threshold_w).astype(float)",
             "return (received >= det.detection_threshold_w).astype(float)", CHANNEL, "detected only above P_det (channel function)"),
    Mutation("F03k", _KNP, "uav_probability[...] = level > threshold_w", "uav_probability[...] = level >= threshold_w", CHANNEL,
             "detected only above P_det", backend=NP),
    Mutation("F03n", _KNB, "hit = 1.0 if level > threshold_w else 0.0", "hit = 1.0 if level >= threshold_w else 0.0", CHANNEL,
             "(compiled) detected only above P_det", backend=NB),
    Mutation("F04", _CH, "return 1.0 - np.multiply.reduce(1.0 - uav_probability, axis=-1)", "return uav_probability.max(axis=-1)",
             RADIOMETER, "network probability compounds the wardens"),
    Mutation("F05", _CH, "pairs = (sizes - 1).sum(axis=1) / (n * (n - 1))", "pairs = (sizes - 1).sum(axis=1) / (n * n)", CHANNEL,
             "connected pairs share", backend=NP),
    Mutation("F05n", _KNB, "connected_pairs[b] = joined / (N * (N - 1))", "connected_pairs[b] = joined / (N * N)", CHANNEL,
             "(compiled) connected pairs share", backend=NB),
    Mutation("F06", _CH, "((gain * power[..., None, :]).max(axis=-1) > det", "((gain * power[..., None, :]).sum(axis=-1) > det",
             CHANNEL, "per_node detector: the strongest node (channel function)"),
    Mutation("F06k", _KNP, "level = received if detector == 0 else contribution.max(axis=-1)",
             "level = received if detector == 0 else received", CHANNEL, "per_node detector: the strongest node", backend=NP),
    Mutation("F06n", _KNB, "level = r if detector == 0 else strongest", "level = r if detector == 0 else r", CHANNEL,
             "(compiled) per_node detector: the strongest node", backend=NB),
    Mutation("F53", _CH, "return reach & reach.T", "return reach | reach.T", CHANNEL, "two_way_links function"),
    # --- simulator -------------------------------------------------------------------------------
    Mutation("F07", _SIM, "* distance**g.ground_path_loss_exponent", "* distance**(g.ground_path_loss_exponent + 0.01)", CHANNEL,
             "ground path-loss exponent"),
    Mutation("F08", _KNP, "np.partition(dense, links_needed - 1, axis=-1)[..., links_needed - 1]",
             "np.partition(dense, links_needed, axis=-1)[..., links_needed]", CHANNEL, "tau_i(C) is the C-th smallest threshold",
             backend=NP),
    Mutation("F08n", _KNB, "required[s, i] = best[C, s]", "required[s, i] = best[C - 1, s]", CHANNEL,
             "(compiled) tau_i(C) is the C-th smallest threshold", backend=NB),
    Mutation("F09", _KNP, "satisfied[...] = (out_links >= links_needed).sum(axis=1)", "satisfied[...] = (out_links > links_needed).sum(axis=1)",
             CHANNEL, "a node with exactly C links is satisfied", backend=NP),
    Mutation("F09n", _KNB, "count += counts[i] >= links_needed", "count += counts[i] > links_needed", CHANNEL,
             "(compiled) a node with exactly C links is satisfied", backend=NB),
    Mutation("F10", _KNP, "- detection * probability -", "+ detection * probability -", CHANNEL,
             "reward: detection penalised", backend=NP),
    Mutation("F10n", _KNB, "- detection * probability[b]", "+ detection * probability[b]", CHANNEL,
             "(compiled) reward: detection penalised", backend=NB),
    Mutation("F11", _SIM, "            g.num_nodes * g.max_power_w)", "            g.max_power_w)", CHANNEL,
             "reward: mean power over Pmax"),
    Mutation("F12", _KNP, "rx_ratio[...] = received.max(axis=1) / threshold_w", "rx_ratio[...] = received.mean(axis=1) / threshold_w",
             CHANNEL, "rx_ratio is the largest UAV's", backend=NP),
    Mutation("F12n", _KNB, "top = max(top, r)", "top = r", CHANNEL, "(compiled) rx_ratio is the largest UAV's", backend=NB),
    Mutation("F13", _KNP, "detected[...] = probability > 0.5", "detected[...] = probability >= 0.5", CHANNEL,
             "threshold detectors' flag", backend=NP,
             equivalent="under the threshold detectors every UAV's probability is exactly 0.0 or 1.0 (a bool "
                        "written into a float array), so > 0.5 and >= 0.5 agree on every input"),
    Mutation("F13n", _KNB, "detected[b] = network > 0.5", "detected[b] = network >= 0.5", CHANNEL,
             "(compiled) threshold detectors' flag", backend=NB,
             equivalent="network is the largest of the UAVs' hits, each exactly 0.0 or 1.0, so > 0.5 and >= 0.5 agree"),
    Mutation("F14", _KNP, "y[above] = np.nextafter(y[above], np.float32(-np.inf))",
             "y[above] = np.nextafter(y[above], np.float32(np.inf))", CHANNEL, "a power just below a threshold makes no link",
             backend=NP),
    Mutation("F14n", _KNB, "return np.nextafter(y, -_INF32) if y > x else y", "return y", CHANNEL,
             "(compiled) a power just below a threshold makes no link (no rounding of the power)", backend=NB),
    Mutation("F15", _KNP, "DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))", "DB_PER_NEPER = np.float32(-11.0 / np.log(10.0))",
             CHANNEL, "fading applied in dB with factor 10", backend=NP),
    Mutation("F15n", _KNB, "_DB_PER_NEPER = np.float32(-10.0 / np.log(10.0))", "_DB_PER_NEPER = np.float32(-11.0 / np.log(10.0))",
             CHANNEL, "(compiled) fading applied in dB with factor 10", backend=NB),
    Mutation("F55", _KNP, "out[...] = dense / np.float32(divisor)", "out[...] = dense / np.float32(divisor * 1.001)", CHANNEL,
             "the observation's link thresholds", backend=NP),
    Mutation("F55n", _DNB, "y = _clip_pair(src[q], low, high)\n", "y = _clip_pair(src[q], low, high) * np.float32(1.001)\n",
             CHANNEL, "(compiled) the observation's link thresholds", backend=NB),
    Mutation("F16", _SIM, "tracks += s.sensing_noise_m * noise", "tracks += 0.9 * s.sensing_noise_m * noise", SENSING,
             "sensing noise standard deviation"),
    Mutation("F17", _SIM, "visible = draws >= s.sensing_dropout", "visible = draws >= 2.0 * s.sensing_dropout", SENSING,
             "dropout probability"),
    Mutation("F18", _SIM, "true_tracks = self._traj[:, k - d - H + 1 : k - d + 1]", "true_tracks = self._traj[:, k - H + 1 : k + 1]",
             SENSING, "sensing delay"),
    Mutation("F19", _SIM, "forecast = out[:, d : d + S]", "forecast = out[:, :S]", SENSING,
             "a delayed forecast starts at the next step"),
    Mutation("F20", _KNP, "connected[...] = largest_component == 1.0", "connected[...] = largest_component >= 0.5",
             CHANNEL, "connected means one component", backend=NP),
    Mutation("F20c", _KNB, "connected[b] = largest_component[b] == 1.0", "connected[b] = largest_component[b] >= 0.5",
             CHANNEL, "(compiled) connected means one component", backend=NB),
    Mutation("F20n", _KNB, "largest_component[b] = largest / N", "largest_component[b] = largest / (N + 1)", CHANNEL,
             "(compiled) the largest component's share", backend=NB),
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
    Mutation("F34", _TRK, "is not None or (m := z.shape[1]) < 5:", "is not None or (m := z.shape[1]) < 6:", TRACKER, "noise estimated from 5 positions on"),
    Mutation("F35", _TRK, "self._qv = (self.config.accel_std_mps2 * dt * dt) ** 2", "self._qv = (self.config.accel_std_mps2 * dt) ** 2",
             TRACKER, "process noise per step"),
    Mutation("F36", _KAL, "C, R = C_all[:, n], np.exp(1j * turn * n)", "C, R = C_all[:, n], np.exp(1j * turn * (n - 1))", TRACKER,
             "n-step turn of the velocity"),
    Mutation("F37", _KAL, "    b2 = b + Qvv\n", "    b2 = b\n", TRACKER, "velocity variance grows"),
    Mutation("F38", _KAL, "loglik = -m * np.log(np.pi * s2)", "loglik = -m * np.log(s2)", TRACKER,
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
    Mutation("F45", _BASE, "age_steps = float(obs[\"forecast_age\"][0]) * self.config.sensing.sensing_interval",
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
