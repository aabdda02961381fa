"""``train-rl --algo ppo --workers W``: the gradient exchange by hand (threads), a two-process run
through the command that resumes to the uninterrupted weights, a failing worker, Ctrl-C and a
killed parent leave no process behind."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.ppo_power import PowerSpec, checkpoint_dir, latest_checkpoint, train
from baselines.ppo_power_parallel import MISC_SIZE, SharedComm, rank_seed
from baselines.rl_power import load_power_policy
from covert_uav import cli

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(preset="hard_flocking", predictor="constant_velocity", num_envs=4, rollout_steps=8, episode_steps=16,
            minibatches=2, hidden=16, eval_envs=2, eval_steps=4, eval_every=1, checkpoint_every=1)
TINY_ARGS = ["--preset", "hard_flocking", "--predictor", "constant_velocity", "--n-envs", "4", "--n-steps", "8",
             "--episode-steps", "16", "--minibatches", "2", "--hidden", "16", "--eval-envs", "2", "--eval-steps", "4",
             "--eval-every", "1", "--checkpoint-every", "1", "--no-progress"]


def _comms(world: int, size: int) -> list[SharedComm]:
    barrier = threading.Barrier(world)
    grads = torch.zeros((2, world, size))
    misc = torch.zeros((2, world, MISC_SIZE), dtype=torch.float64)
    return [SharedComm(r, world, barrier, grads, misc, os.getppid()) for r in range(world)]


def _in_threads(comms: list[SharedComm], fn) -> list:
    out: list = [None] * len(comms)
    errors: list = []

    def run(r: int) -> None:
        try:
            out[r] = fn(comms[r])
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)
            comms[r]._barrier.abort()

    threads = [threading.Thread(target=run, args=(r,)) for r in range(len(comms))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    if errors:
        raise errors[0]
    return out


def test_gradient_exchange_gives_every_worker_the_mean_summed_in_rank_order():
    """Three workers, three exchanges in a row (both halves of the double buffer reused): each gets
    (g_0 + g_1 + g_2) / 3 added in rank order, bit-identical across workers; totals and bytes likewise."""
    world, shapes = 3, [(4, 5), (5,), ()]
    rng = np.random.default_rng(1)
    grads = [[[torch.tensor(rng.normal(size=s), dtype=torch.float32) for s in shapes] for _ in range(world)]
             for _ in range(3)]
    comms = _comms(world, sum(int(np.prod(s)) for s in shapes))

    def work(comm: SharedComm):
        seen = []
        for step in range(3):
            params = [torch.zeros(s, requires_grad=True) for s in shapes]
            for p, g in zip(params, grads[step][comm.rank]):
                p.grad = g.clone()
            comm.average_grads(params)
            seen.append([p.grad.clone() for p in params])
        total = comm.total(np.array([[1.0, comm.rank], [2.0, 0.5]]))
        raw = comm.gather_bytes(bytes([comm.rank, 7, 255]))
        return seen, total, raw

    results = _in_threads(comms, work)
    for step in range(3):
        for i in range(len(shapes)):
            g = grads[step]
            by_hand = ((g[0][i] + g[1][i]) + g[2][i]) / 3
            for seen, _, _ in results:
                assert torch.equal(seen[step][i], by_hand)
    for _, total, raw in results:
        np.testing.assert_array_equal(total, [[3.0, 3.0], [6.0, 1.5]])
        assert raw == [bytes([0, 7, 255]), bytes([1, 7, 255]), bytes([2, 7, 255])]


def test_copies_that_differ_are_caught_and_worker_seeds_differ():
    comms = _comms(2, 3)
    with pytest.raises(RuntimeError, match="copies differ"):
        _in_threads(comms, lambda c: c.check_same([torch.full((3,), float(c.rank))]))
    assert _in_threads(_comms(2, 3), lambda c: c.check_same([torch.ones(3)])) == [None, None]
    seeds = {rank_seed(s, w, r) for s in (0, 1) for w in (2, 3) for r in range(w)}
    assert len(seeds) == 10 and rank_seed(0, 2, 1) == rank_seed(0, 2, 1)


def test_spec_refuses_sub_envs_that_do_not_split_over_the_workers():
    with pytest.raises(ValueError, match="num_envs=5 must be a multiple of workers=2"):
        PowerSpec(**{**TINY, "num_envs": 5}, workers=2).validate()
    with pytest.raises(ValueError, match="eval_envs=3 must be a multiple of workers=2"):
        PowerSpec(**{**TINY, "eval_envs": 3}, workers=2).validate()
    with pytest.raises(ValueError, match="workers"):
        PowerSpec(**TINY, workers=0).validate()


def test_two_workers_through_the_command_resume_to_the_uninterrupted_weights(tmp_path):
    """`train-rl --workers 2` for one episode, resumed to two: the weights, the curve and both workers'
    generators of one uninterrupted two-worker run; they differ from the one-process run's."""
    part, whole = tmp_path / "part.pt", tmp_path / "whole.pt"
    assert cli.main(["train-rl", "--algo", "ppo", *TINY_ARGS, "--workers", "2", "--timesteps", "64",
                     "--out", str(part)]) == 0
    state = torch.load(latest_checkpoint(checkpoint_dir(part)), weights_only=False)
    assert len(state["torch_rngs"]) == 2 and not torch.equal(*state["torch_rngs"])
    notes: list[str] = []
    resumed = train(PowerSpec(**TINY, env_steps=128, workers=2), part, resume=True, note=notes.append)
    assert any("resuming from" in n and "at 64 env steps" in n for n in notes)
    run = train(PowerSpec(**TINY, env_steps=128, workers=2), whole, note=lambda m: None)
    assert run["env_steps"] == resumed["env_steps"] == 128 and run["cpu_s"] > 0
    a, b = load_power_policy(part, "central")[0].state_dict(), load_power_policy(whole, "central")[0].state_dict()
    for key in b:
        assert torch.equal(a[key], b[key]), key
    columns = ("train_reward", "eval_reward", "eval_link_satisfaction", "approx_kl")
    assert [[r[c] for c in columns] for r in resumed["log"]] == [[r[c] for c in columns] for r in run["log"]]
    meta = json.loads(whole.with_suffix(".json").read_text())
    assert meta["spec"]["workers"] == 2 and meta["env_steps"] == 128
    one = train(PowerSpec(**TINY, env_steps=128), tmp_path / "one.pt", note=lambda m: None)["net"].state_dict()
    assert not torch.equal(one["actor.out.weight"], b["actor.out.weight"])


def test_a_failing_worker_raises_its_error_and_leaves_no_process(tmp_path):
    out = tmp_path / "p.pt"
    train(PowerSpec(**TINY, env_steps=64), out, note=lambda m: None)  # a one-process checkpoint
    with pytest.raises(ValueError, match="written for another run"):  # raised in each worker, re-raised here
        train(PowerSpec(**TINY, env_steps=128, workers=2), out, resume=True, note=lambda m: None)
    assert _workers(os.getpid()) == []


def _workers(pid: int) -> list[int]:
    """The live worker processes (multiprocessing's spawn_main; not its resource tracker) whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            state, ppid = (entry / "stat").read_text().rsplit(")", 1)[1].split()[:2]
            if int(ppid) == pid and state != "Z" and b"spawn_main" in (entry / "cmdline").read_bytes():
                found.append(int(entry.name))
        except (OSError, IndexError, ValueError):
            continue
    return found


def _default_sigint() -> None:
    """Ctrl-C's default in the command even where this suite runs with SIGINT ignored (a background job)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    """A long two-worker run through the command, once it has finished its first episode; its workers."""
    tmp_path.mkdir()
    out = tmp_path / "long.pt"
    cmd = [sys.executable, "-m", "covert_uav.cli", "train-rl", "--algo", "ppo", *TINY_ARGS, "--workers", "2",
           "--timesteps", "100000000", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, start_new_session=True,
                            preexec_fn=_default_sigint)
    for line in proc.stderr:
        if "episode 1," in line:
            break
    workers = _workers(proc.pid)
    assert len(workers) == 2, workers
    threading.Thread(target=proc.stderr.read, daemon=True).start()  # keep the pipe from filling
    return proc, workers


def _gone(pids: list[int], within: float = 120.0) -> bool:
    deadline = time.time() + within
    while time.time() < deadline:
        if not any(Path(f"/proc/{p}").exists() and "Z" not in (Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1]
                                                                    .split()[0]) for p in pids):
            return True
        time.sleep(0.2)
    return False


def test_ctrl_c_or_a_killed_parent_leaves_no_worker(tmp_path):
    """Ctrl-C (SIGINT to the command's process group): the command ends both workers and exits with
    130, naming --resume; SIGKILL to the command: its workers end themselves (PR_SET_PDEATHSIG)."""
    for case in ("int", "kill"):
        proc, workers = _start(tmp_path / case)
        try:
            if case == "int":
                os.killpg(proc.pid, signal.SIGINT)
                assert proc.wait(180) == 130  # generous: on loaded cores at nice 10 each exit takes seconds
            else:
                proc.kill()
                proc.wait(180)
            assert _gone(workers)
        finally:  # a failed check leaves nothing running either
            for pid in (proc.pid, *workers):
                if Path(f"/proc/{pid}").exists():
                    os.kill(pid, signal.SIGKILL)
