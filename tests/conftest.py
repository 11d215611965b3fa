"""Shared fixtures: an isolated cache, a tiny mocap folder and a small pose tree."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Timing belongs in the benchmarks: the first example of a property test also pays for Numba
# compiles and cache loads, which a per-example deadline would report as a failure. The
# examples are drawn the same way on every run, so a clean checkout tests what was tested;
# HYPOTHESIS_RANDOM=1 explores new ones.
settings.register_profile("treemocap", deadline=None, derandomize=not os.environ.get("HYPOTHESIS_RANDOM"))
settings.load_profile("treemocap")

SHARED_MOCAP = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"
#: Clips of the tiny mocap folder used by end-to-end tests (small, varied, not held out).
TINY_CLIPS = ("02/02_04.bvh", "05/05_04.bvh", "07/07_01.bvh")


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Every test session writes caches to its own folder unless CI chose one."""
    if not os.environ.get("TREEMOCAP_CACHE"):
        os.environ["TREEMOCAP_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield


@pytest.fixture(scope="session")
def shared_mocap() -> Path:
    if not SHARED_MOCAP.is_dir():
        pytest.skip("shared mocap data not found")
    return SHARED_MOCAP


@pytest.fixture(scope="session")
def tiny_mocap(shared_mocap, tmp_path_factory) -> Path:
    """A mocap folder with three short clips."""
    d = tmp_path_factory.mktemp("mocap")
    for rel in TINY_CLIPS:
        (d / Path(rel).parent).mkdir(parents=True, exist_ok=True)
        shutil.copy(shared_mocap / "bvh" / rel, d / rel)
    return d


@pytest.fixture(scope="session")
def small_database(shared_mocap):
    """About 600 poses from three clips (every 6th frame), frontal headings as captured."""
    from treemocap.mocap import PoseDatabase, load_clip

    parts = [load_clip(shared_mocap / "bvh" / rel)[0][::6, 3:] for rel in TINY_CLIPS]
    ang = np.concatenate(parts).astype(np.float32)
    n = len(ang)
    return PoseDatabase(ang, np.repeat(np.arange(len(parts)), [len(p) for p in parts]).astype(np.int32),
                        np.zeros(n, np.int32), tuple(Path(r).stem for r in TINY_CLIPS))


@pytest.fixture(scope="session")
def small_tree(small_database):
    """A pose tree of body M04 seen by the default camera, built from ``small_database``."""
    from treemocap.body import get_body
    from treemocap.camera import default_camera
    from treemocap.tree import TreeConfig, build_tree

    return build_tree(get_body("M04"), default_camera(), database=small_database,
                      config=TreeConfig(thresholds=(0.02, 0.012, 0.005)))


@pytest.fixture
def jittered_poses():
    """``make(body, n, seed)``: (n, 78) standing poses of ``body`` with every angle jittered (sd 0.3 rad)."""
    from treemocap.body import neutral_pose

    def make(body, n: int, seed: int) -> np.ndarray:
        p = np.repeat(neutral_pose(root_height_m=body.root_height_m)[None], n, axis=0)
        p[:, 3:] += np.random.default_rng(seed).normal(0.0, 0.3, (n, 75))
        return p

    return make
