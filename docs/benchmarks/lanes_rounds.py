"""Interleaved rounds of whole training iterations: an old checkout on one torch thread, and this
checkout with MAPPO's two update lanes on threads and in processes (docs/engineering.md, "Lanes in
processes"). Each round runs every setting once in each configuration, each in a fresh process;
the machine's speed drifts, so only a round's own ratios compare:

    python docs/benchmarks/lanes_rounds.py /path/to/2d57933-checkout 6 results.csv            # ~15 minutes
    python docs/benchmarks/lanes_rounds.py /path/to/2d57933-checkout 4 more.csv mappo-1024 mixgreedy
    python docs/benchmarks/lanes_rounds.py --table results.csv more.csv                       # the table again

Settings as in speed_rounds.py: mappo, mixgreedy (defaults), mappo-1024, mixgreedy-1024 (1024
worlds x 64 steps x 5 epochs x 4 minibatches). Run it from a directory outside both checkouts
(e.g. /tmp), with the old checkout prepared as speed_rounds.py says.
"""
import statistics

from speed_rounds import SETTINGS as ALL_SETTINGS, read_rounds, rounds_main  # beside this script (docs/benchmarks)

SETTINGS = {k: v for k, v in ALL_SETTINGS.items() if k.startswith(("mappo", "mixgreedy"))}
# configuration: (old checkout?, threads, extra train fields)
CONFIGS = {"old": (True, 1, []), "threads": (False, 2, ["lanes_in=threads"]), "processes": (False, 2, [])}


def table(paths: list[str]) -> None:
    by = read_rounds(paths, "config", CONFIGS)

    def ratios(vs: list[dict], a: str, b: str) -> str:
        r = [v[a] / v[b] for v in vs]
        return f"{statistics.median(r):.2f}x ({min(r):.2f}-{max(r):.2f})"

    print("| learner, setting | rounds | old, 1 thread | lanes on threads | lanes in processes | threads / old "
          "| processes / old | processes / threads |")
    print("|---|---|---|---|---|---|---|---|")
    for setting in [s for s in SETTINGS if s in by]:
        vs = by[setting]
        med = {c: statistics.median(v[c] for v in vs) for c in CONFIGS}
        print(f"| {setting} | {len(vs)} | {med['old']:,.0f} | {med['threads']:,.0f} | {med['processes']:,.0f} | "
              f"{ratios(vs, 'threads', 'old')} | {ratios(vs, 'processes', 'old')} | "
              f"{ratios(vs, 'processes', 'threads')} |")


if __name__ == "__main__":
    rounds_main(SETTINGS, CONFIGS, "config", table)
