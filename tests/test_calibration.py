"""`tirelay calibrate`'s measurements under co-channel interference (docs/model.md §14,
docs/model-notes.md): the link curve of a UAV alone on its channel, one point of the grid, and
the tables the command prints."""

from __future__ import annotations

import argparse

import numpy as np

from tirelay import calibration
from tirelay.calibration import INTERFERENCE_POLICIES, interference_point, link_curve
from tirelay.cli.world import _print_interference_grid
from tirelay.config import RelayConfig

COCHANNEL = RelayConfig(interference="cochannel")


def test_alone_on_its_channel_a_link_is_the_free_curve_times_the_snr_factor():
    powers, dists = [20, 50], [250, 8000]
    free = np.array(link_curve(RelayConfig(), powers, dists, samples=4000))
    alone = np.array(link_curve(COCHANNEL, powers, dists, samples=4000))
    assert (alone <= free + 1e-12).all()
    assert abs(alone[1, 0] - free[1, 0]) < 1e-3  # 50 dBm at 250 m: far above the noise floor
    assert alone[0, 1] < 0.95 * free[0, 1]  # 20 dBm at 8 km: a link near the noise floor loses some


def test_one_point_of_the_grid_holds_the_episode_means_and_the_limited_fraction():
    cfg = COCHANNEL.replace(max_steps=8)
    shared = interference_point(cfg, "hover", 4, seed=0, power_dbm=40.0)
    alone = interference_point(cfg.replace(n_channels=3), "hover", 4, seed=0, power_dbm=40.0)
    assert set(shared) == {"return", "return_ci95", "coverage", "connectivity", "energy_mah", "interference_limited"}
    assert alone["interference_limited"] < shared["interference_limited"] <= 1.0
    assert shared["coverage"] <= alone["coverage"]  # the same draws, each link's factor smaller
    assert shared["energy_mah"] == alone["energy_mah"]  # the same powers: interference costs no energy


def test_the_command_prints_a_table_per_channel_count_with_every_policy(monkeypatch, capsys):
    def fake_grid(config, worlds, seed, progress=None):
        return [{"n_channels": n, "sinr_th_db": th, "policy": label, "return": 100.0 + th, "coverage": 0.5,
                 "connectivity": 0.25, "energy_mah": 1.0, "return_ci95": 1.0, "interference_limited": 0.125}
                for n in (1, 3) for th in (-3.0, 0.0, 3.0) for label, _, _ in INTERFERENCE_POLICIES]

    monkeypatch.setattr(calibration, "interference_grid", fake_grid)
    rows = _print_interference_grid(COCHANNEL, argparse.Namespace(worlds=4, seed=0))
    out = capsys.readouterr().out
    assert len(rows) == 2 * 3 * len(INTERFERENCE_POLICIES)
    assert "n_channels = 1 (every UAV on one channel)" in out and "n_channels = 3 (a channel per UAV)" in out
    assert "0 dB (config)" in out and "103.0  0.50 / 0.25" in out
    for label, _, _ in INTERFERENCE_POLICIES:  # a row in each table
        assert sum(line.strip().startswith(label + "  ") for line in out.splitlines()) == 2, label
