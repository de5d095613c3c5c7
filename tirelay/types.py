"""What both environments (Taichi `RelayEnv`, NumPy `ReferenceEnv`) return, shape by shape."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:  # annotations only: importing tirelay (and `tirelay --help`) must not load torch
    import torch

# The built-in reactive policies (tirelay.policies), by name: one cheap call a step.
POLICIES = ("random", "hover", "heuristic")
# Every built-in policy: the reactive ones and the planner (tirelay.planner), which simulates
# futures on branched worlds at every step and costs thousands of world-steps a step.
ALL_POLICIES = (*POLICIES, "planner")

# The seven reward terms, unweighted, in the order used everywhere (docs/model.md §7).
TERM_NAMES = ("r_dist", "r_comm", "r_explore", "p_energy", "p_nfz", "p_hover", "r_uav")

# info keys and what they hold (W worlds, N UAVs, M GPs).
INFO_DOC = {
    # this step, per world (for done worlds: the old episode's last step)
    "r_dist": "(W,) float32", "r_comm": "(W,) float32", "r_explore": "(W,) float32",
    "p_energy": "(W,) float32", "p_nfz": "(W,) float32", "p_hover": "(W,) float32",
    "r_uav": "(W,) float32",
    "coverage": "(W,) float32, fraction of GPs covered",
    "connectivity": "(W,) float32, fraction of GP pairs joined through UAV relays",
    "energy_mah": "(W,) float32, energy spent by all UAVs this step",
    "altitude_m": "(W,) float32, mean altitude of the live UAVs this step (0 with none)",
    "live_uavs": "(W,) int32, UAVs alive after the step",
    "nfz_violations": "(W,) int32, UAVs inside a zone this step",
    "alive": "(W, N) bool, after the step (before autoreset)",
    "power_dbm": "(W, N) float32, transmit power used this step",
    "p_ug": "(W, N, M) float32, UAV-GP link probabilities",
    "p_uu": "(W, N, N) float32, UAV-UAV pair probabilities (symmetric, 0 diagonal)",
    "link_ug": "(W, N, M) bool, established UAV-GP links",
    "link_uu": "(W, N, N) bool, established UAV-UAV links",
    "p_los": "(W,) float32, mean air-ground LoS probability over the links of live UAVs (1 with channel='fspl')",
    "los_ug": "(W, N, M) bool, air-ground links drawn line-of-sight this step (all live links with 'fspl')",
    "sinr_db": "(W,) float32, mean SINR (dB) over the UAV-GP links of live UAVs (interference='cochannel'; else 0)",
    "interference_limited": "(W,) float32, fraction of those links whose SINR factor is below their sensitivity factor",
    "limited_ug": "(W, N, M) bool, UAV-GP links whose SINR factor is below their sensitivity factor (interference='cochannel')",
    "limited_uu": "(W, N, N) bool, UAV-UAV pairs whose weaker direction is so limited (symmetric; interference='cochannel')",
    "covered": "(W, M) bool",
    "done": "(W,) bool, the world finished an episode and was reset in this step",
    # valid only where done
    "final_obs": "(W, N, obs_dim) float32, last observation of the finished episode",
    "final_state": "(W, state_dim) float32",
    "episode_return": "(W,) float32",
    "episode_length": "(W,) int32",
    "episode_terms": "(W, 7) float32, per-term sums over the episode (TERM_NAMES order)",
    "episode_coverage": "(W,) float32, mean coverage over the episode",
    "episode_connectivity": "(W,) float32, mean relay connectivity over the episode",
    "episode_energy_mah": "(W,) float32, energy spent over the episode",
    "episode_nfz_violations": "(W,) float32, UAV-steps inside a zone over the episode",
    "episode_altitude_m": "(W,) float32, mean over the episode of altitude_m",
    "episode_p_los": "(W,) float32, mean over the episode of p_los",
}

# keys whose values are meaningful only where info["done"] is True
FINAL_KEYS = ("final_obs", "final_state", "episode_return", "episode_length", "episode_terms",
              "episode_coverage", "episode_connectivity", "episode_energy_mah",
              "episode_nfz_violations", "episode_altitude_m", "episode_p_los")


class StepResult(NamedTuple):
    """One batched step. obs: (W, N, obs_dim) float32; state: (W, state_dim) float32;
    reward: (W,) float32; terminated: (W, N) bool; truncated: (W,) bool; info: see INFO_DOC.

    For a world that finished in this step (info["done"]), reward, terminated, truncated
    and the per-step info belong to the finished episode's last step, while obs and state
    are the new episode's first (same-step autoreset; the old ones are in final_obs and
    final_state).
    """

    obs: torch.Tensor
    state: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    info: dict[str, torch.Tensor]
