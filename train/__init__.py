"""Learners, runners and sweeps (`tirelay.train`): MAPPO, Mix-Greedy MAPPO and baselines on the batched env."""
