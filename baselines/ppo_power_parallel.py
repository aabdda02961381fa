"""Data-parallel training of :mod:`baselines.ppo_power` in W worker processes (``--workers W``).

Each worker steps its share of the B sub-envs (sub-env i keeps the seed it
has with one process, whichever worker runs it) with its own copy of the
policy, computes its advantages, and takes the same minibatch steps: after
every backward pass the workers exchange their gradients through shared
memory and each sums them **in rank order** (then divides by W), so every
copy gets bit-identical gradients, clips them identically and takes the same
Adam step; the copies stay identical (checked at every checkpoint). The
held-out evaluation is split the same way. Worker 0 writes the log, the
checkpoints (which hold every worker's torch generator) and the policy.

Why shared memory and a barrier rather than ``torch.distributed``: the
exchange is several times cheaper than a gloo all-gather of the same floats
(measured in docs/rl.md), it needs no port or rendezvous file, and the
supervising process can break the barrier.

Same seed and W: the same weights (and a resumed run equals an uninterrupted
one). Another W gives other weights than one process: each worker draws its
exploration noise and minibatch order from its own generator (seeded from
(seed, W, rank)), a minibatch is each worker's own slice of its half (the
advantages normalised per slice), and the gradient mean adds in another
order.

The parent process only supervises: it relays worker 0's notes and
progress, and if a worker fails (an exception, a signal) or the parent is
interrupted (Ctrl-C), it breaks the barrier, ends every worker and re-raises
the worker's exception. A worker also ends when its parent dies (Linux
``PR_SET_PDEATHSIG``, and a parent-pid check every rollout), so none is left
orphaned.
"""

from __future__ import annotations

import os
import pickle
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np

#: float64 slots per worker for statistics and generator states (a CPU generator state is 5,056 bytes)
MISC_SIZE = 8192


class Solo:
    """One process: every exchange is the identity."""

    rank, world, wait_s = 0, 1, 0.0

    def average_grads(self, params: list[Any]) -> None:
        pass

    def total(self, values: np.ndarray) -> np.ndarray:
        return np.asarray(values, dtype=float)

    def gather_bytes(self, data: bytes) -> list[bytes]:
        return [data]

    def check_same(self, params: list[Any]) -> None:
        pass

    def heartbeat(self) -> None:
        pass


class SharedComm:
    """W workers exchanging through shared tensors ``grads`` (2, W, P) float32 and ``misc``
    (2, W, MISC_SIZE) float64 behind one barrier; each exchange uses the other half of a buffer
    than the last (double buffering: a slot is rewritten only after every worker passed the
    barrier that follows its reading)."""

    def __init__(self, rank: int, world: int, barrier: Any, grads: Any, misc: Any, parent_pid: int):
        self.rank, self.world = rank, world
        self._barrier, self._grads, self._misc, self._parent = barrier, grads, misc, parent_pid
        self._turn = {"grads": 0, "misc": 0}
        self.wait_s = 0.0  # wall seconds in the barrier: the others' lead, scheduling delays

    def _exchange(self, name: str, flat: Any) -> Any:
        buf = self._grads if name == "grads" else self._misc
        slot = self._turn[name]
        self._turn[name] ^= 1
        n = flat.numel()
        if n > buf.shape[-1]:
            raise ValueError(f"{n} values exceed the {name} buffer of {buf.shape[-1]}")
        buf[slot, self.rank, :n].copy_(flat)
        tic = time.perf_counter()
        self._barrier.wait()
        self.wait_s += time.perf_counter() - tic
        return buf[slot, :, :n]

    @staticmethod
    def _ordered_sum(rows: Any) -> Any:
        total = rows[0].clone()
        for r in range(1, rows.shape[0]):
            total += rows[r]
        return total

    def average_grads(self, params: list[Any]) -> None:
        import torch

        flat = torch.cat([p.grad.reshape(-1) for p in params])
        mean = self._ordered_sum(self._exchange("grads", flat)).div_(self.world)
        for p, part in zip(params, torch.split(mean, [p.numel() for p in params])):
            p.grad.copy_(part.view_as(p.grad))

    def total(self, values: np.ndarray) -> np.ndarray:
        import torch

        rows = self._exchange("misc", torch.as_tensor(np.asarray(values, dtype=float).ravel()))
        return self._ordered_sum(rows).numpy().reshape(np.shape(values))

    def gather_bytes(self, data: bytes) -> list[bytes]:
        import torch

        raw = np.frombuffer(data, dtype=np.uint8)
        rows = self._exchange("misc", torch.from_numpy(raw.astype(float)))
        return [rows[r].numpy().astype(np.uint8).tobytes() for r in range(self.world)]

    def check_same(self, params: list[Any]) -> None:
        import torch

        rows = self._exchange("grads", torch.cat([p.detach().reshape(-1) for p in params]))
        if not all(torch.equal(rows[0], rows[r]) for r in range(1, self.world)):
            raise RuntimeError("the workers' policy copies differ; the gradient exchange is broken")

    def heartbeat(self) -> None:
        if os.getppid() != self._parent:  # the supervising process is gone: do not run on as an orphan
            raise SystemExit(f"ppo_power worker {self.rank}: parent process {self._parent} is gone")


def rank_seed(seed: int, world: int, rank: int) -> int:
    """The torch seed of worker ``rank`` of ``world`` (its noise and minibatch order)."""
    return int(np.random.SeedSequence([seed, world, rank]).generate_state(1, np.uint64)[0] % (2**63 - 1))


def _die_with_parent() -> None:
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the parent-pid check each rollout remains
        pass


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _worker(rank: int, spec: Any, out: str, resume: bool, log_path: str | None, command: str, threads: int,
            barrier: Any, grads: Any, misc: Any, queue: Any, parent_pid: int) -> None:
    _die_with_parent()
    if os.getppid() != parent_pid:
        return
    import torch

    from .ppo_power import train_rank

    torch.set_num_threads(threads)
    comm = SharedComm(rank, spec.workers, barrier, grads, misc, parent_pid)
    try:
        result = train_rank(spec, out, comm, resume=resume, log_path=log_path, command=command,
                            progress=lambda steps: queue.put(("progress", steps)),
                            note=lambda msg: queue.put(("note", msg)))
        if rank == 0:
            queue.put(("result", {k: v for k, v in result.items() if k != "net"}))
        code = 0
    except KeyboardInterrupt:  # Ctrl-C reached the whole process group: the parent knows; leave at once
        barrier.abort()  # (the queue's lock may be held by the interrupted put: do not touch it)
        os._exit(1)
    except BaseException as exc:
        barrier.abort()  # the other workers leave their wait with BrokenBarrierError
        queue.put(("error", rank, _picklable(exc), traceback.format_exc()))
        code = 1
    queue.close()
    queue.join_thread()  # every message is in the pipe; every file was written atomically and closed
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # skip the interpreter's teardown of torch and numba (about 2 CPU-s)


def train_parallel(spec: Any, out: str | Path, *, resume: bool = False, log_path: str | Path | None = None,
                   command: str = "", threads: int = 1, progress: Callable[[int], None] | None = None,
                   note: Callable[[str], None] = print) -> dict[str, Any]:
    """Run ``spec`` in ``spec.workers`` processes; the same return value as :func:`baselines.ppo_power.train`."""
    import queue as queues

    import torch
    import torch.multiprocessing as mp
    from torch.multiprocessing.spawn import ProcessException

    from covert_env.config import make_config

    from .power_net import make_net, row_size
    from .rl_power import load_power_policy

    W = spec.workers
    with torch.random.fork_rng(devices=[]):  # the caller's generator stays as it was
        size = sum(p.numel() for p in make_net(row_size(make_config(spec.preset), spec.kind), spec.kind,
                                               spec.hidden).parameters())
    ctx = mp.get_context("spawn")
    barrier, messages = ctx.Barrier(W), ctx.Queue()
    grads = torch.zeros((2, W, size), dtype=torch.float32).share_memory_()
    misc = torch.zeros((2, W, MISC_SIZE), dtype=torch.float64).share_memory_()
    result: dict[str, Any] = {}
    errors: list[tuple[int, BaseException, str]] = []

    def drain() -> None:
        while True:
            try:
                msg = messages.get_nowait()
            except queues.Empty:
                return
            if msg[0] == "note":
                note(msg[1])
            elif msg[0] == "progress" and progress is not None:
                progress(msg[1])
            elif msg[0] == "result":
                result.update(msg[1])
            elif msg[0] == "error":
                errors.append(msg[1:])

    def first_error() -> BaseException | None:
        real = [e for e in errors if not isinstance(e[1], threading.BrokenBarrierError)] or errors
        return real[0][1] if real else None

    # daemonic: at this process's exit multiprocessing ends them instead of waiting for them
    context = mp.start_processes(_worker, args=(spec, str(out), resume, None if log_path is None else str(log_path),
                                                command, threads, barrier, grads, misc, messages, os.getpid()),
                                 nprocs=W, join=False, daemon=True, start_method="spawn")
    finished = False
    try:
        while not finished:
            drain()
            try:
                finished = context.join(timeout=0.1)
            except ProcessException as failed:  # join ended the other workers
                for _ in range(20):  # the failing worker's message may still be in the pipe
                    drain()
                    if errors:
                        break
                    threading.Event().wait(0.05)
                exc = first_error()
                if exc is None:
                    raise
                rank, _, trace = next(e for e in errors if e[1] is exc)
                note(f"train-rl: worker {rank} failed:\n{trace}")
                raise exc from failed
        drain()
    finally:
        if not finished:
            barrier.abort()
            for p in context.processes:
                if p.is_alive():
                    p.terminate()
            for p in context.processes:
                p.join(10)
                if p.is_alive():
                    p.kill()
                    p.join()
    result["net"] = load_power_policy(out, spec.kind)[0]
    return result
