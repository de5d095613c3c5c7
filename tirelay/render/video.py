"""MP4 writers for rendered frames: H.264 through PyAV when installed, else OpenCV's mp4v.

Browsers play only H.264 (or newer codecs) in MP4; opencv-python-headless encodes MPEG-4
Part 2 (`mp4v`), which desktop players (VLC, mpv, ffplay) handle but browsers do not. So
`codec="auto"` uses PyAV's libx264 (`pip install av`, or the `tirelay[video]` extra) and
falls back to OpenCV. Either way the file appears atomically: frames go to a temporary
file in the same folder, renamed over `path` on `close()`; an error removes it.

    with open_video("media/rollout.mp4", fps=20, width=1440, height=1440) as video:
        for bgr in frames:        # (height, width, 3) uint8 BGR
            video.write(bgr)
    print(video.description)      # which writer was used
"""

from __future__ import annotations

import os
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np

from tirelay.io import publish_mode, reporting_failure

CODECS = ("auto", "h264", "mp4v")
INSTALL_HINT = "pip install av, or pip install -e '.[video]'"


class VideoWriterError(RuntimeError):
    """No MP4 writer could be opened (the message says what to do)."""


def pyav_h264_available() -> bool:
    """True when PyAV is installed and has an H.264 encoder."""
    try:
        import av
    except ImportError:
        return False
    return bool({"libx264", "h264"} & set(av.codecs_available))


def check_codec(codec: str) -> None:
    """Fail early (before any frame is drawn) where `codec` cannot be written here."""
    if codec not in CODECS:
        raise ValueError(f"codec must be one of {CODECS}, got {codec!r}")
    if codec == "h264" and not pyav_h264_available():
        raise VideoWriterError(f"H.264 needs PyAV with an H.264 encoder, which is not installed. Install PyAV "
                               f"({INSTALL_HINT}), or choose the mp4v codec.")


def _even(bgr: np.ndarray) -> np.ndarray:
    """yuv420p needs even sides: repeat the last row/column where a side is odd."""
    h, w = bgr.shape[:2]
    if h % 2 or w % 2:
        bgr = np.pad(bgr, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    return bgr


class _PyAVH264:
    """H.264 (libx264), yuv420p, `+faststart` so browsers start playing before the end."""

    def __init__(self, path: Path, fps: float, width: int, height: int, crf: int, preset: str) -> None:
        import av

        codec = "libx264" if "libx264" in av.codecs_available else "h264"
        self.container = av.open(str(path), mode="w", format="mp4", options={"movflags": "+faststart"})
        try:
            rate = Fraction(fps).limit_denominator(1001)
            self.stream = self.container.add_stream(codec, rate=rate)
            self.stream.width, self.stream.height = width, height
            self.stream.pix_fmt = "yuv420p"
            self.stream.codec_context.time_base = 1 / rate
            if codec == "libx264":
                self.stream.codec_context.options = {"crf": str(crf), "preset": preset}
        except Exception:
            self.container.close()
            raise
        self.description = f"PyAV {codec} (H.264, yuv420p, crf {crf}, preset {preset})"
        self._av, self._n = av, 0

    def write(self, bgr: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(bgr, format="bgr24")
        frame.pts = self._n
        self._n += 1
        self.container.mux(self.stream.encode(frame))

    def close(self) -> None:
        try:
            self.container.mux(self.stream.encode(None))  # flush delayed frames
        finally:
            self.container.close()

    def abort(self) -> None:
        try:
            self.container.close()
        except Exception:  # noqa: BLE001 - already failing; the temp file is removed anyway
            pass


class _OpenCVMp4v:
    """MPEG-4 Part 2 through OpenCV's FFmpeg backend (no H.264 in opencv-python-headless)."""

    description = "OpenCV mp4v (MPEG-4 Part 2; plays in desktop players, not in most browsers)"

    def __init__(self, path: Path, fps: float, width: int, height: int) -> None:
        import cv2

        self.writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (width, height))
        if not self.writer.isOpened():
            raise VideoWriterError(f"OpenCV could not open an mp4v writer for {path} ({width}x{height} at {fps} fps)")

    def write(self, bgr: np.ndarray) -> None:
        self.writer.write(bgr)

    def close(self) -> None:
        self.writer.release()

    abort = close


class VideoWriter:
    """An MP4 being written to a temporary file; `close()` renames it to `path`.

    Frames of odd width or height are padded by one repeated row/column (yuv420p)."""

    def __init__(self, path: str | Path, fps: float, width: int, height: int, codec: str = "auto",
                 crf: int = 23, preset: str = "veryfast") -> None:
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"video output must end in .mp4, got {self.path}")
        if codec not in CODECS:
            raise ValueError(f"codec must be one of {CODECS}, got {codec!r}")
        if not (fps > 0 and width > 0 and height > 0):
            raise ValueError(f"need fps > 0 and a positive frame size, got fps={fps}, {width}x{height}")
        self.width, self.height, self.fps, self.frames = int(width), int(height), float(fps), 0
        with reporting_failure(self.path):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.stem}.", suffix=".tmp.mp4")
            os.close(fd)
        self._tmp = Path(tmp)
        try:
            self._backend = self._open(codec, crf, preset)
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self.description = self._backend.description

    def _open(self, codec: str, crf: int, preset: str):
        args = (self._tmp, self.fps, self.width + self.width % 2, self.height + self.height % 2)
        why = []
        if codec in ("auto", "h264"):
            if pyav_h264_available():
                try:
                    return _PyAVH264(*args, crf=crf, preset=preset)
                except Exception as e:  # noqa: BLE001 - reported below, or fall back
                    why.append(f"PyAV's H.264 writer failed: {e}")
            else:
                why.append("PyAV (with an H.264 encoder) is not installed")
            if codec == "h264":
                raise VideoWriterError(f"cannot write H.264 to {self.path}: {'; '.join(why)}. "
                                       f"Install PyAV ({INSTALL_HINT}), or choose the mp4v codec.")
        try:
            return _OpenCVMp4v(*args)
        except VideoWriterError as e:
            why.append(str(e))
        raise VideoWriterError(
            f"no MP4 writer could be opened for {self.path}: {'; '.join(why)}. To fix: install PyAV "
            f"for H.264 ({INSTALL_HINT}); check that the folder {self.path.parent} is writable; and "
            "that OpenCV was built with FFmpeg (python -c \"import cv2; print(cv2.getBuildInformation())\").")

    def write(self, bgr: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 BGR frame."""
        if bgr.shape != (self.height, self.width, 3) or bgr.dtype != np.uint8:
            raise ValueError(f"frames must be ({self.height}, {self.width}, 3) uint8 BGR, got "
                             f"{bgr.shape} {bgr.dtype}")
        with reporting_failure(self.path):  # PyAV raises a full disk as an OSError
            self._backend.write(np.ascontiguousarray(_even(bgr)))
        self.frames += 1

    def close(self) -> None:
        """Finish the file and move it to `path` (atomically)."""
        try:
            with reporting_failure(self.path):
                self._backend.close()
                if self.frames == 0:
                    raise ValueError(f"no frames were written to {self.path}")
                publish_mode(self._tmp)
                os.replace(self._tmp, self.path)
        finally:
            self._tmp.unlink(missing_ok=True)

    def abort(self) -> None:
        """Drop the partial file; `path` is left as it was."""
        try:
            self._backend.abort()
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def open_video(path: str | Path, fps: float, width: int, height: int, codec: str = "auto", **kw) -> VideoWriter:
    """An atomic MP4 writer; codec 'auto' (H.264 if PyAV is there, else mp4v), 'h264' or 'mp4v'."""
    return VideoWriter(path, fps, width, height, codec, **kw)


def write_png(path: str | Path, bgr: np.ndarray) -> None:
    """Write a BGR image as PNG, atomically."""
    import cv2

    from tirelay.io import atomic_write_bytes

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"snapshot output must end in .png, got {path}")
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError(f"could not encode a {bgr.shape} image as PNG")
    atomic_write_bytes(path, buf.tobytes())
