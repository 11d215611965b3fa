"""The ninja game: GameState rules, pose sources, headless runs from a replayed pose file."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from treemocap.body import build_skeleton
from treemocap.cli import app
from treemocap.game import (STANDING_JOINTS, GameConfig, GameState, ReplaySource, iterator_source,
                            joints_to_screen, run_game, tracker_source)
from treemocap.gestures import write_poses_jsonl
from treemocap.motions import scripted_with_events
from treemocap.skeleton import contract_joints, joint_positions

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

FPS = 30.0
#: Every attack high, the first 1 s after the transformation, 1.5 s of warning.
HIGH_ONLY = dict(first_attack_s=1.0, warning_s=1.5, attack_interval_s=(30.0, 30.0))


class HighAttacks(np.random.Generator):
    """An rng whose draws always pick a high attack."""

    def __init__(self) -> None:
        super().__init__(np.random.PCG64(0))

    def random(self, *args, **kwargs):
        return 0.0


def transformed(config: GameConfig) -> GameState:
    s = GameState(config, rng=HighAttacks())
    assert s.step(0.1, ["transform"]) == ["transformed"]
    return s


def run_until(state: GameState, t: float, *, dt: float = 1 / 60, at: dict | None = None) -> list[str]:
    events = []
    while state.time < t - 1e-9:
        g = [name for when, name in (at or {}).items() if state.time <= when < state.time + dt]
        events += state.step(dt, g)
    return events


def test_no_attacks_before_the_transformation():
    s = GameState(GameConfig(**HIGH_ONLY))
    assert run_until(s, 10.0, at={2.0: "swing_right_arm", 3.0: "crouch"}) == []
    assert s.phase == "human" and s.player_health == s.config.health


def test_high_attack_hits_unless_crouched():
    hit = transformed(GameConfig(**HIGH_ONLY))
    events = run_until(hit, 4.0)
    assert events == ["warning:high", "hit:high"]
    assert hit.player_health == hit.config.health - hit.config.attack_damage

    dodge = transformed(GameConfig(**HIGH_ONLY))
    events = run_until(dodge, 4.0, at={2.0: "crouch"})  # inside the warning (1.1 .. 2.6 s)
    assert events == ["warning:high", "dodged:high"]
    assert dodge.player_health == dodge.config.health and dodge.score == dodge.config.dodge_score


def test_the_wrong_dodge_does_not_help():
    s = transformed(GameConfig(**HIGH_ONLY))
    assert run_until(s, 4.0, at={2.0: "side_step"}) == ["warning:high", "hit:high"]


def test_spells_damage_and_win():
    c = GameConfig(attack_interval_s=(50.0, 50.0), first_attack_s=50.0)
    s = transformed(c)
    casts = {1.0 + 0.5 * k: ("swing_right_arm" if k % 2 else "raise_lower_arms") for k in range(12)}
    events = run_until(s, 10.0, at=casts)
    assert events.count("cast:fire_ring") + events.count("cast:lightning") >= 6
    assert s.phase == "won" and s.opponent_health == 0 and events[-1] == "won"
    assert s.score >= c.health
    assert s.step(1.0, ["swing_right_arm"]) == []  # game over: nothing happens


def test_lose_after_enough_hits():
    c = GameConfig(first_attack_s=0.5, warning_s=0.5, attack_interval_s=(0.5, 0.5), attack_damage=40)
    s = transformed(c)
    events = run_until(s, 10.0)
    assert s.phase == "lost" and events[-1] == "lost" and s.hits_taken == 3


def test_step_checks_input():
    s = GameState()
    with pytest.raises(ValueError, match="unknown gesture"):
        s.step(0.1, ["jump"])
    with pytest.raises(ValueError, match="dt"):
        s.step(-1.0)
    with pytest.raises(ValueError, match="attack_interval_s"):
        GameConfig(attack_interval_s=(3.0, 1.0))


def test_mirror_projection():
    pts = joints_to_screen(STANDING_JOINTS, col=100.0, x0=0.0, scale=100.0, ground=500.0)
    left_wrist, right_wrist, head = pts[5], pts[8], pts[2]
    assert left_wrist[0] < 100.0 < right_wrist[0]  # the subject's left on the screen's left
    assert head[1] == pytest.approx(500.0 - 143.0)


def scripted_pose_file(path, parts, skeleton) -> list[tuple[str, float, float]]:
    """Write a POSES.jsonl of scripted motions played one after the other."""
    chunks, events, t = [], [], 0.0
    for name in parts:
        poses, ev = scripted_with_events(name, skeleton, fps=FPS)
        j = contract_joints(joint_positions(skeleton, poses))
        chunks.append(j)
        events += [(n, a + t, b + t) for n, a, b in ev]
        t += len(j) / FPS
    write_poses_jsonl(path, np.concatenate(chunks), fps=FPS)
    return events


@pytest.fixture(scope="module")
def skeleton():
    return build_skeleton(1.7, group="men")


def test_replay_releases_frames_at_their_time_stamps(tmp_path):
    write_poses_jsonl(tmp_path / "p.jsonl", np.repeat(STANDING_JOINTS[None], 10, 0), fps=10.0)
    src = ReplaySource(tmp_path / "p.jsonl")
    assert [s.frame for s in src.poll(0.0)] == [0]
    got = src.poll(0.45)
    assert [s.frame for s in got] == [1, 2, 3, 4] and got[-1].fps == pytest.approx(10.0)
    assert not src.finished
    src.poll(5.0)
    assert src.finished


def test_threaded_source_never_blocks_the_loop():
    def slow():
        for i in range(5):
            time.sleep(0.05)
            yield i, i / 20, STANDING_JOINTS

    src = iterator_source(slow())
    t0 = time.monotonic()
    assert src.poll(0.0) == []
    assert time.monotonic() - t0 < 0.02
    got = []
    while not src.finished and time.monotonic() - t0 < 5.0:
        got += src.poll(0.0)
        time.sleep(0.01)
    assert [s.frame for s in got] == list(range(5))
    src.close()


def test_threaded_source_hands_over_errors():
    def broken():
        yield 0, 0.0, STANDING_JOINTS
        raise ValueError("camera unplugged")

    src = iterator_source(broken())
    src._thread.join(2.0)
    assert len(src.poll(0.0)) == 1
    with pytest.raises(ValueError, match="camera unplugged"):
        src.poll(0.0)


def test_tracker_source_missing_module_is_clear(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pipeline(name, globals=None, locals=None, fromlist=(), level=0):
        if name.endswith("pipeline") or (level and fromlist and "run_track" in fromlist):
            raise ImportError("No module named 'treemocap.pipeline'")
        return real_import(name, globals, locals, fromlist, level)

    monkeypatch.setattr(builtins, "__import__", no_pipeline)
    with pytest.raises(RuntimeError, match="needs the tracker"):
        tracker_source("camera:0")


def test_headless_run_avoids_a_high_attack_by_crouching(tmp_path, skeleton):
    path = tmp_path / "poses.jsonl"
    events = scripted_pose_file(path, ["transform", "idle", "crouch", "idle"], skeleton)
    t_transform = events[0][2]
    crouch_start = next(a for n, a, _ in events if n == "crouch")
    # the warning starts just before the crouch and lasts past it
    config = GameConfig(first_attack_s=crouch_start - t_transform, warning_s=1.8,
                        attack_interval_s=(30.0, 30.0))
    result = run_game(ReplaySource(path), realtime=False, config=config, rng=HighAttacks(),
                      frames=int(60 * (crouch_start + 3)), screenshot=tmp_path / "shot.png")
    names = [e for _, e in result.events]
    assert names[:3] == ["transformed", "warning:high", "dodged:high"]
    assert result.state.player_health == config.health
    assert [g.gesture for g in result.gestures] == ["transform", "crouch"]
    assert result.frames == int(60 * (crouch_start + 3))
    assert (tmp_path / "shot.png").stat().st_size > 1000


def test_cli_game_replay_headless(tmp_path, skeleton):
    path = tmp_path / "poses.jsonl"
    scripted_pose_file(path, ["transform", "swing_right_arm"], skeleton)
    shot = tmp_path / "game.png"
    r = CliRunner().invoke(app, ["game", "--poses", str(path), "--frames", "300", "--screenshot", str(shot)])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("fight:") and "300 frames" in r.stdout
    assert shot.stat().st_size > 1000


def test_cli_game_needs_an_input():
    r = CliRunner().invoke(app, ["game"])
    assert r.exit_code == 2 and "--keyboard" in r.stderr


def test_cli_game_passes_the_camera_and_subject_to_the_tracker(monkeypatch):
    import treemocap.game as game_mod

    seen = {}

    def fake_source(input, **kw):
        seen.update(kw, input=input)
        raise RuntimeError("no camera here")

    monkeypatch.setattr(game_mod, "tracker_source", fake_source)
    r = CliRunner().invoke(app, ["game", "camera:0", "--camera", "auto", "--camera-height", "1.3",
                                 "--subject", "height=1.62"])
    assert r.exit_code == 2 and "no camera here" in r.stderr
    assert seen["input"] == "camera:0" and seen["camera_auto"] and seen["camera"] is None
    assert seen["camera_height_m"] == 1.3 and seen["subject"] == "height=1.62" and seen["background_frames"] == 30
