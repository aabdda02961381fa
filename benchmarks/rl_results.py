"""Every shipped RL policy against the closed form and the covertness-first MILP,
on its own preset, the same seeds for all: a markdown table and a JSON file.

    python benchmarks/rl_results.py --seeds 8 --steps 800 --json outputs/rl_results.json

Rows: each ``baselines/models/ppo_*.zip`` with the predictor it was trained
with; per preset ``per_node`` and ``covert_first`` with GKAE forecasts.
Training budget columns come from each policy's metadata.
"""

from __future__ import annotations

import argparse
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Args:
    seeds: int = 8
    steps: int = 800
    presets: str = ""  # comma-separated; empty: every preset with a shipped policy
    json: str = ""


def main(args: Args) -> list[dict]:
    import torch

    import baselines
    from covert_uav.evaluation import run_episodes
    from baselines.rl_policy import MODELS_DIR
    from covert_uav.cmd_rl import load_controller

    torch.set_num_threads(1)
    seeds = list(range(1000, 1000 + args.seeds))
    files = sorted(MODELS_DIR.glob("ppo_*.zip"))
    metas = {p: json.loads(zipfile.ZipFile(p).read("data"))["covert_rl"] for p in files}
    wanted = [p for p in args.presets.split(",") if p] or sorted({m["preset"] for m in metas.values()})
    rows = []
    for preset in wanted:
        for path, meta in metas.items():
            if meta["preset"] != preset:
                continue
            controller = load_controller(str(path), preset, None)
            r = run_episodes(controller, preset, seeds, args.steps, predictor=meta["predictor"]).metrics.as_dict()
            rows.append({"preset": preset, "controller": controller.name, "predictor": meta["predictor"],
                         "file": path.name, "train_env_steps": meta.get("env_steps_done"),
                         "train_wall_s": meta.get("wall_s"), **r})
        for name in ("per_node", "covert_first"):
            r = run_episodes(baselines.get(name, preset), preset, seeds, args.steps, predictor="gkae").metrics.as_dict()
            rows.append({"preset": preset, "controller": name, "predictor": "gkae", "file": "", **r})
    print(f"seeds {seeds[0]}..{seeds[-1]}, {args.steps} steps each\n")
    print("| preset | controller | predictor | detected | link satisfaction | mean power mW | decision ms | trained (env steps, wall s) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        budget = f"{r['train_env_steps']}, {r['train_wall_s']}" if r.get("train_env_steps") else ""
        print(f"| {r['preset']} | {r['controller']} | {r['predictor']} | {r['detection_rate']:.2%} | "
              f"{r['link_satisfaction']:.2%} | {r['mean_power_mw']:.3f} | {r['decision_ms_median']:.3f} | {budget} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"seeds": seeds, "steps": args.steps, "rows": rows}, indent=2))
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
