"""The sensing window (:class:`Window`): what the simulator computes at a sensing instant
about the next ``sensing_interval`` steps, for every sub-env (:mod:`covert_env.simulator`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Window:
    """Everything about steps ``start+1 .. start+S`` that does not depend on the powers,
    computed at the sensing instant ``start`` for every sub-env. Row j is step start + j + 1.
    Link thresholds (the power node i needs to reach j at the target SNR) are kept in dBm,
    float32, per node pair i < j (P = N(N-1)/2) plus a last column of +inf for the diagonal
    (see :func:`covert_env.channel.dense_pair_index`): the physics compares powers with
    exactly these values, and the CU observes exactly these values. They are stored
    step-major (:attr:`threshold_by_step`); the (B, S, P+1) fields are views."""

    start: int
    uav_positions: np.ndarray  # (B, S, L, 3) m, true
    forecast: np.ndarray  # (B, S, L, 3) m, the CU's forecast
    threshold_dbm: np.ndarray  # (B, S, P+1) float32, true link thresholds with that step's fading
    known_threshold_dbm: np.ndarray  # (B, S or 1, P+1) float32, what the CU can use (true, or an outage target)
    required_power_dbm: np.ndarray  # (B, S, N) float32, tau_i(C) from the known thresholds
    detection_draw: np.ndarray | None  # (B, S) uniforms for the radiometer's detection flag

    @property
    def threshold_by_step(self) -> np.ndarray:
        """``threshold_dbm`` as it is stored, step-major (S, B, P+1): a step reads one block."""
        return self.threshold_dbm.transpose(1, 0, 2)

    @property
    def known_by_step(self) -> np.ndarray:
        """``known_threshold_dbm`` as it is stored, step-major (S or 1, B, P+1)."""
        return self.known_threshold_dbm.transpose(1, 0, 2)

    @property
    def nbytes(self) -> int:
        """Bytes held (views of one buffer count once)."""
        arrays = [a for a in (self.uav_positions, self.forecast, self.threshold_dbm, self.known_threshold_dbm,
                              self.required_power_dbm, self.detection_draw) if a is not None]
        owners = {}
        for a in arrays:
            while a.base is not None and isinstance(a.base, np.ndarray):
                a = a.base
            owners[id(a)] = a.nbytes
        return sum(owners.values())
