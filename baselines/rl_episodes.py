"""The learned controllers' evaluation: :func:`covert_uav.evaluation.run_episodes` on a preset.

Controllers with ``acts_on = "parallel"`` run on the PettingZoo env, all
others on the central env; the same seeds give the same scenarios to both.
"""

from __future__ import annotations

from typing import Any


def evaluate(controller: Any, preset: str, predictor: str, seeds: list[int], steps: int) -> dict[str, Any]:
    """The metrics of :func:`covert_uav.evaluation.run_episodes` as a dict."""
    from covert_env.config import make_config
    from covert_uav.evaluation import run_episodes

    return run_episodes(controller, make_config(preset), seeds, steps, predictor=predictor).metrics.as_dict()
