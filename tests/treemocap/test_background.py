"""Tests of the colour background model on a synthetic scene with flicker, noise and a shadow."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import skimage.data

from treemocap import background as bg

H, W = 240, 320


def _shot(img: np.ndarray, gain: float, rng: np.random.Generator) -> np.ndarray:
    return np.clip(img * gain + rng.normal(0.0, 3.0, img.shape), 0, 255).astype(np.uint8)


def _person() -> tuple[np.ndarray, np.ndarray]:
    """A stick person, (H, W) bool, painted in distinct BGR colours (H, W, 3) float32."""
    person = np.zeros((H, W), bool)
    colours = np.zeros((H, W, 3), np.float32)
    parts = [
        (lambda m: cv2.ellipse(m, (150, 120), (25, 45), 0, 0, 360, 1, -1), (40, 40, 210)),
        (lambda m: cv2.line(m, (140, 160), (125, 235), 1, 14), (160, 70, 20)),
        (lambda m: cv2.line(m, (160, 160), (180, 235), 1, 14), (160, 70, 20)),
        (lambda m: cv2.line(m, (130, 90), (80, 60), 1, 8), (40, 40, 210)),
        (lambda m: cv2.line(m, (170, 90), (215, 120), 1, 8), (40, 40, 210)),
        (lambda m: cv2.circle(m, (150, 62), 14, 1, -1), (70, 190, 70)),
    ]
    for draw, colour in parts:
        m = np.zeros((H, W), np.uint8)
        draw(m)
        person[m > 0] = True
        colours[m > 0] = colour
    return person, colours


@pytest.fixture(scope="module")
def scene():
    """Background frames with a +-10 % flicker and noise; frames with the person and a soft shadow."""
    rng = np.random.default_rng(7)
    base = cv2.resize(skimage.data.coffee()[..., ::-1], (W, H), interpolation=cv2.INTER_AREA).astype(np.float32)
    bg_frames = np.stack([_shot(base, rng.uniform(0.9, 1.1), rng) for _ in range(15)])
    person, colours = _person()
    shadow = np.zeros((H, W), np.float32)
    cv2.ellipse(shadow, (230, 215), (60, 18), 0, 0, 360, 1.0, -1)
    shadow = cv2.GaussianBlur(shadow, (0, 0), 5)
    frames = []
    for gain in (0.9, 1.0, 1.1):
        img = base * (1 - 0.45 * shadow)[..., None]
        img[person] = colours[person] + rng.normal(0.0, 8.0, (person.sum(), 3))
        frames.append(_shot(img, gain, rng))
    return bg_frames, np.stack(frames), person, base


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def test_foreground_iou(scene):
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    assert model.shape == (H, W)
    for frame in frames:
        mask = model.apply(frame)
        assert mask.dtype == np.bool_ and mask.shape == (H, W)
        assert _iou(mask, person) >= 0.95


def test_a_person_passing_through_the_background_frames_leaves_no_ghost(scene):
    """The person stands in 6 of the 15 "empty" frames, each time somewhere else: each pixel
    shows the background in most of them, so the fit leaves those samples out."""
    bg_frames, frames, person, _ = scene
    _, colours = _person()
    rng = np.random.default_rng(3)
    passing = bg_frames.copy()
    shifts = (-120, -60, 0, 60, 120, 170)
    for k, dx in zip(range(0, 15, 2), shifts):
        there = np.roll(person, dx, axis=1)
        passing[k][there] = np.clip(np.roll(colours, dx, axis=1)[there] + rng.normal(0.0, 8.0, (there.sum(), 3)),
                                    0, 255).astype(np.uint8)
    empty = bg_frames[1]
    robust_fit = bg.BackgroundConfig(fit_outlier_sd=bg.ROBUST_OUTLIER_SD)
    robust = bg.BackgroundModel.from_frames(passing, config=robust_fit)
    for frame in frames:
        assert _iou(robust.apply(frame), person) >= 0.95
    assert robust.apply(empty).mean() < 0.002
    # every sample kept (the default): the person's place in the frames with them is a ghost
    plain = bg.BackgroundModel.from_frames(passing)
    assert min(_iou(plain.apply(frame), person) for frame in frames) < 0.9
    # on frames of the empty scene the fit is the plain one within the noise
    clean = bg.BackgroundModel.from_frames(bg_frames, config=robust_fit)
    every = bg.BackgroundModel.from_frames(bg_frames)
    off = np.abs(clean.mean_intensity / every.mean_intensity - 1.0)
    assert np.percentile(off, 99.9) < 0.02 and off.max() < 0.05
    assert np.median(clean.std_intensity / every.std_intensity) > 0.95


def test_gain_follows_flicker(scene):
    bg_frames, _, _, base = scene
    model = bg.BackgroundModel.from_frames(list(bg_frames))
    rng = np.random.default_rng(0)
    for gain in (0.9, 1.1):
        assert model.estimate_gain(_shot(base, gain, rng)) == pytest.approx(gain, abs=0.03)


def test_mog2_comparison_runs(scene):
    bg_frames, frames, person, _ = scene
    masks = bg.mog2_masks(bg_frames, frames)
    assert masks.shape == (len(frames), H, W) and masks.dtype == np.bool_
    assert _iou(masks[1], person) > 0.5


def test_update_moves_background_pixels_only(scene):
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    before = model.mean_intensity.copy()
    model.update(frames[1], person)  # learning_rate 0 by default: nothing changes
    np.testing.assert_array_equal(model.mean_intensity, before)
    model.update(frames[1], person, rate=0.5)
    np.testing.assert_array_equal(model.mean_intensity[person], before[person])
    assert not np.array_equal(model.mean_intensity[~person], before[~person])
    assert _iou(model.apply(frames[1]), person) >= 0.95


def test_learn_takes_in_a_change_away_from_the_person_only(scene):
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    lit = frames[1].astype(np.float32)
    lit[:60, 250:] *= np.array([0.7, 1.0, 1.5])  # a lamp's warm light in the top right corner
    lit = np.clip(lit, 0, 255).astype(np.uint8)
    mask, _ = model.segment(lit)
    assert _iou(mask, person) >= 0.9  # the person is the larger: the light's patch is left out
    assert model.raw_mask(lit)[:60, 250:].mean() > 0.5
    before = model.mean_intensity.copy()
    model.learn(0.0)
    np.testing.assert_array_equal(model.mean_intensity, before)
    model.learn(1.0)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    m = int(np.ceil(bg.LEARN_MARGIN * (rows[-1] - rows[0] + 1)))
    box = np.zeros_like(mask)
    box[max(rows[0] - m, 0):, max(cols[0] - m, 0):cols[-1] + m + 1] = True
    np.testing.assert_array_equal(model.mean_intensity[box], before[box])
    assert model.raw_mask(lit)[:60, 250:][~box[:60, 250:]].mean() < 0.05
    assert _iou(model.segment(lit)[0], person) >= 0.9


def test_bad_frames_raise(scene):
    bg_frames, frames, _, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    with pytest.raises(ValueError, match="160x120 but the background model is 320x240"):
        model.apply(np.zeros((120, 160, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        model.apply(frames[0].astype(np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        model.apply(frames[0][..., 0])
    with pytest.raises(ValueError, match="not fitted"):
        bg.BackgroundModel().apply(frames[0])
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        bg.BackgroundModel.from_frames([bg_frames[0], bg_frames[1][:100]])
    with pytest.raises(ValueError, match="mask"):
        model.update(frames[0], np.zeros((H, W), np.uint8), rate=0.1)


def test_clean_mask_components_and_holes():
    mask = np.zeros((100, 100), bool)
    mask[10:90, 10:60] = True  # the person
    mask[10:20, 80:90] = True  # a smaller blob, dropped
    mask[30:33, 30:33] = False  # a small hole, filled
    mask[50:80, 20:50] = False  # a large hole, kept
    cfg = bg.BackgroundConfig(open_radius=0, close_radius=0)
    out = bg.clean_mask(mask, config=cfg)
    assert not out[10:20, 80:90].any()
    assert out[30:33, 30:33].all()
    assert not out[50:80, 20:50].any()
    both = bg.clean_mask(mask, config=bg.BackgroundConfig(open_radius=0, close_radius=0, keep_fraction=0.01))
    assert both[10:20, 80:90].all()
    assert not bg.clean_mask(np.zeros((10, 10), bool)).any()


def test_clean_mask_keeps_what_unsure_pixels_join_to_the_person():
    """Trousers read as shadow cut the shoes off; the unsure trousers join them back, not a shadow's core."""
    mask = np.zeros((100, 100), bool)
    mask[5:50, 40:60] = True  # torso and head
    unsure = np.zeros_like(mask)
    unsure[50:85, 42:58] = True  # the trousers
    unsure[85:99, 20:80] = True  # the floor shadow around the feet
    mask[85:90, 40:48] = mask[85:90, 52:60] = True  # white shoes
    mask[93:97, 25:35] = True  # the shadow's darker core
    shade = np.zeros_like(mask)
    shade[93:97, 25:35] = True
    mask[2:4, 2:5] = True  # a speck, joined by nothing
    cfg = bg.BackgroundConfig(open_radius=0, close_radius=0)
    out = bg.clean_mask(mask, config=cfg, unsure=unsure, shade=shade)
    assert out[85:90, 40:48].all() and out[85:90, 52:60].all()
    assert not out[93:97, 25:35].any()
    assert not out[unsure & ~mask].any()
    assert not out[2:4, 2:5].any()
    assert np.array_equal(bg.clean_mask(mask, config=cfg), bg.clean_mask(mask, config=cfg, unsure=np.zeros_like(mask)))
    assert not bg.clean_mask(mask, config=cfg)[85:90, 40:48].any()  # without: the largest part only
    small = bg.BackgroundConfig(open_radius=0, close_radius=0, min_join_area=41)
    assert not bg.clean_mask(mask, config=small, unsure=unsure, shade=shade)[85:90, 40:48].any()
    with pytest.raises(ValueError, match="unsure"):
        bg.clean_mask(mask, unsure=unsure[:50])


def test_config_validates():
    with pytest.raises(ValueError, match="shadow_ratio"):
        bg.BackgroundConfig(shadow_ratio=1.5)
    with pytest.raises(ValueError, match="chroma_threshold"):
        bg.BackgroundConfig(chroma_threshold=0.0)


def test_texture_test_finds_a_person_in_the_backgrounds_own_colours():
    """Grey gravel-like texture; a flat patch of its mean grey and a shadow that scales it."""
    rng = np.random.default_rng(3)
    grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 1.5)
    base = np.repeat((140.0 + 120.0 * grain)[..., None], 3, axis=2).clip(0, 255)
    bg_frames = np.stack([_shot(base, 1.0, rng) for _ in range(10)])
    person = np.zeros((H, W), bool)
    person[60:200, 100:150] = True
    shadow = np.zeros((H, W), bool)
    shadow[150:220, 200:300] = True
    frame = base.copy()
    frame[person] = base.mean(axis=(0, 1)) * 0.8  # flat, a little darker: reads as shadow by colour
    frame[shadow] *= 0.6
    frame = _shot(frame, 1.0, rng)
    plain = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(texture_ncc=-1, texture_ncc_dark=-1))
    model = bg.BackgroundModel.from_frames(bg_frames)

    def iou(m):
        return (m & person).sum() / (m | person).sum()

    assert iou(model.apply(frame)) > 0.85
    assert iou(plain.apply(frame)) < 0.6
    assert model.apply(frame)[shadow].mean() < 0.05


def test_peeled_takes_the_texture_reach_below_colour_only():
    """A column's lowest texture-only pixels within the reach of colour-found ones go; a run
    of texture-only pixels keeps what lies further, and a column out of the picture stays."""
    mask = np.zeros((12, 8), bool)
    colour = np.zeros_like(mask)
    mask[2:8, 0:3] = True
    colour[2:6, 1] = True  # found by colour down to row 5; rows 6-7 (and beside) the reach
    mask[2:9, 5] = True
    colour[2, 5] = True  # a foot only the texture test finds
    mask[2:12, 7] = True
    colour[2:5, 7] = True  # runs out of the picture's bottom
    out = bg._peeled(mask, colour, 2)
    assert not out[6:, 0:3].any() and out[2:6, 0:3].all()
    assert out[2:9, 5].all() and out[2:12, 7].all()


def test_peeled_takes_soft_pixels_further_down():
    """Below a colour-found foot, texture-only pixels a shadow would explain go down to
    ``soft_radius``; others only to ``radius``."""
    mask = np.zeros((16, 6), bool)
    colour = np.zeros_like(mask)
    mask[2:11, 1] = True
    colour[2:5, 1] = True
    soft = np.zeros_like(mask)
    soft[5:11, 1] = True  # a contact shadow, 6 px
    mask[2:11, 4] = True
    colour[2:5, 4] = True  # the same run, not darker: it ends beyond the 2 px reach and stays
    out = bg._peeled(mask, colour, 2, soft, 6)
    assert out[2:5, 1].all() and not out[5:, 1].any()
    assert out[2:11, 4].all()
    assert bg._peeled(mask, colour, 2)[2:11, 1].all()


def test_a_contact_shadow_on_a_weakly_textured_floor_is_not_the_feet():
    """A shoe's soft shadow on faint grain: the texture test marks it, the silhouette ends at the shoe."""
    rng = np.random.default_rng(1)
    grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 1.0)
    base = np.repeat((160.0 + 16.0 * grain)[..., None], 3, axis=2)
    bg_frames = np.stack([_shot(base, 1.0, rng) for _ in range(10)])
    frame = base.copy()
    frame[100:170, 140:180] = (200, 60, 40)  # a blue leg and shoe, BGR
    for i, darkening in enumerate((0.86, 0.88, 0.9, 0.92, 0.94)):
        frame[170 + i, 136:184] *= darkening
    frame = _shot(frame, 1.0, rng)

    def lowest(reach: int) -> int:
        mask = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(shadow_reach=reach)).apply(frame)
        return int(np.nonzero(mask.any(axis=1))[0].max())

    assert lowest(bg.BackgroundConfig().shadow_reach) == 169
    assert lowest(0) >= 172


def test_dark_legs_that_lose_a_strong_texture_are_kept_not_dropped_as_a_shadow():
    """A red torso; below a flat grey band, where the darker knees can only be unsure, dark
    flat legs before light gravel: a component of its own, darker than the background."""
    rng = np.random.default_rng(11)
    grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (H, W)).astype(np.float32), (0, 0), 1.5)
    base = np.repeat((170.0 + 100.0 * grain)[..., None], 3, axis=2).clip(0, 255)
    base[140:150] = 170.0
    bg_frames = np.stack([_shot(base, 1.0, rng) for _ in range(10)])
    frame = base.copy()
    frame[60:140, 120:180] = (40, 40, 200)
    frame[140:150, 130:170] = 120.0  # the knees: 0.7 of the band
    legs = np.zeros((H, W), bool)
    legs[150:220, 130:170] = True
    frame[legs] = 100.0  # flat, 0.6 of the gravel's mean
    frame = _shot(frame, 1.0, rng)
    kept = bg.BackgroundModel.from_frames(bg_frames).apply(frame)
    distrusted = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(texture_snr=1e6)).apply(frame)
    assert kept[legs].mean() > 0.9
    assert distrusted[legs].mean() < 0.1  # every texture distrusted: the legs read as a shadow's core


@pytest.mark.parametrize("balance", [(0.9, 1.0, 1.1), (1.1, 1.0, 0.9), (1.08, 0.95, 1.0)])
def test_white_balance_shift_is_undone(scene, balance):
    """An automatic white balance scales the channels apart; the silhouette must survive it."""
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    shifted = np.clip(frames[1] * np.array(balance, np.float32), 0, 255).astype(np.uint8)
    assert _iou(model.apply(shifted), person) >= 0.95
    want = np.array(balance) / np.mean(balance)
    assert model.white_balance == pytest.approx(want, abs=0.02)
    model.apply(frames[1])  # no shift: the frame is taken as it is
    assert np.array_equal(model.white_balance, np.ones(3))


@pytest.mark.parametrize("shift", [(2.4, -1.3), (-5.0, 3.5), (0.8, 0.0)])
def test_camera_shake_is_measured_and_undone(scene, shift):
    """The whole picture moved (a camera held in the hand): the shift is read and undone."""
    bg_frames, frames, person, _ = scene
    M = np.float32([[1, 0, shift[0]], [0, 1, shift[1]]])
    shaken = cv2.warpAffine(frames[1], M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    moved = cv2.warpAffine(person.astype(np.uint8), M, (W, H), flags=cv2.INTER_NEAREST) > 0
    model = bg.BackgroundModel.from_frames(bg_frames)
    assert model.camera_shift(shaken, person=moved) == pytest.approx(shift, abs=0.2)
    model.apply(frames[1])  # the last frame's person (where it was) is left out of the shift
    steadied = _iou(model.apply(shaken), person)
    assert steadied >= 0.9  # two interpolations soften the thin arms
    assert model.shift == pytest.approx(shift, abs=0.35)
    still = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(steady=False))
    if np.hypot(*shift) > 2:
        assert _iou(still.apply(shaken), person) < steadied - 0.2  # the coffee photo's edges turn foreground
    assert not still.shift.any()


def test_a_still_camera_is_left_as_it_is(scene):
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    still = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(steady=False))
    for frame in frames:
        assert np.array_equal(model.segment(frame)[0], still.segment(frame)[0])
        assert not model.shift.any()


def test_segment_marks_the_shadow_unsure_not_the_untouched_background(scene):
    bg_frames, frames, person, _ = scene
    model = bg.BackgroundModel.from_frames(bg_frames)
    mask, unsure = model.segment(frames[1])
    assert np.array_equal(mask, model.apply(frames[1]))
    assert not (mask & unsure).any()
    core = np.zeros((H, W), np.uint8)
    cv2.ellipse(core, (230, 215), (40, 10), 0, 0, 360, 1, -1)  # the shadow's dark middle
    core = core.astype(bool) & ~person
    far = np.ones((H, W), bool)
    far[150:, 150:] = False  # nowhere near the shadow
    far &= ~cv2.dilate(person.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert unsure[core].mean() > 0.3  # the rest: foreground to the texture test, dropped by the clean-up
    assert unsure[far].mean() < 0.01


def _grey_scene(grey: float, rows: slice, cols: slice, seed: int):
    """Frames (10, H, W, 3) uint8 of a flat ``grey`` scene, a patch (H, W) bool at ``rows``
    x ``cols``, and ``shot(level)``: a noisy frame of the scene with the patch in grey ``level``."""
    rng = np.random.default_rng(seed)
    base = np.full((H, W, 3), grey, np.float32)
    bg_frames = np.stack([_shot(base, 1.0, rng) for _ in range(10)])
    patch = np.zeros((H, W), bool)
    patch[rows, cols] = True

    def shot(level: float) -> np.ndarray:
        frame = base.copy()
        frame[patch] = level
        return _shot(frame, 1.0, rng)

    return bg_frames, patch, shot


def test_a_dark_patch_of_the_backgrounds_hue_is_unsure():
    """Grey trousers before a lighter grey wall: background to every colour test, unsure."""
    bg_frames, legs, shot = _grey_scene(150.0, slice(120, 220), slice(140, 180), 5)
    mask, unsure = bg.BackgroundModel.from_frames(bg_frames).segment(shot(105.0))  # 0.7: within the shadow ratio
    assert mask[legs].mean() < 0.05
    assert unsure[legs].mean() > 0.95
    assert unsure[~legs].mean() < 0.01


def test_white_shoes_on_a_light_grey_floor_are_the_person():
    """A patch 20% brighter than a grey floor, of the floor's hue: no shadow brightens, so it
    is the person (at the first setting's 35% it was lost); 5% brighter is the floor's noise."""
    bg_frames, shoes, shot = _grey_scene(180.0, slice(200, 215), slice(100, 140), 6)
    model = bg.BackgroundModel.from_frames(bg_frames)
    assert model.segment(shot(216.0))[0][shoes].mean() > 0.95
    assert model.segment(shot(189.0))[0][shoes].mean() < 0.05
    lost = bg.BackgroundModel.from_frames(bg_frames, config=bg.BackgroundConfig(highlight_ratio=1.35))
    assert lost.segment(shot(216.0))[0][shoes].mean() < 0.05


def test_a_walk_across_the_view_is_its_own_background(tmp_path, tiny_mocap):
    """A rendered walk across the view (each pixel shows the person, or their shadow, in at
    most 40% of the frames), its own frames taken as the background's: the person is left
    out of the fit, and the masks are about those of the empty scene's frames."""
    from treemocap.pipeline import shrink_to_track
    from treemocap.synth import SynthConfig, synthesize
    from treemocap.video import read_background

    walk = synthesize(tmp_path / "walk", clip="07_01", mocap_directory=tiny_mocap,
                      config=SynthConfig(width=320, height=240, body="W06", frames=(0, 60), seed=3,
                                         background_frames=8, yaw_deg=90.0, offset=(-1.0, 0.0)))
    truth = np.stack([cv2.imread(str(p), 0) > 127 for p in sorted((walk.path / "masks").iterdir())])
    assert truth.mean(axis=0).max() < 0.4
    own = np.stack(read_background(walk.video, prepare=lambda f, i: shrink_to_track(f)))
    empty = np.stack(read_background(walk.background))

    def iou(model: bg.BackgroundModel) -> float:
        return float(np.mean([_iou(model.segment(f)[0], t) for f, t in zip(own, truth)]))

    clean = iou(bg.BackgroundModel.from_frames(empty))
    robust = bg.BackgroundConfig(fit_outlier_sd=bg.ROBUST_OUTLIER_SD)
    assert iou(bg.BackgroundModel.from_frames(own, config=robust)) > clean - 0.06
    assert iou(bg.BackgroundModel.from_frames(own)) < 0.6 * clean


def test_clean_mask_prefers_the_component_where_the_person_was():
    person = np.zeros((H, W), bool)
    person[60:200, 140:170] = True  # 4,200 px
    lamp = np.zeros((H, W), bool)
    lamp[20:140, 10:110] = True  # a lamp's light, 12,000 px
    near = np.zeros((H, W), bool)
    near[70:190, 150:175] = True  # the last frame's person, a little off

    def kept(out, where):
        return out[where].mean()

    out = bg.clean_mask(person | lamp)
    assert kept(out, lamp) > 0.95 and kept(out, person) == 0  # the largest
    out = bg.clean_mask(person | lamp, prefer=near)
    assert kept(out, person) > 0.95 and kept(out, lamp) == 0
    crumb = np.zeros((H, W), bool)
    crumb[150:160, 150:160] = True  # what is left where the person was: too small to be them
    out = bg.clean_mask(crumb | lamp, prefer=near)
    assert kept(out, lamp) > 0.95 and kept(out, crumb) == 0
