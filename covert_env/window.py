"""The sensing window (:class:`Window`): what the simulator computes at a sensing instant
about the next ``sensing_interval`` steps, for every sub-env (:mod:`covert_env.simulator`).

The link thresholds and tau_i(C) are built lazily, in blocks of steps: a sensing instant
(and so a reset) builds the first block, a step that enters the next block builds it. A
sub-env's fading is one sequential stream of its generator, drawn step-major, so the
blocks hold exactly the numbers a build of the whole window at once would; reading a
whole-window field (:attr:`Window.threshold_dbm` and the others) completes the build first."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from . import channel
from .config import ScenarioConfig

#: once a window's thresholds take more than EAGER_BYTES, its sensing instant (a reset
#: too) builds only its first BLOCK_STEPS steps, and the step that enters the rest builds
#: the rest (one long build runs the kernels faster than many short ones); a smaller
#: window is built whole at its sensing instant
BLOCK_STEPS = 8
EAGER_BYTES = 2**22
#: a window's fading draws (and the numpy kernels' dense (N, N) thresholds) are made for this
#: many bytes of sub-envs at a time, so temporaries stay in cache (where the compiled kernel
#: draws them itself, a row at a time, a block is one call for every sub-env)
CHUNK_BYTES = 2**20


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
    uav_positions: np.ndarray  # (B, S, L, 3) m, true (a view of step-major storage, as the next)
    forecast: np.ndarray  # (B, S, L, 3) m, the CU's forecast
    threshold_buffer: np.ndarray  # (S, B, P+1) float32, true link thresholds with that step's fading
    known_buffer: np.ndarray  # (S or 1, B, P+1) float32, what the CU can use (true, or an outage target)
    required_buffer: np.ndarray  # (B, S, N) float32, tau_i(C) from the known thresholds
    detection_draw: np.ndarray | None  # (B, S) uniforms for the radiometer's detection flag
    built: int = 0  # rows of the buffers built so far (the builder advances it)
    builder: WindowBuilder | None = field(default=None, repr=False)  # None: complete, or abandoned

    @property
    def steps(self) -> int:
        """S, the window's length in steps."""
        return self.threshold_buffer.shape[0]

    def ensure(self, rows: int) -> None:
        """Build the window up to at least ``rows`` rows (whole blocks; no-op once built or abandoned)."""
        if rows > self.built and self.builder is not None:
            self.builder.extend(self, min(rows, self.steps))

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


class WindowBuilder:
    """The windows of one simulator: their buffers (allocated once, rewritten by every
    window: a fresh 100 MB array per window costs more in page faults than the work written
    into it), the block rule, and the build of a block from the sub-envs' own generators.

    ``block_steps``: a window is built in two blocks, its first ``block_steps`` steps and the
    rest (None: :data:`BLOCK_STEPS` when the thresholds take more than :data:`EAGER_BYTES`,
    else the whole window at once); every choice gives the same numbers."""

    def __init__(self, config: ScenarioConfig, num_envs: int, kernels: Any, block_steps: int | None = None):
        g = config.ground
        self.config, self.num_envs, self.kernels = config, num_envs, kernels
        self.num_nodes, S = g.num_nodes, config.sensing.sensing_interval
        self.num_pairs = P = g.num_nodes * (g.num_nodes - 1) // 2
        if block_steps is None:
            block_steps = S if num_envs * S * (P + 1) * 4 <= EAGER_BYTES else BLOCK_STEPS
        elif isinstance(block_steps, bool) or not isinstance(block_steps, (int, np.integer)) or block_steps < 1:
            raise ValueError(f"block_steps must be a positive int or None, got {block_steps!r}")
        self.block_steps = min(int(block_steps), S)
        self.fading_known = g.fading_known or g.fading == "none"
        self._threshold = np.empty((S, num_envs, P + 1), dtype=np.float32)  # step-major: a step reads one block
        self._required = np.empty((num_envs, S, g.num_nodes), dtype=np.float32)  # (untouched: no page faults yet)
        self._diagonal_rows = 0  # rows of the threshold buffer whose diagonal +inf is written
        self._nu = np.empty(0, dtype=np.float32)  # a chunk of sub-envs' fading draws, then their ln

    def start(self, rngs: Sequence[np.random.Generator], mean_threshold_dbm: np.ndarray) -> None:
        """A new episode's generators (one per sub-env) and mean link thresholds (B, P) dBm float32.
        On the compiled backend, where its draws are numpy's (``COMPILED_DRAWS``) and every
        generator is a ``PCG64`` one, the kernels draw the fading from the generators' states
        in place (the same numbers, the generators left where numpy's draws leave them)."""
        self._rngs, self._mean_dbm = list(rngs), mean_threshold_dbm

    def _state_addresses(self, rngs: Sequence[np.random.Generator]) -> np.ndarray | None:
        """Where the compiled kernels draw from ``rngs`` (None: numpy draws). Asked at every
        build (a few hundred ns a generator), never kept: an address belongs to one object."""
        k = self.kernels
        if not getattr(k, "COMPILED_DRAWS", False) or self.config.ground.fading == "none":
            return None
        return k.draw_addresses(rngs)

    def open(self, start: int, uav_positions: np.ndarray, forecast: np.ndarray, detection_draw: np.ndarray | None,
             outage: tuple[np.ndarray, np.ndarray] | None = None) -> Window:
        """A window at sensing instant ``start``, its first block built. ``outage``: what the CU
        uses when it does not know the fading, thresholds (1, B, P+1) and tau_i(C) (B, 1, N)."""
        B, S, N = self._required.shape
        known, required = (self._threshold, self._required) if outage is None else \
            (outage[0], np.broadcast_to(outage[1], (B, S, N)))
        w = Window(start=start, uav_positions=uav_positions, forecast=forecast, threshold_buffer=self._threshold,
                   known_buffer=known, required_buffer=required, detection_draw=detection_draw, builder=self)
        self.extend(w, 1)
        return w

    def extend(self, w: Window, rows: int) -> None:
        """Build ``w`` from ``w.built`` on, block by block, until at least ``rows`` rows are built:
        every sub-env's fading draws of the block (step-major, from its own generator,
        continuing its stream), their ln, the thresholds and, when the CU knows the fading,
        tau_i(C); in chunks of sub-envs so every temporary stays in cache."""
        cfg, k = self.config, self.kernels
        B, S, N, P = self.num_envs, w.steps, self.num_nodes, self.num_pairs
        C = cfg.ground.required_links if self.fading_known else 0
        fused = k.FUSED_LOG  # the kernel takes the draws' log itself
        addresses = self._state_addresses(self._rngs)
        while w.built < rows:
            lo = w.built
            m = self.block_steps if lo == 0 else S - lo  # the first block, then the rest
            if lo + m > self._diagonal_rows:  # the diagonal's +inf, once per row of the reused buffer
                self._threshold[self._diagonal_rows : lo + m, :, -1] = np.inf
                self._diagonal_rows = lo + m
            if addresses is not None and fused:  # drawn inside the kernel, a row at a time: no chunks
                k.window_thresholds_drawn(addresses, self._mean_dbm, C, self._threshold, 0, lo, m, self._required)
                w.built = lo + m
                continue
            chunk = min(B, max(1, CHUNK_BYTES // (m * N * N * 4)))  # sub-envs drawn at a time
            if self._nu.size < chunk * m * P:
                self._nu = np.empty(chunk * m * P, dtype=np.float32)
            for b0 in range(0, B, chunk):
                part = slice(b0, min(b0 + chunk, B))
                n = part.stop - b0
                out = self._nu[: n * m * P].reshape(n, m, P)
                if addresses is None:
                    draws = channel.draw_fading_pairs(cfg, N, m, self._rngs[part], out=out)
                else:  # numpy's draws, compiled; numpy's log below (the compiled one is not numpy's here)
                    draws = out
                    k.fill_draws(addresses[part], out.reshape(n, m * P))
                if not fused:  # numpy's log here (the compiled one is not numpy's on this machine)
                    np.maximum(draws, np.float32(1e-30), out=draws)  # a float32 draw can be exactly 0
                    np.log(draws, out=draws)
                # thr = mean / nu, in dBm: mean_dbm - 10 log10(nu); tau_i(C) when the CU knows the fading
                k.window_thresholds(draws, self._mean_dbm[part], C, self._threshold, b0, lo, fused,
                                    self._required[part])
            w.built = lo + m
        if w.built >= S:
            w.builder = None

    def abandon(self, w: Window | None, rngs: Sequence[np.random.Generator]) -> None:
        """Before a reset with ``rngs``: each of them that goes on from the last episode first
        draws the fading of the rows ``w`` had not built, so its stream is the one a build of
        the whole window would have left (new generators skip that work)."""
        if w is None or w.builder is None:
            return
        w.builder = None
        missing = w.steps - w.built
        if missing <= 0 or self.config.ground.fading == "none":
            return
        going_on = [old for new, old in zip(rngs, self._rngs) if new is old]
        addresses = self._state_addresses(going_on) if going_on else None
        if addresses is not None:  # the same draws, compiled
            self.kernels.skip_draws(addresses, missing * self.num_pairs)
            return
        scratch = np.empty((missing, self.num_pairs), dtype=np.float32)
        for old in going_on:
            old.standard_exponential(out=scratch, dtype=np.float32)
