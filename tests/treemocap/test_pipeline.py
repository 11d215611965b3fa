import cv2
import numpy as np
import pytest

from treemocap.pipeline import shrink_to_track


@pytest.mark.parametrize("size", [(640, 480), (1280, 720), (1920, 1080), (1366, 768), (320, 240), (720, 1280)])
def test_shrink_to_track_is_the_area_average(size):
    rng = np.random.default_rng(0)
    frame = cv2.GaussianBlur((rng.random((size[1], size[0], 3)) * 255).astype(np.uint8), (0, 0), 3)
    got = shrink_to_track(frame)
    want = cv2.resize(frame, (320, 240), interpolation=cv2.INTER_AREA)
    assert got.shape == (240, 320, 3) and got.dtype == np.uint8
    diff = np.abs(got.astype(int) - want.astype(int))
    assert diff.max() <= 8 and diff.mean() < 1.0  # whole factors first: the same average up to rounding
    if size[0] % 320 == 0 and size[1] % 240 == 0:
        assert np.array_equal(got, want)


def test_same_file_names_one_input_however_spelt(tmp_path):
    from treemocap.pipeline import _same_file

    video = tmp_path / "walk.mp4"
    video.write_bytes(b"")
    (tmp_path / "sub").mkdir()
    assert _same_file(str(video), str(tmp_path / "sub" / ".." / "walk.mp4"))
    assert not _same_file(str(video), str(tmp_path / "other.mp4"))
    assert not _same_file(None, str(video)) and not _same_file("camera:0", "camera:0")
