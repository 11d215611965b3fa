import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from treemocap import evaluate as ev
from treemocap.body import get_body, neutral_pose
from treemocap.skeleton import contract_joints, forward_kinematics


def _standing(n: int) -> np.ndarray:
    """(n, 15, 3) contract joints of body M04 standing, metres."""
    p = neutral_pose(root_height_m=1.0)[None]
    return np.repeat(contract_joints(forward_kinematics(get_body("M04").skeleton, p)[0]), n, axis=0)


def _about_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about world +y by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-np.pi, np.pi), scale=st.floats(0.5, 2.0), seed=st.integers(0, 2**31))
def test_procrustes_undoes_a_similarity(angle, scale, seed):
    truth = _standing(1)[0]
    pred = scale * truth @ _about_y(angle).T + np.random.default_rng(seed).normal(size=3)
    np.testing.assert_allclose(ev.procrustes_align(pred, truth), truth, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(turn=st.floats(-179.0, 179.0), lean=st.floats(-30.0, 30.0), scale=st.floats(0.5, 2.0))
def test_heading_error_is_the_turn_about_the_vertical(turn, lean, scale):
    truth = _standing(1)
    b = np.radians(lean)
    yaw = _about_y(np.radians(turn))
    pitch = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    pred = scale * (truth - truth[:, :1]) @ (yaw @ pitch).T + [0.3, 0.0, -0.2]  # leaning, sized, moved
    assert np.isclose(ev.heading_error(pred, truth)[0], abs(turn), atol=1e-6)
    assert np.isclose(ev.heading_error(truth, pred)[0], abs(turn), atol=1e-6)


def test_errors_lost_and_recovery_of_a_known_sequence():
    truth = _standing(20)
    pred = truth.copy()
    pred[:5] += [0.12, 0.0, 0.0]  # 120 mm before the loss
    hidden = np.zeros(20, bool)
    hidden[5:8] = True
    pred[5:8] = np.nan
    pred[8:10] += [0.3, 0.0, 0.0]  # lost for two frames after it
    pred[10:12] += [0.11, 0.0, 0.0]  # back to the level before the loss
    m = ev.evaluate(pred, truth, hidden=hidden)
    assert m.frames == 20 and np.isclose(m.found, 17 / 20)
    assert np.isclose(m.mpjpe_mm, (5 * 120 + 2 * 300 + 2 * 110) / 17)
    assert np.isclose(m.pa_mpjpe_mm, 0.0, atol=1e-6)  # a pure shift
    assert np.isclose(m.rel_mpjpe_mm, 0.0, atol=1e-9)  # ... which moves no joint from the pelvis
    assert np.isclose(m.lost, (3 + 2) / 20)
    assert m.recovery_frames == 5  # frame 12 is the first under 100 mm
    assert m.relock_frames == 3  # frame 10 is back to the 120 mm median before the loss
    assert m.front_back_ok == 1.0 and np.isclose(m.heading_deg, 0.0, atol=1e-6)


def test_front_back_and_heading_of_turned_frames():
    truth = _standing(4)
    pred = truth.copy()
    for f, turn in enumerate((20.0, 100.0, 170.0)):  # frame 3 stays right
        pred[f] = (truth[f] - truth[f, 0]) @ _about_y(np.radians(turn)).T + truth[f, 0]
    m = ev.evaluate(pred, truth)
    assert m.front_back_ok == 0.5  # 20 and 0 degrees within 90 of the truth, 100 and 170 not
    assert np.isclose(m.heading_deg, 60.0)  # the median of 0, 20, 100, 170


def test_recovery_is_none_without_a_loss_and_inf_when_never():
    truth = _standing(6)
    assert ev.evaluate(truth, truth).recovery_frames is None
    hidden = np.array([0, 1, 0, 0, 0, 0], bool)
    pred = truth + [0.5, 0.0, 0.0]
    pred[0] = truth[0]
    m = ev.evaluate(pred, truth, hidden=hidden)
    assert m.recovery_frames == float("inf") and m.relock_frames == float("inf")


def test_acceleration_error_of_a_one_frame_jump():
    truth = _standing(10) + (0.02 * np.arange(10))[:, None, None] * [1.0, 0.0, 0.0]  # steady walk
    pred = truth.copy()
    pred[5] += [0.01, 0.0, 0.0]  # one frame 10 mm off: accelerations +10, -20, +10 mm/frame^2
    a = ev.acceleration_error(pred, truth)
    assert np.isnan(a[0]) and np.isnan(a[-1])
    np.testing.assert_allclose(a[1:-1] * 1e3, [0, 0, 0, 10, 20, 10, 0, 0], atol=1e-9)
    assert np.isclose(ev.evaluate(pred, truth).accel_mm, 40 / 8)
    pred[7] = np.nan  # frames 6, 7 and 8 lose their acceleration
    assert np.isclose(ev.evaluate(pred, truth).accel_mm, 30 / 5)


def test_pelvis_relative_error_counts_the_pose_not_its_place():
    truth = _standing(2)
    pred = truth + [0.4, 0.0, -0.3]  # placed half a metre off
    wrist = list(ev.CONTRACT_NAMES).index("right_wrist")
    pred[1, wrist] += [0.0, 0.15, 0.0]  # and one wrist 150 mm up in the second frame
    np.testing.assert_allclose(ev.relative_error(pred, truth), [0.0, 0.15 / 15], atol=1e-12)
    np.testing.assert_allclose(ev.relative_error(pred, truth, [wrist]), [0.0, 0.15], atol=1e-12)
    m = ev.evaluate(pred, truth)
    assert np.isclose(m.mpjpe_mm, 500.0, rtol=0.01) and np.isclose(m.rel_mpjpe_mm, 150 / 15 / 2)
