"""Every shipped RL policy against the closed form and the covertness-first MILP, on its own
preset, the same seeds for all, with intervals: a markdown table and a JSON file.

    python benchmarks/rl_results.py --episodes 16 --steps 400 --json docs/results/rl_results.json

Rows: each ``baselines/models/ppo_*.zip`` (the gates ``rl_gate``, ``rl_gate_shared``) and
``rl_power*.pt`` (the plain power policies) with the predictor it was trained with; per
preset ``per_node`` and ``covert_first`` with GKAE forecasts. Episode e uses env seed
``seed + e`` (the defaults are the benchmark's ``preset_*`` tasks: 16 episodes of 400 steps
from seed 0). Each metric is pooled over every step with its 95% episode-bootstrap interval
(:mod:`covert_uav.stats`; one resampling of the episodes for every row of a preset), and
``vs cf`` is the paired difference to ``covert_first`` with GKAE on the same resampled
episodes. Training budget columns come from each file's metadata (a policy trained on from another
file: the whole chain's env steps and CPU seconds).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Args:
    episodes: int = 16
    steps: int = 400
    seed: int = 0
    presets: str = ""  # comma-separated; empty: every preset with a shipped policy
    files: str = ""  # comma-separated file names under baselines/models; empty: all
    json: str = ""


def _meta(path: Path) -> dict:
    import zipfile

    if path.suffix == ".pt":
        return json.loads(path.with_suffix(".json").read_text())
    return json.loads(zipfile.ZipFile(path).read("data"))["covert_rl"]


def main(args: Args) -> list[dict]:
    import torch

    import baselines
    from baselines.rl_policy import MODELS_DIR
    from covert_uav import stats
    from covert_uav.cmd_rl import load_controller
    from covert_uav.evaluation import run_episodes

    torch.set_num_threads(1)
    seeds = [args.seed + e for e in range(args.episodes)]
    files = sorted(MODELS_DIR.glob("ppo_*.zip")) + sorted(MODELS_DIR.glob("rl_power*.pt"))
    if args.files:
        files = [MODELS_DIR / name for name in args.files.split(",") if name]
    metas = {p: _meta(p) for p in files}
    wanted = [p for p in args.presets.split(",") if p] or sorted({m["preset"] for m in metas.values()})
    rows = []
    for preset in wanted:
        runs = []
        for name in ("covert_first", "per_node"):
            runs.append(({"controller": name, "predictor": "gkae", "file": ""},
                         run_episodes(baselines.get(name, preset), preset, seeds, args.steps, predictor="gkae")))
        for path, meta in metas.items():
            if meta["preset"] == preset:
                controller = load_controller(str(path), preset, None)
                runs.append(({"controller": controller.name, "predictor": meta["predictor"], "file": path.name,
                              "train_env_steps": meta.get("total_env_steps", meta.get("env_steps", meta.get("env_steps_done"))),
                              "train_wall_s": meta.get("wall_s"), "train_cpu_s": meta.get("total_cpu_s", meta.get("cpu_s"))},
                             run_episodes(controller, preset, seeds, args.steps, predictor=meta["predictor"])))
        idx = stats.resample_indices(len(seeds), np.random.default_rng(args.seed))
        estimates = [stats.metric_intervals(result, idx) for _, result in runs]
        for (info, result), est in zip(runs, estimates):
            row = {"preset": preset, **info, **result.metrics.as_dict()}
            for key in ("detection_rate", "link_satisfaction", "mean_reward"):
                diff = stats.difference(est[key], estimates[0][key])
                row[f"{key}_ci"] = (est[key].low, est[key].high)
                row[f"{key}_vs_cf"] = diff.value
                row[f"{key}_vs_cf_ci"] = (diff.low, diff.high)
            rows.append(row)
            print(f"{preset} {info['controller']} {info['file']}: detected {row['detection_rate']:.2%}, "
                  f"links {row['link_satisfaction']:.2%}", flush=True)
    pct = lambda x: f"{100 * x:.1f}"
    ci = lambda lo_hi: f"[{pct(lo_hi[0])}, {pct(lo_hi[1])}]"
    print(f"\nseeds {seeds[0]}..{seeds[-1]}, {args.steps} steps each; mean over episodes [95% bootstrap interval]; "
          "vs cf: paired difference to covert_first+gkae, percentage points\n")
    print("| preset | controller | predictor | detected % | vs cf | links >= C % | vs cf | decision ms | "
          "trained (env steps, CPU s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        budget = f"{r['train_env_steps']}, {r.get('train_cpu_s') or r.get('train_wall_s')}" if r.get("train_env_steps") else ""
        print(f"| {r['preset']} | {r['controller']} | {r['predictor']} | {pct(r['detection_rate'])} "
              f"{ci(r['detection_rate_ci'])} | {pct(r['detection_rate_vs_cf'])} {ci(r['detection_rate_vs_cf_ci'])} | "
              f"{pct(r['link_satisfaction'])} {ci(r['link_satisfaction_ci'])} | {pct(r['link_satisfaction_vs_cf'])} "
              f"{ci(r['link_satisfaction_vs_cf_ci'])} | {r['decision_ms_median']:.2f} | {budget} |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"seeds": seeds, "steps": args.steps, "rows": rows}, indent=2))
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for name, default in Args().__dict__.items():
        p.add_argument("--" + name.replace("_", "-"), type=type(default), default=default)
    main(Args(**vars(p.parse_args())))
