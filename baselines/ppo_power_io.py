"""The files of a :mod:`baselines.ppo_power` run: checkpoints (written atomically at episode
boundaries, the latest two kept) and the learning-curve CSV."""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path
from typing import Any

LOG_COLUMNS = ("env_steps", "wall_s", "cpu_s", "episode", "train_reward", "train_detection_rate",
               "train_link_satisfaction", "eval_reward", "eval_detection_rate", "eval_link_satisfaction",
               "eval_mean_power_mw", "action_std", "approx_kl", "env_s", "policy_s", "update_s")


def checkpoint_dir(out: Path) -> Path:
    return out.with_name(out.stem + "_checkpoints")


def latest_checkpoint(folder: Path) -> Path | None:
    if not folder.is_dir():
        return None
    found = sorted(folder.glob("episode_*.pt"))
    return found[-1] if found else None


def save_checkpoint(folder: Path, state: dict[str, Any], keep: int = 2) -> None:
    from predictors.learned.fileio import atomic_torch_save

    atomic_torch_save(state, folder / f"episode_{state['episode']:06d}.pt")
    for old in sorted(folder.glob("episode_*.pt"))[:-keep]:
        old.unlink(missing_ok=True)


def write_log(path: Path, rows: list[dict[str, float]]) -> None:
    from predictors.learned.fileio import atomic_write

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    data = buf.getvalue().encode()
    atomic_write(Path(path), lambda f: f.write(data))


def spec_dict(spec: Any) -> dict[str, Any]:
    return dataclasses.asdict(spec)


def saved_spec(state: dict[str, Any], spec_type: Any) -> dict[str, Any]:
    """A checkpoint's spec, fields added since it was written at their defaults (which keep the old behaviour)."""
    return {**{f.name: f.default for f in dataclasses.fields(spec_type)}, **state["spec"]}


def check_resumable(start: Path, state: dict[str, Any], spec: Any) -> None:
    """Refuse a checkpoint written for another run (any spec field but the budget differs)."""
    saved = {k: v for k, v in saved_spec(state, type(spec)).items() if k != "env_steps"}
    asked = {k: v for k, v in spec_dict(spec).items() if k != "env_steps"}
    if saved != asked:
        diff = {k: (saved.get(k), v) for k, v in asked.items() if saved.get(k) != v}
        raise ValueError(f"checkpoint {str(start)!r} was written for another run: (checkpoint, asked) {diff}")
