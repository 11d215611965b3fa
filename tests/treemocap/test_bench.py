import json
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from treemocap import bench
from treemocap.bench import (FIG4_LOST_M, FIG4_SUCCESS_M, README_END, README_START, BenchScene,
                             arm_errors, classify_arm_run, figure4_runs, image_arm_errors, prepare_scene,
                             update_readme)
from treemocap.mocap import HELD_OUT_CLIPS
from treemocap.pipeline import FILE_LAG_S
from treemocap.skeleton import CONTRACT_NAMES
from treemocap.tree import TreeConfig

# --- Figure 4 classes on hand-made arm-error curves (metres) -----------------------------


def test_classify_steady_small_error_is_success():
    assert classify_arm_run(np.full(60, 0.05)) == "success"


def test_classify_exactly_ninety_percent_good_is_success():
    e = np.full(100, 0.05)
    e[:10] = 0.2  # 10 % between success and lost, early
    assert classify_arm_run(e) == "success"
    e[:11] = 0.2
    assert classify_arm_run(e) == "error"


def test_classify_moderate_error_is_error():
    assert classify_arm_run(np.full(60, 0.15)) == "error"


def test_classify_lost_at_the_end_is_fail():
    e = np.full(60, 0.05)
    e[40:] = 0.4  # the last 20 of 30 tail frames lost
    assert classify_arm_run(e) == "fail"


def test_classify_no_estimate_at_the_end_is_fail():
    e = np.full(60, 0.05)
    e[45:] = np.nan
    assert classify_arm_run(e) == "fail"


def test_classify_lost_then_recovered_is_error_not_fail():
    e = np.full(60, 0.05)
    e[5:25] = 0.5  # lost in the first half only
    assert classify_arm_run(e) == "error"


def test_classify_ignores_frames_without_truth():
    e = np.full(60, 0.05)
    e[50:] = np.nan
    has = np.ones(60, bool)
    has[50:] = False
    assert classify_arm_run(e) == "fail"
    assert classify_arm_run(e, has_truth=has) == "success"


def test_classify_thresholds_are_ordered():
    assert FIG4_SUCCESS_M < FIG4_LOST_M


@pytest.mark.parametrize("bad", [np.zeros(0), np.zeros((3, 2))])
def test_classify_rejects_bad_shapes(bad):
    with pytest.raises(ValueError, match="arm_error"):
        classify_arm_run(bad)


# --- arm errors -----------------------------------------------------------------------------


def test_arm_errors_match_a_loop_and_ignore_a_body_shift():
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(5, 15, 3))
    pred = truth + rng.normal(scale=0.05, size=truth.shape)
    got = arm_errors(pred, truth)
    p = CONTRACT_NAMES.index("pelvis")
    for f in range(5):
        d = [np.linalg.norm((pred[f, CONTRACT_NAMES.index(n)] - pred[f, p])
                            - (truth[f, CONTRACT_NAMES.index(n)] - truth[f, p])) for n in bench.ARM_JOINTS]
        assert got[f] == pytest.approx(np.mean(d))
    np.testing.assert_allclose(arm_errors(truth + [0.3, 0.0, -1.0], truth), 0.0, atol=1e-12)
    pred[2] = np.nan
    assert np.isnan(arm_errors(pred, truth)[2])


def test_image_arm_errors_are_metres_at_the_subjects_depth():
    rng = np.random.default_rng(1)
    truth = rng.uniform(50, 250, size=(4, 15, 2))
    pred = truth.copy()
    arms = [CONTRACT_NAMES.index(n) for n in bench.ARM_JOINTS]
    pred[:, arms] += [3.0, 4.0]  # 5 px off, the pelvis right
    depth = np.array([2.0, 3.0, 4.0, 5.0])
    np.testing.assert_allclose(image_arm_errors(pred, truth, depth, 250.0), 5.0 * depth / 250.0)
    # the whole figure moved: nothing wrong relative to the pelvis
    np.testing.assert_allclose(image_arm_errors(truth + [7.0, -2.0], truth, depth, 250.0), 0.0, atol=1e-12)
    pred[1] = np.nan
    assert np.isnan(image_arm_errors(pred, truth, depth, 250.0)[1])


# --- README block ---------------------------------------------------------------------------


def test_update_readme_replaces_only_the_block(tmp_path):
    readme = tmp_path / "README.md"
    before, after = "# title\n\ntext before\n\n", "\n\n## Later\nkeep me\n"
    readme.write_text(f"{before}{README_START}\nold numbers\n{README_END}{after}")
    update_readme(readme, "| new | table |")
    text = readme.read_text()
    assert text == f"{before}{README_START}\n| new | table |\n{README_END}{after}"
    update_readme(readme, "second")
    assert "| new |" not in readme.read_text() and "\nsecond\n" in readme.read_text()
    assert readme.read_text().startswith(before) and readme.read_text().endswith(after)


def test_update_readme_adds_a_results_section(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# title\nbody\n")
    update_readme(readme, "numbers")
    text = readme.read_text()
    assert text.startswith("# title\nbody\n\n## Results\n")
    assert text.index(README_START) < text.index("numbers") < text.index(README_END)
    missing = tmp_path / "new" / "README.md"
    missing.parent.mkdir()
    update_readme(missing, "x")
    assert README_START in missing.read_text()


def test_update_readme_rejects_broken_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"{README_END}\n{README_START}\n")
    with pytest.raises(ValueError, match="README.md"):
        update_readme(readme, "x")
    readme.write_text(f"{README_START}\nno end\n")
    with pytest.raises(ValueError, match="README.md"):
        update_readme(readme, "x")


# --- the suite's definition -----------------------------------------------------------------


def test_suite_uses_held_out_clips_and_other_bodies():
    names = [s.name for s in bench.SCENES]
    assert len(set(names)) == len(names)
    for s in bench.SCENES + bench.QUICK_SCENES:
        assert s.body != s.tracked_body
        if s.clip is not None:
            assert s.clip in HELD_OUT_CLIPS
    golf = next(s for s in bench.SCENES if s.clip == "64_08")
    assert abs(golf.yaw) == 90
    hides = [s.hide for s in bench.SCENES if s.hide]
    assert hides and all(b - a == 10 for a, b in hides)
    assert {"arm_swing", "point_right", "turn_around", "crouch", "raise_lower_arms", "mixed"} <= {
        s.motion for s in bench.SCENES}
    assert {"02_02", "07_05", "08_04", "09_05"} <= {s.clip for s in bench.SCENES}  # walks and a run


def test_scene_validation():
    with pytest.raises(ValueError, match="exactly one"):
        BenchScene("x", clip="64_08", motion="crouch", body="W06")
    with pytest.raises(ValueError, match="tracked_body"):
        BenchScene("x", motion="crouch", body="M04")


def test_figure4_runs_cover_every_combination_once():
    runs = figure4_runs()
    assert len(runs) == bench.FIG4_RUNS == 24
    combos = {(r.body, r.speed, r.yaw) for r in runs}
    assert len(combos) == len(bench.FIG4_BODIES) * len(bench.FIG4_SPEEDS) * len(bench.FIG4_YAWS_DEG)
    assert len({r.seed for r in runs}) == 24
    assert all(0 <= r.start <= bench.FIG4_MAX_START for r in runs)
    assert len({r.start for r in runs}) > 3
    with pytest.raises(ValueError, match="n must be"):
        figure4_runs(0)


def test_prepare_scene_is_cached_until_the_spec_changes(tmp_path):
    spec = BenchScene("tiny", motion="crouch", body="W06", frames=(0, 3), size=(160, 120))
    first = prepare_scene(spec, tmp_path / "s")
    stamp = (tmp_path / "s" / "scene.json").stat().st_mtime_ns
    again = prepare_scene(spec, tmp_path / "s")
    assert (tmp_path / "s" / "scene.json").stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(again.joints_3d, first.joints_3d)
    changed = prepare_scene(BenchScene("tiny", motion="crouch", body="W06", frames=(0, 4), size=(160, 120)),
                            tmp_path / "s")
    assert changed.n_frames == 4


def test_cli_rejects_an_unknown_scene(tmp_path):
    from treemocap.cli import app

    r = CliRunner().invoke(app, ["bench", "--out", str(tmp_path / "r"), "--only", "nope"])
    assert r.exit_code == 2
    assert "nope" in r.output


def _scene_result(name, *, clip=None, motion=None, frames, mpjpe, lost=0.0):
    m = bench.ev.Metrics(frames=frames, found=1.0, mpjpe_mm=mpjpe, pa_mpjpe_mm=mpjpe / 2, median_mm=mpjpe,
                         error_2d_px=1.0, pck=1.0, lost=lost, front_back_ok=1.0, recovery_frames=None,
                         rel_mpjpe_mm=mpjpe - 10)
    z = np.zeros(frames)
    return bench.SceneResult(BenchScene(name, clip=clip, motion=motion, body="W01"), m, z, np.zeros((frames, 15)),
                             {}, z.astype(bool), 30.0, None)


def test_by_source_weighs_each_kind_by_its_frames():
    scenes = [_scene_result("a", clip="02_02", frames=100, mpjpe=200.0, lost=0.5),
              _scene_result("b", clip="05_03", frames=300, mpjpe=100.0),
              _scene_result("c", motion="arm_swing", frames=50, mpjpe=40.0),
              _scene_result("d", motion="crouch", frames=0, mpjpe=float("nan"))]
    (clips, n, frames, m), (scripted, n2, frames2, m2) = bench.by_source(scenes)
    assert (clips, n, frames) == ("held-out mocap clips", 2, 400)
    assert m["mpjpe_mm"] == pytest.approx(125.0) and m["rel_mpjpe_mm"] == pytest.approx(115.0)
    assert m["pa_mpjpe_mm"] == pytest.approx(62.5) and m["lost"] == pytest.approx(0.125)
    assert (scripted, n2, frames2) == ("scripted motions", 1, 50) and m2["mpjpe_mm"] == pytest.approx(40.0)
    assert bench.by_source(scenes[2:]) == [("scripted motions", 1, 50, m2)]
    result = SimpleNamespace(live=None, overall=None, other_trees=[], scenes=scenes)
    (line,) = bench._targets(result)
    assert line.startswith("by source: held-out mocap clips (2 scenes, 400 frames) MPJPE 125 mm, PA 62")
    assert "scripted motions (1 scene, 50 frames) MPJPE 40 mm" in line
    assert bench._targets(SimpleNamespace(live=None, overall=None, other_trees=[], scenes=scenes[2:])) == []


# --- end to end -----------------------------------------------------------------------------


@pytest.mark.slow
def test_quick_bench_writes_the_report(tiny_mocap, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n## Results\n\n{README_START}\nold\n{README_END}\n\nafter\n")
    stages = set()
    result = bench.run_bench(tmp_path / "report", quick=True, mocap_dir=tiny_mocap, work_dir=tmp_path / "work",
                             readme=readme, tree_config=TreeConfig(thresholds=(0.02, 0.012, 0.005)),
                             workers=1, tree_seeds=2, progress=lambda s, d, n: stages.add(s))
    out = tmp_path / "report"
    for name in ("index.html", "report.md", "results.json", "joint_error.png", "error_over_time.png",
                 "timing.png", "figure4.png"):
        assert (out / name).stat().st_size > 0, name
    assert list(out.glob("still_*_worst.jpg"))
    assert not list(out.rglob("*.mp4"))
    data = json.loads((out / "results.json").read_text())
    assert [s["scene"]["name"] for s in data["scenes"]] == [s.name for s in bench.QUICK_SCENES]
    for s in data["scenes"]:  # the tracked and the true poses through the same recognizer, paired
        g = s["gestures"]
        assert g["matched"] + g["missed"] == len(g["truth"]) and g["matched"] + g["extra"] == len(g["tracked"])
    for key in ("counts", "counts_image"):
        assert all(sum(c.values()) == bench.QUICK_FIG4_RUNS for c in result.figure4[key].values())
    assert all(" / " in r for r in bench._fig4_run_rows(result)[1][0][5:])
    _, rows = bench._fig4_rows(result)
    image_px = [float(v) for v in rows[-1][1:]]  # every run tracked: a finite error in the image
    assert rows[-1][0].endswith("px") and all(0.0 <= v < 100.0 for v in image_px)
    assert result.scenes[0].metrics.recovery_frames is not None
    assert {name for name, *_ in result.timing} == {"capture", "pose", "total"}
    text = readme.read_text()
    assert "old" not in text and "| quick_arm_swing |" in text and text.endswith(f"{README_END}\n\nafter\n")
    assert (tmp_path / "docs" / "bench_error.png").is_file()
    assert "track quick_turn" in stages and "track quick_turn --lag 0" in stages
    # the live pass: every scene again without the delay, its line beside the table's
    assert data["overall_lag_s"] == FILE_LAG_S and data["live"]["lag_s"] == 0.0
    assert data["live"]["frames"] == data["overall"]["frames"]
    assert [k["source"] for k in data["by_source"]] == ["scripted motions"]  # the quick scenes are scripted
    assert "`track --lag 0`" in text
    # the scenes again with the tree clustered from the next seed, beside the table's
    (other,) = data["other_trees"]
    assert other["tree_seed"] == 1 and other["frames"] == data["overall"]["frames"]
    assert "track quick_turn, tree seed 1" in stages and "`TreeConfig.seed` 1; the table's is 0" in text
    # the camera fit on a scene seen from 2 m, 20 degrees down: the pitch given the height; at
    # one distance the height is taken, not told
    (cal,) = data["calibration"]
    assert cal["scene"] == "quick_camera_high" and cal["given"]["pitch_deg"] == pytest.approx(20.0, abs=1.0)
    assert not cal["free"]["told"] and cal["free"]["height_m"] == pytest.approx(1.0)
    assert "## Camera fit" in (out / "report.md").read_text()
