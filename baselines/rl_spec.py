"""What one PPO training run is (:class:`TrainSpec`), with no training library imported:
the CLI builds its help from these defaults at start-up (:mod:`baselines.rl_training`
trains one)."""

from __future__ import annotations

from dataclasses import dataclass

from covert_env.config import make_config
from covert_env.validation import check_choice, check_integer, check_positive

KINDS = ("central", "shared")


@dataclass(frozen=True)
class TrainSpec:
    """One training run. Steps count scenario steps (all N nodes act in one)."""

    preset: str = "hard_flocking"
    predictor: str = "gkae"
    kind: str = "central"
    env_steps: int = 400_000
    seed: int = 0
    n_envs: int = 8  # K environments
    n_steps: int = 80  # steps per environment per rollout
    episode_steps: int = 800
    batch_size: int = 2000  # node rows per minibatch
    n_epochs: int = 4
    learning_rate: float = 1e-3
    log_std_init: float = -0.7
    initial_bias: float = 1.0  # network output at start: every node kept (u > 0) with high probability
    fixed_log_std: bool = True  # exploration of the gate never collapses (see train())
    net_arch: tuple[int, ...] = (64, 64)
    detection_weight: float = 2.0
    checkpoint_every: int = 1  # episodes between checkpoints

    def validate(self) -> "TrainSpec":
        check_choice("kind", self.kind, KINDS)
        for name in ("env_steps", "n_envs", "n_steps", "episode_steps", "batch_size", "n_epochs", "checkpoint_every"):
            check_integer(name, getattr(self, name), minimum=1)
        check_integer("seed", self.seed, minimum=0)
        check_positive("learning_rate", self.learning_rate)
        check_positive("detection_weight", self.detection_weight)
        if self.episode_steps % self.n_steps:
            raise ValueError(
                f"episode_steps={self.episode_steps} must be a multiple of n_steps={self.n_steps}: "
                f"checkpoints are taken at episode boundaries"
            )
        make_config(self.preset)  # names the preset if unknown
        return self

    @property
    def episode_env_steps(self) -> int:
        return self.episode_steps * self.n_envs
