"""Frame sources: (H, W, 3) uint8 BGR frames from a video file, a folder of frames, a camera or an array.

Every source follows OpenCV's ``read() -> (ok, frame)`` protocol and knows its ``fps``, so
tests and benchmarks run without a camera.
"""

from __future__ import annotations

import math
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Protocol

import cv2
import numpy as np

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
DEFAULT_FOLDER_FPS = 30.0


class FrameSource(Protocol):
    fps: float
    #: Seconds from the first frame of each frame read so far (a source may lack it: then
    #: frame ``i`` is at ``i / fps``).
    times: list[float]

    def read(self) -> tuple[bool, np.ndarray | None]: ...

    def release(self) -> None: ...


def _numbered(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]

    def key(p: Path):
        nums = re.findall(r"\d+", p.stem)
        return (int(nums[-1]) if nums else -1, p.name)

    return sorted(files, key=key)


class FolderSource:
    """Numbered PNG/JPG frames of a folder, in numeric order."""

    def __init__(self, folder: str | Path, *, fps: float = DEFAULT_FOLDER_FPS, grayscale_ok: bool = False):
        self.folder = Path(folder)
        self.files = _numbered(self.folder)
        if not self.files:
            raise ValueError(f"{self.folder}: no PNG/JPG frames in folder")
        self.fps = float(fps)
        self._i = 0
        self._flag = cv2.IMREAD_UNCHANGED if grayscale_ok else cv2.IMREAD_COLOR

    def __len__(self) -> int:
        return len(self.files)

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self._i >= len(self.files):
            return False, None
        path = self.files[self._i]
        img = cv2.imread(str(path), self._flag)
        if img is None:
            raise ValueError(f"{path}: frame {self._i} is not a readable image")
        self._i += 1
        return True, img

    def release(self) -> None:
        pass


class VideoSource:
    """A video file or a live camera through ``cv2.VideoCapture``.

    :attr:`times`: a live camera's frames are timed by the clock as they are read (a camera
    drops frames while the tracker is slower than it); a file's by their own timestamps,
    which a phone's variable frame rate spaces unevenly (``i / fps`` where they lie within a
    millisecond of it, as a constant rate's do, or are missing or out of order).
    """

    def __init__(self, spec: str | int, *, name: str | None = None, fps: float | None = None):
        self.name = name or str(spec)
        self.cap = cv2.VideoCapture(spec)
        if not self.cap.isOpened():
            raise ValueError(f"{self.name}: cannot open video")
        rate = self.cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps or (rate if rate and rate > 0 and rate < 1000 else DEFAULT_FOLDER_FPS))
        self._live = isinstance(spec, int)
        self.times: list[float] = []
        self._first = None
        ok, frame = self.cap.read()
        if not ok or frame is None:
            raise ValueError(f"{self.name}: no frame could be read (unreadable video)")
        self._first = frame
        self._stamp()
        # a live camera is read on a thread of its own, which keeps the newest frame only
        self._grabber = _Grabber(self.cap) if self._live else None

    def _stamp(self, now: float | None = None) -> None:
        """Time the frame just read (a live one by the clock's ``now``, when it came: default now)."""
        n = len(self.times)
        nominal = n / self.fps
        if self._live:
            now = time.monotonic() if now is None else now
            if n == 0:
                self._t0 = now
            t = now - self._t0
        else:
            ms = self.cap.get(cv2.CAP_PROP_POS_MSEC)
            t = ms / 1000.0 if math.isfinite(ms) and ms >= 0 else nominal
            if abs(t - nominal) < 1e-3 or (n and t <= self.times[-1]):
                t = nominal
        self.times.append(t if not n or t > self.times[-1] else self.times[-1] + 1.0 / self.fps)

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self._first is not None:
            f, self._first = self._first, None
            return True, f
        if self._grabber is not None:
            got = self._grabber.take()
            if got is None:
                return False, None
            frame, now = got
            self._stamp(now)
            return True, frame
        ok, frame = self.cap.read()
        if not ok or frame is None:
            return False, None
        self._stamp()
        return True, frame

    @property
    def dropped(self) -> int:
        """Frames of a live camera that came while the reader was busy and were never read."""
        return 0 if self._grabber is None else self._grabber.dropped

    def release(self) -> None:
        if self._grabber is not None:
            self._grabber.stop()
        self.cap.release()


class _Grabber:
    """Reads a live camera continuously on a thread of its own, keeping the newest frame only.

    Read on demand, a camera's driver queues the frames that come while the tracker is busy
    (a few, then it drops the new ones) and hands out the oldest: every frame the tracker
    sees is then late by the whole queue. Here :meth:`take` waits for a frame newer than
    the last one taken and returns it with the clock's time when it came; those between are
    dropped. OpenCV lets go of the interpreter while it waits for the camera.
    """

    def __init__(self, cap) -> None:
        self._cap = cap
        self._cond = threading.Condition()
        self._latest: tuple[np.ndarray, float] | None = None
        self._ended = self._stopping = False
        self.dropped = 0
        self._thread = threading.Thread(target=self._run, name="camera reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stopping:
            ok, frame = self._cap.read()
            now = time.monotonic()
            with self._cond:
                if not ok or frame is None:
                    self._ended = True
                else:
                    self.dropped += self._latest is not None
                    self._latest = (frame, now)
                self._cond.notify_all()
            if self._ended:
                return

    def take(self) -> tuple[np.ndarray, float] | None:
        """The newest frame not yet taken and its clock time (s), waiting for one; None at the end."""
        with self._cond:
            while self._latest is None and not self._ended:
                self._cond.wait()
            got, self._latest = self._latest, None
            return got

    def stop(self) -> None:
        """Stop reading (within one frame's wait)."""
        self._stopping = True
        self._thread.join(timeout=2.0)


class ArraySource:
    """Frames from an (N, H, W, 3) uint8 array or a list of frames, at ``i / fps`` or at ``times`` (s)."""

    def __init__(self, frames, *, fps: float = DEFAULT_FOLDER_FPS, times=None):
        self.frames = frames
        self.fps = float(fps)
        self._times = None if times is None else [float(t) for t in times]
        if self._times is not None and len(self._times) != len(frames):
            raise ValueError(f"times must have one entry per frame ({len(frames)}), got {len(self._times)}")
        self.times: list[float] = []
        self._i = 0

    def read(self) -> tuple[bool, np.ndarray | None]:
        if self._i >= len(self.frames):
            return False, None
        self.times.append(self._i / self.fps if self._times is None else self._times[self._i])
        self._i += 1
        return True, self.frames[self._i - 1]

    def release(self) -> None:
        pass


#: A live camera input: ``camera:N``.
_CAMERA = re.compile(r"camera:(\d+)")


def is_camera(spec: str | Path) -> bool:
    """Whether an input names a live camera (``camera:N``)."""
    return _CAMERA.fullmatch(str(spec)) is not None


def open_source(spec: str | Path, *, fps: float | None = None, masks: bool = False) -> FrameSource:
    """Open ``camera:N``, a folder of numbered frames or a video file.

    Raises
    ------
    ValueError
        Naming the input when it is missing or unreadable.
    """
    s = str(spec)
    m = _CAMERA.fullmatch(s)
    if m:
        return VideoSource(int(m.group(1)), name=s, fps=fps)
    p = Path(s)
    if not p.exists():
        raise ValueError(f"{p}: input not found")
    if p.is_dir():
        return FolderSource(p, fps=fps or DEFAULT_FOLDER_FPS, grayscale_ok=masks)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED if masks else cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"{p}: not a readable image")
        return ArraySource([img], fps=fps or DEFAULT_FOLDER_FPS)
    return VideoSource(str(p), fps=fps)


def iter_frames(source: FrameSource, limit: int | None = None) -> Iterator[np.ndarray]:
    """Frames of a source until it ends (or ``limit`` frames)."""
    n = 0
    while limit is None or n < limit:
        ok, frame = source.read()
        if not ok:
            return
        n += 1
        yield frame


def read_background(spec: str | Path, *, limit: int = 200,
                    prepare: Callable[[np.ndarray, int], np.ndarray] | None = None) -> list[np.ndarray]:
    """Frames of the empty scene: a video, an image or a folder of frames.

    Longer sources give ``limit`` frames spread evenly over the whole of them (every
    frame is decoded; every second one of those kept is let go each time ``2 * limit`` are
    held), so a video of the subject moving about can serve as its own background (the
    model's fit then keeps each pixel's cluster of most samples:
    :attr:`treemocap.background.BackgroundConfig.fit_outlier_sd`).

    Parameters
    ----------
    spec : str or Path
    limit : int
        Most frames returned, >= 1.
    prepare : callable, optional
        ``prepare(frame, index)`` applied to each frame as it is read (a check, a shrink):
        what is kept and returned.

    Returns
    -------
    list of ndarray
        In order.
    """
    if limit < 1:
        raise ValueError(f"limit must be >= 1, got {limit}")
    src = open_source(spec)
    kept: list[np.ndarray] = []
    step = 1
    try:
        for i, frame in enumerate(iter_frames(src)):
            if i % step:
                continue
            kept.append(frame if prepare is None else prepare(frame, i))
            if len(kept) == 2 * limit:
                kept = kept[::2]
                step *= 2
    finally:
        src.release()
    if not kept:
        raise ValueError(f"{spec}: background has no frames")
    if len(kept) > limit:
        kept = [kept[k] for k in np.linspace(0, len(kept) - 1, limit).round().astype(int)]
    return kept


def to_bgr(frame: np.ndarray, *, source: str = "frame") -> np.ndarray:
    """A frame as (H, W, 3) uint8 BGR (grayscale and BGRA accepted)."""
    if frame.dtype != np.uint8:
        raise ValueError(f"{source}: expected 8-bit frames, got {frame.dtype}")
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    if frame.ndim == 3 and frame.shape[2] == 3:
        return frame
    raise ValueError(f"{source}: unsupported frame shape {frame.shape}")


def person_mask(frame: np.ndarray, *, source: str = "frame") -> np.ndarray:
    """The person in a frame of a silhouette input (``track --silhouettes``).

    A frame of two values (0 and one other, as a binary mask is saved) shows the person
    wherever it is non-zero. Any other frame is a mask that went through lossy compression
    (an MP4 or JPEG of a binary mask rings up to a few pixels around the outline, which read
    non-zero would thicken the silhouette) or a soft mask (a segmentation network's
    probabilities): the person is where it is over half the range of its type. Colour
    channels count by their brightest; an alpha channel that is not constant is the mask.

    Parameters
    ----------
    frame : (H, W) or (H, W, 3 or 4) uint8 or uint16 ndarray
    source : str
        Names the frame in errors.

    Returns
    -------
    (H, W) bool ndarray
    """
    if frame.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{source}: expected 8- or 16-bit masks, got {frame.dtype}")
    if frame.ndim == 3 and frame.shape[2] == 4:
        alpha = frame[:, :, 3]
        frame = alpha if alpha.min() != alpha.max() else frame[:, :, :3]
    if frame.ndim == 3 and frame.shape[2] in (1, 3):
        frame = frame.max(axis=2)
    if frame.ndim != 2:
        raise ValueError(f"{source}: unsupported mask shape {frame.shape}")
    top = frame.max()
    if frame.min() == 0 and ((frame == 0) | (frame == top)).all():
        return frame > 0
    return frame > np.iinfo(frame.dtype).max // 2


@dataclass
class VideoWriter:
    """An mp4 writer opened on the first frame."""

    path: Path
    fps: float
    _w: cv2.VideoWriter | None = None

    def write(self, frame: np.ndarray) -> None:
        if self._w is None:
            h, w = frame.shape[:2]
            self._w = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h))
            if not self._w.isOpened():
                raise ValueError(f"{self.path}: cannot write video")
        self._w.write(frame)

    def release(self) -> None:
        if self._w is not None:
            self._w.release()
            self._w = None
