"""UAV swarm dynamics (docs/model.md section 2), batch-first: B independent swarms of L UAVs.

Three models share one state per UAV: position (x, y) at altitude h,
heading phi and turn rate omega. Each step, positions advance with the
heading of the previous step plus wind (the paper's equations for u_x, u_y),
then headings and rates update:

``paper``
    turn-rate consensus. ``omega_l <- mean of omega_k over l and its
    neighbours``; ``phi_l <- phi_l + dt * omega_l``. With equal rates each UAV
    flies a circle of radius v / omega. This is docs/model.md's reading of the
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
UAV motion never depends on the ground network. Every array has the swarm
index b first; swarm b draws only from its own generator, and every
reduction is over a trailing axis, so swarm b's flight is bit-identical
whatever the batch it is stepped in.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .config import ScenarioConfig


class SwarmBatch:
    """State and update of B swarms of L fixed-wing UAVs, arrays (B, L). Plain numpy.

    Positions are in metres in the area frame (origin at a corner); each swarm
    starts uniformly within the surveillance zone centred on ``centre_xy`` with
    headings uniform in [0, 2 pi), drawn from its own generator in ``rngs``.
    """

    def __init__(self, config: ScenarioConfig, centre_xy: np.ndarray, rngs: Sequence[np.random.Generator]):
        cfg = config.uav
        self.config = config
        self._rngs = list(rngs)
        B, L = len(self._rngs), cfg.num_uavs
        half = cfg.surveillance_zone_m / 2.0
        self.centre_xy = np.asarray(centre_xy, dtype=float)
        self.x, self.y = np.empty((B, L)), np.empty((B, L))
        self.phi, self.omega = np.empty((B, L)), np.empty((B, L))
        for b, rng in enumerate(self._rngs):  # the draws of one swarm, in its own order
            self.x[b] = self.centre_xy[0] + rng.uniform(-half, half, size=L)
            self.y[b] = self.centre_xy[1] + rng.uniform(-half, half, size=L)
            self.phi[b] = rng.uniform(0.0, 2.0 * np.pi, size=L)
            self.omega[b] = cfg.initial_turn_rate_radps + rng.uniform(
                -cfg.turn_rate_spread_radps, cfg.turn_rate_spread_radps, size=L
            )
            if cfg.mobility == "patrol":
                self.omega[b] = np.clip(self.omega[b], -cfg.max_turn_rate_radps, cfg.max_turn_rate_radps)
        if cfg.mobility == "patrol":
            self.waypoints = np.stack([self._draw_waypoints(b, L) for b in range(B)])
        self._dt = config.dt_s
        self._wind = cfg.wind_speed_mps * np.array([np.cos(cfg.wind_direction_rad), np.sin(cfg.wind_direction_rad)])
        self._d2 = cfg.neighbour_distance_m**2
        self._not_self = ~np.eye(L, dtype=bool)
        self._closed_form = cfg.mobility == "paper" and cfg.turn_consensus == "turn_rate"

    @property
    def num_swarms(self) -> int:
        return self.x.shape[0]

    @property
    def positions(self) -> np.ndarray:
        """Current positions, (B, L, 3) m."""
        h = np.full_like(self.x, self.config.uav.uav_altitude_m)
        return np.stack([self.x, self.y, h], axis=-1)

    def _draw_waypoints(self, b: int, n: int) -> np.ndarray:
        half = self.config.uav.surveillance_zone_m / 2.0
        return self.centre_xy + self._rngs[b].uniform(-half, half, size=(n, 2))

    def _neighbours(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean (b, L, L) adjacency: j within D of i, i != j."""
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        return (dx * dx + dy * dy <= self._d2) & self._not_self

    # ------------------------------------------------------------------ one step
    def step(self, idx: np.ndarray | slice = slice(None)) -> None:
        """Advance the swarms ``idx`` (all by default) one time step dt; every update reads t-1."""
        cfg = self.config.uav
        dt = self._dt
        x, y, phi, omega = self.x[idx], self.y[idx], self.phi[idx], self.omega[idx]
        adj = self._neighbours(x, y)  # alpha_l(t-1)
        cos_phi, sin_phi = np.cos(phi), np.sin(phi)
        if cfg.turn_consensus == "heading":
            # The paper's equation read literally: 0.1 times the neighbours' mean heading.
            count = adj.sum(axis=2)
            mean_heading = np.where(count > 0, _row_sum(adj, phi) / np.maximum(count, 1), 0.0)
            new_phi = phi + 0.1 * mean_heading
        elif cfg.mobility == "patrol":
            new_phi, omega = self._patrol_update(idx, x, y, phi, adj, cos_phi, sin_phi)
        else:
            group = adj | ~self._not_self  # l and its neighbours
            omega = _row_sum(group, omega) / group.sum(axis=2)
            steer = self._flocking_steer(x, y, phi, adj, cos_phi, sin_phi) if cfg.mobility == "flocking" else 0.0
            new_phi = phi + dt * (omega + steer)
        v = cfg.uav_speed_mps
        self.x[idx] = x + dt * (v * cos_phi + self._wind[0])
        self.y[idx] = y + dt * (v * sin_phi + self._wind[1])
        self.phi[idx] = new_phi
        self.omega[idx] = omega

    def _flocking_steer(self, x, y, phi, adj, cos_phi, sin_phi) -> np.ndarray:
        cfg = self.config.uav
        count = adj.sum(axis=2)
        n = np.maximum(count, 1)
        # mean_k sin(phi_k - phi_l) = mean_k (sin phi_k cos phi_l - cos phi_k sin phi_l)
        align = (_row_sum(adj, sin_phi) * cos_phi - _row_sum(adj, cos_phi) * sin_phi) / n
        bearing = np.arctan2(_row_sum(adj, y) / n - y, _row_sum(adj, x) / n - x)
        cohesion = np.sin(bearing - phi)
        steer = cfg.alignment_gain_radps * align + cfg.cohesion_gain_radps * cohesion
        return np.where(count > 0, steer, 0.0)

    def _patrol_update(self, idx, x, y, phi, adj, cos_phi, sin_phi):
        cfg = self.config.uav
        swarms = np.arange(self.num_swarms)[idx]
        here = np.stack([x, y], axis=-1)
        waypoints = self.waypoints[idx]
        to_wp = waypoints - here
        arrived = np.hypot(to_wp[..., 0], to_wp[..., 1]) <= cfg.waypoint_radius_m
        if arrived.any():
            for row in np.flatnonzero(arrived.any(axis=1)):  # each swarm draws from its own generator
                hit = arrived[row]
                waypoints[row, hit] = self._draw_waypoints(int(swarms[row]), int(hit.sum()))
            self.waypoints[idx] = waypoints
            to_wp = waypoints - here
        bearing = np.arctan2(to_wp[..., 1], to_wp[..., 0])
        error = np.angle(np.exp(1j * (bearing - phi)))
        count = adj.sum(axis=2)
        align = (_row_sum(adj, sin_phi) * cos_phi - _row_sum(adj, cos_phi) * sin_phi) / np.maximum(count, 1)
        # Proportional heading control towards the waypoint (gain 1/s), bounded rate.
        omega = np.clip(error + cfg.alignment_gain_radps * align, -cfg.max_turn_rate_radps, cfg.max_turn_rate_radps)
        return phi + self._dt * omega, omega

    # ------------------------------------------------------------------ roll-out
    def rollout(self, num_steps: int) -> np.ndarray:
        """Advance every swarm ``num_steps`` steps; the positions after each, (B, num_steps, L, 3) m."""
        B, L = self.x.shape
        out = np.empty((B, num_steps, L, 3))
        out[..., 2] = self.config.uav.uav_altitude_m
        done = np.zeros(B, dtype=int)  # steps filled per swarm
        while True:
            active = done < num_steps
            if self._closed_form and active.any():
                ready = np.flatnonzero(active & self._in_consensus())
                for start in np.unique(done[ready]):  # swarms at the same step share one closed form
                    group = ready[done[ready] == start]
                    done[group] += self._consensus_block(group, out, start)
                active = done < num_steps
            if not active.any():
                return out
            idx = slice(None) if active.all() else np.flatnonzero(active)
            self.step(idx)
            rows = np.arange(B)[idx]
            out[rows, done[idx], :, 0] = self.x[idx]
            out[rows, done[idx], :, 1] = self.y[idx]
            done[idx] += 1

    def _in_consensus(self) -> np.ndarray:
        """(B,) every UAV has the same turn rate and all are neighbours of all."""
        equal = self.omega.max(axis=1) == self.omega.min(axis=1)
        complete = self._neighbours(self.x, self.y)[:, self._not_self].all(axis=1)
        return equal & complete

    def _consensus_block(self, group: np.ndarray, out: np.ndarray, start: int) -> np.ndarray:
        """Closed form of the paper model for the swarms ``group``, which reached consensus:
        each UAV flies the circle phi_k = phi + k dt omega, so a whole block of steps is one
        cumulative sum. Fills ``out[group, start:]`` for each swarm as far as it stays complete
        and returns the number of steps filled per swarm (0: take a step)."""
        cfg = self.config.uav
        g, m = len(group), out.shape[1] - start
        if m < 2:
            return np.zeros(g, dtype=int)
        dt = self._dt
        x0, y0, phi0, omega = self.x[group], self.y[group], self.phi[group], self.omega[group]
        phi = phi0[:, None, :] + (dt * np.arange(m))[None, :, None] * omega[:, None, :]  # heading at step k+1
        x = x0[:, None, :] + np.cumsum(dt * (cfg.uav_speed_mps * np.cos(phi) + self._wind[0]), axis=1)
        y = y0[:, None, :] + np.cumsum(dt * (cfg.uav_speed_mps * np.sin(phi) + self._wind[1]), axis=1)
        # step k+1 averages over the neighbours at the positions before it (k = 0 is the current one)
        before_x = np.ascontiguousarray(np.concatenate([x0[:, None], x[:, :-1]], axis=1).transpose(2, 0, 1))
        before_y = np.ascontiguousarray(np.concatenate([y0[:, None], y[:, :-1]], axis=1).transpose(2, 0, 1))
        complete = np.ones((g, m), dtype=bool)  # before_x, before_y: (L, g, m)
        for l in range(1, before_x.shape[0]):  # each pair once: its distance is the same both ways
            dx = before_x[l] - before_x[:l]
            dy = before_y[l] - before_y[:l]
            complete &= (dx * dx + dy * dy <= self._d2).all(axis=0)  # (g, m)
        filled = np.where(complete.all(axis=1), m, np.argmin(complete, axis=1))
        rows = group if len(group) < out.shape[0] else slice(None)  # group is sorted: all swarms, or some
        if (filled == m).all():  # every swarm stays complete: the whole block is the closed form
            out[rows, start:, :, 0] = x
            out[rows, start:, :, 1] = y
        else:
            keep = np.arange(m)[None, :] < filled[:, None]
            block = out[rows, start:]
            block[..., 0] = np.where(keep[..., None], x, block[..., 0])
            block[..., 1] = np.where(keep[..., None], y, block[..., 1])
            out[rows, start:] = block
        moved = filled > 0
        last = np.maximum(filled - 1, 0)
        rows = np.arange(g)
        self.x[group[moved]] = x[rows, last][moved]
        self.y[group[moved]] = y[rows, last][moved]
        self.phi[group[moved]] = (phi[rows, last] + dt * omega)[moved]
        return filled


def _row_sum(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum_k mask[b, l, k] * values[b, k], (b, L): an elementwise product and a trailing-axis
    sum (not a matmul), so a swarm's result does not depend on the batch around it."""
    return np.where(mask, values[:, None, :], 0.0).sum(axis=2)


class UAVSwarm:
    """One swarm (a :class:`SwarmBatch` of one) with (L,) state arrays, for scripts and tests."""

    def __init__(self, config: ScenarioConfig, centre_xy: np.ndarray, rng: np.random.Generator):
        self.config = config
        self._batch = SwarmBatch(config, centre_xy, [rng])

    def __getattr__(self, name: str):
        if name in ("x", "y", "phi", "omega", "waypoints"):
            return getattr(self._batch, name)[0]
        raise AttributeError(name)

    def __setattr__(self, name: str, value) -> None:
        if name in ("x", "y", "phi", "omega", "waypoints"):
            getattr(self._batch, name)[0] = value
        else:
            object.__setattr__(self, name, value)

    @property
    def positions(self) -> np.ndarray:
        """Current positions, (L, 3) m."""
        return self._batch.positions[0]

    def neighbours(self) -> np.ndarray:
        """Boolean (L, L) adjacency: j within D of i, i != j."""
        return self._batch._neighbours(self._batch.x, self._batch.y)[0]

    def step(self) -> None:
        self._batch.step()

    def rollout(self, num_steps: int) -> np.ndarray:
        """Advance ``num_steps`` steps; the positions after each, (num_steps, L, 3) m."""
        return self._batch.rollout(num_steps)[0]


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
