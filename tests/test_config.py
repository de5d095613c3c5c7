"""RelayConfig: defaults, validation messages, TOML round trip, CLI overrides."""

import math

import pytest

from tirelay.config import MAX_NFZ, MAX_UAVS, RelayConfig


def test_defaults_follow_the_model():
    c = RelayConfig()
    assert (c.n_uavs, c.n_ground, c.n_nfz, c.nfz_mode, c.max_steps) == (3, 5, 3, "penalty", 200)
    assert (c.rssi_th_dbm, c.rssi_scale_db, c.battery_mah, c.area_m) == (-75.0, 4.0, 4000.0, 10_000.0)
    assert c.obs_dim == 5 + 3 * 5 + 3 * 2 + 4 * 4
    assert c.state_dim == 2 * 3 + 2 * 5 + 3 * 3 + 5 + 2 * 3 + 3 + 1


@pytest.mark.parametrize("changes, message", [
    (dict(n_uavs=0), "n_uavs must be >= 1, got 0"),
    (dict(n_uavs=MAX_UAVS + 1), f"n_uavs must be <= {MAX_UAVS} (kernel limit)"),
    (dict(n_nfz=MAX_NFZ + 1), "kernel limit"),
    (dict(n_nfz=(5, 2)), "lo <= hi"),
    (dict(nfz_r_min=0.2, nfz_r_max=0.1), "nfz_r_min <= nfz_r_max"),
    (dict(nfz_r_max=0.8), "larger than the map"),
    (dict(power_min_dbm=50.0, power_max_dbm=10.0), "power range is inverted"),
    (dict(w_nfz=math.nan), "w_nfz must be finite, got nan"),
    (dict(nfz_mode="teleport"), "nfz_mode must be one of"),
    (dict(link_threshold=1.5), "link_threshold"),
    (dict(d_safe_uu_m=5000.0), "d_safe_uu_m"),
])
def test_bad_configs_are_rejected_with_the_value_seen(changes, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RelayConfig().replace(**changes)


def test_unknown_fields_fail_loudly():
    with pytest.raises(ValueError, match="unknown RelayConfig field"):
        RelayConfig().replace(n_drones=3)


def test_toml_round_trip_keeps_every_field(tmp_path):
    c = RelayConfig(n_uavs=5, n_nfz=(1, 13), nfz_mode="destroy", w_dist=0.25, check_actions=False)
    path = tmp_path / "run.toml"
    c.to_toml(path)
    assert RelayConfig.from_toml(path) == c


def test_toml_may_hold_the_fields_in_an_env_table():
    assert RelayConfig.from_toml_text("[env]\nn_uavs = 4\narea_m = 5000\n") == RelayConfig(n_uavs=4, area_m=5000.0)


def test_toml_with_a_bad_value_names_the_field():
    with pytest.raises(ValueError, match="n_uavs must be an integer"):
        RelayConfig.from_toml_text('n_uavs = "three"\n')


def test_cli_style_overrides_parse_toml_values_and_bare_words():
    c = RelayConfig().with_overrides(["n_nfz=[1,13]", "nfz_mode=block", "w_dist=2", "max_steps=50"])
    assert (c.n_nfz, c.nfz_mode, c.w_dist, c.max_steps) == ((1, 13), "block", 2.0, 50)
    with pytest.raises(ValueError, match="key=value"):
        RelayConfig().with_overrides(["n_uavs"])


def test_an_equal_range_collapses_to_a_count():
    assert RelayConfig(n_nfz=(4, 4)).n_nfz == 4
    assert RelayConfig(n_nfz=(2, 6)).k_max == 6
