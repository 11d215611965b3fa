"""Mocap clips, grounding, headings, the 5-degree rule and the cached pose database."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from treemocap import mocap
from treemocap.bvh import write_bvh
from treemocap.cli import app
from treemocap.mocap import (HELD_OUT_CLIPS, active_channels, build_pose_database, clip_id,
                             distinct_poses, heading, list_clips, load_clip, load_pose_database,
                             place_on_ground, retarget, rotate_heading, set_heading)
from treemocap.skeleton import INDEX, POSE_DIM, euler_zyx_to_matrix, joint_positions

MIN_DEG = 5.0


def _wrapped_linf_deg(a, b):
    """(n, m) wrapped L-inf distances in degrees between rows of a and b (radians)."""
    d = np.abs(np.degrees(a[:, None, :] - b[None, :, :])) % 360.0
    return np.minimum(d, 360.0 - d).max(axis=2)


@pytest.fixture(scope="module")
def walk(shared_mocap):
    return load_clip(shared_mocap / "bvh" / "07" / "07_01.bvh")


@pytest.fixture(scope="module")
def two_clips(shared_mocap):
    """Body-joint angles of two clips and their sequence labels."""
    parts = [load_clip(shared_mocap / "bvh" / rel)[0][:, 3:]
             for rel in ("02/02_04.bvh", "07/07_01.bvh")]
    angles = np.concatenate(parts)
    return (angles[:, active_channels(angles)],
            np.repeat(np.arange(2), [len(p) for p in parts]))


@pytest.fixture()
def small_mocap(shared_mocap, tmp_path, monkeypatch):
    """Two short run clips, one of them held out; the cache in tmp_path."""
    monkeypatch.setenv("TREEMOCAP_CACHE", str(tmp_path / "cache"))
    d = tmp_path / "mocap"
    for rel in ("09/09_04.bvh", "09/09_05.bvh"):
        (d / Path(rel).parent).mkdir(parents=True, exist_ok=True)
        shutil.copy(shared_mocap / "bvh" / rel, d / rel)
    return d


def test_list_clips_and_ids(tmp_path):
    (tmp_path / "a").mkdir()
    for name in ("a/02_01.bvh.gz", "01_02.bvh", "notes.txt"):
        (tmp_path / name).write_text("")
    assert [p.name for p in list_clips(tmp_path)] == ["01_02.bvh", "02_01.bvh.gz"]
    assert clip_id(tmp_path / "a" / "02_01.bvh.gz") == "02_01"
    assert clip_id("x/113_27.bvh") == "113_27"
    with pytest.raises(ValueError, match="not found"):
        list_clips(tmp_path / "missing")


def test_load_clip_drops_the_t_pose_and_all_zero_frames(walk, tmp_path):
    skeleton = walk[1]
    rng = np.random.default_rng(0)
    poses = rng.normal(0, 0.3, (6, POSE_DIM))
    poses[2] = 0.0
    write_bvh(tmp_path / "c.bvh", skeleton, poses, frame_time=1 / 120)
    loaded, sk, fps = load_clip(tmp_path / "c.bvh")
    assert fps == pytest.approx(120.0)
    np.testing.assert_allclose(loaded, poses[[1, 3, 4, 5]], atol=1e-7)
    np.testing.assert_allclose(sk.offsets, skeleton.offsets, atol=1e-7)


def test_load_clip_real_gap(shared_mocap):
    poses, _, _ = load_clip(shared_mocap / "bvh" / "09" / "09_10.bvh")
    assert len(poses) == 133 - 5  # T-pose and the four all-zero frames
    assert np.all(np.any(poses != 0.0, axis=1))


def test_walk_goes_where_it_faces(walk):
    poses = walk[0]
    step = poses[-1, [0, 2]] - poses[0, [0, 2]]
    mean = np.angle(np.exp(1j * heading(poses)).mean())
    assert abs(np.angle(np.exp(1j * (np.arctan2(step[0], step[1]) - mean)))) < np.radians(10)
    turned = rotate_heading(poses, 1.0)
    step = turned[-1, [0, 2]] - turned[0, [0, 2]]
    mean = np.angle(np.exp(1j * heading(turned)).mean())
    assert abs(np.angle(np.exp(1j * (np.arctan2(step[0], step[1]) - mean)))) < np.radians(10)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3),
       st.floats(-1.3, 1.3), st.floats(-np.pi, np.pi))
def test_heading_round_trip_keeps_pitch_and_roll(zyx, pitch, yaw):
    pose = np.zeros((1, POSE_DIM))
    pose[0, 3:6] = [zyx[0], pitch, zyx[2]]
    pose[0, 6:] = zyx[1]
    out = set_heading(pose, yaw)
    assert np.angle(np.exp(1j * (heading(out)[0] - yaw))) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_array_equal(out[0, 6:], pose[0, 6:])
    before, after = euler_zyx_to_matrix(pose[0, 3:6]), euler_zyx_to_matrix(out[0, 3:6])
    turn = after @ before.T  # a pure rotation about world y
    assert turn[1, 1] == pytest.approx(1.0, abs=1e-6)


def test_place_on_ground_per_frame_and_per_clip(walk):
    poses, skeleton, _ = walk
    p = poses[:200].copy()
    p[100:110, 1] += 0.5  # a jump
    flat = place_on_ground(skeleton, p, per_frame=True)
    np.testing.assert_allclose(joint_positions(skeleton, flat)[:, :, 1].min(axis=1), 0.0, atol=1e-9)
    clip = place_on_ground(skeleton, p, per_frame=False)
    low = joint_positions(skeleton, clip)[:, :, 1].min(axis=1)
    assert np.percentile(low, 2) == pytest.approx(0.0, abs=1e-9)
    assert low[100:110].min() > 0.45
    np.testing.assert_allclose(np.diff(clip[:, 1] - p[:, 1]), 0.0, atol=1e-12)


def test_retarget_scales_the_root_by_leg_length(walk):
    poses, src, _ = walk
    dst = src.scaled(1.25)
    out = retarget(poses, src, dst, ground=None)
    np.testing.assert_allclose(out[:, :3], 1.25 * poses[:, :3])
    np.testing.assert_array_equal(out[:, 3:], poses[:, 3:])
    grounded = retarget(poses, src, dst, ground="frame")
    np.testing.assert_allclose(joint_positions(dst, grounded)[:, :, 1].min(axis=1), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="ground"):
        retarget(poses, src, dst, ground="floor")


def test_five_degree_rule_against_brute_force(two_clips):
    angles, seq = two_clips
    kept = distinct_poses(angles, seed=3, sequences=seq)
    assert 50 < len(kept) < len(angles)
    d = _wrapped_linf_deg(angles[kept], angles[kept])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= MIN_DEG
    dropped = np.setdiff1d(np.arange(len(angles)), kept)
    assert _wrapped_linf_deg(angles[dropped], angles[kept]).min(axis=1).max() < MIN_DEG
    assert not np.array_equal(kept, distinct_poses(angles, seed=4, sequences=seq))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 300))
def test_five_degree_rule_wraps_around(seed, n):
    """Angles spread around +-180 degrees, where wrapping decides what is close."""
    rng = np.random.default_rng(seed)
    angles = np.pi + rng.normal(0, 0.12, (n, 4))
    angles = np.where(rng.random((n, 4)) < 0.5, angles - 2 * np.pi, angles)
    kept = distinct_poses(angles, seed=seed)
    d = _wrapped_linf_deg(angles[kept], angles[kept])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= MIN_DEG
    assert _wrapped_linf_deg(angles, angles[kept]).min(axis=1).max() < MIN_DEG


def test_database_build(small_mocap):
    db = build_pose_database(small_mocap, seed=1)
    assert db.clips == ("09_04",)
    assert db.angles.dtype == np.float32 and db.angles.shape == (len(db), 75)
    assert len(db) == 2 * (db.n_body + db.n_game)
    body = slice(0, 2 * db.n_body)
    assert (db.source[body] == 0).all() and (db.source[2 * db.n_body:] == -1).all()
    assert db.frames_read == 138 - 1
    # the 5-degree rule holds among the mocap poses
    first = db.angles[:db.n_body].astype(np.float64)
    ch = active_channels(first)
    d = _wrapped_linf_deg(first[:, ch], first[:, ch])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= MIN_DEG - 1e-3
    # headings: anywhere, then within 45 degrees of the camera; the rest of the pose the same
    p = np.zeros((len(db), POSE_DIM))
    p[:, 3:] = db.angles
    yaw_any, yaw_front = heading(p[:db.n_body]), heading(p[db.n_body:2 * db.n_body])
    assert np.abs(yaw_front).max() <= np.radians(45) + 1e-4
    assert np.histogram(yaw_any, bins=4, range=(-np.pi, np.pi))[0].min() > 0
    np.testing.assert_array_equal(db.angles[:db.n_body, 3:], db.angles[db.n_body:body.stop, 3:])
    with_all = build_pose_database(small_mocap, include_held_out=True)
    assert set(with_all.clips) == {"09_04", "09_05"} and "09_05" in HELD_OUT_CLIPS


def test_database_has_the_game_poses(small_mocap, walk):
    db = build_pose_database(small_mocap)
    skeleton = walk[1]
    poses = db.poses(skeleton)
    pos = joint_positions(skeleton, poses)
    np.testing.assert_allclose(pos[:, :, 1].min(axis=1), 0.0, atol=1e-5)
    np.testing.assert_allclose(poses[:, [0, 2]], 0.0)
    game = pos[db.source == -1]
    y = {n: game[:, INDEX[n], 1] for n in ("LeftHand", "RightHand", "LeftArm", "RightArm",
                                           "HeadTop", "Hips", "Spine1")}
    assert ((y["LeftHand"] > y["LeftArm"] + 0.1) & (y["RightHand"] > y["RightArm"] + 0.1)).any()
    assert (y["RightHand"] > y["HeadTop"] + 0.1).any()
    standing = np.median(pos[db.source >= 0][:, INDEX["Hips"], 1])
    assert (y["Hips"] < 0.7 * standing).any()
    feet = np.linalg.norm(game[:, INDEX["LeftFoot"]] - game[:, INDEX["RightFoot"]], axis=1)
    assert (feet > 0.5).any()
    hands = np.linalg.norm(game[:, INDEX["LeftHand"]] - game[:, INDEX["RightHand"]], axis=1)
    on_chest = (hands < 0.15) & (np.abs(y["LeftHand"] - y["Spine1"]) < 0.15)
    assert on_chest.any()


def test_cache_is_reused_and_rebuilt_when_stale_or_corrupt(small_mocap, monkeypatch):
    builds = []
    real = mocap.build_pose_database

    def counting(*args, **kwargs):
        builds.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mocap, "build_pose_database", counting)
    first = load_pose_database(small_mocap)
    again = load_pose_database(small_mocap)
    assert len(builds) == 1
    np.testing.assert_array_equal(first.angles, again.angles)
    assert again.n_body == first.n_body and again.clips == first.clips
    clip = small_mocap / "09" / "09_04.bvh"
    st_ = clip.stat()
    os.utime(clip, (st_.st_atime, st_.st_mtime + 10))
    load_pose_database(small_mocap)
    assert len(builds) == 2
    path = mocap.pose_database_path()
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2:len(raw) // 2 + 64] = bytes(64)  # damage the data, keep the zip index
    path.write_bytes(bytes(raw))
    assert len(load_pose_database(small_mocap)) == len(first)
    assert len(builds) == 3
    load_pose_database(small_mocap, rebuild=True)
    assert len(builds) == 4


def test_posedb_command(small_mocap):
    result = CliRunner().invoke(app, ["posedb", "--mocap", str(small_mocap)])
    assert result.exit_code == 0, result.output
    assert "distinct body poses" in result.output and "total" in result.output
    bad = CliRunner().invoke(app, ["posedb", "--mocap", str(small_mocap / "nowhere")])
    assert bad.exit_code == 2
