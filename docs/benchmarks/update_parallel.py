"""Ways to use both cores in MAPPO's update (docs/engineering.md, issue 14), on one minibatch of the
default recipe after a real rollout (1 seed, 3 independent actors, 4096 world-steps per minibatch).

1. The actors' and the critic's shares of a minibatch's forward + backward: the bound on running
   the two on two threads at once (the graphs share nothing).
2. The actors' forward + backward on one thread, on two intra-op threads, in 4 row chunks with
   the gradients accumulated (chunks that stay in the 2 MB L2 cache), and as two lanes, each
   thread taking half the chunks into its own gradients, summed after.

    python docs/benchmarks/update_parallel.py
"""
import time
from concurrent.futures import ThreadPoolExecutor

import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.networks.nets import take

torch.set_num_threads(1)
learner = MAPPO(RelayConfig(), TrainConfig(algo="mappo", seeds=1))
learner.collect()
with torch.no_grad():
    b = learner._training_batch()
perm_c, perm_a = learner._permutations(b.obs.shape[1], b.state.shape[1])
rows_a, rows_c = perm_a[:, : perm_a.shape[1] // 2], perm_c[:, : perm_c.shape[1] // 2]  # one of 2 minibatches
actor, critic = learner.actor, learner.critic
actor_params = list(actor.parameters())


def actor_grads(rows: torch.Tensor) -> list[torch.Tensor]:
    """Gradients of a policy-gradient surrogate over actor rows `rows` (what the update's actor part costs)."""
    logp = actor.log_prob(take(b.act, rows), actor.mean(take(b.obs, rows)))
    return list(torch.autograd.grad(-(logp * take(b.adv, rows)).sum(), actor_params))


def critic_step() -> None:
    v = critic(take(b.state, rows_c))
    ((v - take(b.ret, rows_c)) ** 2).mean(1).sum().backward()


def chunked(rows: torch.Tensor, n: int) -> list[torch.Tensor]:
    total = None
    for part in torch.tensor_split(rows, n, dim=1):
        g = actor_grads(part)
        total = g if total is None else [a + c for a, c in zip(total, g)]
    return total


pool = ThreadPoolExecutor(1)


def lanes(rows: torch.Tensor, n: int) -> list[torch.Tensor]:
    half = rows.shape[1] // 2
    other = pool.submit(chunked, rows[:, half:], n // 2)
    mine = chunked(rows[:, :half], n // 2)
    return [a + c for a, c in zip(mine, other.result())]


def median_ms(f, threads: int = 1, n: int = 15) -> float:
    torch.set_num_threads(threads)
    f()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    torch.set_num_threads(1)
    return sorted(ts)[n // 2] * 1e3


a, c = median_ms(lambda: actor_grads(rows_a)), median_ms(critic_step)
print(f"one minibatch, one thread: actors {a:.1f} ms, critic {c:.1f} ms -> actors and critic on two threads "
      f"at best {(a + c) / max(a, c):.2f}x")
ways = {"actors, 1 thread": (lambda: actor_grads(rows_a), 1),
        "actors, 2 intra-op threads": (lambda: actor_grads(rows_a), 2),
        "actors, 4 row chunks, 1 thread": (lambda: chunked(rows_a, 4), 1),
        "actors, 4 row chunks, 2 intra-op threads": (lambda: chunked(rows_a, 4), 2),
        "actors, 2 lanes x 2 chunks, 1 thread each": (lambda: lanes(rows_a, 4), 1)}
times = {k: [] for k in ways}
for _ in range(3):  # interleaved rounds
    for k, (f, th) in ways.items():
        times[k].append(median_ms(f, th))
base = sorted(times["actors, 1 thread"])[1]
for k, ts in times.items():
    m = sorted(ts)[1]
    print(f"{k:44s} {m:6.1f} ms  {base / m:.2f}x")
