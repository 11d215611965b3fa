"""Frame sources and background frames."""

import time

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from treemocap import video
from treemocap.video import ArraySource, VideoSource, iter_frames, person_mask, read_background


@pytest.fixture()
def numbered(tmp_path):
    """25 frames, frame k filled with grey level 10 k."""
    for k in range(25):
        cv2.imwrite(str(tmp_path / f"{k:04d}.png"), np.full((6, 8, 3), 10 * k, np.uint8))
    return tmp_path


def test_background_frames_spread_over_a_longer_source(numbered):
    seen = []

    def prepare(frame, index):
        seen.append(index)
        assert frame[0, 0, 0] == 10 * index
        return frame[..., 0]

    frames = read_background(numbered, limit=4, prepare=prepare)
    got = [int(f[0, 0]) // 10 for f in frames]
    assert len(got) == 4 and got[0] == 0 and got[-1] >= 20
    assert np.all(np.diff(got) >= 5)  # spread over the whole source, not its first frames
    assert set(got) <= set(seen) and seen == sorted(seen)
    assert [int(f[0, 0, 0]) // 10 for f in read_background(numbered, limit=30)] == list(range(25))


def test_background_frames_bad_limit(numbered):
    with pytest.raises(ValueError, match="limit"):
        read_background(numbered, limit=0)


def _disc(h=120, w=160, r=30) -> np.ndarray:
    yy, xx = np.mgrid[:h, :w]
    return (yy - h // 2) ** 2 + (xx - w // 2) ** 2 <= r * r


@given(value=st.integers(1, 255), channels=st.sampled_from([0, 3, 4]))
@settings(max_examples=30, deadline=None)
def test_a_binary_mask_is_its_non_zero_pixels(value, channels):
    truth = _disc()
    m = truth.astype(np.uint8) * np.uint8(value)
    if channels:
        m = np.dstack([m] * 3 + ([np.full_like(m, 255)] if channels == 4 else []))
    assert np.array_equal(person_mask(m), truth)


def test_a_mask_through_a_lossy_video_keeps_its_outline(tmp_path):
    truth = _disc()
    path = tmp_path / "m.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, truth.shape[::-1])
    for _ in range(3):
        vw.write(cv2.cvtColor(truth.astype(np.uint8) * 255, cv2.COLOR_GRAY2BGR))
    vw.release()
    cap = cv2.VideoCapture(str(path))
    ok, frame = cap.read()
    cap.release()
    assert ok
    assert ((frame.max(axis=2) > 0) & ~truth).sum() > 50  # the ringing, read non-zero
    got = person_mask(frame)
    assert (got != truth).sum() <= 2 * np.pi * 30 * 0.1  # within a pixel on a tenth of the outline


def test_soft_masks_alpha_masks_and_16_bit_masks():
    truth = _disc()
    soft = np.where(truth, 200, 40).astype(np.uint8)  # probabilities 0.78 and 0.16
    assert np.array_equal(person_mask(soft), truth)
    rgba = np.dstack([np.full(truth.shape, 255, np.uint8)] * 3 + [truth.astype(np.uint8) * 255])
    assert np.array_equal(person_mask(rgba), truth)
    deep = np.where(truth, 60000, 900).astype(np.uint16)
    assert np.array_equal(person_mask(deep), truth)
    assert not person_mask(np.zeros((4, 4), np.uint8)).any()
    with pytest.raises(ValueError, match="frame 7: expected 8- or 16-bit masks"):
        person_mask(truth.astype(np.float32), source="frame 7")


class _FakeCapture:
    """``cv2.VideoCapture`` of a few grey frames, each with its position in ms."""

    def __init__(self, positions_ms, fps=30.0):
        self.positions, self.fps, self.k = list(positions_ms), fps, -1

    def isOpened(self):
        return True

    def get(self, prop):
        return self.fps if prop == cv2.CAP_PROP_FPS else self.positions[self.k]

    def read(self):
        if self.k + 1 >= len(self.positions):
            return False, None
        self.k += 1
        return True, np.full((4, 4, 3), self.k, np.uint8)

    def release(self):
        pass


def test_a_files_own_timestamps_time_its_frames(monkeypatch):
    # a phone's variable rate: 40 ms then 20 ms gaps; one stamp within a ms of i / fps; one
    # repeated (out of order), then missing
    ms = [0.0, 33.6, 80.0, 100.0, 100.0, float("nan"), 210.0]
    monkeypatch.setattr(video.cv2, "VideoCapture", lambda spec: _FakeCapture(ms))
    src = VideoSource("phone.mp4")
    while src.read()[0]:
        pass
    assert src.times == pytest.approx([0.0, 1 / 30, 0.08, 0.1, 4 / 30, 5 / 30, 0.21])


class _LiveCapture:
    """A camera of ``n`` frames at ``fps``, each frame filled with its number."""

    def __init__(self, n: int, fps: float = 100.0):
        self.n, self.period, self.k, self.came = n, 1.0 / fps, -1, []

    def isOpened(self):
        return True

    def get(self, prop):
        return 30.0

    def read(self):
        if self.k + 1 >= self.n:
            return False, None
        if self.k >= 0:
            time.sleep(self.period)
        self.k += 1
        self.came.append(time.monotonic())
        return True, np.full((4, 4, 3), self.k % 256, np.uint8)

    def release(self):
        pass


def test_a_slow_reader_of_a_live_camera_gets_its_newest_frames(monkeypatch):
    cam = _LiveCapture(60)
    monkeypatch.setattr(video.cv2, "VideoCapture", lambda spec: cam)
    src = VideoSource(0, name="camera:0")
    got = []
    while True:
        ok, frame = src.read()
        if not ok:
            break
        got.append(int(frame[0, 0, 0]))
        time.sleep(0.05)  # a tracker 5 frames slower than the camera
    src.release()
    assert got[0] == 0 and got == sorted(set(got))  # in order, none twice
    assert 6 <= len(got) <= 30 and got[-1] == 59  # the frames in between were dropped, not queued
    assert src.dropped == 60 - len(got)
    # each frame is timed when it came, not when it was read
    came = np.array(cam.came)[got]
    np.testing.assert_allclose(src.times, came - came[0], atol=0.02)


def test_a_live_camera_that_ends_ends_the_stream(monkeypatch):
    monkeypatch.setattr(video.cv2, "VideoCapture", lambda spec: _LiveCapture(3))
    src = VideoSource(0, name="camera:0")
    frames = list(iter_frames(src))
    assert 1 <= len(frames) <= 3 and int(frames[0][0, 0, 0]) == 0
    src.release()


def test_array_source_times():
    src = ArraySource([np.zeros((2, 2, 3), np.uint8)] * 3, times=[0.0, 0.5, 0.7])
    while src.read()[0]:
        pass
    assert src.times == [0.0, 0.5, 0.7]
    with pytest.raises(ValueError, match="one entry per frame"):
        ArraySource([np.zeros((2, 2, 3), np.uint8)] * 3, times=[0.0])
