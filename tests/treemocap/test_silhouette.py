"""Tests of silhouette pyramids, row runs, weight maps and the fast distances."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
import scipy.ndimage as ndi
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from treemocap import silhouette as sil

FAST = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def random_masks(seed: int, n: int, shape: tuple[int, int], *, border: bool = True) -> np.ndarray:
    """Blobby masks: a few ellipses and thick lines, some pixel noise, some touching the border."""
    rng = np.random.default_rng(seed)
    H, W = shape
    out = np.zeros((n, H, W), np.uint8)
    for m in out:
        for _ in range(rng.integers(1, 5)):
            centre = (int(rng.integers(0, W)), int(rng.integers(0, H)))
            if rng.random() < 0.5:
                axes = (int(rng.integers(1, W // 3 + 2)), int(rng.integers(1, H // 3 + 2)))
                cv2.ellipse(m, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
            else:
                end = (int(rng.integers(0, W)), int(rng.integers(0, H)))
                cv2.line(m, centre, end, 1, int(rng.integers(1, max(2, W // 12))))
        m |= (rng.random((H, W)) < 0.01).astype(np.uint8)
        if border and rng.random() < 0.5:
            m[-1, :] = 1
    return out.astype(bool)


# --------------------------------------------------------------------------- pyramid


def test_pyramid_is_block_majority():
    mask = random_masks(0, 1, (240, 320))[0]
    levels = sil.pyramid(mask)
    assert [lv.shape for lv in levels] == list(sil.LEVEL_SHAPES)
    for level, f in zip(levels, sil.LEVEL_FACTORS):
        mean = mask.reshape(240 // f, f, 320 // f, f).mean(axis=(1, 3))
        np.testing.assert_array_equal(level, mean >= 0.5)


def test_pyramid_rejects_bad_input():
    with pytest.raises(ValueError, match="bool"):
        sil.pyramid(np.zeros((240, 320), np.uint8))
    with pytest.raises(ValueError, match="divisible"):
        sil.pyramid(np.zeros((241, 320), bool))


# --------------------------------------------------------------------------- runs


@FAST
@given(seed=st.integers(0, 2**31), n=st.integers(0, 6), h=st.integers(1, 40), w=st.integers(1, 50))
def test_runs_round_trip(seed, n, h, w):
    rng = np.random.default_rng(seed)
    masks = rng.random((n, h, w)) < rng.uniform(0, 1)
    runs = sil.masks_to_runs(masks)
    assert runs.row.dtype == runs.start.dtype == runs.end.dtype == np.int16
    assert len(runs) == n and runs.offsets.dtype == np.int64
    np.testing.assert_array_equal(sil.runs_to_masks(runs), masks)
    np.testing.assert_array_equal(sil.runs_area(runs), masks.sum(axis=(1, 2)))
    boxes = sil.runs_bbox(runs)
    for m, (r0, c0, r1, c1) in zip(masks, boxes):
        if m.any():
            rows, cols = np.nonzero(m)
            assert (r0, c0, r1, c1) == (rows.min(), cols.min(), rows.max() + 1, cols.max() + 1)
        else:
            assert (r0, c0, r1, c1) == (0, 0, 0, 0)
    idx = rng.integers(0, max(n, 1), size=rng.integers(0, 8)) if n else np.zeros(0, np.int64)
    np.testing.assert_array_equal(sil.runs_to_masks(runs.subset(idx)), masks[idx])
    both = sil.concatenate_runs([runs, runs.subset(idx)])
    np.testing.assert_array_equal(sil.runs_to_masks(both), np.concatenate([masks, masks[idx]]))
    buf = io.BytesIO()
    np.savez(buf, **sil.runs_to_arrays(runs, prefix="l2_"))
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as f:
        back = sil.runs_from_arrays(f, prefix="l2_")
    np.testing.assert_array_equal(sil.runs_to_masks(back), masks)
    assert back.shape == (h, w)


def test_runs_errors():
    runs = sil.masks_to_runs(np.ones((2, 4, 5), bool))
    with pytest.raises(ValueError, match="indices"):
        runs.subset([2])
    with pytest.raises(ValueError, match="shape"):
        sil.concatenate_runs([runs, sil.masks_to_runs(np.ones((1, 4, 6), bool))])
    with pytest.raises(ValueError, match="keys"):
        sil.runs_from_arrays({})
    with pytest.raises(ValueError, match="bool"):
        sil.masks_to_runs(np.ones((2, 4, 5), np.uint8))


# --------------------------------------------------------------------------- weights


def test_distance_transform_matches_scipy():
    for seed in range(3):
        f = random_masks(seed, 1, (60, 80))[0]
        np.testing.assert_allclose(sil.distance_transform(f), ndi.distance_transform_edt(~f), atol=1e-4)
    assert np.isinf(sil.distance_transform(np.zeros((3, 4), bool))).all()


def test_weight_map_definitions():
    mask = random_masks(5, 1, (120, 160), border=False)[0]
    d_out = ndi.distance_transform_edt(~mask)
    d_in = ndi.distance_transform_edt(mask)
    np.testing.assert_array_equal(sil.weight_map(mask, kind="xor"), 1.0)
    np.testing.assert_allclose(sil.weight_map(mask, kind="wxor", alpha=5.0), d_out + 5.0 * d_in, atol=1e-3)
    skel = sil.shape_skeleton(mask)
    assert not (skel & ~mask).any()
    d_skl = ndi.distance_transform_edt(~skel)
    expect = d_out + np.where(mask, 5.0 * d_in / np.maximum(d_in + d_skl, 1e-9), 0.0)
    np.testing.assert_allclose(sil.weight_map(mask, kind="nwxor"), expect, atol=1e-3)
    for degenerate in (np.zeros((6, 8), bool), np.ones((6, 8), bool)):
        np.testing.assert_array_equal(sil.weight_map(degenerate, kind="nwxor"), 1.0)


def test_distance_config_validates():
    with pytest.raises(ValueError, match="kind"):
        sil.DistanceConfig(kind="hamming")
    with pytest.raises(ValueError, match="alpha"):
        sil.DistanceConfig(alpha=-1.0)


def _bar_and_block():
    # A thin vertical arm (3 px) and a thick torso (21 px), both 40 px long.
    mask = np.zeros((60, 80), bool)
    mask[10:50, 10:13] = True
    mask[10:50, 40:61] = True
    return mask


def test_skeleton_weights_equal_for_nwxor_only():
    mask = _bar_and_block()
    skel = sil.shape_skeleton(mask)
    rows = slice(20, 40)
    assert skel[rows, 11].all() and skel[rows, 50].all()
    nw = sil.weight_map(mask, kind="nwxor")
    w = sil.weight_map(mask, kind="wxor")
    np.testing.assert_allclose(nw[rows, 11], 5.0, rtol=1e-6)
    np.testing.assert_allclose(nw[rows, 50], 5.0, rtol=1e-6)
    assert w[rows, 50].min() > 5 * w[rows, 11].max()


def test_thin_limb_miss_costs_little_under_wxor_but_not_nwxor():
    mask = _bar_and_block()
    miss_arm, miss_torso = mask.copy(), mask.copy()
    miss_arm[20:40, 11] = False
    miss_torso[20:40, 50] = False
    runs = sil.masks_to_runs(np.stack([miss_arm, miss_torso]))
    cost = {}
    for kind in ("wxor", "nwxor"):
        lw = sil.level_weights(mask, config=sil.DistanceConfig(kind))
        cost[kind] = sil.distances(lw, None, runs)[:, 0]
    assert cost["wxor"][1] > 5 * cost["wxor"][0]
    np.testing.assert_allclose(cost["nwxor"][0], cost["nwxor"][1], rtol=1e-6)
    np.testing.assert_allclose(cost["nwxor"][0], 20 * 5.0 / mask.size, rtol=1e-6)


def test_shifted_square_xor_distance():
    H, W, side = 60, 80, 12
    square = np.zeros((H, W), bool)
    square[20 : 20 + side, 30 : 30 + side] = True
    lw = sil.level_weights(square, config=sil.DistanceConfig("xor"), max_offset=5)
    runs = sil.masks_to_runs(square[None])
    offsets = np.array([(k, 0) for k in range(6)] + [(0, -k) for k in range(1, 6)])
    d = sil.distances(lw, None, runs, offsets=offsets)[0]
    k = np.abs(offsets).sum(axis=1)
    np.testing.assert_allclose(d, 2 * k * side / (H * W), rtol=1e-6)


# --------------------------------------------------------------------------- fast vs reference


@FAST
@given(seed=st.integers(0, 2**31), level=st.integers(0, 2), kind=st.sampled_from(sil.DISTANCE_KINDS))
def test_distances_match_reference(seed, level, kind):
    shape = sil.LEVEL_SHAPES[level]
    rng = np.random.default_rng(seed)
    obs, *models = random_masks(seed, 4, shape)
    models = np.stack(models)
    models[0, :, :3] = True  # a silhouette on the left edge, pushed off by negative dx
    margin = 6
    lw = sil.level_weights(obs, config=sil.DistanceConfig(kind), max_offset=margin)
    offsets = np.concatenate([[(0, 0), (-margin, 0), (margin, margin), (0, -margin)],
                              rng.integers(-margin, margin + 1, size=(3, 2))])
    runs = sil.masks_to_runs(models)
    idx = np.array([2, 0, 1, 0])
    fast = sil.distances(lw, None, runs, indices=idx, offsets=offsets)
    assert fast.shape == (4, len(offsets)) and fast.dtype == np.float32
    ref = np.array([[sil.distance_reference(obs, models[i], lw.weight, tuple(o)) for o in offsets] for i in idx])
    np.testing.assert_allclose(fast, ref, rtol=1e-6, atol=1e-9)


@FAST
@given(seed=st.integers(0, 2**31), level=st.integers(0, 2), kind=st.sampled_from(sil.DISTANCE_KINDS))
def test_mask_distances_match_reference(seed, level, kind):
    shape = sil.LEVEL_SHAPES[level]
    obs, *models = random_masks(seed, 4, shape)
    models = np.stack(models)
    margin = 3
    lw = sil.level_weights(obs, config=sil.DistanceConfig(kind), max_offset=margin)
    for off in ((0, 0), (-margin, margin), (2, -1)):
        d = sil.mask_distances(lw, None, models, off)
        ref = [sil.distance_reference(obs, m, lw.weight, off) for m in models]
        np.testing.assert_allclose(d, ref, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="at most"):
        sil.mask_distances(lw, None, models, (margin + 1, 0))
    with pytest.raises(ValueError, match="bool"):
        sil.mask_distances(lw, None, models[0], (0, 0))


def test_frame_weights_levels_and_errors():
    mask = random_masks(3, 1, (240, 320))[0]
    fw = sil.frame_weights(mask, config=sil.DistanceConfig("wxor"), max_offset=2)
    assert [lv.shape for lv in fw.levels] == list(sil.LEVEL_SHAPES)
    coarse = sil.masks_to_runs(sil.pyramid(mask)[0][None])
    assert sil.distances(fw, 0, coarse)[0, 0] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="shape"):
        sil.distances(fw, 1, coarse)
    with pytest.raises(ValueError, match="at most 2"):
        sil.distances(fw, 0, coarse, offsets=[(3, 0)])
    with pytest.raises(ValueError, match="indices"):
        sil.distances(fw, 0, coarse, indices=[1])
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        sil.distances(fw, 0, coarse, offsets=[1, 2])


@FAST
@given(seed=st.integers(0, 2**31), level=st.integers(0, 2), dx=st.integers(-3, 3), dy=st.integers(-3, 3))
def test_whole_batch_at_one_offset_matches_per_silhouette(seed, level, dx, dy):
    # the whole batch at one offset reads the runs' kept table positions
    obs, *models = random_masks(seed, 6, sil.LEVEL_SHAPES[level])
    runs = sil.masks_to_runs(np.stack(models))
    lw = sil.level_weights(obs, config=sil.DistanceConfig("nwxor"), max_offset=3)
    whole = sil.distances(lw, None, runs, offsets=[(dx, dy)])[:, 0]
    each = sil.distances_each(lw, None, runs, np.arange(len(runs)), np.full((len(runs), 2, 2), (dx, dy)))[:, 0]
    np.testing.assert_allclose(whole, each, rtol=1e-6, atol=1e-9)
    ref = [sil.distance_reference(obs, m, lw.weight, (dx, dy)) for m in models]
    np.testing.assert_allclose(whole, ref, rtol=1e-6, atol=1e-9)
    assert runs.flat_positions(lw.prefix.shape[1])[0] is runs.flat_positions(lw.prefix.shape[1])[0]


def test_distances_each_equals_distances_per_silhouette():
    obs, *models = random_masks(7, 5, sil.LEVEL_SHAPES[1])
    runs = sil.masks_to_runs(np.stack(models))
    lw = sil.level_weights(obs, max_offset=4)
    rng = np.random.default_rng(0)
    idx = np.array([3, 0, 0, 2])
    offs = rng.integers(-4, 5, size=(4, 6, 2))
    each = sil.distances_each(lw, None, runs, idx, offs)
    for a, i in enumerate(idx):
        np.testing.assert_array_equal(each[a], sil.distances(lw, None, runs, indices=[i], offsets=offs[a])[0])
    with pytest.raises(ValueError, match=r"\(4, K, 2\)"):
        sil.distances_each(lw, None, runs, idx, offs[:2])
    with pytest.raises(ValueError, match="at most 4"):
        sil.distances_each(lw, None, runs, idx, offs * 2)


def test_one_silhouettes_offsets_take_the_kernel_of_many():
    """A single silhouette's offsets (read-only when broadcast) compile no kernel of their own:
    a compile is seconds, mid-stream."""
    obs, *models = random_masks(8, 4, sil.LEVEL_SHAPES[0])
    runs = sil.masks_to_runs(np.stack(models))
    lw = sil.level_weights(obs, max_offset=2)
    grid = np.array([(0, 0), (1, 0), (0, -1)], np.int64)
    many = sil.distances(lw, None, runs, indices=[0, 2], offsets=grid)
    compiled = len(sil._distances.signatures)
    one = sil.distances(lw, None, runs, indices=[2], offsets=grid)
    assert len(sil._distances.signatures) == compiled
    np.testing.assert_array_equal(one[0], many[1])


def test_unsure_background_pixels_weigh_less():
    """A model limb over unsure background costs unsure_weight of what it costs over sure background."""
    obs = np.zeros((60, 80), bool)
    obs[10:50, 30:45] = True
    unsure = np.zeros_like(obs)
    unsure[20:50, 45:60] = True
    unsure[10:50, 30:45] = True  # inside the silhouette: no effect
    model = obs.copy()
    model[25:45, 45:55] = True  # a limb out over the unsure pixels
    for w in (0.0, 0.3, 1.0):
        cfg = sil.DistanceConfig(kind="xor", unsure_weight=w)
        sure = sil.level_weights(obs, config=cfg)
        lw = sil.level_weights(obs, config=cfg, unsure=unsure)
        assert np.array_equal(lw.weight[obs], sure.weight[obs])
        d_sure = sil.mask_distances(sure, None, model[None])[0]
        d = sil.mask_distances(lw, None, model[None])[0]
        assert d == pytest.approx(w * d_sure, rel=1e-6, abs=1e-12)
    fw = sil.frame_weights(np.kron(obs, np.ones((4, 4), bool)), unsure=np.kron(unsure, np.ones((4, 4), bool)))
    assert fw.levels[0].weight[30, 50] == pytest.approx(sil.DEFAULT_UNSURE_WEIGHT * sil.frame_weights(
        np.kron(obs, np.ones((4, 4), bool))).levels[0].weight[30, 50])
    with pytest.raises(ValueError, match="unsure"):
        sil.level_weights(obs, unsure=unsure[:, :40])
    with pytest.raises(ValueError, match="unsure_weight"):
        sil.DistanceConfig(unsure_weight=1.5)


def test_pixels_out_of_the_picture_cost_nothing():
    """A model's legs beyond the image's bottom edge cost nothing; observed pixels there still count."""
    obs = np.zeros((60, 80), bool)
    obs[10:45, 30:45] = True  # cut by the picture's edge at row 45
    outside = np.zeros_like(obs)
    outside[45:] = True
    model = obs.copy()
    model[45:58, 32:43] = True  # the legs the camera did not see
    for kind in ("xor", "wxor", "nwxor"):
        cfg = sil.DistanceConfig(kind=kind)
        lw = sil.level_weights(obs, config=cfg, outside=outside)
        assert (lw.weight[45:] == 0).all() and (lw.weight[:45] > 0).all()
        assert sil.mask_distances(lw, None, model[None])[0] == pytest.approx(
            sil.mask_distances(lw, None, obs[None])[0], abs=1e-9)
        plain = sil.level_weights(obs, config=cfg)
        assert sil.mask_distances(plain, None, model[None])[0] > sil.mask_distances(plain, None, obs[None])[0]
    fw = sil.frame_weights(np.kron(obs, np.ones((4, 4), bool)), outside=np.kron(outside, np.ones((4, 4), bool)))
    assert all((lv.weight[-lv.shape[0] // 4:] == 0).all() for lv in fw.levels)
    with pytest.raises(ValueError, match="outside"):
        sil.level_weights(obs, outside=outside[:, :40])
