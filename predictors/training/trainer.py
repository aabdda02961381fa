"""Training of every learned forecaster (GKAE, KAE, GRU, Transformer) on one recipe.

Same data, same loss, same optimiser for every model, so comparisons are fair:

* **Target**: the constant-turn base's error in each UAV's heading frame, in
  units of ``residual_scale_m`` (:mod:`predictors.learned.base`).
* **Loss**: the squared correction error at each step k = 1..``pred_steps``,
  divided by constant turn's own mean squared error at that step *for that
  window's family member* (``normaliser="member_noise"``: its member and noise
  class on tracked data, :mod:`predictors.training.tracked_data`), floored at
  ``floor_fraction`` times its error pooled over all members (of that noise class;
  on exact members constant turn's error is 0). A
  model that outputs zeros scores 1 on every member and horizon above the
  floor; below 1 is better than constant turn. Without the division, members
  and horizons where constant turn errs by tens of metres would drown those
  where it errs by centimetres, and the model would trade the latter away;
  the floor keeps exact members from drowning the rest (a floor of 0 would
  make any correction on them infinitely costly). Koopman models add ``rec_weight`` times
  their reconstruction term.
* **Optimiser**: Adam, cosine-decayed learning rate, gradient clipping.
  Batches hold windows of one swarm size, about ``batch_uavs`` UAV tracks.

All randomness (initial weights, batch order) comes from one
``torch.Generator`` seeded with ``TrainConfig.seed``, whose state is
checkpointed atomically after every epoch (``OUT.ckpt``): an interrupted and
resumed run ends with the same weights as an uninterrupted one. The
best-validation model is written to ``OUT`` when all epochs are done.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covert_env.validation import check_choice, check_integer, check_nonnegative, check_positive

from predictors.training.datasets import Split
from predictors.training.tracked_data import load_training_data
from predictors.learned.features import constant_turn_base, to_heading_frame
from predictors.learned.fileio import atomic_torch_save, atomic_write
from predictors.learned.base import LearnedPredictor, tensors

CHECKPOINT_FORMAT = "covert-uav-training-checkpoint"
CHECKPOINT_VERSION = 2
#: trainable model kinds -> predictor class ("module:Class")
TRAINABLE = {
    "gkae": "predictors.learned.gkae:GKAEPredictor",
    "kae": "predictors.learned.gkae:KAEPredictor",
    "gru": "predictors.learned.seq_gru:GRUPredictor",
    "transformer": "predictors.learned.seq_transformer:TransformerPredictor",
}


def predictor_class(kind: str) -> type[LearnedPredictor]:
    if kind not in TRAINABLE:
        raise ValueError(f"model must be one of {sorted(TRAINABLE)}, got {kind!r}")
    module, name = TRAINABLE[kind].split(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings; the model's own settings are its config dataclass."""

    epochs: int = 20
    batch_uavs: int = 2048  # UAV tracks per batch (windows of L UAVs: batch_uavs // L of them)
    learning_rate: float = 3e-3  # Adam, cosine-decayed to final_lr_fraction * learning_rate
    final_lr_fraction: float = 0.03
    weight_decay: float = 0.0
    rec_weight: float = 0.1  # Koopman reconstruction term (beta1; beta2 = 1)
    pred_steps: int = 80  # steps of the prediction loss (the paper's S_p = 20)
    floor_fraction: float = 0.25  # normaliser floor: this times constant turn's MSE at step k pooled over members
    normaliser: str = "member"  # constant turn's MSE per (member, step); "member_noise": per (member, noise class,
    # step) on tracked data; "step": pooled over members
    grad_clip: float = 1.0  # max gradient norm
    seed: int = 0  # seeds the one torch.Generator of the run
    threads: int = 1  # torch.set_num_threads
    max_train_windows: int = 0  # 0: all training windows; else about this many, evenly spaced

    def validate(self) -> None:
        for name in ("epochs", "batch_uavs", "pred_steps", "threads"):
            check_integer(name, getattr(self, name), minimum=1, maximum=10**7)
        for name in ("learning_rate", "final_lr_fraction", "grad_clip", "floor_fraction"):
            check_positive(name, getattr(self, name), maximum=1e6)
        for name in ("weight_decay", "rec_weight"):
            check_nonnegative(name, getattr(self, name), maximum=1e6)
        check_integer("seed", self.seed, minimum=0, maximum=2**63 - 1)
        check_integer("max_train_windows", self.max_train_windows, minimum=0)
        check_choice("normaliser", self.normaliser, ("member", "member_noise", "step"))


# ---------------------------------------------------------------------------
# Batches


@dataclass
class Batches:
    """Window indices of a split by swarm size, and the loss normaliser per (member, step)."""

    split: Split
    index: dict[int, np.ndarray]  # L -> (M, 2) (flight row, start)
    members: list[str]
    weight: np.ndarray  # (num_members, horizon) 1 / max(CT MSE, floor), scaled units

    def num_windows(self) -> int:
        return sum(len(v) for v in self.index.values())


def norm_keys(group: Any, config: "TrainConfig") -> np.ndarray:
    """The loss-normaliser group of each row: its member, or with ``normaliser="member_noise"`` a
    tracked group's ``norm_group`` (member and noise class, :mod:`predictors.training.tracked_data`)."""
    return group.norm_group if config.normaliser == "member_noise" and hasattr(group, "norm_group") else group.member


def make_batches(split: Split, members: list[str], scale_m: float, config: TrainConfig, limit: int = 0) -> Batches:
    index = {L: g.window_index(split.track_length, split.horizon, split.stride) for L, g in split.groups.items()}
    total = sum(len(v) for v in index.values())
    if limit and limit < total:
        index = {L: v[np.unique(np.linspace(0, len(v) - 1, max(1, round(len(v) * limit / total))).round().astype(int))]
                 for L, v in index.items()}
    sq = np.zeros((len(members), split.horizon))
    n = np.zeros(len(members))
    for L, g in split.groups.items():
        for start in range(0, len(index[L]), 512):
            idx = index[L][start : start + 512]
            target = targets(g.cut(idx, split.track_length, split.horizon), scale_m)[2]
            m = np.searchsorted(members, norm_keys(g, config)[idx[:, 0]])
            np.add.at(sq, m, (target**2).sum(-1).mean(-1))
            np.add.at(n, m, 1)
    # pooled within each noise class (the part of a group's name after "/"; one class for untracked data)
    classes = np.array([m.partition("/")[2] for m in members])
    pooled = np.empty_like(sq)
    for c in set(classes.tolist()):
        sel = classes == c
        pooled[sel] = sq[sel].sum(0) / max(n[sel].sum(), 1)
    mse = pooled if config.normaliser == "step" else sq / np.maximum(n, 1)[:, None]
    weight = 1.0 / np.maximum(mse, config.floor_fraction * pooled + 1e-12)
    return Batches(split, index, members, weight.astype(np.float32))


def targets(windows: tuple[np.ndarray, np.ndarray], scale_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tracks, headings (M, L), scaled constant-turn error in heading frames (M, horizon, L, 2) float32)."""
    tracks, futures = windows
    base, theta = constant_turn_base(tracks, futures.shape[1])
    return tracks, theta, (to_heading_frame(futures - base, theta) / scale_m).astype(np.float32)


def batch_order(batches: Batches, config: TrainConfig, generator: torch.Generator) -> list[tuple[int, np.ndarray]]:
    """(L, window rows) per batch, shuffled with ``generator``."""
    out = []
    for L, idx in sorted(batches.index.items()):
        perm = idx[torch.randperm(len(idx), generator=generator).numpy()]
        size = max(1, config.batch_uavs // L)
        out += [(L, perm[i : i + size]) for i in range(0, len(perm), size)]
    order = torch.randperm(len(out), generator=generator).numpy()
    return [out[i] for i in order]


def batch_loss(net: Any, batches: Batches, L: int, rows: np.ndarray, config: TrainConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """(loss, unweighted prediction MSE at the last step) of one batch."""
    g = batches.split.groups[L]
    tracks, theta, target = targets(g.cut(rows, batches.split.track_length, batches.split.horizon), net.config.residual_scale_m)
    steps = min(config.pred_steps, target.shape[1])
    state = None
    if getattr(net.config, "state_features", 0):
        if not hasattr(g, "state_of"):
            raise ValueError("a model with state_features needs a tracked data set (make-dataset --tracked)")
        state = g.state_of(rows)
    out, rec = net(tensors(net.features(tracks, theta, state)), steps)
    w = torch.from_numpy(batches.weight[np.searchsorted(batches.members, norm_keys(g, config)[rows[:, 0]]), :steps])
    sq = ((out - torch.from_numpy(target[:, :steps])) ** 2).sum(-1)  # (M, steps, L)
    loss = (sq * w[:, :, None]).mean() + config.rec_weight * rec
    return loss, sq[:, -1].mean().detach()


# ---------------------------------------------------------------------------
# The loop


def _lr(config: TrainConfig, epoch: int) -> float:
    frac = epoch / max(config.epochs - 1, 1)
    low = config.final_lr_fraction
    return config.learning_rate * (low + (1 - low) * 0.5 * (1 + math.cos(math.pi * frac)))


def train_epoch(net: Any, batches: Batches, optimizer: torch.optim.Optimizer, config: TrainConfig,
                generator: torch.Generator, progress: bool, desc: str) -> float:
    net.train()
    total, count = 0.0, 0
    for L, rows in _tqdm(batch_order(batches, config, generator), desc, not progress):
        loss, _ = batch_loss(net, batches, L, rows, config)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
        optimizer.step()
        total += loss.item() * len(rows)
        count += len(rows)
    return total / max(count, 1)


def validate(net: Any, batches: Batches, config: TrainConfig) -> tuple[float, float]:
    """(weighted loss, planar RMSE in m at the last loss step) on a split, in fixed order."""
    net.eval()
    total, sq, count = 0.0, 0.0, 0
    with torch.no_grad():
        for L, idx in sorted(batches.index.items()):
            for i in range(0, len(idx), 256):
                loss, last = batch_loss(net, batches, L, idx[i : i + 256], config)
                n = len(idx[i : i + 256])
                total, sq, count = total + loss.item() * n, sq + last.item() * n, count + n
    net.train()
    return total / max(count, 1), math.sqrt(sq / max(count, 1)) * net.config.residual_scale_m


def train(
    dataset: str | Path | dict[str, Split],
    out: str | Path,
    model_config: Any,
    config: TrainConfig = TrainConfig(),
    resume: bool = False,
    log_dir: str | Path | None = None,
    progress: bool = True,
    stop_after_epochs: int | None = None,
    command: str = "",
) -> LearnedPredictor:
    """Train the model ``model_config`` describes; save the best-validation model to ``out``.

    ``stop_after_epochs`` ends this call early, as an interruption would (tests);
    ``resume=True`` continues from ``out.ckpt``.
    """
    model_config.validate()
    config.validate()
    torch.set_num_threads(config.threads)
    out = Path(out)
    ckpt_path = out.with_name(out.name + ".ckpt")
    csv_path = (Path(log_dir) if log_dir is not None else out.parent) / f"{out.stem}_log.csv"
    splits = dataset if isinstance(dataset, dict) else load_training_data(dataset)
    cls = predictor_class(model_config.kind)
    members = sorted({str(k) for s in ("train", "val") for g in splits[s].groups.values()
                      for k in set(norm_keys(g, config).tolist())})
    scale = model_config.residual_scale_m
    train_b = make_batches(splits["train"], members, scale, config, config.max_train_windows)
    val_b = make_batches(splits["val"], members, scale, config)
    val_b.weight = train_b.weight  # one normaliser: the training set's

    net = cls.new_net(model_config, seed=0)
    generator = torch.Generator().manual_seed(config.seed)
    net.reset_parameters(generator)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    settings = _settings(model_config, config, train_b)
    state = {"epoch": 0, "rows": [], "best_val": math.inf, "best_state": None, "elapsed_s": 0.0}
    if resume and ckpt_path.is_file():
        state = _load_checkpoint(ckpt_path, settings, net, optimizer, generator)

    end = config.epochs if stop_after_epochs is None else min(config.epochs, stop_after_epochs)
    for epoch in range(state["epoch"], end):
        t0 = time.perf_counter()
        for group in optimizer.param_groups:
            group["lr"] = _lr(config, epoch)
        train_loss = train_epoch(net, train_b, optimizer, config, generator, progress, f"epoch {epoch + 1}/{config.epochs}")
        val_loss, val_rmse = validate(net, val_b, config)
        state["elapsed_s"] += time.perf_counter() - t0
        row = {"epoch": epoch + 1, "train_loss": train_loss, "val_loss": val_loss, "val_rmse_last_m": val_rmse,
               "lr": _lr(config, epoch), "elapsed_s": round(state["elapsed_s"], 2)}
        state["rows"].append(row)
        if val_loss < state["best_val"]:
            state["best_val"] = val_loss
            state["best_state"] = {k: v.detach().clone() for k, v in net.state_dict().items()}
        state["epoch"] = epoch + 1
        if progress:
            print(f"epoch {epoch + 1}: train {train_loss:.4f}  val {val_loss:.4f}  val RMSE@{config.pred_steps} {val_rmse:.2f} m", flush=True)
        _write_csv(csv_path, state["rows"])
        _save_checkpoint(ckpt_path, settings, net, optimizer, generator, state)
    return _finish(cls, net, state, settings, config, train_b, out, command)


def _settings(model_config: Any, config: TrainConfig, batches: Batches) -> dict[str, Any]:
    sums = [float(batches.split.groups[L].positions.sum()) for L in sorted(batches.index)]
    return {"model": dataclasses.asdict(model_config) | {"kind": model_config.kind}, "train": dataclasses.asdict(config),
            "data": {"train_windows": batches.num_windows(), "positions_sum_m": sum(sums), "members": batches.members}}


def _finish(cls, net, state, settings, config, batches, out, command) -> LearnedPredictor:
    if state["best_state"] is not None:
        net.load_state_dict(state["best_state"])
    info = {"command": command, "epochs_done": len(state["rows"]), "best_val_loss": state["best_val"],
            "train_seconds": round(state["elapsed_s"], 1), "train_windows": batches.num_windows(),
            "settings": json.dumps(settings), "parameters": sum(p.numel() for p in net.parameters())}
    predictor = cls(net, info=info)
    if len(state["rows"]) >= config.epochs:
        predictor.save(out)
    return predictor


def export_unfinished(out: str | Path, command: str = "") -> LearnedPredictor:
    """Write ``out`` from the checkpoint ``out.ckpt`` of an unfinished training: the best-validation
    weights so far, with ``info["epochs_done"]`` and ``info["unfinished"]`` saying how far it got (a
    model file that is not the recipe's full budget says so). ValueError if there is no checkpoint
    or no finished epoch in it; the checkpoint is left as it is, so the training can still resume."""
    out = Path(out)
    ckpt_path = out.with_name(out.name + ".ckpt")
    if not ckpt_path.is_file():
        raise ValueError(f"out: no checkpoint {ckpt_path} to export (train with --out {out} first)")
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("best_state") is None:
        raise ValueError(f"{ckpt_path}: not a {CHECKPOINT_FORMAT} file with a finished epoch")
    settings = ckpt["settings"]
    model = {k: v for k, v in settings["model"].items() if k != "kind"}
    cls = predictor_class(settings["model"]["kind"])
    net = cls.new_net(cls.config_class(**model), seed=0)
    net.load_state_dict(ckpt["best_state"])
    epochs = settings["train"]["epochs"]
    info = {"command": command, "epochs_done": len(ckpt["rows"]), "best_val_loss": ckpt["best_val"],
            "train_seconds": round(ckpt["elapsed_s"], 1), "train_windows": settings["data"]["train_windows"],
            "settings": json.dumps(settings), "parameters": sum(p.numel() for p in net.parameters()),
            "unfinished": f"{len(ckpt['rows'])} of {epochs} epochs (exported from {ckpt_path.name})"}
    predictor = cls(net, info=info)
    predictor.save(out)
    return predictor


def _save_checkpoint(path, settings, net, optimizer, generator, state) -> None:
    atomic_torch_save({"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "settings": settings,
                       "net": net.state_dict(), "optimizer": optimizer.state_dict(),
                       "generator": generator.get_state(), **state}, path)


def _load_checkpoint(path, settings, net, optimizer, generator) -> dict[str, Any]:
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"{path}: not a readable checkpoint ({type(err).__name__}: {err})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("format_version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: not a version-{CHECKPOINT_VERSION} {CHECKPOINT_FORMAT} file")
    if ckpt["settings"] != settings:
        diff = {f"{grp}.{k}": (old.get(k), settings[grp].get(k)) for grp, old in ckpt["settings"].items()
                for k in set(old) | set(settings.get(grp, {})) if old.get(k) != settings.get(grp, {}).get(k)}
        raise ValueError(f"{path}: was written with other settings (checkpoint, now): {diff}")
    net.load_state_dict(ckpt["net"])
    optimizer.load_state_dict(ckpt["optimizer"])
    generator.set_state(ckpt["generator"])
    return {k: ckpt[k] for k in ("epoch", "rows", "best_val", "best_state", "elapsed_s")}


def _tqdm(iterable: Any, desc: str, disable: bool) -> Any:
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, disable=disable, leave=False)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, lambda fh: fh.write(buf.getvalue().encode()))
