"""UAV swarm dynamics (DESIGN.md section 2).

Three models share one state per UAV: position (x, y) at altitude h,
heading phi and turn rate omega. Each step, positions advance with the
heading of the previous step plus wind (the paper's equations for u_x, u_y),
then headings and rates update:

``paper``
    turn-rate consensus. ``omega_l <- mean of omega_k over l and its
    neighbours``; ``phi_l <- phi_l + dt * omega_l``. With equal rates each UAV
    flies a circle of radius v / omega. This is DESIGN.md's reading of the
    paper's ``phi_l(t) = phi_l(t-1) + 0.1 phi_agg,l(t-1)``: read literally
    (``turn_consensus="heading"``: phi_agg averages neighbours' *headings*, and
    0.1 multiplies it) headings grow as 1.1^t and the flight becomes
    pseudo-random within a few seconds, which is not the flight the paper plots.
``flocking``
    the paper's consensus plus alignment and cohesion steering on the heading,
    ``u_l = k_a mean_k sin(phi_k - phi_l) + k_c sin(bearing_l - phi_l)``,
    ``u_l = 0`` without neighbours: motion a constant-turn model cannot extrapolate.
``patrol``
    each UAV steers towards a waypoint drawn uniformly in the surveillance
    zone, with its turn rate bounded by ``max_turn_rate_radps`` and an
    alignment coupling to neighbours within D; a new waypoint is drawn on arrival.

Neighbours of l are the other UAVs within ``neighbour_distance_m`` (paper eq. 7).
UAV motion never depends on the ground network.
"""

from __future__ import annotations

import numpy as np

from .config import ScenarioConfig


class UAVSwarm:
    """State and one-step update of L fixed-wing UAVs. Plain numpy.

    Positions are in metres in the area frame (origin at a corner); the
    swarm starts uniformly within the surveillance zone centred on
    ``centre_xy`` with headings uniform in [0, 2 pi).
    """

    def __init__(self, config: ScenarioConfig, centre_xy: np.ndarray, rng: np.random.Generator):
        cfg = config.uav
        self.config = config
        self._rng = rng
        L = cfg.num_uavs
        half = cfg.surveillance_zone_m / 2.0
        self.centre_xy = np.asarray(centre_xy, dtype=float)
        self.x = self.centre_xy[0] + rng.uniform(-half, half, size=L)
        self.y = self.centre_xy[1] + rng.uniform(-half, half, size=L)
        self.phi = rng.uniform(0.0, 2.0 * np.pi, size=L)
        self.omega = cfg.initial_turn_rate_radps + rng.uniform(
            -cfg.turn_rate_spread_radps, cfg.turn_rate_spread_radps, size=L
        )
        if cfg.mobility == "patrol":
            self.omega = np.clip(self.omega, -cfg.max_turn_rate_radps, cfg.max_turn_rate_radps)
            self.waypoints = self._draw_waypoints(L)
        self._dt = config.dt_s
        self._wind = cfg.wind_speed_mps * np.array([np.cos(cfg.wind_direction_rad), np.sin(cfg.wind_direction_rad)])
        self._d2 = cfg.neighbour_distance_m ** 2
        self._not_self = ~np.eye(L, dtype=bool)

    @property
    def positions(self) -> np.ndarray:
        """Current positions, shape (L, 3), metres."""
        h = np.full_like(self.x, self.config.uav.uav_altitude_m)
        return np.stack([self.x, self.y, h], axis=1)

    def _draw_waypoints(self, n: int) -> np.ndarray:
        half = self.config.uav.surveillance_zone_m / 2.0
        return self.centre_xy + self._rng.uniform(-half, half, size=(n, 2))

    def neighbours(self) -> np.ndarray:
        """Boolean (L, L) adjacency: j within D of i, i != j."""
        dx = self.x[:, None] - self.x[None, :]
        dy = self.y[:, None] - self.y[None, :]
        return (dx * dx + dy * dy <= self._d2) & self._not_self

    def step(self) -> None:
        """Advance one time step dt. Every update reads the state at t-1."""
        cfg = self.config.uav
        dt = self._dt
        adj = self.neighbours()  # alpha_l(t-1)
        cos_phi, sin_phi = np.cos(self.phi), np.sin(self.phi)

        if cfg.turn_consensus == "heading":
            # The paper's equation read literally: 0.1 times the neighbours' mean heading.
            count = adj.sum(axis=1)
            mean_heading = np.where(count > 0, (adj @ self.phi) / np.maximum(count, 1), 0.0)
            new_phi = self.phi + 0.1 * mean_heading
        elif cfg.mobility == "patrol":
            new_phi = self._patrol_update(adj, cos_phi, sin_phi)
        else:
            group = adj | ~self._not_self  # l and its neighbours
            omega_agg = (group @ self.omega) / group.sum(axis=1)
            steer = self._flocking_steer(adj, cos_phi, sin_phi) if cfg.mobility == "flocking" else 0.0
            new_phi = self.phi + dt * (omega_agg + steer)
            self.omega = omega_agg

        v = cfg.uav_speed_mps
        self.x = self.x + dt * (v * cos_phi + self._wind[0])
        self.y = self.y + dt * (v * sin_phi + self._wind[1])
        self.phi = new_phi

    def _flocking_steer(self, adj: np.ndarray, cos_phi: np.ndarray, sin_phi: np.ndarray) -> np.ndarray:
        cfg = self.config.uav
        count = adj.sum(axis=1)
        n = np.maximum(count, 1)
        # mean_k sin(phi_k - phi_l) = mean_k (sin phi_k cos phi_l - cos phi_k sin phi_l)
        align = ((adj @ sin_phi) * cos_phi - (adj @ cos_phi) * sin_phi) / n
        bearing = np.arctan2((adj @ self.y) / n - self.y, (adj @ self.x) / n - self.x)
        cohesion = np.sin(bearing - self.phi)
        steer = cfg.alignment_gain_radps * align + cfg.cohesion_gain_radps * cohesion
        return np.where(count > 0, steer, 0.0)

    def _patrol_update(self, adj: np.ndarray, cos_phi: np.ndarray, sin_phi: np.ndarray) -> np.ndarray:
        cfg = self.config.uav
        here = np.stack([self.x, self.y], axis=1)
        arrived = np.hypot(*(self.waypoints - here).T) <= cfg.waypoint_radius_m
        if arrived.any():
            self.waypoints[arrived] = self._draw_waypoints(int(arrived.sum()))
        to_wp = self.waypoints - here
        bearing = np.arctan2(to_wp[:, 1], to_wp[:, 0])
        error = np.angle(np.exp(1j * (bearing - self.phi)))
        count = adj.sum(axis=1)
        align = ((adj @ sin_phi) * cos_phi - (adj @ cos_phi) * sin_phi) / np.maximum(count, 1)
        # Proportional heading control towards the waypoint (gain 1/s), bounded rate.
        self.omega = np.clip(error + cfg.alignment_gain_radps * align, -cfg.max_turn_rate_radps, cfg.max_turn_rate_radps)
        return self.phi + self._dt * self.omega

    def rollout(self, num_steps: int) -> np.ndarray:
        """Advance ``num_steps`` steps; return the positions after each, shape (num_steps, L, 3)."""
        out = np.empty((num_steps, self.config.uav.num_uavs, 3))
        out[:, :, 2] = self.config.uav.uav_altitude_m
        k = 0
        while k < num_steps:
            done = self._consensus_block(out[k:])
            if done:
                k += done
                continue
            self.step()
            out[k, :, 0] = self.x
            out[k, :, 1] = self.y
            k += 1
        return out

    def _consensus_block(self, out: np.ndarray) -> int:
        """Closed form of the paper model once consensus is reached: when every
        UAV has the same turn rate and all are neighbours of all, each flies
        the circle phi_k = phi + k dt omega, so a whole block of steps is one
        cumulative sum. Fills ``out`` as far as the swarm stays complete and
        returns the number of steps filled (0: take an ordinary step)."""
        cfg = self.config.uav
        if cfg.mobility != "paper" or cfg.turn_consensus != "turn_rate" or len(out) < 2:
            return 0
        if self.omega.max() != self.omega.min() or not self.neighbours()[self._not_self].all():
            return 0
        m, dt = len(out), self._dt
        phi = self.phi[None, :] + (dt * np.arange(m))[:, None] * self.omega[None, :]  # heading used at step k+1
        x = self.x + np.cumsum(dt * (cfg.uav_speed_mps * np.cos(phi) + self._wind[0]), axis=0)
        y = self.y + np.cumsum(dt * (cfg.uav_speed_mps * np.sin(phi) + self._wind[1]), axis=0)
        # step k+1 averages over the neighbours at the positions before it (k = 0 is the current one)
        before_x = np.concatenate([self.x[None], x[:-1]])
        before_y = np.concatenate([self.y[None], y[:-1]])
        dx = before_x[:, :, None] - before_x[:, None, :]
        dy = before_y[:, :, None] - before_y[:, None, :]
        complete = (dx * dx + dy * dy <= self._d2).all(axis=(1, 2))
        n = m if complete.all() else int(np.argmin(complete))
        if n == 0:
            return 0
        out[:n, :, 0] = x[:n]
        out[:n, :, 1] = y[:n]
        self.x, self.y = x[n - 1].copy(), y[n - 1].copy()
        self.phi = phi[n - 1] + dt * self.omega
        return n


def simulate_trajectory(
    config: ScenarioConfig, num_steps: int, rng: np.random.Generator, centre_xy: np.ndarray | None = None
) -> np.ndarray:
    """Positions of a fresh swarm at steps 0..num_steps-1, shape (num_steps, L, 3), metres.

    Used to make predictor data sets; the swarm starts around the area's centre
    unless ``centre_xy`` is given.
    """
    if centre_xy is None:
        centre_xy = np.full(2, config.area_m / 2.0)
    swarm = UAVSwarm(config, centre_xy, rng)
    first = swarm.positions[None]
    if num_steps <= 1:
        return first[:num_steps]
    return np.concatenate([first, swarm.rollout(num_steps - 1)], axis=0)
