# The paper's Fig. 7 world: 5 UAVs and 7 ground platforms (train/sweeps/fig7.toml's [env]).
n_uavs: 5
n_ground: 7
