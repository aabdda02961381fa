"""CPU microseconds per env-step of each phase of ``make_vec``'s step, timed directly (the
compiled kernels are opaque to cProfile), optionally beside another checkout.

    python benchmarks/step_phases.py                                  # N = 100, L = 8, B = 256
    python benchmarks/step_phases.py --num-envs 1024 --num-nodes 25 --num-uavs 4
    python benchmarks/step_phases.py --base /tmp/scale-base --label main  # both, interleaved

Every named function is wrapped by a timer of ``time.process_time`` that counts its own
time (its timed callees are their own rows), so the rows add up to the whole step. A
window's work (its sensing instant, the fading draws of both blocks, the observation's
window blocks) is counted over the env-steps of the window. Each repeat times two whole
windows of steps after a warm-up window; a row is the median over repeats (and over the
fresh interpreters of ``--rounds``). ``kernel:`` rows replay the step kernel's parts on the
last step's arrays (the kernel itself is one call). ``untimed`` is the rate without timers.
With ``--base`` each round runs one interpreter per checkout, alternating."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

#: row | the functions whose own time it is, as module:attribute ("kernels": the simulator's
#: kernel module, "predictor": its predictor); one a checkout lacks is skipped; [draws]: the
#: window's fading draws and thresholds
_PHASE_TABLE = """
action check and power map | covert_env.vector_env:checked_power
step kernel (links, components, detection) | kernels:step
simulator step (log10 of powers, glue) | covert_env.simulator:CovertSimulator.step
observation: dense thresholds (kernel) | kernels:dense_pairs
observation: per-step copies, glue | covert_env.observation:CentralObserver.observe
info (fresh arrays) | covert_env.simulator:CovertSimulator.info
fading draws (numpy Generator) [draws] | covert_env.channel:draw_fading_pairs
ln, thresholds, tau_i(C) (kernel) [draws] | kernels:window_thresholds
fading draws + ln, thresholds, tau_i(C) (one kernel) [draws] | kernels:window_thresholds_drawn
fading draws, compiled, and their state addresses [draws] | kernels:fill_draws kernels:skip_draws kernels:draw_addresses
window assembly (extend, chunks) | covert_env.window:WindowBuilder.extend covert_env.window:WindowBuilder.open
predictor / tracker | predictor:sense
UAV flight (swarm roll-out) | covert_env.mobility:SwarmBatch.rollout
sensing instant (tracks, set-up) | covert_env.simulator:CovertSimulator._sense
observation window: glue (numpy's log of gains) | covert_env.observation:CentralObserver._convert
observation window: tau, action, forecast | kernels:window_observation
observation window: squared distances | kernels:squared_distance
observation window: gain argument, scale | kernels:gain_db_argument kernels:scale_clip
observation window: gains in one pass | covert_env._numba_gain:gain_db_block
"""
PHASES = {label.strip(): [tuple(t.split(":")) for t in targets.split()]
          for label, targets in (line.split("|") for line in _PHASE_TABLE.strip().splitlines())}


class Timers:
    """Own-time accumulators around named callables (a stack subtracts timed callees)."""

    def __init__(self):
        self.own: dict[str, float] = {}
        self._child = [0.0]

    def wrap(self, label: str, fn):
        clock, child = time.process_time, self._child

        def timed(*args, **kwargs):
            child.append(0.0)
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                dt = clock() - t0
                inner = child.pop()
                self.own[label] = self.own.get(label, 0.0) + dt - inner
                child[-1] += dt

        return timed


def _install(timers: Timers, sim) -> None:
    import importlib

    for label, targets in PHASES.items():
        for module_name, attr in targets:
            if module_name == "kernels":
                owner = sim._kernels
            elif module_name == "predictor":
                if sim.predictor == "oracle":
                    continue
                owner = sim.predictor
            else:
                try:
                    owner = importlib.import_module(module_name)
                except ImportError:  # a checkout without this module
                    continue
            *path, name = attr.split(".")
            for part in path:
                owner = getattr(owner, part)
            fn = getattr(owner, name, None)
            if fn is not None:
                setattr(owner, name, timers.wrap(label, fn))


def _kernel_parts(sim, repeats: int) -> dict[str, float]:
    """Seconds per step call of the step kernel's parts, replayed on the simulator's last step."""
    k, cfg = sim._kernels, sim.config
    j = max(sim.t - 1 - sim.sensed_at, 0)  # a row of the current window (built)
    w = sim.window
    args = dict(links=lambda: k.links(w.threshold_buffer, j, sim._log10_power, cfg.ground.required_links, sim._sinks,
                                      sim.out_links, sim.num_satisfied, sim.connected_pairs, sim.largest_component,
                                      sim.sink_reach),
                gains=lambda: k.squared_distance(w.uav_positions[:, j: j + 1], sim.node_positions, sim._gain),
                detect=lambda: k.detect(sim._gain, 0, sim.tx_power, sim._detector_code,
                                        cfg.detection.detection_threshold_w, sim.received_power, sim.rx_ratio,
                                        sim._total_power, sim.uav_detection_probability, sim.detection_probability,
                                        sim.detected))
    out = {}
    for name, call in args.items():
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            call()
            times.append(time.process_time() - t0)
        out[name] = statistics.median(times)
    return out


def measure(B: int, N: int, L: int, repeats: int) -> dict:
    """One interpreter's rows: {row: [us per env-step per repeat]}."""
    import gymnasium as gym

    warnings.filterwarnings("ignore")
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=B, num_nodes=N, num_uavs=L, max_episode_steps=None)
    sim = venv.unwrapped.sim
    S = sim.config.sensing.sensing_interval
    actions = np.random.default_rng(0).uniform(-1, 1, (8, B, N)).astype(np.float32)
    venv.reset(seed=0)
    for k in range(S):  # warm: a whole window, every buffer touched
        venv.step(actions[k % 8])
    calls = 2 * S
    untimed = []
    for _ in range(repeats):
        t0 = time.process_time()
        for k in range(calls):
            venv.step(actions[k % 8])
        untimed.append((time.process_time() - t0) / (calls * B) * 1e6)
    timers = Timers()
    _install(timers, sim)
    rows: dict[str, list[float]] = {"untimed whole step": untimed}
    for _ in range(repeats):
        timers.own.clear()
        t0 = time.process_time()
        for k in range(calls):
            venv.step(actions[k % 8])
        total = time.process_time() - t0
        known = 0.0
        for label in PHASES:
            value = timers.own.get(label, 0.0)
            known += value
            rows.setdefault(label, []).append(value / (calls * B) * 1e6)
        rows.setdefault("vector env layer, other", []).append((total - known) / (calls * B) * 1e6)
        rows.setdefault("timed whole step", []).append(total / (calls * B) * 1e6)
    for name, seconds in _kernel_parts(sim, 5 * repeats).items():
        rows[f"kernel: {name} (replayed)"] = [seconds / B * 1e6]
    return {"rows": rows, "load": os.getloadavg()[0]}


def _fresh(root: str, ns) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)}
    cmd = [sys.executable, os.path.abspath(__file__), "--one", "--num-envs", str(ns.num_envs), "--num-nodes",
           str(ns.num_nodes), "--num-uavs", str(ns.num_uavs), "--repeats", str(ns.repeats)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=root).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--num-nodes", type=int, default=100)
    parser.add_argument("--num-uavs", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3, help="timed pairs of windows per interpreter")
    parser.add_argument("--rounds", type=int, default=2, help="fresh interpreters per checkout")
    parser.add_argument("--base", default="", help="another checkout's root, measured interleaved")
    parser.add_argument("--label", default="base", help="what --base is (e.g. a commit)")
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    ns = parser.parse_args()
    if ns.one:
        print(json.dumps(measure(ns.num_envs, ns.num_nodes, ns.num_uavs, ns.repeats)))
        return
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    roots = [(ns.label, os.path.abspath(ns.base))] if ns.base else []
    roots.append(("this", here))
    merged: dict[str, dict[str, list[float]]] = {label: {} for label, _ in roots}
    loads = []
    for _ in range(ns.rounds):
        for label, root in roots:
            result = _fresh(root, ns)
            loads.append(result["load"])
            for row, values in result["rows"].items():
                merged[label].setdefault(row, []).extend(values)
    labels = [label for label, _ in roots]
    print(f"B={ns.num_envs}, N={ns.num_nodes}, L={ns.num_uavs}: CPU us per env-step, medians of "
          f"{ns.rounds} x {ns.repeats} repeats; load average {min(loads):.1f}-{max(loads):.1f}")
    names = list(dict.fromkeys(row for label in labels for row in merged[label]))
    print(f"{'phase':46s}" + "".join(f"{label[:10]:>11s}" for label in labels))
    for row in names:
        cells = [statistics.median(merged[label][row]) if row in merged[label] else float("nan") for label in labels]
        print(f"{row:46s}" + "".join(f"{c:11.2f}" for c in cells))


if __name__ == "__main__":
    main()
