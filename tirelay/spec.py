"""The observation and state layouts as named segments: one home for `5 + 3M + 3(N-1) + 4 obs_nfz`.

Each segment has a name, a size (a function of N UAVs, M GPs, K_max zones and the
`obs_nfz` slots), a per-entity width where it is a list of entities, and a meaning. The
reference's concatenation (`tirelay.reference_parts.observation`, `global_state`), the
kernels (which write each segment at the offset `kernels/layout.py` takes from here), the
docs' layout tables (docs/model-notes.md, checked against `layout_table`) and the
learners' entity encoders (`tirelay.train.networks.features`) all read the same order;
`tests/test_train_features.py` checks this file against the env.

Also defined once here: the free-space path-loss constant and the per-world episode
accumulators (their slots in the kernels' `acc` region).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

from tirelay.config import RelayConfig
from tirelay.types import TERM_NAMES

# Free-space path loss (docs/model.md §5): FSPL_dB = 20 log10(d_km) + 20 log10(f_GHz) + FSPL_KM_GHZ_DB.
FSPL_KM_GHZ_DB = 92.45

# Episode accumulators per world, in slot order: the return, the unweighted terms
# (TERM_NAMES order), then coverage, connectivity, energy, zone violations, the mean altitude
# of the live UAVs and the mean air-ground P_LoS.
N_TERMS = len(TERM_NAMES)
ACC_RETURN = 0
ACC_TERMS = 1  # slots ACC_TERMS .. ACC_TERMS + N_TERMS - 1
ACC_COVERAGE = ACC_TERMS + N_TERMS
ACC_CONNECTIVITY = ACC_COVERAGE + 1
ACC_ENERGY = ACC_CONNECTIVITY + 1
ACC_NFZ = ACC_ENERGY + 1
ACC_ALTITUDE = ACC_NFZ + 1
ACC_P_LOS = ACC_ALTITUDE + 1
N_ACC = ACC_P_LOS + 1


@dataclass(frozen=True)
class Segment:
    """`count` entities of `width` values each, starting at `start` in the flat vector."""

    name: str
    start: int
    count: int
    width: int
    meaning: str

    @property
    def size(self) -> int:
        return self.count * self.width

    @property
    def stop(self) -> int:
        return self.start + self.size

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)


def _layout(parts: list[tuple[str, int, int, str]]) -> dict[str, Segment]:
    out, start = {}, 0
    for name, count, width, meaning in parts:
        out[name] = Segment(name, start, count, width, meaning)
        start += count * width
    return out


@lru_cache(maxsize=128)  # the reference builds every observation through it: one dict per config
def obs_segments(cfg: RelayConfig) -> dict[str, Segment]:
    """UAV i's observation, in order (docs/model-notes.md "Observation of UAV i")."""
    n, m = cfg.n_uavs, cfg.n_ground
    alt = 1 if cfg.altitude_control else 0  # the altitude segments are empty at fixed altitude
    chan = 1 if cfg.cochannel else 0  # so are the channel segments without interference
    return _layout([
        ("own_pos", 1, 2, "own position (x, y) in map units"),
        ("own_battery", 1, 1, "battery / battery_mah"),
        ("own_power", 1, 1, "last power, (P - power_min) / (power_max - power_min)"),
        ("own_alt", alt, 1, "own altitude, (h - alt_min) / (alt_max - alt_min) (altitude_mode='action')"),
        ("own_channel", chan, 1, "own channel, c / n_channels (interference='cochannel')"),
        ("time", 1, 1, "t / max_steps"),
        ("gp_rel", m, 2, "every GP's position minus own, x and y interleaved"),
        ("gp_covered", m, 1, "1 where the GP had an established link last step"),
        ("uav_rel", n - 1, 2, "other UAVs' positions minus own, ascending index, self skipped"),
        ("uav_rel_alt", alt * (n - 1), 1, "other UAVs' altitudes minus own / (alt_max - alt_min) (altitude_mode='action')"),
        ("uav_alive", n - 1, 1, "other UAVs' alive flags"),
        ("uav_power", chan * (n - 1), 1, "other UAVs' last powers, normalised as own_power (interference='cochannel')"),
        ("uav_same_channel", chan * (n - 1), 1, "1 where the other UAV shares own channel (interference='cochannel')"),
        ("nfz", cfg.obs_nfz, 4, "nearest zones by edge distance: centre minus own (2), radius, present flag"),
    ])


@lru_cache(maxsize=128)
def state_segments(cfg: RelayConfig) -> dict[str, Segment]:
    """The critic's global state, in order (docs/model-notes.md "Global state")."""
    n, m, k = cfg.n_uavs, cfg.n_ground, cfg.k_max
    chan = n if cfg.cochannel else 0
    return _layout([
        ("uav_pos", n, 2, "UAV positions (dead ones where they died)"),
        ("uav_alt", n if cfg.altitude_control else 0, 1, "UAV altitudes, (h - alt_min) / (alt_max - alt_min) (altitude_mode='action')"),
        ("gp_pos", m, 2, "GP positions"),
        ("nfz", k, 3, "zones (cx, cy, r), zero rows past the world's count"),
        ("gp_covered", m, 1, "GP covered flags"),
        ("battery", n, 1, "batteries / battery_mah"),
        ("alive", n, 1, "alive flags"),
        ("nfz_present", k, 1, "zone present flags"),
        ("time", 1, 1, "t / max_steps"),
        ("uav_power", chan, 1, "UAVs' last powers, (P - power_min) / (power_max - power_min) (interference='cochannel')"),
        ("uav_channel", chan, 1, "UAVs' channels, c / n_channels (interference='cochannel')"),
    ])


def segments_size(segments: dict[str, Segment]) -> int:
    return max(s.stop for s in segments.values())


def layout_table(segments: dict[str, Segment]) -> str:
    """A Markdown table of the non-empty segments (for the docs)."""
    rows = ["| segment | offset | entities x width | meaning |", "|---|---|---|---|"]
    rows += [f"| `{s.name}` | {s.start} | {s.count} x {s.width} | {s.meaning} |" for s in segments.values() if s.size]
    return "\n".join(rows)
