import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from treemocap.body import get_body, put_on_floor
from treemocap.camera import Camera, default_camera, rolled_camera
from treemocap.mocap import load_clip, place_on_ground, retarget
from treemocap.render import render_silhouettes
from treemocap.skeleton import CONTRACT_NAMES, contract_joints, forward_kinematics
from treemocap.tracker import (GIRTH_FRAMES, MAX_FIT_DISTANCE, RELOCK_FRAMES, SCALE_FRAMES, SHADOW_REACH_M,
                               SIDEWAYS_MIN_PX, SIZE_RISE_FRAMES, Tracker, TrackerConfig, contact_by_heading,
                               estimate_height, median_column, occluded_mask, per_frame_gain, sideways,
                               standing_silhouette)


@given(st.floats(0.01, 0.99), st.sampled_from([1 / 15, 1 / 25, 1 / 30, 1 / 60]), st.integers(2, 4))
def test_a_gain_takes_the_same_share_per_second_at_any_frame_rate(gain, dt, n):
    # n frames of dt / n leave what one frame of dt leaves; at 30 fps the gain is as given
    left = (1.0 - per_frame_gain(gain, dt / n)) ** n
    assert left == pytest.approx(1.0 - per_frame_gain(gain, dt), rel=1e-9)
    assert per_frame_gain(gain, 1 / 30) == pytest.approx(gain, rel=1e-12)
    assert per_frame_gain(gain, 1 / 15) > gain > per_frame_gain(gain, 1 / 60)


#: For :func:`_sequence`'s clips, which are in the small tree: the tree holds their leans
#: towards the camera, which standing them upright (for poses the tree lacks) only cuts.
IN_TREE = TrackerConfig(depth_lean_kept=1.0)


def _sequence(shared_mocap, body, frames=slice(3, 3 + 6 * 40, 6), shift=(0.3, -0.2), clip="05_04"):
    """Silhouettes of a clip of the small tree (05_04: a dance) at frames between its samples, moved on the ground."""
    p, sk, _ = load_clip(shared_mocap / "bvh" / clip[:2] / f"{clip}.bvh")
    p = place_on_ground(body.skeleton, retarget(p[frames], sk, body.skeleton), per_frame=False)
    p[:, 0] += shift[0] - p[0, 0]
    p[:, 2] += shift[1] - p[0, 2]
    cam = default_camera()
    masks = render_silhouettes(body, p, cam.scaled(320, 240))
    truth = contract_joints(forward_kinematics(body.skeleton, p)[0])
    return cam, masks, truth, p


def test_tracks_a_short_sequence(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, truth, poses = _sequence(shared_mocap, body)
    tr = Tracker(small_tree, cam, IN_TREE)
    errs, roots = [], []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        assert r.joints_3d is not None and r.joints_2d.shape == (15, 2)
        errs.append(np.linalg.norm(r.joints_3d - truth[i], axis=1).mean())
        roots.append(np.linalg.norm(r.root[[0, 2]] - poses[i, [0, 2]]))
    assert np.mean(errs) < 0.12, np.mean(errs)
    assert np.median(roots) < 0.10


def test_recovers_after_the_person_is_hidden(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, truth, _ = _sequence(shared_mocap, body)
    masks = masks.copy()
    masks[10:20] = False
    tr = Tracker(small_tree, cam, IN_TREE)
    err = []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        err.append(np.nan if r.joints_3d is None else np.linalg.norm(r.joints_3d - truth[i], axis=1).mean())
    err = np.array(err)
    assert np.isnan(err[10:20]).all()
    assert np.nanmin(err[20:25]) < 0.10


def test_a_silhouette_no_pose_fits_is_no_person_and_the_track_goes_on(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, truth, _ = _sequence(shared_mocap, body)
    masks = masks.copy()
    masks[10:13] = True  # the whole picture foreground: a light switched on, a moved camera
    masks[13, 20:220, 10:310] = True
    tr = Tracker(small_tree, cam, IN_TREE)
    res = [tr.process_mask(m, i, i / 30) for i, m in enumerate(masks)]
    assert all(r.unfit and r.joints_3d is None and r.distance > MAX_FIT_DISTANCE for r in res[10:14])
    assert not any(r.unfit for r in res[:10] + res[14:])
    err = [np.linalg.norm(r.joints_3d - t, axis=1).mean() for r, t in zip(res[14:], truth[14:])]
    assert min(err[:5]) < 0.10 and np.mean(err) < 0.12


def test_plain_dynamics_and_distances_run(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, truth, _ = _sequence(shared_mocap, body, frames=slice(3, 60, 6))
    for cfg in (TrackerConfig(dynamics="plain"), TrackerConfig(distance="xor"), TrackerConfig(distance="wxor")):
        tr = Tracker(small_tree, cam, cfg)
        r = [tr.process_mask(m, i, 0.0) for i, m in enumerate(masks)]
        assert all(x.joints_3d is not None for x in r)
    with pytest.raises(ValueError, match="distance"):
        TrackerConfig(distance="chamfer")


def test_occluded_mask_maps_parts_to_joints():
    from treemocap.body import PARTS

    hidden, inflate = occluded_mask(1 << PARTS.index("l_forearm"))
    names = [n for n, h in zip(CONTRACT_NAMES, hidden) if h]
    assert names == ["left_elbow"]
    assert inflate[CONTRACT_NAMES.index("left_wrist")] and not inflate[CONTRACT_NAMES.index("right_wrist")]
    assert not occluded_mask(0)[0].any()


@pytest.mark.parametrize("roll", [0.0, 8.0])
def test_estimate_height(roll):
    from treemocap.body import neutral_pose

    cam = rolled_camera(default_camera(), roll)
    for bid, x in (("M10", 0.4), ("C03", -0.3), ("W01", 0.0)):
        body = get_body(bid)
        p = neutral_pose(arm_down_deg=70.0)
        p[0], p[2] = x, 0.3
        p = put_on_floor(body, p[None], per_frame=True)
        m = render_silhouettes(body, p, cam.scaled(320, 240))
        h = estimate_height(list(m), cam)
        assert h == pytest.approx(body.height_m, rel=0.04), bid


def test_height_seen_from_behind_is_ranged_from_the_heels():
    """From behind the lowest pixel is a heel, some 25 cm nearer the camera than toes would
    be: ranged as the toes, the subject reads 2% tall."""
    from treemocap.tracker import HeightGauge

    body, cam = get_body("W04"), default_camera()
    gauge = HeightGauge(cam)
    table = contact_by_heading(body, cam.scaled(320, 240))
    front, back = standing_silhouette(body, cam.scaled(320, 240), np.array([0.0, np.pi]))
    assert gauge(front, toe_m=table[0]) == pytest.approx(body.height_m, rel=0.015)
    assert gauge(back, toe_m=table[table.size // 2]) == pytest.approx(body.height_m, rel=0.015)
    assert gauge(back) > 1.015 * body.height_m  # the toes' offset, which the heels lack


def test_a_walker_is_reported_facing_the_way_they_walk(small_tree):
    """A body facing the camera, its root moving away from it faster than
    WALK_TURN_SPEED_M_S over the last WALK_FACING_WINDOW_S (0.7 s of a fresh track's walk
    suffice): the front is taken for the way it walks, the twin (its back to the camera) is
    reported. Slower (away at 0.6 m/s, a dance's step backwards), stepping sideways, or away
    and then back (the depth's jitter), the front the track predicts (the camera, on a
    fresh track) stands."""
    from treemocap.body import neutral_pose
    from treemocap.evaluate import facing
    from treemocap.tracker import WALK_FACING_SPEED_M_S, WALK_FACING_WINDOW_S, WALK_TURN_SPEED_M_S, FrameResult

    body = get_body("M04")
    pose = put_on_floor(body, neutral_pose(arm_down_deg=60.0)[None], per_frame=True)[0]
    joints = contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0]
    assert facing(joints[None])[0] @ [0.0, 1.0] > 0.9  # facing +z, the default camera

    def reported(dx: float, dz: float, back: bool = False, seconds: float = WALK_FACING_WINDOW_S) -> np.ndarray:
        """The front reported after the root moved by (dx, dz) m in ``seconds``, uniformly
        (or there and back), the track no older than that."""
        tr = Tracker(small_tree, default_camera())
        t = np.linspace(0.0, seconds, 31)[:-1]
        f = t / seconds - 1.0
        if back:
            f = -np.minimum(f + 1.0, -f)
        tr._clock = seconds
        tr._walk = [(ti, fi * dx, fi * dz) for ti, fi in zip(t, f)]
        res = FrameResult(0, 0.0, joints_3d=joints.copy(), root=pose[:3].copy(), pose=pose.copy())
        tr._choose_facing(res)
        assert abs(tr._heading) < 0.1 or abs(abs(tr._heading) - np.pi) < 0.1  # the front tracked is the one reported
        return facing(res.joints_3d[None])[0]

    fast = 1.2 * WALK_TURN_SPEED_M_S * WALK_FACING_WINDOW_S
    slow = 1.2 * WALK_FACING_SPEED_M_S * WALK_FACING_WINDOW_S
    assert slow < 0.8 * fast
    assert reported(0.0, -fast) @ [0.0, 1.0] < -0.9  # walking away: the back is to the camera
    assert reported(0.0, fast) @ [0.0, 1.0] > 0.9  # walking towards it
    assert reported(-0.3 * fast, -fast) @ [0.0, 1.0] < -0.9  # and away at an angle
    assert reported(0.0, -slow) @ [0.0, 1.0] > 0.9  # too slow to turn the front round
    assert reported(0.0, -0.8 * slow / 1.2) @ [0.0, 1.0] > 0.9
    assert reported(0.0, -fast, back=True) @ [0.0, 1.0] > 0.9
    assert reported(fast, 0.0) @ [0.0, 1.0] > 0.9  # a side step: front and back both 90 degrees off
    # a walk entering the picture is taken within 0.7 s
    assert reported(0.0, -0.7 * 1.2 * WALK_TURN_SPEED_M_S, seconds=0.7) @ [0.0, 1.0] < -0.9


def test_a_walks_first_steps_are_turned_round_once_the_walk_sets_the_front(small_tree):
    """Frames facing the camera while walking away from it, held by a WalkRevision: the
    track's first frame whose front the walk set turns round the held frames of the walk
    (faced more than 90 degrees off it, the twin within WALK_FACING_AGREE), not those
    before a frame without a person, nor one facing sideways (its twin faces sideways too);
    a later walk turns none; the frames come out in order, ``hold`` frames late."""
    from treemocap.body import neutral_pose
    from treemocap.evaluate import facing
    from treemocap.mocap import heading, set_heading
    from treemocap.tracker import FrameResult, WalkRevision

    body = get_body("M04")
    tracker = Tracker(small_tree, default_camera())

    def frame(i: int, turn: float = 0.0) -> FrameResult:
        pose = neutral_pose(arm_down_deg=60.0)
        pose[2] = -0.05 * i  # walking away from the camera (at z = 3 m), 1.5 m/s
        pose = set_heading(pose[None], heading(pose[None]) + turn)[0]
        pose = put_on_floor(body, pose[None], per_frame=True)[0]
        joints = contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0]
        return FrameResult(i, i / 30, joints_3d=joints, root=pose[:3].copy(), pose=pose)

    revise = WalkRevision(15, tracker.turn_round)
    out = []
    for i in range(50):
        res = FrameResult(i, i / 30) if i == 8 else frame(i, np.pi / 2 if i == 20 else 0.0)
        if i in (25, 45):
            res.walk_yaw = np.pi  # towards -z, the tracker's walk rule's yaw
        got = revise.push(res, i)
        assert len(out) + len(got) == max(0, i + 1 - 15)
        out += got
    out += revise.flush()
    assert [payload for _, payload in out] == [r.frame for r, _ in out] == list(range(50))
    front = {r.frame: facing(r.joints_3d[None])[0] @ [0.0, 1.0] for r, _ in out if r.joints_3d is not None}
    assert all(front[i] > 0.9 for i in range(8))  # before the frame without a person
    assert all(front[i] < -0.9 for i in range(10, 25) if i != 20)  # the back to the camera, as walked
    assert abs(front[20]) < 0.1  # sideways: left as it was
    assert all(front[i] > 0.9 for i in range(25, 50))  # after: the tracker's own, a later walk's too


def test_view_twin_has_the_same_silhouette_and_faces_the_other_way(shared_mocap):
    from treemocap.body import neutral_pose
    from treemocap.evaluate import facing
    from treemocap.mocap import set_heading
    from treemocap.tracker import view_twin

    body = get_body("M04")
    cam = default_camera()
    pose = neutral_pose(arm_down_deg=60.0)
    pose[0], pose[2] = 0.4, -0.3
    pose = put_on_floor(body, set_heading(pose[None], 0.5), per_frame=True)[0]
    joints = contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0]
    n = pose[:3] - cam.center
    n[1] = 0.0
    n /= np.linalg.norm(n)
    tj, twin = view_twin(joints, pose, n)
    fk = contract_joints(forward_kinematics(body.skeleton, twin[None])[0])[0]
    assert np.allclose(fk, tj, atol=1e-9)
    # the front's component along the view flips, the one across it stays
    f, g, v = facing(joints), facing(tj), n[[0, 2]]
    assert f @ v == pytest.approx(-(g @ v), abs=1e-6)
    assert f @ [v[1], -v[0]] == pytest.approx(g @ [v[1], -v[0]], abs=1e-6)
    # seen from far away along the normal (nearly orthographic) the two silhouettes are one
    far = Camera(320, 240, 2770.0, 2770.0, 159.5, 119.5, cam.R, cam.R @ -np.array([0.4, 1.0, 30.0]))
    _, twin = view_twin(joints, pose, np.array([0.0, 0.0, -1.0]))
    a, b = render_silhouettes(body, np.stack([pose, twin]), far)
    assert (a & b).sum() / (a | b).sum() > 0.95


def test_scale_of_a_small_subject_is_measured(small_tree, shared_mocap):
    """A child tracked with the adult tree gets its size factor from its standing height."""
    from treemocap.body import neutral_pose

    child = get_body("C05")
    p = neutral_pose(arm_down_deg=70.0)
    p = put_on_floor(child, np.repeat(p[None], 3, axis=0), per_frame=True)
    masks = render_silhouettes(child, p, default_camera().scaled(320, 240))
    tr = Tracker(small_tree, default_camera())
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
    assert r.scale == pytest.approx(child.height_m / get_body("M04").height_m, rel=0.05)


def test_a_silhouette_wider_than_the_model_is_measured_and_thinned(small_tree, shared_mocap):
    """The model's own silhouettes read 0 px wider; dilated by 3 px (loose clothes, a fuller body),
    2-3 (the whole pixels of the offset, rounded down: a disc's rim on the pixel grid is under 3)."""
    import cv2

    cam, masks, _, _ = _sequence(shared_mocap, get_body("M04"))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
    wide = np.stack([cv2.dilate(m.astype(np.uint8), disc) > 0 for m in masks])
    assert len(masks) > GIRTH_FRAMES
    for seq, expected, cfg in ((masks, {0}, TrackerConfig()), (wide, {2, 3}, TrackerConfig()),
                               (wide, {0}, TrackerConfig(adapt_girth=False))):
        tr = Tracker(small_tree, cam, cfg)
        for i, m in enumerate(seq[:GIRTH_FRAMES]):
            tr.process_mask(m, i, i / 30)
            if i < GIRTH_FRAMES - 1:
                assert tr.girth_px == 0  # fixed once, from the first frames
        assert tr.girth_px in expected


def test_sideways_thins_and_widens_runs_only():
    m = np.zeros((30, 40), bool)
    m[5:25, 10:30] = True
    for px, width in ((3, 14), (-2, 24), (0, 20)):
        out = sideways(m, px)
        assert out.sum(axis=1).max() == width
        assert out.any(axis=1).sum() == 20  # as tall as before
    with pytest.raises(ValueError, match="px"):
        sideways(m, 99)


def test_sideways_keeps_the_head_narrow_runs_and_the_picture_edges():
    m = np.zeros((30, 40), bool)
    m[2:6, 18:22] = True  # a head, 4 px wide
    m[6:20, 10:30] = True  # a body
    m[20:28, 0:6] = True  # a leg at the picture's left edge
    m[20:28, 14:18] = True  # a foot seen from the front, 4 px wide
    out = sideways(m, 3, keep_top=4)
    np.testing.assert_array_equal(out[:6], m[:6])  # 4 rows from the top; then narrow runs stay
    assert out[10].sum() == 14
    assert out[24, :6].sum() == 3 and out[24, 0]  # thinned on the inside only
    assert SIDEWAYS_MIN_PX + 2 > 4 and out[24, 14:18].all()  # too narrow to lose a pixel each side
    assert sideways(m, 3, keep_top=0)[2:6].sum(axis=1).tolist() == [4] * 4
    assert out.any(axis=1).tolist() == m.any(axis=1).tolist()  # no row empties


def test_limb_and_rest_render_the_same_body(jittered_poses):
    """The limb refinement renders a limb apart from the rest: together they are the body."""
    from treemocap.render import render_coverage
    from treemocap.skeleton import angle_slice
    from treemocap.tracker import LIMBS, _group_bits, _moves_with, _submesh

    body = get_body("W06")
    cam = default_camera(160, 120)
    p = jittered_poses(body, 6, seed=5)
    whole = render_silhouettes(body, p, cam)
    moving = [_moves_with(body, joints[0]) for joints in LIMBS.values()]
    cover = render_coverage(body, p, cam, _group_bits([~m for m in moving]))
    assert np.array_equal(cover != 0, whole)
    for k, (joints, m) in enumerate(zip(LIMBS.values(), moving)):
        assert 0 < m.sum() < m.size
        rest = ((cover >> k) & 1).astype(bool)
        assert np.array_equal(rest, render_silhouettes(_submesh(body, ~m), p, cam))
        assert np.array_equal(whole, rest | render_silhouettes(_submesh(body, m), p, cam))
        if joints[0] == "LeftShoulder":  # the rest does not move with the limb's angles
            moved = p.copy()
            moved[:, angle_slice("LeftArm")] += 0.5
            assert np.array_equal(rest, (render_coverage(body, moved, cam, _group_bits([~m])) & 1).astype(bool))
            assert not np.array_equal(whole, render_silhouettes(body, moved, cam))


def test_limb_refinement_does_not_hurt_tracking(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, truth, _ = _sequence(shared_mocap, body)
    errs = {}
    for k in (0, 8):
        tr = Tracker(small_tree, cam, TrackerConfig(refine_limbs=k))
        e = []
        for i, m in enumerate(masks):
            r = tr.process_mask(m, i, i / 30)
            if r.joints_3d is not None:
                rel = (r.joints_3d - r.joints_3d[0]) - (truth[i] - truth[i, 0])
                e.append(np.linalg.norm(rel, axis=-1).mean())
        errs[k] = float(np.mean(e))
    assert errs[8] <= errs[0] + 0.005


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), p=st.floats(0.001, 0.9))
def test_median_column_equals_numpy_median(seed, p):
    mask = np.random.default_rng(seed).random((12, 17)) < p
    mask[3, 5] = True
    assert median_column(mask) == np.median(np.nonzero(mask)[1])


def test_contact_by_heading_toes_side_and_heels():
    cam = default_camera().scaled(320, 240)
    along = contact_by_heading(get_body("M04"), cam, n=8)
    front, side, back = along[0], along[2], along[4]
    # facing the camera the toes reach nearest it; seen from behind, the heels barely do
    assert front < side < back <= 0.02
    assert front < -0.15
    np.testing.assert_allclose(along[1:4], along[7:4:-1], atol=0.03)  # left and right turns alike


def test_typical_contact_is_the_trees_upright_poses_by_heading():
    """Poses standing on both feet facing the camera with the lowest point 22 cm before the
    root (and a few outliers), others side on at 5 cm: the middle half's mean per heading;
    a crouch does not count, and a heading with too few poses keeps the fallback."""
    from types import SimpleNamespace

    from treemocap.body import neutral_pose
    from treemocap.mocap import heading, set_heading
    from treemocap.tracker import CONTACT_MIN_POSES, _forward_yaw, typical_contact

    body = get_body("M04")
    view = np.array([0.0, 0.0, -1.0])

    def poses(yaw: float, along: float, n: int, lift: float = 0.0):
        p = put_on_floor(body, neutral_pose(arm_down_deg=60.0)[None], per_frame=True)[0]
        p = np.repeat(set_heading(p[None], heading(p[None]) + yaw), n, axis=0)
        p[:, 1] -= lift
        j = contract_joints(forward_kinematics(body.skeleton, p)[0])
        c = p[:, :3] + np.reshape(along, (-1, 1)) * view
        c[:, 1] = 0.0
        return p, j, c

    rng = np.random.default_rng(0)
    sets = [poses(0.0, np.r_[np.full(60, -0.22), rng.uniform(-0.6, 0.3, 10)], 70),
            poses(np.pi / 2, -0.05, 60), poses(np.pi / 2, -0.40, 80, lift=0.3),  # crouched: not upright
            poses(np.pi, -0.01, CONTACT_MIN_POSES - 1)]
    tree = SimpleNamespace(poses=np.concatenate([p for p, _, _ in sets]), joints=np.concatenate([j for _, j, _ in sets]),
                           contact=np.concatenate([c for _, _, c in sets]), facing_yaw=0.0)
    got = typical_contact(tree, view, body.root_height_m, np.full(16, 9.0))
    face, side = (int(np.round(_forward_yaw(j[:1])[0] / (np.pi / 8))) % 16 for _, j, _ in sets[:2])
    assert got[face] == pytest.approx(-0.22, abs=1e-6) and got[side] == pytest.approx(-0.05, abs=1e-6)
    assert np.all(np.delete(got, [face, side]) == 9.0)  # the back's too few, the crouch's not upright


def _arms_up_then_down(body, up: int, down: int, side: str = "r") -> np.ndarray:
    """Silhouettes (320x240, default camera) of ``body`` with an arm raised over the head,
    then standing with the arms down."""
    from treemocap.motions import DOFS, dofs_to_poses

    dofs = np.zeros((up + down, len(DOFS)))
    dofs[:up, DOFS.index(f"{side}_side")] = 170.0
    return render_silhouettes(body, dofs_to_poses(body.skeleton, dofs), default_camera().scaled(320, 240))


def test_head_on_top_tells_a_raised_hand():
    from treemocap.tracker import head_on_top

    body = get_body("W06")
    cam = default_camera().scaled(320, 240)
    px = 3.0 / cam.fx  # metres per pixel at the subject's 3 m
    for side in ("r", "l"):
        masks = _arms_up_then_down(body, 1, 1, side)
        assert not head_on_top(masks[0], px) and head_on_top(masks[1], px)


def test_size_is_measured_on_frames_with_the_hands_down(small_tree, shared_mocap):
    """A subject who starts with a hand over the head is not measured as tall as the hand."""
    body = get_body("W06")
    masks = _arms_up_then_down(body, 12, 6)
    tr = Tracker(small_tree, default_camera())
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
    assert r.scale == pytest.approx(body.height_m / get_body("M04").height_m, rel=0.04)
    assert len(tr._seen_heights) > len(tr._heights) > 0


def _smoothed(poses, fps=30.0, **kw):
    from treemocap.tracker import PoseSmoother

    sm = PoseSmoother(kw.get("hz", 0.5), kw.get("beta", 0.25))
    return np.array([sm(p, i / fps) for i, p in enumerate(poses)])


def _root_rotation(poses):
    from treemocap.skeleton import angle_slice, euler_zyx_to_matrix

    return euler_zyx_to_matrix(poses[:, angle_slice("Hips")])


def test_smoother_keeps_a_still_pose_and_removes_its_jitter():
    from treemocap.body import neutral_pose

    rng = np.random.default_rng(3)
    pose = neutral_pose(root_height_m=0.95)
    pose[3:] += rng.uniform(-0.6, 0.6, 75)
    still = _smoothed(np.repeat(pose[None], 20, axis=0))
    np.testing.assert_allclose(still, np.repeat(pose[None], 20, axis=0), atol=1e-9)
    noisy = np.repeat(pose[None], 90, axis=0)
    noisy[:, :3] += rng.normal(0.0, 0.02, (90, 3))
    noisy[:, 3:] += rng.normal(0.0, 0.05, (90, 75))
    out = _smoothed(noisy)[30:]
    def err(q):  # root metres, and rotation angle of the root joint, radians
        r = np.einsum("nji,jk->nik", _root_rotation(q), _root_rotation(pose[None])[0])
        return np.linalg.norm(q[:, :3] - pose[:3], axis=1), np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1))
    (root_in, rot_in), (root_out, rot_out) = err(noisy[30:]), err(out)
    assert root_out.mean() < 0.5 * root_in.mean()
    assert rot_out.mean() < 0.4 * rot_in.mean()


def test_smoother_follows_a_steady_turn_through_180_degrees():
    from treemocap.body import neutral_pose
    from treemocap.mocap import heading, set_heading

    fps, rate = 30.0, 1.5  # rad/s
    base = neutral_pose(root_height_m=0.95)
    yaw = 2.5 + rate * np.arange(90) / fps  # crosses +-pi after 0.4 s
    poses = set_heading(np.repeat(base[None], 90, axis=0), yaw)
    got = heading(_smoothed(poses, fps))
    lag = np.angle(np.exp(1j * (yaw - got)))
    assert np.all(np.abs(np.angle(np.exp(1j * np.diff(got)))) < 2 * rate / fps)  # no jump at +-pi
    assert np.all(lag[15:] > 0) and np.all(lag[15:] < 0.25)  # behind, by less than 0.17 s of the turn


def test_smoother_takes_a_lasting_flip_a_frame_late_and_drops_a_glitch():
    from treemocap.body import neutral_pose
    from treemocap.mocap import heading, set_heading

    base = neutral_pose(root_height_m=0.95)
    def smoothed_heading(yaw):
        got = heading(_smoothed(set_heading(np.repeat(base[None], len(yaw), axis=0), yaw)))
        return np.abs(np.angle(np.exp(1j * got)))
    flip = np.r_[np.zeros(16), np.full(6, np.pi)]  # a front/back flip after the warm-up
    np.testing.assert_allclose(smoothed_heading(flip), np.r_[np.zeros(17), np.full(5, np.pi)], atol=1e-9)
    glitch = np.zeros(22)
    glitch[16] = np.pi  # one frame's estimate turned round
    np.testing.assert_allclose(smoothed_heading(glitch), 0.0, atol=1e-9)


def _lagged(poses, lag, none=()):
    """Poses through a LagSmoother (frames in ``none`` without a person); the output in frame order."""
    from treemocap.tracker import FrameResult, LagSmoother

    def report(res, pose):
        res.pose = pose

    sm = LagSmoother(lag, report)
    out = []
    for i, p in enumerate(poses):
        got = sm.push(FrameResult(i, i / 30, pose=None if i in none else np.array(p, float)), i)
        assert len(out) + len(got) == max(0, i + 1 - lag)  # each frame comes out lag frames late
        out += got
    out += sm.flush()
    assert [payload for _, payload in out] == [r.frame for r, _ in out] == list(range(len(poses)))
    return [r.pose for r, _ in out]


def test_lag_smoother_keeps_a_still_pose_and_removes_jitter_without_delay():
    from treemocap.body import neutral_pose

    rng = np.random.default_rng(4)
    pose = neutral_pose(root_height_m=0.95)
    pose[3:] += rng.uniform(-0.6, 0.6, 75)
    np.testing.assert_allclose(np.array(_lagged(np.repeat(pose[None], 12, axis=0), 4)),
                               np.repeat(pose[None], 12, axis=0), atol=1e-9)
    # a steady walk with jitter: the smoothed root is on the line, not behind it
    walk = np.repeat(pose[None], 60, axis=0)
    walk[:, 0] = np.linspace(0.0, 1.0, 60)
    noisy = walk.copy()
    noisy[:, :3] += rng.normal(0.0, 0.02, (60, 3))
    out = np.array(_lagged(noisy, 9))[10:-10]
    err_in = np.linalg.norm(noisy[10:-10, :3] - walk[10:-10, :3], axis=1).mean()
    err_out = np.linalg.norm(out[:, :3] - walk[10:-10, :3], axis=1)
    assert err_out.mean() < 0.4 * err_in
    assert abs(np.mean(out[:, 0] - walk[10:-10, 0])) < 0.003  # no lag along the walk
    assert _lagged(noisy[:3], 0)[1] is not None and np.array_equal(_lagged(noisy[:3], 0)[1], noisy[1])


def test_lag_smoother_puts_a_flip_on_its_frame_drops_a_glitch_and_keeps_stretches_apart():
    from treemocap.body import neutral_pose
    from treemocap.mocap import heading, set_heading

    base = neutral_pose(root_height_m=0.95)
    def headings(yaw, **kw):
        out = _lagged(set_heading(np.repeat(base[None], len(yaw), axis=0), yaw), 4, **kw)
        return np.array([np.nan if p is None else abs(np.angle(np.exp(1j * heading(p[None])[0]))) for p in out])
    flip = np.r_[np.zeros(10), np.full(10, np.pi)]
    np.testing.assert_allclose(headings(flip), flip, atol=1e-9)
    glitch = np.zeros(20)
    glitch[9] = np.pi
    np.testing.assert_allclose(headings(glitch), 0.0, atol=1e-9)
    # frames without a person stay empty and split the stream: nothing leaks across them
    steps = np.r_[np.zeros(8), np.full(8, 0.6)]
    got = headings(steps, none=(8,))
    assert np.isnan(got[8])
    np.testing.assert_allclose(got[:8], 0.0, atol=1e-9)
    np.testing.assert_allclose(got[9:], 0.6, atol=1e-9)


@given(seed=st.integers(0, 2**31), slope=st.floats(-0.1, 0.1), start=st.floats(1.0, 6.0))
@settings(max_examples=40, deadline=None)
def test_local_depth_finds_the_line_through_readings_despite_a_lost_foot(seed, slope, start):
    from treemocap.tracker import local_depth

    rng = np.random.default_rng(seed)
    t = np.arange(-9.0, 10.0)
    w = np.exp(-0.5 * (t / 9.0) ** 2)
    z = start + slope * t
    assert local_depth(t, z, w) == pytest.approx(start, abs=1e-9)
    noisy = z + rng.normal(0.0, 0.01, t.size)
    lost = noisy.copy()
    lost[rng.choice(t.size, 3, replace=False)] += rng.uniform(0.5, 3.0, 3)  # feet lost: read far
    assert abs(local_depth(t, lost, w) - start) < 0.03
    assert abs(local_depth(t, lost, w) - start) < 0.25 * abs(float(np.average(lost, weights=w)) - start) + 1e-3


def test_lag_smoother_moves_the_root_to_the_depth_the_readings_show():
    """A subject walking away at 1.5 m/s whose causal depth trails by 0.3 m: the delayed output
    is on the readings' line; with no readings the trailing depth stays."""
    from treemocap.body import neutral_pose
    from treemocap.tracker import FrameResult, LagSmoother

    axis = np.array([0.1, 0.0, 0.995])  # the ground line of a column right of the centre
    pose = neutral_pose(root_height_m=0.95)
    depth = 3.0 + 0.05 * np.arange(40)
    readings = depth.copy()
    readings[[12, 20, 21]] += 1.5  # feet lost
    held = depth - 0.3

    def run(with_readings):
        sm = LagSmoother(9, lambda res, p: setattr(res, "pose", p))
        out = []
        for i in range(40):
            p = pose.copy()
            p[:3] += (held[i] - 3.0) * axis
            out += sm.push(FrameResult(i, i / 30, pose=p, depth_m=float(held[i]),
                                       depth_reading_m=float(readings[i]) if with_readings else None,
                                       depth_axis=axis))
        out += sm.flush()
        return np.array([(r.pose[:3] - pose[:3]) @ axis / (axis @ axis) + 3.0 for r, _ in out])

    np.testing.assert_allclose(run(True), depth, atol=0.01)
    np.testing.assert_allclose(run(False)[9:-9], held[9:-9], atol=1e-9)


@given(seed=st.integers(0, 2**31), n=st.integers(1, 12))
@settings(max_examples=40, deadline=None)
def test_smooth_poses_keeps_equal_poses_and_ignores_order(seed, n):
    from treemocap.skeleton import euler_zyx_to_matrix
    from treemocap.tracker import smooth_poses

    rng = np.random.default_rng(seed)
    pose = np.r_[rng.normal(0, 1, 3), rng.uniform(-np.pi, np.pi, 75)]
    w = rng.uniform(0.1, 1.0, n)
    rot = lambda q: euler_zyx_to_matrix(q[3:].reshape(-1, 3))
    same = smooth_poses(np.repeat(pose[None], n, axis=0), w)
    np.testing.assert_allclose(same[:3], pose[:3], atol=1e-9)
    np.testing.assert_allclose(rot(same), rot(pose), atol=1e-7)  # equivalent Euler angles may differ
    poses = pose + np.r_[rng.normal(0, 0.05, (n, 3)).T, rng.normal(0, 0.2, (n, 75)).T].T
    order = rng.permutation(n)
    a, b = smooth_poses(poses, w), smooth_poses(poses[order], w[order])
    np.testing.assert_allclose(a[:3], b[:3], atol=1e-9)
    np.testing.assert_allclose(rot(a), rot(b), atol=1e-7)
    r = rot(a)
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)


def test_smooth_poses_refuses_bad_input():
    from treemocap.tracker import LagSmoother, smooth_poses

    with pytest.raises(ValueError, match="weights"):
        smooth_poses(np.zeros((3, 78)), np.zeros(3))
    with pytest.raises(ValueError, match="lag"):
        LagSmoother(-1, lambda r, p: None)


def test_tracker_without_smoothing_reports_each_frame_as_estimated(small_tree, shared_mocap):
    cam, masks, _, _ = _sequence(shared_mocap, get_body("M04"))
    raw = Tracker(small_tree, cam, TrackerConfig(smooth_hz=0.0))
    smooth = Tracker(small_tree, cam, TrackerConfig())
    moved = []
    for i, m in enumerate(masks[:12]):
        a, b = raw.process_mask(m, i, i / 30), smooth.process_mask(m, i, i / 30)
        if i == 0:
            np.testing.assert_allclose(a.joints_3d, b.joints_3d, atol=1e-6)
        moved.append(np.abs(a.joints_3d - b.joints_3d).max())
        np.testing.assert_allclose(b.joints_2d, cam.project(b.joints_3d), atol=1e-6)
    assert max(moved) > 1e-3


def test_smoother_passes_a_fresh_track_then_smooths():
    from treemocap.body import neutral_pose
    from treemocap.skeleton import angle_slice

    a = neutral_pose(root_height_m=0.95)
    b = a.copy()
    b[angle_slice("RightArm")][0] += 0.5  # a 29-degree step of the right upper arm
    ch = angle_slice("RightArm").start
    def share(before: int) -> float:  # how far towards b, three frames after the step
        poses = np.array([a] * before + [b] * 3)
        return (_smoothed(poses)[-1, ch] - a[ch]) / 0.5
    assert share(2) == pytest.approx(1.0)  # within the first 0.3 s of the stream: as estimated
    assert share(60) < 0.6  # two seconds in: the rest cutoff


def _arm_points(body, poses, limb):
    from treemocap.skeleton import INDEX
    from treemocap.tracker import LIMBS

    j = LIMBS[limb]
    pos = forward_kinematics(body.skeleton, poses)[0]
    return np.concatenate([pos[:, INDEX[j[2]]] - pos[:, INDEX[j[0]]], pos[:, INDEX[j[3]]] - pos[:, INDEX[j[0]]]], 1)


def test_arm_library_keeps_one_posture_per_cell_in_groups(small_tree):
    from treemocap.body import neutral_pose
    from treemocap.tracker import ARM_LIBRARY_CELL_M, LIMB_CHANNELS, arm_library

    body = get_body("M04")
    angles, group, reps = arm_library(body, small_tree.poses, "right arm")
    ch = LIMB_CHANNELS[1]

    def cells(arm_angles):
        p = np.repeat(neutral_pose(root_height_m=body.root_height_m)[None], len(arm_angles), axis=0)
        p[:, ch] = arm_angles
        return {tuple(c) for c in np.floor(_arm_points(body, p, "right arm") / ARM_LIBRARY_CELL_M).astype(int)}

    lib = cells(angles)
    assert len(lib) == len(angles) < len(np.unique(small_tree.poses[:, ch], axis=0))
    assert lib == cells(small_tree.poses[:, ch].astype(np.float64))  # every posture's cell is kept
    assert np.array_equal(np.unique(group), np.arange(reps.size)) and np.array_equal(group[reps], np.arange(reps.size))


def _library_case(small_tree):
    """A tracker, pose 0 of the small tree and the same pose with the library's right arm
    furthest from its own that does not stand for its group."""
    from treemocap.tracker import LIMB_CHANNELS

    body = get_body("M04")
    tr = Tracker(small_tree, default_camera(), TrackerConfig())
    angles, _, reps = tr._arm_library[1]
    base = small_tree.poses[0].astype(np.float64)
    trial = np.repeat(base[None], len(angles), axis=0)
    trial[:, LIMB_CHANNELS[1]] = angles
    dist = np.linalg.norm(_arm_points(body, trial, "right arm") - _arm_points(body, base[None], "right arm"), axis=1)
    dist[reps] = -1.0
    return tr, body, base, trial[int(np.argmax(dist))]


def _observed(tr, body, pose):
    from treemocap.silhouette import frame_weights

    mask = render_silhouettes(body, pose[None], tr.tree.camera)[0]
    return frame_weights(mask, config=tr.dist_config, max_offset=tr.max_offset)


def test_library_arm_rescues_an_arm_the_chosen_pose_lacks(small_tree):
    tr, body, base, seen = _library_case(small_tree)
    fw = _observed(tr, body, seen)

    def sil(pose):
        return render_silhouettes(body, pose[None], tr._limb_cam)[0]

    assert tr._unexplained(fw, sil(seen), (0, 0)) is None
    where = tr._unexplained(fw, sil(base), (0, 0))
    shoulders = tr._limb_cam.project(contract_joints(forward_kinematics(body.skeleton, base[None])[0])[0][[3, 6]])
    assert np.linalg.norm(where - shoulders[1]) < np.linalg.norm(where - shoulders[0])  # by the right arm
    pose, joints = tr._refine_limbs(fw, 0, np.zeros(2), np.zeros(0, np.int64))  # no donor from the tree
    got, want = _arm_points(body, pose[None], "right arm")[0], _arm_points(body, seen[None], "right arm")[0]
    assert np.linalg.norm(got - want) < 0.5 * np.linalg.norm(_arm_points(body, base[None], "right arm")[0] - want)
    assert np.allclose(joints, contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0])


def test_library_arm_stays_when_it_gains_a_tenth(small_tree, monkeypatch):
    """A library arm that lowers the distance by 12% is taken (a raised forearm beside the
    head, validation wave, gained that much and was left out at a 20% gain); by 8%, not."""
    from treemocap.render import render_coverage
    from treemocap.silhouette import mask_distances
    from treemocap.tracker import LIMB_CHANNELS, LIMB_LEVEL

    tr, body, base, seen = _library_case(small_tree)
    fw = _observed(tr, body, seen)
    cover = render_coverage(body, base[None], tr._limb_cam, tr._rest_bits) != 0
    d_base = float(mask_distances(fw, LIMB_LEVEL, cover, (0, 0))[0])
    for gain, taken in ((0.12, True), (0.08, False)):
        monkeypatch.setattr(tr, "_library_arm", lambda *a, g=gain: (
            (1.0 - g) * d_base, seen[LIMB_CHANNELS[1]]) if a[3] == 1 else None)
        pose, _ = tr._refine_limbs(fw, 0, np.zeros(2), np.zeros(0, np.int64))
        assert np.allclose(pose[LIMB_CHANNELS[1]], seen[LIMB_CHANNELS[1]]) == taken, gain


def test_a_pose_the_tree_holds_at_another_heading_is_turned_to_the_silhouette(small_tree):
    """The tree holds a pose at one heading; seen turned 30 degrees it fits poorly, and the
    refinement tried on it turned reports it turned as seen."""
    from treemocap.mocap import heading, rotate_heading
    from treemocap.render import render_coverage
    from treemocap.silhouette import mask_distances
    from treemocap.tracker import HEADING_RETRY_DISTANCE, LIMB_LEVEL

    body = get_body("M04")
    tr = Tracker(small_tree, default_camera(), TrackerConfig())
    picks = np.arange(0, small_tree.n_poses, max(1, small_tree.n_poses // 12))
    poses = small_tree.poses[picks].astype(np.float64)
    seen = rotate_heading(poses, np.radians(30.0), move_position=False)
    own = render_coverage(body, poses, tr._limb_cam, tr._rest_bits) != 0
    fws = [_observed(tr, body, p) for p in seen]
    d = np.array([mask_distances(fw, LIMB_LEVEL, own[k:k + 1], (0, 0))[0] for k, fw in enumerate(fws)])
    k = int(np.argmax(d))
    assert d[k] > HEADING_RETRY_DISTANCE  # the case the retry is for
    pose, joints = tr._refine_limbs(fws[k], int(picks[k]), np.zeros(2), np.zeros(0, np.int64))
    turn = np.degrees(heading(pose[None])[0] - heading(poses[k:k + 1])[0])
    assert abs((turn + 180.0) % 360.0 - 180.0 - 30.0) < 1e-6, turn
    assert np.allclose(joints, contract_joints(forward_kinematics(body.skeleton, pose[None])[0])[0])


def test_library_arm_is_scored_with_the_parts_a_donor_mended(small_tree):
    """Legs a donor mends miss more of the silhouette than the arm: scored on the chosen pose
    as it came, the library's arm would gain too small a share of the distance to be taken."""
    from treemocap.tracker import LIMB_CHANNELS

    tr, body, base, seen = _library_case(small_tree)
    legs = np.concatenate(LIMB_CHANNELS[2:4])
    reach = [_arm_points(body, small_tree.poses.astype(np.float64), f"{side} leg") for side in ("left", "right")]
    spread = sum(np.linalg.norm(r - r[0], axis=1) for r in reach)
    donor = int(np.argmax(spread))  # the tree pose whose legs are furthest from pose 0's
    seen = seen.copy()
    seen[legs] = small_tree.poses[donor, legs]
    fw = _observed(tr, body, seen)
    pose, _ = tr._refine_limbs(fw, 0, np.zeros(2), np.array([donor]))
    got, want = _arm_points(body, pose[None], "right arm")[0], _arm_points(body, seen[None], "right arm")[0]
    assert np.linalg.norm(got - want) < 0.5 * np.linalg.norm(_arm_points(body, base[None], "right arm")[0] - want)
    assert np.allclose(pose[legs], seen[legs])


def test_unsure_trousers_are_not_taken_for_background(small_tree, shared_mocap):
    """Thighs the background model read as shadow: marked unsure, they cost the right pose less."""
    body = get_body("M04")
    cam, masks, truth, _ = _sequence(shared_mocap, body, frames=slice(3, 3 + 6 * 20, 6))
    cut = masks.copy()
    unsure = np.zeros_like(masks)
    for i, m in enumerate(masks):
        rows = np.flatnonzero(m.any(axis=1))
        band = slice(rows[0] + int(0.5 * rows.size), rows[0] + int(0.7 * rows.size))
        unsure[i, band] = m[band]
        cut[i, band] = False

    def error(with_unsure: bool) -> float:
        tr = Tracker(small_tree, cam, IN_TREE)
        out = []
        for i, m in enumerate(cut):
            r = tr.process_mask(m, i, i / 30, unsure[i] if with_unsure else None)
            out.append(np.linalg.norm(r.joints_3d - truth[i], axis=1).mean())
        return float(np.mean(out))

    with_unsure, without = error(True), error(False)
    assert with_unsure < 0.9 * without, (with_unsure, without)  # 89 vs 110 mm when written


def test_unsure_pixels_over_the_floor_near_the_feet_are_dropped(small_tree):
    cam = default_camera()
    tr = Tracker(small_tree, cam)
    G = np.zeros(3)
    kept = tr._above_shadows(np.ones((240, 320), bool), G)
    far = tr.cam.project(G + np.array([0.0, 0.0, -SHADOW_REACH_M]))[1]  # floor behind the subject
    feet = tr.cam.project(G)[1]
    assert kept[: int(far) - 1].all()
    assert not kept[int(far) + 1:].any()
    assert far < feet


@pytest.fixture(scope="module")
def wide_tree(small_database):
    """The small tree seen by a 16:9 webcam, which cuts off the feet of a person 3 m away."""
    from treemocap.tree import TreeConfig, build_tree

    return build_tree(get_body("M04"), default_camera(1280, 720), database=small_database,
                      config=TreeConfig(thresholds=(0.02, 0.012, 0.005)))


@pytest.mark.parametrize("roll", [0.0, 6.0])
def test_tracks_a_person_whose_feet_are_out_of_the_picture(wide_tree, shared_mocap, roll):
    """Standing 2.7 m from a 16:9 webcam, the person is seen down to the shins only; rolled,
    the camera cuts them along a slanted edge, and the rows beyond it are free all the same."""
    body = get_body("M04")
    _, _, truth, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 6 * 20, 6), shift=(0.2, 0.3),
                                   clip="02_04")
    cam = rolled_camera(default_camera(1280, 720), roll)
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    assert masks[:, -1].any(axis=1).all()  # the legs run off the bottom edge
    tr = Tracker(wide_tree, cam)
    errs, depth = [], []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        assert r.joints_3d is not None, i  # found from the first frame, with no feet to stand on
        errs.append(np.linalg.norm(r.joints_3d - truth[i], axis=1).mean())
        depth.append(cam.world_to_camera(r.root)[2] - cam.world_to_camera(poses[i, :3])[2])
    assert np.mean(errs) < 0.15, np.mean(errs)
    assert np.abs(np.median(depth)) < 0.15, np.median(depth)


def test_girth_is_read_above_the_picture_bottom_where_the_feet_are_cut_off(wide_tree, shared_mocap):
    """A 16:9 webcam shows a person 2.7 m away down to the shins: the girth is read on what it shows."""
    import cv2

    body = get_body("M04")
    _, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 3 * 40, 3), shift=(0.2, 0.3), clip="02_04")
    cam = default_camera(1280, 720)
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    assert masks[:, -1].any(axis=1).mean() > 0.9  # the legs run off the bottom edge
    # 4 px in the image are 3.3 at the canonical 3.3 m from 2.7 m, the reading's scale
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    wide = np.stack([cv2.dilate(m.astype(np.uint8), disc) > 0 for m in masks])
    for seq, expected in ((masks, {0}), (wide, {2, 3})):
        tr = Tracker(wide_tree, cam)
        for i, m in enumerate(seq):
            tr.process_mask(m, i, i / 30)
        assert tr.girth_px in expected


@pytest.fixture(scope="module")
def close_camera():
    """A webcam 1.45 m high, 1.6 m from the origin: a person there is seen from the thighs up."""
    return default_camera(height_m=1.45, distance_m=1.6)


@pytest.fixture(scope="module")
def close_tree(small_database, close_camera):
    from treemocap.tree import TreeConfig, build_tree

    return build_tree(get_body("M04"), close_camera, database=small_database,
                      config=TreeConfig(thresholds=(0.02, 0.012, 0.005)))


def test_depth_of_a_person_close_to_a_webcam_at_head_height(close_tree, close_camera, shared_mocap):
    """A 1.58 m subject tracked with the 1.70 m model, top of the head 0.13 m above the camera:
    ranged on the head, the model's 0.12 m of extra height would double the distance (3.1
    instead of 1.6 m). The silhouette's size is off by the sizes' ratio only."""
    body = get_body("W06")
    _, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 6 * 15, 6), shift=(0.0, 0.0), clip="02_04")
    masks = render_silhouettes(body, poses, close_camera.scaled(320, 240))
    assert masks[:, -1].any(axis=1).all()  # no feet in the picture
    tr = Tracker(close_tree, close_camera)
    depth = []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        assert r.joints_3d is not None, i
        depth.append(close_camera.world_to_camera(r.root)[2] - close_camera.world_to_camera(poses[i, :3])[2])
    assert abs(depth[0]) < 0.25, depth
    assert np.abs(depth).max() < 0.35, depth  # it drifts nearer over the last frames: -0.31 m (-0.29 with frontal_bias 3)


def test_a_person_entering_at_the_side_is_ranged_once_inside(small_tree, shared_mocap):
    """A walk (07_01) entering from the picture's left edge: the first silhouettes show an arm
    and a shoulder, whose lowest pixel reads as metres away; once the person is inside, the
    depth follows the feet at once instead of at walking speed."""
    body = get_body("M04")
    cam = default_camera()
    _, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 4 * 40, 4), shift=(0.0, 0.0), clip="07_01")
    poses[:, 0] = np.linspace(-2.2, -0.6, len(poses))  # sideways across the view, 3 m away
    poses[:, 2] = 0.0
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    seen = masks.any(axis=(1, 2))
    inside = seen & ~(masks[:, :, 0].any(axis=1) | masks[:, :, -1].any(axis=1))
    enters, first = int(np.argmax(seen)), int(np.argmax(inside))
    assert enters < first - 3 and first < 30  # seen at the edge first
    tr = Tracker(small_tree, cam)
    depth = []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        depth.append(np.nan if r.root is None else
                     cam.world_to_camera(r.root)[2] - cam.world_to_camera(poses[i, :3])[2])
    assert np.nanmax(np.abs(depth[first + 8:])) < 0.35, np.round(depth, 2)


def test_a_lowest_pixel_nobody_standing_there_could_reach_from_is_no_foot(small_tree, monkeypatch):
    """A slice of a person beyond the picture's left edge (an arm at hip height): its lowest
    pixel's ground point lies 9 m away, where nobody reaches up to the slice's top row."""
    import treemocap.tracker as tracker

    cam = default_camera()
    mask = np.zeros((240, 320), bool)
    mask[60:150, :20] = True
    low = cam.scaled(320, 240).ground_point(np.array([10.0, 150.0]))
    feet = cam.world_to_camera(low)[2]
    assert 8.0 < feet < 10.0

    def depth() -> float:
        G, _ = Tracker(small_tree, cam).ground_position(mask)
        return float(cam.world_to_camera(G)[2])

    assert depth() < 7.0
    monkeypatch.setattr(tracker, "TALLEST_REACH", 100.0)  # anyone could stand there
    assert depth() > 8.0


def test_depth_keeps_up_with_a_subject_walking_away(small_tree, shared_mocap):
    """1.2 m/s away from the camera: readings further away are trusted less (a lost foot reads
    far), which alone left the depth 0.3 m behind; the speed seen carries it along."""
    body = get_body("M04")
    cam = default_camera()
    _, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 2 * 60, 2), shift=(0.0, 0.0), clip="07_01")
    poses[:, 0] = 0.0
    poses[:, 2] = 1.0 - 1.2 * np.arange(len(poses)) / 30
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    tr = Tracker(small_tree, cam)
    depth = []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        depth.append(cam.world_to_camera(r.root)[2] - cam.world_to_camera(poses[i, :3])[2])
    assert abs(np.median(depth[30:])) < 0.15, np.round(depth, 2)


def test_a_subject_standing_still_does_not_drift_in_depth(small_tree, shared_mocap):
    body = get_body("M04")
    cam, masks, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 3 * 60, 3), shift=(0.0, 0.0), clip="05_04")
    masks = np.repeat(masks[:1], 60, axis=0)  # the first pose held
    tr = Tracker(small_tree, cam)
    z = [cam.world_to_camera(tr.process_mask(m, i, i / 30).root)[2] for i, m in enumerate(masks)]
    assert np.ptp(z[5:]) < 0.03, np.round(z, 3)


def test_frame_times_that_do_not_advance_keep_the_depth_memory_bounded(small_tree, shared_mocap):
    """A caller whose clock stands still (one time for every frame): the readings kept for
    the held depth's line still age out, and the tracker keeps tracking."""
    from treemocap.tracker import DEPTH_WINDOW_S

    cam, masks, _, _ = _sequence(shared_mocap, get_body("M04"))
    tr = Tracker(small_tree, cam)
    for i in range(90):
        assert tr.process_mask(masks[i % len(masks)], i, 0.0).joints_3d is not None
    assert len(tr._readings) <= RELOCK_FRAMES + DEPTH_WINDOW_S * 120 + 1


def test_relock_takes_readings_that_agree_far_from_the_held_depth(small_tree):
    tr = Tracker(small_tree, default_camera())
    tr._depth = 3.0
    n = RELOCK_FRAMES

    def feed(readings, start):
        out = []
        for k, z in enumerate(readings):
            tr._frame = start + k
            tr._clock = tr._frame / 30
            out.append(tr._relock(z))
        return out

    far = 4.5 + 0.05 * np.sin(np.arange(n))
    assert feed(far, 0) == [False] * (n - 1) + [True]
    assert not any(feed(np.r_[far[:n // 2], 3.1, far[n // 2 + 1:]], 100))  # one near the held depth: motion
    assert not any(feed(np.where(np.arange(n) % 2, 6.0, 4.5), 200))  # far, but they disagree: glitches
    assert not any(feed(np.where(np.arange(n) % 2, 2.0, 4.5), 300))  # far on both sides
    assert feed(2.0 + 0.02 * np.cos(np.arange(n)), 400)[-1]  # nearer works alike
    tr._frame = 400 + n - 1
    tr._clock = tr._frame / 30
    assert not tr._relock(3.0)  # the frame read again: its last reading counts


def test_depth_holds_with_neither_end_to_range_on(wide_tree, shared_mocap):
    """Feet out of the picture and a raised hand on top that no pose explains: the depth
    comes from the silhouette's size and does not run towards the camera."""
    body = get_body("M04")
    _, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 3 * 30, 3), shift=(0.2, 0.3), clip="02_04")
    cam = default_camera(1280, 720)
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    for m in masks[5:]:  # a flag held up beside the head from frame 5
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        m[max(rows[0] - 25, 0):rows[0] + 15, cols[-1] - 12:cols[-1] - 6] = True
    tr = Tracker(wide_tree, cam)
    depth = []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        depth.append(cam.world_to_camera(r.root)[2] - cam.world_to_camera(poses[i, :3])[2])
    assert np.abs(depth[-10:]).max() < 0.2, depth


def test_only_rows_below_the_picture_are_free(small_tree):
    """A subject nearer than the canonical place shrinks into it: the rows below the picture's
    bottom edge are free where the silhouette runs off it; the other edges never are."""
    tr = Tracker(small_tree, default_camera())
    G = np.array([0.0, 0.0, 1.0])  # 2 m from the camera: k = 2/3
    k = float(tr.cam.world_to_camera(G)[2]) / tr._z0
    seen = tr.canonical_mask(np.ones((240, 320), bool), G, k)
    mask = np.zeros((240, 320), bool)
    mask[100:, 150:170] = True  # runs off the bottom
    below = tr._below_picture(mask, G, k)
    unseen = np.flatnonzero(~seen.any(axis=1))
    first = np.flatnonzero(below.any(axis=1))[0]
    assert abs(first - unseen[unseen > 120][0]) <= 1  # where the picture's bottom edge lands
    assert below[first:].all() and not below[:first].any()
    assert not seen[:first, 0].any()  # the side beyond the picture: unseen, yet not free
    mask[-1] = False
    assert tr._below_picture(mask, G, k) is None


def _on_the_spot(shared_mocap, body):
    """A walk on the spot (clip 07_01) 3 m before the default camera: camera, masks, poses, contract joints."""
    cam, _, _, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 2 * 40, 2), shift=(0.0, 0.0), clip="07_01")
    poses[:, [0, 2]] = 0.0
    poses = put_on_floor(body, poses, per_frame=False)  # the soles on the floor, not the joints
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    return cam, masks, poses, contract_joints(forward_kinematics(body.skeleton, poses)[0])


def _depth_errors(tree, cam, masks, poses) -> tuple[np.ndarray, Tracker]:
    """Each frame's tracked root camera depth minus the true one, metres, and the tracker."""
    tr = Tracker(tree, cam)
    err = [cam.world_to_camera(tr.process_mask(m, i, i / 30).root)[2] - cam.world_to_camera(poses[i, :3])[2]
           for i, m in enumerate(masks)]
    return np.array(err), tr


def test_legs_the_background_model_lost_do_not_run_the_depth_away(small_tree, shared_mocap):
    """Dark trousers before a dark background: from frame 10 the silhouette of a subject
    walking on the spot ends at the hips. Its lowest pixel reads metres further than the
    body; taken for no foot, the legs below it are not scored, the depth holds and the size
    factor stays as the whole body read it (before, the depth ran off by 1.5 m in 20 frames)."""
    cam, masks, poses, joints = _on_the_spot(shared_mocap, get_body("M04"))
    hips = cam.scaled(320, 240).project(joints[:, [9, 12]].mean(axis=1))[:, 1]
    for i in range(10, len(masks)):
        masks[i, int(hips[i]) + 3:] = False
    err, tr = _depth_errors(small_tree, cam, masks, poses)
    assert np.abs(err[10:]).max() < 0.25, np.round(err, 2)
    assert abs(tr.size_factor - 1.0) < 0.08, tr.size_factor


def test_a_subject_rising_from_a_crouch_on_a_fresh_track_gets_its_standing_size(small_tree):
    """The first frames show a subject deep in a crouch, which the size is measured on
    (0.61); standing up, the head reads far nearer than the planted feet with that size and
    the feet are dropped. Those feet have not moved: frames with the head on top still
    measure the height, and SIZE_RISE_FRAMES of them standing taller than the frozen size
    become the size (before, it stayed 0.61 and the depth 0.2-0.8 m near)."""
    from treemocap.motions import scripted_with_events

    body = get_body("M05")
    poses, _ = scripted_with_events("crouch", body.skeleton, fps=30.0)
    low = int(np.argmin(poses[:, 1]))
    poses = np.concatenate([poses[low:], np.repeat(poses[-1:], SCALE_FRAMES + SIZE_RISE_FRAMES, axis=0)])
    poses = put_on_floor(body, poses, per_frame=False)  # the soles on the floor, not the joints
    cam = default_camera()
    err, tr = _depth_errors(small_tree, cam, render_silhouettes(body, poses, cam.scaled(320, 240)), poses)
    assert np.abs(err[-10:]).max() < 0.15, np.round(err, 2)
    assert tr.size_factor == pytest.approx(body.height_m / get_body("M04").height_m, rel=0.04)


def test_an_arm_swung_overhead_after_the_size_froze_does_not_grow_it(small_tree):
    """The right arm swings over the head for a second and more: the silhouette stands
    taller, but the feet are read where the size puts them, so the size stays."""
    from treemocap.motions import scripted_with_events

    body = get_body("M04")
    poses, _ = scripted_with_events("swing_right_arm", body.skeleton, fps=30.0)
    poses = np.concatenate([np.repeat(poses[:1], SCALE_FRAMES + 5, axis=0), poses])
    cam = default_camera()
    tr = Tracker(small_tree, cam)
    sizes = [(tr.process_mask(m, i, i / 30), tr.size_factor)[1]
             for i, m in enumerate(render_silhouettes(body, poses, cam.scaled(320, 240)))]
    assert len(set(sizes[SCALE_FRAMES + 5:])) == 1 and sizes[-1] == pytest.approx(1.0, abs=0.05)


def test_feet_further_than_a_head_on_top_are_dropped_where_the_size_agrees_with_the_top(small_tree):
    """Feet 2 m further than the top: the size, scored on the rows above the lowest pixel,
    sides with the top, and the silhouette is taken as cut off there."""
    tr = Tracker(small_tree, default_camera())
    mask = np.zeros((240, 320), bool)
    mask[60:175, 150:170] = True
    tr._top_height = 1.7
    tr._size_depth = lambda *a, **k: 3.0
    tr.ground_position(mask)
    assert tr._cut_row == 174.5
    from_top = tr._reading
    tr._size_depth = lambda *a, **k: 6.0  # the size sides with the feet: a hand raised over the head
    tr.ground_position(mask)
    assert tr._cut_row is None
    assert tr._reading > from_top + 1.5


def test_a_desk_hiding_the_legs_from_the_first_frame_is_no_floor(small_tree, shared_mocap, monkeypatch):
    """The silhouette ends at knee height in every frame: on a fresh track its lowest pixel
    reads further than even the tallest subject's head does, so it is no foot; the depth
    comes from the head (the 1.70 m model's), and the size is left unmeasured."""
    import treemocap.tracker as tracker

    body = get_body("M04")
    cam, masks, poses, joints = _on_the_spot(shared_mocap, body)
    desk = int(cam.scaled(320, 240).project(joints[0, 10])[1])  # the left knee's row
    masks[:, desk:] = False

    err, tr = _depth_errors(small_tree, cam, masks, poses)
    assert np.abs(err).max() < 0.4 and np.median(np.abs(err)) < 0.15, np.round(err, 2)
    assert tr.size_factor == 1.0
    monkeypatch.setattr(tracker, "TALLEST_SUBJECT_M", 50.0)  # anyone could be that tall: the desk is the floor
    err, tr = _depth_errors(small_tree, cam, masks, poses)
    assert np.median(err) > 1.0 and tr.size_factor > 1.2, (np.round(err, 2), tr.size_factor)


def test_a_tall_subject_on_a_fresh_track_stands_on_the_feet(small_tree, shared_mocap):
    """A 1.85 m subject tracked with the 1.70 m model: the head reads nearer than the feet
    at first, as legs lost would, but not nearer than a 2 m subject's would."""
    cam, masks, poses, _ = _on_the_spot(shared_mocap, get_body("M10"))
    err, tr = _depth_errors(small_tree, cam, masks, poses)
    assert np.abs(err).max() < 0.2, np.round(err, 2)
    assert tr.size_factor > 1.04


def test_a_lowest_pixel_where_legs_were_lost_frame_after_frame_stays_no_foot(small_tree):
    """With no top to check them against (a hand over the head), feet at the row where legs
    were lost LOST_ROW_FRAMES frames in a row are no foot; one frame fewer, they are read."""
    from treemocap.tracker import LOST_ROW_FRAMES

    tr = _sized(Tracker(small_tree, default_camera()))
    mask = np.zeros((240, 320), bool)
    mask[60:175, 150:170] = True
    tr._depth, tr._top_height = 3.0, None
    tr._lost_row, tr._lost_frames = 175.0, LOST_ROW_FRAMES - 1
    tr.ground_position(mask)
    assert tr._cut_row is None and tr._lost_frames == 0
    tr._lost_row, tr._lost_frames = 175.0, LOST_ROW_FRAMES
    tr.ground_position(mask)
    assert tr._cut_row == 174.5 and tr._lost_frames == LOST_ROW_FRAMES + 1


def _sized(tr: Tracker) -> Tracker:
    """``tr`` with its size factor measured (frozen at 1): a held track's top checks the feet."""
    tr._seen_heights = [tr._model_height] * SCALE_FRAMES
    return tr


def _agreeing_top(tr: Tracker, mask: np.ndarray, top_row: int, depth: float) -> float:
    """The top height (m) whose reading from ``mask``'s top row is nearest ``depth``."""
    heights = np.linspace(1.0, 2.5, 301)
    readings = np.array([tr._top_depth(mask, top_row, h) or np.inf for h in heights])
    return float(heights[np.argmin(np.abs(readings - depth))])


def _bar_on_its_feet(tree) -> tuple[Tracker, np.ndarray, float]:
    """A held, sized track of a bar standing from row 60 to 174, its feet read with no top to
    check them: the tracker, the (240, 320) mask and the feet's depth reading (m)."""
    tr = _sized(Tracker(tree, default_camera()))
    mask = np.zeros((240, 320), bool)
    mask[60:175, 150:170] = True
    tr._depth, tr._top_height = 3.0, None
    tr.ground_position(mask)
    return tr, mask, tr._reading


def test_feet_a_top_agrees_with_are_read_alone(small_tree):
    """A top that reads 15 cm nearer than the feet (within DEPTH_AGREEMENT_M: a pose's top
    lower than the subject's) checks the feet but does not move their reading."""
    tr, mask, from_feet = _bar_on_its_feet(small_tree)
    tr._top_height = _agreeing_top(tr, mask, 60, from_feet - 0.15)
    assert tr._top_depth(mask, 60, tr._top_height) == pytest.approx(from_feet - 0.15, abs=0.01)
    tr.ground_position(mask)
    assert tr._cut_row is None
    assert tr._reading == pytest.approx(from_feet, abs=1e-9)


def test_feet_a_top_agreed_with_stay_the_feet_while_they_stay_put(small_tree):
    """Feet a head on top agreed with are remembered; then a hand raised over the head
    faster than the pose follows: the top reads 2 m nearer than the feet and the size sides
    with it, but the lowest pixel has not moved, so the feet are read; nor has its row after a
    side step of 6 px. Moved up 5 px (legs the background model lost), they are dropped as
    before; feet never confirmed by a top are not remembered."""
    from treemocap.tree import foot_pixels

    tr, mask, from_feet = _bar_on_its_feet(small_tree)
    assert tr._feet_at is None  # no top to agree with
    tr._top_height = _agreeing_top(tr, mask, 60, from_feet)
    tr.ground_position(mask)
    foot = foot_pixels(mask[None])[0]
    assert np.array_equal(tr._feet_at, foot)
    tr._top_height = 1.7
    tr._size_depth = lambda *a, **k: 3.0
    tr.ground_position(mask)
    assert tr._cut_row is None
    assert abs(tr._reading - from_feet) < 0.05
    tr._feet_at = foot + np.array([6.0, 0.0])
    tr.ground_position(mask)
    assert tr._cut_row is None
    assert abs(tr._reading - from_feet) < 0.05
    tr._feet_at = foot + np.array([0.0, 5.0])
    tr.ground_position(mask)
    assert tr._cut_row == 174.5
    assert tr._reading < from_feet - 1.5
    assert tr._feet_at is None  # nothing read as feet: nothing to stay at


def test_feet_that_agree_with_the_top_are_read_where_legs_were_lost_frame_after_frame(small_tree):
    """The row where legs were lost LOST_ROW_FRAMES frames in a row (a hand over the head
    took the top for the depth) is no foot only while no top reads otherwise: a head on top
    that agrees with the feet there reads them (they stand where they were)."""
    from treemocap.tracker import LOST_ROW_FRAMES

    tr, mask, from_feet = _bar_on_its_feet(small_tree)
    tr._top_height = _agreeing_top(tr, mask, 60, from_feet)
    tr._lost_row, tr._lost_frames, tr._feet_at = 175.0, LOST_ROW_FRAMES + 5, None
    tr.ground_position(mask)
    assert tr._cut_row is None and tr._lost_frames == 0
    assert abs(tr._reading - from_feet) < 0.05


def _standing_at(body, cam, places):
    from treemocap.body import neutral_pose
    from treemocap.mocap import heading, set_heading

    poses = np.repeat(neutral_pose(arm_down_deg=70.0)[None], len(places), axis=0)
    poses[:, 0], poses[:, 2] = np.asarray(places)[:, 0], np.asarray(places)[:, 1]
    poses = put_on_floor(body, set_heading(poses, heading(poses)), per_frame=True)
    return list(render_silhouettes(body, poses, cam.scaled(320, 240)))


def test_calibrate_camera_from_rendered_silhouettes():
    from treemocap.camera import pitched_camera
    from treemocap.tracker import calibrate_camera

    body = get_body("W06")
    truth = pitched_camera(640, 480, height_m=1.6, pitch_deg=12.0, distance_m=3.2)
    lens = default_camera(640, 480)
    still = _standing_at(body, truth, [(0.0, 0.0)] * 4 + [(0.3, 0.2)] * 4)
    known = calibrate_camera(still, lens, body, camera_height_m=1.6)
    assert known.pitch_deg == pytest.approx(12.0, abs=0.7)
    assert known.distance_m == pytest.approx(3.2, abs=0.15)
    assert (known.camera.width, known.camera.height, known.camera.fx) == (640, 480, lens.fx)
    walk = _standing_at(body, truth, [(x, z) for x, z in zip(np.linspace(-0.5, 0.5, 10), np.linspace(-1.0, 1.0, 10))])
    fit = calibrate_camera(walk, lens, body)
    assert fit.height_measured
    assert fit.height_m == pytest.approx(1.6, abs=0.15) and fit.pitch_deg == pytest.approx(12.0, abs=2.0)
    # the subject's height sets the scale: taken 10% taller, the same silhouettes stand further
    tall = calibrate_camera(still, lens, body, subject_height_m=body.height_m * 1.1, camera_height_m=1.6)
    assert tall.distance_m > known.distance_m * 1.05


def test_calibrate_camera_needs_the_subject_whole():
    from treemocap.tracker import calibrate_camera

    cut = [np.zeros((240, 320), bool) for _ in range(8)]
    for m in cut:
        m[100:, 150:170] = True  # runs off the bottom edge
    with pytest.raises(ValueError, match="whole and upright"):
        calibrate_camera(cut, default_camera(), get_body("M04"))


def test_legs_below_the_picture_stand_straight_when_the_subject_stands(small_tree):
    """A leg whose knee is below the picture was the tree pose's guess: reported straight,
    vertical at the body's heading, the rest of the pose kept; a low root keeps the guess."""
    from treemocap.body import neutral_pose
    from treemocap.mocap import set_heading
    from treemocap.skeleton import POSE_DIM, angle_slice
    from treemocap.tracker import LIMB_CHANNELS, LIMBS

    body = get_body("M04")
    tr = Tracker(small_tree, default_camera())
    pose = neutral_pose(root_height_m=body.root_height_m, arm_down_deg=70.0)
    pose[angle_slice("LeftUpLeg")] += (0.1, 0.0, -0.7)  # a stride, knee bent
    pose[angle_slice("LeftLeg")] += (0.0, 0.0, 0.9)
    pose[angle_slice("RightUpLeg")] += (0.0, 0.0, 0.4)
    pose[3:6] = (0.0, 0.0, 0.15)  # leaning
    pose = set_heading(pose[None], 0.5)[0]
    pose[[0, 2]] = small_tree.anchor[[0, 2]]
    joints = contract_joints(forward_kinematics(body.skeleton, pose)[0])
    i = {n: k for k, n in enumerate(CONTRACT_NAMES)}
    cam = default_camera().scaled(320, 240)
    cut = int(cam.project(joints[i["pelvis"]][None])[0, 1]) + 5  # the picture ends below the hips

    out, oj = tr._unseen_legs(pose, joints, np.zeros(2), cut, 1.0)
    for side in ("left", "right"):
        hip, ankle = oj[i[f"{side}_hip"]], oj[i[f"{side}_ankle"]]
        assert np.linalg.norm((ankle - hip)[[0, 2]]) < 0.06
        assert hip[1] - ankle[1] > 0.7
    before = joints[i["left_ankle"]] - joints[i["left_hip"]]
    assert np.linalg.norm(before[[0, 2]]) > 0.1
    legs = np.concatenate([LIMB_CHANNELS[list(LIMBS).index(f"{s} leg")] for s in ("left", "right")])
    rest = np.setdiff1d(np.arange(POSE_DIM), legs)
    np.testing.assert_array_equal(out[rest], pose[rest])
    np.testing.assert_allclose(oj[:i["left_hip"]], joints[:i["left_hip"]])  # pelvis, spine, arms

    # the picture shows the knees, or the root is low (sitting, crouching): the legs stay
    for p, c in ((pose, 10_000), (np.concatenate([pose[:1], [0.6 * pose[1]], pose[2:]]), cut)):
        j = contract_joints(forward_kinematics(body.skeleton, p)[0])
        same, _ = tr._unseen_legs(p, j, np.zeros(2), c, 1.0)
        np.testing.assert_array_equal(same, p)
    # so do a walker's (0.4 m in the last 0.5 s)
    tr._walk = [(0.0, 0.0, 0.0), (0.5, 0.4, 0.0)]
    np.testing.assert_array_equal(tr._unseen_legs(pose, joints, np.zeros(2), cut, 1.0)[0], pose)
    tr._walk = [(0.0, 0.0, 0.0), (0.5, 0.05, 0.0)]
    assert not np.array_equal(tr._unseen_legs(pose, joints, np.zeros(2), cut, 1.0)[0], pose)


def test_a_fresh_tracks_top_reading_must_agree_with_the_size(small_tree, monkeypatch):
    """With the feet below the picture, a fresh track whose silhouette's top is no head ranges
    on it as on a hand raised at an assumed height; where the size, searched over every
    depth, says otherwise by more than TOP_SIZE_AGREEMENT, the size's depth is taken (a
    subject bent over a ball 1.3 m before a webcam read 6.8 m away). A head's reading stands."""
    from treemocap.tracker import TOP_SIZE_AGREEMENT

    tr = Tracker(small_tree, default_camera())
    # the readings are given: the bound of the floor seen at the bottom has its own test
    monkeypatch.setattr(tr, "_below_bottom", lambda foot: float("inf"))
    mask = np.zeros((240, 320), bool)
    mask[60:, 140:180] = True  # runs off the bottom edge: no feet
    size = 1.4
    near = size * TOP_SIZE_AGREEMENT * 0.95
    monkeypatch.setattr(tr, "_size_depth", lambda m, u, depth=None: size)

    def readings(top, hand):
        def feet_and_top(m, row, foot, u):
            tr._hand_top = hand
            return None, top
        return feet_and_top

    for top, hand, want in ((6.8, True, size), (near, True, near), (6.8, False, 6.8)):
        monkeypatch.setattr(tr, "_feet_and_top", readings(top, hand))
        tr._depth = None
        tr.ground_position(mask)
        assert tr._reading == pytest.approx(want)


def test_a_top_that_runs_into_the_pictures_side_must_agree_with_the_size(small_tree, monkeypatch):
    """A subject entering close at the picture's side, the feet below it: the silhouette's top
    running into the side may be a shoulder, the head beyond it, and its reading stands only
    within TOP_SIZE_AGREEMENT of the size's (taken around the held depth; 2 m away, a
    shoulder read 3.6 m). A top clear of the side stands, and so does a near one."""
    from treemocap.tracker import TOP_SIZE_AGREEMENT

    tr = Tracker(small_tree, default_camera())
    # the readings are given: the bound of the floor seen at the bottom has its own test
    monkeypatch.setattr(tr, "_below_bottom", lambda foot: float("inf"))
    size = 2.0
    monkeypatch.setattr(tr, "_size_depth", lambda m, u, depth=None: size)
    monkeypatch.setattr(tr, "_feet_and_top", lambda m, row, foot, u: (None, 3.6))
    sliver = np.zeros((240, 320), bool)
    sliver[80:, 290:] = True  # a shoulder and an arm at the right edge, running off the bottom
    head = sliver.copy()
    head[45:80, 296:312] = True  # the head in the picture, clear of its side
    for mask, want in ((sliver, size), (head, 3.6)):
        tr._depth = 2.0
        tr.ground_position(mask)
        assert tr._reading == pytest.approx(want)
    monkeypatch.setattr(tr, "_feet_and_top", lambda m, row, foot, u: (None, size * TOP_SIZE_AGREEMENT * 0.95))
    tr._depth = 2.0
    tr.ground_position(sliver)
    assert tr._reading == pytest.approx(size * TOP_SIZE_AGREEMENT * 0.95)


def test_legs_that_run_out_of_the_bottom_stand_nearer_than_the_floor_seen_there(small_tree, monkeypatch):
    """A child 2.5 m away with the feet just out of the picture: the top, ranged with an
    adult's height on a fresh track, read 18 m. What runs out of the bottom stands above the
    floor, so nearer than the floor seen at the lowest pixel (plus BOTTOM_REACH_M): a fresh
    track starts there, a held one takes no reading; a silhouette clear of the bottom does
    not bound its reading."""
    from treemocap.tracker import BOTTOM_REACH_M

    cam = default_camera()
    tr = Tracker(small_tree, cam)
    monkeypatch.setattr(tr, "_feet_and_top", lambda m, row, foot, u: (None, 18.0))
    legs = np.zeros((240, 320), bool)
    legs[110:, 150:170] = True  # running off the bottom
    floor = cam.world_to_camera(tr.cam.ground_point(np.array([159.5, 239.5])))[2]
    assert 2.0 < floor < 2.6
    tr._depth = None
    tr.ground_position(legs)
    assert tr._reading == pytest.approx(floor + BOTTOM_REACH_M)
    tr._depth = 2.5
    tr.ground_position(legs)
    assert tr._reading is None
    clear = legs.copy()
    clear[200:] = False
    tr._depth = None
    tr.ground_position(clear)
    assert tr._reading == pytest.approx(18.0)


def test_feet_one_row_above_the_pictures_bottom_are_in_the_picture(small_tree):
    """A child 2.5 m from a webcam 1 m high: the feet end one row above the bottom of the
    320x240 picture. They are read, and the silhouette's height measured; a silhouette on
    the bottom row runs out of the picture."""
    from treemocap.tracker import _extents
    from treemocap.tree import foot_pixels

    tr = Tracker(small_tree, default_camera())
    for last, seen in ((238, True), (239, False)):
        mask = np.zeros((240, 320), bool)
        mask[110:last + 1, 150:170] = True
        foot = foot_pixels(mask[None])[0]
        tr._depth = None
        assert (tr._feet_and_top(mask, 110, foot, 159.5)[0] is not None) == seen
        assert (_extents(mask, tr._level) is not None) == seen
        assert (_extents(mask) is not None) == seen


def test_the_models_height_is_gauged_beyond_a_canonical_place_that_cuts_its_toes(small_tree):
    """A camera 2.5 m from the origin shows the canonical subject's toes on its bottom row, so
    the model's standing silhouette there has no height to gauge and no subject's size could
    be measured against it: it is gauged a little further away, where it reads as the model's
    height seen from 3 m."""
    from treemocap.camera import Camera

    cam = default_camera()
    near = Camera(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.R, cam.t + [0.0, 0.0, -0.5])
    tr, tr_near = Tracker(small_tree, cam), Tracker(small_tree, near)
    toe = float(tr_near._standing_contact[0])
    assert tr_near._gauge(standing_silhouette(tr_near._body, tr_near.cam), toe_m=toe) is None
    assert tr._model_height is not None
    assert tr_near._model_height == pytest.approx(tr._model_height, rel=0.02)


def _track_errors(tree, cam, masks, truth):
    tr = Tracker(tree, cam)
    errs, px = [], []
    for i, m in enumerate(masks):
        r = tr.process_mask(m, i, i / 30)
        assert r.joints_3d is not None, i
        errs.append(np.linalg.norm(r.joints_3d - truth[i], axis=1).mean())
        px.append(np.linalg.norm(r.joints_2d - cam.project(r.joints_3d), axis=1).max())
    return np.array(errs), np.array(px)


@pytest.mark.parametrize("roll", [-7.0, 5.0])
def test_a_rolled_camera_tracks_as_the_level_one(small_tree, shared_mocap, roll):
    """A camera turned about its optical axis tilts the person in the picture; the frames are
    turned back, so the tree of the level camera serves and the error is the level one's."""
    body = get_body("M04")
    level, _, truth, poses = _sequence(shared_mocap, body, frames=slice(3, 3 + 6 * 25, 6))
    cam = rolled_camera(level, roll)
    level_err, _ = _track_errors(small_tree, level, render_silhouettes(body, poses, level.scaled(320, 240)), truth)
    err, px = _track_errors(small_tree, cam, render_silhouettes(body, poses, cam.scaled(320, 240)), truth)
    assert err.mean() < level_err.mean() + 0.01, (err.mean(), level_err.mean())
    assert px.max() < 1e-6  # reported in the rolled camera's own pixels


def _turned(body, pose: np.ndarray, joint: str, rotvec) -> np.ndarray:
    """``pose`` with ``joint``'s part turned in the world by rotation vector ``rotvec`` (radians)."""
    from scipy.spatial.transform import Rotation

    from treemocap.skeleton import INDEX, PARENTS, angle_slice, matrix_to_euler_zyx

    _, rot = forward_kinematics(body.skeleton, pose)
    i = INDEX[joint]
    out = pose.copy()
    out[angle_slice(joint)] = matrix_to_euler_zyx(rot[PARENTS[i]].T @ Rotation.from_rotvec(rotvec).as_matrix() @ rot[i])
    return out


def test_a_standing_subjects_lean_along_the_line_of_sight_is_cut(small_tree):
    """Torso, thigh and shin leaning towards the camera, which a front view cannot see: each
    segment keeps its length and its direction across the picture, and its lean along the
    line of sight beyond the standing pose's is cut to ``depth_lean_kept``; a lean the
    silhouette foreshortens, a walker's and a crouching subject's are kept."""
    from treemocap.body import standing_pose
    from treemocap.mocap import set_heading
    from treemocap.skeleton import INDEX
    from treemocap.tracker import UPRIGHT_MAX_LEAN

    body = get_body("M04")
    tr = Tracker(small_tree, default_camera())
    standing = standing_pose(body.skeleton, arm_down_deg=70.0)
    standing[1] = body.root_height_m
    standing = set_heading(standing[None], small_tree.facing_yaw)[0]
    standing[[0, 2]] = small_tree.anchor[[0, 2]]
    centre = tr._canonical_cam.center
    sight = centre - standing[:3]
    d = np.array([sight[0], 0.0, sight[2]]) / np.hypot(sight[0], sight[2])  # towards the camera
    across = np.cross([0.0, 1.0, 0.0], d)
    pose = _turned(body, standing, "LowerBack", -0.35 * across)  # the torso 20 degrees towards the camera
    pose = _turned(body, pose, "LeftUpLeg", 0.3 * across + 0.15 * d)  # the thigh forward and out to the side
    pose = _turned(body, pose, "LeftLeg", -0.6 * across)  # the shin back: a bent knee

    def segments(p):
        pos, _ = forward_kinematics(body.skeleton, p)
        return {s: pos[INDEX[b]] - pos[INDEX[a]] for s, (a, b) in
                {"torso": ("LowerBack", "Neck"), "thigh": ("LeftUpLeg", "LeftLeg"), "shin": ("LeftLeg", "LeftFoot")}.items()}

    ref, given = segments(standing), segments(pose)
    joints = contract_joints(forward_kinematics(body.skeleton, pose)[0])
    out, out_joints = tr._upright_in_depth(pose, joints, np.zeros(2), 1.0)
    got = segments(out)
    assert tr.config.depth_lean_kept == 0.5
    for s in ("torso", "thigh", "shin"):
        lean = (given[s] - ref[s]) @ d
        assert abs(lean) > 0.05  # leaning 5 cm or more along the line of sight ...
        np.testing.assert_allclose((got[s] - ref[s]) @ d, 0.5 * lean, atol=0.003)  # ... half of it kept
        np.testing.assert_allclose(got[s] @ across, given[s] @ across, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(got[s]), np.linalg.norm(given[s]))
    np.testing.assert_allclose(out_joints, contract_joints(forward_kinematics(body.skeleton, out)[0]))
    np.testing.assert_array_equal(out[:6], pose[:6])  # the root stays
    same, _ = tr._upright_in_depth(standing, contract_joints(forward_kinematics(body.skeleton, standing)[0]),
                                   np.zeros(2), 1.0)
    np.testing.assert_allclose(same, standing, atol=1e-9)  # a standing pose has no lean to cut

    # a thigh raised towards the camera foreshortens in the silhouette: kept
    kick = _turned(body, standing, "LeftUpLeg", 1.1 * across)
    assert abs((segments(kick)["thigh"] - ref["thigh"]) @ d) > UPRIGHT_MAX_LEAN * np.linalg.norm(ref["thigh"])
    kept, _ = tr._upright_in_depth(kick, contract_joints(forward_kinematics(body.skeleton, kick)[0]), np.zeros(2), 1.0)
    for s in ("thigh", "shin"):
        np.testing.assert_allclose(segments(kept)[s], segments(kick)[s], atol=1e-9)
    # a crouching subject's and a walker's (0.4 m in the last 0.5 s) poses stay as they are
    low = np.concatenate([pose[:1], [0.6 * pose[1]], pose[2:]])
    assert tr._upright_in_depth(low, contract_joints(forward_kinematics(body.skeleton, low)[0]), np.zeros(2), 1.0) is None
    tr._walk = [(0.0, 0.0, 0.0), (0.5, 0.4, 0.0)]
    assert tr._upright_in_depth(pose, joints, np.zeros(2), 1.0) is None
    # depth_lean_kept = 1 reports the tree's pose
    assert Tracker(small_tree, default_camera(), IN_TREE)._upright_in_depth(pose, joints, np.zeros(2), 1.0) is None


def test_a_subject_standing_upright_is_not_reported_leaning_like_the_trees_poses(small_tree):
    """The small tree's poses (dances) lean; a subject standing upright, whose lean a front
    view does not show, is reported nearer upright: the pose's error against the pelvis
    (and along the line of sight) well under the tree's guess (51 against 77 mm when written)."""
    from treemocap.evaluate import relative_error
    from treemocap.motions import scripted

    body = get_body("M04")
    poses = scripted("idle", body.skeleton, fps=10.0)
    poses[:, [0, 2]] += (0.2, -0.3)
    cam = default_camera()
    masks = render_silhouettes(body, poses, cam.scaled(320, 240))
    truth = contract_joints(forward_kinematics(body.skeleton, poses)[0])

    def errors(config):
        tr = Tracker(small_tree, cam, config)
        est = np.array([tr.process_mask(m, i, i / 10).joints_3d for i, m in enumerate(masks)])
        depth = (est - est[:, :1]) - (truth - truth[:, :1])
        return relative_error(est, truth).mean(), np.abs(depth[..., 2]).mean()

    (rel, depth), (rel_tree, depth_tree) = errors(TrackerConfig()), errors(IN_TREE)
    assert rel < 0.8 * rel_tree, (rel, rel_tree)
    assert depth < 0.8 * depth_tree, (depth, depth_tree)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_shortest_turn_turns_one_direction_onto_another_as_scipy_does(v):
    from scipy.spatial.transform import Rotation

    from treemocap.tracker import _shortest_turn

    a, b = np.array(v[:3]), np.array(v[3:])
    assume(np.linalg.norm(a) > 1e-3 and np.linalg.norm(b) > 1e-3)
    ua, ub = a / np.linalg.norm(a), b / np.linalg.norm(b)
    R = _shortest_turn(a, b)
    np.testing.assert_allclose(R @ ua, ub, atol=1e-9)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    if ua @ ub > -0.9:  # about the common normal, the least turn: scipy's
        np.testing.assert_allclose(R, Rotation.align_vectors(b[None], a[None])[0].as_matrix(), atol=1e-7)
