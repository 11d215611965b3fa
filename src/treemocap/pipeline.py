"""The whole ``track`` job: frame source -> background model -> tracker -> POSES.jsonl, BVH, overlay."""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from .background import ROBUST_OUTLIER_SD, BackgroundConfig, BackgroundModel
from .body import BodyModel, get_body, select_body
from .camera import DEFAULT_HEIGHT_M, DEFAULT_HFOV_DEG, Camera, CameraFit, default_camera
from .outputs import BvhCollector, JsonlWriter, draw_overlay, timing_table
from .motions import scripted
from .render import render_silhouettes
from .tracker import (WALK_FACING_WINDOW_S, FrameResult, LagSmoother, Tracker, TrackerConfig, WalkRevision,
                      arm_libraries_of, calibrate_camera, estimate_height)
from .tree import TRACK_RESOLUTION, TreeConfig, get_tree
from .video import VideoWriter, is_camera, iter_frames, open_source, person_mask, read_background, to_bgr

log = logging.getLogger(__name__)

#: Frames used by ``--subject auto`` to measure the subject.
AUTO_SUBJECT_FRAMES = 45
#: Seconds of frames ``--camera auto`` fits the camera's pitch (and height) to.
AUTO_CAMERA_S = 4.0
#: ``track``'s ``--lag`` for a video file or a frame folder, seconds: their output goes to
#: files, where latency costs nothing. A live camera's output is causal (no lag).
FILE_LAG_S = 0.3
#: ``track``'s ``--adapt``: the background model takes in the scene's changes away from the
#: person with this time constant, seconds (0: frozen), learning every LEARN_EVERY frames.
ADAPT_S = 10.0
LEARN_EVERY = 10
#: :func:`warm_up`'s synthetic clip: the scripted motion, its frame rate, and the outline's
#: width outside the body's (canonical 320x240 px; over the girth margin, so the thinning runs).
WARM_UP_MOTION = "raise_lower_arms"
WARM_UP_FPS = 30.0
WARM_UP_GIRTH_PX = 2
#: The last silhouette a pose fitted guides the next frames' segmentation (the component near
#: it is the person, :meth:`BackgroundModel.segment`) for this many frames.
HINT_FRAMES = 15


@dataclass(frozen=True)
class TrackJob:
    """What ``treemocap track`` was asked to do (see the contract)."""

    input: str
    out: Path
    background: str | None = None
    background_frames: int | None = None
    camera: Path | None = None
    camera_auto: bool = False  # fit the camera's pitch (and height) to the first frames
    camera_height_m: float | None = None  # known camera height for camera_auto
    save_camera: Path | None = None  # write the camera used (fitted or not) as camera.json
    hfov_deg: float = DEFAULT_HFOV_DEG  # field of view of a camera not given by camera.json
    calibrate_only: bool = False  # stop once the camera is fitted and saved (``treemocap calibrate``)
    subject: str | None = None
    body: str | None = None
    bvh: Path | None = None
    overlay: Path | None = None
    show: bool = False
    silhouettes: bool = False
    fps: float | None = None
    mocap: Path | None = None
    max_frames: int | None = None
    warm_up: bool | None = None  # track a synthetic clip first (:func:`warm_up`); None: for live input
    lag_s: float = 0.0
    adapt_s: float = ADAPT_S
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    tree: TreeConfig = field(default_factory=TreeConfig)
    background_model: BackgroundConfig = field(default_factory=BackgroundConfig)


@dataclass
class TrackSummary:
    frames: int
    tracked: int
    body_id: str
    timing: list
    tree_path: Path
    size_factor: float = 1.0  # the subject's size over the body model's
    girth_px: int = 0  # sideways thinning of the silhouette (Tracker.girth_px)
    camera_note: str | None = None  # what --camera auto fitted
    camera_fit: CameraFit | None = None  # and the fit itself


def default_lag(input: str) -> float:
    """``track``'s ``--lag`` for ``input``: ``FILE_LAG_S``, or 0 for a live camera (``camera:N``)."""
    return 0.0 if is_camera(input) else FILE_LAG_S


def parse_subject(spec: str) -> dict[str, float] | None:
    """``"height=1.72,chest=0.92,weight=65"`` -> dict; ``"auto"`` -> None."""
    if spec.strip().lower() == "auto":
        return None
    out: dict[str, float] = {}
    for part in spec.split(","):
        key, sep, val = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("height", "chest", "weight"):
            raise ValueError(f"--subject: expected height=..,chest=..,weight=.. or auto, got {part!r}")
        try:
            out[key] = float(val)
        except ValueError:
            raise ValueError(f"--subject: {key} must be a number, got {val!r}") from None
        if not out[key] > 0:
            raise ValueError(f"--subject: {key} must be positive")
    if out.get("height", 1.7) > 3.0:
        raise ValueError("--subject: height is in metres (e.g. height=1.72)")
    if out.get("chest", 0.9) > 3.0:
        raise ValueError("--subject: chest is in metres (e.g. chest=0.92)")
    return out


#: The warnings on the frames' share with a person judge runs of at least this many frames.
MIN_FRAMES_TO_JUDGE = 10


def shrink_to_track(frame: np.ndarray) -> np.ndarray:
    """A frame area-averaged to ``TRACK_RESOLUTION``, as the tracker sees it.

    Parameters
    ----------
    frame : (H, W, 3) uint8 ndarray
        Any size.

    Returns
    -------
    (240, 320, 3) uint8 ndarray
    """
    h, w = frame.shape[:2]
    W, H = TRACK_RESOLUTION
    if (w, h) == (W, H):
        return frame
    # OpenCV's area resize is fastest by whole factors: those first (1920x1080 by 6 and 4
    # takes 3.6 ms of the 7 ms it took in one step)
    fx, fy = max(w // W, 1), max(h // H, 1)
    if (fx, fy) != (1, 1) and w % fx == 0 and h % fy == 0 and (w // fx, h // fy) != (W, H):
        frame = cv2.resize(frame, (w // fx, h // fy), interpolation=cv2.INTER_AREA)
    return cv2.resize(frame, TRACK_RESOLUTION, interpolation=cv2.INTER_AREA)


def _same_file(a: str | None, b: str | None) -> bool:
    """Whether two inputs name the same existing file or folder."""
    try:
        return a is not None and b is not None and Path(a).exists() and Path(a).samefile(b)
    except OSError:
        return False


def _mask_of(frame: np.ndarray, source: str) -> np.ndarray:
    m = person_mask(frame, source=source)
    return cv2.resize(m.astype(np.uint8) * 255, TRACK_RESOLUTION, interpolation=cv2.INTER_AREA) > 127


class _Display:
    """A live pygame window (``--show``)."""

    def __init__(self) -> None:
        try:
            import pygame
        except ImportError:
            raise ValueError("--show needs pygame: pip install 'treemocap[game]'") from None
        self.pg = pygame
        pygame.init()
        self.screen = None

    def show(self, bgr: np.ndarray) -> bool:
        pg = self.pg
        if self.screen is None:
            self.screen = pg.display.set_mode((bgr.shape[1], bgr.shape[0]))
            pg.display.set_caption("treemocap")
        surf = pg.surfarray.make_surface(np.ascontiguousarray(bgr[:, :, ::-1].swapaxes(0, 1)))
        self.screen.blit(surf, (0, 0))
        pg.display.flip()
        for ev in pg.event.get():
            if ev.type == pg.QUIT or (ev.type == pg.KEYDOWN and ev.key in (pg.K_ESCAPE, pg.K_q)):
                return False
        return True

    def close(self) -> None:
        self.pg.quit()


def run_track(job: TrackJob, *, progress: Callable[[str, int, int], None] | None = None,
              on_frame: Callable | None = None) -> TrackSummary:
    """Run a tracking job end to end; every POSES.jsonl line is flushed as it is done.

    Raises
    ------
    ValueError
        For bad input, naming the file, field or frame.
    """
    if job.background_frames is not None and job.background_frames < 1:
        raise ValueError("--background-frames must be at least 1")
    if job.background is None and not job.background_frames and not job.silhouettes:
        raise ValueError("give --background BG or --background-frames N (or --silhouettes)")
    src = open_source(job.input, fps=job.fps, masks=job.silhouettes)
    fps = src.fps
    frames_iter = iter_frames(src)
    try:
        first = next(frames_iter)
    except StopIteration:
        raise ValueError(f"{job.input}: no frames") from None
    h, w = first.shape[:2]
    if job.camera is not None and job.camera_auto:
        raise ValueError("give --camera camera.json or --camera auto, not both")
    if job.camera_height_m is not None and not (job.camera_auto and 0.1 <= job.camera_height_m <= 4.0):
        raise ValueError("--camera-height goes with --camera auto and must be 0.1 to 4 m")
    if job.camera is not None:
        camera = Camera.load(job.camera)
        if (camera.width, camera.height) != (w, h):
            if abs(camera.width / camera.height - w / h) > 0.01:
                raise ValueError(f"{job.camera}: camera is {camera.width}x{camera.height} but "
                                 f"{job.input} frames are {w}x{h}")
            camera = camera.scaled(w, h)
    else:
        if not 20.0 <= job.hfov_deg <= 150.0:
            raise ValueError(f"--hfov must be 20 to 150 degrees, got {job.hfov_deg}")
        camera = default_camera(w, h, hfov_deg=job.hfov_deg)

    pending = [first]
    n_skip = 0
    bg = None
    if not job.silhouettes:
        if job.background_frames:
            n = int(job.background_frames)
            bg_frames = [shrink_to_track(to_bgr(first, source=f"{job.input} frame 0"))]
            for f in frames_iter:
                if len(bg_frames) >= n:
                    pending = [f]
                    break
                bg_frames.append(shrink_to_track(to_bgr(f, source=f"{job.input} frame {len(bg_frames)}")))
            else:
                pending = []
            n_skip = len(bg_frames)
        else:
            def shrunk(b: np.ndarray, i: int) -> np.ndarray:
                if b.shape[:2] != (h, w):
                    raise ValueError(f"{job.background}: background frame {i} is {b.shape[1]}x{b.shape[0]}, "
                                     f"input is {w}x{h}")
                return shrink_to_track(to_bgr(b, source=str(job.background)))

            bg_frames = read_background(job.background, prepare=shrunk)
        config = job.background_model
        if job.background_frames or _same_file(job.background, job.input):
            # frames that may show the subject: the background is the cluster of most samples
            config = dataclasses.replace(config, fit_outlier_sd=min(config.fit_outlier_sd, ROBUST_OUTLIER_SD))
        bg = BackgroundModel.from_frames(np.stack(bg_frames), config=config)

    def segment(frame: np.ndarray, idx: int, prefer: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """The frame's silhouette and its unsure background pixels (None for silhouette input)."""
        if frame.shape[:2] != (h, w):
            raise ValueError(f"{job.input}: frame {idx} is {frame.shape[1]}x{frame.shape[0]}, expected {w}x{h}")
        if job.silhouettes:
            return _mask_of(frame, f"{job.input} frame {idx}"), None
        return bg.segment(shrink_to_track(to_bgr(frame, source=f"{job.input} frame {idx}")), prefer)

    def masks_of(frame: np.ndarray, idx: int) -> np.ndarray:
        return segment(frame, idx)[0]

    if not job.lag_s >= 0.0:
        raise ValueError(f"--lag must be >= 0 seconds, got {job.lag_s}")
    if not job.adapt_s >= 0.0:
        raise ValueError(f"--adapt must be >= 0 seconds, got {job.adapt_s}")
    learn_rate = min(1.0, LEARN_EVERY / (job.adapt_s * fps)) if job.adapt_s > 0 and bg is not None else 0.0
    body = _choose_body(job, camera, pending, frames_iter, masks_of, n_skip)
    fit = camera_note = None
    if job.camera_auto:
        fit, camera_note = _calibrated(job, camera, body, pending, frames_iter, masks_of, n_skip, fps)
        camera = fit.camera
    if job.save_camera is not None:
        camera.save(job.save_camera)
    if job.calibrate_only:
        src.release()
        return TrackSummary(0, 0, body.id, [], Path(), camera_note=camera_note, camera_fit=fit)
    tree, tree_path = get_tree(body, camera, mocap_dir=job.mocap, config=job.tree, progress=progress)
    lag = int(round(job.lag_s * fps))
    # a delayed output is smoothed with the frames after it instead of the causal filter
    tracker_config = dataclasses.replace(job.tracker, smooth_hz=0.0) if lag else job.tracker
    libraries = arm_libraries_of(tree)
    if job.warm_up or (job.warm_up is None and (is_camera(job.input) or job.show)):
        # a live stream must not freeze while its first frames compile kernels
        took = warm_up(tree, camera, tracker_config, lag=lag, background=None if bg is None else bg.config,
                       arm_libraries=libraries, progress=progress)
        log.info("warmed up in %.1f s", took)
    tracker = Tracker(tree, camera, tracker_config, arm_libraries=libraries)
    # a delayed output also holds a walk's first steps until the walk shows their front
    revise = WalkRevision(int(round(WALK_FACING_WINDOW_S * fps)) if lag else 0, tracker.turn_round)
    delay = LagSmoother(lag, tracker.report)

    def smoothed(held: list) -> list:
        """The frames the delay lets out, given the frames the revision let out."""
        return [r for h in held for r in delay.push(*h)]

    out = JsonlWriter(job.out)
    bvh = BvhCollector(job.bvh, body, fps) if job.bvh else None
    overlay = VideoWriter(Path(job.overlay), fps) if job.overlay else None
    display = _Display() if job.show else None
    ms: dict[str, list[float]] = {"capture": [], "silhouette": [], "pose": [], "total": []}
    n_frames = n_tracked = n_unfit = 0
    t_prev = time.perf_counter()
    closed = False  # the live window

    def emit(res: FrameResult, frame: np.ndarray | None) -> bool:
        """Write one result to every output; False when the live window was closed."""
        nonlocal n_frames, n_tracked, n_unfit, t_prev, closed
        shot = camera
        if res.image_shift is not None:
            # the joints where the shaken picture shows them
            shot = camera.shifted(*res.image_shift)
            if res.joints_2d is not None:
                res.joints_2d = res.joints_2d + res.image_shift
        out.write(res)
        if bvh:
            bvh.add(res.pose, res.scale)
        n_frames += 1
        n_tracked += res.joints_3d is not None
        n_unfit += res.unfit
        if on_frame:
            on_frame(res)
        if frame is not None:
            now = time.perf_counter()
            fps_now = 1.0 / max(now - t_prev, 1e-6)
            t_prev = now
            img = draw_overlay(to_bgr(frame), res, body, shot, fps=fps_now if display else None)
            if overlay:
                overlay.write(img)
            if display and not closed:
                closed = not display.show(img)
        return not closed

    def time_of(i: int) -> float:
        """Seconds from the start of the input of its frame ``i``: the source's own timing where it has one."""
        times = getattr(src, "times", None)
        return times[i] if times is not None and i < len(times) else i / fps

    done = False
    try:
        for i in range(n_skip):
            r = FrameResult(i, time_of(i))
            out.write(r)
            if bvh:
                bvh.add(None)
            n_frames += 1
        idx = n_skip
        stream = iter(pending)
        hint, hint_frame = None, -HINT_FRAMES - 1  # the last silhouette a pose fitted, and its frame
        while job.max_frames is None or idx < job.max_frames:
            t0 = time.perf_counter()
            frame = next(stream, None)
            if frame is None:
                frame = next(frames_iter, None)
            if frame is None:
                break
            t1 = time.perf_counter()
            mask, unsure = segment(frame, idx, hint if idx - hint_frame <= HINT_FRAMES else None)
            t2 = time.perf_counter()
            res = tracker.process_mask(mask, idx, time_of(idx), unsure)
            if res.joints_3d is not None:
                hint, hint_frame = mask, idx
            if bg is not None and bg.shift.any():
                res.image_shift = bg.shift * (w / TRACK_RESOLUTION[0], h / TRACK_RESOLUTION[1])
            # the delay's smoothing (of an earlier frame) is pose work of this frame's turn
            ready = smoothed(revise.push(res, frame if overlay or display else None))
            t3 = time.perf_counter()
            # learnt only where the silhouette is a person a pose fits, or there is none: a
            # lamp's light taken for the person must not teach the person away
            if learn_rate and idx % LEARN_EVERY == 0 and (res.joints_3d is not None or not mask.any()):
                bg.learn(learn_rate)
            t4 = time.perf_counter()
            res.ms = {"capture": (t1 - t0) * 1e3, "silhouette": (t2 - t1 + t4 - t3) * 1e3,
                      "pose": (t3 - t2) * 1e3, "total": (t4 - t0) * 1e3}
            for k, v in res.ms.items():
                ms[k].append(v)
            if not all([emit(*r) for r in ready]):
                break
            idx += 1
        done = True
    finally:
        # the frames still held by the delay are written on error too
        try:
            for r in smoothed(revise.flush()) + delay.flush():
                emit(*r)
        finally:
            out.close()
            if bvh:
                bvh.close()
            if overlay:
                overlay.release()
            if display:
                display.close()
            src.release()
    dropped = getattr(src, "dropped", 0)
    if dropped:
        log.info("%s: %d frames came while the tracker was busy and were skipped", job.input, dropped)
    check = ("do the masks mark the person non-zero and the rest 0?" if job.silhouettes else
             "is the background that of this video, and did the camera or the light stay still?")
    if n_unfit:
        log.warning("%d of %d frames showed a silhouette that no pose fits (written with no person): %s",
                    n_unfit, n_frames, check)
    after = n_frames - n_skip  # the frames tracked (those before were the background)
    if done and after >= MIN_FRAMES_TO_JUDGE and n_tracked < after / 2 and not job.silhouettes \
            and (job.background_frames or _same_file(job.background, job.input)):
        where = (f"the first {n_skip} frames (--background-frames) must show the empty scene"
                 if job.background_frames else "the video as its own background needs a subject who moves about")
        log.warning("only %d of %d frames showed a person: %s; a subject who stays in place in the background "
                    "frames is part of the background (record the empty scene, or step in later)", n_tracked,
                    after, where)
    elif done and after >= MIN_FRAMES_TO_JUDGE and n_tracked == 0 and not n_unfit:
        log.warning("no frame showed a person: %s", check)
    told = job.body or (job.subject and job.subject.strip().lower() != "auto")
    if done and n_tracked and not told and job.tracker.adapt_scale and not tracker.size_measured:
        log.warning("the subject's height never showed whole in the picture: distances assume the %.2f m "
                    "body model %s; give --subject height=... if the subject's differs", body.height_m, body.id)
    return TrackSummary(n_frames, n_tracked, body.id, timing_table(ms), tree_path,
                        size_factor=tracker.size_factor, girth_px=tracker.girth_px, camera_note=camera_note,
                        camera_fit=fit)


def warm_up(tree, camera: Camera, config: TrackerConfig, *, lag: int = 0,
            background: BackgroundConfig | None = None, arm_libraries: list | None = None,
            progress: Callable[[str, int, int], None] | None = None) -> float:
    """Track a short synthetic clip, so that a live stream's first frames do not wait for the compiler.

    Numba compiles a kernel when it is first called: after an install the first frames of a
    live camera froze for 17 s, and again for seconds at the first raised hand and the first
    thinned silhouette. Once compiled, the kernels load from their cache in a second or so;
    this takes every kernel's path once before the stream starts: the tree's body model
    raising and lowering its arms (:data:`WARM_UP_MOTION`) at the world origin, seen by
    ``camera``, its outline :data:`WARM_UP_GIRTH_PX` wider than the body (so the girth
    thinning runs) and a shadow under the feet; segmented against a textured background
    (``background``; a few frames shifted, so the shake is undone, and learnt from) or passed
    as masks (``background`` None, for ``--silhouettes``); smoothed as the stream will be
    (``lag`` frames late, else causally).

    Parameters
    ----------
    tree : treemocap.tree.PoseTree
    camera : Camera
        The stream's camera (any resolution).
    config : TrackerConfig
        The stream's tracker configuration.
    lag : int
        The stream's delay, frames (:class:`treemocap.tracker.LagSmoother`; 0: causal).
    background : BackgroundConfig, optional
    arm_libraries : list, optional
        :func:`treemocap.tracker.arm_libraries_of` of ``tree``, if already built.
    progress : callable, optional
        ``progress("warm-up", done, total)``.

    Returns
    -------
    float
        Seconds taken.
    """
    t0 = time.perf_counter()
    body = get_body(tree.body_id)
    cam = camera.scaled(*TRACK_RESOLUTION)
    poses = scripted(WARM_UP_MOTION, body.skeleton, fps=WARM_UP_FPS)
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * WARM_UP_GIRTH_PX + 1,) * 2)
    masks = [cv2.dilate(m.astype(np.uint8), grow).astype(bool) for m in render_silhouettes(body, poses, cam)]
    rng = np.random.default_rng(0)
    w, h = TRACK_RESOLUTION
    room = cv2.GaussianBlur(rng.integers(60, 200, (h, w, 3)).astype(np.float32), (0, 0), 3.0)
    room += np.linspace(-30.0, 30.0, w, dtype=np.float32)[None, :, None]
    model = None
    if background is not None:
        empty = [np.clip(room + rng.normal(0, 2, room.shape), 0, 255).astype(np.uint8) for _ in range(8)]
        model = BackgroundModel.from_frames(np.stack(empty), config=background)
    tracker = Tracker(tree, camera, config, arm_libraries=arm_libraries)
    delay = LagSmoother(lag, tracker.report)
    hint = None
    for i, mask in enumerate(masks):
        rows = mask.any(axis=1)
        below = np.roll(mask, 3, axis=0) & ~mask  # the feet's shadow on the floor
        below[:int(np.argmax(rows)) + int(0.8 * rows.sum())] = False
        if model is None:
            mask_i, unsure = mask, below
        else:
            scene = room if i % 20 != 19 else np.roll(room, 2, axis=1)  # a shaken frame
            frame = np.where(mask[..., None], np.float32([150, 80, 40]), scene)
            frame[below] *= 0.75
            frame = np.clip(frame + rng.normal(0, 2, frame.shape), 0, 255).astype(np.uint8)
            mask_i, unsure = model.segment(frame, hint)
            if i % 10 == 0:
                model.learn(0.1)
        res = tracker.process_mask(mask_i, i, i / WARM_UP_FPS, unsure)
        hint = mask_i if res.joints_3d is not None else None
        delay.push(res)
        if progress:
            progress("warm-up", i + 1, len(masks))
    tracker.process_mask(np.zeros((h, w), bool), len(masks), len(masks) / WARM_UP_FPS)  # nobody there
    delay.flush()
    return time.perf_counter() - t0


def _calibrated(job: TrackJob, lens: Camera, body: BodyModel, pending: list, frames_iter, masks_of,
                n_skip: int, fps: float) -> tuple[CameraFit, str]:
    """``--camera auto``: ``lens`` placed as the first :data:`AUTO_CAMERA_S` seconds of the
    subject standing or walking upright tell (:func:`calibrate_camera`); the frames are kept
    for tracking."""
    for f in frames_iter:
        pending.append(f)
        if len(pending) >= AUTO_CAMERA_S * fps:
            break
    masks = [masks_of(f, n_skip + i) for i, f in enumerate(pending)]
    spec = parse_subject(job.subject) if job.subject else {}
    height = spec.get("height")
    if height is None and not job.body:
        log.warning("--camera auto: the subject's height sets the scene's scale; assuming %.2f m "
                    "(give --subject height=...)", body.height_m)
    try:
        fit = calibrate_camera(masks, lens, body, subject_height_m=height, camera_height_m=job.camera_height_m)
        free = job.camera_height_m is None
        if free and not fit.height_measured:
            # the subject stayed at one distance: the default height, and the pitch that goes with it
            fit = calibrate_camera(masks, lens, body, subject_height_m=height, camera_height_m=DEFAULT_HEIGHT_M)
            told = f"assumed {fit.height_m:.2f} m high (give --camera-height, or walk nearer and further at the start)"
        else:
            told = f"{fit.height_m:.2f} m high" + (" (told by the walk)" if free else "")
    except ValueError as e:
        raise ValueError(f"--camera auto on {job.input}: {e}; stand in full view for the first "
                         f"{AUTO_CAMERA_S:g} s, or give --camera camera.json") from None
    note = (f"camera fitted: {told}, pitched {fit.pitch_deg:.1f} degrees down, the subject {fit.distance_m:.1f} m "
            f"away ({fit.frames} frames, top height RMS {fit.rms_m * 1e3:.0f} mm)")
    log.info(note)
    return fit, note


def _choose_body(job: TrackJob, camera: Camera, pending: list, frames_iter, masks_of, n_skip: int) -> BodyModel:
    if job.body:
        if job.subject:
            raise ValueError("give --subject or --body, not both")
        return get_body(job.body)
    spec = parse_subject(job.subject) if job.subject else {}
    if spec:
        return select_body(**spec)
    if job.subject is None:
        return select_body(height=1.70)
    if job.camera_auto:
        raise ValueError("--subject auto and --camera auto cannot go together (one silhouette tells the camera's "
                         "pitch or the subject's height, not both): give --subject height=...")
    # auto: measure the subject on the first frames (kept for tracking)
    for f in frames_iter:
        pending.append(f)
        if len(pending) >= AUTO_SUBJECT_FRAMES:
            break
    masks = [masks_of(f, n_skip + i) for i, f in enumerate(pending)]
    height = estimate_height(masks, camera)
    if height is None or not 0.8 < height < 2.3:
        log.warning("--subject auto: could not measure the subject; using a 1.70 m model")
        height = 1.70
    log.info("--subject auto: measured height %.2f m", height)
    return select_body(height=height)
