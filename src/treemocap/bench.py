"""Benchmark suite: synthetic scenes tracked and scored into per-scene metrics, the paper's Table 1 and Figure 4, and a report.

The suite
---------
Every scene is rendered by :func:`treemocap.synth.synthesize` with a body model other than
the tracked one (``BenchScene.tracked_body``, M04 by default: one tree serves the whole
bench). Motions come from the mocap clips held out of the pose database and the trees
(``treemocap.mocap.HELD_OUT_CLIPS``) where one fits, else from the scripted motions of
:mod:`treemocap.motions`. Scripted motions are *not* unseen data: the game poses of
``motions`` are in every tree, so arm raises, crouches and the like score better than a
new motion would. Scenes are cached in ``work_dir/scenes/<name>`` and re-rendered only when
their ``BenchScene`` changes.

Figure 4
--------
The paper's robustness experiment: ``FIG4_RUNS`` arm swings (scripted ``arm_swing`` with
varied body, speed, start frame, heading and noise seed) rendered once at 320x240 and
tracked with each distance (xor, wxor, nwxor) and each dynamic model (plain = DM1,
occlusion = DM2), each run classified by :func:`classify_arm_run` on the error of the arm
joints (elbows and wrists) measured relative to the pelvis, so that a depth error of the
whole body does not count against the arm.

Convention: errors are in metres inside the library and millimetres in the report; frame
``i`` of a scene is at ``i / fps`` seconds.
"""

from __future__ import annotations

import dataclasses
import datetime
import html
import json
import logging
import math
import os
import platform
import resource
import shutil
import time
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from . import evaluate as ev
from .background import BackgroundModel
from .body import get_body
from .camera import DEFAULT_HEIGHT_M, Camera, default_camera, placed
from .pipeline import FILE_LAG_S, TrackJob, default_lag, run_track, shrink_to_track
from .skeleton import CONTRACT_NAMES
from .tracker import Tracker, TrackerConfig, arm_libraries_of
from .tree import TRACK_RESOLUTION, TreeConfig, get_tree, load_tree
from .video import iter_frames, open_source, read_background, to_bgr

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]

#: The body model whose tree tracks every scene.
TRACKED_BODY = "M04"
#: Size of the suite's videos (the paper's camera); tracking downsamples to 320x240.
SUITE_SIZE = (640, 480)
#: Every scene is seen by the default camera, scaled to the scene's size, so that all of
#: them share one tree.
BASE_CAMERA = default_camera(*SUITE_SIZE)
FPS = 30.0
#: Bump when scene rendering inputs change meaning, so cached scenes are rendered again.
SCENE_STAMP_VERSION = 1
SCENE_STAMP = "bench_scene.json"

#: Figure 4: runs, frames per run, frame rate (the paper's input rate; 40 frames = 2.7 s, at
#: least two swings at every speed) and render size. Chosen so the cached bench fits in
#: 20 minutes on 2 cores.
FIG4_RUNS = 24
FIG4_FRAMES = 40
FIG4_FPS = 15.0
FIG4_SIZE = (320, 240)
FIG4_BODIES = ("M02", "W11", "M06", "W06")
FIG4_SPEEDS = (0.8, 1.0, 1.25)
FIG4_YAWS_DEG = (-20.0, 20.0)
#: Largest start frame of a run (start poses vary from neutral to mid-swing; a start is
#: moved earlier where the motion is too short for it).
FIG4_MAX_START = 12
#: (label, distance, dynamics) tracked on every run.
FIG4_CONFIGS: tuple[tuple[str, str, str], ...] = (
    ("XOR+DM1", "xor", "plain"), ("XOR+DM2", "xor", "occlusion"),
    ("wXOR+DM1", "wxor", "plain"), ("wXOR+DM2", "wxor", "occlusion"),
    ("nwXOR+DM1", "nwxor", "plain"), ("nwXOR+DM2", "nwxor", "occlusion"),
)
#: Classes of a run: success when the arm error is under FIG4_SUCCESS_M in at least
#: FIG4_SUCCESS_FRACTION of the frames; fail when it is over FIG4_LOST_M (or there is no
#: estimate) in more than FIG4_FAIL_FRACTION of the frames of the last FIG4_TAIL of the run
#: (the arm was lost and not found again); error otherwise. Fail is tested first.
FIG4_SUCCESS_M = 0.100
FIG4_SUCCESS_FRACTION = 0.90
FIG4_LOST_M = 0.250
FIG4_FAIL_FRACTION = 0.30
FIG4_TAIL = 0.5
FIG4_CLASSES = ("success", "error", "fail")
ARM_JOINTS = ("left_elbow", "left_wrist", "right_elbow", "right_wrist")
_ARM = [CONTRACT_NAMES.index(n) for n in ARM_JOINTS]

#: Quick mode (tests, trying it out): frames per scene, Figure 4 runs and their frames.
QUICK_FRAMES = 40
#: Frames of the first scene tracked once, untimed, before the timed runs.
WARMUP_FRAMES = 5
#: The suite is tracked as ``track`` does a video (``pipeline.default_lag``), then a second
#: time live (``--lag 0``, as from a camera).
LIVE_LAG_S = 0.0
QUICK_FIG4_RUNS = 4
QUICK_FIG4_FRAMES = 24

#: A gesture from the tracked poses matches one from the true poses of the same name this
#: close in time, seconds.
GESTURE_MATCH_S = 1.0
#: README markers around the headline block.
README_START = "<!-- bench:start -->"
README_END = "<!-- bench:end -->"
DOCS_PLOT = Path("docs") / "bench_error.png"
#: Overlay stills are written at this width (JPEG quality STILL_QUALITY).
STILL_WIDTH = 320
STILL_QUALITY = 85


@dataclass(frozen=True)
class BenchScene:
    """One scene of the suite.

    Attributes
    ----------
    name : str
        Folder and table name.
    clip, motion : str or None
        Exactly one: a mocap clip id (held out of the trees) or a scripted motion name.
    body : str
        Body model rendered (never ``tracked_body``).
    frames : (int, int) or None
        Output frames ``[a, b)`` of the motion; None = all.
    yaw : float
        Extra turn from facing the camera, degrees (``SynthConfig.yaw_deg``).
    offset : (float, float)
        World (x, z) of the first root position, metres.
    hide : (int, int) or None
        Frames without the person (forced loss, for the recovery time).
    seed : int
        Colours, background photograph, noise.
    loose : float
        Loose clothes, metres off the body (``SynthConfig.loose``).
    tracked_body : str
        Body model whose tree tracks the scene.
    size : (int, int)
        Video width and height, pixels.
    about : str
        What the scene tests, for the report.
    """

    name: str
    clip: str | None = None
    motion: str | None = None
    body: str = "W06"
    frames: tuple[int, int] | None = None
    yaw: float = 0.0
    offset: tuple[float, float] = (0.0, 0.0)
    hide: tuple[int, int] | None = None
    seed: int = 0
    loose: float = 0.0
    tracked_body: str = TRACKED_BODY
    size: tuple[int, int] = SUITE_SIZE
    about: str = ""

    def __post_init__(self) -> None:
        if (self.clip is None) == (self.motion is None):
            raise ValueError(f"scene {self.name!r}: give exactly one of clip and motion")
        if self.body == self.tracked_body:
            raise ValueError(f"scene {self.name!r}: body must differ from tracked_body {self.tracked_body}")

    @property
    def source(self) -> str:
        return f"clip {self.clip} (held out)" if self.clip else f"scripted {self.motion}"


#: The suite: the paper's motions (arm swing, pointing, golf towards the camera, turning
#: around), the game's (walking sideways, crouching, both-arm raises), a long mixed
#: sequence with a forced loss, three more held-out clips, three held-out clips of a
#: subject on the move (entering at the picture's side, walking away, running across), and
#: the gestures in loose clothes.
SCENES: tuple[BenchScene, ...] = (
    BenchScene("arm_swing", motion="arm_swing", body="W06", seed=1, about="right arm swinging (Figure 4's motion)"),
    BenchScene("point_right", motion="point_right", body="M08", seed=2, about="pointing with the right arm"),
    BenchScene("golf_swing", clip="64_08", body="M02", yaw=-90.0, seed=3,
               about="golf swing towards the camera, right arm occluded"),
    BenchScene("turn_around", motion="turn_around", body="W11", seed=4,
               about="turning around on the spot (front/back)"),
    BenchScene("walk_sideways", clip="07_05", body="M05", yaw=90.0, frames=(0, 100), offset=(-1.2, 0.0),
               seed=5, about="a walk seen from the side (yaw 90)"),
    BenchScene("crouch", motion="crouch", body="M03", seed=6, about="crouching"),
    BenchScene("raise_lower_arms", motion="raise_lower_arms", body="C05", seed=7,
               about="both arms raised and lowered; a 1.40 m child tracked with the 1.70 m tree"),
    BenchScene("mixed", motion="mixed", body="W12", hide=(300, 310), seed=8,
               about="the game's gestures one after another, 10 frames hidden at 10 s"),
    BenchScene("wave", clip="113_27", body="W08", seed=9, about="waving"),
    BenchScene("dance_turn", clip="05_03", body="M06", seed=10, about="dance with a turn step and folding arms"),
    BenchScene("dribble", clip="06_02", body="M01", hide=(40, 50), seed=11,
               about="basketball dribble, 10 frames hidden at 1.3 s (the player leaves the image after 3 s)"),
    BenchScene("walk_in", clip="02_02", body="W09", yaw=120.0, offset=(-1.5, 1.1), seed=12,
               about="a walk entering at the picture's side and going away at an angle"),
    BenchScene("walk_away", clip="08_04", body="W13", yaw=-150.0, offset=(1.15, 1.7), seed=13,
               about="a slow walk away from the camera, the back turned to it"),
    BenchScene("run_across", clip="09_05", body="M05", yaw=90.0, offset=(-2.0, 0.0), seed=14,
               about="a run entering at the picture's side and across it"),
    BenchScene("loose_clothes", motion="mixed", body="W03", frames=(0, 300), loose=0.04, seed=15,
               about="the first 10 s of the game's gestures in loose clothes (shirt and trousers 4 cm off the body)"),
)

#: Two short scenes for ``quick`` (scripted, so any mocap folder will do).
QUICK_SCENES: tuple[BenchScene, ...] = (
    BenchScene("quick_arm_swing", motion="arm_swing", body="W06", frames=(0, QUICK_FRAMES), hide=(15, 25),
               seed=1, about="arm swing, 10 frames hidden"),
    BenchScene("quick_turn", motion="turn_around", body="M02", frames=(0, QUICK_FRAMES), seed=4,
               about="start of a turn around"),
)


@dataclass(frozen=True)
class CalibrationScene(BenchScene):
    """A scene seen by another camera than the suite's, for ``--camera auto``'s fit
    (``treemocap calibrate``): the suite's lens at ``camera_height_m``, pitched
    ``camera_pitch_deg`` down."""

    camera_height_m: float = DEFAULT_HEIGHT_M
    camera_pitch_deg: float = 0.0

    @property
    def camera(self) -> Camera:
        return placed(BASE_CAMERA.scaled(*self.size), self.camera_height_m, self.camera_pitch_deg)


#: The camera fit on a subject standing (the game's gestures' first seconds) before a camera
#: high up and pitched down and before a low level one, and on a walk towards the high one.
CALIBRATION_SCENES: tuple[CalibrationScene, ...] = (
    CalibrationScene("camera_high", motion="mixed", body="W07", frames=(0, 150), seed=21, camera_height_m=2.0,
                     camera_pitch_deg=20.0, about="standing before a camera 2 m high, pitched 20 degrees down"),
    CalibrationScene("camera_low", motion="mixed", body="M10", frames=(0, 150), seed=22, camera_height_m=0.6,
                     about="standing (and crouching) before a camera 0.6 m high, level"),
    CalibrationScene("camera_walk", clip="08_04", body="M06", offset=(0.0, -1.8), seed=23, camera_height_m=2.0,
                     camera_pitch_deg=20.0, about="walking towards a camera 2 m high, pitched 20 degrees down"),
)
QUICK_CALIBRATION_SCENES = (dataclasses.replace(CALIBRATION_SCENES[0], name="quick_camera_high", frames=(0, 30)),)

#: ``only`` names Figure 4 and the camera fit with these.
FIGURE4 = "figure4"
CALIBRATION = "camera"


@dataclass(frozen=True)
class Fig4Run:
    """One arm-swing run of the Figure 4 experiment (rendered at ``FIG4_SIZE``)."""

    name: str
    body: str
    speed: float
    yaw: float
    start: int
    seed: int
    frames: int = FIG4_FRAMES


def figure4_runs(n: int = FIG4_RUNS, *, frames: int = FIG4_FRAMES) -> tuple[Fig4Run, ...]:
    """The Figure 4 runs: bodies x speeds x headings, with start frames and seeds varied.

    Parameters
    ----------
    n : int
        Number of runs (the first ``n`` of the cycle of ``FIG4_BODIES`` x ``FIG4_SPEEDS`` x
        ``FIG4_YAWS_DEG``).
    frames : int
        Frames per run.
    """
    if n < 1 or frames < 2:
        raise ValueError(f"n must be >= 1 and frames >= 2, got n={n}, frames={frames}")
    runs = []
    for k in range(n):
        body = FIG4_BODIES[k % len(FIG4_BODIES)]
        speed = FIG4_SPEEDS[(k // len(FIG4_BODIES)) % len(FIG4_SPEEDS)]
        yaw = FIG4_YAWS_DEG[(k // (len(FIG4_BODIES) * len(FIG4_SPEEDS))) % len(FIG4_YAWS_DEG)]
        start = (k * 7) % (FIG4_MAX_START + 1)
        runs.append(Fig4Run(f"swing{k:02d}", body, speed, yaw, start, 100 + k, frames))
    return tuple(runs)


# --- metrics ------------------------------------------------------------------------------

def arm_errors(pred3: np.ndarray, truth3: np.ndarray) -> np.ndarray:
    """Mean error of the elbows and wrists relative to the pelvis, per frame.

    Parameters
    ----------
    pred3, truth3 : (F, 15, D) float ndarray
        World metres (D = 3; pixels for D = 2), NaN where there is no estimate / no person.

    Returns
    -------
    (F,) float64 ndarray
        Metres (pixels for D = 2); NaN where either is missing.
    """
    return ev.relative_error(pred3, truth3, _ARM)


def image_arm_errors(pred2: np.ndarray, truth2: np.ndarray, depth_m: np.ndarray, fx: float) -> np.ndarray:
    """:func:`arm_errors` in the image plane: what an overlay like the paper's Figure 4 shows.

    The elbows' and wrists' pixel errors relative to the pelvis, turned into metres at the
    subject's depth, so that they compare with the 3D thresholds.

    Parameters
    ----------
    pred2, truth2 : (F, 15, 2) float ndarray
        Pixels, NaN where there is no estimate / no person.
    depth_m : (F,) float ndarray
        Camera depth of the true pelvis, metres.
    fx : float
        Focal length of the images, pixels.

    Returns
    -------
    (F,) float64 ndarray
        Metres; NaN where either is missing.
    """
    return arm_errors(pred2, truth2) * np.asarray(depth_m, np.float64) / fx


def classify_arm_run(arm_error: np.ndarray, *, has_truth: np.ndarray | None = None) -> str:
    """Figure 4 class of a run from its per-frame arm error (see ``FIG4_*`` thresholds).

    Parameters
    ----------
    arm_error : (F,) float ndarray
        Metres, NaN where the tracker gave no estimate (counts as lost).
    has_truth : (F,) bool ndarray, optional
        Frames that count (default: all).

    Returns
    -------
    str
        "success", "error" or "fail".
    """
    e = np.asarray(arm_error, dtype=np.float64)
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"arm_error must be a non-empty (F,) array, got shape {e.shape}")
    if has_truth is not None:
        e = e[np.asarray(has_truth, bool)]
        if e.size == 0:
            raise ValueError("has_truth selects no frame")
    lost = ~(e <= FIG4_LOST_M)  # NaN counts as lost
    tail = lost[int(math.floor(e.size * (1.0 - FIG4_TAIL))):]
    if tail.mean() > FIG4_FAIL_FRACTION:
        return "fail"
    if (e < FIG4_SUCCESS_M).mean() >= FIG4_SUCCESS_FRACTION:
        return "success"
    return "error"


def _visible_truth(scene) -> tuple[np.ndarray, np.ndarray]:
    vis = scene.visible[:, None, None]
    return np.where(vis, scene.joints_3d, np.nan), np.where(vis, scene.joints_2d, np.nan)


# --- results ------------------------------------------------------------------------------

@dataclass
class SceneResult:
    """One tracked suite scene.

    Attributes
    ----------
    scene : BenchScene
    metrics : treemocap.evaluate.Metrics
    frame_error_m : (F,) float ndarray
        Mean joint error per frame, metres (NaN without truth or estimate).
    joint_error_m : (F, 15) float ndarray
        Per joint, metres.
    ms : dict of str to (F,) float ndarray
        Per-frame "capture", "pose" and "total" times, milliseconds (NaN in frames without
        a person, which are not timed in the tables).
    hidden : (F,) bool ndarray
    fps : float
    poses : Path
        The tracked POSES.jsonl.
    stills : dict of str to str
        "best" / "worst" -> overlay JPEG file name in the report folder.
    gestures : dict
        :func:`compare_gestures` of the true and the tracked poses.
    """

    scene: BenchScene
    metrics: ev.Metrics
    frame_error_m: np.ndarray
    joint_error_m: np.ndarray
    ms: dict
    hidden: np.ndarray
    fps: float
    poses: Path
    stills: dict = field(default_factory=dict)
    gestures: dict = field(default_factory=dict)


@dataclass
class BenchResult:
    """Everything the report shows.

    Attributes
    ----------
    scenes : list of SceneResult
    overall : Metrics or None
        Over the frames of all scenes together.
    timing : list of (name, min, max, avg)
        Milliseconds per frame over all scenes (the paper's Table 1).
    figure4 : dict
        ``{"counts": {config: {class: n}}, "counts_image": the same in the image plane,
        "runs": [{run fields, config: class}], "frames": n}``; empty when not run.
    peak_memory_mb : float
        Largest resident set of this process, and separately of the Figure 4 workers.
    machine : dict
    wall_s : dict of str to float
        Seconds spent on "tree", "scenes", "track", "figure4", "report" and "total".
    quick : bool
    tree_info : dict
        Per tracked body: the tree's pose and node counts, build seconds and file name.
    live : Metrics or None
        Like ``overall``, tracked live (``track --lag 0``).
    calibration : list of dict
        Per :data:`CALIBRATION_SCENES` scene: its camera and the fits given its height and
        without (:func:`run_calibration`); empty when not run.
    other_trees : list of (int, Metrics)
        Like ``overall``, tracked with the tree built from each further ``TreeConfig.seed``.
    tree_seed : int
        The seed of the tree ``overall`` was tracked with.
    """

    scenes: list
    overall: ev.Metrics | None
    timing: list
    figure4: dict
    peak_memory_mb: dict
    machine: dict
    wall_s: dict
    quick: bool = False
    tree_info: dict = field(default_factory=dict)
    live: ev.Metrics | None = None
    calibration: list = field(default_factory=list)
    other_trees: list = field(default_factory=list)
    tree_seed: int = 0


def machine_info() -> dict:
    """Platform, CPU model (from /proc/cpuinfo), core count and the date."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "python": platform.python_version(), "cpu": cpu,
            "cores": os.cpu_count(), "date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M")}


def _peak_mb() -> float:
    """This process's largest resident set, MB (``ru_maxrss``, kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _own_peak_mb() -> float:
    """Largest resident set of this process's own memory (VmHWM: unlike ``ru_maxrss`` it
    does not count the parent's memory before a spawned worker's exec), MB."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return _peak_mb()


# --- scenes -------------------------------------------------------------------------------

def _stamp(spec) -> dict:
    from .synth import SCENE_VERSION

    return json.loads(json.dumps({"version": SCENE_STAMP_VERSION, "synth": SCENE_VERSION,
                                  "kind": type(spec).__name__, "spec": asdict(spec)}))


def prepare_scene(spec: BenchScene | Fig4Run, folder: str | Path, *, mocap_dir: str | Path | None = None,
                  progress: Callable[[int, int], None] | None = None):
    """The rendered scene of ``spec`` in ``folder``, rendered only when missing or stale.

    Returns
    -------
    treemocap.synth.Scene
    """
    from . import motions
    from .synth import SCENE_FILE, SynthConfig, load_scene, synthesize

    folder = Path(folder)
    stamp_path = folder / SCENE_STAMP
    want = _stamp(spec)
    if (folder / SCENE_FILE).is_file() and stamp_path.is_file():
        try:
            if json.loads(stamp_path.read_text()) == want:
                return load_scene(folder)
        except (ValueError, OSError) as e:
            log.warning("re-rendering %s: %s", folder, e)
    stamp_path.unlink(missing_ok=True)
    if isinstance(spec, Fig4Run):
        body = get_body(spec.body)
        poses = motions.scripted("arm_swing", body.skeleton, fps=FIG4_FPS, speed=spec.speed, seed=spec.seed)
        start = max(0, min(spec.start, len(poses) - spec.frames))
        cfg = SynthConfig(width=FIG4_SIZE[0], height=FIG4_SIZE[1], fps=FIG4_FPS, body=spec.body,
                          camera=BASE_CAMERA.scaled(*FIG4_SIZE), frames=(start, start + spec.frames),
                          seed=spec.seed, yaw_deg=spec.yaw)
        scene = synthesize(folder, poses=poses, config=cfg, progress=progress)
    else:
        cfg = SynthConfig(width=spec.size[0], height=spec.size[1], fps=FPS, body=spec.body,
                          camera=spec.camera if isinstance(spec, CalibrationScene) else BASE_CAMERA.scaled(*spec.size),
                          frames=spec.frames, hide=spec.hide,
                          seed=spec.seed, yaw_deg=spec.yaw, offset=spec.offset, loose=spec.loose)
        source = {"clip": spec.clip} if spec.clip else {"motion": spec.motion}
        scene = synthesize(folder, **source, config=cfg, mocap_directory=mocap_dir, progress=progress)
    stamp_path.write_text(json.dumps(want, indent=1))
    return scene


def observed_masks(scene) -> list[tuple[np.ndarray, np.ndarray]]:
    """The background-subtracted (240, 320) bool silhouettes of a scene and their unsure pixels, as ``track`` sees them."""

    bg = BackgroundModel.from_frames(np.stack([shrink_to_track(to_bgr(b))
                                               for b in read_background(str(scene.background))]))
    src = open_source(str(scene.video))
    try:
        return [bg.segment(shrink_to_track(to_bgr(f))) for f in iter_frames(src)]
    finally:
        src.release()


# --- the suite ----------------------------------------------------------------------------

def _scene_job(spec: BenchScene, scene, out: Path, *, mocap_dir, tree_config: TreeConfig,
               max_frames: int | None = None, lag_s: float | None = None) -> TrackJob:
    """The ``track`` job of a rendered suite scene, with the scene's tracked body (``track``'s
    own ``--lag`` for a video unless ``lag_s`` is given)."""
    return TrackJob(input=str(scene.video), background=str(scene.background), out=out,
                    camera=scene.path / "camera.json", body=spec.tracked_body, mocap=mocap_dir, tree=tree_config,
                    max_frames=max_frames, lag_s=default_lag(str(scene.video)) if lag_s is None else lag_s)


def _track_scene(spec: BenchScene, scene, run_dir: Path, *, mocap_dir, tree_config: TreeConfig,
                 progress: Progress | None) -> tuple[SceneResult, list]:
    run_dir.mkdir(parents=True, exist_ok=True)
    poses = run_dir / "poses.jsonl"
    kept: list = []
    n = scene.n_frames

    def on_frame(res) -> None:
        kept.append(dataclasses.replace(res, mask=None))
        if progress:
            progress(f"track {spec.name}", len(kept), n)

    run_track(_scene_job(spec, scene, poses, mocap_dir=mocap_dir, tree_config=tree_config), on_frame=on_frame)
    metrics = ev.evaluate_scene(scene, poses)
    pred3, _ = ev.read_estimates(poses, n)
    truth3, _ = _visible_truth(scene)
    person = np.asarray(scene.visible) & ~np.asarray(scene.hidden)
    ms = {k: np.where(person[:len(kept)], [r.ms.get(k, np.nan) for r in kept], np.nan)
          for k in ("capture", "pose", "total")}
    result = SceneResult(spec, metrics, ev.per_frame_error(pred3, truth3),
                         np.linalg.norm(pred3 - truth3, axis=-1), ms, np.asarray(scene.hidden), scene.fps, poses,
                         gestures=compare_gestures(scene.path / "truth.jsonl", poses))
    return result, kept


def compare_gestures(truth_jsonl: str | Path, poses_jsonl: str | Path) -> dict:
    """The gestures the recognizer finds in the true poses and in the tracked ones, paired.

    The reference is the same recognizer run on the truth, so the comparison measures what
    tracking errors cost the game, not the recognizer's own misses.

    Returns
    -------
    dict
        ``"truth"`` and ``"tracked"``: ``[time_s, name]`` lists; ``"matched"``, ``"missed"``,
        ``"extra"``: counts (see :func:`treemocap.gestures.match_gestures`, ``GESTURE_MATCH_S``);
        ``"delay_s"``: tracked minus true time of each matched gesture.
    """
    from .gestures import detect_gestures, match_gestures, read_poses_jsonl

    ref = detect_gestures(read_poses_jsonl(truth_jsonl))
    got = detect_gestures(read_poses_jsonl(poses_jsonl))
    pairs, missed, extra = match_gestures(ref, got, tolerance_s=GESTURE_MATCH_S)
    return {"truth": [[round(e.time_s, 3), e.gesture] for e in ref],
            "tracked": [[round(e.time_s, 3), e.gesture] for e in got],
            "matched": len(pairs), "missed": len(missed), "extra": len(extra),
            "delay_s": [round(b.time_s - a.time_s, 3) for a, b in pairs]}


def _write_stills(result: SceneResult, scene, kept: list, out_dir: Path) -> None:
    """Overlay JPEGs of the scene's best and worst frames (estimate; truth joints in green)."""
    from .outputs import draw_overlay

    err = result.frame_error_m
    ok = np.flatnonzero(np.isfinite(err))
    if ok.size == 0:
        return
    picks = {"best": int(ok[np.argmin(err[ok])]), "worst": int(ok[np.argmax(err[ok])])}
    body = get_body(result.scene.tracked_body)
    by_frame = {r.frame: r for r in kept}
    src = open_source(str(scene.video))
    try:
        for i, frame in enumerate(iter_frames(src)):
            if i > max(picks.values()):
                break
            for kind, f in picks.items():
                if f != i or f not in by_frame:
                    continue
                img = draw_overlay(to_bgr(frame), by_frame[f], body, scene.camera)
                for p in scene.joints_2d[f]:
                    if np.all(np.isfinite(p)):
                        cv2.circle(img, (int(round(p[0])), int(round(p[1]))), 4, (0, 200, 0), 1, cv2.LINE_AA)
                cv2.putText(img, f"{kind}: frame {f}, {err[f] * 1e3:.0f} mm", (8, 22),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
                h = round(img.shape[0] * STILL_WIDTH / img.shape[1])
                img = cv2.resize(img, (STILL_WIDTH, h), interpolation=cv2.INTER_AREA)
                name = f"still_{result.scene.name}_{kind}.jpg"
                cv2.imwrite(str(out_dir / name), img, [cv2.IMWRITE_JPEG_QUALITY, STILL_QUALITY])
                result.stills[kind] = name
    finally:
        src.release()


# --- Figure 4 -----------------------------------------------------------------------------

def _figure4_task(tree_path: str, scene_dirs: list[str], configs: tuple, tracker_kwargs: dict
                  ) -> tuple[list[dict], float]:
    """Track rendered Figure 4 scenes with every configuration (runs in a worker process)."""
    from .synth import load_scene

    tree = load_tree(tree_path)
    libraries = arm_libraries_of(tree)  # one tree for every run: its arm library once
    out = []
    for d in scene_dirs:
        scene = load_scene(d)
        masks = observed_masks(scene)
        truth3, truth2 = _visible_truth(scene)
        has_truth = np.all(np.isfinite(truth3), axis=(1, 2))
        depth = scene.camera.world_to_camera(truth3[:, CONTRACT_NAMES.index("pelvis")])[:, 2]
        for label, distance, dynamics in configs:
            tracker = Tracker(tree, scene.camera, TrackerConfig(distance=distance, dynamics=dynamics,
                                                                **tracker_kwargs), arm_libraries=libraries)
            pred = np.full_like(truth3, np.nan)
            pred2 = np.full_like(truth2, np.nan)
            for i, (m, unsure) in enumerate(masks):
                r = tracker.process_mask(m, i, i / scene.fps, unsure)
                if r.joints_3d is not None:
                    pred[i], pred2[i] = r.joints_3d, r.joints_2d
            err = arm_errors(pred, truth3)[has_truth]
            err2 = np.linalg.norm(pred2[:, _ARM] - truth2[:, _ARM], axis=-1).mean(-1)[has_truth]
            err_img = image_arm_errors(pred2, truth2, depth, scene.camera.fx)[has_truth]
            out.append({"scene": d, "config": label, "class": classify_arm_run(err),
                        "class_image": classify_arm_run(err_img),
                        "arm_error_mm": 1e3 * _finite_mean(err), "arm_error_image_mm": 1e3 * _finite_mean(err_img),
                        "arm_error_px": _finite_mean(err2)})
    return out, _own_peak_mb()


def _finite_mean(x: np.ndarray) -> float:
    """Mean of the finite values, NaN when there are none (no warning)."""
    return float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")


def run_figure4(runs: tuple[Fig4Run, ...], tree_path: str | Path, work_dir: str | Path, *,
                workers: int = 2, progress: Progress | None = None) -> dict:
    """Render (cached) and track the Figure 4 runs with every ``FIG4_CONFIGS`` entry.

    Parameters
    ----------
    runs : tuple of Fig4Run
    tree_path : str or Path
        The tree file (its camera must be ``BASE_CAMERA`` up to scale).
    work_dir : str or Path
        Scenes go to ``work_dir/<run name>``.
    workers : int
        Worker processes (1 = track in this process).

    Returns
    -------
    dict
        ``{"counts": {label: {class: n}}, "counts_image": {label: {class: n}}, "runs": [...],
        "frames": F, "fps": fps, "configs": [...], "worker_peak_mb": MB}`` (the peak is 0 when
        tracked in this process); ``counts_image`` classes :func:`image_arm_errors`.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    work_dir = Path(work_dir)
    dirs = []
    for k, run in enumerate(runs):
        prepare_scene(run, work_dir / run.name)
        dirs.append(str(work_dir / run.name))
        if progress:
            progress("figure 4 scenes", k + 1, len(runs))
    chunk = max(1, math.ceil(len(dirs) / (4 * workers)))
    chunks = [dirs[i:i + chunk] for i in range(0, len(dirs), chunk)]
    rows: list[dict] = []
    peak = 0.0
    done = 0
    if progress:
        progress("figure 4 tracking", 0, len(dirs))
    if workers == 1:
        results = (_figure4_task(str(tree_path), c, FIG4_CONFIGS, {}) for c in chunks)
        for part, _ in results:
            rows += part
            done += len(part) // len(FIG4_CONFIGS)
            if progress:
                progress("figure 4 tracking", done, len(dirs))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(_figure4_task, str(tree_path), c, FIG4_CONFIGS, {}) for c in chunks]
            for fut in futures:
                part, mb = fut.result()
                peak = max(peak, mb)
                rows += part
                done += len(part) // len(FIG4_CONFIGS)
                if progress:
                    progress("figure 4 tracking", done, len(dirs))
    by_dir = {str(work_dir / r.name): r for r in runs}
    table = []
    for d in dirs:
        run = by_dir[d]
        entry = {**asdict(run)}
        for r in rows:
            if r["scene"] == d:
                entry[r["config"]] = r["class"]
                entry[r["config"] + " image"] = r["class_image"]
                entry[r["config"] + " arm mm"] = round(r["arm_error_mm"], 1)
                entry[r["config"] + " image mm"] = round(r["arm_error_image_mm"], 1)
                entry[r["config"] + " arm px"] = round(r["arm_error_px"], 1)
        table.append(entry)
    counts, image = ({label: {c: sum(e[label + suffix] == c for e in table) for c in FIG4_CLASSES}
                      for label, _, _ in FIG4_CONFIGS} for suffix in ("", " image"))
    return {"counts": counts, "counts_image": image, "runs": table, "frames": runs[0].frames if runs else 0,
            "fps": FIG4_FPS, "configs": [label for label, _, _ in FIG4_CONFIGS], "worker_peak_mb": peak}


# --- the whole bench ----------------------------------------------------------------------

def _select(only: tuple[str, ...] | None, scenes: tuple[BenchScene, ...]) -> tuple[tuple[BenchScene, ...], bool, bool]:
    """The scenes, whether Figure 4 runs and whether the camera fit does."""
    if only is None:
        return scenes, True, True
    names = {s.name for s in scenes}
    for n in only:
        if n not in names and n not in (FIGURE4, CALIBRATION):
            raise ValueError(f"only: unknown scene {n!r}; choose from {', '.join(sorted(names))}, "
                             f"{FIGURE4} or {CALIBRATION}")
    return tuple(s for s in scenes if s.name in only), FIGURE4 in only, CALIBRATION in only


def run_calibration(specs: tuple[CalibrationScene, ...], work: Path, *, mocap_dir=None,
                    progress: Progress | None = None) -> list[dict]:
    """``--camera auto``'s fit (``treemocap calibrate``) on each scene, given the camera's
    height and not, the subject's height given.

    Returns
    -------
    list of dict
        ``{"scene", "about", "height_m", "pitch_deg"}`` (the truth) with ``"given"`` and
        ``"free"``: ``{"height_m", "pitch_deg", "told", "frames"}`` (``told``: the frames told
        the height; else it was given or assumed).
    """
    rows = []
    for spec in specs:
        scene = prepare_scene(spec, work / "scenes" / spec.name, mocap_dir=mocap_dir,
                              progress=(lambda d, n, s=spec.name: progress(f"synth {s}", d, n)) if progress else None)
        row = {"scene": spec.name, "about": spec.about, "height_m": spec.camera_height_m,
               "pitch_deg": spec.camera_pitch_deg}
        for key, given in (("given", spec.camera_height_m), ("free", None)):
            job = TrackJob(input=str(scene.video), background=str(scene.background), out=Path(os.devnull),
                           subject=f"height={get_body(spec.body).height_m}", camera_auto=True,
                           camera_height_m=given, calibrate_only=True)
            fit = run_track(job).camera_fit
            row[key] = {"height_m": fit.height_m, "pitch_deg": fit.pitch_deg, "told": fit.height_measured,
                        "frames": fit.frames}
        rows.append(row)
    return rows


def run_bench(out_dir: str | Path, *, quick: bool = False, only: tuple[str, ...] | None = None,
              mocap_dir: str | Path | None = None, work_dir: str | Path | None = None,
              readme: str | Path | None = None, tree_config: TreeConfig = TreeConfig(),
              workers: int = 2, tree_seeds: int = 1, progress: Progress | None = None) -> BenchResult:
    """Run the benchmark suite and the Figure 4 experiment; write the report.

    Parameters
    ----------
    out_dir : str or Path
        Report folder: ``index.html``, ``report.md``, ``results.json``, plots and stills.
    quick : bool
        ``QUICK_SCENES`` and ``QUICK_FIG4_RUNS`` short Figure 4 runs instead of the full set.
    only : tuple of str, optional
        Scene names to run (``"figure4"`` for the Figure 4 experiment); default all.
    mocap_dir : str or Path, optional
        Mocap folder for the trees and the clips.
    work_dir : str or Path, optional
        Where scenes and tracked poses are kept (default ``<cache>/bench``), outside the
        report so the report stays small.
    readme : str or Path, optional
        A README.md whose block between ``README_START`` and ``README_END`` gets the
        headline table; the error plot is copied to ``DOCS_PLOT`` beside it.
    tree_config : TreeConfig
        How the tracked body's tree is built.
    workers : int
        Processes for the Figure 4 tracking (the suite itself runs in this process, so its
        timings are not shared with other work of the bench).
    tree_seeds : int
        Trees to track the suite with: the one of ``tree_config``, and as many more less one
        clustered from the seeds after its (how much the numbers owe to one tree's clusters).
    progress : callable (stage, done, total), optional
    """
    from .cache import cache_dir

    t_start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("still_*.jpg"):  # of scenes this run may not have
        old.unlink()
    work = Path(work_dir) if work_dir is not None else cache_dir() / "bench"
    scenes, with_fig4, with_calibration = _select(only, QUICK_SCENES if quick else SCENES)
    wall: dict[str, float] = {}

    t0 = time.perf_counter()
    trees = {}
    for body_id in sorted({s.tracked_body for s in scenes} | {TRACKED_BODY}):
        tree, path = get_tree(get_body(body_id), BASE_CAMERA, mocap_dir=mocap_dir, config=tree_config,
                              progress=progress)
        trees[body_id] = (path, {"poses": tree.n_poses, "nodes": [len(lv) for lv in tree.levels],
                                 "build_s": tree.info.get("build_s"), "file": path.name})
        del tree
    wall["tree"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rendered = []
    for spec in scenes:
        rendered.append(prepare_scene(spec, work / "scenes" / spec.name, mocap_dir=mocap_dir,
                                      progress=(lambda d, n, s=spec.name: progress(f"synth {s}", d, n))
                                      if progress else None))
    wall["scenes"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if rendered:
        # untimed: the first frames after an install compile the Numba kernels, which is
        # no frame's own time
        run_track(_scene_job(scenes[0], rendered[0], work / "warmup.jsonl", mocap_dir=mocap_dir,
                             tree_config=tree_config, max_frames=WARMUP_FRAMES))
    wall["warmup"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    results = []
    for spec, scene in zip(scenes, rendered):
        res, kept = _track_scene(spec, scene, work / "runs" / spec.name, mocap_dir=mocap_dir,
                                 tree_config=tree_config, progress=progress)
        _write_stills(res, scene, kept, out)
        results.append(res)
        log.info("%s: %s", spec.name, ev.metrics_line(res.metrics))
    wall["track"] = time.perf_counter() - t0
    def track_again(file: str, stage: str, **job) -> list[Path]:
        """Every scene tracked once more into ``runs/<scene>/<file>``; its POSES.jsonl files."""
        out = []
        for spec, scene in zip(scenes, rendered):
            poses = work / "runs" / spec.name / file
            tick = (lambda r, s=spec.name, n=scene.n_frames: progress(f"track {s}{stage}", r.frame + 1, n)) \
                if progress else None
            run_track(_scene_job(spec, scene, poses, mocap_dir=mocap_dir, **job), on_frame=tick)
            out.append(poses)
        return out

    t0 = time.perf_counter()
    live = track_again("poses_live.jsonl", " --lag 0", tree_config=tree_config, lag_s=LIVE_LAG_S)
    wall["track_live"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    other_trees = [(seed, _overall(track_again(f"poses_tree{seed}.jsonl", f", tree seed {seed}",
                                               tree_config=dataclasses.replace(tree_config, seed=seed)), rendered))
                   for seed in range(tree_config.seed + 1, tree_config.seed + max(tree_seeds, 1))]
    wall["other_trees"] = time.perf_counter() - t0
    peak = {"bench": _peak_mb()}

    fig4: dict = {}
    t0 = time.perf_counter()
    if with_fig4:
        runs = figure4_runs(QUICK_FIG4_RUNS, frames=QUICK_FIG4_FRAMES) if quick else figure4_runs()
        fig4 = run_figure4(runs, trees[TRACKED_BODY][0], work / "figure4", workers=workers, progress=progress)
        if fig4["worker_peak_mb"]:
            peak["figure 4 worker"] = fig4["worker_peak_mb"]
    wall["figure4"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibration = run_calibration(QUICK_CALIBRATION_SCENES if quick else CALIBRATION_SCENES, work,
                                  mocap_dir=mocap_dir, progress=progress) if with_calibration else []
    wall["camera"] = time.perf_counter() - t0

    overall = None
    timing = []
    live_metrics = None
    if results:
        overall = _overall([r.poses for r in results], rendered)
        live_metrics = _overall(live, rendered)
        from .outputs import timing_table

        timing = timing_table({k: [v for r in results for v in r.ms[k].tolist() if math.isfinite(v)]
                               for k in ("capture", "pose", "total")})
    result = BenchResult(results, overall, timing, fig4, peak, machine_info(), wall, quick,
                         {b: info for b, (_, info) in trees.items()}, live_metrics, calibration, other_trees,
                         tree_config.seed)
    t0 = time.perf_counter()
    wall["total"] = time.perf_counter() - t_start  # before the report: it goes into it
    write_report(result, out)
    wall["report"] = time.perf_counter() - t0
    if readme is not None and results:
        readme = Path(readme)
        shutil.copyfile(out / "error_over_time.png", _docs_plot(readme))
        update_readme(readme, headline_markdown(result, plot=DOCS_PLOT.as_posix()))
    return result


def _docs_plot(readme: Path) -> Path:
    p = readme.parent / DOCS_PLOT
    p.parent.mkdir(parents=True, exist_ok=True)
    return p


def _overall(poses: list, rendered: list) -> ev.Metrics:
    """Metrics of the POSES.jsonl files ``poses`` of the scenes over all their frames together
    (recovery and hidden frames per scene only)."""
    p3, t3, p2, t2 = [], [], [], []
    for path, scene in zip(poses, rendered):
        pred3, pred2 = ev.read_estimates(path, scene.n_frames)
        truth3, truth2 = _visible_truth(scene)
        # an empty frame between scenes: no acceleration across their boundary
        for acc, a in zip((p3, p2, t3, t2), (pred3, pred2, truth3, truth2)):
            acc += [a, np.full((1,) + a.shape[1:], np.nan)]
    return ev.evaluate(np.concatenate(p3), np.concatenate(t3), pred2=np.concatenate(p2), truth2=np.concatenate(t2))


# --- report -------------------------------------------------------------------------------

def _f(v, fmt: str = ".0f") -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "never" if v == float("inf") else "-"
    return format(v, fmt)


SCENE_COLUMNS = ("scene", "source", "body / tracked", "frames", "MPJPE mm", "PA-MPJPE mm", "pelvis-rel. mm", "2D px",
                 "PCK@0.5head", "lost %", "accel err mm/f²", "front/back %", "heading °", "recovery frames")
_COLUMNS_ABOUT = ("Errors over the 15 contract joints in the frames with a person: *MPJPE*, the mean distance "
                  "in world metres; *PA-MPJPE*, after the similarity (rotation, scale, shift) that best aligns "
                  "each frame's estimate to the truth; *pelvis-rel.*, with both pelvises moved to the origin "
                  "(the pose, not its place); *2D*, pixels of the input; *PCK*, joints within "
                  f"{ev.PCK_FRACTION:g} head length; *lost*, frames over {ev.LOST_M * 1e3:.0f} mm or without an "
                  "estimate; *accel err*, how far the joints' acceleration is from the truth's (jitter), mm per "
                  "frame squared; *front/back*, frames whose estimated front lies within 90 degrees of the true one; "
                  "*heading*, the median angle between the estimated and the true front, degrees; "
                  f"*recovery*, frames after a forced loss until the error is under {ev.RECOVERED_M * 1e3:.0f} mm.")
GESTURE_COLUMNS = ("scene", "from the true poses", "from the tracked poses", "matched", "missed", "extra")
_GESTURE_ABOUT = ("The game's gesture recognizer (`treemocap gestures`) run on each scene's true poses and on "
                  f"the tracked ones; a tracked gesture matches a true one of the same name within "
                  f"{GESTURE_MATCH_S:g} s. Times are when a gesture is recognised.")


def scene_rows(result: BenchResult) -> list[list[str]]:
    """The headline table: one row per scene and one for all scenes together."""
    def cells(m) -> list[str]:  # SCENE_COLUMNS from "frames" to "heading °"
        return [str(m.frames), _f(m.mpjpe_mm), _f(m.pa_mpjpe_mm), _f(m.rel_mpjpe_mm), _f(m.error_2d_px, ".1f"),
                _f(m.pck, ".2f"), _f(100 * m.lost), _f(m.accel_mm, ".1f"), _f(100 * m.front_back_ok),
                _f(m.heading_deg)]

    rows = [[r.scene.name, r.scene.source, f"{r.scene.body} / {r.scene.tracked_body}", *cells(r.metrics),
             _f(r.metrics.recovery_frames)] for r in result.scenes]
    if result.overall is not None:
        rows.append(["**all**", "", "", *cells(result.overall), ""])
    return rows


def _md_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _timing_rows(result: BenchResult) -> list[list[str]]:
    return [[name, f"{lo:.1f}", f"{hi:.1f}", f"{avg:.1f}"] for name, lo, hi, avg in result.timing]


def _fig4_rows(result: BenchResult) -> tuple[list[str], list[list[str]]]:
    f = result.figure4
    header = ["class"] + list(f["configs"])
    rows = [[f"{c} {where}"] + [str(f[key][label][c]) for label in f["configs"]]
            for key, where in (("counts", "in 3D"), ("counts_image", "in the image plane")) for c in FIG4_CLASSES]
    for key, about, fmt in (("arm mm", "arm error, mm (3D)", ".0f"),
                            ("image mm", "arm error in the image plane, mm", ".0f"),
                            ("arm px", "arm error in the image, px", ".1f")):
        rows.append([about] + [_f(float(np.nanmean([e.get(f"{label} {key}", np.nan) for e in f["runs"]])), fmt)
                               for label in f["configs"]])
    return header, rows


_CALIBRATION_ABOUT = ("`track --camera auto` (`treemocap calibrate`) on the first 4 s of scenes seen by other "
                      "cameras, the subject's height given; with the camera's height given, the pitch is fitted; "
                      "without it, the height is told by a walk nearer and further, else taken as 1 m.")
CALIBRATION_COLUMNS = ("scene", "camera", "given its height: pitch", "without: height", "without: pitch")


def _calibration_rows(result: BenchResult) -> list[list[str]]:
    rows = []
    for r in result.calibration:
        g, f = r["given"], r["free"]
        rows.append([r["scene"], f"{r['height_m']:.2f} m, {r['pitch_deg']:.1f} deg",
                     f"{g['pitch_deg']:.1f} deg ({g['frames']} frames)",
                     f"{f['height_m']:.2f} m ({'told' if f['told'] else 'taken'})", f"{f['pitch_deg']:.1f} deg"])
    return rows


_FIG4_RUNS_ABOUT = "Each cell: the run's class in 3D / in the image plane."


def _fig4_run_rows(result: BenchResult) -> tuple[list[str], list[list[str]]]:
    f = result.figure4
    cols = ["run", "body", "speed", "yaw", "start"] + list(f["configs"])
    rows = [[e["name"], e["body"], e["speed"], e["yaw"], e["start"]] + [f"{e[c]} / {e[c + ' image']}" for c in f["configs"]]
            for e in f["runs"]]
    return cols, rows


def _frames(n: float) -> str:
    return "never" if n == float("inf") else f"{n:.0f} frame" + ("" if n == 1 else "s")


def by_source(scenes: list[SceneResult]) -> list[tuple[str, int, int, dict]]:
    """Accuracy over the scenes of held-out mocap clips and over those of scripted motions, apart.

    The scripted motions start from the body model's own standing pose; the clips are
    captured people's motion that the trees have not seen, the nearer guide to a new subject.

    Parameters
    ----------
    scenes : list of SceneResult

    Returns
    -------
    list of (label, scenes, frames, means)
        ``means``: "mpjpe_mm", "pa_mpjpe_mm", "rel_mpjpe_mm" and "lost" (a fraction) over the
        frames with a person, each scene weighted by its frames; a kind without scenes is left out.
    """
    out = []
    for label, clip in (("held-out mocap clips", True), ("scripted motions", False)):
        rs = [r for r in scenes if (r.scene.clip is not None) == clip and r.metrics.frames > 0]
        if not rs:
            continue
        w = np.array([r.metrics.frames for r in rs], np.float64)
        means = {}
        for key in ("mpjpe_mm", "pa_mpjpe_mm", "rel_mpjpe_mm", "lost"):
            v = np.array([getattr(r.metrics, key) for r in rs], np.float64)
            ok = np.isfinite(v)
            means[key] = float(np.average(v[ok], weights=w[ok])) if ok.any() else float("nan")
        out.append((label, len(rs), int(w.sum()), means))
    return out


def _targets(result: BenchResult) -> list[str]:
    out = []
    kinds = by_source(result.scenes)
    if len(kinds) == 2:
        out.append("by source: " + "; ".join(
            f"{label} ({n} scene{'' if n == 1 else 's'}, {frames} frames) MPJPE {_f(m['mpjpe_mm'])} mm, "
            f"PA {_f(m['pa_mpjpe_mm'])}, pelvis-rel. {_f(m['rel_mpjpe_mm'])}, lost {_f(100 * m['lost'])}%"
            for label, n, frames, m in kinds)
            + " (the clips: captured motion the trees have not seen, the nearer guide to a new subject; "
            "the scripted motions start from the body model's own standing pose)")
    if result.live is not None and result.overall is not None:
        a, b = result.overall, result.live
        out.append(f"live output (`track --lag 0`, as from a camera: causal smoothing, no delay) over all scenes: "
                   f"MPJPE {_f(b.mpjpe_mm)} mm, PA {_f(b.pa_mpjpe_mm)}, 2D {_f(b.error_2d_px, '.1f')} px, "
                   f"lost {_f(100 * b.lost)}%, accel err {_f(b.accel_mm, '.1f')} mm/f² (the table, a video's "
                   f"default `--lag {FILE_LAG_S:g}`: {_f(a.mpjpe_mm)}, {_f(a.pa_mpjpe_mm)}, "
                   f"{_f(a.error_2d_px, '.1f')}, {_f(100 * a.lost)}%, {_f(a.accel_mm, '.1f')})")
    if result.other_trees and result.overall is not None:
        seeds = [result.tree_seed] + [k for k, _ in result.other_trees]
        every = [result.overall] + [m for _, m in result.other_trees]
        out.append(f"the same scenes tracked with trees clustered from other seeds (`TreeConfig.seed` "
                   f"{', '.join(str(k) for k in seeds[1:])}; the table's is {seeds[0]}): MPJPE "
                   f"{' / '.join(_f(m.mpjpe_mm) for m in every[1:])} mm, PA "
                   f"{' / '.join(_f(m.pa_mpjpe_mm) for m in every[1:])}, lost "
                   f"{' / '.join(_f(100 * m.lost) for m in every[1:])}%; over the {len(every)} trees MPJPE "
                   f"{_f(float(np.mean([m.mpjpe_mm for m in every])))} mm on average")
    for r in result.scenes:
        if r.metrics.recovery_frames is not None:
            ok = r.metrics.recovery_frames <= 5
            rec = r.metrics.recovery_frames
            relock = r.metrics.relock_frames
            back = ("" if relock is None else "; never back to the error before the loss" if relock == float("inf")
                    else f"; back to the error before the loss after {_frames(relock)}")
            out.append(f"recovery after the forced loss in `{r.scene.name}`: {_frames(rec)} "
                       f"(target: under {ev.RECOVERED_M * 1e3:.0f} mm within 5 frames: {'met' if ok else 'not met'})"
                       + back)
        if r.scene.motion == "turn_around":
            out.append(f"front/back right on `{r.scene.name}`: {_f(100 * r.metrics.front_back_ok)}% of frames")
    g = [r.gestures for r in result.scenes if r.gestures]
    if g:
        n = sum(x["matched"] + x["missed"] for x in g)
        delays = [d for x in g for d in x["delay_s"]]
        out.append(f"gestures recognised from the tracked poses: {sum(x['matched'] for x in g)} of the {n} "
                   "that the true poses give" + (f" (delay {np.mean(delays):+.2f} s)" if delays else "")
                   + f", {sum(x['extra'] for x in g)} extra")
    return out


def _gesture_rows(result: BenchResult) -> list[list[str]]:
    def names(events):
        return ", ".join(f"{name} {t:.1f} s" for t, name in events) or "-"

    return [[r.scene.name, names(r.gestures["truth"]), names(r.gestures["tracked"]), str(r.gestures["matched"]),
             str(r.gestures["missed"]), str(r.gestures["extra"])]
            for r in result.scenes if r.gestures and (r.gestures["truth"] or r.gestures["tracked"])]


def _machine_line(result: BenchResult) -> str:
    m = result.machine
    mins = result.wall_s.get("total", float("nan")) / 60
    return (f"Produced by `treemocap bench{' --quick' if result.quick else ''}` on {m['date']}: "
            f"{m['platform']}, {m['cpu']}, {m['cores']} cores, Python {m['python']}; "
            f"the bench took {mins:.1f} min (tree ready in {result.wall_s.get('tree', 0):.0f} s, "
            f"kernels compiled or loaded in an untimed warm-up of {result.wall_s.get('warmup', 0):.0f} s).")


def headline_markdown(result: BenchResult, *, plot: str | None = None) -> str:
    """The README block: machine and date, the scene table, Table 1, Figure 4, one plot."""
    parts = [_machine_line(result), "", _md_table(SCENE_COLUMNS, scene_rows(result)), "", _COLUMNS_ABOUT]
    if result.timing:
        mem = ", ".join(f"{k} {v:.0f} MB" for k, v in result.peak_memory_mb.items())
        parts += ["", "Time per frame in ms over the frames with a person of all scenes (like the paper's Table 1); peak memory: " + mem + ".",
                  "", _md_table(("ms/frame", "min", "max", "avg"), _timing_rows(result))]
    if result.figure4:
        header, rows = _fig4_rows(result)
        parts += ["", f"Figure 4: {len(result.figure4['runs'])} arm-swing runs of {result.figure4['frames']} frames "
                  f"at {result.figure4['fps']:g} fps (320x240) per distance and dynamic model (DM1 = plain, DM2 = occlusion).", "", _md_table(header, rows)]
    targets = _targets(result)
    if targets:
        parts += [""] + [f"- {t}" for t in targets]
    if plot:
        parts += ["", f"![error over time per scene]({plot})"]
    return "\n".join(parts)


def update_readme(path: str | Path, block: str) -> None:
    """Put ``block`` between the bench markers of a README, adding a "Results" section if needed.

    Only the text between ``README_START`` and ``README_END`` changes; without the markers
    a short "## Results" section with them is appended (the file is created if missing).

    Raises
    ------
    ValueError
        If only one marker is there, or the end marker comes first.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    a, b = text.find(README_START), text.find(README_END)
    if a < 0 and b < 0:
        sep = "" if not text or text.endswith("\n\n") else ("\n" if text.endswith("\n") else "\n\n")
        text += (f"{sep}## Results\n\nMeasured on synthetic scenes by `make bench` (see `report/index.html`).\n\n"
                 f"{README_START}\n{README_END}\n")
        a, b = text.find(README_START), text.find(README_END)
    if a < 0 or b < 0 or b < a:
        raise ValueError(f"{path}: expected {README_START} followed by {README_END}")
    new = text[:a + len(README_START)] + "\n" + block.strip("\n") + "\n" + text[b:]
    path.write_text(new, encoding="utf-8")


def _plots(result: BenchResult, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    if result.scenes:
        je = np.concatenate([r.joint_error_m for r in result.scenes]) * 1e3
        fig, ax = plt.subplots(figsize=(8, 3.2))
        ax.bar(range(15), np.nanmean(je, axis=0), color="tab:blue")
        ax.set_xticks(range(15), [n.replace("_", "\n") for n in CONTRACT_NAMES], fontsize=7)
        ax.set_ylabel("mean error (mm)")
        ax.set_title("Error per joint, all scenes")
        fig.tight_layout()
        fig.savefig(out / "joint_error.png", dpi=90)
        plt.close(fig)
        files.append("joint_error.png")

        n = len(result.scenes)
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.25 * n + 0.6), squeeze=False)
        for ax, r in zip(axes[:, 0], result.scenes):
            t = np.arange(r.frame_error_m.size) / r.fps
            ax.plot(t, r.frame_error_m * 1e3, lw=1, color="tab:blue")
            ax.axhline(ev.LOST_M * 1e3, color="tab:red", lw=0.7, ls="--")
            if r.hidden.any():
                h = np.flatnonzero(r.hidden)
                ax.axvspan(h[0] / r.fps, (h[-1] + 1) / r.fps, color="0.8")
            ax.set_ylabel(r.scene.name, rotation=0, ha="right", va="center", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_ylim(0, max(400.0, float(np.nanmax(r.frame_error_m * 1e3, initial=0.0)) * 1.05))
        axes[-1, 0].set_xlabel("time (s)")
        axes[0, 0].set_title("Mean joint error (mm) over time; dashed: lost (150 mm); grey: hidden")
        fig.tight_layout()
        fig.savefig(out / "error_over_time.png", dpi=80)
        plt.close(fig)
        files.append("error_over_time.png")

        fig, ax = plt.subplots(figsize=(6, 3))
        for k, colour in (("pose", "tab:orange"), ("total", "tab:blue")):
            v = np.concatenate([r.ms[k] for r in result.scenes])
            ax.hist(v[np.isfinite(v)], bins=40, alpha=0.6, color=colour, label=k)
        ax.set_xlabel("ms per frame")
        ax.set_ylabel("frames")
        ax.legend()
        ax.set_title("Time per frame")
        fig.tight_layout()
        fig.savefig(out / "timing.png", dpi=90)
        plt.close(fig)
        files.append("timing.png")
    if result.figure4:
        f = result.figure4
        fig, axes = plt.subplots(1, 2, figsize=(10, 3), sharey=True)
        for ax, key, where in zip(axes, ("counts", "counts_image"), ("3D", "in the image plane")):
            bottom = np.zeros(len(f["configs"]))
            for c, colour in zip(FIG4_CLASSES, ("tab:green", "tab:orange", "tab:red")):
                v = np.array([f[key][label][c] for label in f["configs"]], float)
                ax.bar(f["configs"], v, bottom=bottom, color=colour, label=c)
                bottom += v
            ax.tick_params(axis="x", labelsize=7, labelrotation=30)
            ax.set_title(f"Figure 4 runs by class, {where}", fontsize=9)
        axes[0].set_ylabel("runs")
        axes[1].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        fig.tight_layout()
        fig.savefig(out / "figure4.png", dpi=90)
        plt.close(fig)
        files.append("figure4.png")
    return files


def _results_json(result: BenchResult) -> dict:
    return {
        "machine": result.machine, "wall_s": {k: round(v, 1) for k, v in result.wall_s.items()},
        "peak_memory_mb": {k: round(v, 1) for k, v in result.peak_memory_mb.items()},
        "quick": result.quick, "trees": result.tree_info,
        "overall": result.overall.as_dict() if result.overall else None,
        "overall_lag_s": FILE_LAG_S,
        "live": {"lag_s": LIVE_LAG_S, **result.live.as_dict()} if result.live else None,
        "by_source": [{"source": label, "scenes": n, "frames": frames, **m}
                      for label, n, frames, m in by_source(result.scenes)],
        "timing_ms": [{"name": n, "min": lo, "max": hi, "avg": avg} for n, lo, hi, avg in result.timing],
        "scenes": [{"scene": asdict(r.scene), "metrics": r.metrics.as_dict(), "gestures": r.gestures,
                    "frame_error_mm": [None if not math.isfinite(v) else round(v * 1e3, 1)
                                       for v in r.frame_error_m.tolist()]} for r in result.scenes],
        "figure4": result.figure4,
        "calibration": result.calibration,
        "other_trees": [{"tree_seed": k, **m.as_dict()} for k, m in result.other_trees],
        "thresholds": {"lost_m": ev.LOST_M, "recovered_m": ev.RECOVERED_M, "pck_fraction": ev.PCK_FRACTION,
                       "fig4_success_m": FIG4_SUCCESS_M, "fig4_success_fraction": FIG4_SUCCESS_FRACTION,
                       "fig4_lost_m": FIG4_LOST_M, "fig4_fail_fraction": FIG4_FAIL_FRACTION, "fig4_tail": FIG4_TAIL},
    }


def _notes() -> list[str]:
    from .mocap import HELD_OUT_CLIPS

    return [
        f"Held-out mocap clips (never in the pose database or a tree): {', '.join(HELD_OUT_CLIPS)}. "
        "Scenes marked *scripted* use `treemocap.motions`; their game poses are in every tree, "
        "so those scenes are easier than unseen motion.",
        f"Every scene is rendered with a body other than the tracked one (tracked: {TRACKED_BODY}).",
        f"Lost: mean joint error over {ev.LOST_M * 1e3:.0f} mm or no estimate. PCK: joints within "
        f"{ev.PCK_FRACTION} head lengths (head length = twice neck-to-head-centre). Recovery: frames after "
        f"the last hidden frame until the error is under {ev.RECOVERED_M * 1e3:.0f} mm (target 5). "
        "Accel err: mean over joints and frames of the difference between estimated and true joint "
        "acceleration (x[f+1] - 2 x[f] + x[f-1], mm per frame^2 at 30 fps): the jitter the estimate adds.",
        "Figure 4 classes, on the mean error of elbows and wrists relative to the pelvis: "
        f"*fail* when over {FIG4_LOST_M * 1e3:.0f} mm (or no estimate) in more than "
        f"{FIG4_FAIL_FRACTION:.0%} of the last {FIG4_TAIL:.0%} of the frames; *success* when under "
        f"{FIG4_SUCCESS_M * 1e3:.0f} mm in at least {FIG4_SUCCESS_FRACTION:.0%} of the frames; *error* otherwise. "
        "The classes *in the image plane* apply the same thresholds to what an overlay like the paper's "
        "shows: the elbows' and wrists' pixel errors relative to the pelvis, in metres at the subject's "
        "depth (the paper shows its three classes as such overlays and gives no numeric threshold). "
        "The table's last rows are the mean over runs of those errors and of the elbows' and wrists' error "
        "in the image (pixels at 320x240). "
        f"Runs vary body ({', '.join(FIG4_BODIES)}), speed ({', '.join(map(str, FIG4_SPEEDS))}), "
        f"heading ({', '.join(f'{y:+.0f}' for y in FIG4_YAWS_DEG)} degrees), start frame and noise seed.",
        "Times: capture = reading and decoding a frame; pose = the tracker; total includes background "
        "subtraction. Figure 4 runs in worker processes after the suite, so it does not disturb these times.",
    ]


def write_report(result: BenchResult, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``index.html``, ``report.md``, ``results.json`` and the plots into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plots = _plots(result, out)
    (out / "results.json").write_text(json.dumps(_results_json(result), indent=1, default=float))

    md = ["# treemocap benchmark report", "", headline_markdown(result), ""]
    md += ["## Scenes", "", _md_table(("scene", "source", "about"),
                                      [[r.scene.name, r.scene.source, r.scene.about] for r in result.scenes]), ""]
    gestures = _gesture_rows(result)
    if gestures:
        md += ["## Gestures", "", _GESTURE_ABOUT, "", _md_table(GESTURE_COLUMNS, gestures), ""]
    if result.calibration:
        md += ["## Camera fit", "", _CALIBRATION_ABOUT, "", _md_table(CALIBRATION_COLUMNS, _calibration_rows(result)), ""]
    md += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    if result.figure4:
        md += ["## Figure 4 runs", "", _FIG4_RUNS_ABOUT, "", _md_table(*_fig4_run_rows(result)), ""]
    stills = [(r.scene.name, k, r.stills[k]) for r in result.scenes for k in ("best", "worst") if k in r.stills]
    if stills:
        md += ["## Best and worst frames", "", "Estimate drawn over the frame; true joints as green circles.", ""]
        md += [f"![{n} {k}]({f})" for n, k, f in stills] + [""]
    md += ["## Notes", ""] + [f"- {n}" for n in _notes()] + [""]
    md_path = out / "report.md"
    md_path.write_text("\n".join(md), encoding="utf-8")

    def table(header, rows) -> str:
        h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c)).replace('**', '')}</td>" for c in row) + "</tr>"
                       for row in rows)
        return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"

    h = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>treemocap benchmark</title>",
         "<style>body{font-family:sans-serif;max-width:1000px;margin:auto}table{border-collapse:collapse;"
         "margin:8px 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:13px;text-align:right}"
         "img{max-width:100%}</style></head><body>",
         "<h1>treemocap benchmark report</h1>", f"<p>{html.escape(_machine_line(result))}</p>",
         "<h2>Accuracy per scene</h2>", table(SCENE_COLUMNS, scene_rows(result)),
         f"<p>{html.escape(_COLUMNS_ABOUT)}</p>"]
    if result.timing:
        mem = ", ".join(f"{k} {v:.0f} MB" for k, v in result.peak_memory_mb.items())
        h += ["<h2>Time per frame (Table 1)</h2>", table(("ms/frame", "min", "max", "avg"), _timing_rows(result)),
              f"<p>Peak memory: {html.escape(mem)}.</p>"]
    if result.figure4:
        header, rows = _fig4_rows(result)
        h += [f"<h2>Figure 4</h2><p>{len(result.figure4['runs'])} arm-swing runs of {result.figure4['frames']} "
              "frames.</p>", table(header, rows)]
    h += ["<ul>" + "".join(f"<li>{html.escape(t)}</li>" for t in _targets(result)) + "</ul>"]
    h += ["<h2>Scenes</h2>", table(("scene", "source", "about"),
                                   [[r.scene.name, r.scene.source, r.scene.about] for r in result.scenes])]
    if gestures:
        h += ["<h2>Gestures</h2>", f"<p>{html.escape(_GESTURE_ABOUT)}</p>", table(GESTURE_COLUMNS, gestures)]
    if result.calibration:
        h += ["<h2>Camera fit</h2>", f"<p>{html.escape(_CALIBRATION_ABOUT)}</p>",
              table(CALIBRATION_COLUMNS, _calibration_rows(result))]
    h += ["<h2>Plots</h2>"] + [f"<p><img src='{p}'></p>" for p in plots]
    if stills:
        h += ["<h2>Best and worst frames</h2><p>Estimate drawn over the frame; true joints as green circles.</p>"]
        h += [f"<img src='{f}' title='{html.escape(n)} {k}'>" for n, k, f in stills]
    if result.figure4:
        h += ["<h2>Figure 4 runs</h2>", f"<p>{html.escape(_FIG4_RUNS_ABOUT)}</p>", table(*_fig4_run_rows(result))]
    h += ["<h2>Notes</h2><ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in _notes()) + "</ul></body></html>"]
    html_path = out / "index.html"
    html_path.write_text("\n".join(h), encoding="utf-8")
    return html_path, md_path
