"""Benchmarks of forward kinematics, body posing and silhouette / part-label rendering.

Run: ``.venv/bin/pytest benchmarks/test_bench_render.py --benchmark-enable -o addopts=""``.
Throughputs (poses or images per second, from the median) are in each benchmark's
``extra_info``. Single-threaded: the kernels use no parallel loops.
"""

from __future__ import annotations

import numpy as np
import pytest

from treemocap.body import get_body, neutral_pose, posed_vertices
from treemocap.camera import default_camera
from treemocap.render import render_labels, render_silhouettes
from treemocap.skeleton import forward_kinematics

N_FK = 10_000
N_RENDER = 500


def poses(n: int, seed: int = 0) -> np.ndarray:
    """Standing poses with every joint angle jittered (sd 0.3 rad) and the body turned about y."""
    b = get_body("M04")
    rng = np.random.default_rng(seed)
    p = np.tile(neutral_pose(root_height_m=b.root_height_m, arm_down_deg=50), (n, 1))
    p[:, 3:] += rng.normal(0, 0.3, (n, 75))
    p[:, 4] += rng.uniform(-np.pi, np.pi, n)
    return p


def _rate(benchmark, n: int) -> None:
    benchmark.extra_info["per_second"] = round(n / benchmark.stats.stats.median)


def test_forward_kinematics(benchmark):
    b, p = get_body("M04"), poses(N_FK)
    forward_kinematics(b.skeleton, p[:2])
    benchmark(forward_kinematics, b.skeleton, p)
    _rate(benchmark, N_FK)


def test_posed_vertices(benchmark):
    b, p = get_body("M04"), poses(N_RENDER)
    benchmark(posed_vertices, b, p)
    _rate(benchmark, N_RENDER)


@pytest.mark.parametrize("size", [(320, 240), (160, 120), (80, 60)])
@pytest.mark.parametrize("kind", ["silhouettes", "labels"])
def test_render(benchmark, kind, size):
    b, p = get_body("M04"), poses(N_RENDER)
    cam = default_camera(*size)
    fn = render_silhouettes if kind == "silhouettes" else render_labels
    fn(b, p[:2], cam)  # compile / load the kernels
    benchmark(fn, b, p, cam)
    _rate(benchmark, N_RENDER)
