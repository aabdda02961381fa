"""Data sets and training for the GKAE / KAE predictors (:mod:`predictors.gkae`).

``make_dataset``
    windows from the paper mobility and the manoeuvring (``flocking``) model,
    train/val/test split by flight seed (:mod:`predictors.data`), saved
    atomically as one .npz with each window's preset and neighbour distance D.
``train``
    Adam on beta1 * L_rec + beta2 * L_pred, a tqdm bar, validation every epoch,
    a CSV log (and TensorBoard when installed), an atomic checkpoint every
    epoch and exact resume. All randomness (initial weights, batch order) comes
    from one ``torch.Generator`` seeded with ``TrainConfig.seed``, whose state
    is checkpointed: an interrupted and resumed run ends with the same weights
    as an uninterrupted one, and two runs with one seed agree.
``evaluate``
    RMSE (m) by horizon and the paper's eps_pred per preset on a split.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from covert_env.config import make_config
from covert_env.mobility import simulate_trajectory

from .data import SPLIT_SEED_BASE, cut_windows
from .gkae import (
    GKAEConfig,
    GKAEPredictor,
    KAEPredictor,
    KoopmanNet,
    KoopmanPredictor,
    adjacency,
    anchored,
    constant_turn,
    ego_features,
    save_payload,
    to_heading_frame,
)
from .metrics import eps_pred, minmax_bounds, rmse_by_horizon

SPLITS = ("train", "val", "test")
CHECKPOINT_FORMAT = "covert-uav-koopman-checkpoint"
CHECKPOINT_VERSION = 1


# ---------------------------------------------------------------------------
# Data sets


@dataclass(frozen=True)
class DatasetConfig:
    """What :func:`make_dataset` simulates. Flight counts are per preset."""

    presets: tuple[str, ...] = ("paper", "flocking")
    train_flights: int = 200
    val_flights: int = 20
    test_flights: int = 40
    flight_steps: int = 1200  # steps per flight (0.1 s each)
    track_length: int = 10  # sensed positions per window
    horizon: int = 80  # forecast steps per window
    stride: int = 20  # steps between window starts in a flight
    seed_offset: int = 0  # added to every flight seed (SPLIT_SEED_BASE[split] + seed_offset + i)

    def validate(self) -> None:
        if not self.presets:
            raise ValueError("presets must name at least one preset")
        for name in ("train_flights", "val_flights", "test_flights", "flight_steps", "track_length", "horizon", "stride"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        gap = min(b for b in SPLIT_SEED_BASE.values() if b > 0)
        most = max(self.train_flights, self.val_flights, self.test_flights)
        if not isinstance(self.seed_offset, int) or self.seed_offset < 0 or self.seed_offset + most > gap:
            raise ValueError(
                f"seed_offset must be an integer in [0, {gap - most}] so that splits keep disjoint seeds, got {self.seed_offset!r}"
            )


def _windows(preset: str, split: str, config: DatasetConfig) -> tuple[np.ndarray, np.ndarray]:
    """The same windows as :func:`predictors.data.make_windows`, with seeds shifted by ``seed_offset``."""
    scenario = make_config(preset)
    n = {"train": config.train_flights, "val": config.val_flights, "test": config.test_flights}[split]
    tracks, futures = [], []
    for i in range(n):
        seed = SPLIT_SEED_BASE[split] + config.seed_offset + i
        trajectory = simulate_trajectory(scenario, config.flight_steps, np.random.default_rng(seed))
        tr, fu = cut_windows(trajectory, config.track_length, config.horizon, config.stride)
        tracks.append(tr)
        futures.append(fu)
    return np.concatenate(tracks), np.concatenate(futures)


def make_dataset(path: str | Path, config: DatasetConfig = DatasetConfig(), progress: bool = True) -> dict[str, int]:
    """Simulate and save the windows; returns the number of windows per split."""
    config.validate()
    arrays: dict[str, np.ndarray] = {}
    counts = {}
    for split in SPLITS:
        tr_all, fu_all, d_all, p_all = [], [], [], []
        for preset in config.presets:
            tr, fu = _windows(preset, split, config)
            tr_all.append(tr)
            fu_all.append(fu)
            d_all.append(np.full(len(tr), make_config(preset).uav.neighbour_distance_m))
            p_all.append(np.full(len(tr), preset))
            if progress:
                print(f"{split}/{preset}: {len(tr)} windows")
        arrays[f"{split}_tracks"] = np.concatenate(tr_all).astype(np.float64)
        arrays[f"{split}_futures"] = np.concatenate(fu_all).astype(np.float64)
        arrays[f"{split}_distance_m"] = np.concatenate(d_all)
        arrays[f"{split}_preset"] = np.concatenate(p_all).astype("U16")
        counts[split] = len(arrays[f"{split}_tracks"])
    arrays["meta"] = np.array(json.dumps(dataclasses.asdict(config)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    os.replace(tmp, path)
    return counts


@dataclass(frozen=True)
class Split:
    """One split of a data set: windows with their preset and neighbour distance."""

    tracks: np.ndarray  # (M, H, L, 3) m
    futures: np.ndarray  # (M, horizon, L, 3) m
    distance_m: np.ndarray  # (M,) neighbour distance D of each window's scenario
    preset: np.ndarray  # (M,) preset name

    def subset(self, mask: np.ndarray) -> "Split":
        return Split(self.tracks[mask], self.futures[mask], self.distance_m[mask], self.preset[mask])

    def __len__(self) -> int:
        return len(self.tracks)


def load_dataset(path: str | Path) -> dict[str, Split]:
    """Read a :func:`make_dataset` file; a damaged file is a ValueError naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset {path} does not exist (make one with `covert-uav make-dataset`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {
                s: Split(data[f"{s}_tracks"], data[f"{s}_futures"], data[f"{s}_distance_m"], data[f"{s}_preset"])
                for s in SPLITS
            }
    except (KeyError, ValueError, OSError) as err:
        raise ValueError(f"{path}: not a readable dataset ({err})") from None


@dataclass(frozen=True)
class Prepared:
    """Network inputs and targets of a split (torch tensors)."""

    features: torch.Tensor  # (M, L, L, F)
    adj: torch.Tensor  # (M, L, L)
    target: torch.Tensor  # (M, horizon + 1, L, 2) scaled correction, zero at k = 0


def prepare(split: Split, config: GKAEConfig) -> Prepared:
    """Features, adjacency and the scaled constant-turn correction in each UAV's heading frame."""
    horizon = split.futures.shape[1]
    base, theta = constant_turn(split.tracks, horizon)
    feats = ego_features(split.tracks, theta, config)
    # the model's one D for every window: callers use one predictor for every scenario (see predictors.gkae)
    adj = adjacency(split.tracks[:, -1], config.neighbour_distance_m)
    resid = to_heading_frame(split.futures - base, theta) / config.residual_scale_m
    resid = np.concatenate([np.zeros_like(resid[:, :1]), resid], 1)
    return Prepared(torch.from_numpy(feats), torch.from_numpy(adj), torch.from_numpy(resid.astype(np.float32)))


# ---------------------------------------------------------------------------
# Training


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings; the model's own settings are a :class:`GKAEConfig`."""

    epochs: int = 60
    batch_size: int = 256
    learning_rate: float = 3e-3  # Adam, cosine-decayed to final_lr_fraction * learning_rate
    final_lr_fraction: float = 0.03
    weight_decay: float = 0.0
    rec_weight: float = 1.0  # beta1
    pred_weight: float = 1.0  # beta2
    pred_steps: int = 80  # steps of the multi-step prediction loss (the paper's S_p = 20)
    grad_clip: float = 1.0  # max gradient norm
    seed: int = 0  # seeds the one torch.Generator of the run
    threads: int = 2  # torch.set_num_threads
    max_train_windows: int = 0  # 0: all training windows; else this many, evenly spaced (sweeps)

    def validate(self) -> None:
        for name in ("epochs", "batch_size", "pred_steps", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("learning_rate", "final_lr_fraction", "grad_clip"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name in ("weight_decay", "rec_weight", "pred_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if not isinstance(self.max_train_windows, int) or self.max_train_windows < 0:
            raise ValueError(f"max_train_windows must be a non-negative integer, got {self.max_train_windows!r}")


def loss_terms(net: KoopmanNet, features: torch.Tensor, adj: torch.Tensor, target: torch.Tensor, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_rec, L_pred): the squared raw correction at k = 0 and the mean squared error over steps 1..steps."""
    out = net(features, adj, steps)
    rec = (out[:, 0] ** 2).sum(-1).mean()
    pred = ((anchored(out) - target[:, 1 : steps + 1]) ** 2).sum(-1).mean()
    return rec, pred


def _lr(config: TrainConfig, epoch: int) -> float:
    """Cosine schedule from learning_rate (epoch 0) to final_lr_fraction * learning_rate (last epoch)."""
    frac = epoch / max(config.epochs - 1, 1)
    low = config.final_lr_fraction
    return config.learning_rate * (low + (1 - low) * 0.5 * (1 + math.cos(math.pi * frac)))


def _validate(net: KoopmanNet, data: Prepared, config: TrainConfig, scale_m: float) -> tuple[float, float]:
    """(validation loss over the full horizon, planar RMSE in m at the last step)."""
    net.eval()
    horizon = data.target.shape[1] - 1
    total, sq_last, n = 0.0, 0.0, 0
    with torch.no_grad():
        for i in range(0, len(data.features), 1024):
            f, a, t = data.features[i : i + 1024], data.adj[i : i + 1024], data.target[i : i + 1024]
            raw = net(f, a, horizon)
            out = anchored(raw)
            rec = (raw[:, 0] ** 2).sum(-1).mean()
            pred = ((out - t[:, 1:]) ** 2).sum(-1).mean()
            total += float(config.rec_weight * rec + config.pred_weight * pred) * len(f)
            sq_last += float(((out[:, -1] - t[:, -1]) ** 2).sum(-1).mean()) * len(f)
            n += len(f)
    net.train()
    return total / n, math.sqrt(sq_last / n) * scale_m


def _atomic_torch_save(obj: Any, path: Path) -> None:
    save_payload(obj, path)


def train(
    dataset: str | Path | dict[str, Split],
    out: str | Path,
    model_config: GKAEConfig = GKAEConfig(),
    config: TrainConfig = TrainConfig(),
    resume: bool = False,
    log_dir: str | Path | None = None,
    progress: bool = True,
    stop_after_epochs: int | None = None,
    command: str = "",
) -> KoopmanPredictor:
    """Train a GKAE/KAE and save the best-validation model to ``out`` (checkpoint: ``out`` + ``.ckpt``).

    ``stop_after_epochs`` ends this call early, after that many epochs in total,
    as an interruption would (tests); ``resume=True`` continues from the checkpoint.
    """
    model_config.validate()
    config.validate()
    torch.set_num_threads(config.threads)
    out = Path(out)
    ckpt_path = out.with_name(out.name + ".ckpt")
    log_dir = Path(log_dir) if log_dir is not None else out.parent
    csv_path = log_dir / f"{out.stem}_log.csv"
    splits = load_dataset(dataset) if not isinstance(dataset, dict) else dataset
    horizon = splits["train"].futures.shape[1]
    if config.pred_steps > horizon:
        raise ValueError(f"pred_steps={config.pred_steps} exceeds the data set's horizon {horizon}")
    train_split = splits["train"]
    if config.max_train_windows:
        m = min(config.max_train_windows, len(train_split))  # evenly spaced, so every preset stays in
        train_split = train_split.subset(np.unique(np.linspace(0, len(train_split) - 1, m).round().astype(int)))
    train_data = prepare(train_split, model_config)
    val_data = prepare(splits["val"], model_config)

    net = KoopmanNet(model_config)
    generator = torch.Generator().manual_seed(config.seed)
    net.reset_parameters(generator)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    start_epoch, rows, best_val, best_state, elapsed = 0, [], math.inf, None, 0.0
    settings = {
        "model": dataclasses.asdict(model_config),
        "train": dataclasses.asdict(config),
        "data": {"train_windows": len(train_split), "train_tracks_sum_m": float(train_split.tracks.sum())},
    }
    if resume and ckpt_path.is_file():
        try:
            ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        except Exception as err:
            raise ValueError(f"{ckpt_path}: not a readable checkpoint ({type(err).__name__}: {err})") from None
        if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("format_version") != CHECKPOINT_VERSION:
            raise ValueError(f"{ckpt_path}: not a version-{CHECKPOINT_VERSION} {CHECKPOINT_FORMAT} file")
        if ckpt["settings"] != settings:
            diff = {
                f"{group}.{key}": (old.get(key), settings[group].get(key))
                for group, old in ckpt["settings"].items()
                for key in set(old) | set(settings.get(group, {}))
                if old.get(key) != settings.get(group, {}).get(key)
            }
            raise ValueError(f"{ckpt_path}: was written with other settings (checkpoint, now): {diff}")
        net.load_state_dict(ckpt["net"])
        optimizer.load_state_dict(ckpt["optimizer"])
        generator.set_state(ckpt["generator"])
        start_epoch, rows, best_val, best_state = ckpt["epoch"], ckpt["rows"], ckpt["best_val"], ckpt["best_state"]
        elapsed = ckpt["elapsed_s"]

    writer = _tensorboard(log_dir) if log_dir is not None else None
    n = len(train_data.features)
    end_epoch = config.epochs if stop_after_epochs is None else min(config.epochs, stop_after_epochs)
    net.train()
    for epoch in range(start_epoch, end_epoch):
        t0 = time.perf_counter()
        lr = _lr(config, epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr
        perm = torch.randperm(n, generator=generator)
        batches = range(0, n, config.batch_size)
        bar = _tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not progress)
        sum_loss, count = 0.0, 0
        for start in bar:
            idx = perm[start : start + config.batch_size]
            rec, pred = loss_terms(net, train_data.features[idx], train_data.adj[idx], train_data.target[idx], config.pred_steps)
            loss = config.rec_weight * rec + config.pred_weight * pred
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), config.grad_clip)
            optimizer.step()
            sum_loss += loss.item() * len(idx)
            count += len(idx)
            if progress:
                bar.set_postfix(loss=f"{sum_loss / count:.4f}")
        val_loss, val_rmse = _validate(net, val_data, config, model_config.residual_scale_m)
        elapsed += time.perf_counter() - t0
        row = {
            "epoch": epoch + 1,
            "train_loss": sum_loss / count,
            "val_loss": val_loss,
            "val_rmse_last_m": val_rmse,
            "lr": lr,
            "elapsed_s": round(elapsed, 2),
        }
        rows.append(row)
        if val_loss < best_val:
            best_val = val_loss
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        if progress:
            print(f"epoch {epoch + 1}: train {row['train_loss']:.5f}  val {val_loss:.5f}  val RMSE@{horizon} {val_rmse:.2f} m")
        if writer is not None:
            for key in ("train_loss", "val_loss", "val_rmse_last_m", "lr"):
                writer.add_scalar(key, row[key], epoch + 1)
        _write_csv(csv_path, rows)
        _atomic_torch_save(
            {
                "format": CHECKPOINT_FORMAT,
                "format_version": CHECKPOINT_VERSION,
                "settings": settings,
                "net": net.state_dict(),
                "optimizer": optimizer.state_dict(),
                "generator": generator.get_state(),
                "epoch": epoch + 1,
                "rows": rows,
                "best_val": best_val,
                "best_state": best_state,
                "elapsed_s": elapsed,
            },
            ckpt_path,
        )
    if writer is not None:
        writer.close()
    if best_state is not None:
        net.load_state_dict(best_state)
    cls = GKAEPredictor if model_config.model == "gkae" else KAEPredictor
    info = {
        "command": command,
        "epochs_done": len(rows),
        "best_val_loss": best_val,
        "train_seconds": round(elapsed, 1),
        "train_windows": n,
        "settings": json.dumps(settings),
    }
    predictor = cls(net, info=info)
    if len(rows) >= config.epochs:
        predictor.save(out)
    return predictor


def _tqdm(iterable: Any, desc: str, disable: bool) -> Any:
    from tqdm import tqdm

    return tqdm(iterable, desc=desc, disable=disable, leave=False)


def _tensorboard(log_dir: Path) -> Any:
    """A SummaryWriter, or None when tensorboard is not installed (CSV logging goes on)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(log_dir=str(log_dir))


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, path)


# ---------------------------------------------------------------------------
# Evaluation


def evaluate(predictor: Any, split: Split, horizon: int | None = None, batch: int = 2048) -> dict[str, dict[str, Any]]:
    """Per preset: RMSE (m) by horizon and eps_pred at p = horizon (coordinates min-max scaled over that preset's windows)."""
    horizon = horizon or split.futures.shape[1]
    results = {}
    for preset in sorted(set(split.preset.tolist())):
        part = split.subset(split.preset == preset)
        fc = np.concatenate([predictor.predict_batch(part.tracks[i : i + batch], horizon) for i in range(0, len(part), batch)])
        truth = part.futures[:, :horizon]
        lo, hi = minmax_bounds(part.tracks, truth)
        results[preset] = {"rmse_m": rmse_by_horizon(fc, truth), "eps_pred": eps_pred(fc, truth, lo, hi), "windows": len(part)}
    return results

