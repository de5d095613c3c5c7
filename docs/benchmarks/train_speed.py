"""World-steps/s of full training iterations (rollout + update) through `bench_train`, the API that
commit 2d57933's checkout has too, so both commits take the same train fields (its `bench train`
CLI sets env fields only). Run it under each checkout, interleaved (docs/engineering.md):

    python docs/benchmarks/train_speed.py mappo 1                  # algo, threads (2 = update lanes)
    python docs/benchmarks/train_speed.py mixgreedy 2 worlds=1024 rollout_steps=64 epochs=5 minibatches=4
    python docs/benchmarks/train_speed.py mappo 2 lanes_in=threads   # the lanes on threads, not processes
    PYTHONPATH=/path/to/2d57933-checkout python docs/benchmarks/train_speed.py mappo 1   # from outside a checkout
"""
import sys

from tirelay import RelayConfig
from tirelay.train.bench import bench_train

algo, threads = sys.argv[1], int(sys.argv[2])
extra = {"threads": threads}
for arg in sys.argv[3:]:
    key, value = arg.split("=")
    extra[key] = int(value) if value.lstrip("-").isdigit() else value  # e.g. lanes_in=threads
result = bench_train(RelayConfig(), algo, 1, "default", iterations=2, seconds=10.0, extra=extra)
print(round(result["world_steps_per_s"]))
