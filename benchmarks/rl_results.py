"""Every shipped RL policy against the closed form and the covertness-first MILP, on its own
preset, the same seeds for all, with intervals: a markdown table and a JSON file.

    python benchmarks/rl_results.py --episodes 16 --steps 400 --json docs/results/rl_results.json

Rows: each ``baselines/models/ppo_*.zip`` (the gates ``rl_gate``, ``rl_gate_shared``) and
``rl_power*.pt`` (the plain power policies) with the predictor it was trained with; per
preset ``per_node`` and ``covert_first`` with GKAE forecasts. Episode e uses env seed
``seed + e`` (the benchmark's seeds). Each metric is the mean over episodes with a 95%
bootstrap interval over episodes (detections cluster in episodes, so the episode is the
unit); ``vs cf`` is the paired difference to ``covert_first`` with GKAE on the same
episodes, with its bootstrap interval. Training budget columns come from each file's metadata.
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


def bootstrap(values: np.ndarray, reps: int = 4000, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of the mean of ``values`` (one per episode)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), (reps, len(values)))
    means = values[idx].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def per_episode(result) -> dict[str, np.ndarray]:
    rec = result.records
    ep = np.asarray(rec.episode)
    out = {}
    for key, values in (("detection_rate", rec.detected), ("link_satisfaction", rec.link_satisfaction),
                        ("mean_reward", rec.reward)):
        v = np.asarray(values, dtype=float)
        out[key] = np.array([v[ep == e].mean() for e in np.unique(ep)])
    return out


def _meta(path: Path) -> dict:
    import zipfile

    if path.suffix == ".pt":
        return json.loads(path.with_suffix(".json").read_text())
    return json.loads(zipfile.ZipFile(path).read("data"))["covert_rl"]


def main(args: Args) -> list[dict]:
    import torch

    import baselines
    from baselines.rl_policy import MODELS_DIR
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
                              "train_env_steps": meta.get("env_steps", meta.get("env_steps_done")),
                              "train_wall_s": meta.get("wall_s"), "train_cpu_s": meta.get("cpu_s")},
                             run_episodes(controller, preset, seeds, args.steps, predictor=meta["predictor"])))
        reference = per_episode(runs[0][1])
        for info, result in runs:
            eps = per_episode(result)
            row = {"preset": preset, **info, **result.metrics.as_dict()}
            for key, values in eps.items():
                row[f"{key}_ci"] = bootstrap(values)
                row[f"{key}_vs_cf"] = float((values - reference[key]).mean())
                row[f"{key}_vs_cf_ci"] = bootstrap(values - reference[key])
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
