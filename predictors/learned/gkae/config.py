"""Settings of a GKAE / KAE: architecture and feature scaling, stored in every model file."""

from __future__ import annotations

from dataclasses import dataclass

from covert_env.validation import check_choice, check_integer, check_nonnegative, check_positive

from predictors.learned.features import check_state_features

ENCODERS = ("gkae", "kae")
KOOPMAN_KINDS = ("fixed", "auxiliary")


@dataclass(frozen=True)
class GKAEConfig:
    """Architecture and scaling of a Koopman forecaster (see :mod:`predictors.learned.gkae`)."""

    model: str = "gkae"  # "gkae": gated graph encoder; "kae": per-UAV encoder, no neighbours (ablation)
    koopman: str = "fixed"  # "fixed": one learned stable K; "auxiliary": K's eigenvalues from g(0)
    koopman_dim: int = 32  # b, dimension of the Koopman space (even: b/2 damped rotations)
    history: int = 8  # displacements per UAV in the features (track length >= history + 1)
    graph_rounds: int = 2  # rounds of gated message passing (gkae only)
    hidden: int = 48  # width of the encoder's message and node layers (latent z per UAV)
    encoder_hidden: int = 64  # width of psi's hidden layers (z -> g(0))
    neighbour_distance_m: float = 1000.0  # graph edges: UAVs within this distance (the gate learns which matter)
    position_scale_m: float = 500.0  # relative positions are divided by this
    residual_scale_m: float = 20.0  # the decoded correction is multiplied by this
    state_features: int = 0  # tracker features per UAV (predictors.learned.features.tracker_features): 0 or 5

    @property
    def kind(self) -> str:
        """The model file's kind and the trainer's name for it."""
        return self.model

    def validate(self) -> None:
        check_choice("model", self.model, ENCODERS)
        check_choice("koopman", self.koopman, KOOPMAN_KINDS)
        check_integer("koopman_dim", self.koopman_dim, minimum=2, maximum=512)
        if self.koopman_dim % 2:
            raise ValueError(f"koopman_dim must be even (b/2 rotation blocks), got {self.koopman_dim}")
        check_integer("history", self.history, minimum=2, maximum=64)
        check_integer("graph_rounds", self.graph_rounds, minimum=1, maximum=8)
        check_integer("hidden", self.hidden, minimum=1, maximum=4096)
        check_integer("encoder_hidden", self.encoder_hidden, minimum=1, maximum=4096)
        check_nonnegative("neighbour_distance_m", self.neighbour_distance_m, maximum=1e7, unit="m")
        check_positive("position_scale_m", self.position_scale_m, maximum=1e7, unit="m")
        check_positive("residual_scale_m", self.residual_scale_m, maximum=1e5, unit="m")
        check_state_features(self.state_features)
