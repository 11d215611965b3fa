"""End-to-end `treemocap track` on a short synthetic scene, and its bad-input errors."""

import json
import math
import re
import shutil

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from treemocap.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def scene(tmp_path_factory, tiny_mocap):
    from treemocap.synth import SynthConfig, synthesize

    d = tmp_path_factory.mktemp("scene")
    return synthesize(d, clip="05_04", mocap_directory=tiny_mocap,
                      config=SynthConfig(width=320, height=240, body="W06", frames=(30, 50), seed=2,
                                         background_frames=8))


@pytest.fixture(scope="module")
def tracked(scene, tiny_mocap, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                              "--camera", str(scene.path / "camera.json"), "--body", "M04",
                              "--out", str(out / "poses.jsonl"), "--bvh", str(out / "poses.bvh"),
                              "--overlay", str(out / "overlay.mp4"), "--mocap", str(tiny_mocap)])
    return res, out


def test_track_writes_every_output(tracked, scene):
    res, out = tracked
    assert res.exit_code == 0, res.output
    lines = [json.loads(l) for l in (out / "poses.jsonl").read_text().splitlines()]
    assert [l["frame"] for l in lines] == list(range(scene.n_frames))
    found = [l for l in lines if l["joints_3d"] is not None]
    assert len(found) >= scene.n_frames - 1
    rec = found[-1]
    assert set(rec["joints_3d"]) >= {"pelvis", "head", "left_wrist", "right_ankle"}
    assert set(rec) >= {"frame", "time_s", "joints_3d", "joints_2d", "root", "occluded", "ms"}
    assert set(rec["ms"]) >= {"capture", "pose", "total"}
    assert "pose" in res.output or "capture" in res.output  # the timing table
    # the body model and the subject's measured size against it, over the table (rich wraps its title)
    size = re.search(r"body M04 at (\d\.\d\d) of its size", " ".join(res.output.split()))
    assert size and 0.8 < float(size.group(1)) < 1.2, res.output
    cap = cv2.VideoCapture(str(out / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == scene.n_frames


def test_track_accuracy_is_plausible(tracked, scene):
    from treemocap.evaluate import evaluate_scene

    m = evaluate_scene(scene, tracked[1] / "poses.jsonl")
    assert m.mpjpe_mm < 400  # a tiny tree and another body: generous, catches garbage
    assert m.pa_mpjpe_mm < 250
    assert m.error_2d_px < 25


def test_bvh_reads_back_with_an_independent_parser(tracked):
    import bvhio


    out = tracked[1]
    lines = [json.loads(l) for l in (out / "poses.jsonl").read_text().splitlines()]
    root = bvhio.readAsHierarchy(str(out / "poses.bvh"))
    last = max(i for i, l in enumerate(lines) if l["joints_3d"])
    root.loadPose(last)
    world = {j.Name: np.array(j.PositionWorld) for j, _, _ in root.layout()}
    rec = lines[last]
    assert np.allclose(world["Hips"], rec["joints_3d"]["pelvis"], atol=2e-3)
    assert np.allclose(world["LeftForeArm"], rec["joints_3d"]["left_elbow"], atol=2e-3)
    assert np.allclose(world["RightFoot"], rec["joints_3d"]["right_ankle"], atol=2e-3)


def _fail(args):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    return res.output


def test_bad_inputs_exit_2(scene, tmp_path, tiny_mocap):
    base = ["--out", str(tmp_path / "p.jsonl"), "--mocap", str(tiny_mocap), "--body", "M04"]
    assert "not found" in _fail(["track", str(tmp_path / "missing.mp4"), "--background", str(scene.background), *base])
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video")
    assert "bad.mp4" in _fail(["track", str(bad), "--background", str(scene.background), *base])
    cam = json.loads((scene.path / "camera.json").read_text())
    del cam["fx"]
    (tmp_path / "cam.json").write_text(json.dumps(cam))
    assert "'fx'" in _fail(["track", str(scene.video), "--background", str(scene.background),
                            "--camera", str(tmp_path / "cam.json"), *base])
    big = tmp_path / "bg.png"
    cv2.imwrite(str(big), np.zeros((100, 100, 3), np.uint8))
    assert "background" in _fail(["track", str(scene.video), "--background", str(big), *base])
    assert "--subject" in _fail(["track", str(scene.video), "--background", str(scene.background),
                                 "--out", str(tmp_path / "p.jsonl"), "--subject", "tall"])
    assert "body" in _fail(["track", str(scene.video), "--background", str(scene.background),
                            "--out", str(tmp_path / "p.jsonl"), "--body", "X99"]).lower()
    assert "distance" in _fail(["track", str(scene.video), "--background", str(scene.background),
                                *base, "--distance", "chamfer"])
    assert "--refine" in _fail(["track", str(scene.video), "--background", str(scene.background),
                                *base, "--refine", "-1"])
    assert "--shadow" in _fail(["track", str(scene.video), "--background", str(scene.background),
                                *base, "--shadow", "1.5"])
    assert "--lean" in _fail(["track", str(scene.video), "--background", str(scene.background),
                              *base, "--lean", "1.5"])


def test_track_lean_sets_the_share_of_lean_reported(scene, tmp_path, monkeypatch):
    from treemocap import pipeline

    jobs = []

    def run_track(job, **kw):
        jobs.append(job)
        raise KeyboardInterrupt  # stop there: the job is what is checked

    monkeypatch.setattr(pipeline, "run_track", run_track)
    for extra, want in (([], 0.5), (["--lean", "1"], 1.0), (["--lean", "0"], 0.0)):
        runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                            "--out", str(tmp_path / "p.jsonl"), *extra])
        assert jobs[-1].tracker.depth_lean_kept == want


def test_track_without_refinement(scene, tmp_path, tiny_mocap):
    out = tmp_path / "p.jsonl"
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                              "--camera", str(scene.path / "camera.json"), "--body", "M04", "--out", str(out),
                              "--mocap", str(tiny_mocap), "--refine", "0", "--max-frames", "6"])
    assert res.exit_code == 0, res.output
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert [r["frame"] for r in lines] == list(range(6))
    assert all(r["joints_3d"] for r in lines[1:])


def test_track_live_reports_every_frame_as_the_delayed_default_does(scene, tracked, tmp_path, tiny_mocap):
    from treemocap.evaluate import evaluate_scene

    out = tmp_path / "live.jsonl"
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                              "--camera", str(scene.path / "camera.json"), "--body", "M04", "--out", str(out),
                              "--mocap", str(tiny_mocap), "--lag", "0"])
    assert res.exit_code == 0, res.output
    live = [json.loads(l) for l in out.read_text().splitlines()]
    assert [l["frame"] for l in live] == list(range(scene.n_frames))
    lagged = [json.loads(l) for l in (tracked[1] / "poses.jsonl").read_text().splitlines()]
    assert [a["joints_3d"] is None for a in live] == [b["joints_3d"] is None for b in lagged]
    assert any(a["joints_3d"] != b["joints_3d"] for a, b in zip(live, lagged))
    m = evaluate_scene(scene, out)
    assert m.mpjpe_mm < 400 and m.error_2d_px < 25
    assert "--lag" in _fail(["track", str(scene.video), "--background", str(scene.background),
                             "--out", str(tmp_path / "x.jsonl"), "--lag", "-1"])


def test_track_lag_defaults(monkeypatch, tmp_path):
    from treemocap import pipeline

    jobs = []

    def record(job, **kw):
        jobs.append(job)
        raise ValueError("recorded")

    monkeypatch.setattr(pipeline, "run_track", record)
    for extra in ([], ["--smooth", "1"]):
        runner.invoke(app, ["track", "video.mp4", "--background", "bg.png", "--out", str(tmp_path / "p.jsonl"), *extra])
    runner.invoke(app, ["track", "camera:0", "--background-frames", "5", "--out", str(tmp_path / "p.jsonl")])
    assert [j.lag_s for j in jobs] == [pipeline.FILE_LAG_S, 0.0, 0.0]
    assert "not both" in _fail(["track", "video.mp4", "--background", "bg.png", "--out", str(tmp_path / "p.jsonl"),
                                "--smooth", "1", "--lag", "0.5"])


@pytest.mark.parametrize("lag", ["0", None])
def test_lines_survive_an_injected_failure(scene, tmp_path, tiny_mocap, monkeypatch, lag):
    from treemocap import tracker

    real = tracker.Tracker.process_mask
    fail_at = 12

    def boom(self, mask, frame, time_s, unsure=None):
        if frame == fail_at:
            raise ValueError(f"frame {fail_at}: injected failure")
        return real(self, mask, frame, time_s, unsure)

    monkeypatch.setattr(tracker.Tracker, "process_mask", boom)
    out = tmp_path / "p.jsonl"
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                              "--camera", str(scene.path / "camera.json"), "--body", "M04", "--out", str(out),
                              "--mocap", str(tiny_mocap), "--bvh", str(tmp_path / "p.bvh"),
                              *(["--lag", lag] if lag else [])])
    assert res.exit_code == 2
    # by default (--lag 0.3) the 9 frames the delay held when the failure came are written too
    assert [json.loads(l)["frame"] for l in out.read_text().splitlines()] == list(range(fail_at))
    assert (tmp_path / "p.bvh").exists()


def test_silhouettes_from_a_lossy_video_track_as_the_png_masks(scene, tmp_path, tiny_mocap):
    pngs = sorted((scene.path / "masks").iterdir())
    video = tmp_path / "masks.avi"
    first = cv2.imread(str(pngs[0]))
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, first.shape[1::-1])
    for p in pngs:
        vw.write(cv2.imread(str(p)))
    vw.release()
    joints = []
    for inp in (scene.path / "masks", video):
        out = tmp_path / f"{inp.stem}.jsonl"
        res = runner.invoke(app, ["track", str(inp), "--silhouettes", "--camera", str(scene.path / "camera.json"),
                                  "--body", "M04", "--out", str(out), "--mocap", str(tiny_mocap), "--fps", "30"])
        assert res.exit_code == 0, res.output
        lines = [json.loads(l) for l in out.read_text().splitlines()]
        joints.append(np.array([list(l["joints_3d"].values()) for l in lines if l["joints_3d"]]))
    assert joints[0].shape == joints[1].shape
    # read non-zero, the video's ringing thickens the silhouette: 78 mm apart
    assert np.linalg.norm(joints[0] - joints[1], axis=2).mean() < 0.03


def test_silhouettes_input_and_person_leaving(scene, tmp_path, tiny_mocap):
    masks = tmp_path / "masks"
    shutil.copytree(scene.path / "masks", masks)
    first = sorted(masks.iterdir())[3]
    cv2.imwrite(str(first), np.zeros((240, 320), np.uint8))  # nobody in frame 3
    out = tmp_path / "s.jsonl"
    res = runner.invoke(app, ["track", str(masks), "--silhouettes", "--camera", str(scene.path / "camera.json"),
                              "--body", "M04", "--out", str(out), "--mocap", str(tiny_mocap), "--fps", "30"])
    assert res.exit_code == 0, res.output
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert lines[3]["joints_3d"] is None and lines[3]["joints_2d"] is None
    assert lines[4]["joints_3d"] is not None
    assert lines[1]["time_s"] == pytest.approx(1 / 30, abs=1e-3)


def test_score_matches_the_library_and_reads_any_truth_of_the_poses_form(tracked, scene, tmp_path):
    from treemocap.evaluate import evaluate_scene

    poses = tracked[1] / "poses.jsonl"
    want = evaluate_scene(scene, poses)
    res = runner.invoke(app, ["score", str(poses), str(scene.path), "--json"])
    assert res.exit_code == 0, res.output
    got = json.loads(res.output)
    assert got["frames"] == want.frames
    assert got["mpjpe_mm"] == pytest.approx(want.mpjpe_mm)
    assert got["pa_mpjpe_mm"] == pytest.approx(want.pa_mpjpe_mm)
    assert got["error_2d_px"] == pytest.approx(want.error_2d_px)
    # the poses scored against themselves: no error; a plain line without --json
    res = runner.invoke(app, ["score", str(poses), str(poses)])
    assert res.exit_code == 0, res.output
    assert res.output.startswith("MPJPE 0 mm (PA 0 mm")


def test_score_bad_input_names_the_file_and_line(tracked, tmp_path):
    poses = tracked[1] / "poses.jsonl"
    _fail(["score", str(poses), str(tmp_path / "missing.jsonl")])
    bad = tmp_path / "bad.jsonl"
    rec = next(json.loads(l) for l in poses.read_text().splitlines() if '"joints_3d": {' in l)
    del rec["joints_3d"]["left_knee"]
    bad.write_text(json.dumps(rec) + "\n")
    res = runner.invoke(app, ["score", str(poses), str(bad)])
    assert res.exit_code == 2 and "bad.jsonl:1: joints_3d lacks joint 'left_knee'" in res.output
    bad.write_text('{"frame": 0, "joints_3d": null}\n')
    res = runner.invoke(app, ["score", str(poses), str(bad)])
    assert res.exit_code == 2 and "no frame with a person" in res.output


def test_shadow_ratio_reaches_the_background_model(scene, tmp_path, tiny_mocap, monkeypatch):
    from treemocap import pipeline

    seen = []
    real = pipeline.BackgroundModel.from_frames

    def spy(frames, *, config):
        seen.append(config.shadow_ratio)
        return real(frames, config=config)

    monkeypatch.setattr(pipeline.BackgroundModel, "from_frames", spy)
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background), "--body", "M04",
                              "--mocap", str(tiny_mocap), "--out", str(tmp_path / "p.jsonl"), "--max-frames", "3",
                              "--shadow", "0.7"])
    assert res.exit_code == 0, res.output
    assert seen == [0.7]


def test_feet_out_of_the_picture_warns_that_the_size_is_assumed(scene, tmp_path, tiny_mocap, caplog):
    """Silhouettes running off the image's bottom edge never show the subject's height."""
    masks = tmp_path / "masks"
    masks.mkdir()
    for p in sorted((scene.path / "masks").iterdir()):
        m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        low = np.zeros_like(m)
        low[40:] = m[:-40]  # the feet go below the edge
        cv2.imwrite(str(masks / p.name), low)
    out = tmp_path / "s.jsonl"
    res = runner.invoke(app, ["track", str(masks), "--silhouettes", "--camera", str(scene.path / "camera.json"),
                              "--out", str(out), "--mocap", str(tiny_mocap)])
    assert res.exit_code == 0, res.output
    assert sum(json.loads(l)["joints_3d"] is not None for l in out.read_text().splitlines()) > 0
    assert "--subject height" in caplog.text


def test_a_background_of_another_scene_gives_no_person_and_a_warning(scene, tmp_path, tiny_mocap, caplog):
    """Against the wrong empty scene most of every frame is foreground, which no pose fits."""
    cap = cv2.VideoCapture(str(scene.background))
    ok, frame = cap.read()
    cap.release()
    assert ok
    wrong = tmp_path / "wrong.png"
    cv2.imwrite(str(wrong), 255 - frame)
    out = tmp_path / "w.jsonl"
    res = runner.invoke(app, ["track", str(scene.video), "--background", str(wrong), "--body", "M04",
                              "--camera", str(scene.path / "camera.json"), "--out", str(out), "--mocap", str(tiny_mocap)])
    assert res.exit_code == 0, res.output
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    assert len(lines) == 20 and all(l["joints_3d"] is None and l["distance"] > 0.6 for l in lines)
    assert "20 of 20 frames showed a silhouette that no pose fits" in caplog.text


def test_a_shaken_camera_tracks_as_a_still_one(scene, tracked, tmp_path, tiny_mocap):
    """The picture wandering by pixels (a camera in the hand) is moved back onto the background."""
    cap = cv2.VideoCapture(str(scene.video))
    shaken = tmp_path / "shaken"
    shaken.mkdir()
    rng = np.random.default_rng(5)
    shifts = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        d = rng.uniform(-4, 4, 2).round()  # whole pixels: the frame's content stays exact
        M = np.float32([[1, 0, d[0]], [0, 1, d[1]]])
        cv2.imwrite(str(shaken / f"{len(shifts):04d}.png"),
                    cv2.warpAffine(frame, M, frame.shape[1::-1], borderMode=cv2.BORDER_REFLECT))
        shifts.append(d)
    out = tmp_path / "shaken.jsonl"
    res = runner.invoke(app, ["track", str(shaken), "--background", str(scene.background), "--body", "M04",
                              "--camera", str(scene.path / "camera.json"), "--out", str(out), "--mocap", str(tiny_mocap),
                              "--fps", "30"])
    assert res.exit_code == 0, res.output
    still = [json.loads(l) for l in (tracked[1] / "poses.jsonl").read_text().splitlines()]
    lines = [json.loads(l) for l in out.read_text().splitlines()]
    moved = [(l, s, d) for l, s, d in zip(lines, still, shifts) if l["joints_3d"] and s["joints_3d"]]
    assert len(moved) >= 0.9 * len(lines)
    j3 = np.array([[list(l["joints_3d"].values()), list(s["joints_3d"].values())] for l, s, _ in moved])
    assert np.linalg.norm(j3[:, 0] - j3[:, 1], axis=2).mean() < 0.05
    # the 2D joints are where the shaken picture shows them
    shake = np.array([l.get("shake_px", [0.0, 0.0]) for l, _, _ in moved])
    assert np.abs(shake - np.array([d for _, _, d in moved])).mean() < 0.5
    j2 = np.array([[list(l["joints_2d"].values()), list(s["joints_2d"].values())] for l, s, _ in moved])
    assert np.abs((j2[:, 0] - j2[:, 1]).mean(axis=1) - shake).mean() < 2.0


def test_frames_are_timed_by_the_source(scene, tmp_path, tiny_mocap, monkeypatch):
    """A variable frame rate (a phone's video): each line's time_s is its frame's own."""
    from treemocap import pipeline
    from treemocap.video import ArraySource

    cap = cv2.VideoCapture(str(scene.video))
    frames = []
    while (got := cap.read())[0]:
        frames.append(got[1])
    times = np.cumsum(np.r_[0.0, np.where(np.arange(1, len(frames)) % 2, 0.02, 0.05)])
    real = pipeline.open_source
    monkeypatch.setattr(pipeline, "open_source",
                        lambda spec, **kw: ArraySource(frames, times=times) if spec == "phone" else real(spec, **kw))
    out = tmp_path / "t.jsonl"
    res = runner.invoke(app, ["track", "phone", "--background-frames", "3", "--body", "M04", "--out", str(out),
                              "--camera", str(scene.path / "camera.json"), "--mocap", str(tiny_mocap)])
    assert res.exit_code == 0, res.output
    got = [json.loads(l)["time_s"] for l in out.read_text().splitlines()]
    assert got == pytest.approx(times, abs=1e-4)


@pytest.mark.parametrize("standing", [True, False])
def test_background_frames_that_show_the_subject_standing_are_told(scene, tmp_path, tiny_mocap, monkeypatch,
                                                                   caplog, standing):
    """A subject standing in the frames taken for the background is part of it: a warning says so."""
    from treemocap import pipeline
    from treemocap.video import ArraySource

    empty, video = [], []
    for path, frames in ((scene.background, empty), (scene.video, video)):
        cap = cv2.VideoCapture(str(path))
        while (got := cap.read())[0]:
            frames.append(got[1])
    # the subject stands as in the last frame through the background frames, or they are empty
    first = [video[-1]] * len(empty) if standing else empty
    real = pipeline.open_source
    monkeypatch.setattr(pipeline, "open_source",
                        lambda spec, **kw: ArraySource(first + [video[-1]] * 12) if spec == "in" else real(spec, **kw))
    res = runner.invoke(app, ["track", "in", "--background-frames", str(len(empty)), "--body", "M04",
                              "--out", str(tmp_path / "b.jsonl"), "--camera", str(scene.path / "camera.json"),
                              "--mocap", str(tiny_mocap)])
    assert res.exit_code == 0, res.output
    assert ("must show the empty scene" in caplog.text) == standing


def test_inverted_masks_are_told(scene, tmp_path, tiny_mocap, caplog):
    masks = tmp_path / "inverted"
    masks.mkdir()
    for p in sorted((scene.path / "masks").iterdir()):
        cv2.imwrite(str(masks / p.name), 255 - cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
    out = tmp_path / "i.jsonl"
    res = runner.invoke(app, ["track", str(masks), "--silhouettes", "--camera", str(scene.path / "camera.json"),
                              "--body", "M04", "--out", str(out), "--mocap", str(tiny_mocap)])
    assert res.exit_code == 0, res.output
    assert all(json.loads(l)["joints_3d"] is None for l in out.read_text().splitlines())
    assert "do the masks mark the person non-zero and the rest 0?" in caplog.text


@pytest.mark.parametrize("source", ["empty", "input", "first"])
def test_background_frames_that_may_show_the_subject_get_the_robust_fit(scene, tmp_path, tiny_mocap, monkeypatch,
                                                                        source):
    import math

    from treemocap import background

    seen = []
    real = background.BackgroundModel.from_frames

    def spy(frames, *, config=background.BackgroundConfig()):
        seen.append(config.fit_outlier_sd)
        return real(frames, config=config)

    monkeypatch.setattr(background.BackgroundModel, "from_frames", staticmethod(spy))
    bg = {"empty": ["--background", str(scene.background)], "input": ["--background", str(scene.video)],
          "first": ["--background-frames", "5"]}[source]
    res = runner.invoke(app, ["track", str(scene.video), *bg, "--camera", str(scene.path / "camera.json"),
                              "--body", "M04", "--out", str(tmp_path / "p.jsonl"), "--mocap", str(tiny_mocap),
                              "--max-frames", "8"])
    assert res.exit_code == 0, res.output
    assert seen == [math.inf if source == "empty" else background.ROBUST_OUTLIER_SD]


def test_the_background_takes_in_a_changing_light(scene, tmp_path, tiny_mocap):
    """A warm light coming up over the left of the room: a frozen background loses the person in
    it, one that learns away from the person (--adapt) keeps up."""
    cap = cv2.VideoCapture(str(scene.video))
    frames = []
    while (got := cap.read())[0]:
        frames.append(got[1])
    frames = (frames + frames[::-1]) * 3  # the person moving to and fro for 120 frames
    lit = tmp_path / "lit"
    lit.mkdir()
    x = np.arange(frames[0].shape[1])[None, :, None]
    for i, f in enumerate(frames):
        gain = 1 + (x < 0.4 * f.shape[1]) * (i / len(frames)) * np.array([-0.3, 0.0, 0.5])  # B, G, R
        cv2.imwrite(str(lit / f"{i:04d}.png"), np.clip(f * gain, 0, 255).astype(np.uint8))
    tracked = {}
    for adapt in ("0", "0.1"):
        out = tmp_path / f"lit{adapt}.jsonl"
        res = runner.invoke(app, ["track", str(lit), "--background", str(scene.background), "--body", "M04",
                                  "--camera", str(scene.path / "camera.json"), "--out", str(out), "--fps", "30",
                                  "--mocap", str(tiny_mocap), "--adapt", adapt])
        assert res.exit_code == 0, res.output
        tracked[adapt] = [json.loads(l)["joints_3d"] is not None for l in out.read_text().splitlines()]
    assert sum(tracked["0"]) < 0.5 * len(frames)  # 24 of 120 when written
    assert sum(tracked["0.1"]) >= 0.9 * len(frames)  # 116


def test_a_larger_distractor_does_not_take_the_track(scene, tracked, tmp_path, tiny_mocap, monkeypatch):
    """A lamp's light larger than the person coming on beside them: the person stays tracked."""
    from treemocap import background

    cap = cv2.VideoCapture(str(scene.video))
    lit = tmp_path / "lamp"
    lit.mkdir()
    n = 0
    while (got := cap.read())[0]:
        f = got[1]
        if n >= 5:
            f[10:130, 225:320] = (60, 170, 240)  # B, G, R: a warm patch on the wall, from frame 5
        cv2.imwrite(str(lit / f"{n:04d}.png"), f)
        n += 1
    still = [json.loads(l) for l in (tracked[1] / "poses.jsonl").read_text().splitlines()]

    def run(name):
        out = tmp_path / f"{name}.jsonl"
        res = runner.invoke(app, ["track", str(lit), "--background", str(scene.background), "--body", "M04",
                                  "--camera", str(scene.path / "camera.json"), "--out", str(out), "--fps", "30",
                                  "--mocap", str(tiny_mocap)])
        assert res.exit_code == 0, res.output
        lines = [json.loads(l) for l in out.read_text().splitlines()]
        return [np.linalg.norm(np.array(list(l["joints_3d"].values())) - list(s["joints_3d"].values()), axis=1).mean()
                if l["joints_3d"] and s["joints_3d"] else np.inf for l, s in zip(lines, still)]

    assert max(run("prefer")) < 0.03  # tracked as without the lamp (0.000 m when written)
    monkeypatch.setattr(background, "PREFER_SHARE", np.inf)  # the largest component, as before
    assert sum(np.isinf(run("largest"))) >= 10  # no pose fits the lamp's light: 15 frames lost


def test_camera_auto_fits_a_pitched_camera(tmp_path, tiny_mocap):
    from treemocap.camera import Camera, pitched_camera
    from treemocap.evaluate import evaluate_scene
    from treemocap.synth import SynthConfig, synthesize

    truth = pitched_camera(320, 240, height_m=1.7, pitch_deg=14.0, distance_m=3.0)
    scene = synthesize(tmp_path / "scene", motion="arm_swing",
                       config=SynthConfig(width=320, height=240, body="W06", frames=(0, 24), seed=4,
                                          background_frames=8, camera=truth))
    body = ["--mocap", str(tiny_mocap), "--subject", "height=1.55"]
    runs, said = {}, {}
    for name, extra in (("auto", ["--camera", "auto", "--camera-height", "1.7",
                                  "--save-camera", str(tmp_path / "fitted.json")]), ("default", [])):
        out = tmp_path / f"{name}.jsonl"
        res = runner.invoke(app, ["track", str(scene.video), "--background", str(scene.background),
                                  "--out", str(out), *body, *extra])
        assert res.exit_code == 0, res.output
        runs[name], said[name] = evaluate_scene(scene, out), " ".join(res.output.split())
    assert "camera fitted: 1.70 m high" in said["auto"] and "camera fitted" not in said["default"]
    fitted = Camera.load(tmp_path / "fitted.json")
    assert math.degrees(math.asin(-fitted.R[2][1])) == pytest.approx(14.0, abs=1.0)
    assert fitted.center[1] == pytest.approx(1.7)
    assert runs["auto"].mpjpe_mm < 0.5 * runs["default"].mpjpe_mm, runs
    assert runs["auto"].mpjpe_mm < 400
    # `calibrate` fits the same camera without tracking
    res = runner.invoke(app, ["calibrate", str(scene.video), "--background", str(scene.background),
                              "--subject", "height=1.55", "--camera-height", "1.7", "--out", str(tmp_path / "cal.json")])
    assert res.exit_code == 0, res.output
    assert "camera fitted: 1.70 m high" in " ".join(res.output.split())
    assert Camera.load(tmp_path / "cal.json").to_dict() == fitted.to_dict()


def test_camera_auto_bad_inputs_exit_2(scene, tmp_path, tiny_mocap):
    base = [str(scene.video), "--background", str(scene.background), "--out", str(tmp_path / "p.jsonl"),
            "--mocap", str(tiny_mocap)]
    assert "not both" in _fail(["track", *base, "--camera", "auto", "--subject", "auto"])
    assert "--camera-height" in _fail(["track", *base, "--camera-height", "1.2"])
    assert "--camera-height" in _fail(["track", *base, "--camera", "auto", "--camera-height", "12"])
    assert "--hfov" in _fail(["track", *base, "--hfov", "5"])
    for command in ("track", "calibrate"):
        assert "--background-frames" in _fail([command, str(scene.video), "--background-frames", "0",
                                               "--out", str(tmp_path / "x.json")])
    cut = tmp_path / "cut"
    cut.mkdir()
    for i in range(6):  # a subject whose legs run off the picture's bottom edge
        m = np.zeros((240, 320), np.uint8)
        m[80:, 150:170] = 255
        cv2.imwrite(str(cut / f"{i:04d}.png"), m)
    said = _fail(["track", str(cut), "--silhouettes", "--camera", "auto", "--out", str(tmp_path / "c.jsonl"),
                  "--mocap", str(tiny_mocap)])
    assert "whole and upright" in said and "--camera camera.json" in said
