"""tirelay.torchrl: TorchRL's spec checker passes, a rollout is the batched env step for step
(through autoresets and TorchRL's partial resets); tests/test_examples.py trains TorchRL's MAPPO
loss on it (docs/examples/torchrl_mappo.py)."""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from tirelay.config import RelayConfig  # noqa: E402
from tirelay.env import RelayEnv  # noqa: E402
from tirelay.torchrl import RelayTorchRLEnv  # noqa: E402

CFG = RelayConfig(n_uavs=2, n_ground=3, max_steps=7, n_nfz=2, nfz_mode="destroy")
W = 5


def action_stream(steps: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(11)
    lo, hi = torch.tensor(CFG.action_low), torch.tensor(CFG.action_high)
    return [lo + torch.rand((W, CFG.n_uavs, 3), generator=g) * (hi - lo) for _ in range(steps)]


def test_torchrls_spec_checker_passes():
    check_env_specs(RelayTorchRLEnv(CFG, num_worlds=W, seed=0))


def test_a_rollout_is_the_batched_env_step_for_step_through_autoresets():
    steps = 3 * CFG.max_steps + 2
    acts = action_stream(steps)
    k = [0]

    def policy(td):
        td.set(("agents", "action"), acts[k[0]].clone())
        k[0] += 1
        return td

    env = RelayTorchRLEnv(CFG, num_worlds=W, seed=4)
    td = env.rollout(steps, policy, break_when_any_done=False)  # TorchRL resets finished worlds itself
    ref = RelayEnv(CFG, W, seed=4)
    obs, state = (x.clone() for x in ref.reset(seed=4))
    ends = 0
    for t in range(steps):
        assert torch.equal(td["agents", "observation"][:, t], obs), t
        assert torch.equal(td["state"][:, t], state), t
        res = ref.step(acts[t])
        done = res.info["done"]
        final_obs = torch.where(done.view(-1, 1, 1), res.info["final_obs"], res.obs)
        nxt = td["next"][:, t]
        assert torch.equal(nxt["agents", "observation"], final_obs), t
        assert torch.equal(nxt["agents", "reward"], res.reward.view(W, 1, 1).expand(W, CFG.n_uavs, 1)), t
        assert torch.equal(nxt["done"].view(W), done), t
        assert torch.equal(nxt["agents", "done"].view(W, -1), done.view(W, 1).expand(W, CFG.n_uavs)), t
        assert torch.equal(nxt["terminated"].view(W) | nxt["truncated"].view(W), done), t
        ends += int(done.sum())
        obs, state = res.obs.clone(), res.state.clone()  # the new episodes' first, where done
    assert ends >= 3 * W  # every world went through several episode ends


def test_resetting_a_running_world_alone_is_refused_and_a_full_reset_restarts_all():
    env = RelayTorchRLEnv(CFG, num_worlds=W, seed=0)
    td = env.reset()
    td.set(("agents", "action"), action_stream(1)[0])
    env.step(td)
    mask = torch.zeros(W, 1, dtype=torch.bool)
    mask[2] = True
    with pytest.raises(ValueError, match=r"cannot reset running worlds \[2\]"):
        env.reset(TensorDict({"_reset": mask}, batch_size=[W]))
    again = env.reset()
    first = RelayEnv(CFG, W, seed=0).reset(seed=0)[0]
    assert not torch.equal(again["agents", "observation"], first)  # the next episodes, not a replay
    env.set_seed(0)
    assert torch.equal(env.reset()["agents", "observation"], first)  # set_seed restarts the stream


def test_without_copies_the_outputs_are_the_envs_own_tensors():
    env = RelayTorchRLEnv(CFG, num_worlds=W, seed=0, copy_outputs=False)
    td = env.reset()
    assert td["agents", "observation"].data_ptr() == env._sim.obs.data_ptr()
    copied = RelayTorchRLEnv(CFG, num_worlds=W, seed=0).reset()
    assert copied["agents", "observation"].data_ptr() != env._sim.obs.data_ptr()
