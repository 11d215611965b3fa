"""The ``treemocap`` command line: parses arguments and calls the library."""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Real-time markerless motion capture from one camera.")
err = Console(stderr=True)


def user_errors(fn):
    """Turn a user mistake (ValueError, OSError) into one line on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as e:
            print(f"treemocap: error: {e}", file=sys.stderr)
            raise typer.Exit(2) from None

    return wrapper


@app.callback()
def main(verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress details.")) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


def _camera_fields(camera: str | None, camera_height: float | None, hfov: float,
                   save_camera: Path | None = None) -> dict:
    """``TrackJob`` fields of the ``--camera`` (camera.json or auto), ``--camera-height``,
    ``--hfov`` and ``--save-camera`` options."""
    auto = camera == "auto"
    return {"camera": None if camera is None or auto else Path(camera), "camera_auto": auto,
            "camera_height_m": camera_height, "hfov_deg": hfov, "save_camera": save_camera}


_CAMERA_HELP = ("camera.json, or auto: fit the camera's pitch (and height) to the first seconds of the subject "
                "upright (default: a 60-degree webcam 1 m high, level, 3 m away).")
_CAMERA_HEIGHT_HELP = ("For the camera fit (--camera auto, calibrate): the camera's height above the floor, metres "
                       "(else told by a walk nearer and further at the start, or 1 m).")
_HFOV_HELP = "Horizontal field of view, degrees, of a camera without camera.json."


# --- commands below; each parses, calls the library, prints ----------------------------


@app.command()
@user_errors
def synth(
    out: Path = typer.Option(..., "--out", help="Scene folder to write."),
    clip: Optional[str] = typer.Option(None, "--clip", help="Mocap clip id, e.g. 07_01."),
    motion: Optional[str] = typer.Option(None, "--motion", help="Scripted motion name (default: mixed)."),
    body: Optional[str] = typer.Option(None, "--body", help="Body model id (default: M02, 1.70 m)."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="camera.json (default: the default webcam)."),
    frames: Optional[str] = typer.Option(None, "--frames", help="Output frames A:B of the motion."),
    fps: float = typer.Option(30.0, "--fps", help="Output frame rate."),
    size: Optional[str] = typer.Option(None, "--size", help="WIDTHxHEIGHT (default: the camera's, or 640x480)."),
    seed: int = typer.Option(0, "--seed", help="Seeds colours, background, noise and flicker."),
    shadow: bool = typer.Option(True, "--shadow/--no-shadow", help="Soft floor shadow."),
    background: Optional[str] = typer.Option(None, "--background", help="Background image file or scikit-image photo name."),
    hide: Optional[str] = typer.Option(None, "--hide", help="Frames A:B without the person."),
    yaw: float = typer.Option(0.0, "--yaw", help="Turn in degrees from facing the camera (counter-clockwise from above)."),
    offset: Optional[str] = typer.Option(None, "--offset", help="World X,Z of the first root position, metres."),
    noise: float = typer.Option(3.0, "--noise", help="Camera noise sigma, grey levels."),
    flicker: float = typer.Option(0.04, "--flicker", help="Largest relative illumination change."),
    loose: float = typer.Option(0.0, "--loose", help="Loose clothes: metres the shirt and trousers stand off the body."),
    exposure: float = typer.Option(0.0, "--exposure", help="Motion blur: exposure as a fraction of the frame interval."),
) -> None:
    """Render a synthetic scene (video, background video, camera, truth, masks)."""
    from rich.progress import Progress

    from . import synth as synth_mod
    from .camera import Camera

    if clip is not None and motion is not None:
        raise ValueError("--clip and --motion: give only one")
    cam = Camera.load(camera) if camera is not None else None
    if size is not None:
        width, height = synth_mod.parse_size(size, name="--size")
    else:
        width, height = (cam.width, cam.height) if cam is not None else (640, 480)
    config = synth_mod.SynthConfig(
        width=width, height=height, fps=fps, body=body, camera=cam,
        frames=synth_mod.parse_range(frames, name="--frames") if frames else None,
        hide=synth_mod.parse_range(hide, name="--hide") if hide else None,
        seed=seed, shadow=shadow, background=background, yaw_deg=yaw,
        offset=synth_mod.parse_pair(offset, name="--offset") if offset else (0.0, 0.0),
        noise=noise, flicker=flicker, loose=loose, exposure=exposure)
    source = {"clip": clip} if clip is not None else {"motion": motion or "mixed"}
    with Progress(console=err, transient=True) as bar:
        task = bar.add_task("synthesizing", total=None)
        scene = synth_mod.synthesize(out, config=config,
                                     progress=lambda done, total: bar.update(task, completed=done, total=total),
                                     **source)
    print(f"wrote {scene.n_frames} frames ({int(scene.visible.sum())} visible) to {scene.path}")


@app.command()
@user_errors
def gestures(
    poses: Path = typer.Argument(..., help="POSES.jsonl (from track, or any file of that form)."),
    as_json: bool = typer.Option(False, "--json", help="One JSON object per gesture."),
) -> None:
    """Print the gestures found in a POSES.jsonl, one line each: TIME_S NAME."""
    import json

    from .gestures import detect_gestures, read_poses_jsonl

    for e in detect_gestures(read_poses_jsonl(poses)):
        if as_json:
            print(json.dumps({"gesture": e.gesture, "frame": e.frame, "time_s": round(e.time_s, 4)}))
        else:
            print(f"{e.time_s:.3f} {e.gesture}")


@app.command()
@user_errors
def score(
    poses: Path = typer.Argument(..., help="POSES.jsonl to score (from track, or any file of that form)."),
    truth: Path = typer.Argument(..., help="Ground truth of the same form, or a synth scene folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as one JSON object."),
) -> None:
    """Accuracy of a POSES.jsonl against ground truth: MPJPE, PA-MPJPE, 2D, PCK, lost, recovery."""
    import json
    import math

    import numpy as np

    from .evaluate import evaluate, metrics_line, read_estimates, read_truth

    truth3, truth2, hidden = read_truth(truth)
    if not np.isfinite(truth3).all(axis=(1, 2)).any():
        raise ValueError(f"{truth}: no frame with a person")
    pred3, pred2 = read_estimates(poses, len(truth3))
    m = evaluate(pred3, truth3, pred2=pred2, truth2=truth2, hidden=hidden)
    if as_json:  # JSON has no inf or NaN: null (a recovery that never came, a metric with no frames)
        print(json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v
                          for k, v in m.as_dict().items()}))
    else:
        print(metrics_line(m))


@app.command()
@user_errors
def game(
    input: Optional[str] = typer.Argument(None, help="camera:N or a video file, tracked live."),
    background: Optional[str] = typer.Option(None, "--background", help="Empty-scene video or image for INPUT."),
    camera: Optional[str] = typer.Option(None, "--camera", help=_CAMERA_HELP),
    camera_height: Optional[float] = typer.Option(None, "--camera-height", help=_CAMERA_HEIGHT_HELP),
    hfov: float = typer.Option(60.0, "--hfov", help=_HFOV_HELP),
    subject: Optional[str] = typer.Option(None, "--subject", help="height=1.72,chest=0.92,weight=65 or auto."),
    poses: Optional[Path] = typer.Option(None, "--poses", help="Replay a recorded POSES.jsonl instead."),
    keyboard: bool = typer.Option(False, "--keyboard", help="Play with the keys (t, arrows, space)."),
    frames: Optional[int] = typer.Option(None, "--frames", min=1, help="Stop after N drawn frames."),
    screenshot: Optional[Path] = typer.Option(None, "--screenshot", help="Save the last frame as an image."),
    seed: int = typer.Option(0, "--seed", help="Seeds the opponent's attacks."),
    fixed_step: bool = typer.Option(False, "--fixed-step",
                                    help="Advance 1/60 s per drawn frame, as fast as possible (recordings, screenshots)."),
) -> None:
    """The ninja game: your body drives the avatar (see docs/game.png)."""
    from . import game as game_mod

    if input is not None and poses is not None:
        raise ValueError("INPUT and --poses: give only one")
    if input is None and poses is None and not keyboard:
        raise ValueError("give INPUT (camera:N or a video), --poses POSES.jsonl or --keyboard")
    try:
        game_mod.load_pygame()
        if poses is not None:
            source = game_mod.ReplaySource(poses)
        elif input is not None:
            source = game_mod.tracker_source(input, background=background,
                                             background_frames=None if background else 30, subject=subject,
                                             **_camera_fields(camera, camera_height, hfov))
        else:
            source = None
        result = game_mod.run_game(source, keyboard=keyboard, frames=frames,
                                   screenshot=screenshot, seed=seed, realtime=not fixed_step)
    except (ImportError, RuntimeError) as e:
        print(f"treemocap: error: {e}", file=sys.stderr)
        raise typer.Exit(2) from None
    s = result.state
    print(f"{s.phase}: score {s.score}, ninja {s.player_health:.0f}, oni {s.opponent_health:.0f}, "
          f"{result.frames} frames")


class _Bars:
    """A rich progress bar per pipeline stage, fed by library ``progress(stage, done, total)``."""

    def __init__(self) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.progress = Progress(TextColumn("{task.description:<16}"), BarColumn(), MofNCompleteColumn(),
                                 TimeElapsedColumn(), console=err, transient=False)
        self.tasks: dict[str, int] = {}

    def __enter__(self):
        self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self.progress.__exit__(*exc)

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage not in self.tasks:
            self.tasks[stage] = self.progress.add_task(stage, total=max(total, 1))
        self.progress.update(self.tasks[stage], completed=done, total=max(total, 1))


def _tree_table(summary: dict, path: Path | None = None):
    from rich.table import Table

    t = Table(title=f"pose tree {summary['body']}" + (f" ({path.name})" if path else ""))
    for col in ("level", "resolution", "nodes", "max within-cluster XOR", "mean radius"):
        t.add_column(col, justify="right")
    th = summary.get("thresholds") or [None] * 3
    for i, name in enumerate(("top", "middle", "bottom")):
        t.add_row(name, summary["resolutions"][i], str(summary["nodes"][i]),
                  f"{th[i]:.4f}" if th[i] is not None else "-", f"{summary['mean_radius'][i]:.4f}")
    t.caption = (f"{summary['poses']} poses; build {summary.get('build_s')} s "
                 f"{summary.get('times_s') or ''}" + (f"; file {path.stat().st_size / 1e6:.1f} MB" if path else ""))
    return t


@app.command("build-tree")
@user_errors
def build_tree_cmd(
    body: str = typer.Option("all", "--body", help="Body model id, or 'all'."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="Mocap BVH folder."),
    camera: Optional[Path] = typer.Option(None, "--camera", help="camera.json the tree is rendered for."),
    out: Optional[Path] = typer.Option(None, "--out", help="Folder for the tree files (default: the cache)."),
    rebuild: bool = typer.Option(False, "--rebuild", help="Build even when a valid cached tree exists."),
) -> None:
    """Build (or load) the pose tree of one or all body models."""
    from .body import get_body, load_bodies
    from .camera import Camera, default_camera
    from .tree import get_tree, tree_summary

    cam = Camera.load(camera) if camera else default_camera()
    bodies = load_bodies() if body == "all" else (get_body(body),)
    for b in bodies:
        with _Bars() as bars:
            tree, path = get_tree(b, cam, mocap_dir=mocap, rebuild=rebuild, progress=bars, out_dir=out)
        err.print(_tree_table(tree_summary(tree), path))


@app.command("tree-info")
@user_errors
def tree_info(
    file: Path = typer.Argument(..., help="A tree .npz file."),
    sheet: Optional[Path] = typer.Option(None, "--sheet", help="Draw sample nodes of each level to this PNG."),
) -> None:
    """Print a tree's summary; optionally draw sample nodes with their children."""
    from .tree import load_tree, tree_sheet, tree_summary

    tree = load_tree(file)
    Console().print(_tree_table(tree_summary(tree), file))
    if sheet:
        tree_sheet(tree, sheet)
        Console().print(f"wrote {sheet}")


@app.command()
@user_errors
def track(
    input: str = typer.Argument(..., help="Video file, folder of numbered frames, or camera:N."),
    out: Path = typer.Option(..., "--out", help="POSES.jsonl to write."),
    background: Optional[str] = typer.Option(None, "--background", help="Video, image or folder of the empty scene; "
                                             "or INPUT itself where the subject crosses the view."),
    background_frames: Optional[int] = typer.Option(None, "--background-frames", help="Use the first N frames of INPUT as background."),
    camera: Optional[str] = typer.Option(None, "--camera", help=_CAMERA_HELP),
    camera_height: Optional[float] = typer.Option(None, "--camera-height", help=_CAMERA_HEIGHT_HELP),
    hfov: float = typer.Option(60.0, "--hfov", help=_HFOV_HELP),
    save_camera: Optional[Path] = typer.Option(None, "--save-camera", help="Write the camera used (with --camera "
                                               "auto: the fitted one) as camera.json."),
    subject: Optional[str] = typer.Option(None, "--subject", help="height=1.72,chest=0.92,weight=65 or auto."),
    body: Optional[str] = typer.Option(None, "--body", help="Body model id (see `treemocap bodies`)."),
    bvh: Optional[Path] = typer.Option(None, "--bvh", help="Also write the estimated joint angles as BVH."),
    overlay: Optional[Path] = typer.Option(None, "--overlay", help="Write the estimated model over the input video (mp4)."),
    show: bool = typer.Option(False, "--show", help="Show a live window with the overlay and fps."),
    distance: str = typer.Option("nwxor", "--distance", help="nwxor, wxor or xor."),
    dynamics: str = typer.Option("occlusion", "--dynamics", help="occlusion (m = 5) or plain."),
    silhouettes: bool = typer.Option(False, "--silhouettes", help="INPUT holds binary person masks."),
    fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate of a frame folder (default 30)."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="Mocap BVH folder for building the tree."),
    max_frames: Optional[int] = typer.Option(None, "--max-frames", help="Stop after this many frames."),
    refine: Optional[int] = typer.Option(None, "--refine", min=0,
                                         help="Nodes per level lending limbs to the chosen pose (default 12; "
                                              "0: the tree's pose only, faster)."),
    lean: Optional[float] = typer.Option(None, "--lean", min=0.0, max=1.0,
                                         help="Share of a standing subject's lean towards or away from the "
                                              "camera that is reported, which a front view cannot see (default "
                                              "0.5; 1: the tree pose's, for people who lean, as in sport or "
                                              "dance; 0: upright)."),
    smooth: Optional[float] = typer.Option(None, "--smooth", min=0.0,
                                           help="Cutoff in Hz of the live output's low-pass at rest (default 0.5; "
                                                "higher follows sooner, 0: each frame's estimate as it is); "
                                                "implies --lag 0 (refused with a --lag over 0)."),
    lag: Optional[float] = typer.Option(None, "--lag", min=0.0, max=5.0,
                                        help="Smooth each frame with this many seconds of frames after it as well "
                                             "(steadier and nearer the truth); a lag over 0 also holds each frame "
                                             "0.7 s more, so a walk's first steps get the front the walk shows. "
                                             "Default 0.3 for a video or frame folder; 0 for camera:N or with "
                                             "--smooth (live: causal smoothing)."),
    shadow: Optional[float] = typer.Option(None, "--shadow", min=0.01, max=1.0,
                                           help="Darkest a shadow leaves the background, as a fraction of its "
                                                "brightness (default 0.55; raise it, e.g. to 0.7, when dark "
                                                "clothes before a bright wall are lost and shadows are soft)."),
    steady: bool = typer.Option(True, "--steady/--no-steady",
                                help="Undo camera shake: each frame's shift against the background."),
    adapt: Optional[float] = typer.Option(None, "--adapt", min=0.0,
                                          help="Seconds in which the background takes in the scene's changes away "
                                               "from the person (light, a moved chair; default 10, 0: frozen)."),
) -> None:
    """Track a person: write one POSES.jsonl line per frame (see the contract)."""
    from rich.table import Table

    from .background import BackgroundConfig
    from .pipeline import TrackJob, default_lag, run_track
    from .tracker import TrackerConfig

    if lag is None:
        lag = 0.0 if smooth is not None else default_lag(input)
    elif lag > 0 and smooth is not None:
        raise ValueError("give --lag or --smooth, not both: --smooth sets the live output's filter (--lag 0)")
    job = TrackJob(input=input, out=out, background=background, background_frames=background_frames,
                   **_camera_fields(camera, camera_height, hfov, save_camera),
                   subject=subject, body=body, bvh=bvh, overlay=overlay, show=show,
                   silhouettes=silhouettes, fps=fps, mocap=mocap, max_frames=max_frames, lag_s=lag,
                   **({} if adapt is None else {"adapt_s": adapt}),
                   tracker=TrackerConfig(distance=distance, dynamics=dynamics,
                                         **({} if refine is None else {"refine_limbs": refine}),
                                         **({} if lean is None else {"depth_lean_kept": lean}),
                                         **({} if smooth is None else {"smooth_hz": smooth})),
                   background_model=BackgroundConfig(steady=steady,
                                                     **({} if shadow is None else {"shadow_ratio": shadow})))
    try:
        with _Bars() as bars:
            summary = run_track(job, progress=bars)
    except KeyboardInterrupt:
        print("treemocap: interrupted; lines written so far are kept", file=sys.stderr)
        raise typer.Exit(130) from None
    thinned = f", silhouette thinned by {summary.girth_px} px" if summary.girth_px > 0 else (
        f", silhouette widened by {-summary.girth_px} px" if summary.girth_px < 0 else "")
    t = Table(title=f"{summary.frames} frames, {summary.tracked} with a person, body {summary.body_id} "
                    f"at {summary.size_factor:.2f} of its size{thinned}")
    for col in ("ms/frame", "min", "max", "avg"):
        t.add_column(col, justify="right")
    for name, lo, hi, avg in summary.timing:
        t.add_row(name, f"{lo:.1f}", f"{hi:.1f}", f"{avg:.1f}")
    err.print(t)
    if summary.camera_note:
        err.print(summary.camera_note)


@app.command()
@user_errors
def calibrate(
    input: str = typer.Argument(..., help="Video file, folder of numbered frames, or camera:N."),
    out: Path = typer.Option(..., "--out", help="camera.json to write."),
    background: Optional[str] = typer.Option(None, "--background", help="Video, image or folder of the empty scene."),
    background_frames: Optional[int] = typer.Option(None, "--background-frames", help="Use the first N frames of INPUT as background."),
    silhouettes: bool = typer.Option(False, "--silhouettes", help="INPUT holds binary person masks."),
    fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate of a frame folder (default 30)."),
    subject: Optional[str] = typer.Option(None, "--subject", help="height=1.72,chest=0.92,weight=65 (the height sets the scale)."),
    body: Optional[str] = typer.Option(None, "--body", help="Body model id (see `treemocap bodies`)."),
    camera_height: Optional[float] = typer.Option(None, "--camera-height", help=_CAMERA_HEIGHT_HELP),
    hfov: float = typer.Option(60.0, "--hfov", help=_HFOV_HELP),
) -> None:
    """Fit the camera's pitch (and height) to the first seconds of the subject upright; write camera.json.

    The same fit as `track --camera auto`, without tracking: give the result to `track --camera`.
    """
    import os

    from .pipeline import TrackJob, run_track

    job = TrackJob(input=input, out=Path(os.devnull), background=background, background_frames=background_frames,
                   silhouettes=silhouettes, fps=fps, subject=subject, body=body, calibrate_only=True,
                   **_camera_fields("auto", camera_height, hfov, out))
    summary = run_track(job)
    print(summary.camera_note)
    print(f"wrote {out}")


@app.command()
@user_errors
def demo(
    out: Path = typer.Option(Path("demo_out"), "--out", help="Folder for the scene and the results."),
    clip: Optional[str] = typer.Option("06_02", "--clip", help="Held-out mocap clip to perform."),
    motion: Optional[str] = typer.Option(None, "--motion", help="A scripted motion instead of the clip."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Frames to synthesize (30 fps; default all)."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="Mocap BVH folder for building the tree."),
) -> None:
    """The whole pipeline on built-in data: synthesize a scene, track it, score it."""
    from .evaluate import evaluate_scene, metrics_line
    from .pipeline import TrackJob, default_lag, run_track
    from .synth import SynthConfig, synthesize

    out.mkdir(parents=True, exist_ok=True)
    scene_dir = out / "scene"
    what = {"motion": motion} if motion else {"clip": clip}
    err.print(f"[bold]1/3[/] synthesizing {what} with body W06 into {scene_dir}")
    with _Bars() as bars:
        scene = synthesize(scene_dir, **what, mocap_directory=mocap,
                           config=SynthConfig(body="W06", frames=(0, frames) if frames else None, seed=1,
                                              offset=(0.0, -1.2)),
                           progress=lambda d, n: bars("synthesize", d, n))
    err.print("[bold]2/3[/] tracking with body model M04 (the tree is built on first use)")
    job = TrackJob(input=str(scene.video), background=str(scene.background), out=out / "poses.jsonl",
                   camera=scene_dir / "camera.json", body="M04", bvh=out / "poses.bvh",
                   overlay=out / "overlay.mp4", mocap=mocap, lag_s=default_lag(str(scene.video)))
    with _Bars() as bars:
        summary = run_track(job, progress=bars)
    m = evaluate_scene(scene, out / "poses.jsonl")
    line = metrics_line(m)
    (out / "accuracy.txt").write_text(line + "\n")
    err.print("[bold]3/3[/] results")
    for name, lo, hi, avg in summary.timing:
        err.print(f"  {name:<10} min {lo:6.1f}  max {hi:6.1f}  avg {avg:6.1f} ms/frame")
    Console().print(f"accuracy: {line}")
    Console().print(f"wrote {out}/poses.jsonl, poses.bvh, overlay.mp4, accuracy.txt")


@app.command()
@user_errors
def bodies(
    sheet: Optional[Path] = typer.Option(None, "--sheet", help="Also write a contact sheet image (e.g. docs/bodies.png)."),
) -> None:
    """List the 30 built-in body models (ids for --body)."""
    from rich.table import Table

    from .body import load_bodies

    table = Table(title="Body models (JIS L4003/L4004/L4005 sizes; weight from mesh volume)")
    for col in ("id", "group", "JIS", "height m", "chest m", "waist m", "hip m", "weight kg"):
        table.add_column(col, justify="left" if col in ("id", "group", "JIS") else "right")
    for b in load_bodies():
        table.add_row(b.id, b.group, b.jis_code, f"{b.height_m:.2f}", f"{b.chest_m:.2f}",
                      f"{b.waist_m:.2f}", f"{b.hip_m:.2f}", f"{b.weight_kg:.1f}")
    Console().print(table)
    if sheet is not None:
        from .render import bodies_sheet

        bodies_sheet(sheet)
        err.print(f"wrote {sheet}")


@app.command()
@user_errors
def posedb(
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="Mocap BVH folder."),
    rebuild: bool = typer.Option(False, "--rebuild", help="Build even when a valid cached database exists."),
) -> None:
    """Build (or load) the pose database of distinct poses and print its summary."""
    from rich.table import Table

    from .mocap import load_pose_database, pose_database_path

    with _Bars() as bars:
        db = load_pose_database(mocap, rebuild=rebuild, progress=bars)
    path = pose_database_path()
    t = Table(title=f"pose database ({path.name})")
    t.add_column("")
    t.add_column("count", justify="right")
    for name, value in (("clips", len(db.clips)), ("frames read", db.frames_read),
                        ("distinct body poses", db.n_body), ("with headings", 2 * db.n_body),
                        ("game poses (with headings)", 2 * db.n_game), ("total", len(db))):
        t.add_row(name, f"{value:,}")
    t.caption = f"file {path.stat().st_size / 1e6:.1f} MB; build {db.build_s:.1f} s"
    Console().print(t)


@app.command()
@user_errors
def bench(
    out: Path = typer.Option(Path("report"), "--out", help="Report folder (index.html, report.md, plots)."),
    quick: bool = typer.Option(False, "--quick", help="Two short scenes and four short Figure 4 runs."),
    mocap: Optional[Path] = typer.Option(None, "--mocap", help="Mocap BVH folder (trees and clips)."),
    only: Optional[str] = typer.Option(None, "--only", help="Comma-separated scene names (and/or figure4, camera)."),
    readme: Optional[Path] = typer.Option(None, "--readme",
                                          help="README.md to refresh (default: ./README.md unless --quick)."),
    work: Optional[Path] = typer.Option(None, "--work", help="Scene and tracking folder (default: <cache>/bench)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes for the Figure 4 runs."),
    tree_seeds: int = typer.Option(1, "--tree-seeds", min=1,
                                   help="Track the scenes with this many trees (seeds 0, 1, ...): how much "
                                        "the numbers owe to one tree's clusters."),
) -> None:
    """Benchmark accuracy and speed on synthetic scenes; write the report and the README table."""
    from rich.table import Table

    from .bench import SCENE_COLUMNS, run_bench, scene_rows

    names = tuple(n.strip() for n in only.split(",") if n.strip()) if only else None
    if readme is None and not quick and names is None:
        readme = Path("README.md")
    with _Bars() as bars:
        result = run_bench(out, quick=quick, only=names, mocap_dir=mocap, work_dir=work, readme=readme,
                           workers=workers, tree_seeds=tree_seeds, progress=bars)
    t = Table(title=f"treemocap bench ({result.wall_s['total'] / 60:.1f} min)")
    for col in SCENE_COLUMNS:
        t.add_column(col, justify="left" if col in ("scene", "source", "body / tracked") else "right")
    for row in scene_rows(result):
        t.add_row(*[c.replace("**", "") for c in row])
    Console().print(t)
    for name, lo, hi, avg in result.timing:
        Console().print(f"  {name:<8} min {lo:6.1f}  max {hi:6.1f}  avg {avg:6.1f} ms/frame")
    if result.figure4:
        f = result.figure4

        def classes(key: str) -> str:
            return "; ".join(f"{c} " + "/".join(str(f[key][c][k]) for k in ("success", "error", "fail"))
                             for c in f["configs"])

        Console().print(f"figure 4: {classes('counts')} (success/error/fail; in the image plane: "
                        f"{classes('counts_image')})")
    Console().print(f"wrote {out / 'index.html'}" + (f" and {readme}" if readme else ""))
