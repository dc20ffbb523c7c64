"""Writing rendered frames as browser video (H.264 MP4 via PyAV), a JPEG poster and a small frame array."""

from __future__ import annotations

import contextlib
import os
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np


class ClipEncoder:
    """Streams RGB frames into an H.264 (libx264, yuv420p) MP4 with the index at the front.

    Browsers play H.264 in MP4 (not mp4v). "+faststart" moves the moov atom before the
    media data once the file is complete, so playback starts before the download ends;
    it rewrites the file, so the target must be a real file, not a BytesIO.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        width: int,
        height: int,
        fps: int | Fraction,
        crf: int = 23,
        preset: str = "veryfast",
        threads: int = 1,
    ) -> None:
        if width % 2 or height % 2:
            raise ValueError(f"yuv420p needs even frame sizes, got {width}x{height}")
        self.path = Path(path)
        self.width = width
        self.height = height
        self.frames = 0
        self._container = av.open(os.fspath(self.path), mode="w", format="mp4", options={"movflags": "+faststart"})
        try:
            stream = self._container.add_stream("libx264", rate=Fraction(fps))
            stream.width = width
            stream.height = height
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": str(crf), "preset": preset, "threads": str(threads)}
        except BaseException:
            self._container.close()
            raise
        self._stream = stream

    def add(self, rgb: np.ndarray) -> None:
        """Encode one uint8 (height, width, 3) RGB frame."""
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(
                f"expected uint8 frame of shape {(self.height, self.width, 3)}, got {rgb.dtype} {rgb.shape}"
            )
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def finish(self) -> None:
        """Flush the encoder and close the file (which then gets its faststart rewrite)."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()

    def abort(self) -> None:
        """Close without flushing and delete the partial file."""
        with contextlib.suppress(Exception):  # best effort on an already failing path
            self._container.close()
        self.path.unlink(missing_ok=True)


def shrink(rgb: np.ndarray, size: int) -> np.ndarray:
    """Resize an RGB frame to (size, size, 3) with area averaging (aspect ratio not kept)."""
    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)


def save_poster(path: str | os.PathLike, rgb: np.ndarray, *, quality: int = 85) -> None:
    """Write an RGB frame as a JPEG."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OSError(f"could not encode poster {path}")
    Path(path).write_bytes(buf.tobytes())


def save_frames(path: str | os.PathLike, frames: np.ndarray) -> None:
    """Write the small uint8 (N, S, S, 3) frame array as .npy (no pickle)."""
    with open(path, "wb") as fh:
        np.save(fh, np.ascontiguousarray(frames, dtype=np.uint8), allow_pickle=False)
