"""What the plain RL power policies see, and their network (controllers ``rl_power``, ``rl_power_shared``).

The action is the env's own: one number per node, its transmit power on the
log scale of :mod:`covert_env.actions` (-1 is silence). The network outputs
that number directly (the mean of a Gaussian in training, the mean at run
time, clipped to [-1, 1]); no closed form, gate or optimiser sits between
the network and the action. What the closed form would send
(``required_action``) is part of the observation, as it is for every
controller.

Rows: one per node, one network shared over the rows (so one update serves
N x B samples).

* ``central`` (``rl_power``): the central unit's Dict observation, scaled by
  :func:`covert_env.wrappers.scale_central`, regrouped per node: node n's own
  entries (required_action, required_power_dbm, node_xy (2), its column of
  uav_gain_db (L), its row of link_threshold_dbm (N)), then the entries every
  node shares (uav_forecast (3L), forecast_age): 5 + 4L + N columns.
* ``shared`` (``rl_power_shared``): the node's own PettingZoo observation as
  the env gives it (already scaled; 6 + 3L + N columns). A node sees no other
  node's row.

Network (:class:`PowerNet`): a per-node encoder ``e_n = MLP(x_n)`` (tanh
hidden layer, linear output); a context pooled over the nodes,
``[mean_n tanh(e_n), logsumexp_n(e_n) - log N]`` (a log-sum-exp pools dB-like
features the way the channel adds powers); an actor head on
``[tanh(e_n), context]`` (central) or on ``tanh(e_n)`` alone (shared: each
node acts on its own row), plus a linear path from the row to the mean
(``W x_n``, zero at the start: the network learns itself that the power
should follow some of its inputs); a critic head on ``[tanh(e_n), context]``
for both (in training only: centralised training, decentralised execution).
A state-independent log standard deviation.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from covert_env.config import ScenarioConfig
from covert_env.observation import node_observation_size
from covert_env.wrappers import scale_central

KINDS = ("central", "shared")
#: version of the row layouts and of the network; a file written for another is refused
POWER_FEATURE_VERSION = 1


def row_size(config: ScenarioConfig, kind: str) -> int:
    L, N = config.uav.num_uavs, config.ground.num_nodes
    return 5 + 4 * L + N if kind == "central" else node_observation_size(config)


def central_rows(obs: Mapping[str, np.ndarray], config: ScenarioConfig) -> np.ndarray:
    """(..., N, 5 + 4L + N) float32 rows from central Dict observations (leading batch axes allowed)."""
    s = scale_central(obs, config)
    req = s["required_action"]
    batch, N = req.shape[:-1], req.shape[-1]
    shared = np.concatenate([s["uav_forecast"].reshape(batch + (-1,)), s["forecast_age"].reshape(batch + (1,))], axis=-1)
    parts = [req[..., None], s["required_power_dbm"][..., None], s["node_xy"], np.swapaxes(s["uav_gain_db"], -1, -2),
             s["link_threshold_dbm"], np.broadcast_to(shared[..., None, :], batch + (N, shared.shape[-1]))]
    return np.concatenate(parts, axis=-1).astype(np.float32, copy=False)


def _torch_module():
    import torch
    from torch import nn

    SMALL = 8192  # elements below which torch.tanh is the faster

    class _TanhFn(torch.autograd.Function):
        """tanh as ``2 sigmoid(2x) - 1`` (within 3e-7 of ``torch.tanh``; about twice as fast on
        CPU for a batch's rows, where torch's tanh is the largest single cost of a forward pass);
        the backward ``g (1 - y^2)`` from the output."""

        @staticmethod
        def forward(ctx: Any, x: "torch.Tensor") -> "torch.Tensor":
            y = torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)
            ctx.save_for_backward(y)
            return y

        @staticmethod
        def backward(ctx: Any, g: "torch.Tensor") -> "torch.Tensor":
            (y,) = ctx.saved_tensors
            return torch.ops.aten.tanh_backward(g, y)

    def tanh(x: "torch.Tensor") -> "torch.Tensor":
        if x.numel() < SMALL:  # one decision's rows: torch's own tanh has less overhead
            return torch.tanh(x)
        if torch.is_grad_enabled() and x.requires_grad:
            return _TanhFn.apply(x)
        return torch.sigmoid(x * 2.0).mul_(2.0).sub_(1.0)

    class Tanh(nn.Module):
        def forward(self, x: "torch.Tensor") -> "torch.Tensor":
            return tanh(x)

    def mlp(sizes: list[int], last_gain: float) -> nn.Sequential:
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            lin = nn.Linear(a, b)
            nn.init.orthogonal_(lin.weight, last_gain if i == len(sizes) - 2 else math.sqrt(2.0))
            nn.init.zeros_(lin.bias)
            layers += [lin, Tanh()]
        return nn.Sequential(*layers[:-1])

    class Head(nn.Module):
        """``MLP([h_n, context])`` with the first layer split: the context's part is computed once
        per env step and broadcast over the nodes (the same function as a concatenation, N times cheaper)."""

        def __init__(self, hidden: int, context: int, gain: float):
            super().__init__()
            self.own = nn.Linear(hidden, hidden)
            self.ctx = nn.Linear(context, hidden, bias=False) if context else None
            for lin in (self.own, self.ctx):
                if lin is not None:
                    nn.init.orthogonal_(lin.weight, math.sqrt(2.0))
            nn.init.zeros_(self.own.bias)
            self.out = nn.Linear(hidden, 1)
            nn.init.orthogonal_(self.out.weight, gain)
            nn.init.zeros_(self.out.bias)

        def forward(self, h: "torch.Tensor", pooled: "torch.Tensor | None") -> "torch.Tensor":
            z = self.own(h)
            if self.ctx is not None:
                z = z + self.ctx(pooled).unsqueeze(-2)
            return self.out(tanh(z)).squeeze(-1)

    class PowerNet(nn.Module):
        """Per-node actor-critic shared over node rows; ``forward(rows (..., N, F))`` ->
        (action mean (..., N), value (..., N))."""

        def __init__(self, row_size: int, kind: str, hidden: int = 64, log_std_init: float = -1.5):
            super().__init__()
            if kind not in KINDS:
                raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")
            self.kind, self.hidden = kind, hidden
            self.encoder = mlp([row_size, hidden, hidden], 1.0)
            self.skip = nn.Linear(row_size, 1, bias=False)  # a linear path from the row to the mean, from zero
            nn.init.zeros_(self.skip.weight)
            self.actor = Head(hidden, 2 * hidden if kind == "central" else 0, 0.01)
            self.critic = Head(hidden, 2 * hidden, 1.0)
            self.log_std = nn.Parameter(torch.full((), float(log_std_init)))

        @staticmethod
        def pool(e: "torch.Tensor", h: "torch.Tensor") -> "torch.Tensor":
            """(..., 2h): the mean of h_n = tanh(e_n) and the log-sum-exp of e_n over the nodes, minus log N."""
            return torch.cat([h.mean(dim=-2), torch.logsumexp(e, dim=-2) - math.log(e.shape[-2])], dim=-1)

        def act_mean(self, rows: "torch.Tensor") -> "torch.Tensor":
            """The action mean only (what a decision needs)."""
            e = self.encoder(rows)
            h = tanh(e)
            return self.actor(h, self.pool(e, h) if self.kind == "central" else None) + self.skip(rows).squeeze(-1)

        def forward(self, rows: "torch.Tensor") -> tuple["torch.Tensor", "torch.Tensor"]:
            e = self.encoder(rows)
            h = tanh(e)
            pooled = self.pool(e, h)
            mean = self.actor(h, pooled if self.kind == "central" else None) + self.skip(rows).squeeze(-1)
            return mean, self.critic(h, pooled)

    return PowerNet


def make_net(row_size: int, kind: str, hidden: int = 64, log_std_init: float = -1.5):
    """A fresh :class:`PowerNet` (torch imported here, on demand)."""
    return _torch_module()(row_size, kind, hidden, log_std_init)
