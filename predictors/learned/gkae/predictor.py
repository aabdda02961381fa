"""The GKAE and KAE behind the Predictor interface, and the graph-off ablation."""

from __future__ import annotations

from typing import Any

from covert_env.validation import check_nonnegative

from predictors.learned.base import LearnedPredictor
from predictors.learned.gkae.config import GKAEConfig
from predictors.learned.gkae.network import KoopmanNet


class KoopmanPredictor(LearnedPredictor):
    """A trained :class:`KoopmanNet`; ``neighbour_distance_m`` overrides the model's graph distance D."""

    config_class = GKAEConfig
    net_class = KoopmanNet
    model_kind = ""

    def __init__(self, net: KoopmanNet | None = None, neighbour_distance_m: float | None = None, info: dict[str, Any] | None = None):
        if net is None:
            net = self.new_net(GKAEConfig(model=self.model_kind), seed=0)
        if net.config.model != self.model_kind:
            raise ValueError(f"{type(self).__name__} needs a model='{self.model_kind}' network, got model={net.config.model!r}")
        super().__init__(net, info=info)
        d = net.config.neighbour_distance_m if neighbour_distance_m is None else neighbour_distance_m
        self.neighbour_distance_m = check_nonnegative("neighbour_distance_m", d, maximum=1e7, unit="m")
        if self.neighbour_distance_m != self.net.neighbour_distance_m:
            # a private copy of the net's distance: predictors sharing one net keep their own D
            self.net = KoopmanNet(net.config)
            self.net.load_state_dict(net.state_dict())
            self.net.eval()
            self.net.neighbour_distance_m = self.neighbour_distance_m

    @classmethod
    def untrained(cls, config: GKAEConfig | None = None, seed: int = 0, **options: Any) -> "KoopmanPredictor":
        return cls(cls.new_net(config or GKAEConfig(model=cls.model_kind), seed), **options)

    def __repr__(self) -> str:
        c = self.config
        return (f"{type(self).__name__}(koopman={c.koopman!r}, koopman_dim={c.koopman_dim}, "
                f"neighbour_distance_m={self.neighbour_distance_m})")


class GKAEPredictor(KoopmanPredictor):
    """The GKAE: gated graph encoder + Koopman autoencoder, correcting a constant-turn forecast."""

    name = "gkae"
    model_kind = "gkae"


class GKAENoGraph(GKAEPredictor):
    """Ablation: the shipped GKAE with its graph switched off (``neighbour_distance_m=0``)."""

    name = "gkae_nograph"
    kind = "gkae"

    def __init__(self, net: KoopmanNet | None = None, neighbour_distance_m: float | None = 0.0, info: dict[str, Any] | None = None):
        super().__init__(net, neighbour_distance_m=0.0 if neighbour_distance_m is None else neighbour_distance_m, info=info)


class KAEPredictor(KoopmanPredictor):
    """Ablation: the same Koopman autoencoder with a per-UAV encoder instead of the graph."""

    name = "kae"
    model_kind = "kae"
