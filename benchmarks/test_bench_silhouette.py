"""Benchmarks of background subtraction, weight maps and batched silhouette distances.

Run: ``.venv/bin/pytest benchmarks/test_bench_silhouette.py --benchmark-enable -o addopts=""``.
Throughputs (silhouettes per second, from the median) are in each benchmark's ``extra_info``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data

from treemocap import background as bg
from treemocap import silhouette as sil

N_SILHOUETTES = 5000
H, W = sil.LEVEL_SHAPES[-1]


def person_masks(n: int, rng: np.random.Generator) -> np.ndarray:
    """Person-like (n, 240, 320) bool masks about 60 % of the image height: head, torso, limbs."""
    out = np.zeros((n, H, W), np.uint8)
    for m in out:
        x0, y0 = rng.uniform(120, 200), rng.uniform(60, 80)  # neck
        height = rng.uniform(0.55, 0.65) * H
        s = height / 8.0  # head heights
        cv2.circle(m, (int(x0), int(y0 - 0.55 * s)), int(0.5 * s), 1, -1)
        hip = (x0 + rng.normal(0, 2), y0 + 3 * s)
        cv2.ellipse(m, (int(x0), int(y0 + 1.5 * s)), (int(0.8 * s), int(1.6 * s)), 0, 0, 360, 1, -1)
        for side in (-1, 1):
            shoulder = np.array([x0 + side * 0.8 * s, y0 + 0.3 * s])
            a1, a2 = rng.uniform(-0.3, 2.5), rng.uniform(-0.5, 1.5)
            elbow = shoulder + 1.5 * s * np.array([side * np.sin(a1), np.cos(a1)])
            hand = elbow + 1.3 * s * np.array([side * np.sin(a1 + a2), np.cos(a1 + a2)])
            cv2.polylines(m, [np.array([shoulder, elbow, hand], np.int32)], False, 1, max(2, int(0.35 * s)))
            pelvis = np.array([hip[0] + side * 0.4 * s, hip[1]])
            b1, b2 = rng.uniform(-0.2, 0.6), rng.uniform(-0.8, 0.0)
            knee = pelvis + 2 * s * np.array([side * np.sin(b1), np.cos(b1)])
            foot = knee + 2 * s * np.array([side * np.sin(b1 + b2), np.cos(b1 + b2)])
            cv2.polylines(m, [np.array([pelvis, knee, foot], np.int32)], False, 1, max(2, int(0.5 * s)))
    return out.astype(bool)


@pytest.fixture(scope="module")
def observed():
    return person_masks(1, np.random.default_rng(1))[0]


@pytest.fixture(scope="module")
def model_runs():
    """Runs of N_SILHOUETTES person silhouettes at each pyramid level."""
    rng = np.random.default_rng(2)
    chunks = [[], [], []]
    for _ in range(N_SILHOUETTES // 500):
        masks = person_masks(500, rng)
        levels = [np.stack([sil.pyramid(m)[k] for m in masks]) for k in range(3)]
        for k in range(3):
            chunks[k].append(sil.masks_to_runs(levels[k]))
    return [sil.concatenate_runs(c) for c in chunks]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(3)
    base = cv2.resize(skimage.data.coffee()[..., ::-1], (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)
    shots = [np.clip(base * rng.uniform(0.9, 1.1) + rng.normal(0, 3, base.shape), 0, 255).astype(np.uint8)
             for _ in range(16)]
    frame = shots.pop().copy()
    person = person_masks(1, rng)[0]
    frame[person] = (40, 40, 210)
    return bg.BackgroundModel.from_frames(np.stack(shots)), frame


@pytest.mark.parametrize("kind", sil.DISTANCE_KINDS)
def test_frame_weights(benchmark, observed, kind):
    cfg = sil.DistanceConfig(kind)
    benchmark(sil.frame_weights, observed, config=cfg)


def test_background_apply(benchmark, scene):
    model, frame = scene
    benchmark(model.apply, frame)


def test_background_and_weights(benchmark, scene):
    model, frame = scene
    cfg = sil.DistanceConfig("nwxor")
    benchmark(lambda: sil.frame_weights(model.apply(frame), config=cfg))


def test_mog2_apply(benchmark, scene):
    model, frame = scene
    mog = cv2.createBackgroundSubtractorMOG2(history=1)
    mog.apply(frame, learningRate=1)
    benchmark(lambda: bg.clean_mask(mog.apply(frame, learningRate=0) == 255))


@pytest.mark.parametrize("level", [0, 1, 2])
def test_distances(benchmark, observed, model_runs, level):
    fw = sil.frame_weights(observed)
    runs = model_runs[level]
    benchmark(sil.distances, fw, level, runs)
    per_s = len(runs) / benchmark.stats.stats.median
    benchmark.extra_info["silhouettes_per_s"] = round(per_s)
    benchmark.extra_info["runs_per_silhouette"] = round(runs.n_runs / len(runs), 1)


@pytest.mark.parametrize("level", [0, 2])
def test_distances_25_offsets(benchmark, observed, model_runs, level):
    fw = sil.frame_weights(observed)
    runs = model_runs[level]
    offsets = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3)), axis=-1).reshape(-1, 2)
    idx = np.arange(0, len(runs), 5)
    benchmark(sil.distances, fw, level, runs, indices=idx, offsets=offsets)
    benchmark.extra_info["silhouette_offsets_per_s"] = round(idx.size * 25 / benchmark.stats.stats.median)
