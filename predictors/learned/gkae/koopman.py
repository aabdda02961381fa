"""Koopman operators K, stable by construction, and their closed-form rollout.

Both variants are block diagonal in b/2 damped rotations,
K = diag(r_i R(omega_i)) with r_i = exp(mu_i), mu_i = -softplus(.) <= 0, so
every eigenvalue has |lambda| <= 1 and K^k g stays bounded for any k: long
forecasts stay finite (issue 8). A general stable K would be Q diag(...) Q^-1;
Q is absorbed by the encoder's last layer and the decoder, so it is left out.
K^k has the closed form diag(r_i^k R(k omega_i)).

``FixedKoopman``
    one learned K for every UAV and window (mu_i, omega_i parameters).
``AuxiliaryKoopman``
    mu_i, omega_i from an auxiliary network on g(0) (Lusch, Kutz & Brunton
    2018), held for one rollout.

With the linear decoder C (:mod:`predictors.learned.gkae.network`), the anchored
correction at step k is C (K^k - I) g(0): for the fixed K,
:meth:`FixedKoopman.propagator` lays that out for all k as one (b, 2 horizon)
matrix, so inference is a single product.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

#: initial decay: r = exp(-softplus(INIT_DECAY_LOGIT)) is about 0.999 per step
INIT_DECAY_LOGIT = -7.0
#: initial rotation rates of the blocks, rad/step
INIT_OMEGA = (0.002, 0.06)


def _init_omega(half: int) -> torch.Tensor:
    return torch.tensor(np.linspace(INIT_OMEGA[0], INIT_OMEGA[1], half), dtype=torch.float32)


def rotate_blocks(g0: torch.Tensor, mu: torch.Tensor, omega: torch.Tensor, horizon: int) -> torch.Tensor:
    """K^k g(0) for k = 1..horizon: g0 (N, b), mu and omega (N or 1, b/2) -> (N, horizon, b)."""
    k = torch.arange(1, horizon + 1, dtype=g0.dtype)[None, :, None]
    scale = torch.exp(k * mu[:, None])
    c, s = torch.cos(k * omega[:, None]), torch.sin(k * omega[:, None])
    x, y = g0[:, None, 0::2], g0[:, None, 1::2]
    return torch.stack([scale * (c * x - s * y), scale * (s * x + c * y)], -1).reshape(g0.shape[0], horizon, -1)


def block_matrix(mu: torch.Tensor, omega: torch.Tensor) -> torch.Tensor:
    """The one-step K, (..., b, b), from mu and omega (..., b/2)."""
    r = torch.exp(mu)
    c, s = r * torch.cos(omega), r * torch.sin(omega)
    half = mu.shape[-1]
    K = torch.zeros(mu.shape[:-1] + (2 * half, 2 * half), dtype=mu.dtype)
    i = torch.arange(half)
    K[..., 2 * i, 2 * i], K[..., 2 * i, 2 * i + 1] = c, -s
    K[..., 2 * i + 1, 2 * i], K[..., 2 * i + 1, 2 * i + 1] = s, c
    return K


class FixedKoopman(nn.Module):
    """One learned K = diag(r_i R(omega_i)), |r_i| <= 1."""

    def __init__(self, dim: int, encoder_hidden: int):
        super().__init__()
        self.decay_logit = nn.Parameter(torch.full((dim // 2,), INIT_DECAY_LOGIT))
        self.omega = nn.Parameter(_init_omega(dim // 2))

    def reset_parameters(self, generator: torch.Generator) -> None:
        with torch.no_grad():
            self.decay_logit.fill_(INIT_DECAY_LOGIT)
            self.omega.copy_(_init_omega(len(self.omega)))

    def eigen(self, g0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, omega), each (1, b/2)."""
        return -nn.functional.softplus(self.decay_logit)[None], self.omega[None]

    def matrix(self, g0: torch.Tensor) -> torch.Tensor:
        mu, om = self.eigen(g0)
        return block_matrix(mu[0], om[0])

    def propagator(self, decoder: torch.Tensor, horizon: int) -> torch.Tensor:
        """(b, 2 horizon): column block k holds (C (K^k - I))^T, so corrections = g0 @ this."""
        b = decoder.shape[1]
        eye = torch.eye(b, dtype=decoder.dtype)
        mu, om = self.eigen(eye)
        powers = rotate_blocks(eye, mu.expand(b, -1), om.expand(b, -1), horizon)  # (b, horizon, b): row j = K^k e_j
        cols = powers @ decoder.T - (eye @ decoder.T)[:, None]  # (b, horizon, 2)
        return cols.reshape(b, 2 * horizon)

    def corrections(self, g0: torch.Tensor, decoder: torch.Tensor, horizon: int) -> torch.Tensor:
        """C (K^k - I) g(0), (N, horizon, 2)."""
        return (g0 @ self.propagator(decoder, horizon)).reshape(len(g0), horizon, 2)

    def numpy_corrections(self, g0: np.ndarray, cache: dict, decoder: torch.Tensor, horizon: int) -> np.ndarray:
        if cache.get("horizon") != horizon:
            with torch.no_grad():
                cache["propagator"] = self.propagator(decoder, horizon).numpy()
            cache["horizon"] = horizon
        return (g0 @ cache["propagator"]).reshape(len(g0), horizon, 2)


class AuxiliaryKoopman(nn.Module):
    """K's eigenvalues from an auxiliary network on g(0): mu = -softplus(.), omega free."""

    def __init__(self, dim: int, encoder_hidden: int):
        super().__init__()
        self.l1 = nn.Linear(dim, encoder_hidden)
        self.l2 = nn.Linear(encoder_hidden, dim)

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Start near the fixed variant's initial K: slow decay, rates spread over INIT_OMEGA."""
        half = self.l2.out_features // 2
        with torch.no_grad():
            self.l2.weight.mul_(0.01)
            self.l2.bias[:half] = INIT_DECAY_LOGIT
            self.l2.bias[half:] = _init_omega(half)

    def eigen(self, g0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raw = self.l2(torch.tanh(self.l1(g0)))
        half = raw.shape[-1] // 2
        return -nn.functional.softplus(raw[:, :half]), raw[:, half:]

    def matrix(self, g0: torch.Tensor) -> torch.Tensor:
        return block_matrix(*self.eigen(g0))

    def corrections(self, g0: torch.Tensor, decoder: torch.Tensor, horizon: int) -> torch.Tensor:
        mu, om = self.eigen(g0)
        return rotate_blocks(g0, mu, om, horizon) @ decoder.T - (g0 @ decoder.T)[:, None]

    def numpy_corrections(self, g0: np.ndarray, cache: dict, decoder: torch.Tensor, horizon: int) -> np.ndarray:
        if "w" not in cache:
            with torch.no_grad():
                cache["w"] = [(m.weight.numpy().T.copy(), m.bias.numpy().copy()) for m in (self.l1, self.l2)]
                cache["C"] = decoder.numpy().T.copy()
        (A1, a1), (A2, a2) = cache["w"]
        raw = np.tanh(g0 @ A1 + a1) @ A2 + a2
        half = raw.shape[-1] // 2
        mu, om = -np.logaddexp(0.0, raw[:, :half]), raw[:, half:]
        k = np.arange(1, horizon + 1, dtype=np.float32)[None, :, None]
        scale, c, s = np.exp(k * mu[:, None]), np.cos(k * om[:, None]), np.sin(k * om[:, None])
        x, y = g0[:, None, 0::2], g0[:, None, 1::2]
        g = np.stack([scale * (c * x - s * y), scale * (s * x + c * y)], -1).reshape(len(g0), horizon, -1)
        C = cache["C"]
        return (g @ C - (g0 @ C)[:, None]).astype(np.float32)


KOOPMAN_OPERATORS = {"fixed": FixedKoopman, "auxiliary": AuxiliaryKoopman}

__all__ = ["AuxiliaryKoopman", "FixedKoopman", "KOOPMAN_OPERATORS", "block_matrix", "rotate_blocks"]
