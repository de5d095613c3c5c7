"""`render()` for the live interfaces (Gymnasium, vector, PettingZoo): the off-screen
renderer drawing the worlds as they are now.

A `LiveView` records the chosen worlds of a running RelayEnv after each reset and step
(the Recorder, keeping at most one episode of frames so the header's return and the trails
are those of the current episode) and draws the latest frame on demand, one RGB image
(H, W, 3) uint8 per world, as Gymnasium's "rgb_array" mode specifies. After a step that
ended an episode the image shows that episode's last state (the step's final observation).
"""

from __future__ import annotations

import numpy as np

RENDER_FPS = 20  # the video rate of `tirelay render`, and metadata["render_fps"] of every interface
DEFAULT_SIZE = 360  # pixels per world tile: readable, and cheap enough to draw every step


def check_render_mode(render_mode: str | None, allowed: list[str]) -> None:
    if render_mode is not None and render_mode not in allowed:
        raise ValueError(f"render_mode must be None or one of {allowed}, got {render_mode!r}")


class LiveView:
    """Frames of `worlds` of `env`, drawn at `size` pixels per world with `trail_steps` of trails."""

    def __init__(self, env, worlds: list[int], size: int = DEFAULT_SIZE, trail_steps: int = 20) -> None:
        from tirelay.render.recorder import Recorder

        if size % 2 or not 120 <= size <= 4096:
            raise ValueError(f"render size must be an even number of pixels in [120, 4096], got {size}")
        self.recorder = Recorder(env, worlds)
        self.config = env.config
        self.size, self.trail_steps = int(size), int(trail_steps)
        self._keep = self.config.max_steps + 1

    def reset(self, state) -> None:
        """After the env's reset (its state tensor): a new history."""
        self.recorder.frames.clear()
        self.recorder.capture(state)

    def step(self, result) -> None:
        """After the env's step (its StepResult)."""
        frames = self.recorder.frames
        self.recorder.capture(result)
        if len(frames) > self._keep:  # a world's current episode lies in the last max_steps + 1 frames
            del frames[: len(frames) - self._keep]

    def images(self) -> list[np.ndarray]:
        """The latest frame of each recorded world: RGB (size, size, 3) uint8 (the renderer
        splits the history at each world's episode boundaries)."""
        from tirelay.render import Renderer

        frames = self.recorder.frames
        if not frames:
            raise RuntimeError("nothing to render yet: call reset() first")
        r = Renderer(frames, self.config, size=self.size, trail_steps=self.trail_steps,
                     world_ids=self.recorder.worlds)
        return [np.ascontiguousarray(r.tile(r.T - 1, v)[:, :, ::-1]) for v in range(r.V)]
