"""Top-down pictures of recorded worlds: Recorder frames -> BGR uint8 images (OpenCV).

Pure functions of the Recorder's arrays (`Recorder.arrays()`, or a list of frame dicts):
no env, no Taichi. A `Renderer` draws one square tile per world and step; `frame(k)` tiles
all recorded worlds in a grid, `strip(ks)` puts several frames side by side.

Map units: positions are in [0, 1]^2 with y **up**. A tile draws the map as a square of
`map_px` pixels with its top-left pixel at (map_x0, map_y0); map point (x, y) lies in the
pixel at column `floor(map_x0 + x * map_px)`, row `floor(map_y0 + (1 - y) * map_px)`
(`TileLayout.pixel`). The explore grid's cell (i, j) (x selects i) covers
[i/C, (i+1)/C) x [j/C, (j+1)/C).

What a tile shows: header (step, reward and return so far, coverage, relay connectivity,
energy); the explore grid shaded by visit count (log scale up to N * max_steps); no-fly
zones as translucent red discs; GPs as squares (gold: covered, hollow: not) with trails;
UAVs as darts pointing along their last motion, in per-UAV colours, with trails, a
battery bar and the transmit power; established UAV-GP links as purple and UAV-UAV links
as green dashed lines whose opacity is the link probability; dead UAVs as grey crosses;
a legend, a visit-count scale and the UAV colours. With altitude_mode="action" a UAV's
dart grows with its altitude (parts.ALT_SCALE) and its label adds the altitude in metres;
with channel="a2g" line-of-sight UAV-GP links are solid and NLoS ones dashed; with
interference="cochannel" a link its co-channel neighbours limit (its SINR factor below its
sensitivity factor, docs/model.md §14) is orange, whatever its kind.

Speed: the map background (explore shading with the zones blended in) is kept per world
and episode and only the cells whose count changed are redrawn; links are drawn as
alpha masks and blended once per kind per frame.

The parts (colours, fonts, the tile layout, drawing primitives, per-frame history) live
in `tirelay.render.parts`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from tirelay.config import RelayConfig
from tirelay.render.parts import (AA, ALT_SCALE, DEAD_BGR, GP_COVERED_BGR, GP_EDGE_BGR, GP_TRAIL_BGR, HEADER_BG,
                                  LINK_LIMITED_BGR, LINK_UG_BGR, LINK_UU_BGR, NFZ_BGR, NFZ_FILL_ALPHA, ONE, PAGE_BG, SHIFT,
                                  VISIT_HIGH_BGR, VISIT_LOW_BGR, Derived, TileLayout, altitude_scale, blend_mask,
                                  dart, draw_cross, fixed_point, grid_shape, legend, link_segments,
                                  put_text, stack_frames, text_width, uav_colour)

__all__ = ["Renderer", "DEAD_BGR", "LINK_LIMITED_BGR", "LINK_UG_BGR", "LINK_UU_BGR", "uav_colour"]


class Renderer:
    """Draws recorded frames. `frames`: Recorder.arrays() / Recorder.frames (T, V, ...).

    `size`: side of one world's tile in pixels (a frame of V worlds is rows*size x cols*size).
    `trail_steps`: how many past steps of motion the trails show. `world_ids`: the env's
    indices of the recorded worlds, for the headers (Recorder.worlds; default 0..V-1).
    """

    def __init__(self, frames, config: RelayConfig, size: int = 720, trail_steps: int = 40,
                 world_ids: list[int] | None = None) -> None:
        self.a = a = stack_frames(frames, config)
        self.config = config
        self.T, self.V = a["t"].shape
        self.N, self.M = a["uav_pos"].shape[2], a["gp_pos"].shape[2]
        if (self.N, self.M) != (config.n_uavs, config.n_ground):
            raise ValueError(f"frames hold {self.N} UAVs and {self.M} GPs but the config says "
                             f"n_uavs={config.n_uavs}, n_ground={config.n_ground}")
        if trail_steps < 0:
            raise ValueError(f"trail_steps must be >= 0, got {trail_steps}")
        self.world_ids = list(range(self.V)) if world_ids is None else [int(w) for w in world_ids]
        if len(self.world_ids) != self.V:
            raise ValueError(f"world_ids names {len(self.world_ids)} worlds but the frames hold {self.V}")
        self.L = L = TileLayout(int(size), legend(config))
        self.trail_steps = int(trail_steps)
        self.d = Derived(a, config)
        self.C = a["explore"].shape[-1]
        self.visit_cap = max(2, config.n_uavs * config.max_steps)
        self.uav_px = L.to_px(a["uav_pos"].astype(np.float64))
        self.gp_px = L.to_px(a["gp_pos"].astype(np.float64))
        self.rows, self.cols = grid_shape(self.V)
        # pixel -> explore cell (x index from columns, y index from rows), shared by all worlds
        m, C = L.map_px, self.C
        centres = (np.arange(m) + 0.5) / m
        self._cell_of_col = np.minimum((centres * C).astype(int), C - 1)
        self._cell_of_row = np.minimum(((1.0 - centres) * C).astype(int), C - 1)
        self._col_span = [self._span(self._cell_of_col, i) for i in range(C)]
        self._row_span = [self._span(self._cell_of_row, j) for j in range(C)]
        self._lut = self._visit_colours(int(a["explore"].max(initial=0)) + 2 * self.N + 1)
        self._chrome = self._draw_chrome()
        self._bg: dict[int, dict] = {}

    @staticmethod
    def _span(cell_of: np.ndarray, i: int) -> tuple[int, int]:
        """Pixels [lo, hi) of the map ROI that belong to cell i along one axis."""
        hit = np.flatnonzero(cell_of == i)
        return (int(hit[0]), int(hit[-1]) + 1) if hit.size else (0, 0)

    # ------------------------------------------------------------------ public
    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return self.rows * self.L.size, self.cols * self.L.size, 3

    def frame(self, k: int, out: np.ndarray | None = None) -> np.ndarray:
        """All recorded worlds at frame k, tiled (rows*size, cols*size, 3) uint8 BGR."""
        S = self.L.size
        out = np.full(self.frame_shape, 255, np.uint8) if out is None else out
        for v in range(self.V):
            r, c = divmod(v, self.cols)
            self.tile(k, v, out=out[r * S:(r + 1) * S, c * S:(c + 1) * S])
        return out

    def strip(self, ks: list[int], gap: int = 8) -> np.ndarray:
        """Frames ks side by side, separated by `gap` white columns."""
        if not ks:
            raise ValueError("strip needs at least one frame index")
        h, w, _ = self.frame_shape
        out = np.full((h, len(ks) * w + (len(ks) - 1) * gap, 3), 255, np.uint8)
        for n, k in enumerate(ks):
            self.frame(k, out=out[:, n * (w + gap):n * (w + gap) + w])
        return out

    def tile(self, k: int, v: int, out: np.ndarray | None = None) -> np.ndarray:
        """World v (index into the recorded worlds) at frame k: (size, size, 3) uint8 BGR."""
        if not 0 <= k < self.T:
            raise ValueError(f"frame index must be in [0, {self.T}), got {k}")
        if not 0 <= v < self.V:
            raise ValueError(f"world index must be in [0, {self.V}), got {v}")
        img = out if out is not None else np.empty((self.L.size, self.L.size, 3), np.uint8)
        np.copyto(img, self._background(k, v))
        self._draw_trails(img, k, v)
        self._draw_links(img, k, v)
        self._draw_gps(img, k, v)
        self._draw_uavs(img, k, v)
        self._draw_header(img, k, v)
        return img

    # ------------------------------------------------------------- static parts
    def _visit_colours(self, n: int) -> np.ndarray:
        """(n, 3) float32 colour of a cell visited 0..n-1 times (log scale up to visit_cap)."""
        level = np.clip(np.log1p(np.arange(n)) / math.log1p(self.visit_cap), 0, 1)[:, None]
        return (VISIT_LOW_BGR * (1 - level) + VISIT_HIGH_BGR * level).astype(np.float32)

    def _draw_chrome(self) -> np.ndarray:
        """Everything that never changes: page, header band, legend, visit scale, UAV colours."""
        L, S = self.L, self.L.size
        img = np.full((S, S, 3), PAGE_BG, np.uint8)
        img[:L.header_px] = HEADER_BG
        x0, y0, m = L.map_x0, L.map_y0, L.map_px
        cv2.rectangle(img, (0, 0), (S - 1, S - 1), (200, 200, 200), 1)
        km = self.config.area_m / 1000
        label = f"map {km:g} x {km:g} km"
        f = L.title_font * 0.85
        put_text(img, label, (S - L.map_x0 - text_width(label, f), L.baselines[0]), f)
        # legend under the map, row by row
        f, fl = L.legend_font, L.label_font
        cols, rh = L.legend_cols, L.legend_row_px
        cw = (S - 2 * x0) / cols
        for n, (kind, text) in enumerate(L.legend):
            c = np.array([x0 + (n % cols) * cw + 0.03 * S, y0 + m + (n // cols + 0.6) * rh])
            self._legend_icon(img, kind, c, 0.016 * S)
            put_text(img, text, (c[0] + 0.03 * S, c[1] + 11 * f), f)
        # visit-count scale, right of the map
        bx, bw = x0 + m + 0.02 * S, max(4, round(0.018 * S))
        by0, by1 = y0 + 0.06 * m, y0 + 0.5 * m
        put_text(img, "visits", (bx - 0.01 * S, by0 - 0.012 * S), fl)
        cap = self.visit_cap
        rows = np.arange(int(by0), int(by1))
        level = 1 - (rows - by0) / (by1 - by0)
        col = VISIT_LOW_BGR * (1 - level[:, None]) + VISIT_HIGH_BGR * level[:, None]
        img[int(by0):int(by1), int(bx):int(bx) + bw] = col[:, None, :].astype(np.uint8)
        cv2.rectangle(img, (int(bx), int(by0)), (int(bx) + bw, int(by1)), GP_EDGE_BGR, 1)
        for count in (1, 10, 100, 1000):
            if count <= cap:
                yy = by1 - (by1 - by0) * math.log1p(count) / math.log1p(cap)
                put_text(img, str(count), (bx + bw + 3, yy + 0.006 * S), fl)
        # UAV colours, below the scale
        for i in range(self.N):
            yy = y0 + 0.58 * m + i * min(0.045 * S, 0.4 * m / max(self.N, 1))
            c = np.array([bx + 0.012 * S, yy])
            cv2.fillPoly(img, [fixed_point(dart(c, np.array([0.0, -1.0]), 0.014 * S))], uav_colour(i), AA, SHIFT)
            put_text(img, f"uav_{i}", (bx + 0.03 * S, yy + 0.006 * S), fl)
        return img

    def _legend_icon(self, img, kind: str, c: np.ndarray, r: float) -> None:
        t = max(1, round(0.003 * self.L.size))
        if kind == "uav":
            pts = fixed_point(dart(c, np.array([0.0, -1.0]), r))
            cv2.fillPoly(img, [pts], uav_colour(0), AA, SHIFT)
            cv2.polylines(img, [pts], True, GP_EDGE_BGR, 1, AA, SHIFT)
        elif kind == "dead":
            draw_cross(img, c, 0.7 * r, DEAD_BGR, t + 1)
        elif kind in ("gp", "gp_cov"):
            h = 0.6 * r
            fill = GP_COVERED_BGR if kind == "gp_cov" else (255, 255, 255)
            cv2.rectangle(img, tuple(fixed_point(c - h)), tuple(fixed_point(c + h)), fill, -1, AA, SHIFT)
            cv2.rectangle(img, tuple(fixed_point(c - h)), tuple(fixed_point(c + h)), GP_EDGE_BGR, 1, AA, SHIFT)
        elif kind in ("ug", "ug_los", "uu", "limited"):
            segs = link_segments(c - [1.2 * r, 0], c + [1.2 * r, 0], kind == "ug_los", 0.6 * r, 0.4 * r)
            colour = {"uu": LINK_UU_BGR, "limited": LINK_LIMITED_BGR}.get(kind, LINK_UG_BGR)
            cv2.polylines(img, list(fixed_point(segs)), False, colour, t, AA, SHIFT)
        elif kind == "alt":  # the lowest and the highest UAV's dart, side by side
            for scale, dx in ((ALT_SCALE[0], -0.75), (ALT_SCALE[1], 0.45)):
                pts = fixed_point(dart(c + [dx * r, 0.15 * r], np.array([0.0, -1.0]), 0.8 * scale * r))
                cv2.fillPoly(img, [pts], uav_colour(0), AA, SHIFT)
                cv2.polylines(img, [pts], True, GP_EDGE_BGR, 1, AA, SHIFT)
        elif kind == "nfz":
            roi = img[int(c[1] - r) - 1:int(c[1] + r) + 2, int(c[0] - r) - 1:int(c[0] + r) + 2]
            mask = np.zeros(roi.shape[:2], np.uint8)
            local = c - [int(c[0] - r) - 1, int(c[1] - r) - 1]
            cv2.circle(mask, tuple(fixed_point(local)), int(r * ONE), int(255 * NFZ_FILL_ALPHA), -1, AA, SHIFT)
            blend_mask(roi, mask, NFZ_BGR)
            cv2.circle(roi, tuple(fixed_point(local)), int(r * ONE), NFZ_BGR, 1, AA, SHIFT)
        elif kind == "bat":
            w, h = 1.6 * r, 0.45 * r
            cv2.rectangle(img, tuple(fixed_point(c - [w / 2, h / 2])), tuple(fixed_point(c + [w / 2, h / 2])), (255, 255, 255), -1, AA, SHIFT)
            cv2.rectangle(img, tuple(fixed_point(c - [w / 2, h / 2])), tuple(fixed_point(c + [w * 0.15, h / 2])), (60, 180, 60), -1, AA, SHIFT)
            cv2.rectangle(img, tuple(fixed_point(c - [w / 2, h / 2])), tuple(fixed_point(c + [w / 2, h / 2])), GP_EDGE_BGR, 1, AA, SHIFT)

    def _background(self, k: int, v: int) -> np.ndarray:
        """Chrome + map for world v at frame k: rebuilt per episode, then only changed cells."""
        ep = int(self.d.episode[k, v])
        grid = self.d.explore[k, v]
        cache = self._bg.get(v)
        if cache is None or cache["episode"] != ep:
            cache = self._new_background(k, v, ep)
            self._bg[v] = cache
        changed = np.argwhere(grid != cache["grid"])
        if len(changed):
            L = self.L
            mp = cache["img"][L.map_y0:L.map_y0 + L.map_px, L.map_x0:L.map_x0 + L.map_px]
            lut = self._lut_for(grid)
            for i, j in changed:
                (c0, c1), (r0, r1) = self._col_span[i], self._row_span[j]
                colour = lut[grid[i, j]]
                blended = colour * cache["keep"][r0:r1, c0:c1, None] + cache["zone"][r0:r1, c0:c1]
                mp[r0:r1, c0:c1] = (blended + 0.5).astype(np.uint8)
            cache["grid"] = grid.copy()
        return cache["img"]

    def _lut_for(self, grid: np.ndarray) -> np.ndarray:
        top = int(grid.max(initial=0))
        if top >= len(self._lut):
            self._lut = self._visit_colours(2 * top + 1)
        return self._lut

    def _new_background(self, k: int, v: int, ep: int) -> dict:
        L = self.L
        m, grid = L.map_px, self.d.explore[k, v]
        # zones: alpha (fill + rim) and premultiplied colour, in map-ROI pixels
        zones = self.a["nfz"][k, v, : int(self.a["nfz_count"][k, v])].astype(np.float64)
        fill = np.zeros((m, m), np.uint8)
        rim = np.zeros((m, m), np.uint8)
        rim_t = max(1, round(0.003 * L.size))
        for cx, cy, r in zones:
            c = fixed_point([cx * m - 0.5, (1 - cy) * m - 0.5])
            cv2.circle(fill, tuple(c), int(round(r * m * ONE)), 255, -1, AA, SHIFT)
            cv2.circle(rim, tuple(c), int(round(r * m * ONE)), 255, rim_t, AA, SHIFT)
        alpha = np.maximum(fill * (NFZ_FILL_ALPHA / 255), rim * (0.85 / 255)).astype(np.float32)
        zone = alpha[..., None] * np.array(NFZ_BGR, np.float32)
        keep = 1.0 - alpha
        img = self._chrome.copy()
        cells = self._lut_for(grid)[grid[self._cell_of_col[None, :], self._cell_of_row[:, None]]]
        img[L.map_y0:L.map_y0 + m, L.map_x0:L.map_x0 + m] = (cells * keep[..., None] + zone + 0.5).astype(np.uint8)
        cv2.rectangle(img, (L.map_x0 - 1, L.map_y0 - 1), (L.map_x0 + m, L.map_y0 + m), (110, 110, 110), 1)
        return {"episode": ep, "img": img, "grid": grid.copy(), "keep": keep, "zone": zone}

    # ------------------------------------------------------------ dynamic parts
    def _trail(self, px: np.ndarray, k: int, v: int, j: int) -> np.ndarray:
        k0 = max(int(self.d.start[k, v]), k - self.trail_steps)
        return px[k0:k + 1, v, j]

    def _draw_trails(self, img, k: int, v: int) -> None:
        if self.trail_steps == 0 or k == self.d.start[k, v]:
            return
        t = max(1, round(0.0025 * self.L.size))
        gps = [fixed_point(self._trail(self.gp_px, k, v, j)) for j in range(self.M)]
        cv2.polylines(img, gps, False, GP_TRAIL_BGR, 1, AA, SHIFT)
        for i in range(self.N):
            colour = tuple(int(0.6 * c + 0.4 * 255) for c in uav_colour(i))  # lighter, opaque
            cv2.polylines(img, [fixed_point(self._trail(self.uav_px, k, v, i))], False, colour, t, AA, SHIFT)

    def _draw_links(self, img, k: int, v: int) -> None:
        a, L = self.a, self.L
        ug, uu = np.argwhere(a["link_ug"][k, v]), np.argwhere(np.triu(a["link_uu"][k, v], 1))
        if len(ug) == 0 and len(uu) == 0:
            return
        m = L.map_px
        roi = img[L.map_y0:L.map_y0 + m, L.map_x0:L.map_x0 + m]
        off = np.array([L.map_x0, L.map_y0])
        dash, gap = L.unit(0.016, 4), L.unit(0.011, 3)
        t = max(2, round(0.0028 * L.size))
        # a solid line for a UAV-GP link in line of sight, only where the channel has NLoS ones
        los_ug = a["los_ug"][k, v] if self.config.channel == "a2g" else np.zeros_like(a["los_ug"][k, v])
        no_los = np.zeros((self.N, self.N), bool)
        # UAV-UAV links last: fewer, and the relay backbone should not hide under GP links; each kind's
        # interference-limited links (docs/model.md §14) after its others, in their own colour
        lim_ug, lim_uu = a["limited_ug"][k, v], a["limited_uu"][k, v]
        for pairs, probs, solid, ends, colour in (
                (ug[~lim_ug[tuple(ug.T)]], a["p_ug"][k, v], los_ug, self.gp_px, LINK_UG_BGR),
                (ug[lim_ug[tuple(ug.T)]], a["p_ug"][k, v], los_ug, self.gp_px, LINK_LIMITED_BGR),
                (uu[~lim_uu[tuple(uu.T)]], a["p_uu"][k, v], no_los, self.uav_px, LINK_UU_BGR),
                (uu[lim_uu[tuple(uu.T)]], a["p_uu"][k, v], no_los, self.uav_px, LINK_LIMITED_BGR)):
            if len(pairs) == 0:
                continue
            mask = np.zeros((m, m), np.uint8)  # alpha of this link kind, blended once
            for i, j in pairs:
                segs = link_segments(self.uav_px[k, v, i] - off, ends[k, v, j] - off, solid[i, j], dash, gap)
                level = int(round(255 * float(np.clip(probs[i, j], 0.0, 1.0))))
                if len(segs) and level:
                    cv2.polylines(mask, list(fixed_point(segs)), False, level, t, AA, SHIFT)
            blend_mask(roi, mask, colour)

    def _draw_gps(self, img, k: int, v: int) -> None:
        h = self.L.unit(0.011, 3)
        covered = self.a["covered"][k, v]
        for j in range(self.M):
            c = self.gp_px[k, v, j]
            p0, p1 = tuple(fixed_point(c - h)), tuple(fixed_point(c + h))
            cv2.rectangle(img, p0, p1, GP_COVERED_BGR if covered[j] else (255, 255, 255), -1, AA, SHIFT)
            cv2.rectangle(img, p0, p1, GP_EDGE_BGR, 1, AA, SHIFT)

    def _draw_uavs(self, img, k: int, v: int) -> None:
        a, L = self.a, self.L
        alt = a["uav_alt"][k, v]
        r_dead = L.unit(0.021, 5)  # a lost UAV's cross is on the ground: no altitude scaling
        radii = [L.unit(0.021 * s, 5) for s in altitude_scale(alt, self.config)]  # >= 5 px: visible
        bw, bh = L.unit(0.05, 8), L.unit(0.008, 3)
        f = L.label_font
        for i in range(self.N):
            c, r = self.uav_px[k, v, i], float(radii[i])
            if not a["alive"][k, v, i]:
                draw_cross(img, c, 0.6 * r_dead, DEAD_BGR, max(2, round(0.004 * L.size)))
                continue
            pts = fixed_point(dart(c, self.d.heading[k, v, i], r))
            cv2.fillPoly(img, [pts], uav_colour(i), AA, SHIFT)
            cv2.polylines(img, [pts], True, GP_EDGE_BGR, 1, AA, SHIFT)
            frac = float(np.clip(a["battery_frac"][k, v, i], 0, 1))
            b0 = c + [-bw / 2, -r - 0.4 * r - bh]
            full = (60, 180, 60) if frac > 0.5 else (0, 170, 240) if frac > 0.2 else (40, 40, 220)
            cv2.rectangle(img, tuple(fixed_point(b0)), tuple(fixed_point(b0 + [bw, bh])), (255, 255, 255), -1, AA, SHIFT)
            if frac > 0:
                cv2.rectangle(img, tuple(fixed_point(b0)), tuple(fixed_point(b0 + [bw * frac, bh])), full, -1, AA, SHIFT)
            cv2.rectangle(img, tuple(fixed_point(b0)), tuple(fixed_point(b0 + [bw, bh])), GP_EDGE_BGR, 1, AA, SHIFT)
            label = f"{a['power_dbm'][k, v, i]:.0f}dBm" + (f" {alt[i]:.0f}m" if self.config.altitude_control else "")
            put_text(img, label, c + [1.1 * r, 1.0 * r], f)

    def _draw_header(self, img, k: int, v: int) -> None:
        a, d, L = self.a, self.d, self.L
        title = f"world {self.world_ids[v]}  step {int(a['t'][k, v])}/{self.config.max_steps}  " \
                f"episode {int(d.episode[k, v])}"
        put_text(img, title, (L.map_x0, L.baselines[0]), L.title_font)
        values = {"reward": f"reward {a['reward'][k, v]:+.2f} (return {d.ret[k, v]:+.1f})",
                  "coverage": f"coverage {100 * a['coverage'][k, v]:.0f}%   relay connectivity "
                              f"{100 * a['connectivity'][k, v]:.0f}%",
                  "energy": f"energy {a['energy_mah'][k, v]:.1f} mAh ({d.energy[k, v]:.0f} total)"}
        lines = ([f"{values['reward']}   {values['coverage']}   {values['energy']}"] if len(L.metrics_lines) == 1
                 else [f"{values['reward']}   {values['energy']}", values["coverage"]])
        for text, y in zip(lines, L.baselines[1:]):
            put_text(img, text, (L.map_x0, y), L.metrics_font)
