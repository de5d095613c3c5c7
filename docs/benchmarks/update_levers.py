"""Levers tried on MAPPO's update (docs/engineering.md, issue 14): one update of the default recipe,
the same rollout and parameters each time, each variant alternating with plain fp32 in one process
(medians of 5).

    python docs/benchmarks/update_levers.py            # bf16 matmuls, foreach and fused Adam
    python docs/benchmarks/update_levers.py --compile  # also torch.compile of the loss (~1 min to compile)
"""
import copy
import sys
import time

import torch

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.learners.mappo import MAPPO
from tirelay.train.networks import nets

torch.set_num_threads(1)
fp32_forward = nets.PopMLP.forward


def bf16_forward(self, x, first_bias=None):
    """PopMLP.forward with the matmuls in bfloat16 (the CPU's AMX units), activations in float32."""
    last = len(self.weights) - 1
    for k, (w, b) in enumerate(zip(self.weights, self.biases)):
        if k == 0 and first_bias is not None:
            b = b + first_bias
        x = torch.baddbmm(b.to(torch.bfloat16), x.to(torch.bfloat16), w.to(torch.bfloat16)).float()
        if k < last:
            x = self.act(x)
    return x


learner = MAPPO(RelayConfig(), TrainConfig(algo="mappo", seeds=1))
for _ in range(2):
    learner.collect()
    learner.update()
learner.collect()
start = copy.deepcopy(learner.state_dict())
plain_opt, plain_loss = learner.opt, learner._loss


def adam(**kw):
    return torch.optim.Adam([{"params": list(learner.actor.parameters()), "lr": learner.tc.lr},
                             {"params": list(learner.critic.parameters()), "lr": learner.tc.critic_lr}],
                            eps=learner.tc.adam_eps, **kw)


variants = {"fp32 (as trained)": {}, "bf16 matmuls": {"forward": bf16_forward},
            "foreach Adam": {"opt": adam(foreach=True)}, "fused Adam": {"opt": adam(fused=True)}}
if "--compile" in sys.argv:
    t = time.perf_counter()
    compiled = torch.compile(plain_loss, dynamic=False)
    learner._loss = compiled
    learner.update()  # compiles
    learner._loss = plain_loss
    print(f"torch.compile of the loss: {time.perf_counter() - t:.0f} s to compile and run once")
    variants["torch.compile of the loss"] = {"loss": compiled}
times = {name: [] for name in variants}
for _ in range(5):
    for name, v in variants.items():
        nets.PopMLP.forward = v.get("forward", fp32_forward)
        learner.opt, learner._loss = v.get("opt", plain_opt), v.get("loss", plain_loss)
        learner.load_state_dict(copy.deepcopy(start))
        t = time.perf_counter()
        learner.update()
        times[name].append(time.perf_counter() - t)
for name, ts in times.items():
    print(f"{name:28s} {sorted(ts)[2]:.3f} s per update")
