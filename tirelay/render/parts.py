"""The renderer's parts (tirelay.render): colours, fonts, the tile layout, drawing
primitives and the per-frame facts that need history. Pure functions of arrays."""

from __future__ import annotations

import math

import cv2
import numpy as np

from tirelay.config import RelayConfig
from tirelay.render.recorder import FRAME_KEYS

AA = cv2.LINE_AA
FONT = cv2.FONT_HERSHEY_SIMPLEX
SHIFT = 4  # sub-pixel drawing: coordinates carry 4 fractional bits
ONE = 1 << SHIFT

# Colours are BGR. Links follow the paper's Fig. 9: UAV-GP purple, UAV-UAV green; a link of either
# kind that its co-channel neighbours limit (docs/model.md §14: its SINR factor below its
# sensitivity factor) is orange.
LINK_UG_BGR = (200, 50, 150)
LINK_UU_BGR = (50, 165, 30)
LINK_LIMITED_BGR = (0, 130, 255)
NFZ_BGR = (40, 40, 215)
NFZ_FILL_ALPHA = 0.33
GP_COVERED_BGR = (0, 180, 240)
GP_EDGE_BGR = (40, 40, 40)
GP_TRAIL_BGR = (150, 150, 150)
DEAD_BGR = (120, 120, 120)
TEXT_BGR = (30, 30, 30)
HEADER_BG = (236, 236, 236)
PAGE_BG = (250, 250, 250)
VISIT_LOW_BGR = np.array([252, 252, 252], np.float32)  # unvisited cell
VISIT_HIGH_BGR = np.array([170, 120, 70], np.float32)  # most visited cell (steel blue)
# Per-UAV colours: far from the link, zone and GP colours (tab10 without red/green/purple/orange).
UAV_BGR = [(180, 119, 31), (194, 119, 227), (75, 86, 140), (207, 190, 23), (120, 40, 0), (34, 189, 188),
           (128, 128, 0), (0, 84, 160), (255, 160, 90), (90, 60, 30), (170, 170, 60), (160, 110, 230),
           (60, 120, 190), (140, 180, 40), (200, 200, 120), (20, 60, 110)]


def uav_colour(i: int) -> tuple[int, int, int]:
    return UAV_BGR[i % len(UAV_BGR)]


def stack_frames(frames, config: RelayConfig) -> dict[str, np.ndarray]:
    """A list of Recorder frame dicts (or already-stacked arrays) -> name -> (T, V, ...).

    Frames recorded before the altitude and LoS keys existed (an older .npz) lack them;
    they get what those recordings showed (`with_defaults`)."""
    if isinstance(frames, dict):
        arrays = with_defaults(dict(frames), config)
    else:
        frames = list(frames)
        if not frames:
            raise ValueError("no frames to render: record at least one frame")
        keys = [k for k in FRAME_KEYS if k in frames[0]]
        arrays = with_defaults({k: np.stack([np.asarray(f[k]) for f in frames]) for k in keys}, config)
    missing = [k for k in FRAME_KEYS if k not in arrays]
    if missing:
        raise ValueError(f"frames lack {missing}; a frame needs all of {FRAME_KEYS}")
    T, V = arrays["t"].shape[:2]
    bad = [k for k in FRAME_KEYS if arrays[k].shape[:2] != (T, V)]
    if bad:
        raise ValueError(f"frame arrays {bad} do not share the leading (T, V) = {(T, V)} axes")
    return arrays


def with_defaults(arrays: dict[str, np.ndarray], config: RelayConfig) -> dict[str, np.ndarray]:
    """`arrays` plus the keys older recordings lack, as they were then: every UAV at
    uav_altitude_m, every established link line-of-sight (free space) and none interference-limited."""
    if "uav_alt" not in arrays and "uav_pos" in arrays:
        arrays["uav_alt"] = np.full(arrays["uav_pos"].shape[:3], config.uav_altitude_m, np.float32)
    if "los_ug" not in arrays and "link_ug" in arrays:
        arrays["los_ug"] = np.asarray(arrays["link_ug"], bool).copy()
    for limited, links in (("limited_ug", "link_ug"), ("limited_uu", "link_uu")):
        if limited not in arrays and links in arrays:
            arrays[limited] = np.zeros(np.shape(arrays[links]), bool)
    return arrays


def grid_shape(n_tiles: int) -> tuple[int, int]:
    """(rows, cols) of the tile grid: as square as possible, wider than tall (4 -> 2x2, 3 -> 2x2, 2 -> 1x2)."""
    cols = math.ceil(math.sqrt(n_tiles))
    return math.ceil(n_tiles / cols), cols


MIN_FONT = 0.34  # Hershey simplex at this scale has ~7 px capitals: the smallest we call readable
TITLE_TEMPLATE = "world 15  step 1000/1000  episode 10      map 10 x 10 km"
METRICS_TEMPLATES = (  # the metrics line, or two lines where one would be too small
    ("reward +0.00 (return +000.0)   coverage 100%   relay connectivity 100%   energy 00.0 mAh (00000 total)",),
    ("reward +0.00 (return +000.0)   energy 00.0 mAh (00000 total)", "coverage 100%   relay connectivity 100%"))
# A UAV's marker radius is scaled from ALT_SCALE[0] at alt_min_m to ALT_SCALE[1] at alt_max_m
# (altitude_mode="action"): a higher UAV looks nearer the viewer above the map.
ALT_SCALE = (0.7, 1.4)


def legend(config: RelayConfig) -> tuple[tuple[str, str], ...]:
    """The legend's (icon kind, text) entries for what a tile of `config` shows: an
    altitude entry where the UAVs choose their altitude, with channel="a2g" the two
    UAV-GP link styles (LoS solid, NLoS dashed) in place of the one, and with
    interference="cochannel" the colour of interference-limited links."""
    alt = (("alt", f"altitude {config.alt_min_m:g}-{config.alt_max_m:g} m"),) if config.altitude_control else ()
    ug = ((("ug_los", "UAV-GP link, LoS"), ("ug", "UAV-GP link, NLoS")) if config.channel == "a2g"
          else (("ug", "UAV-GP link"),))
    limited = (("limited", "link, SINR-limited"),) if config.cochannel else ()
    return (("uav", "UAV (heading)"), *alt, ("dead", "dead UAV"), ("gp_cov", "GP covered"), ("gp", "GP not covered"),
            *ug, ("uu", "UAV-UAV link"), *limited, ("nfz", "no-fly zone"), ("bat", "battery, dBm"))


def altitude_scale(alt_m: np.ndarray, config: RelayConfig) -> np.ndarray:
    """Marker radius factor per UAV (ALT_SCALE over [alt_min_m, alt_max_m]); 1 at fixed altitude."""
    alt_m = np.asarray(alt_m, np.float64)
    if not config.altitude_control:
        return np.ones_like(alt_m)
    frac = np.clip((alt_m - config.alt_min_m) / (config.alt_max_m - config.alt_min_m), 0.0, 1.0)
    return ALT_SCALE[0] + frac * (ALT_SCALE[1] - ALT_SCALE[0])


def text_width(text: str, scale: float = 1.0) -> int:
    return cv2.getTextSize(text, FONT, scale, 1)[0][0]


def fit_font(texts, width: float, scale: float) -> float:
    """`scale`, raised to MIN_FONT on small tiles, lowered so every text fits `width`."""
    return min(max(scale, MIN_FONT), width / max(text_width(t) for t in texts))


class TileLayout:
    """Where things go in a `size` x `size` tile: header (title + metrics), map square,
    visit scale and UAV names right of it, legend (`legend(config)`'s entries) under it.
    Lengths scale with the tile; fonts too, but never below MIN_FONT where they fit (small
    tiles get a 2-line metrics header and a 3-column legend)."""

    def __init__(self, size: int, legend: tuple[tuple[str, str], ...]) -> None:
        if not 120 <= size <= 4096:
            raise ValueError(f"tile size must be in [120, 4096] pixels, got {size}")
        S = self.size = int(size)
        self.map_x0 = round(0.025 * S)
        pad, width = max(2, round(0.01 * S)), S - 2 * self.map_x0
        self.title_font = fit_font([TITLE_TEMPLATE], width, 0.55 * S / 720)
        one = fit_font(METRICS_TEMPLATES[0], width, 0.45 * S / 720)
        self.metrics_lines = METRICS_TEMPLATES[0] if one >= MIN_FONT else METRICS_TEMPLATES[1]
        self.metrics_font = fit_font(self.metrics_lines, width, 0.45 * S / 720)
        cap = lambda f: 22 * f  # noqa: E731 - Hershey simplex capital height at scale f
        self.baselines = [pad + cap(self.title_font)]
        for _ in self.metrics_lines:
            self.baselines.append(self.baselines[-1] + 0.8 * cap(self.title_font) + cap(self.metrics_font))
        self.header_px = round(self.baselines[-1] + 0.9 * cap(self.metrics_font))
        self.legend = legend
        texts = [t for _, t in legend]
        self.legend_cols = 4 if fit_font(texts, width / 4 - 0.07 * S, 0.42 * S / 720) >= MIN_FONT else 3
        self.legend_font = fit_font(texts, width / self.legend_cols - 0.07 * S, 0.42 * S / 720)
        rows = math.ceil(len(legend) / self.legend_cols)
        self.legend_row_px = max(0.035 * S, 1.9 * cap(self.legend_font))
        self.legend_px = round(rows * self.legend_row_px + pad)
        self.map_px = min(S - self.header_px - self.legend_px, round(0.86 * S))
        self.map_y0 = self.header_px
        self.label_font = fit_font(["1000"], S - self.map_x0 - self.map_px - 0.05 * S, 0.36 * S / 720)

    def unit(self, frac: float, lo: float = 1.0) -> float:
        """A length of `frac` map sides in pixels, at least `lo`."""
        return max(lo, frac * self.map_px)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """Map positions (..., 2) -> pixel-centre coordinates (..., 2) as float (col, row)."""
        m = self.map_px
        col = self.map_x0 - 0.5 + xy[..., 0] * m
        row = self.map_y0 - 0.5 + (1.0 - xy[..., 1]) * m
        return np.stack([col, row], -1)

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """(col, row) of the pixel holding map point (x, y)."""
        m = self.map_px
        return int(math.floor(self.map_x0 + x * m)), int(math.floor(self.map_y0 + (1.0 - y) * m))


def fixed_point(p: np.ndarray) -> np.ndarray:
    """Float pixel coordinates -> int32 fixed point for cv2's `shift` argument."""
    return np.rint(np.asarray(p, np.float64) * ONE).astype(np.int32)


def put_text(img, s: str, org, scale: float, colour=TEXT_BGR, thickness: int = 1) -> None:
    cv2.putText(img, s, (int(org[0]), int(org[1])), FONT, scale, colour, thickness, AA)


def dart(centre: np.ndarray, heading: np.ndarray, r: float) -> np.ndarray:
    """Arrow-head polygon (4, 2) pointing along `heading` (image coordinates, unit)."""
    hx, hy = heading
    nx, ny = -hy, hx
    shape = np.array([[1.0, 0.0], [-0.7, 0.65], [-0.3, 0.0], [-0.7, -0.65]]) * r
    return centre + shape[:, :1] * np.array([hx, hy]) + shape[:, 1:] * np.array([nx, ny])


def draw_cross(img, c: np.ndarray, r: float, colour, thickness: int) -> None:
    for d in (np.array([r, r]), np.array([r, -r])):
        cv2.line(img, tuple(fixed_point(c - d)), tuple(fixed_point(c + d)), colour, thickness, AA, SHIFT)


def link_segments(p0: np.ndarray, p1: np.ndarray, solid: bool, dash: float, gap: float) -> np.ndarray:
    """Strokes (S, 2, 2) of a link p0 -> p1: the whole segment, or its dashes."""
    return np.stack([p0, p1])[None] if solid else dash_segments(p0, p1, dash, gap)


def dash_segments(p0: np.ndarray, p1: np.ndarray, dash: float, gap: float) -> np.ndarray:
    """Dashes (S, 2, 2) of the segment p0 -> p1 (float px), symmetric about its midpoint,
    so a dash always covers the midpoint."""
    d = p1 - p0
    length = float(np.hypot(d[0], d[1]))
    if length < 1e-6:
        return np.zeros((0, 2, 2))
    u = d / length
    period = dash + gap
    n = int((length / 2 + dash / 2) // period)
    centres = length / 2 + period * np.arange(-n, n + 1)
    a = np.clip(centres - dash / 2, 0, length)
    b = np.clip(centres + dash / 2, 0, length)
    keep = b > a
    return np.stack([p0 + a[keep, None] * u, p0 + b[keep, None] * u], 1)


def blend_mask(img: np.ndarray, mask: np.ndarray, colour) -> None:
    """img = img * (1 - a) + colour * a where a = mask / 255, only where mask > 0 (in place)."""
    pts = cv2.findNonZero(mask)  # (x, y) points; much faster than np.nonzero
    if pts is None:
        return
    pts = pts.reshape(-1, 2)
    xs, ys = pts[:, 0], pts[:, 1]
    a = mask[ys, xs].astype(np.uint16)[:, None]
    col = np.array(colour, np.uint16)[None, :]
    img[ys, xs] = ((img[ys, xs].astype(np.uint16) * (255 - a) + col * a + 127) // 255).astype(np.uint8)


class Derived:
    """Per-frame facts that need history: episode starts, headings, running totals."""

    def __init__(self, a: dict[str, np.ndarray], config: RelayConfig) -> None:
        t, done = a["t"], a["done"].astype(bool)
        T, V = t.shape
        new = np.ones((T, V), bool)
        new[1:] = done[:-1] | (t[1:] <= t[:-1])
        self.episode = np.cumsum(new, 0) - 1  # (T, V) episode number within the recording
        idx = np.where(new, np.arange(T)[:, None], 0)
        self.start = np.maximum.accumulate(idx, 0)  # (T, V) first frame of the frame's episode
        self.ret = self._episode_cumsum(a["reward"])  # return so far in the episode
        self.energy = self._episode_cumsum(a["energy_mah"])  # mAh spent so far in the episode
        # heading: direction of the last motion in the episode, image coordinates (y down)
        pos = a["uav_pos"].astype(np.float64)
        head = np.zeros(pos.shape)
        head[..., 1] = -1.0  # before any motion: north
        for k in range(1, T):
            d = pos[k] - pos[k - 1]
            d[..., 1] *= -1
            n = np.hypot(d[..., 0], d[..., 1])
            moved = (n > 1e-7) & ~new[k][:, None]
            head[k] = np.where(new[k][:, None, None], head[0], head[k - 1])
            head[k] = np.where(moved[..., None], d / np.maximum(n, 1e-12)[..., None], head[k])
        self.heading = head
        self.explore = a["explore"]

    def _episode_cumsum(self, x: np.ndarray) -> np.ndarray:
        cs = np.cumsum(np.asarray(x, np.float64), 0)
        before = cs - x
        return cs - np.take_along_axis(before, self.start, 0)
