"""Writing rendered frames as browser video (H.264 MP4 via PyAV), a JPEG poster and a small frame array.

Sizes say nothing about content: with a bit rate the video is encoded at a constant bit rate
(x264 ``nal-hrd=cbr``, bit rate = maxrate = minrate = bufsize) and then padded, with an MP4
``free`` box appended, to ``clip_padded_size`` — the same byte length for every clip of the same
render settings and length, so every clip of a project. Posters are padded likewise to
``poster_padded_size`` (zero bytes after the JPEG's end marker, which decoders ignore). A larger
file, a better robot: that rule is no longer in the bytes.
"""

from __future__ import annotations

import contextlib
import math
import os
from fractions import Fraction
from pathlib import Path

import numpy as np

# PyAV and OpenCV (about 55 MB) are imported where frames are encoded: the web tier imports this
# module only for the padded sizes.

#: Bits per pixel and frame of the constant bit rate (256x256 at 30 fps: 236 kbit/s).
CBR_BITS_PER_PIXEL = 0.12
#: Room above the nominal size that a padded clip keeps for the encoder's overshoot and the MP4 index.
PAD_SLACK = 1.5
PAD_EXTRA_BYTES = 16 * 1024
_PAD_ALIGN = 4096


def cbr_bitrate(*, width: int, height: int, fps: int | Fraction, bits_per_pixel: float = CBR_BITS_PER_PIXEL) -> int:
    """The constant bit rate (bits/s) of clips of this size and frame rate."""
    return int(round(width * height * float(fps) * bits_per_pixel / 1000) * 1000)


def clip_padded_size(*, bitrate: int, n_frames: int, fps: int | Fraction) -> int:
    """The byte length every clip of this bit rate and length is padded to."""
    nominal = bitrate / 8 * n_frames / float(fps)
    return int(math.ceil((nominal * PAD_SLACK + PAD_EXTRA_BYTES) / _PAD_ALIGN) * _PAD_ALIGN)


def poster_padded_size(*, width: int, height: int) -> int:
    """The byte length every poster of this size is padded to (one byte a pixel: far above a JPEG's)."""
    return int(math.ceil((width * height + PAD_EXTRA_BYTES) / _PAD_ALIGN) * _PAD_ALIGN)


def pad_mp4(path: str | os.PathLike, size: int) -> None:
    """Append a top-level MP4 ``free`` box so the file is exactly ``size`` bytes (players skip it).

    Raises:
        ValueError: the file is larger than size, or too close to it for a box (under 8 bytes).
    """
    path = Path(path)
    missing = size - path.stat().st_size
    if missing == 0:
        return
    if missing < 8:
        raise ValueError(
            f"{path.name} is {path.stat().st_size} bytes, over its padded size {size}: raise PAD_SLACK or the bit rate"
        )
    with open(path, "ab") as fh:
        fh.write(missing.to_bytes(4, "big") + b"free")
        fh.write(bytes(missing - 8))


class ClipEncoder:
    """Streams RGB frames into an H.264 (libx264, yuv420p) MP4 with the index at the front.

    Browsers play H.264 in MP4 (not mp4v). "+faststart" moves the moov atom before the
    media data once the file is complete, so playback starts before the download ends;
    it rewrites the file, so the target must be a real file, not a BytesIO.

    With ``bitrate`` (bits/s) the stream is constant bit rate and ``finish`` pads the file to
    ``clip_padded_size`` for its frame count; without it, quality is constant (``crf``) and
    sizes follow the content.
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
        bitrate: int | None = None,
    ) -> None:
        if width % 2 or height % 2:
            raise ValueError(f"yuv420p needs even frame sizes, got {width}x{height}")
        self.path = Path(path)
        self.width = width
        self.height = height
        self.frames = 0
        self.fps = Fraction(fps)
        self.bitrate = bitrate
        import av

        self._container = av.open(os.fspath(self.path), mode="w", format="mp4", options={"movflags": "+faststart"})
        try:
            stream = self._container.add_stream("libx264", rate=Fraction(fps))
            stream.width = width
            stream.height = height
            stream.pix_fmt = "yuv420p"
            if bitrate:
                rate = str(int(bitrate))
                stream.bit_rate = int(bitrate)
                stream.options = {
                    "preset": preset,
                    "threads": str(threads),
                    "x264-params": "nal-hrd=cbr:force-cfr=1",
                    "maxrate": rate,
                    "minrate": rate,
                    "bufsize": rate,
                }
            else:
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
        import av

        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.frames += 1

    def finish(self) -> None:
        """Flush the encoder and close the file (which then gets its faststart rewrite); pad it at a constant bit rate."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        if self.bitrate:
            pad_mp4(self.path, clip_padded_size(bitrate=self.bitrate, n_frames=self.frames, fps=self.fps))

    def abort(self) -> None:
        """Close without flushing and delete the partial file."""
        with contextlib.suppress(Exception):  # best effort on an already failing path
            self._container.close()
        self.path.unlink(missing_ok=True)


def shrink(rgb: np.ndarray, size: int) -> np.ndarray:
    """Resize an RGB frame to (size, size, 3) with area averaging (aspect ratio not kept)."""
    import cv2

    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)


def save_poster(path: str | os.PathLike, rgb: np.ndarray, *, quality: int = 85, padded: bool = False) -> None:
    """Write an RGB frame as a JPEG; ``padded``: exactly ``poster_padded_size`` bytes (quality lowered if need be)."""
    import cv2

    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    size = poster_padded_size(width=rgb.shape[1], height=rgb.shape[0])
    quality = int(quality)
    while True:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise OSError(f"could not encode poster {path}")
        data = buf.tobytes()
        if not padded or len(data) <= size or quality <= 10:
            break
        quality -= 10
    if padded:
        if len(data) > size:
            raise ValueError(f"poster {path} is {len(data)} bytes even at quality {quality}, over {size}")
        data += bytes(size - len(data))
    Path(path).write_bytes(data)


def save_frames(path: str | os.PathLike, frames: np.ndarray) -> None:
    """Write the small uint8 (N, S, S, 3) frame array as .npy (no pickle)."""
    with open(path, "wb") as fh:
        np.save(fh, np.ascontiguousarray(frames, dtype=np.uint8), allow_pickle=False)
