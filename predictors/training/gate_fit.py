"""Fitting a learned forecaster's correction gate with its network frozen.

The gate (:mod:`predictors.learned.gate`) multiplies each UAV's correction c_k
(steps k = 1..K, heading frame) by one g in [0, 1]. The trainer's loss of one
UAV in one window, sum_k w_k |g c_k - t_k|^2 (t_k: constant turn's error, w_k the
trainer's normaliser for the window's member, :mod:`predictors.training.trainer`),
is then g^2 A - 2 g B + const with A = sum_k w_k |c_k|^2 and B = sum_k w_k c_k . t_k.
So one pass of the frozen network over a split gives, per window and UAV, A,
B and the gate features, and the gate is fitted on those numbers alone (L-BFGS,
full batch, seconds): the objective the network was trained on, now over the
gate's few parameters, with one change: the rows of members where constant turn
is the true model (``constant_turn_exact`` in the data set's member info) are
weighted ``exact_weight`` times. On the family's own loss they are one member in
fourteen, and the gate there learns nothing (g = 1 everywhere); a swarm model
outside the family that holds its turn rates is exactly where a correction only
adds error, so the weight is the prior that such swarms matter more than their
share of the family.

:func:`fit_gate_for` fits every candidate of :data:`CANDIDATES` (a linear or a
one-tanh-layer gate, exact_weight 1 to 64) on the training split and chooses on
the validation split by :func:`selection_key`, the issue's own rule: among the
candidates (and the ungated model) whose RMSE at step 80 is at most
``TOLERANCE`` x constant turn's, or at most ``ABS_TOLERANCE_M``, on every member
that at least one of them brings within it, the one with the best mean log ratio
over members (both RMSEs plus ``ABS_TOLERANCE_M``): a member no candidate brings
within the tolerance (no gate can mend it) does not decide.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from predictors.learned.base import LearnedPredictor
from predictors.learned.features import headings, turn_history_features
from predictors.learned.gate import HISTORY_GATE_FEATURES, CorrectionGate, gate_features
from predictors.training.datasets import Split
from predictors.training.trainer import TrainConfig, make_batches, norm_keys, targets

#: the step the selection scores (the issue's horizon)
SCORE_STEP = 80
#: a member whose val RMSE ratio to constant turn at SCORE_STEP exceeds this, and whose RMSE there exceeds
#: ABS_TOLERANCE_M, rules a candidate out
TOLERANCE = 1.02
#: metres: below this RMSE at SCORE_STEP a member passes whatever its ratio (where constant turn is exact
#: on clean tracks its own error is centimetres, and a ratio says nothing); also the floor added to both
#: RMSEs of the ratio the selection averages
ABS_TOLERANCE_M = 1.0


@dataclass(frozen=True)
class GateCandidate:
    hidden: int = 0  # 0: linear logit; else one tanh layer of this width
    exact_weight: float = 1.0  # weight of the rows of members where constant turn is exact
    l2: float = 1e-3  # penalty on the gate's weights (not its bias)
    history: bool = False  # also read the turn history over the last instants (HISTORY_GATE_FEATURES)


CANDIDATES = tuple(GateCandidate(h, w) for w in (1.0, 4.0, 16.0, 64.0) for h in (0, 8))


@dataclass
class GateTerms:
    """Per window and UAV row: gate features, A and B of the loss, and the
    step-``SCORE_STEP`` terms |c|^2, c . t, |t|^2 (m^2) with the row's member."""

    feats: np.ndarray  # (N, F)
    names: tuple[str, ...]
    A: np.ndarray  # (N,)
    B: np.ndarray
    c2: np.ndarray
    ct: np.ndarray
    t2: np.ndarray
    member: np.ndarray  # (N,) str


def gate_terms(predictor: LearnedPredictor, split: Split, weight: np.ndarray, members: list[str],
               train_config: TrainConfig, steps: int, skip_broad: bool = False, history: bool = False) -> GateTerms:
    """One pass of the frozen network over ``split``'s windows (see the module docstring); ``weight``:
    the trainer's normaliser (num groups, horizon) of the training split. ``skip_broad``: leave out
    the rows where the tracker's turn weights were broad (a tracked data set's ``broad``): there the
    forecast through the tracker is the tracker's own mixture forecast, whatever the gate says
    (:meth:`predictors.base._Adapter._mixture_where_broad`). ``history``: append the turn-history
    features (from the data set's ``turns``) to the features."""
    net, scale = predictor.net, predictor.config.residual_scale_m
    out: dict[str, list] = {k: [] for k in ("feats", "c2", "ct", "t2", "member", "A", "B", "keep")}
    names: tuple[str, ...] = ()
    ks = min(SCORE_STEP, steps) - 1
    for L, g in sorted(split.groups.items()):
        index = g.window_index(split.track_length, split.horizon, split.stride)
        for i in range(0, len(index), 512):
            idx = index[i : i + 512]
            tracks, theta, target = targets(g.cut(idx, split.track_length, split.horizon), scale)
            state = g.state_of(idx) if getattr(predictor.config, "state_features", 0) else None
            with torch.no_grad():
                corr = np.asarray(net.forecast(net.features(tracks, headings(tracks), state), steps), dtype=np.float64)
            t = target[:, :steps].astype(np.float64)
            cc, ctt = (corr**2).sum(-1), (corr * t).sum(-1)  # (M, steps, L)
            keys = np.searchsorted(members, norm_keys(g, train_config)[idx[:, 0]])
            wk = weight[keys, :steps][:, :, None]
            out["A"].append((wk * cc).sum(1).ravel())
            out["B"].append((wk * ctt).sum(1).ravel())
            if history and getattr(g, "turns", None) is None:
                raise ValueError("history needs a tracked data set that records the tracker's turn estimates "
                                 "(made by make-dataset --tracked since round 4)")
            feats, names = gate_features(tracks, state, history=turn_history_features(g.turns[idx[:, 0]]) if history else None)
            out["feats"].append(feats.reshape(-1, feats.shape[-1]))
            s2 = scale**2
            out["c2"].append(cc[:, ks].ravel() * s2)
            out["ct"].append(ctt[:, ks].ravel() * s2)
            out["t2"].append((t[:, ks] ** 2).sum(-1).ravel() * s2)
            out["member"].append(np.repeat(g.member[idx[:, 0]], L))
            broad = getattr(g, "broad", None)
            if skip_broad and broad is None:
                raise ValueError("skip_broad needs a tracked data set that records the tracker's broad instants "
                                 "(made by make-dataset --tracked since round 4)")
            out["keep"].append(np.ones(len(idx) * L, bool) if not skip_broad else ~broad[idx[:, 0]].ravel())
    cat = {k: np.concatenate(v) for k, v in out.items()}
    keep = cat.pop("keep")
    cat = {k: v[keep] for k, v in cat.items()}
    return GateTerms(cat["feats"], names, cat["A"], cat["B"], cat["c2"], cat["ct"], cat["t2"], cat["member"])


def fit_gate(terms: GateTerms, candidate: GateCandidate, exact: tuple[str, ...] = (), seed: int = 0,
             iterations: int = 200) -> CorrectionGate:
    """The gate minimising mean(v (g^2 A - 2 g B)) / mean(v A) + l2 |W|^2 on ``terms`` (L-BFGS, float64);
    v = ``candidate.exact_weight`` on rows of the members named in ``exact``, else 1."""
    names = terms.names if candidate.history else tuple(n for n in terms.names if n not in HISTORY_GATE_FEATURES)
    if candidate.history and not set(HISTORY_GATE_FEATURES) <= set(names):
        raise ValueError("a history candidate needs terms with the turn-history features (gate_terms(history=True))")
    feats = terms.feats[:, : len(names)]
    mean = feats.mean(0).astype(np.float64)
    scale = np.maximum(feats.std(0).astype(np.float64), 1e-3)
    z = torch.from_numpy((feats - mean) / scale)
    v = np.where(np.isin(terms.member, list(exact)), candidate.exact_weight, 1.0)
    A = torch.from_numpy(terms.A * v)
    B = torch.from_numpy(terms.B * v)
    norm = float(A.mean()) + 1e-12
    gen = torch.Generator().manual_seed(seed)
    F = z.shape[1]
    widths = [F, candidate.hidden, 1] if candidate.hidden else [F, 1]
    params = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        W = (torch.rand(a, b, generator=gen, dtype=torch.float64) * 2 - 1) / math.sqrt(a)
        if i == len(widths) - 2:
            W = W * 0.0  # start from a constant gate
        params += [W.requires_grad_(), torch.zeros(b, dtype=torch.float64).fill_(2.0 if i == len(widths) - 2 else 0.0).requires_grad_()]
    opt = torch.optim.LBFGS(params, max_iter=iterations, line_search_fn="strong_wolfe", tolerance_grad=1e-9)

    def logit() -> torch.Tensor:
        y = z
        for j in range(0, len(params), 2):
            y = y @ params[j] + params[j + 1]
            if j < len(params) - 2:
                y = torch.tanh(y)
        return y[:, 0]

    def closure() -> torch.Tensor:
        opt.zero_grad()
        g = torch.sigmoid(logit())
        loss = (g * g * A - 2 * g * B).mean() / norm + candidate.l2 * sum((p**2).sum() for p in params[0::2])
        loss.backward()
        return loss

    opt.step(closure)
    layers = tuple((params[j].detach().numpy().astype(np.float32), params[j + 1].detach().numpy().astype(np.float32))
                   for j in range(0, len(params), 2))
    return CorrectionGate(names, mean.astype(np.float32), scale.astype(np.float32), layers,
                          {"candidate": dataclasses.asdict(candidate)})


def member_rmse(terms: GateTerms, g: np.ndarray | None) -> dict[str, tuple[float, float]]:
    """Per member, (RMSE at step ``SCORE_STEP`` of the gated forecast (g None: ungated, g = 1), constant turn's), m."""
    g = np.ones(len(terms.c2)) if g is None else np.asarray(g, dtype=np.float64)
    err = g * g * terms.c2 - 2 * g * terms.ct + terms.t2
    out = {}
    for m in sorted(set(terms.member.tolist())):
        sel = terms.member == m
        out[m] = (math.sqrt(max(err[sel].mean(), 0.0)), math.sqrt(terms.t2[sel].mean()))
    return out


def member_ratios(terms: GateTerms, g: np.ndarray | None) -> dict[str, float]:
    """Per member, the RMSE at step ``SCORE_STEP`` of the gated forecast (g None: ungated) over constant turn's."""
    return {m: f / max(ct, 1e-12) for m, (f, ct) in member_rmse(terms, g).items()}


def within_tolerance(rmse: dict[str, tuple[float, float]]) -> dict[str, bool]:
    """Per member, whether its RMSE is within ``TOLERANCE`` x constant turn's or ``ABS_TOLERANCE_M``."""
    return {m: f <= TOLERANCE * ct or f <= ABS_TOLERANCE_M for m, (f, ct) in rmse.items()}


def selection_key(rmse: dict[str, tuple[float, float]], decide: set[str] | None = None) -> tuple[int, float]:
    """Sort key (lower is better) of per-member (RMSE, constant turn's RMSE): (0, mean log of
    (RMSE + ABS_TOLERANCE_M) / (constant turn's + ABS_TOLERANCE_M)) if every member of ``decide``
    (None: all) is within the tolerance (:func:`within_tolerance`), else (1, the worst excess ratio
    among them)."""
    f, ct = (np.array([v[i] for v in rmse.values()]) for i in (0, 1))
    ok = np.array(list(within_tolerance(rmse).values())) | ~np.isin(list(rmse), list(rmse if decide is None else decide))
    if ok.all():
        return (0, float(np.log((f + ABS_TOLERANCE_M) / (ct + ABS_TOLERANCE_M)).mean()))
    return (1, float(np.max(np.where(ok, 0.0, f / np.maximum(ct, 1e-12)))))


def gate_value(gate: CorrectionGate, terms: GateTerms) -> np.ndarray:
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-gate.logit(terms.feats[:, : len(gate.features)]).astype(np.float64)))


def fit_gate_for(predictor: LearnedPredictor, splits: dict[str, Split], train_config: TrainConfig,
                 candidates: tuple[GateCandidate, ...] = CANDIDATES, progress: Any = print,
                 skip_broad: bool = False, history: bool = False) -> tuple[CorrectionGate | None, dict]:
    """Fit each candidate on ``splits["train"]``, score it and the ungated model on ``splits["val"]``
    (:func:`selection_key`); (the chosen gate, or None if the ungated model is chosen; a report: per
    candidate its key, member ratios and mean gate per member). ``skip_broad``: see :func:`gate_terms`
    (the shipped gates were fitted on every row); ``history``: add each candidate once more, reading
    the turn history too (needs a tracked model and a data set that records it)."""
    torch.set_num_threads(max(1, train_config.threads))
    if predictor.gate is not None:
        raise ValueError("predictor already has a gate: fit on the ungated model (predictor.set_gate(None))")
    steps = min(train_config.pred_steps, splits["train"].horizon)
    members = sorted({str(k) for s in ("train", "val") for g in splits[s].groups.values()
                      for k in set(norm_keys(g, train_config).tolist())})
    exact = tuple(sorted(m for m, info in splits["train"].member_info.items() if info.get("constant_turn_exact")))
    weight = make_batches(splits["train"], members, predictor.config.residual_scale_m, train_config).weight
    if history and not getattr(predictor.config, "state_features", 0):
        raise ValueError("history: turn-history gates are for models fed by the tracker (state_features > 0)")
    if history:
        candidates = tuple(candidates) + tuple(dataclasses.replace(c, history=True) for c in candidates if not c.history)
    train = gate_terms(predictor, splits["train"], weight, members, train_config, steps, skip_broad, history)
    val = gate_terms(predictor, splits["val"], weight, members, train_config, steps, skip_broad, history)
    options: list[tuple[GateCandidate | None, CorrectionGate | None, np.ndarray | None]] = [(None, None, None)]
    for c in candidates:
        gate = fit_gate(train, c, exact)
        options.append((c, gate, gate_value(gate, val)))
    rmse = {id(o): member_rmse(val, o[2]) for o in options}
    # the members that at least one option brings within the tolerance decide
    decide = {m for r in rmse.values() for m, ok in within_tolerance(r).items() if ok}
    report: dict[str, Any] = {"exact_members": list(exact), "steps": steps, "deciding_members": sorted(decide),
                              "skip_broad": bool(skip_broad), "rows": {"train": len(train.A), "val": len(val.A)}, "candidates": []}
    best, best_key = None, None
    for o in options:
        c, gate, g = o
        key = selection_key(rmse[id(o)], decide)
        row = {"key": list(key), "ratios": member_ratios(val, g), "rmse_m": rmse[id(o)]}
        if c is None:
            report["ungated"] = row
        else:
            row = {"candidate": dataclasses.asdict(c), **row,
                   "mean_gate": {m: float(g[val.member == m].mean()) for m in sorted(set(val.member.tolist()))}}
            report["candidates"].append(row)
        progress(f"{c or 'ungated'}: val key {key}")
        if best_key is None or key < best_key:
            best, best_key = gate, key
    if best is not None:
        chosen = next(x for x in report["candidates"] if x["candidate"] == best.info["candidate"])
        best = dataclasses.replace(best, info={**best.info, "val_key": list(best_key), "ungated_val_key": report["ungated"]["key"],
                                               "val_ratios_80": chosen["ratios"], "steps": steps,
                                               "normaliser": train_config.normaliser, "exact_members": list(exact),
                                               "skip_broad": bool(skip_broad)})
    report["chosen"] = None if best is None else best.info["candidate"]
    return best, report
