"""What the heuristic's interference-aware power is worth (docs/calibration.md, "The heuristic under
co-channel interference").

With interference="cochannel" at 1, 2 and 3 channels (3 = one per UAV of the default world), on the
same evaluation worlds (the first episodes of `tirelay eval`'s), three heuristics that differ only in
their powers: the interference-blind link budget (`interference_aware=False`), the built-in best
response (`HeuristicPolicy`), and the same best response predicting no co-channel interferer. The
last one separates what the best response gains by knowing the reward's energy price from what it
gains by knowing its neighbours.

    python docs/benchmarks/heuristic_interference.py [--episodes 128] [--channels 1 2 3]
"""

from __future__ import annotations

import argparse

import torch

from tirelay import RelayConfig
from tirelay.policies import HeuristicPolicy
from tirelay.rollout import paired_gain
from tirelay.train.evaluate import evaluate


class NoInterferers(HeuristicPolicy):
    """The built-in best response, predicting every link as if no other UAV shared its channel."""

    def _predicted_reward(self, power, loss_ug, loss_uu, pair_scored, alive, co):
        return super()._predicted_reward(power, loss_ug, loss_uu, pair_scored, alive, torch.zeros_like(co))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=128)
    ap.add_argument("--channels", type=int, nargs="+", default=[1, 2, 3])
    args = ap.parse_args()
    print("| channels | heuristic | return | coverage | connectivity | energy (mAh) | paired gain over the blind one |"
          " over no interferer predicted |")
    print("|---|---|---|---|---|---|---|---|")
    for n_channels in args.channels:
        cfg = RelayConfig(interference="cochannel", n_channels=n_channels)
        runs = {"interference-blind": evaluate(cfg, lambda s: HeuristicPolicy(cfg, s, interference_aware=False),
                                               args.episodes),
                "best response, no interferer predicted": evaluate(cfg, lambda s: NoInterferers(cfg, s), args.episodes),
                "built-in (best response)": evaluate(cfg, lambda s: HeuristicPolicy(cfg, s), args.episodes)}
        blind, alone = runs["interference-blind"], runs["best response, no interferer predicted"]

        def gain(base, stats):
            if stats is base:
                return "-"
            g = paired_gain(base, stats)
            return f"{g['diff']:+.1f} ± {g['ci95']:.1f} ({g['pct']:+.1f}%, p = {g['p']:.1g})"

        for name, stats in runs.items():
            s = stats.summary()
            print(f"| {n_channels} | {name} | {s['return']['mean']:.1f} ± {s['return']['ci95']:.1f} | "
                  f"{s['coverage']['mean']:.3f} | {s['connectivity']['mean']:.3f} | {s['energy_mah']['mean']:.0f} | "
                  f"{gain(blind, stats)} | {gain(alone, stats) if stats is not blind else '-'} |", flush=True)


if __name__ == "__main__":
    main()
