"""MP4 and PNG files of rendered frames (policy videos of run directories), read and written
with PyAV and Pillow; every write goes to a hidden temp file renamed into place."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from rc_offline.errors import RcOfflineError

VIDEO_CODEC = "h264"  # plays in browsers and in the Markdown previews the report is read in


def write_mp4(frames: Iterable[np.ndarray], path: str | Path, fps: int) -> Path:
    """Encode (H, W, 3) uint8 frames as an h264 MP4 at ``path`` (yuv420p, so H and W even)."""
    import av

    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with av.open(str(tmp), "w", format="mp4") as container:
            stream = None
            for i, frame in enumerate(frames):
                if stream is None:
                    stream = container.add_stream(VIDEO_CODEC, rate=fps,
                                                  options={"preset": "veryfast", "crf": "23"})
                    stream.height, stream.width = frame.shape[:2]
                    stream.pix_fmt = "yuv420p"
                picture = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
                picture.pts = i
                container.mux(stream.encode(picture))
            if stream is None:
                raise ValueError("write_mp4 needs at least one frame")
            container.mux(stream.encode())  # flush
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_mp4(path: str | Path, max_frames: int | None = None) -> np.ndarray:
    """Decoded frames (N, H, W, 3) uint8; one line for a missing, empty or corrupt file."""
    import av

    path = Path(path)
    frames = []
    try:
        with av.open(str(path)) as container:
            for frame in container.decode(video=0):
                frames.append(frame.to_ndarray(format="rgb24"))
                if max_frames is not None and len(frames) >= max_frames:
                    break
    except FileNotFoundError:
        raise RcOfflineError(f"{path}: video not found") from None
    except (av.FFmpegError, OSError, ValueError, IndexError) as err:
        raise RcOfflineError(f"{path}: not a readable MP4 video ({err.__class__.__name__}); "
                             "write it again with rc-offline evaluate RUN --video") from None
    if not frames:
        raise RcOfflineError(f"{path}: the video holds no frames; write it again with "
                             "rc-offline evaluate RUN --video")
    return np.stack(frames)


def write_png(image: np.ndarray, path: str | Path) -> Path:
    from PIL import Image

    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        Image.fromarray(image).save(tmp, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
