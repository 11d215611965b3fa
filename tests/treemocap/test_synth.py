"""Tests of synthetic scenes: files, truth geometry, masks, appearance, placement and errors."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from treemocap import body as body_mod
from treemocap import motions, synth
from treemocap.camera import default_camera
from treemocap.cli import app
from treemocap.mocap import heading, load_clip
from treemocap.render import render_silhouettes
from treemocap.skeleton import INDEX, contract_joints, forward_kinematics, wrap_angles

W, H = 320, 240
N = 15
HIDE = (8, 11)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    cfg = synth.SynthConfig(width=W, height=H, frames=(0, N), hide=HIDE, seed=1, background_frames=5)
    return synth.synthesize(tmp_path_factory.mktemp("scene"), motion="transform", config=cfg)


@pytest.fixture(scope="module")
def the_body():
    return body_mod.get_body(synth.DEFAULT_BODY)


def _read_video(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            return frames
        frames.append(f)


def test_scene_files_exist_and_video_reads_back(scene):
    for name in ("video.mp4", "background.mp4", "camera.json", "truth.jsonl", "scene.json"):
        assert (scene.path / name).is_file(), name
    assert len(list((scene.path / "masks").glob("*.png"))) == N
    video = _read_video(scene.video)
    assert len(video) == N and video[0].shape == (H, W, 3)
    assert len(_read_video(scene.background)) == 5
    assert scene.camera.width == W and scene.fps == 30.0


def test_truth_lines_follow_the_poses_form(scene):
    lines = [json.loads(t) for t in (scene.path / "truth.jsonl").read_text().splitlines()]
    assert [d["frame"] for d in lines] == list(range(N))
    assert lines[3]["time_s"] == pytest.approx(0.1)
    assert set(lines[0]["joints_3d"]) == set(synth.CONTRACT_NAMES)
    assert lines[HIDE[0]]["joints_3d"] is None and lines[HIDE[0]]["joints_2d"] is None


def test_truth_2d_is_the_projection_of_truth_3d(scene):
    shown = ~scene.hidden
    np.testing.assert_allclose(scene.camera.project(scene.joints_3d[shown]), scene.joints_2d[shown], atol=2e-3)


def test_truth_3d_is_forward_kinematics_of_truth_poses(scene, the_body):
    shown = ~scene.hidden
    joints = contract_joints(forward_kinematics(the_body.skeleton, scene.poses[shown])[0])
    np.testing.assert_allclose(joints, scene.joints_3d[shown], atol=1e-4)


def test_hidden_frames_are_null_and_empty(scene):
    assert scene.hidden.tolist() == [HIDE[0] <= i < HIDE[1] for i in range(N)]
    assert np.isnan(scene.joints_3d[scene.hidden]).all() and np.isnan(scene.poses[scene.hidden]).all()
    assert not scene.visible[scene.hidden].any() and scene.visible[~scene.hidden].all()
    assert not scene.masks()[scene.hidden].any()


def test_masks_match_render_silhouettes(scene, the_body):
    shown = ~scene.hidden
    expected = render_silhouettes(the_body, scene.poses[shown], scene.camera)
    assert np.array_equal(scene.masks()[shown], expected)


def test_person_pixels_differ_from_background(scene):
    video = _read_video(scene.video)
    empty = np.median(np.stack(_read_video(scene.background)).astype(np.float32), axis=0)
    mask = scene.mask(0)
    diff = np.abs(video[0].astype(np.float32) - empty).sum(axis=2)
    far = ~cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    far[int(scene.camera.cy):] = False  # the floor shadow falls below the horizon
    assert diff[mask].mean() > 60.0
    assert diff[far].mean() < 25.0  # noise and flicker only


def test_first_frame_faces_the_camera_at_the_origin(scene):
    assert scene.poses[0, [0, 2]] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert heading(scene.poses[:1])[0] == pytest.approx(0.0, abs=1e-6)  # default camera at +z


def test_load_scene_round_trip(scene):
    again = synth.load_scene(scene.path)
    np.testing.assert_array_equal(again.joints_3d, scene.joints_3d)
    np.testing.assert_array_equal(again.visible, scene.visible)
    assert again.info["config"]["seed"] == 1 and again.info["body"] == synth.DEFAULT_BODY


def test_events_are_in_scene_seconds(scene):
    events = scene.info["source"]["events"]
    assert events and events[0][0] == "transform" and events[0][1] < events[0][2]


def test_place_turns_and_offsets_rigidly(the_body):
    cam = default_camera(W, H)
    poses = motions.scripted("walk_sideways", the_body.skeleton, fps=10.0)
    placed = synth.place(poses, the_body.skeleton, cam, yaw_deg=90.0, offset=(0.5, -1.0))
    assert placed[0, [0, 2]] == pytest.approx([0.5, -1.0])
    assert heading(placed[:1])[0] == pytest.approx(math.atan2(-0.5, 4.0) + math.pi / 2, abs=1e-6)
    step = np.linalg.norm(np.diff(poses[:, [0, 2]], axis=0), axis=1)
    np.testing.assert_allclose(np.linalg.norm(np.diff(placed[:, [0, 2]], axis=0), axis=1), step, atol=1e-9)


def test_clip_is_subsampled_and_retargeted(tmp_path, the_body):
    path = synth.clip_path("09_01")
    src, _, fps = load_clip(path)
    poses = synth.clip_poses(path, the_body.skeleton, fps=30.0)
    assert len(poses) == math.ceil(len(src) * 30.0 / fps)
    np.testing.assert_allclose(poses[1, 3:], src[4, 3:])  # angles copied from every 4th frame
    cfg = synth.SynthConfig(width=80, height=60, frames=(2, 5), background_frames=1)
    sc = synth.synthesize(tmp_path, clip="09_01", config=cfg)
    assert sc.n_frames == 3 and sc.info["source"]["clip"] == "09_01"


def test_person_outside_the_image_is_not_visible_but_keeps_truth(tmp_path):
    cfg = synth.SynthConfig(width=160, height=120, frames=(0, 2), offset=(6.0, 0.0), background_frames=1)
    sc = synth.synthesize(tmp_path, motion="idle", config=cfg)
    assert not sc.visible.any() and not sc.masks().any()
    assert np.isfinite(sc.joints_3d).all()


def test_loose_clothes_widen_the_masks_and_keep_the_truth(tmp_path):
    scenes = [synth.synthesize(tmp_path / str(t), motion="idle", config=synth.SynthConfig(
        width=W, height=H, frames=(0, 2), background_frames=1, loose=t)) for t in (0.0, 0.04)]
    plain, loose = (sc.masks() for sc in scenes)
    np.testing.assert_array_equal(scenes[0].joints_3d, scenes[1].joints_3d)
    assert (plain & ~loose).sum() == 0  # clothes only add
    rows = plain.any(axis=(0, 2))
    assert loose.any(axis=(0, 2)).sum() - rows.sum() <= 1  # no taller: head and shoes stay bare
    # a 4 cm garment at 3 m is about 3 px on each side at 320x240 (fx 277 px)
    mid = int(np.flatnonzero(rows).mean())  # the hips
    widen = (loose[:, mid].sum(axis=1) - plain[:, mid].sum(axis=1)) / 2
    assert np.all((widen > 2) & (widen < 5)), widen
    assert json.loads((tmp_path / "0.04" / "scene.json").read_text())["config"]["loose"] == 0.04


def test_exposure_poses_spread_over_the_frame_interval():
    poses = np.zeros((3, 78))
    poses[:, 0] = [0.0, 0.3, 0.9]  # root x, metres
    poses[:, 5] = np.radians([170.0, -170.0, -150.0])  # across +-180 degrees
    mid = synth.exposure_poses(poses, 1, 1.0, n=5)
    np.testing.assert_allclose(mid[2], poses[1])  # the frame's own pose in the middle
    np.testing.assert_allclose(mid[:, 0], [0.15, 0.225, 0.3, 0.45, 0.6])
    # the short way round: 170 -> 180 -> -160 degrees, not back through 0
    np.testing.assert_allclose(np.degrees(wrap_angles(mid[[0, 4], 5] - np.radians([180.0, -160.0]))), 0.0,
                               atol=1e-9)
    np.testing.assert_allclose(synth.exposure_poses(poses, 2, 0.5, n=3)[2], poses[2])  # the end holds
    np.testing.assert_allclose(synth.exposure_poses(poses, 0, 0.0, n=3), poses[[0, 0, 0]])


def test_exposure_blurs_a_moving_person_and_keeps_masks_and_truth(tmp_path, the_body):
    poses = motions.scripted("idle", the_body.skeleton)[:3].copy()
    poses[:, 0] += 0.15 * np.arange(3)  # a side step of 15 cm a frame
    scenes = [synth.synthesize(tmp_path / str(e), poses=poses, config=synth.SynthConfig(
        width=W, height=H, background_frames=1, noise=0.0, flicker=0.0, exposure=e))
        for e in (0.0, 1.0)]
    np.testing.assert_array_equal(scenes[0].masks(), scenes[1].masks())
    np.testing.assert_array_equal(scenes[0].joints_3d, scenes[1].joints_3d)
    sharp, blurred = (np.stack(_read_video(sc.path / "video.mp4")).astype(np.float32) for sc in scenes)
    moved = np.abs(sharp - blurred).max(axis=-1) > 40
    assert moved.sum() > 200  # the body smears sideways
    assert not moved[:, :, : W // 4].any()  # the background far from the person does not


def test_inside_fraction_of_a_cut_silhouette(the_body):
    cam = default_camera(W, H)
    pose = synth.place(motions.scripted("idle", the_body.skeleton)[:1], the_body.skeleton, cam,
                       offset=(1.75, 0.0))[0]
    mask = render_silhouettes(the_body, pose[None], cam)[0]
    wide = default_camera(3 * W, H, hfov_deg=2 * math.degrees(math.atan(3 * math.tan(math.radians(30)))))
    full = render_silhouettes(the_body, pose[None], wide)[0].sum()
    fraction = synth._inside_fraction(the_body, pose, cam, mask)
    assert 0.1 < fraction < 0.9
    assert fraction == pytest.approx(mask.sum() * (wide.fx / cam.fx) ** 2 / full, abs=0.05)


def test_shade_lambert_and_hair():
    labels = np.zeros((1, 4), np.uint8)
    head = body_mod.PARTS.index("head") + 1
    torso = body_mod.PARTS.index("torso") + 1
    labels[0] = [0, torso, torso, head]
    normals = np.zeros((1, 4, 3), np.float32)
    normals[0, 1] = [0, 0, -1]  # towards the light
    normals[0, 2] = [1, 0, 0]  # perpendicular to it
    normals[0, 3] = [0, -1, 0]  # along the head's up axis
    palette = np.zeros((16, 3), np.float32)
    palette[torso], palette[head], palette[15] = 100.0, 50.0, 10.0
    index, colours = synth.shade(labels, normals, palette, light_camera=np.array([0.0, 0.0, -1.0]),
                                 head_up=np.array([0.0, -1.0, 0.0]), head_forward=np.array([0.0, 0.0, -1.0]))
    assert index.tolist() == [1, 2, 3]
    np.testing.assert_allclose(colours[:, 0], [100.0, 100.0 * synth.AMBIENT, 10.0 * synth.AMBIENT], rtol=1e-6)


def test_colours_vary_with_the_seed():
    a = synth.random_colours(np.random.default_rng(0))
    b = synth.random_colours(np.random.default_rng(1))
    assert set(a) == {"shirt", "trousers", "skin", "hair", "shoes"}
    assert a != b
    assert all(0 <= c <= 255 for v in a.values() for c in v)


def test_shadow_falls_along_the_light(the_body):
    cam = default_camera(W, H)
    points = forward_kinematics(the_body.skeleton, synth.place(
        motions.scripted("idle", the_body.skeleton)[:1], the_body.skeleton, cam))[0][0]
    strength, (rows, cols) = synth.shadow_mask(points, cam, height_m=the_body.height_m,
                                               light=np.array([0.6, -0.8, 0.0]))
    assert 0.5 < strength.max() <= 1.0
    r, c = np.unravel_index(np.argmax(strength), strength.shape)
    head = points[INDEX["Head"]]
    head_ground = cam.project(head + head[1] / 0.8 * np.array([0.6, -0.8, 0.0]))
    feet = cam.project(np.array([0.0, 0.0, 0.0]))
    # the shadow reaches from the feet towards the head's shadow, to the image right
    assert cols.start <= feet[0] < head_ground[0] < cols.stop
    assert rows.start < feet[1] < rows.stop


def test_flicker_gains_are_bounded_and_smooth():
    g = synth.flicker_gains(300, fps=30.0, amplitude=0.04, rng=np.random.default_rng(0))
    assert np.all(np.abs(g - 1.0) <= 0.04 + 1e-6) and np.ptp(g) > 0.02
    assert np.abs(np.diff(g)).max() < 0.01


def test_load_background_sizes_and_sources(tmp_path):
    img = synth.load_background("rocket", 200, 100)
    assert img.shape == (100, 200, 3) and img.dtype == np.uint8
    path = tmp_path / "bg.png"
    cv2.imwrite(str(path), np.full((30, 40, 3), 77, np.uint8))
    assert (synth.load_background(path, 64, 64) == 77).all()
    with pytest.raises(ValueError, match="background"):
        synth.load_background("no_such_photo", 64, 64)


@given(st.integers(16, 5000), st.integers(16, 5000))
def test_parse_size_round_trip(w, h):
    assert synth.parse_size(f"{w}x{h}") == (w, h)


@pytest.mark.parametrize("text", ["640", "640x", "ax480", "8x8", "640x480x3", ""])
def test_parse_size_rejects(text):
    with pytest.raises(ValueError, match="--size"):
        synth.parse_size(text)


def test_parse_range_and_pair():
    assert synth.parse_range("3:10", name="--hide") == (3, 10)
    assert synth.parse_pair("0.5,-2", name="--offset") == (0.5, -2.0)
    for bad in ("5:5", "7:2", "3", "a:b"):
        with pytest.raises(ValueError, match="--hide"):
            synth.parse_range(bad, name="--hide")
    with pytest.raises(ValueError, match="--offset"):
        synth.parse_pair("1", name="--offset")


def test_bad_sources_and_config(tmp_path):
    with pytest.raises(ValueError, match="'99_99' not found"):
        synth.synthesize(tmp_path, clip="99_99")
    with pytest.raises(ValueError, match="motion"):
        synth.synthesize(tmp_path, motion="moonwalk")
    with pytest.raises(ValueError, match="exactly one"):
        synth.synthesize(tmp_path, clip="07_01", motion="idle")
    with pytest.raises(ValueError, match="frames"):
        synth.synthesize(tmp_path, motion="idle", config=synth.SynthConfig(frames=(0, 100_000)))
    with pytest.raises(ValueError, match="size"):
        synth.SynthConfig(width=8, height=480)
    with pytest.raises(ValueError, match="fps"):
        synth.SynthConfig(fps=240.0)
    with pytest.raises(ValueError, match="loose"):
        synth.SynthConfig(loose=-0.01)
    with pytest.raises(ValueError, match="loose"):
        synth.SynthConfig(loose=float("nan"))
    with pytest.raises(ValueError, match="exposure"):
        synth.SynthConfig(exposure=1.5)


def test_load_scene_errors(scene, tmp_path):
    with pytest.raises(ValueError, match="scene folder not found"):
        synth.load_scene(tmp_path / "nothing")
    with pytest.raises(ValueError, match="scene.json"):
        synth.load_scene(tmp_path)
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("scene.json", "camera.json", "video.mp4", "background.mp4"):
        (broken / name).write_bytes((scene.path / name).read_bytes())
    with pytest.raises(ValueError, match="truth.jsonl: scene file not found"):
        synth.load_scene(broken)
    lines = (scene.path / "truth.jsonl").read_text().splitlines()
    (broken / "truth.jsonl").write_text("\n".join(lines[:4] + ["{oops"] + lines[5:]) + "\n")
    with pytest.raises(ValueError, match="line 5 is not JSON"):
        synth.load_scene(broken)
    (broken / "truth.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="mask file not found"):
        synth.load_scene(broken)


def test_png_frames_when_mp4_cannot_be_written(tmp_path, monkeypatch):
    class Closed:
        def __init__(self, *args):
            pass

        def isOpened(self):
            return False

    monkeypatch.setattr(synth.cv2, "VideoWriter", Closed)
    cfg = synth.SynthConfig(width=64, height=48, frames=(0, 3), background_frames=2)
    sc = synth.synthesize(tmp_path, motion="idle", config=cfg)
    assert sc.video.name == "frames" and len(list(sc.video.glob("*.png"))) == 3
    assert sc.background.name == "background" and len(list(sc.background.glob("*.png"))) == 2


def test_cli_synth(tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli"
    result = runner.invoke(app, ["synth", "--out", str(out), "--motion", "crouch", "--frames", "0:4",
                                 "--size", "96x72", "--hide", "1:2", "--no-shadow", "--seed", "2"])
    assert result.exit_code == 0, result.output
    sc = synth.load_scene(out)
    assert sc.n_frames == 4 and sc.camera.width == 96 and sc.hidden.tolist() == [False, True, False, False]
    assert sc.info["config"]["shadow"] is False
    bad = runner.invoke(app, ["synth", "--out", str(out), "--size", "96by72"])
    assert bad.exit_code == 2


def test_cli_synth_scales_a_given_camera(tmp_path):
    default_camera(640, 480).save(tmp_path / "cam.json")
    result = CliRunner().invoke(app, ["synth", "--out", str(tmp_path / "s"), "--motion", "idle",
                                      "--frames", "0:1", "--camera", str(tmp_path / "cam.json"),
                                      "--size", "160x120", "--yaw", "30", "--offset", "0.2,0.1"])
    assert result.exit_code == 0, result.output
    sc = synth.load_scene(tmp_path / "s")
    assert sc.camera.fx == pytest.approx(default_camera(640, 480).fx / 4)
    assert sc.poses[0, [0, 2]] == pytest.approx([0.2, 0.1])
