import numpy as np

from treemocap.body import get_body, neutral_pose
from treemocap.camera import default_camera
from treemocap.outputs import draw_overlay
from treemocap.skeleton import contract_joints, forward_kinematics
from treemocap.tracker import FrameResult


def _result(body, cam, z: float) -> FrameResult:
    pose = neutral_pose(root_height_m=body.root_height_m, arm_down_deg=70.0)
    pose[2] = z
    joints = contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0]
    return FrameResult(0, 0.0, joints_3d=joints, joints_2d=cam.project(joints), root=pose[:3], pose=pose)


def test_overlay_blends_the_model_over_the_frame():
    body, cam = get_body("M04"), default_camera()
    frame = np.full((cam.height, cam.width, 3), 40, np.uint8)
    out = draw_overlay(frame, _result(body, cam, 0.0), body, cam)
    hip = np.round(cam.project(np.array([0.0, body.root_height_m, 0.0]))).astype(int)
    assert out.shape == frame.shape and (out[hip[1], hip[0]] != 40).any()
    assert (frame == 40).all()  # the input is left alone


def test_overlay_of_a_body_reaching_behind_the_camera_draws_the_skeleton():
    """A part behind the near plane cannot be rendered; the frame still gets its skeleton."""
    body, cam = get_body("M04"), default_camera()
    res = _result(body, cam, 2.95)  # 5 cm before the camera: the hands are behind it
    frame = np.zeros((cam.height, cam.width, 3), np.uint8)
    out = draw_overlay(frame, res, body, cam)
    assert out.any()
