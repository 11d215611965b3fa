"""Scripted motions: grounded, neutral at both ends, and doing what their names say."""

from __future__ import annotations

import numpy as np
import pytest

from treemocap.body import build_skeleton
from treemocap.mocap import heading
from treemocap.motions import (DOFS, GESTURES, MOTIONS, dofs_to_poses, game_poses, neutral_pose,
                               scripted, scripted_dofs, scripted_with_events)
from treemocap.skeleton import INDEX, joint_positions

SK = build_skeleton(1.72)


def _pos(poses):
    return joint_positions(SK, poses)


def _y(pos, name):
    return pos[:, INDEX[name], 1]


@pytest.mark.parametrize("name", MOTIONS)
def test_grounded_and_neutral_at_both_ends(name):
    poses, events = scripted_with_events(name, SK, fps=15.0)
    pos = _pos(poses)
    np.testing.assert_allclose(pos[:, :, 1].min(axis=1), 0.0, atol=1e-9)
    rest = _pos(neutral_pose(SK)[None])[0]
    np.testing.assert_allclose(pos[0], rest, atol=1e-6)
    np.testing.assert_allclose(pos[-1], rest, atol=1e-6)  # a full turn ends where it began
    duration = (len(poses) - 1) / 15.0
    for ev_name, t0, t1 in events:
        assert ev_name in MOTIONS and 0 < t0 < t1 <= duration


def test_neutral_pose_has_arms_down_legs_straight_and_ankles_under_the_root():
    pos = _pos(neutral_pose(SK)[None])[0]
    root = pos[INDEX["Hips"]]
    for side in ("Left", "Right"):
        shoulder, elbow, wrist = (pos[INDEX[f"{side}{j}"]] for j in ("Arm", "ForeArm", "Hand"))
        assert wrist[1] < elbow[1] < shoulder[1] - 0.2
        assert abs(wrist[0] - shoulder[0]) < 0.1  # along the body, not out in a T
        hip, knee, ankle, ball = (pos[INDEX[f"{side}{j}"]] for j in ("UpLeg", "Leg", "Foot", "ToeBase"))
        assert hip[2] > root[2] + 0.03  # the CMU root lies behind the hip joints
        np.testing.assert_allclose(ankle[2], root[2], atol=1e-6)  # as people stand
        np.testing.assert_allclose(ankle[0], hip[0], atol=1e-6)  # no sideways splay
        np.testing.assert_allclose(knee, 0.5 * (hip + ankle), atol=0.02)  # straight
        assert ball[1] == pytest.approx(pos[INDEX[f"{side}ToeEnd"], 1], abs=1e-6)  # the foot level


def _at(name, **kw):
    poses, events = scripted_with_events(name, SK, **kw)
    return poses, events, _pos(poses)


def test_swing_right_arm_goes_overhead_and_left_stays_down():
    _, _, pos = _at("swing_right_arm")
    assert (_y(pos, "RightHand") - _y(pos, "HeadTop")).max() > 0.1
    assert (_y(pos, "LeftHand") < _y(pos, "LeftArm") - 0.3).all()


def test_raise_lower_arms_raises_both_then_lowers():
    poses, (ev,), pos = _at("raise_lower_arms", fps=30.0)
    up = (_y(pos, "LeftHand") > _y(pos, "HeadTop")) & (_y(pos, "RightHand") > _y(pos, "HeadTop"))
    assert up.any()
    end = round(ev[2] * 30)
    assert _y(pos, "LeftHand")[end] < _y(pos, "LeftArm")[end] - 0.3


def test_transform_ends_with_forearms_crossed_on_the_chest():
    _, (ev,), pos = _at("transform", fps=30.0)
    p = pos[round(ev[2] * 30)]
    assert ev[0] == "transform"
    left, right = p[INDEX["LeftHandEnd"]], p[INDEX["RightHandEnd"]]
    assert left[0] < right[0]  # crossed: the left hand is on the right
    chest = p[INDEX["Spine1"]]
    for hand in (p[INDEX["LeftHand"]], p[INDEX["RightHand"]]):
        assert chest[1] - 0.1 < hand[1] < p[INDEX["Neck"], 1] + 0.1
        assert 0.05 < hand[2] - chest[2] < 0.4
    raised = pos[:round(ev[2] * 30)]
    assert (_y(raised, "LeftHand") > _y(raised, "LeftArm") + 0.05).any()


def test_crouch_goes_low_and_comes_back():
    _, _, pos = _at("crouch")
    hips = _y(pos, "Hips")
    assert hips.min() < 0.7 * hips[0]
    assert hips[-1] == pytest.approx(hips[0])


@pytest.mark.parametrize(("seed", "sign"), [(0, -1.0), (1, 1.0)])
def test_side_step_goes_to_the_side_given_by_seed(seed, sign):
    poses, events, pos = _at("side_step", seed=seed)
    x = poses[:, 0]  # facing +z, the subject's right is world -x
    far = x[np.argmax(np.abs(x))]
    assert np.sign(far) == sign and 0.3 < abs(far) < 0.5
    assert np.abs(poses[:, 2]).max() < 1e-9
    assert [e[0] for e in events] == ["side_step", "side_step"]
    gap = np.abs(pos[:, INDEX["LeftFoot"], 0] - pos[:, INDEX["RightFoot"], 0])
    assert gap.max() > 0.5  # legs apart sideways mid-step


def test_yaw_and_start_move_the_whole_motion():
    base = scripted("side_step", SK)
    turned = scripted("side_step", SK, yaw=np.pi / 2, start=(1.0, -2.0))
    np.testing.assert_allclose(heading(turned[:1]), [np.pi / 2], atol=1e-9)
    # turned to face +x, the subject's right is world +z
    np.testing.assert_allclose(turned[:, 0] - 1.0, 0.0, atol=1e-9)
    np.testing.assert_allclose(turned[:, 2] + 2.0, -base[:, 0], atol=1e-9)
    np.testing.assert_allclose(turned[:, 1], base[:, 1], atol=1e-9)


def test_turn_around_turns_a_full_circle():
    poses = scripted("turn_around", SK, fps=30.0)
    yaw = np.unwrap(heading(poses))
    assert yaw[-1] - yaw[0] == pytest.approx(2 * np.pi, abs=1e-6)
    assert 3.5 < len(poses) / 30.0 < 5.5


def test_speed_amplitude_and_seed():
    slow = scripted("transform", SK, fps=30.0)
    fast = scripted("transform", SK, fps=30.0, speed=2.0)
    assert abs(len(fast) - len(slow) / 2) <= 1
    still = scripted("transform", SK, amplitude=0.0)
    np.testing.assert_allclose(still, np.broadcast_to(still[0], still.shape), atol=1e-9)
    other = scripted("transform", SK, seed=5)
    assert other.shape != slow.shape or not np.allclose(other, slow)
    np.testing.assert_array_equal(scripted("transform", SK, seed=5), other)


def test_mixed_holds_every_gesture_in_about_30_s():
    dofs, events = scripted_dofs("mixed", SK, fps=10.0)
    assert 25 < len(dofs) / 10.0 < 40
    assert set(GESTURES) <= {e[0] for e in events}
    starts = [e[1] for e in events]
    assert starts == sorted(starts)


def test_min_jerk_between_keys_is_monotone_and_smooth():
    dofs, _ = scripted_dofs("swing_right_arm", SK, fps=100.0, seed=3)
    fwd = dofs[:, DOFS.index("r_fwd")]
    peak = int(np.argmax(fwd))
    assert (np.diff(fwd[:peak + 1]) >= -1e-9).all()
    assert np.abs(np.diff(fwd, 2)).max() < 0.5  # degrees per frame^2: no kinks


def test_bad_arguments_name_the_parameter():
    with pytest.raises(ValueError, match="name"):
        scripted("moonwalk", SK)
    with pytest.raises(ValueError, match="speed"):
        scripted("idle", SK, speed=0.0)
    with pytest.raises(ValueError, match="dofs"):
        dofs_to_poses(SK, np.zeros((3, 4)))


def test_game_poses_cover_the_gestures():
    poses = game_poses(SK, variants=2)
    pos = _pos(poses)
    assert 100 < len(poses) < 5000
    both_up = (_y(pos, "LeftHand") > _y(pos, "LeftArm")) & (_y(pos, "RightHand") > _y(pos, "RightArm"))
    assert both_up.any()
    assert (_y(pos, "Hips") < 0.7 * _y(_pos(neutral_pose(SK)[None]), "Hips")[0]).any()
    np.testing.assert_allclose(pos[:, :, 1].min(axis=1), 0.0, atol=1e-9)
