"""Frame sources and background frames."""

import cv2
import numpy as np
import pytest

from treemocap.video import read_background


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
