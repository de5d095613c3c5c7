# tirelay's default world (RelayConfig's defaults: 3 UAVs, 5 GPs). Any RelayConfig field may be
# set here or on the command line (task.n_uavs=4); `toml: path.toml` starts from a config file.
{}
