import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from treemocap.bvh import bvh_skeleton, bvh_to_poses, read_bvh
from treemocap.skeleton import (CONTRACT_NAMES, N_POINTS, NAMES, PARENTS, POSE_DIM, contract_joints,
                                euler_zyx_to_matrix, forward_kinematics, matrix_to_euler_zyx)


def test_hierarchy_is_topologically_sorted():
    assert PARENTS[0] == -1
    assert all(0 <= PARENTS[j] < j for j in range(1, N_POINTS))
    assert len(NAMES) == N_POINTS == 30
    assert len(CONTRACT_NAMES) == 15


@given(st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3))
def test_euler_matches_scipy_and_inverts(a):
    a = np.array(a)
    m = euler_zyx_to_matrix(a)
    ref = Rotation.from_euler("ZYX", a).as_matrix()  # intrinsic Z, then Y, then X = Rz Ry Rx
    assert np.allclose(m, ref, atol=1e-12)
    back = euler_zyx_to_matrix(matrix_to_euler_zyx(m))
    assert np.allclose(back, m, atol=1e-9)


def _reference_fk(clip, frame: int) -> dict[str, np.ndarray]:
    """Joint positions straight from the BVH offsets and channels, with scipy rotations."""
    unit = 0.0254 / 0.45
    starts = clip.channel_index
    glob_r, glob_p, out = {}, {}, {}
    for j, name in enumerate(clip.names):
        ch = clip.channels[j]
        vals = clip.motion[frame, starts[j]:starts[j] + len(ch)]
        rot = [(c[0], v) for c, v in zip(ch, vals) if c.endswith("rotation")]
        local = Rotation.from_euler("".join(a for a, _ in rot), [v for _, v in rot], degrees=True) if rot else Rotation.identity()
        off = clip.offsets[j] * unit
        p = PARENTS_OF(clip, j)
        if p < 0:
            pos = np.array([vals[ch.index(f"{a}position")] for a in "XYZ"]) * unit + off
            glob_r[j] = local
        else:
            pos = glob_p[p] + glob_r[p].apply(off)
            glob_r[j] = glob_r[p] * local
        glob_p[j] = pos
        out[name] = pos
    return out


def PARENTS_OF(clip, j):
    return int(clip.parents[j])


def test_fk_matches_independent_bvh_reference(shared_mocap):
    clip = read_bvh(shared_mocap / "bvh" / "05" / "05_04.bvh")
    sk = bvh_skeleton(clip)
    poses = bvh_to_poses(clip)
    pos, rot = forward_kinematics(sk, poses[[1, 300, 900]])
    for k, f in enumerate((1, 300, 900)):
        ref = _reference_fk(clip, f)
        for name in ("Hips", "LeftFoot", "RightHand", "Head", "LeftToeBase", "RightForeArm"):
            assert np.allclose(pos[k, NAMES.index(name)], ref[name], atol=1e-9), name
        # the collapsed (rigid) finger chain keeps its length from the wrist
        chain = sum(np.linalg.norm(clip.offsets[clip.names.index(n)]) for n in ("LeftHandIndex1", "LeftHandIndex1/End Site"))
        hand = np.linalg.norm(pos[k, NAMES.index("LeftHandEnd")] - pos[k, NAMES.index("LeftHand")])
        assert hand == pytest.approx(chain * 0.0254 / 0.45, rel=1e-9)
        assert np.allclose(pos[k, NAMES.index("HeadTop")], ref["Head/End Site"], atol=1e-9)
    assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-9)


def test_fk_single_pose_and_bad_shape(shared_mocap):
    sk = bvh_skeleton(read_bvh(shared_mocap / "bvh" / "07" / "07_01.bvh"))
    p, r = forward_kinematics(sk, np.zeros(POSE_DIM))
    assert p.shape == (30, 3) and r.shape == (30, 3, 3)
    with pytest.raises(ValueError, match="78 columns"):
        forward_kinematics(sk, np.zeros((2, 10)))


def test_contract_joints_head_is_midpoint():
    pos = np.random.default_rng(0).normal(size=(4, 30, 3))
    j = contract_joints(pos)
    assert j.shape == (4, 15, 3)
    h = CONTRACT_NAMES.index("head")
    assert np.allclose(j[:, h], 0.5 * (pos[:, NAMES.index("Head")] + pos[:, NAMES.index("HeadTop")]))
    assert np.allclose(j[:, CONTRACT_NAMES.index("left_elbow")], pos[:, NAMES.index("LeftForeArm")])


@given(st.integers(0, 2**31 - 1))
def test_mirror_poses_reflects_the_body_in_x(seed):
    from treemocap.body import get_body
    from treemocap.skeleton import MIRROR_POINTS, mirror_poses

    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 0.7, (4, POSE_DIM))
    sk = get_body("W06").skeleton
    a = forward_kinematics(sk, p)[0]
    b = forward_kinematics(sk, mirror_poses(p))[0]
    assert np.allclose(b, a[:, MIRROR_POINTS] * [-1.0, 1.0, 1.0], atol=1e-9)
    assert np.allclose(mirror_poses(mirror_poses(p)), p)


def test_mirror_tables_pair_left_with_right():
    from treemocap.skeleton import MIRROR_CONTRACT, MIRROR_POINTS

    assert NAMES[MIRROR_POINTS[NAMES.index("LeftHand")]] == "RightHand"
    assert NAMES[MIRROR_POINTS[NAMES.index("RHipJoint")]] == "LHipJoint"
    assert NAMES[MIRROR_POINTS[NAMES.index("Head")]] == "Head"
    assert CONTRACT_NAMES[MIRROR_CONTRACT[CONTRACT_NAMES.index("left_knee")]] == "right_knee"
    assert (MIRROR_POINTS[MIRROR_POINTS] == np.arange(N_POINTS)).all()


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
@example(693)
def test_continuous_euler_keeps_rotations_and_makes_curves_smooth(seed):
    from treemocap.skeleton import continuous_euler, euler_zyx_to_matrix, matrix_to_euler_zyx, wrap_angles

    rng = np.random.default_rng(seed)
    # a smooth motion of every joint, through +-180 degrees and past y = +-90 degrees
    t = np.linspace(0.0, 1.0, 60)[:, None]
    smooth = rng.uniform(-3, 3, 75) + rng.uniform(-6, 6, 75) * t
    # at gimbal lock itself only z - x is defined (seed 693 passes within 1e-4 of it)
    assume(np.abs(np.cos(smooth.reshape(60, 25, 3)[..., 1])).min() > 1e-3)
    poses = np.zeros((60, POSE_DIM))
    poses[:, :3] = rng.normal(size=3)
    # as a tracker reports them: each frame's principal Euler triple
    poses[:, 3:] = matrix_to_euler_zyx(euler_zyx_to_matrix(smooth.reshape(60, 25, 3))).reshape(60, -1)
    out = continuous_euler(poses)
    np.testing.assert_array_equal(out[:, :3], poses[:, :3])
    np.testing.assert_allclose(euler_zyx_to_matrix(out[:, 3:].reshape(60, 25, 3)),
                               euler_zyx_to_matrix(poses[:, 3:].reshape(60, 25, 3)), atol=1e-9)
    assert np.abs(np.diff(out[:, 3:], axis=0)).max() <= np.abs(wrap_angles(np.diff(poses[:, 3:], axis=0))).max() + 1e-9
    assert np.abs(np.diff(out[:, 3:], axis=0)).max() < 1.0  # no jump of a whole or half turn
