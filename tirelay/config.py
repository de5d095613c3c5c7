"""RelayConfig: every parameter of the relay world (docs/model.md), typed, documented, validated.

One source of truth for defaults: the kernels, the NumPy reference and the learners all
read them from here.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def read_toml(path: str | Path, what: str = "config", error: type[Exception] = ValueError) -> dict[str, Any]:
    """A TOML file as a dict; one-line errors naming `what` for a missing file or bad TOML.
    The one TOML reader of the configs, run folders and sweep files."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{what} file not found: {p}")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what} {p} is not valid TOML: {e}") from None

def need(ok: bool, msg: str) -> None:
    """The validators' one check: a ValueError with `msg` (which names the field and the value)."""
    if not ok:
        raise ValueError(msg)


def did_you_mean(name: str, known) -> str:
    """' (did you mean a or b?)' with the (at most 3) closest of `known`, or ''."""
    import difflib

    close = difflib.get_close_matches(name, sorted(known), n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(close)}?)" if close else ""


def unknown_fields_error(cls_name: str, unknown, known) -> ValueError:
    """One line for misspelt field names: the closest known names, and where the list is."""
    parts = [f"{name!r}{did_you_mean(name, known)}" for name in sorted(unknown)]
    return ValueError(f"unknown {cls_name} field {', '.join(parts)}; `tirelay config fields` lists them all")


@lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each dataclass field (the CLI's help texts and `tirelay config fields`)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for a, b in zip(body, body[1:]):
        if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant) \
                and isinstance(b.value.value, str):
            docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def config_field_rows(cls: type) -> list[list[str]]:
    """[name, default, meaning] per field of a config dataclass."""
    docs, default = field_docs(cls), cls()
    return [[f.name, repr(getattr(default, f.name)), docs.get(f.name, "")] for f in fields(cls)]


# Kernel limits: per-world scratch (links, components, NFZ selection) is sized for these.
MAX_UAVS = 16
MAX_GROUND = 64
MAX_NFZ = 32
MAX_OBS_NFZ = 8
MAX_EXPLORE_CELLS = 64
MAX_STEPS_LIMIT = 1_000_000

NFZ_MODES = ("penalty", "block", "destroy")
CHANNELS = ("fspl", "a2g")
ALTITUDE_MODES = ("fixed", "action")
INTERFERENCES = ("none", "cochannel")

# Al-Hourani et al. 2014 air-to-ground presets (docs/model.md §13): a, b, eta_LoS dB, eta_NLoS dB,
# and our sigma_LoS, sigma_NLoS dB. A field left at None takes its value from `environment`.
A2G_FIELDS = ("los_a", "los_b", "eta_los_db", "eta_nlos_db", "sigma_los_db", "sigma_nlos_db")
A2G_PRESETS = {
    "suburban": (4.88, 0.43, 0.1, 21.0, 2.0, 6.0),
    "urban": (9.61, 0.16, 1.0, 20.0, 2.0, 6.0),
    "dense_urban": (12.08, 0.11, 1.6, 23.0, 2.0, 6.0),
    "highrise": (27.23, 0.08, 2.3, 34.0, 2.0, 6.0),
}


@dataclass(frozen=True)
class RelayConfig:
    """The relay world. Positions are in map units (the unit square); see docs/model.md."""

    # --- sizes (docs/model.md §1) ---
    n_uavs: int = 3
    """N, UAV agents per world (1..16)."""
    n_ground: int = 5
    """M, ground platforms per world (1..64)."""
    n_nfz: int | tuple[int, int] = 3
    """K, no-fly zones per world; a (lo, hi) pair draws K uniformly per world and episode (0..32)."""
    nfz_mode: str = "penalty"
    """'penalty': entering is penalised; 'block': moves ending inside are cancelled; 'destroy': the UAV is lost."""
    max_steps: int = 200
    """Episode length; the world is truncated after this many steps."""

    # --- geometry and time ---
    area_m: float = 10_000.0
    """Metres in one map unit."""
    uav_altitude_m: float = 150.0
    """UAV flight altitude (GPs are on the ground)."""
    dt_s: float = 20.0
    """Seconds per step (informational: speeds are given per step)."""

    # --- actions (docs/model.md §2) ---
    move_max: float = 0.1
    """Bound of a_x, a_y: actions lie in [-move_max, move_max]."""
    power_min_dbm: float = 0.0
    """Lower bound of the transmit-power action a_p."""
    power_max_dbm: float = 50.0
    """Upper bound of the transmit-power action a_p."""
    uav_speed_scale: float = 0.5
    """Displacement per step is uav_speed_scale * (a_x, a_y) map units."""
    check_actions: bool = True
    """Raise on non-finite actions (costs one reduction per step)."""

    # --- no-fly zones (docs/model.md §3) ---
    nfz_r_min: float = 0.05
    """Smallest NFZ radius (map units)."""
    nfz_r_max: float = 0.12
    """Largest NFZ radius (map units, at most 0.5)."""
    spawn_tries: int = 16
    """Candidates per UAV when spawning outside every NFZ; the first is used if all fall inside."""

    # --- ground platforms (docs/model.md §4) ---
    gp_max_speed: float = 0.005
    """GP speed is uniform in [0, gp_max_speed] map units per step."""
    gp_turn_prob: float = 0.05
    """Per-step probability that a GP draws a new heading."""

    # --- communication (docs/model.md §5) ---
    freq_ghz: float = 2.4
    """Carrier frequency of the free-space path loss (docs/model.md §5)."""
    sigma_ag_db: float = 6.0
    """Log-normal shadowing std, air-ground links."""
    sigma_aa_db: float = 3.0
    """Log-normal shadowing std, air-air links."""
    g_ant_db: float = 3.0
    """Antenna gain added to every link budget."""
    rssi_th_dbm: float = -75.0
    """RSSI at which the link probability is 0.5."""
    rssi_scale_db: float = 4.0
    """Width of the logistic link-probability curve."""
    link_threshold: float = 0.5
    """A link is established when its probability is at least this."""

    # --- the air-to-ground channel and altitude (docs/model.md §13) ---
    channel: str = "fspl"
    """'fspl': free-space loss for every link (docs/model.md §5); 'a2g': Al-Hourani's LoS/NLoS air-ground links by elevation."""
    environment: str = "urban"
    """The a2g preset that fills los_a .. sigma_nlos_db left unset: suburban, urban, dense_urban or highrise."""
    los_a: float | None = None
    """a of P_LoS = 1 / (1 + a exp(-b (theta - a))), theta the elevation in degrees (None: the environment's)."""
    los_b: float | None = None
    """b of P_LoS (None: the environment's)."""
    eta_los_db: float | None = None
    """Mean excess loss of a LoS air-ground link, dB (None: the environment's)."""
    eta_nlos_db: float | None = None
    """Mean excess loss of a NLoS air-ground link, dB (None: the environment's)."""
    sigma_los_db: float | None = None
    """Shadowing std of a LoS air-ground link, dB; LoS links have no Rayleigh fading (None: the environment's)."""
    sigma_nlos_db: float | None = None
    """Shadowing std of a NLoS air-ground link, dB; NLoS links add Rayleigh fading (None: the environment's)."""
    altitude_mode: str = "fixed"
    """'fixed': every UAV at uav_altitude_m; 'action': a fourth action a_z in [-1, 1] climbs or descends."""
    alt_min_m: float = 50.0
    """Lowest altitude with altitude_mode='action'."""
    alt_max_m: float = 500.0
    """Highest altitude with altitude_mode='action'."""
    climb_max_m: float = 30.0
    """Altitude change per step at a_z = +-1."""
    k_climb_mah_per_m: float = 0.02
    """Energy per metre climbed (descending costs nothing beyond hover)."""

    # --- co-channel interference (docs/model.md §14) ---
    interference: str = "none"
    """'none': every link judged on its own signal (docs/model.md §5); 'cochannel': UAVs on one channel interfere (SINR)."""
    n_channels: int = 1
    """Channels shared by the UAVs with interference='cochannel'; UAV u transmits on channel u mod n_channels."""
    noise_dbm: float = -94.0
    """Receiver noise floor N_0 (thermal noise over 20 MHz plus a 7 dB noise figure)."""
    sinr_th_db: float = 0.0
    """SINR at which the interference factor of a link is 0.5."""
    sinr_scale_db: float = 2.0
    """Width of the logistic SINR factor."""

    # --- energy (docs/model.md §6) ---
    battery_mah: float = 4000.0
    """E_cap, battery capacity."""
    e_hover_mah: float = 4.0
    """Energy per step to stay airborne."""
    k_move_mah_per_m: float = 0.004
    """Energy per metre flown."""
    k_comm_mah_per_w: float = 1.0
    """Energy per watt of transmit power per step."""

    # --- reward (docs/model.md §7) ---
    d_safe_ag_m: float = 100.0
    """R_dist is 1 when the mean GP-to-nearest-UAV distance is at most this (docs/model.md §7)."""
    d_max_ag_m: float = 3000.0
    """R_dist is 0 when that mean distance is at least this."""
    explore_cells: int = 20
    """The explore grid is explore_cells x explore_cells per world (1..64)."""
    hover_eps: float = 0.001
    """A UAV that moves less than this (map units) is hovering."""
    d_safe_uu_m: float = 200.0
    """A UAV pair closer than this scores -1 in R_uav (too close)."""
    d_max_uu_m: float = 4000.0
    """A UAV pair farther than this scores -0.5 in R_uav (too far)."""
    w_dist: float = 1.0
    """Weight of R_dist in the reward."""
    w_comm: float = 2.0
    """Weight of R_comm (best link probability per GP)."""
    w_explore: float = 0.5
    """Weight of R_explore (visits of rarely visited explore cells)."""
    w_energy: float = 0.5
    """Weight of the energy penalty P_energy."""
    w_nfz: float = 2.0
    """Weight of the no-fly-zone penalty P_nfz."""
    w_hover: float = 0.2
    """Weight of the hovering penalty P_hover."""
    w_uav: float = 0.5
    """Weight of R_uav (UAV pairs spaced to keep a link)."""

    # --- observations (docs/model.md §9) ---
    obs_nfz: int = 4
    """Nearest NFZs in each UAV's observation (0..8)."""

    def __post_init__(self) -> None:
        # Normalise n_nfz from TOML lists / CLI strings to int or (lo, hi).
        k = self.n_nfz
        if isinstance(k, list):
            k = tuple(k)
        if isinstance(k, tuple):
            if len(k) != 2:
                raise ValueError(f"n_nfz must be an int or a (lo, hi) pair, got {self.n_nfz!r}")
            k = (int(k[0]), int(k[1]))
            if k[0] == k[1]:
                k = k[0]
        object.__setattr__(self, "n_nfz", k)
        self.validate()

    # ------------------------------------------------------------------ derived
    @property
    def nfz_range(self) -> tuple[int, int]:
        """(lo, hi) number of NFZs per world."""
        return self.n_nfz if isinstance(self.n_nfz, tuple) else (self.n_nfz, self.n_nfz)

    @property
    def k_max(self) -> int:
        return self.nfz_range[1]

    @property
    def altitude_control(self) -> bool:
        """True when the UAVs choose their altitude (a fourth action component)."""
        return self.altitude_mode == "action"

    @property
    def cochannel(self) -> bool:
        """True when links are judged on their SINR (docs/model.md §14)."""
        return self.interference == "cochannel"

    @property
    def obs_dim(self) -> int:
        n, m = self.n_uavs, self.n_ground
        alt = n if self.altitude_control else 0  # own altitude + the others' relative altitudes
        chan = 1 + 2 * (n - 1) if self.cochannel else 0  # own channel + the others' powers and same-channel flags
        return 5 + 3 * m + 3 * (n - 1) + 4 * self.obs_nfz + alt + chan

    @property
    def state_dim(self) -> int:
        n, m, k = self.n_uavs, self.n_ground, self.k_max
        alt = n if self.altitude_control else 0
        chan = 2 * n if self.cochannel else 0  # every UAV's power and channel
        return 2 * n + 2 * m + 3 * k + m + 2 * n + k + 1 + alt + chan

    @property
    def act_dim(self) -> int:
        """3 (a_x, a_y, a_p), or 4 with altitude control (+ a_z)."""
        return 4 if self.altitude_control else 3

    @property
    def action_low(self) -> tuple[float, ...]:
        low = (-self.move_max, -self.move_max, self.power_min_dbm)
        return low + (-1.0,) if self.altitude_control else low

    @property
    def action_high(self) -> tuple[float, ...]:
        high = (self.move_max, self.move_max, self.power_max_dbm)
        return high + (1.0,) if self.altitude_control else high

    @property
    def a2g(self) -> dict[str, float]:
        """The air-to-ground channel's parameters: each A2G_FIELDS value, set or from `environment`."""
        preset = dict(zip(A2G_FIELDS, A2G_PRESETS[self.environment]))
        return {name: preset[name] if getattr(self, name) is None else float(getattr(self, name))
                for name in A2G_FIELDS}

    @property
    def energy_budget_mah(self) -> float:
        """Per-step energy that empties the battery exactly at max_steps."""
        return self.battery_mah / self.max_steps

    # --------------------------------------------------------------- validation
    def validate(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None or isinstance(v, bool):
                continue
            if isinstance(v, float):
                need(math.isfinite(v), f"{f.name} must be finite, got {v}")

        def int_in(name: str, lo: int, hi: int) -> None:
            v = getattr(self, name)
            need(isinstance(v, int) and not isinstance(v, bool), f"{name} must be an integer, got {v!r}")
            need(v >= lo, f"{name} must be >= {lo}, got {v}")
            need(v <= hi, f"{name} must be <= {hi} (kernel limit), got {v}")

        int_in("n_uavs", 1, MAX_UAVS)
        int_in("n_ground", 1, MAX_GROUND)
        int_in("max_steps", 1, MAX_STEPS_LIMIT)
        int_in("explore_cells", 1, MAX_EXPLORE_CELLS)
        int_in("obs_nfz", 0, MAX_OBS_NFZ)
        int_in("spawn_tries", 1, 64)
        lo, hi = self.nfz_range
        need(0 <= lo, f"n_nfz must be >= 0, got {self.n_nfz}")
        need(lo <= hi, f"n_nfz range must have lo <= hi, got {self.n_nfz}")
        need(hi <= MAX_NFZ, f"n_nfz must be <= {MAX_NFZ} (kernel limit), got {self.n_nfz}")
        need(self.nfz_mode in NFZ_MODES, f"nfz_mode must be one of {NFZ_MODES}, got {self.nfz_mode!r}")

        def positive(*names: str) -> None:
            for name in names:
                v = getattr(self, name)
                need(v > 0, f"{name} must be > 0, got {v}")

        def non_negative(*names: str) -> None:
            for name in names:
                v = getattr(self, name)
                need(v >= 0, f"{name} must be >= 0, got {v}")

        positive("area_m", "dt_s", "move_max", "uav_speed_scale", "freq_ghz", "rssi_scale_db", "battery_mah")
        non_negative("uav_altitude_m", "gp_max_speed", "sigma_ag_db", "sigma_aa_db", "e_hover_mah",
                     "k_move_mah_per_m", "k_comm_mah_per_w", "hover_eps", "d_safe_ag_m", "d_safe_uu_m")
        need(self.power_min_dbm < self.power_max_dbm,
             f"power range is inverted: power_min_dbm={self.power_min_dbm} >= power_max_dbm={self.power_max_dbm}")
        need(0 < self.nfz_r_min <= self.nfz_r_max,
             f"NFZ radii must satisfy 0 < nfz_r_min <= nfz_r_max, got {self.nfz_r_min} .. {self.nfz_r_max}")
        need(self.nfz_r_max <= 0.5,
             f"nfz_r_max must be <= 0.5 map units (a zone larger than the map), got {self.nfz_r_max}")
        need(self.d_safe_ag_m < self.d_max_ag_m,
             f"distance range is inverted: d_safe_ag_m={self.d_safe_ag_m} >= d_max_ag_m={self.d_max_ag_m}")
        need(self.d_safe_uu_m < self.d_max_uu_m,
             f"distance range is inverted: d_safe_uu_m={self.d_safe_uu_m} >= d_max_uu_m={self.d_max_uu_m}")
        need(self.gp_max_speed <= 0.5, f"gp_max_speed must be <= 0.5 map units per step, got {self.gp_max_speed}")
        need(0.0 <= self.gp_turn_prob <= 1.0, f"gp_turn_prob must be in [0, 1], got {self.gp_turn_prob}")
        need(0.0 < self.link_threshold < 1.0, f"link_threshold must be in (0, 1), got {self.link_threshold}")

        # docs/model.md §13
        need(self.channel in CHANNELS, f"channel must be one of {CHANNELS}, got {self.channel!r}")
        need(self.environment in A2G_PRESETS,
             f"environment must be one of {tuple(A2G_PRESETS)}, got {self.environment!r}")
        need(self.altitude_mode in ALTITUDE_MODES,
             f"altitude_mode must be one of {ALTITUDE_MODES}, got {self.altitude_mode!r}")
        for name in A2G_FIELDS:
            v = getattr(self, name)
            need(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)),
                 f"{name} must be a number (or unset for the environment's value), got {v!r}")
        a2g = self.a2g
        positive_values = {name: a2g[name] for name in ("los_a", "los_b")}
        for name, v in positive_values.items():
            need(v > 0, f"{name} must be > 0, got {v}")
        for name in ("sigma_los_db", "sigma_nlos_db"):
            need(a2g[name] >= 0, f"{name} must be >= 0, got {a2g[name]}")
        need(0 <= self.alt_min_m < self.alt_max_m,
             f"altitude range must satisfy 0 <= alt_min_m < alt_max_m, got {self.alt_min_m} .. {self.alt_max_m}")
        positive("climb_max_m")
        non_negative("k_climb_mah_per_m")
        if self.altitude_control:
            need(self.alt_min_m <= self.uav_altitude_m <= self.alt_max_m,
                 f"uav_altitude_m (where episodes start) must lie in [alt_min_m, alt_max_m] = "
                 f"[{self.alt_min_m}, {self.alt_max_m}] with altitude_mode='action', got {self.uav_altitude_m}")

        # docs/model.md §14
        need(self.interference in INTERFERENCES,
             f"interference must be one of {INTERFERENCES}, got {self.interference!r}")
        need(isinstance(self.n_channels, int) and not isinstance(self.n_channels, bool),
             f"n_channels must be an integer, got {self.n_channels!r}")
        need(self.n_channels >= 1, f"n_channels must be >= 1, got {self.n_channels}")
        positive("sinr_scale_db")

    # ------------------------------------------------------------- conversions
    def replace(self, **changes: Any) -> "RelayConfig":
        """A copy with some fields changed (validated); unknown names fail loudly."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise unknown_fields_error("RelayConfig", unknown, known)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}  # TOML has no null
        if isinstance(self.n_nfz, tuple):
            d["n_nfz"] = list(self.n_nfz)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "RelayConfig":
        return cls().replace(**{k: _coerce(k, v) for k, v in data.items()})

    def to_toml(self, path: str | Path | None = None) -> str:
        """The config as TOML text; also written to `path` (atomically) if given."""
        import tomli_w

        text = "# tirelay RelayConfig\n" + tomli_w.dumps(self.to_dict())
        if path is not None:
            from tirelay.io import atomic_write_text

            atomic_write_text(Path(path), text)
        return text

    @classmethod
    def from_toml(cls, path: str | Path) -> "RelayConfig":
        """Read a config from a TOML file. Missing fields keep their defaults.

        The fields may stand at top level or in an `[env]` table.
        """
        data = read_toml(path)
        return cls.from_dict(data["env"] if isinstance(data.get("env"), dict) else data)

    @classmethod
    def from_toml_text(cls, text: str, source: str = "<text>") -> "RelayConfig":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"config {source} is not valid TOML: {e}") from None
        if isinstance(data.get("env"), dict):
            data = data["env"]
        return cls.from_dict(data)

    def with_overrides(self, assignments: list[str]) -> "RelayConfig":
        """Apply CLI-style `key=value` strings (values parsed as TOML, bare words as strings)."""
        changes: dict[str, Any] = {}
        for a in assignments:
            if "=" not in a:
                raise ValueError(f"--set expects key=value, got {a!r}")
            key, raw = a.split("=", 1)
            key = key.strip()
            changes[key] = _coerce(key, parse_value(raw.strip()))
        return self.replace(**changes)


_FIELD_TYPES = {f.name: f.type for f in fields(RelayConfig)}


def parse_value(raw: str) -> Any:
    """A `--set` value: TOML syntax (5, 1e-3, [1, 13], true), or a bare word as a string."""
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # a bare word such as nfz_mode=block


def _coerce(key: str, value: Any) -> Any:
    """Ints where floats are expected are fine; anything else of the wrong type is an error."""
    t = _FIELD_TYPES.get(key)
    if t is None:
        return value  # replace() reports the unknown name
    if t == "float | None":
        t = "float"
    if t == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if t == "float" and not isinstance(value, float):
        raise ValueError(f"{key} must be a number, got {value!r}")
    if t == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
        raise ValueError(f"{key} must be an integer, got {value!r}")
    if t == "bool" and not isinstance(value, bool):
        raise ValueError(f"{key} must be true or false, got {value!r}")
    if t == "str" and not isinstance(value, str):
        raise ValueError(f"{key} must be a string, got {value!r}")
    if key == "n_nfz":
        if isinstance(value, list):
            value = tuple(value)
        ok = (isinstance(value, int) and not isinstance(value, bool)) or (
            isinstance(value, tuple) and len(value) == 2 and all(isinstance(x, int) for x in value))
        if not ok:
            raise ValueError(f"n_nfz must be an int or a [lo, hi] pair of ints, got {value!r}")
    return value
