"""MAPPO's lane processes split by member against split by rows (docs/engineering.md, "Lanes by member"):
two learners of the same recipe on two lane processes each, one with `lane_split = "members"` (the
default) and one with "rows", their updates alternated in one sitting (each after its own rollout and
a 10 ms pause, so that neither's lanes are still busy when the other's start); medians over the
updates after the first two rounds. Extra `field=value` arguments change the recipe:

    python docs/benchmarks/member_lanes.py
    python docs/benchmarks/member_lanes.py worlds=1024 rollout_steps=64 minibatches=4
    python docs/benchmarks/member_lanes.py algo=mixgreedy
"""
import statistics
import sys
import time

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.runner import thread_plan

ROUNDS = 16
fields = {key: (int(value) if value.isdigit() else value) for key, value in (arg.split("=") for arg in sys.argv[1:])}
tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1, "threads": 2, **fields})
_, lanes = thread_plan(tc)
learners = {split: make_learner(RelayConfig(), tc.replace(lane_split=split), lanes=lanes)
            for split in ("members", "rows")}
if learners["members"].member_ranges is None:
    sys.exit("these settings split rows either way (member_lanes.member_split)")
times: dict[str, list[float]] = {split: [] for split in learners}
try:
    for r in range(ROUNDS):
        for split, learner in (learners.items() if r % 2 else reversed(learners.items())):
            learner.collect()
            time.sleep(0.01)
            t0 = time.perf_counter()
            learner.update()
            if r >= 2:
                times[split].append(time.perf_counter() - t0)
finally:
    for learner in learners.values():
        learner.close()
med = {split: 1e3 * statistics.median(v) for split, v in times.items()}
print(f"{tc.algo}, members {learners['members'].member_ranges}: an update split by rows {med['rows']:.1f} ms, "
      f"by members {med['members']:.1f} ms (medians of {ROUNDS - 2}); "
      f"rows / members {med['rows'] / med['members']:.3f}")
