"""Would MAPPO's lanes do better split by member than by rows? (docs/training.md, "Next: lanes by
member".) Today each lane process computes every member's gradient on half of a minibatch's rows, and
main then sums the two parts, clips and steps every member while the worker waits. A member is one
actor or critic of the population, and every term of the update (loss, per-member clip, Adam) keeps
to its own member, so a lane could take half the members on every row and clip and step them itself.

Two measurements in one process on one torch thread, the default recipe, the eager path that lane
processes run (medians of 30, alternated):
1. a row part (half of a minibatch's rows, every member) against a whole minibatch (every row, every
   member): a member lane's part would be the whole minibatch's ops on half its members;
2. one minibatch's clip of both groups and Adam step, back to back with the previous one ("warm") and
   right after a part ("after a part"), as the update meets it.

    python docs/examples/member_lanes.py
"""
import statistics
import time

import torch

from ab_setup import batch_after_rollout  # beside this script (docs/examples)
from tirelay.train.allocator import keep_freed_memory
from tirelay.train.config import TrainConfig

torch.set_num_threads(1)
keep_freed_memory()
tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1})
learner, batch, perm_a, perm_c = batch_after_rollout(tc)
learner.processes = True  # the forward as lane processes run it (no TorchScript)
rows = perm_c.shape[1] // tc.minibatches  # a minibatch's rows per member
cnt = torch.full((perm_a.shape[0],), float(rows))


def part(m: int) -> list[torch.Tensor]:
    """Every member's gradient on the minibatch's first m rows (means over the whole minibatch)."""
    return learner._part_grads(batch, perm_a[:, :m], perm_c[:, :m], cnt, rows, True)[0]


def clip_and_step() -> None:
    learner.opt.clip_group(0, tc.max_grad_norm)
    learner.opt.clip_group(1, tc.max_grad_norm)
    learner.opt.step()


def give(grads: list[torch.Tensor]) -> None:
    for p, view, g in zip(learner._params, learner.opt.grad_views(0) + learner.opt.grad_views(1), grads):
        p.grad = view.copy_(g)


def ms(f) -> float:
    t0 = time.perf_counter()
    f()
    return (time.perf_counter() - t0) * 1e3


grads = part(rows)
give(grads)
clip_and_step()
times: dict[str, list[float]] = {"row part": [], "whole minibatch": [], "warm": [], "after a part": []}
for _ in range(30):
    part(rows // 2)
    times["row part"].append(ms(lambda: part(rows // 2)))
    times["whole minibatch"].append(ms(lambda: part(rows)))
    give(grads)
    times["after a part"].append(ms(clip_and_step))
    give(grads)
    times["warm"].append(ms(clip_and_step))
med = {k: statistics.median(v) for k, v in times.items()}
print(f"a row part ({rows // 2} rows, every member) {med['row part']:.2f} ms; a whole minibatch ({rows} rows) "
      f"{med['whole minibatch']:.2f} ms, half of it {med['whole minibatch'] / 2:.2f} ms")
print(f"clip of both groups and the Adam step: warm {med['warm']:.2f} ms, right after a part "
      f"{med['after a part']:.2f} ms")
