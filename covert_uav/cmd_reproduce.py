"""``covert-uav reproduce``: the paper's Figs. 5a, 5b, 5c and 6 (:mod:`covert_uav.reproduce`)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    rep = subparsers.add_parser(
        "reproduce",
        help="the paper's Figs. 5a, 5b, 5c and 6, with a line per figure against the paper's claim",
        description=(
            "Fig. 5a: received power at the UAVs over time against P_det under P2' uniform power with oracle "
            "(and gkae, when its model loads) forecasts. Fig. 5b: mean optimal uniform power against N for "
            "SNR targets 5, 10, 15 dB. Fig. 5c: the same against C. Fig. 6: topologies at N = 10 and 25 with "
            "C = 5 after the optimal uniform power. Writes PNGs and results.json to a new folder "
            "outputs/reproduce/<UTC time> (or --out)."
        ),
    )
    rep.add_argument("--out", default=None, help="folder for the figures; None: a new outputs/reproduce/<UTC time>")
    rep.add_argument("--json", default=None, help="also write results.json to this path")
    rep.add_argument("--seed", type=int, default=0, help="base seed")
    rep.add_argument("--episodes", type=int, default=5, help="Fig. 5a: episodes of --steps steps")
    rep.add_argument("--steps", type=int, default=400, help="Fig. 5a: steps per episode")
    rep.add_argument("--layouts", type=int, default=40,
                     help="Figs. 5b, 5c, 6: random node layouts per point, 80 fading draws each")
    rep.add_argument("--quick", action="store_true",
                     help="a tiny run: 1 episode of 80 steps, 4 layouts (overrides the three above)")
    rep.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from . import reproduce
    from .outputs import run_folder, write_json

    if args.quick:
        episodes, steps, layouts = 1, 80, 4
    else:
        episodes, steps, layouts = args.episodes, args.steps, args.layouts
    out = run_folder("reproduce", args.out, tag="quick" if args.quick else "")
    results = reproduce.run(out, seed=args.seed, episodes=episodes, steps=steps, layouts=layouts)
    for line in reproduce.claims(results):
        print(line)
    written = [write_json(results, out / "results.json")]
    if args.json:
        written.append(write_json(results, args.json))
    print(f"wrote the figures to {out}; " + ", ".join(str(p) for p in written))
    return 0
