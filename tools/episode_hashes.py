"""SHA-256 of whole episodes of the single Gymnasium env and the PettingZoo parallel env, one
line per (env, case, backend): every observation, reward and info value of every step, in
order, as raw bytes. Two checkouts that print the same lines give the same episodes bit for bit.

    PYTHONPATH=$PWD python -m tools.episode_hashes                  # every case, both backends, 3 env kinds
    PYTHONPATH=$PWD python -m tools.episode_hashes --steps 200 --cases paper,noisy_dropout

Run it in two checkouts (e.g. a detached worktree of main) and ``diff`` the outputs. The
kernel backend is set for the whole process (``covert_env.kernels.BACKEND``, which the
tracker follows too) as well as passed to each env, so ``numpy`` is the reference path
throughout. Actions come from their own generator (seed 12345), the same in every checkout."""

from __future__ import annotations

import argparse
import hashlib
import warnings
from typing import Any

import numpy as np

#: case -> (preset, predictor, configuration overrides)
CASES: dict[str, tuple[str, str, dict[str, Any]]] = {
    "paper": ("paper", "constant_velocity", {}),
    "hard": ("hard", "constant_velocity", {}),
    "flocking": ("flocking", "constant_velocity", {}),
    "patrol": ("patrol", "constant_velocity", {}),
    "hard_flocking": ("hard_flocking", "constant_velocity", {}),
    "hard_flocking_noisy": ("hard_flocking_noisy", "constant_velocity", {}),
    "noisy_turn": ("hard_flocking_noisy", "constant_turn", {}),
    "noisy_dropout": ("hard_flocking_noisy", "constant_turn", {"sensing_dropout": 0.3, "sensing_delay_steps": 3}),
    "noisy_dmd": ("flocking", "dmd", {"sensing_noise_m": 5.0, "sensing_dropout": 0.2}),
    "oracle_radiometer": ("paper", "oracle", {"detector": "radiometer", "fading_known": False}),
    "last_seen_short": ("patrol", "last_seen", {"sensing_interval": 20, "sensing_noise_m": 2.0}),
}


def _feed(h: "hashlib._Hash", value: Any) -> None:
    if isinstance(value, dict):
        for key in value:
            h.update(str(key).encode())
            _feed(h, value[key])
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode() + str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, (bool, int, float, np.generic)):
        h.update(repr(type(value).__name__).encode() + np.array(value).tobytes())
    else:
        h.update(repr(value).encode())


def gym_hash(case: str, backend: str, steps: int, seed: int = 3, flat: bool = False) -> str:
    """The single env's episodes: Dict observations with the warden-feedback key, or (``flat``)
    the default keys flattened."""
    from covert_env import CovertCommEnv

    preset, predictor, overrides = CASES[case]
    env = CovertCommEnv(preset=preset, predictor=predictor, backend=backend, warden_feedback=not flat,
                        flatten_observation=flat, **overrides)
    h = hashlib.sha256()
    obs, info = env.reset(seed=seed)
    _feed(h, obs)
    _feed(h, info)
    actions = np.random.default_rng(12345).uniform(-1.2, 1, (steps, env.config.ground.num_nodes)).astype(np.float32)
    for k in range(steps):
        if k == steps // 2:  # a second episode from a continued generator
            obs, info = env.reset()
            _feed(h, obs)
            _feed(h, info)
        out = env.step(actions[k])
        for part in out:
            _feed(h, part)
    return h.hexdigest()[:16]


def parallel_hash(case: str, backend: str, steps: int, seed: int = 3) -> str:
    from covert_env import parallel_env

    preset, predictor, overrides = CASES[case]
    env = parallel_env(preset=preset, predictor=predictor, backend=backend, warden_feedback=True,
                       max_cycles=steps // 2 + 3, **overrides)
    h = hashlib.sha256()
    for part in env.reset(seed=seed):
        _feed(h, part)
    _feed(h, env.state())
    rng = np.random.default_rng(12345)
    for _ in range(steps):
        if not env.agents:
            for part in env.reset():
                _feed(h, part)
        actions = {a: rng.uniform(-1.2, 1, 1).astype(np.float32) for a in env.agents}
        for part in env.step(actions):
            _feed(h, part)
        _feed(h, env.state())
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--backends", default="numpy,numba")
    parser.add_argument("--envs", default="gym,flat,parallel")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    from covert_env import kernels

    for backend in args.backends.split(","):
        kernels.BACKEND = backend  # the default of everything that follows a backend (the tracker too)
        for case in args.cases.split(","):
            for kind in args.envs.split(","):
                if kind == "parallel":
                    digest = parallel_hash(case, backend, args.steps)
                else:
                    digest = gym_hash(case, backend, args.steps, flat=kind == "flat")
                print(f"{kind:8s} {case:20s} {backend:6s} {digest}", flush=True)


if __name__ == "__main__":
    main()
