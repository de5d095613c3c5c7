"""Pictures of the worlds: the Recorder captures what a renderer needs per step
(`recorder.py`), the Renderer draws top-down frames with OpenCV (`renderer.py`, its parts in
`parts.py`), `video.py` writes them atomically to MP4 (PyAV H.264 or OpenCV mp4v) and PNG,
and `live.py` serves the interfaces' render_mode="rgb_array".

`from tirelay.render import Renderer, Recorder` imports lazily: importing the package (as
`tirelay render --help` does for the codec names) loads neither OpenCV nor torch.
"""

_EXPORTS = {"Renderer": "renderer", "uav_colour": "renderer", "DEAD_BGR": "renderer", "LINK_UG_BGR": "renderer",
            "LINK_UU_BGR": "renderer", "LINK_LIMITED_BGR": "renderer", "Recorder": "recorder", "FRAME_KEYS": "recorder"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"tirelay.render.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'tirelay.render' has no attribute {name!r}")
