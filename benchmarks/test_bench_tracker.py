"""Benchmarks of the tracker's hot paths on a small tree: one frame, the first frame, loading a tree.

Run: ``.venv/bin/pytest benchmarks/test_bench_tracker.py --benchmark-enable -o addopts=""``.
The tree (body M04, default camera) is built from every 6th frame of three clips, like the
tests' ``small_tree``; its size is in ``extra_info``. A full tree has about 100 times the
nodes, so these times are lower bounds for ``treemocap track`` (``treemocap bench`` times
the real thing).
"""

from __future__ import annotations

import numpy as np
import pytest

from treemocap.body import get_body
from treemocap.cache import mocap_dir
from treemocap.camera import default_camera
from treemocap.mocap import PoseDatabase, load_clip, place_on_ground, retarget
from treemocap.render import render_silhouettes
from treemocap.tracker import Tracker
from treemocap.tree import TreeConfig, build_tree, load_tree, save_tree

CLIPS = ("02/02_04.bvh", "05/05_04.bvh", "07/07_01.bvh")
#: Observed frames: clip 05_04 between the tree's samples.
FRAMES = slice(3, 3 + 6 * 40, 6)


def _data():
    try:
        return mocap_dir() / "bvh"
    except ValueError:
        pytest.skip("shared mocap data not found")


@pytest.fixture(scope="module")
def small_tree():
    bvh = _data()
    parts = [load_clip(bvh / rel)[0][::6, 3:] for rel in CLIPS]
    ang = np.concatenate(parts).astype(np.float32)
    db = PoseDatabase(ang, np.repeat(np.arange(len(parts)), [len(p) for p in parts]).astype(np.int32),
                      np.zeros(len(ang), np.int32), tuple(rel[3:8] for rel in CLIPS))
    return build_tree(get_body("M04"), default_camera(), database=db,
                      config=TreeConfig(thresholds=(0.02, 0.012, 0.005)))


@pytest.fixture(scope="module")
def masks():
    body = get_body("M04")
    p, sk, _ = load_clip(_data() / "05" / "05_04.bvh")
    p = place_on_ground(body.skeleton, retarget(p[FRAMES], sk, body.skeleton), per_frame=False)
    p[:, 0] += 0.3 - p[0, 0]  # about the world origin, 3 m from the camera
    p[:, 2] += -0.2 - p[0, 2]
    return render_silhouettes(body, p, default_camera().scaled(320, 240))


def _info(benchmark, tree) -> None:
    benchmark.extra_info.update(poses=tree.n_poses, nodes=[len(lv) for lv in tree.levels])


def test_process_mask(benchmark, small_tree, masks):
    tracker = Tracker(small_tree, default_camera())
    for i in range(5):  # compile and settle the filter outside the timing
        tracker.process_mask(masks[i], i, i / 30)
    state = {"i": 5}

    def step():
        i = state["i"]
        state["i"] += 1
        return tracker.process_mask(masks[i % len(masks)], i, i / 30)

    res = benchmark.pedantic(step, rounds=30, warmup_rounds=2)
    assert res.joints_3d is not None
    _info(benchmark, small_tree)


def test_first_frame(benchmark, small_tree, masks):
    """A fresh filter: the whole top level is searched, twice (the depth is then fixed)."""
    Tracker(small_tree, default_camera()).process_mask(masks[0], 0, 0.0)  # compile

    def first():
        return Tracker(small_tree, default_camera()).process_mask(masks[0], 0, 0.0)

    res = benchmark.pedantic(first, rounds=10, warmup_rounds=1)
    assert res.joints_3d is not None
    _info(benchmark, small_tree)


def test_load_tree(benchmark, small_tree, tmp_path):
    path = tmp_path / "tree.npz"
    save_tree(path, small_tree, key="bench")
    tree = benchmark.pedantic(load_tree, args=(path,), kwargs={"key": "bench"}, rounds=5, warmup_rounds=1)
    assert tree.n_poses == small_tree.n_poses
    benchmark.extra_info["megabytes"] = round(path.stat().st_size / 1e6, 2)
    _info(benchmark, small_tree)


@pytest.mark.parametrize("held", [1, 5, 48])
def test_transition_prior_top_level(benchmark, held):
    """The filter's transition prior over a full tree's top level (7071 nodes, 45 features)."""
    from treemocap.filter import log_normalize, transition_logprior

    rng = np.random.default_rng(0)
    features = rng.normal(size=(7071, 45)).astype(np.float32)
    prev = rng.normal(size=(held, 45)).astype(np.float32)
    logw = log_normalize(rng.normal(size=held))
    sigma = rng.uniform(0.02, 0.2, size=45)
    out = benchmark(transition_logprior, features, prev, logw, sigma)
    assert out.shape == (7071,) and np.all(np.isfinite(out))
