"""Streaming frame readers: video files (PyAV) and sorted image folders (imageio).

Frames are decoded one at a time and handed out as uint8 intensity arrays (rows x cols),
cropped to the region of interest; nothing holds more than one frame. Each frame comes
with its index (frame number from the start of the video, or the number in the image's
file name), so a gap - a dropped frame in the time stamps, a missing file in a numbered
sequence - shows up as a missing index: the reader yields ``None`` for it and the callers
mark it NaN, never guess it.

An unreadable or truncated file raises :class:`heapflow.errors.DataFileError` naming the
file and the frame.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..errors import DataFileError, HeapflowError
from .calibration import ROI
from .surface import to_intensity

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


@dataclass
class FrameSource:
    """A video file or an image sequence, read frame by frame.

    ``fps`` overrides the frame rate of the file (required for image sequences that carry
    none: their default is 60 frames/s, the paper's camera). ``roi`` crops every frame.
    After iteration, ``missing`` lists the frame indices that were absent.
    """

    path: Path
    kind: str
    width: int
    height: int
    fps: float
    n_frames: int | None
    roi: ROI | None = None

    def __post_init__(self):
        self.missing: list[int] = []
        self.read: int = 0
        self._files: list[tuple[int, Path]] = []

    def set_roi(self, roi: ROI | None) -> None:
        if roi is not None:
            roi.check(self.width, self.height, str(self.path))
        self.roi = roi

    def _crop(self, gray):
        if self.roi is None:
            return gray
        r = self.roi
        return gray[r.row0 : r.row1, r.col0 : r.col1]

    def __iter__(self) -> Iterator[tuple[int, np.ndarray | None]]:
        self.missing = []
        self.read = 0
        expected = 0
        gen = _prefetch(self._video()) if self.kind == "video" else self._images()
        for index, gray in gen:
            if index < expected:  # duplicate time stamp: keep the first frame
                continue
            while expected < index:
                self.missing.append(expected)
                yield expected, None
                expected += 1
            self.read += 1
            yield index, self._crop(gray)
            expected = index + 1

    # --- video -----------------------------------------------------------------------

    def _video(self):
        import av

        try:
            container = av.open(str(self.path))
        except Exception as exc:
            raise DataFileError(f"{self.path}: not a readable video ({_reason(exc)})") from None
        with container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            tb = stream.time_base
            first_pts = None
            count = 0
            it = container.decode(stream)
            while True:
                try:
                    frame = next(it)
                except StopIteration:
                    break
                except Exception as exc:
                    raise DataFileError(
                        f"{self.path}: frame {count}: cannot be decoded ({_reason(exc)}); "
                        "the video is truncated or damaged"
                    ) from None
                if frame.pts is None or tb is None:
                    index = count
                else:
                    if first_pts is None:
                        first_pts = frame.pts
                    index = int(round(float((frame.pts - first_pts) * tb) * self.fps))
                count += 1
                gray = _luma(frame)
                if gray.shape != (self.height, self.width):
                    raise DataFileError(
                        f"{self.path}: frame {index}: size {gray.shape[1]}x{gray.shape[0]} "
                        f"differs from {self.width}x{self.height}"
                    )
                yield index, gray
            if self.n_frames and count < self.n_frames:
                raise DataFileError(
                    f"{self.path}: frame {count}: the video is truncated ({count} of "
                    f"{self.n_frames} frames decoded)"
                )

    # --- image sequences -------------------------------------------------------------

    def _images(self):
        import imageio.v3 as iio

        for index, p in self._files:
            try:
                img = iio.imread(p)
            except Exception as exc:
                raise DataFileError(
                    f"{p}: frame {index}: not a readable image ({_reason(exc)})"
                ) from None
            gray = to_intensity(img)
            if gray.shape != (self.height, self.width):
                raise DataFileError(
                    f"{p}: frame {index}: size {gray.shape[1]}x{gray.shape[0]} differs from "
                    f"{self.width}x{self.height} of the first image"
                )
            yield index, gray


def _luma(frame) -> np.ndarray:
    """The intensity of a decoded frame: the stored luma plane of YUV frames (no copy, no
    conversion: the finder's threshold adapts to limited or full range), a grey
    conversion otherwise."""
    name = frame.format.name
    if name.startswith(("yuv", "yuvj", "nv12", "nv21")) and frame.planes:
        plane = frame.planes[0]
        a = np.frombuffer(plane, np.uint8)
        if a.size >= plane.line_size * frame.height:
            return a[: plane.line_size * frame.height].reshape(
                frame.height, plane.line_size)[:, : frame.width]
    return frame.to_ndarray(format="gray")


_DONE = object()


def _prefetch(gen, depth: int = 4):
    """Run the generator ``gen`` in a thread, ``depth`` items ahead (decoding releases the
    GIL, so it overlaps with the surface finder); errors are re-raised here."""
    import queue
    import threading

    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def run():
        try:
            for item in gen:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # handed to the consumer
            put(exc)
        finally:
            gen.close()

    th = threading.Thread(target=run, name="heapflow-decode", daemon=True)
    th.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        th.join(timeout=5)


def open_frames(path, fps: float | None = None, roi: ROI | None = None) -> FrameSource:
    """Open a video file, an image file or a folder of images for streaming.

    Image folders are sorted by the last number in each file name (all names must carry
    one) or, without numbers, by name. ``fps``: frames per second (overrides the file's).
    """
    path = Path(path)
    if fps is not None and not fps > 0:
        raise HeapflowError(f"fps: must be positive, got {fps}")
    if not path.exists():
        raise DataFileError(f"{path}: file not found")
    if path.is_dir() or path.suffix.lower() in IMAGE_SUFFIXES:
        src = _open_images(path, fps)
    else:
        src = _open_video(path, fps)
    src.set_roi(roi)
    return src


def _open_video(path: Path, fps: float | None) -> FrameSource:
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise DataFileError(f"{path}: no video stream")
            stream = container.streams.video[0]
            width, height = stream.codec_context.width, stream.codec_context.height
            rate = stream.average_rate or stream.guessed_rate
            n = int(stream.frames or 0) or None
    except DataFileError:
        raise
    except Exception as exc:
        raise DataFileError(f"{path}: not a readable video ({_reason(exc)})") from None
    if not width or not height:
        raise DataFileError(f"{path}: the video stream has no frame size")
    if fps is None:
        if not rate:
            raise DataFileError(f"{path}: the video has no frame rate; give --fps")
        fps = float(Fraction(rate))
    return FrameSource(path, "video", int(width), int(height), float(fps), n)


def _open_images(path: Path, fps: float | None) -> FrameSource:
    import imageio.v3 as iio

    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
        if not files:
            raise DataFileError(f"{path}: no image files ({', '.join(IMAGE_SUFFIXES)})")
    else:
        files = [path]
    numbers = [re.findall(r"\d+", p.stem) for p in files]
    if len(files) > 1 and all(numbers):
        keyed = sorted((int(n[-1]), p) for n, p in zip(numbers, files, strict=True))
        first = keyed[0][0]
        indexed = [(k - first, p) for k, p in keyed]
        seen = [k for k, _ in indexed]
        if len(set(seen)) != len(seen):
            raise DataFileError(f"{path}: two image files carry the same frame number")
    else:
        indexed = list(enumerate(sorted(files)))
    try:
        first_img = iio.imread(indexed[0][1])
    except Exception as exc:
        raise DataFileError(
            f"{indexed[0][1]}: frame 0: not a readable image ({_reason(exc)})"
        ) from None
    gray = to_intensity(first_img)
    src = FrameSource(
        path, "images", gray.shape[1], gray.shape[0], float(fps or 60.0), indexed[-1][0] + 1
    )
    src._files = indexed
    return src


def _reason(exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text[:200]
