"""Which learner trains which `--algo`, and the one-replica actors of off-policy checkpoints.

Every learner has the same interface (`iterate()`, `state_dict()`/`load_state_dict()`,
`env_steps`, `iteration`, `timings`, `env_config`, `tc`, `actor`), so the runner, the
checkpoints, evaluation and the benchmark treat them alike.
"""

from __future__ import annotations

import os

from tirelay.config import RelayConfig
from tirelay.train.config import OFFPOLICY_ALGOS, TrainConfig
from tirelay.train.networks.nets import copy_members


def make_learner(env_config: RelayConfig, tc: TrainConfig, lanes: int = 1, processes: bool | None = None):
    """The learner of `tc.algo`: `MAPPO` (mixgreedy, mappo; its update in `lanes` lanes, in processes
    or threads as `processes` says, by default as `tc.lanes_in` does), `MADDPG` or `MASAC`. A learner
    with lane processes stops them at `close()` (or when it is collected, or the program ends)."""
    if tc.algo == "maddpg":
        from tirelay.train.learners.maddpg import MADDPG

        return MADDPG(env_config, tc)
    if tc.algo == "masac":
        from tirelay.train.learners.masac import MASAC

        return MASAC(env_config, tc)
    from tirelay.train.learners.mappo import MAPPO
    from tirelay.train.learners.mappo_lanes import LANE_MIN_WORLDS

    if processes is None:  # lane processes where each has worlds enough for the same bits as threads
        processes = tc.lanes_in == "processes" and tc.worlds >= LANE_MIN_WORLDS * lanes and os.name == "posix"
    return MAPPO(env_config, tc, lanes=lanes, processes=processes and lanes > 1)


def offpolicy_actor(seeds: int, env_config: RelayConfig, tc: TrainConfig):
    """An empty actor of an off-policy algo for `seeds` replicas."""
    if tc.algo not in OFFPOLICY_ALGOS:
        raise ValueError(f"{tc.algo!r} is not an off-policy algo ({OFFPOLICY_ALGOS})")
    if tc.algo == "maddpg":
        from tirelay.train.learners.maddpg import make_actor
    else:
        from tirelay.train.learners.masac import make_actor
    return make_actor(seeds, env_config, tc)


def offpolicy_replica_actor(payload: dict, env_config: RelayConfig, tc: TrainConfig, replica: int):
    """Replica `replica`'s actors from an off-policy checkpoint payload, as a one-replica actor.
    MADDPG's exploration std is the schedule's value at the checkpoint (stochastic evaluation)."""
    full = offpolicy_actor(tc.seeds, env_config, tc)
    full.load_state_dict(payload["learner"]["actor"])  # RuntimeError on a mismatch; the caller words it
    one = offpolicy_actor(1, env_config, tc)
    copy_members(one, full, slice(replica * env_config.n_uavs, (replica + 1) * env_config.n_uavs))
    if tc.algo == "maddpg":
        from tirelay.train.learners.maddpg import noise_std

        one.explore_std = noise_std(tc, int(payload["learner"].get("env_steps", tc.steps)))
    return one
