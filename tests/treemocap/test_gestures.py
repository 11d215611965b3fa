"""Gesture recognition on scripted motions, real walks, noise; POSES.jsonl reading; the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from treemocap.body import build_skeleton
from treemocap.bvh import bvh_skeleton, bvh_to_poses, read_bvh
from treemocap.cli import app
from treemocap.gestures import (GESTURES, GestureConfig, GestureRecognizer, PoseFrame, body_features,
                                detect_gestures, read_poses_jsonl, write_poses_jsonl)
from treemocap.motions import scripted_with_events
from treemocap.skeleton import CONTRACT_NAMES, contract_joints, joint_positions

BVH = Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap" / "bvh"  # ../shared beside the checkout
FPS = 30.0
LATENCY_S = 0.3
SKELETONS = {"child": build_skeleton(1.15, group="children"), "woman": build_skeleton(1.55, group="women"),
             "man": build_skeleton(1.85, group="men")}


def tracker_noise(joints: np.ndarray, rng: np.random.Generator, *, sigma: float = 0.04) -> list[PoseFrame]:
    """Jitter every joint, drop 3% of frames and throw 3% single-joint 20 cm outliers."""
    j = joints + rng.normal(0.0, sigma, joints.shape)
    out = rng.random(len(j)) < 0.03
    j[out, rng.integers(0, len(CONTRACT_NAMES), out.sum())] += 0.2 * rng.choice([-1, 1], (out.sum(), 3)) / np.sqrt(3)
    return [PoseFrame(i, i / FPS, None if rng.random() < 0.03 else j[i]) for i in range(len(j))]


def scripted_joints(name: str, skeleton, **kw) -> tuple[np.ndarray, list]:
    """Contract joints of a scripted motion, with one standing second before it."""
    poses, events = scripted_with_events(name, skeleton, fps=FPS, **kw)
    j = contract_joints(joint_positions(skeleton, poses))
    return np.concatenate([np.repeat(j[:1], int(FPS), 0), j]), [(n, a + 1.0, b + 1.0) for n, a, b in events]


def match(found, expected) -> tuple[list[float], list]:
    """Latencies (found time - end) of matched gestures, and the unmatched found events."""
    left = list(found)
    lat = []
    for name, start, end in expected:
        for e in left:
            if e.gesture == name and start <= e.time_s <= end + LATENCY_S:
                lat.append(e.time_s - end)
                left.remove(e)
                break
    return lat, left


@pytest.mark.parametrize("gesture", GESTURES)
def test_each_gesture_is_recognised_once_and_in_time(gesture):
    rng = np.random.default_rng(7)
    n_expected, latencies, extra = 0, [], []
    for skeleton in SKELETONS.values():
        for speed, seed in ((0.75, 0), (1.0, 1), (1.4, 2)):
            joints, events = scripted_joints(gesture, skeleton, speed=speed, seed=seed,
                                             yaw=float(rng.uniform(-0.6, 0.6)))
            expected = [e for e in events if e[0] == gesture]
            lat, left = match(detect_gestures(tracker_noise(joints, rng)), expected)
            n_expected += len(expected)
            latencies += lat
            extra += left
    assert n_expected >= 9
    assert len(latencies) >= 0.95 * n_expected
    assert max(latencies) <= LATENCY_S
    assert len(extra) <= 1


@pytest.mark.parametrize("motion", ["idle", "arm_swing", "point_right", "turn_around"])
def test_ordinary_motions_give_no_gestures(motion):
    rng = np.random.default_rng(11)
    for skeleton in SKELETONS.values():
        joints, _ = scripted_joints(motion, skeleton, seed=3)
        assert detect_gestures(tracker_noise(joints, rng)) == []


def test_real_walks_give_no_gestures():
    rng = np.random.default_rng(5)
    seconds, found = 0.0, []
    for path in sorted(BVH.glob("07/07_0*.bvh"))[:4] + sorted(BVH.glob("08/08_0*.bvh"))[:4]:
        clip = read_bvh(path)
        joints = contract_joints(joint_positions(bvh_skeleton(clip), bvh_to_poses(clip)[1::4]))
        seconds += len(joints) / FPS
        found += detect_gestures(tracker_noise(joints, rng, sigma=0.05))
    assert seconds > 20
    assert len(found) <= seconds / 60.0


def test_walking_sideways_is_one_side_step_per_step():
    joints, _ = scripted_joints("walk_sideways", SKELETONS["man"], seed=0)
    found = detect_gestures(tracker_noise(joints, np.random.default_rng(2)))
    assert [e.gesture for e in found] == ["side_step"] * 6


def test_mixed_sequence_in_order():
    joints, events = scripted_joints("mixed", SKELETONS["woman"], seed=4)
    found = detect_gestures(tracker_noise(joints, np.random.default_rng(4)))
    expected = [e for e in events if e[0] in GESTURES]
    lat, left = match(found, expected)
    assert len(lat) == len(expected)
    assert {e.gesture for e in left} <= {"side_step"}  # the walk sideways at the end


def test_nothing_before_calibration_and_none_frames_are_ignored():
    joints, _ = scripted_joints("crouch", SKELETONS["man"])
    rec = GestureRecognizer(GestureConfig(calibration_s=0.5))
    assert rec.update(0, 0.0, None) == []
    assert rec.leg is None
    for i in range(20):
        rec.update(i, i / FPS, joints[0])
    assert rec.leg == pytest.approx(body_features(joints[:1]).leg[0])


def test_long_gap_resets_a_half_done_gesture():
    joints, events = scripted_joints("transform", SKELETONS["man"], seed=0)
    _, _, end = events[0]
    cut, resume = int((end - 0.5) * FPS), int(end * FPS)  # arms out | hands on the chest

    def with_gap(gap_s: float) -> list[PoseFrame]:
        frames = [PoseFrame(i, i / FPS, joints[i]) for i in range(cut)]
        return frames + [PoseFrame(cut + k, (cut + k) / FPS + gap_s, joints[i])
                         for k, i in enumerate(range(resume, len(joints)))]

    assert [e.gesture for e in detect_gestures(with_gap(0.1))] == ["transform"]
    assert detect_gestures(with_gap(GestureConfig().max_gap_s + 0.5)) == []


def test_time_going_back_is_an_error():
    rec = GestureRecognizer()
    rec.update(0, 1.0, None)
    rec.update(1, 1.1, np.zeros((15, 3)))
    with pytest.raises(ValueError, match="time_s"):
        rec.update(2, 1.0, np.zeros((15, 3)))


def test_config_is_checked():
    with pytest.raises(ValueError, match="median_frames"):
        GestureConfig(median_frames=4)
    with pytest.raises(ValueError, match="crouch_enter"):
        GestureConfig(crouch_enter=0.9, crouch_exit=0.8)


def _features_reference(j: np.ndarray, chest_at: float):
    """Frame-by-frame reference of body_features."""
    n = {name: i for i, name in enumerate(CONTRACT_NAMES)}
    out = []
    for f in j:
        g = lambda k: f[n[k]]  # noqa: E731
        leg = g("pelvis")[1] - min(g("left_ankle")[1], g("right_ankle")[1])
        across = g("left_hip") - g("right_hip") + g("left_shoulder") - g("right_shoulder")
        lat = np.array([across[0], across[2]]) / np.hypot(across[0], across[2])
        chest = g("neck") + chest_at * (g("pelvis") - g("neck"))
        rows = [leg, lat[0], lat[1]]
        for side, sign in (("left", 1.0), ("right", -1.0)):
            w, s = g(f"{side}_wrist"), g(f"{side}_shoulder")
            rows += [w[1] - s[1], sign * ((w - s)[0] * lat[0] + (w - s)[2] * lat[1]), np.linalg.norm(w - chest)]
        out.append(rows)
    return np.array(out)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), yaw=st.floats(-3.0, 3.0))
def test_body_features_match_reference(seed, yaw):
    rng = np.random.default_rng(seed)
    joints, _ = scripted_joints("transform", SKELETONS["woman"], seed=seed % 5, yaw=yaw)
    j = joints[rng.integers(0, len(joints), 6)] + rng.normal(0, 0.01, (6, 15, 3))
    f = body_features(j, chest_at=0.2)
    got = np.column_stack([f.leg, f.lateral, f.wrist_up[:, 0], f.wrist_out[:, 0], f.wrist_chest[:, 0],
                           f.wrist_up[:, 1], f.wrist_out[:, 1], f.wrist_chest[:, 1]])
    np.testing.assert_allclose(got, _features_reference(j, 0.2), atol=1e-9)


def test_lateral_points_to_the_subjects_left():
    joints, _ = scripted_joints("idle", SKELETONS["man"], yaw=0.0)
    lat = body_features(joints[:1]).lateral[0]
    np.testing.assert_allclose(lat, [1.0, 0.0], atol=0.05)  # facing +z, left is +x


# --- POSES.jsonl -------------------------------------------------------------------------

def _line(joints=None, frame=0, time_s=0.0) -> str:
    d = None if joints is None else {n: [0.0, 1.0, 2.0] for n in CONTRACT_NAMES}
    return json.dumps({"frame": frame, "time_s": time_s, "joints_3d": d})


@pytest.mark.parametrize("bad, message", [
    ("not json", "not valid JSON"),
    ("[1, 2]", "expected a JSON object"),
    ('{"frame": 1, "time_s": 0.1}', "missing field 'joints_3d'"),
    ('{"frame": "1", "time_s": 0.1, "joints_3d": null}', "'frame' must be an integer"),
    ('{"frame": 1, "time_s": NaN, "joints_3d": null}', "'time_s' must be a finite number"),
    ('{"frame": 1, "time_s": 0.1, "joints_3d": {"pelvis": [0, 0, 0]}}', "lacks joint 'neck'"),
    ('{"frame": 1, "time_s": 0.1, "joints_3d": [1, 2]}', "must be an object or null"),
    ('{"frame": 1, "time_s": -1.0, "joints_3d": null}', "before the previous line"),
])
def test_malformed_lines_name_file_and_line(tmp_path, bad, message):
    p = tmp_path / "poses.jsonl"
    p.write_text(_line(joints=True) + "\n\n" + bad + "\n")
    with pytest.raises(ValueError, match=message) as info:
        read_poses_jsonl(p)
    assert f"{p}:3" in str(info.value)


def test_bad_joint_value_named(tmp_path):
    p = tmp_path / "poses.jsonl"
    rec = json.loads(_line(joints=True))
    rec["joints_3d"]["left_wrist"] = [0, "x", 1]
    p.write_text(json.dumps(rec) + "\n")
    with pytest.raises(ValueError, match="left_wrist"):
        read_poses_jsonl(p)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=12), st.integers(0, 2**31))
def test_write_read_round_trip(tmp_path_factory, missing, seed):
    j = np.random.default_rng(seed).uniform(-2, 2, (len(missing), 15, 3))
    p = tmp_path_factory.mktemp("rt") / "poses.jsonl"
    write_poses_jsonl(p, j, missing=np.array(missing))
    frames = read_poses_jsonl(p)
    assert [f.frame for f in frames] == list(range(len(missing)))
    for f, gone, want in zip(frames, missing, j):
        assert (f.joints is None) == gone
        if not gone:
            np.testing.assert_allclose(f.joints, want, atol=6e-5)


# --- CLI -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def crouch_file(tmp_path_factory) -> Path:
    joints, _ = scripted_joints("crouch", SKELETONS["man"])
    p = tmp_path_factory.mktemp("cli") / "poses.jsonl"
    write_poses_jsonl(p, joints)
    return p


def test_cli_prints_time_and_name(crouch_file):
    r = CliRunner().invoke(app, ["gestures", str(crouch_file)])
    assert r.exit_code == 0, r.output
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    time_s, name = lines[0].split()
    assert name == "crouch" and float(time_s) > 1.0 and len(time_s.split(".")[1]) == 3


def test_cli_json(crouch_file):
    r = CliRunner().invoke(app, ["gestures", str(crouch_file), "--json"])
    assert r.exit_code == 0, r.output
    rec = json.loads(r.stdout.strip())
    assert set(rec) == {"gesture", "frame", "time_s"} and rec["gesture"] == "crouch"
    assert rec["time_s"] == pytest.approx(rec["frame"] / FPS, abs=1e-3)


def test_cli_bad_files_exit_2(tmp_path):
    r = CliRunner().invoke(app, ["gestures", str(tmp_path / "missing.jsonl")])
    assert r.exit_code == 2 and "missing.jsonl" in r.stderr
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{oops\n")
    r = CliRunner().invoke(app, ["gestures", str(bad)])
    assert r.exit_code == 2 and f"{bad}:1" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_match_gestures_pairs_same_names_within_the_tolerance_once():
    from treemocap.gestures import GestureEvent, match_gestures

    ref = [GestureEvent("crouch", 30, 1.0), GestureEvent("crouch", 90, 3.0), GestureEvent("side_step", 150, 5.0)]
    found = [GestureEvent("crouch", 33, 1.1), GestureEvent("side_step", 120, 4.0),
             GestureEvent("crouch", 36, 1.2), GestureEvent("side_step", 160, 5.4)]
    pairs, missed, extra = match_gestures(ref, found, tolerance_s=0.5)
    assert [(a.time_s, b.time_s) for a, b in pairs] == [(1.0, 1.1), (5.0, 5.4)]
    assert [e.time_s for e in missed] == [3.0]            # the second crouch came too early to pair
    assert sorted(e.time_s for e in extra) == [1.2, 4.0]  # one partner each; other names never pair
    assert match_gestures([], found, tolerance_s=1.0) == ([], [], sorted(found, key=lambda e: e.time_s))
