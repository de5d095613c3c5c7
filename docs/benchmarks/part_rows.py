"""What one lane's part of a minibatch costs as its rows grow: a PPO part (actor and critic forward,
losses, backward) of the default recipe on one torch thread, after a real rollout, at 256 to 4,096
rows per member (docs/engineering.md, "Lanes in processes"). Run it twice: the machine's speed drifts.

    python docs/benchmarks/part_rows.py
"""
import time

import torch

from ab_setup import batch_after_rollout  # beside this script (docs/benchmarks)
from tirelay.train.config import TrainConfig

torch.set_num_threads(1)
tc = TrainConfig.from_dict({"algo": "mappo", "seeds": 1})
learner, batch, perm_a, perm_c = batch_after_rollout(tc)
rows = perm_c.shape[1] // tc.minibatches
cnt = torch.full((perm_a.shape[0],), float(rows))
for m in (rows // 16, rows // 8, rows // 4, rows // 2, rows):
    def part() -> None:
        learner._part_grads(batch, perm_a[:, :m], perm_c[:, :m], cnt, rows, True)

    for _ in range(3):
        part()
    t0 = time.perf_counter()
    for _ in range(10):
        part()
    ms = (time.perf_counter() - t0) / 10 * 1e3
    print(f"{m:5d} rows: {ms:6.2f} ms ({ms / m * 1e3:.2f} us a row)")
