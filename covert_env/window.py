"""The sensing window (:class:`Window`): what the simulator computes at a sensing instant
about the next ``sensing_interval`` steps, for every sub-env (:mod:`covert_env.simulator`).

The link thresholds and tau_i(C) are built lazily, in blocks of steps: a sensing instant
(and so a reset) builds the first block, a step that enters the next block builds it. A
sub-env's fading is one sequential stream of its generator, drawn step-major, so the
blocks hold exactly the numbers a build of the whole window at once would; reading a
whole-window field (:attr:`Window.threshold_dbm` and the others) completes the build first."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np


@dataclass(eq=False)
class Window:
    """Everything about steps ``start+1 .. start+S`` that does not depend on the powers,
    computed at the sensing instant ``start`` for every sub-env. Row j is step start + j + 1.
    Link thresholds (the power node i needs to reach j at the target SNR) are kept in dBm,
    float32, per node pair i < j (P = N(N-1)/2) plus a last column of +inf for the diagonal
    (see :func:`covert_env.channel.dense_pair_index`): the physics compares powers with
    exactly these values, and the CU observes exactly these values. They are stored
    step-major (:attr:`threshold_by_step`); the (B, S, P+1) fields are views.

    The ``*_buffer`` arrays are the storage as it is being built: rows ``0 .. built-1`` are
    valid (:meth:`ensure` builds more); the public fields complete the build when read. A
    window is valid until the next sensing instant or reset (the buffers are reused)."""

    start: int
    uav_positions: np.ndarray  # (B, S, L, 3) m, true
    forecast: np.ndarray  # (B, S, L, 3) m, the CU's forecast
    threshold_buffer: np.ndarray  # (S, B, P+1) float32, true link thresholds with that step's fading
    known_buffer: np.ndarray  # (S or 1, B, P+1) float32, what the CU can use (true, or an outage target)
    required_buffer: np.ndarray  # (B, S, N) float32, tau_i(C) from the known thresholds
    detection_draw: np.ndarray | None  # (B, S) uniforms for the radiometer's detection flag
    built: int = 0  # rows of the buffers built so far (the simulator advances it)
    extend: Callable[[int], None] | None = field(default=None, repr=False)  # builds rows up to a count

    @property
    def steps(self) -> int:
        """S, the window's length in steps."""
        return self.threshold_buffer.shape[0]

    def ensure(self, rows: int) -> None:
        """Build the window up to at least ``rows`` rows (whole blocks; no-op once built or abandoned)."""
        if rows > self.built and self.extend is not None:
            self.extend(min(rows, self.steps))

    def complete(self) -> Window:
        """Build every remaining row; the window itself, for chaining."""
        self.ensure(self.steps)
        return self

    @property
    def threshold_by_step(self) -> np.ndarray:
        """The true link thresholds as they are stored, step-major (S, B, P+1): a step reads one block."""
        return self.complete().threshold_buffer

    @property
    def known_by_step(self) -> np.ndarray:
        """The known thresholds as they are stored, step-major (S or 1, B, P+1)."""
        return self.complete().known_buffer

    @property
    def threshold_dbm(self) -> np.ndarray:
        """(B, S, P+1) float32, true link thresholds with that step's fading."""
        return self.threshold_by_step.transpose(1, 0, 2)

    @property
    def known_threshold_dbm(self) -> np.ndarray:
        """(B, S or 1, P+1) float32, what the CU can use (true, or an outage target)."""
        return self.known_by_step.transpose(1, 0, 2)

    @property
    def required_power_dbm(self) -> np.ndarray:
        """(B, S, N) float32, tau_i(C) from the known thresholds."""
        return self.complete().required_buffer

    @property
    def nbytes(self) -> int:
        """Bytes held (views of one buffer count once)."""
        arrays = [a for a in (self.uav_positions, self.forecast, self.threshold_buffer, self.known_buffer,
                              self.required_buffer, self.detection_draw) if a is not None]
        owners = {}
        for a in arrays:
            while a.base is not None and isinstance(a.base, np.ndarray):
                a = a.base
            owners[id(a)] = a.nbytes
        return sum(owners.values())
