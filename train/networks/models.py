"""The networks a MAPPO config asks for (`encoder`, `features`), built in one place.

The learner, checkpoints and evaluation all build actors and critics here, so a checkpoint
always rebuilds exactly the architecture it was trained with.
"""

from __future__ import annotations

from tirelay.config import RelayConfig
from tirelay.train.config import TrainConfig
from tirelay.train.networks.features import ObsFeatures, StateFeatures
from tirelay.train.networks.nets import Actor, Critic
from tirelay.train.networks.setnets import SetActor, SetCritic


def make_actor(seeds: int, env_cfg: RelayConfig, tc: TrainConfig) -> Actor | SetActor:
    if tc.encoder == "set":
        actor = SetActor(seeds, env_cfg, tc.hidden, tc.layers, tc.net_activation, tc.log_std_init)
    else:
        feats = None if tc.features == "raw" else ObsFeatures(tc.features, env_cfg)
        actor = Actor(seeds, env_cfg.n_uavs, env_cfg.obs_dim, tc.hidden, tc.layers, tc.net_activation,
                      tc.log_std_init, tc.share_policy, env_cfg.act_dim, features=feats)
    actor.shield = tc.shield  # the zone shield and the heuristic residual are part of the policy
    actor.residual = tc.residual  # (train/networks/actions.py)
    actor.orbit = tc.orbit
    return actor


def make_critic(seeds: int, per_agent: int, env_cfg: RelayConfig, tc: TrainConfig) -> Critic | SetCritic:
    if tc.encoder == "set":
        return SetCritic(seeds, per_agent, env_cfg, tc.hidden, tc.layers, tc.net_activation)
    feats = None if tc.features == "raw" else StateFeatures(tc.features, env_cfg)
    return Critic(seeds, per_agent, env_cfg.state_dim, tc.hidden, tc.layers, tc.net_activation, features=feats)
