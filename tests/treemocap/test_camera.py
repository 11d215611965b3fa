import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from treemocap.camera import (LEVEL_ROLL_RAD, Camera, LevelView, default_camera, fit_camera, pitched_camera,
                              rolled_camera, top_heights)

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


def test_a_level_cameras_view_is_itself():
    cam = pitched_camera(320, 240, height_m=2.0, pitch_deg=20.0)
    view = LevelView(cam)
    assert view.affine is None and view.camera is cam
    mask = np.zeros((240, 320), bool)
    mask[100:239, 150:170] = True
    assert view(mask) is mask and not view.at_bottom(mask) and not view.at_side(mask)
    mask[239, 160] = mask[50, 0] = True
    assert view.at_bottom(mask) and view.at_side(mask) and not view.at_top(mask)
    assert view.bottom_edge(mask) == 239.5 and view.rows_below(160, 237) == 2


@given(st.floats(-40, 40), st.floats(-30, 45), st.floats(-180, 180), st.floats(0.8, 1.25))
def test_level_view_maps_a_rolled_picture_to_the_level_cameras(roll, pitch, yaw, aspect):
    """Turned about the optical axis, every world point lands where the level camera sees it."""
    base = pitched_camera(320, 240, height_m=1.5, pitch_deg=pitch)
    a = math.radians(yaw)
    turn = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    base = Camera(320, 240, base.fx, base.fy * aspect, 150.0, 130.0, base.R @ turn, base.t)
    cam = rolled_camera(base, roll)
    view = LevelView(cam)
    level = view.camera
    assert abs(level.R[0, 1]) <= LEVEL_ROLL_RAD and level.R[1, 1] < 0  # x horizontal, y down
    assert np.allclose(level.R[2], cam.R[2]) and np.allclose(level.center, cam.center)
    pts = level.center + np.random.default_rng(0).normal(size=(20, 3)) + 4.0 * level.R[2]
    uv = cam.project(pts)
    mapped = uv @ (np.eye(2) if view.affine is None else view.affine[:, :2].T) + \
        (0.0 if view.affine is None else view.affine[:, 2])
    assert np.allclose(mapped, level.project(pts), atol=1e-3)
    assert np.allclose(level.R, base.R, atol=1e-6) and np.allclose(level.t, base.t, atol=1e-5)


def test_level_view_edges_are_the_pictures_turned():
    """In the warped picture the bottom edge slants: a silhouette reaching it is at the bottom
    and at no side; one as low where the picture goes on below is not at the bottom."""
    view = LevelView(rolled_camera(default_camera(320, 240), 8.0))
    inside = view(np.ones((240, 320), bool))
    assert not inside[-1].all() and inside[120, 160]
    rows = np.array([np.flatnonzero(inside[:, u]).max() for u in (200, 280)])
    assert abs(rows[0] - rows[1]) >= 9  # 80 columns at 8 degrees: 11 rows
    low, high = (200, 280) if rows[0] < rows[1] else (280, 200)
    r = min(rows)
    for u, expected in ((low, True), (high, False)):
        mask = np.zeros((240, 320), bool)
        mask[r - 30:r + 1, u - 3:u + 4] = True
        assert view.at_bottom(mask) is expected
        assert not view.at_side(mask) and not view.at_top(mask)
        assert (view.rows_below(u, r) < 1.0) is expected
    mask = np.zeros((240, 320), bool)
    mask[r - 30:r + 1, low - 3:low + 4] = True
    assert view.bottom_edge(mask) == pytest.approx(r + 0.5, abs=1.0)
    mask = np.zeros((240, 320), bool)
    mask[100:140, 150:170] = True
    assert not (view.at_bottom(mask) or view.at_side(mask) or view.at_top(mask))
    assert view.rows_below(160, 139) > 50
    mask[100:140, 0:3] = inside[100:140, 0:3]  # the left edge, turned
    assert view.at_side(mask) and not view.at_bottom(mask)
