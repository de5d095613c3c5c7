"""Where MAPPO's update on two lane processes split by rows (`lane_split = "rows"`) spends a minibatch
(docs/engineering.md, "The tanh through the sigmoid", the issue's standing): main's own part, its wait for
the worker's part, the rest of the minibatch gradient (rows into the shared block, the sum of the
parts), then the per-member clip of both groups, the Adam step and publishing the parameters; and the
update's once-per-iteration training batch. Medians over 12 updates of the default recipe (or of
`field=value` changes), timed by wrapping the learner's own methods:

    python docs/benchmarks/update_timeline.py
    python docs/benchmarks/update_timeline.py worlds=1024 rollout_steps=64 minibatches=4
"""
import statistics
import sys
import time

from tirelay import RelayConfig
from tirelay.train.algos import make_learner
from tirelay.train.config import TrainConfig
from tirelay.train.runner import thread_plan

fields = {key: int(value) for key, value in (arg.split("=") for arg in sys.argv[1:])}
tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1, "threads": 2, "lane_split": "rows", **fields})
_, lanes = thread_plan(tc)
learner = make_learner(RelayConfig(), tc, lanes=lanes)
if learner._workers is None:
    sys.exit("no lane processes at these settings (fewer than 16 worlds per replica per lane)")
records: list[dict[str, float]] = []  # one a minibatch, and one before each update's first
batch_ms: list[float] = []


def timed(name: str, fn):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        ms = (time.perf_counter() - t0) * 1e3
        if name == "training batch":
            batch_ms.append(ms)
        elif records:
            records[-1][name] = records[-1].get(name, 0.0) + ms
        return out
    return wrapper


def minibatch(fn):
    def wrapper(*args, **kwargs):
        records.append({})
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        records[-1]["minibatch gradient"] = (time.perf_counter() - t0) * 1e3
        return out
    return wrapper


learner.iterate()  # warm-up
for name, owner, attr in (("main's part", learner, "_part_grads"), ("wait for the worker", learner, "_lane_result"),
                          ("training batch", learner, "_training_batch"), ("publish", learner, "_publish_params"),
                          ("clip", learner.opt, "clip_group"), ("Adam step", learner.opt, "step")):
    setattr(owner, attr, timed(name, getattr(owner, attr)))
learner._minibatch_grads = minibatch(learner._minibatch_grads)
updates = []
for _ in range(12):
    records.append({})  # the rollout's publish of the parameters lands here, not in a minibatch
    learner.collect()
    t0 = time.perf_counter()
    learner.update()
    updates.append((time.perf_counter() - t0) * 1e3)
learner.close()
mbs = [r for r in records if "minibatch gradient" in r]
per_update = len(mbs) // len(updates)


def med(f) -> float:
    return statistics.median(f(r) for r in mbs)


def rows_and_sum(r: dict) -> float:  # the minibatch gradient but for the two parts
    return r["minibatch gradient"] - r["main's part"] - r["wait for the worker"]


def after_grads(r: dict) -> float:
    return r["clip"] + r["Adam step"] + r["publish"]


part, wait = med(lambda r: r["main's part"]), med(lambda r: r["wait for the worker"])
rest, after = med(rows_and_sum), med(after_grads)
serial = med(lambda r: rows_and_sum(r) + after_grads(r))
update = statistics.median(updates)
print(f"an update: {update:.1f} ms, {per_update} minibatches; its training batch {statistics.median(batch_ms):.1f} ms")
print(f"a minibatch (medians of {len(mbs)}): main's part {part:.2f} ms, waiting for the worker's {wait:.2f}, rows into "
      f"the block and the sum {rest:.2f}; then clip (both groups), Adam step and publish {after:.2f}")
print(f"serial work while the worker waits, a minibatch: {serial:.2f} ms, {per_update * serial / update:.0%} of the "
      f"update")
