import cv2
import numpy as np
import pytest

from treemocap.pipeline import shrink_to_track


@pytest.mark.parametrize("size", [(640, 480), (1280, 720), (1920, 1080), (1366, 768), (320, 240), (720, 1280)])
def test_shrink_to_track_is_the_area_average(size):
    rng = np.random.default_rng(0)
    frame = cv2.GaussianBlur((rng.random((size[1], size[0], 3)) * 255).astype(np.uint8), (0, 0), 3)
    got = shrink_to_track(frame)
    want = cv2.resize(frame, (320, 240), interpolation=cv2.INTER_AREA)
    assert got.shape == (240, 320, 3) and got.dtype == np.uint8
    diff = np.abs(got.astype(int) - want.astype(int))
    assert diff.max() <= 8 and diff.mean() < 1.0  # whole factors first: the same average up to rounding
    if size[0] % 320 == 0 and size[1] % 240 == 0:
        assert np.array_equal(got, want)


def test_same_file_names_one_input_however_spelt(tmp_path):
    from treemocap.pipeline import _same_file

    video = tmp_path / "walk.mp4"
    video.write_bytes(b"")
    (tmp_path / "sub").mkdir()
    assert _same_file(str(video), str(tmp_path / "sub" / ".." / "walk.mp4"))
    assert not _same_file(str(video), str(tmp_path / "other.mp4"))
    assert not _same_file(None, str(video)) and not _same_file("camera:0", "camera:0")


def _kernel_signatures() -> dict[str, int]:
    """Compiled signatures of every Numba kernel of the package, by name."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import treemocap

    out = {}
    for info in pkgutil.iter_modules(treemocap.__path__):
        if info.name == "game":  # pygame: not part of the tracking path
            continue
        module = importlib.import_module(f"treemocap.{info.name}")
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher):
                out[f"{info.name}.{name}"] = len(obj.signatures)
    return out


@pytest.mark.parametrize("lag_s", [0.0, 0.3])
def test_warm_up_takes_the_kernels_a_stream_takes(tmp_path, tiny_mocap, lag_s):
    """After the warm-up, tracking a rendered walk compiles nothing more (no freeze mid-stream)."""
    from treemocap.pipeline import TrackJob, run_track
    from treemocap.synth import SynthConfig, synthesize

    scene = synthesize(tmp_path / "walk", clip="07_01", mocap_directory=tiny_mocap,
                       config=SynthConfig(width=640, height=480, body="W06", frames=(0, 45), seed=4,
                                          background_frames=8))
    warmed = {}

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "warm-up" and done == total:
            warmed.update(_kernel_signatures())

    job = TrackJob(input=str(scene.video), out=tmp_path / "poses.jsonl", background=str(scene.background),
                   camera=scene.path / "camera.json", body="M04", mocap=tiny_mocap, warm_up=True, lag_s=lag_s)
    summary = run_track(job, progress=progress)
    assert warmed, "no warm-up ran"
    assert summary.tracked > 30
    after = _kernel_signatures()
    assert {k: v for k, v in after.items() if v != warmed.get(k)} == {}


def test_a_video_file_is_tracked_without_warm_up(tmp_path, tiny_mocap):
    from treemocap.pipeline import TrackJob, run_track
    from treemocap.synth import SynthConfig, synthesize

    scene = synthesize(tmp_path / "s", clip="07_01", mocap_directory=tiny_mocap,
                       config=SynthConfig(width=320, height=240, body="W06", frames=(0, 5), seed=4,
                                          background_frames=4))
    stages = set()
    job = TrackJob(input=str(scene.video), out=tmp_path / "poses.jsonl", background=str(scene.background),
                   camera=scene.path / "camera.json", body="M04", mocap=tiny_mocap)
    run_track(job, progress=lambda stage, done, total: stages.add(stage))
    assert "warm-up" not in stages
