"""Evaluate any power controller on the covert-communication envs: the one episode loop.

:func:`run_episodes` runs a controller for one episode per seed and returns
the per-step :class:`StepRecords` and one :class:`Metrics` summary. Every
command (``benchmark``, ``simulate``, ``eval-rl``, ``reproduce``) and the
quickstart example call it, so each metric has one name and one definition::

    import baselines
    from covert_uav.evaluation import run_episodes

    result = run_episodes(baselines.get("per_node", "hard"), "hard", seeds=[0, 1, 2], steps=400,
                          predictor="constant_turn")
    result.metrics.detection_rate, result.records.rx_ratio

A *controller* is anything with Stable-Baselines3's
``predict(obs, deterministic=True) -> (action, state)``. By default it acts on
the central unit's Gymnasium env (:class:`covert_env.CovertCommEnv`: the Dict
observation in, all N powers out). A controller with the attribute
``acts_on = "parallel"`` acts on the PettingZoo parallel env instead: its
``predict`` gets the dict ``{agent: observation}`` and returns
``({agent: action}, state)``; :class:`SharedPolicy` turns a per-agent policy
(parameter sharing) into one. A controller that reports whether its problem
was feasible at the forecast leaves ``last_status`` (``"ok"`` or a reason)
after each ``predict``; others have no such attribute (or None).

The *env* is an env instance, a preset name or a :class:`ScenarioConfig`
(then ``predictor`` and configuration ``overrides`` build it, as the
Gymnasium or the parallel env, whichever the controller acts on). Episode k
starts with ``reset(seed=seeds[k])``; the same seeds give the same node
layouts, fading and flights to every controller.

Metrics, over all T recorded steps t of all episodes (P_t: the network's
detection probability ``info["detection_probability"]``, eps:
``config.detection.covertness_epsilon``, R_t: ``info["rx_ratio"]`` =
max_l received power at UAV l / P_det):

================================  ===============================================================
``detection_rate``                mean_t detected_t (some UAV detected the network)
``episode_detection_rate``        share of episodes with at least one detected step
``detection_probability_mean``    mean_t P_t (0 or 1 under the threshold detectors)
``covertness_violation_rate``     mean_t [P_t > eps]
``excess_detection_probability``  mean_t max(0, P_t - eps)
``rx_ratio_max``                  max_t R_t
``rx_ratio_median``               median_t R_t
``rx_ratio_p95``                  95th percentile of R_t (linear interpolation)
``link_satisfaction``             mean_t (nodes with >= C out-links) / N: the node-steps
``connected_fraction``            mean_t [the two-way link graph is connected]
``connected_pairs``               mean_t of the fraction of node pairs joined by a path of
                                  two-way links (``info["connected_pairs"]``)
``largest_component``             mean_t of the largest two-way component's share of the nodes
``sink_reach``                    mean_t of the share of nodes in a component with a sink
                                  (``info["sink_reach"]``; ``largest_component`` without sinks)
``mean_power_mw``                 mean_t mean_n P_n,t, in mW
``decision_ms_median``            median over steps of the wall time of one predict, ms
``feasible_fraction``             mean_t [last_status == "ok"]; None without a status
``detected_when_feasible``        mean of detected_t over the steps with status "ok" (None: none)
``mean_reward``                   mean_t of the env's shared reward
``steps``                         T
================================  ===============================================================

``run_episodes`` also summarises each episode on its own (``Evaluation.episodes``, one
:class:`Metrics` per seed; ``Evaluation.per_episode(name)`` as an array): episodes are
the independent units over which :mod:`covert_uav.stats` computes intervals, and
:data:`INTERVALS` says how for each metric. To add a metric that is the mean over steps
of an info key: a field of :class:`Metrics`, its key in :data:`STEP_MEANS` and its kind
in :data:`INTERVALS` (the benchmark's JSON, CSV and intervals follow).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from covert_env.validation import check_integer

#: the attribute value that makes a controller act on the PettingZoo parallel env
PARALLEL = "parallel"
CENTRAL = "central"
#: info keys recorded every step (the metrics' inputs)
RECORDED = ("detected", "detection_probability", "rx_ratio", "link_satisfaction", "connected", "connected_pairs",
            "largest_component", "sink_reach")
#: metric -> the recorded column it is the mean over steps of
STEP_MEANS = {"link_satisfaction": "link_satisfaction", "connected_fraction": "connected",
              "connected_pairs": "connected_pairs", "largest_component": "largest_component",
              "sink_reach": "sink_reach"}


@dataclass(frozen=True)
class StepRecords:
    """Per-step records, all episodes concatenated (T steps). Units: W, s."""

    episode: np.ndarray  # (T,) int, index into the seeds
    seed: np.ndarray  # (T,) int, the episode's env seed
    step: np.ndarray  # (T,) int, 0-based step within the episode
    detected: np.ndarray  # (T,) bool
    detection_probability: np.ndarray  # (T,) float, the network's
    rx_ratio: np.ndarray  # (T,) float, max_l R_l / P_det
    link_satisfaction: np.ndarray  # (T,) float, fraction of nodes with >= C out-links
    connected: np.ndarray  # (T,) bool
    connected_pairs: np.ndarray  # (T,) float, fraction of node pairs joined over two-way links
    largest_component: np.ndarray  # (T,) float, largest two-way component's share of the nodes
    sink_reach: np.ndarray  # (T,) float, share of nodes in a component with a sink
    mean_power_w: np.ndarray  # (T,) float, mean transmit power over nodes, W
    reward: np.ndarray  # (T,) float, the shared reward
    decision_s: np.ndarray  # (T,) float, wall time of predict, s
    status_ok: np.ndarray | None  # (T,) bool, last_status == "ok"; None: the controller reports none
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # info keys asked for with keep_info

    def __len__(self) -> int:
        return len(self.rx_ratio)

    def select(self, mask: np.ndarray) -> "StepRecords":
        """The steps where ``mask`` (T,) is True (e.g. ``records.episode == k``)."""
        mask = np.asarray(mask, dtype=bool)
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("status_ok", "extra")}
        return StepRecords(**{k: v[mask] for k, v in arrays.items()},
                           status_ok=None if self.status_ok is None else self.status_ok[mask],
                           extra={k: v[mask] for k, v in self.extra.items()})


@dataclass(frozen=True)
class Metrics:
    """The summary of :class:`StepRecords`; definitions in the module docstring."""

    detection_rate: float
    episode_detection_rate: float
    detection_probability_mean: float
    covertness_violation_rate: float
    excess_detection_probability: float
    rx_ratio_max: float
    rx_ratio_median: float
    rx_ratio_p95: float
    link_satisfaction: float
    connected_fraction: float
    connected_pairs: float
    largest_component: float
    sink_reach: float
    mean_power_mw: float
    decision_ms_median: float
    feasible_fraction: float | None
    detected_when_feasible: float | None
    mean_reward: float
    steps: int

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


#: metric names in a result row, in order
METRIC_NAMES = tuple(f.name for f in dataclasses.fields(Metrics))
#: how :mod:`covert_uav.stats` gives each metric its 95% interval over the episodes: "mean": a
#: step-weighted mean (cluster bootstrap of the pooled mean); "ratio": the same, weighted by the
#: feasible steps; "max", "median", "p95": the pooled statistic recomputed on resampled
#: episodes; "wilson": a rate of independent episodes (Wilson score interval); "exact": a count
INTERVALS = {
    "detection_rate": "mean", "episode_detection_rate": "wilson", "detection_probability_mean": "mean",
    "covertness_violation_rate": "mean", "excess_detection_probability": "mean", "rx_ratio_max": "max",
    "rx_ratio_median": "median", "rx_ratio_p95": "p95", "link_satisfaction": "mean", "connected_fraction": "mean",
    "connected_pairs": "mean", "largest_component": "mean", "sink_reach": "mean", "mean_power_mw": "mean", "decision_ms_median": "median",
    "feasible_fraction": "mean", "detected_when_feasible": "ratio", "mean_reward": "mean", "steps": "exact",
}
#: metrics that measure the machine, not the method (they differ between runs of the same seeds)
TIMING_METRICS = ("decision_ms_median",)


@dataclass(frozen=True)
class Evaluation:
    """What :func:`run_episodes` returns: the records, the pooled metrics and each episode's."""

    records: StepRecords
    metrics: Metrics
    covertness_epsilon: float
    episodes: tuple[Metrics, ...] = ()  # one per seed, in seed order

    def per_episode(self, name: str) -> np.ndarray:
        """Metric ``name`` of every episode, (E,) float (None becomes NaN)."""
        if name not in METRIC_NAMES:
            raise ValueError(f"unknown metric {name!r}; expected one of {list(METRIC_NAMES)}")
        return np.array([np.nan if getattr(m, name) is None else getattr(m, name) for m in self.episodes], dtype=float)

    @classmethod
    def from_records(cls, records: StepRecords, covertness_epsilon: float) -> "Evaluation":
        """Pooled and per-episode metrics of ``records`` (episodes numbered 0 .. E-1 in order)."""
        episodes = tuple(summarise(records.select(records.episode == k), covertness_epsilon)
                         for k in np.unique(records.episode))
        return cls(records, summarise(records, covertness_epsilon), covertness_epsilon, episodes)


def concatenate(parts: Sequence[Evaluation]) -> Evaluation:
    """One Evaluation of the episodes of ``parts`` in order (e.g. chunks of seeds run apart):
    equal to one :func:`run_episodes` over all their seeds, timings aside."""
    if not parts:
        raise ValueError("concatenate needs at least one Evaluation")
    offset, pieces = 0, []
    for part in parts:
        r = part.records
        pieces.append(dataclasses.replace(r, episode=r.episode + offset))
        offset += len(part.episodes) if part.episodes else len(np.unique(r.episode))
    first = pieces[0]
    arrays = {f.name: np.concatenate([getattr(p, f.name) for p in pieces]) for f in dataclasses.fields(first)
              if f.name not in ("status_ok", "extra")}
    has_status = all(p.status_ok is not None for p in pieces)
    records = StepRecords(**arrays, status_ok=np.concatenate([p.status_ok for p in pieces]) if has_status else None,
                          extra={k: np.concatenate([p.extra[k] for p in pieces]) for k in first.extra})
    return Evaluation.from_records(records, parts[0].covertness_epsilon)


def summarise(records: StepRecords, covertness_epsilon: float) -> Metrics:
    """The metrics of the module docstring from per-step records."""
    if len(records) == 0:
        raise ValueError("no steps were recorded; run at least one step")
    p = np.asarray(records.detection_probability, dtype=float)
    rx = np.asarray(records.rx_ratio, dtype=float)
    detected = np.asarray(records.detected, dtype=bool)
    feasible = detected_ok = None
    if records.status_ok is not None:
        ok = np.asarray(records.status_ok, dtype=bool)
        feasible = float(ok.mean())
        detected_ok = float(detected[ok].mean()) if ok.any() else None
    episode_hit = [detected[records.episode == k].any() for k in np.unique(records.episode)]
    means = {name: float(np.mean(getattr(records, column))) for name, column in STEP_MEANS.items()}
    return Metrics(
        detection_rate=float(detected.mean()),
        episode_detection_rate=float(np.mean(episode_hit)),
        detection_probability_mean=float(p.mean()),
        covertness_violation_rate=float(np.mean(p > covertness_epsilon)),
        excess_detection_probability=float(np.mean(np.maximum(0.0, p - covertness_epsilon))),
        rx_ratio_max=float(rx.max()),
        rx_ratio_median=float(np.median(rx)),
        rx_ratio_p95=float(np.percentile(rx, 95)),
        **means,
        mean_power_mw=1e3 * float(np.mean(records.mean_power_w)),
        decision_ms_median=1e3 * float(np.median(records.decision_s)),
        feasible_fraction=feasible,
        detected_when_feasible=detected_ok,
        mean_reward=float(np.mean(records.reward)),
        steps=len(records),
    )


def acts_on(controller: Any) -> str:
    """``"central"`` or ``"parallel"``: which env the controller's ``predict`` expects."""
    kind = getattr(controller, "acts_on", CENTRAL)
    if kind not in (CENTRAL, PARALLEL):
        raise ValueError(f"controller {controller!r} has acts_on={kind!r}; expected {CENTRAL!r} or {PARALLEL!r}")
    if not callable(getattr(controller, "predict", None)):
        raise ValueError(f"controller {controller!r} has no predict(obs, deterministic=True) method")
    return kind


def make_env(env: Any, kind: str, steps: int, predictor: Any = "constant_velocity", **overrides: Any) -> tuple[Any, bool]:
    """An env for a controller of ``kind``, and whether it was built here (and should be closed).

    ``env``: an env instance (returned as is), a preset name or a ScenarioConfig."""
    from covert_env.config import ScenarioConfig

    if not isinstance(env, (str, ScenarioConfig)):
        if overrides or predictor != "constant_velocity":
            raise ValueError("predictor and configuration overrides go with a preset or a config, not an env instance")
        is_parallel = hasattr(env, "possible_agents")
        if is_parallel != (kind == PARALLEL):
            raise ValueError(
                f"a controller with acts_on={kind!r} needs the {'PettingZoo parallel' if kind == PARALLEL else 'Gymnasium'} "
                f"env, got {type(env).__name__}"
            )
        return env, False
    config = env if isinstance(env, ScenarioConfig) else None
    preset = env if isinstance(env, str) else "paper"
    if kind == PARALLEL:
        from covert_env import parallel_env

        return parallel_env(preset=preset, config=config, predictor=predictor, max_cycles=steps, **overrides), True
    from covert_env import CovertCommEnv

    return CovertCommEnv(preset=preset, config=config, predictor=predictor, **overrides), True


def run_episodes(
    controller: Any,
    env: Any,
    seeds: Sequence[int],
    steps: int,
    *,
    predictor: Any = "constant_velocity",
    overrides: Mapping[str, Any] | None = None,
    keep_info: Sequence[str] = (),
    progress: Callable[[int], Any] | None = None,
) -> Evaluation:
    """Run ``controller`` for one episode of at most ``steps`` steps per seed.

    ``env``: an env instance, or a preset name / ScenarioConfig with ``predictor``
    and ``overrides`` to build one. ``keep_info``: further info keys to record
    per step (e.g. ``"received_power"``), in ``records.extra``. ``progress``:
    called with the number of steps just done (e.g. a tqdm bar's ``update``).
    An episode also ends when the env truncates or terminates it."""
    seeds = [check_integer("seeds[k]", s) for s in seeds]
    if not seeds:
        raise ValueError("seeds must hold at least one env seed")
    steps = check_integer("steps", steps, minimum=1)
    kind = acts_on(controller)
    env, owned = make_env(env, kind, steps, predictor, **dict(overrides or {}))
    config = env.unwrapped.config if kind == CENTRAL else env.config
    log = _Log(keep_info)
    try:
        for k, seed in enumerate(seeds):
            if kind == PARALLEL:
                _parallel_episode(controller, env, k, seed, steps, log, progress)
            else:
                _central_episode(controller, env, k, seed, steps, log, progress)
    finally:
        if owned:
            env.close()
    return Evaluation.from_records(log.records(), float(config.detection.covertness_epsilon))


class _Log:
    """Accumulates one row (a tuple, in :data:`_COLUMNS` order) per step."""

    def __init__(self, keep_info: Sequence[str]):
        self.keep = tuple(keep_info)
        self.rows: list[tuple] = []
        self.extra: dict[str, list] = {k: [] for k in self.keep}

    def add(self, k: int, seed: int, t: int, info: Mapping[str, Any], reward: float, seconds: float, status: Any) -> None:
        self.rows.append((k, seed, t, *(info[key] for key in RECORDED), float(np.asarray(info["tx_power"]).mean()),
                          float(reward), seconds, status))
        for key in self.keep:
            if key not in info:
                raise ValueError(f"keep_info: {key!r} is not an info key; the env's are {sorted(info)}")
            self.extra[key].append(np.array(info[key], copy=True))

    def records(self) -> StepRecords:
        columns = dict(zip(_COLUMNS, zip(*self.rows))) if self.rows else {c: () for c in _COLUMNS}
        statuses = columns.pop("status")
        has_status = bool(statuses) and all(s is not None for s in statuses)
        arrays = {c: np.asarray(columns[c], dtype=_DTYPES.get(c, float)) for c in columns}
        return StepRecords(
            **arrays,
            status_ok=np.asarray([s == "ok" for s in statuses], dtype=bool) if has_status else None,
            extra={k: np.asarray(v) for k, v in self.extra.items()},
        )


_COLUMNS = ("episode", "seed", "step", *RECORDED, "mean_power_w", "reward", "decision_s", "status")
_DTYPES = {"episode": int, "seed": int, "step": int, "detected": bool, "connected": bool}


def _decide(controller: Any, obs: Any) -> tuple[Any, float, Any]:
    start = time.perf_counter()
    action, _ = controller.predict(obs, deterministic=True)
    seconds = time.perf_counter() - start
    return action, seconds, getattr(controller, "last_status", None)


def _central_episode(controller, env, k, seed, steps, log, progress) -> None:
    obs, _ = env.reset(seed=seed)
    for t in range(steps):
        action, seconds, status = _decide(controller, obs)
        obs, reward, terminated, truncated, info = env.step(action)
        log.add(k, seed, t, info, reward, seconds, status)
        if progress is not None:
            progress(1)
        if terminated or truncated:
            break


def _parallel_episode(controller, env, k, seed, steps, log, progress) -> None:
    obs, _ = env.reset(seed=seed)
    first = env.possible_agents[0]
    for t in range(steps):
        actions, seconds, status = _decide(controller, obs)
        obs, rewards, terminations, truncations, infos = env.step(actions)
        log.add(k, seed, t, infos[first], rewards[first], seconds, status)
        if progress is not None:
            progress(1)
        if not env.agents:
            break


class SharedPolicy:
    """A per-agent policy (one set of parameters for every node) as a parallel controller.

    ``policy.predict(rows, deterministic=True)`` gets the (N, obs_dim) stack of
    the agents' observations, in ``possible_agents`` order (an SB3 model trained
    through SuperSuit does), and returns (N, 1) actions."""

    acts_on = PARALLEL

    def __init__(self, policy: Any):
        if not callable(getattr(policy, "predict", None)):
            raise ValueError(f"policy must have a predict(rows, deterministic=True) method, got {policy!r}")
        self.policy = policy

    def predict(self, observations: Mapping[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[dict[str, np.ndarray], None]:
        agents = list(observations)
        actions, _ = self.policy.predict(np.stack([observations[a] for a in agents]), deterministic=deterministic)
        actions = np.asarray(actions).reshape(len(agents), -1)
        return {a: actions[i] for i, a in enumerate(agents)}, None
