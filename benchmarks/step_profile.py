"""Where the time of the batched core goes: a reset and two sensing windows of steps of
``make_vec``, split by part with cProfile on CPU time (one thread).

    python benchmarks/step_profile.py                    # B = 1024, N = 25, L = 4
    python benchmarks/step_profile.py --num-envs 256 --num-nodes 100 --num-uavs 8
    python benchmarks/step_profile.py --num-envs 1       # the single env's core (a batch of one)

Each part is the cumulative time of the functions that do it (a profiler adds some
overhead to Python-level calls, little to the numpy and compiled calls that dominate);
``other`` is the rest (the environment layers, bookkeeping). A whole window of steps runs
before the profile: the first window after construction writes its threshold buffer for
the first time (about 400 MB at N = 100, B = 256), and the page faults of that first touch
are a one-off, not a per-step cost. ``benchmarks/step_phases.py`` times the parts directly. Per env-step numbers count
the reset's window as well as the steps' (the reset is the first window build)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

#: part -> (file suffix, function name) of the calls whose cumulative time it is
PARTS = {
    "fading draws (numpy Generator)": ("covert_env/channel.py", "draw_fading_pairs"),
    "ln of the draws, thresholds, tau_i(C) (kernel)": ("covert_env/_numba_kernels.py", "window_thresholds"),
    "fading draws + ln, thresholds, tau_i(C) (one kernel)": ("covert_env/_numba_kernels.py",
                                                             "window_thresholds_drawn"),
    "fading draws skipped at a reset (compiled)": ("covert_env/_numba_random.py", "skip"),
    "predictor / tracker": ("predictors/base.py", "sense"),
    "UAV flight (swarm roll-out)": ("covert_env/mobility.py", "rollout"),
    "window assembly (blocks, chunks; ln only without FUSED_LOG)": ("covert_env/window.py", "extend"),
    "sensing instant (tracks, window set-up)": ("covert_env/simulator.py", "_sense"),
    "observation window blocks": ("covert_env/observation.py", "_convert"),
    "per-sub-env loops at reset (rng.spawn, node layouts)": ("covert_env/simulator.py", "<listcomp>"),
    "step kernel (links, components, detection)": ("covert_env/_numba_kernels.py", "step"),
    "action check and power map": ("covert_env/actions.py", "checked_power"),
    "observation per step (dense thresholds, copies)": ("covert_env/observation.py", "observe"),
    "info (fresh arrays)": ("covert_env/simulator.py", "info"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024)
    parser.add_argument("--num-nodes", type=int, default=25)
    parser.add_argument("--num-uavs", type=int, default=4)
    args = parser.parse_args()
    import gymnasium as gym

    warnings.filterwarnings("ignore")
    B, N = args.num_envs, args.num_nodes
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, num_nodes=N, num_uavs=args.num_uavs,
                        max_episode_steps=None)
    venv.reset(seed=0)  # warm: compiled kernels loaded, buffers allocated and touched
    S = venv.unwrapped.config.sensing.sensing_interval
    actions = np.random.default_rng(0).uniform(-1, 1, (8, B, N)).astype(np.float32)
    for k in range(S):  # a whole window: the first build of rows 9-80 pays the page faults of their buffer
        venv.step(actions[k % 8])
    profiles = {"reset": cProfile.Profile(time.process_time), "steps": cProfile.Profile(time.process_time)}
    cpu = {}
    c0 = time.process_time()
    profiles["reset"].enable()
    venv.reset(seed=1)
    profiles["reset"].disable()
    cpu["reset"] = time.process_time() - c0
    c0 = time.process_time()
    profiles["steps"].enable()
    for k in range(2 * S):
        venv.step(actions[k % 8])
    profiles["steps"].disable()
    cpu["steps"] = time.process_time() - c0
    tables = {key: pstats.Stats(p).stats for key, p in profiles.items()}
    total, env_steps = cpu["reset"] + cpu["steps"], 2 * S * B
    print(f"B={B}, N={N}, L={args.num_uavs}: reset {cpu['reset']:.3f} CPU s, {2 * S} steps {cpu['steps']:.3f} CPU s "
          f"({env_steps / cpu['steps']:,.0f} env-steps/s under the profiler); load average {os.getloadavg()[0]:.1f}")
    print(f"{'part':52s} {'reset s':>8s} {'steps s':>8s} {'share':>6s} {'us/env-step':>12s}")

    def cumulative(table, suffix: str, name: str) -> float:
        column = 2 if name in ("_sense", "extend") else 3  # own time (their parts are listed apart)
        return sum(v[column] for (path, _, fn), v in table.items() if fn == name and path.endswith(suffix))

    known = 0.0
    for part, (suffix, name) in PARTS.items():
        times = [cumulative(tables[key], suffix, name) for key in ("reset", "steps")]
        if name == "observe":  # the window blocks are their own part
            times = [t - cumulative(tables[key], "covert_env/observation.py", "_convert")
                     for t, key in zip(times, ("reset", "steps"))]
        known += sum(times)
        print(f"{part:52s} {times[0]:8.3f} {times[1]:8.3f} {sum(times) / total:6.1%} "
              f"{sum(times) / env_steps * 1e6:12.2f}")
    other = max(total - known, 0.0)
    print(f"{'other (env layers, bookkeeping, numpy glue)':52s} {'':8s} {'':8s} {other / total:6.1%} "
          f"{other / env_steps * 1e6:12.2f}")

if __name__ == "__main__":
    main()
