import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from treemocap.camera import Camera, default_camera, fit_camera, pitched_camera, top_heights

SUBJECT_TOP_M, TOE_M = 1.70, 0.15


def _seen(cam: Camera, ground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and top pixels of upright subjects whose toes touch the ground at ``ground`` (N, 3)
    and whose head top rises ``SUBJECT_TOP_M`` ``TOE_M`` further from the camera."""
    away = ground - cam.center
    away[:, 1] = 0.0
    away /= np.linalg.norm(away, axis=1, keepdims=True)
    head = ground + TOE_M * away + [0.0, SUBJECT_TOP_M, 0.0]
    return cam.project(ground), cam.project(head)


def test_pitched_camera_level_is_the_default_and_looks_down_by_its_pitch():
    level, default = pitched_camera(640, 480), default_camera()
    assert np.allclose(level.R, default.R) and np.allclose(level.t, default.t)
    cam = pitched_camera(320, 240, height_m=1.8, pitch_deg=15.0, distance_m=2.5)
    assert np.allclose(cam.center, [0.0, 1.8, 2.5])
    forward = cam.R[2]
    assert math.degrees(math.asin(-forward[1])) == pytest.approx(15.0)
    assert cam.project(np.array([cam.center + forward]))[0] == pytest.approx([cam.cx, cam.cy])
    with pytest.raises(ValueError, match="pitch"):
        pitched_camera(320, 240, pitch_deg=95.0)


@given(st.floats(0.4, 2.5), st.floats(-15.0, 35.0), st.floats(2.0, 5.0))
def test_top_heights_of_an_upright_subject_are_its_height(h, pitch, distance):
    cam = pitched_camera(640, 480, height_m=h, pitch_deg=pitch, distance_m=distance)
    ground = np.array([[0.0, 0.0, TOE_M], [0.3, 0.0, -0.2]])
    feet, tops = _seen(cam, ground)
    heights, r = top_heights(cam, feet, tops, TOE_M)
    assert heights == pytest.approx([SUBJECT_TOP_M] * 2, abs=1e-6)
    assert r == pytest.approx(np.linalg.norm((ground - cam.center)[:, [0, 2]], axis=1))


def test_fit_camera_tells_height_and_pitch_from_a_walk_and_the_pitch_from_a_known_height():
    truth = pitched_camera(640, 480, height_m=1.9, pitch_deg=18.0, distance_m=3.0)
    rng = np.random.default_rng(0)
    walk = np.stack([rng.uniform(-0.6, 0.6, 12), np.zeros(12), np.linspace(-1.2, 1.0, 12)], axis=1)
    feet, tops = _seen(truth, walk)
    feet, tops = feet + rng.normal(0, 0.4, feet.shape), tops + rng.normal(0, 0.4, tops.shape)
    lens = default_camera(640, 480)
    fit = fit_camera(feet, tops, lens, subject_top_m=SUBJECT_TOP_M, toe_m=TOE_M)
    assert fit.height_measured
    assert fit.height_m == pytest.approx(1.9, abs=0.08) and fit.pitch_deg == pytest.approx(18.0, abs=0.8)
    # standing at one place, the height is not told; given, the pitch is
    still = np.tile([[0.1, 0.0, 0.2]], (10, 1))
    feet, tops = _seen(truth, still)
    free = fit_camera(feet, tops, lens, subject_top_m=SUBJECT_TOP_M, toe_m=TOE_M)
    assert not free.height_measured
    known = fit_camera(feet, tops, lens, subject_top_m=SUBJECT_TOP_M, toe_m=TOE_M, camera_height_m=1.9)
    assert known.pitch_deg == pytest.approx(18.0, abs=0.1)
    assert known.distance_m == pytest.approx(np.linalg.norm((still[0] - truth.center)[[0, 2]]) + TOE_M, abs=0.02)


def test_fit_camera_leaves_out_frames_that_are_not_upright():
    truth = pitched_camera(640, 480, height_m=0.7, pitch_deg=-3.0)
    ground = np.tile([[0.0, 0.0, 0.1]], (12, 1))
    feet, tops = _seen(truth, ground)
    tops[:4, 1] += 60.0  # a crouch: the top 60 px lower
    fit = fit_camera(feet, tops, default_camera(), subject_top_m=SUBJECT_TOP_M, toe_m=TOE_M, camera_height_m=0.7)
    assert fit.frames == 8 and fit.pitch_deg == pytest.approx(-3.0, abs=0.1)


def test_fit_camera_refuses_no_frames():
    with pytest.raises(ValueError, match="at least one frame"):
        fit_camera(np.zeros((0, 2)), np.zeros((0, 2)), default_camera(), subject_top_m=1.7, toe_m=0.1)
