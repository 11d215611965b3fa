"""Colour background model: per-pixel Gaussians on intensity-normalized colour, and foreground masks.

Frames are ``(H, W, 3) uint8`` BGR (OpenCV order); masks are ``(H, W) bool``, True on the person.

Model
-----
Each pixel keeps a Gaussian (diagonal covariance) of its chromaticity ``(r, g) = (R, G) / I``,
``I = R + G + B``, and a Gaussian of its intensity ``I`` (0..765), learnt from frames of the
empty scene after dividing each by its global gain (see below); for frames that may show
the subject, a pixel's samples far from the cluster of most of them can be left out
(:attr:`BackgroundConfig.fit_outlier_sd`). A pixel of a new frame is
foreground when

* its chromaticity is further than :attr:`BackgroundConfig.chroma_threshold` in Mahalanobis
  distance from the background's (the paper's test), or
* its gain-corrected intensity is more than :attr:`BackgroundConfig.intensity_threshold`
  standard deviations off and its ratio to the background lies outside
  ``[shadow_ratio, highlight_ratio]``: a shadow darkens a pixel and keeps its chromaticity, so
  moderate darkening alone is background, or
* the background is textured there and the frame has lost its texture: the normalized
  cross-correlation of frame and background intensity over a small window is under
  :attr:`BackgroundConfig.texture_ncc` while the intensity is
  :attr:`BackgroundConfig.texture_diff` standard deviations off. A shadow scales the texture
  and keeps the correlation; a person in front replaces it, even in the background's own
  colours (dark trousers on grey gravel, skin before a tabby cat's fur). Where the
  texture is strong enough to show through a shadow's noise
  (:attr:`BackgroundConfig.texture_snr`), a darker pixel that lost it is no shadow, and the
  clean-up does not drop it as one. The window reaches past the person: below what the
  colour tests found, the floor's pixels it marks go again (:func:`_peeled`), so that the
  lowest pixel is the feet's; so do, further down (:attr:`BackgroundConfig.shadow_reach`),
  darker pixels whose texture a shadow would drown, a shoe's contact shadow on a floor of
  weak texture.

Unsure pixels (:meth:`BackgroundModel.segment`): background pixels darkened beyond the noise
but within the shadow ratio. They are a cast shadow, or a dark part of the person before a
lighter background of the same hue, which no per-pixel colour test can tell apart; the
clean-up and the silhouette distance treat them as neither sure background nor person.

Under a shadow the chromaticity of a darker pixel is noisier: its chroma variance is scaled by
``1 / ratio**2`` (sensor noise over a smaller intensity). Where the background or the frame is
darker than :attr:`BackgroundConfig.dark_intensity`, chromaticity is meaningless and only the
intensity test is used.

Global gain: an automatic exposure or flickering light scales all intensities. Each frame's
gain is the median ratio ``I / mean_I`` over pixels on a sparse grid whose chromaticity matches
the background (candidates for background; a shadow or the person are a minority there),
clamped to :data:`GAIN_LIMITS`.

White balance: a camera's automatic white balance scales the three channels apart, which
moves every pixel's chromaticity (a 10% shift made the whole frame foreground). Each frame's
channel gains are the medians of ``channel / mean channel`` over the non-dark pixels of the
grid (the person is a minority there too), divided by their mean; where one differs from 1
by more than :data:`WHITE_BALANCE_MIN` the frame is divided by them before the tests.

Camera shake: a camera held in the hand, or on a laptop's wobbling lid, moves the picture by
pixels against the background it was fitted to, and every textured edge turns foreground
(a wander of 1.5 px at 320x240 took the first 300 frames of the bench's `mixed` from 93 to
214 mm). Where the background does not fit the frame (:data:`SHAKE_STRAY_FRACTION`), the
frame's shift is measured by phase correlation of its intensity against the background's,
the last frame's person (grown by :data:`SHAKE_PERSON_MARGIN_PX`) filled flat, and undone
when it is :data:`MIN_SHAKE_PX` or more; the strip the shift brings in from beyond the
picture is background.

Learning (:meth:`BackgroundModel.learn`): the scene changes while a camera runs; the caller
blends frames into the model away from the person's bounding box (``track --adapt``).

Clean-up (:func:`clean_mask`): morphological opening then closing with elliptic kernels, keep
the largest 8-connected component (or, told where the person was, the largest there, unless
it is much smaller) and any others of at least ``keep_fraction`` of its area,
and those the unsure pixels (see :meth:`BackgroundModel.segment`) join to the largest unless
they are small or mostly darker than the background (a shadow's core), then fill holes
(4-connected background regions not touching the image border) smaller than
``max_hole_fraction`` of the silhouette area; larger holes, such as the gap between an arm
akimbo and the torso, stay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numba
import numpy as np

#: Bounds on the per-frame global gain estimate.
GAIN_LIMITS = (0.5, 2.0)
#: Grid step (pixels) of the pixels sampled for the gain estimate.
GAIN_GRID_STEP = 4
#: Fewer sampled background candidates than this leave the gain at 1.
GAIN_MIN_SAMPLES = 32
#: Channel gains (white balance) closer to 1 than this are left alone.
WHITE_BALANCE_MIN = 0.02
#: The shortest interval holding half of a Gaussian's samples, in standard deviations.
SHORTEST_HALF_TO_SD = 1.349
#: :attr:`BackgroundConfig.fit_outlier_sd` for background frames that may show the subject.
ROBUST_OUTLIER_SD = 6.0
#: Fewer background frames than this are fitted without leaving samples out (a median of
#: one or two frames tells nothing of which is the odd one).
MIN_ROBUST_FRAMES = 3
#: Camera shake (:meth:`BackgroundModel.segment`): the picture's shift against the background
#: is undone from this many pixels (a still camera's frames, the last person left out, read
#: at most 0.44 px on the bench's `mixed`) up to this fraction of the picture's width.
MIN_SHAKE_PX = 0.6
MAX_SHAKE_FRACTION = 0.1
#: Pixels around the last frame's person left out of the shift's estimate.
SHAKE_PERSON_MARGIN_PX = 7
#: Learning (:meth:`BackgroundModel.learn`) leaves out the person's bounding box grown by
#: this share of its height above and to the sides, and down to the picture's bottom edge:
#: parts of the person the frame's tests missed (legs before a wall of their colour) lie
#: near the rest or below it and are not learnt as background.
LEARN_MARGIN = 0.25
#: :func:`clean_mask`'s ``prefer``: the component where the person was is kept over a larger
#: one elsewhere down to this share of its area (a smaller one is a fragment of the person
#: left behind, and the person is the larger one).
PREFER_SHARE = 0.2
#: The shift is measured only where this share of the picture or more, away from the last
#: frame's person, reads foreground (a still camera's frames: 0-0.4%, at most 2.7% in 99 of
#: 100, on the bench; a picture wandering by 1-5 px: 3.6-21% in the median).
SHAKE_STRAY_FRACTION = 0.01


@dataclass(frozen=True)
class BackgroundConfig:
    """Thresholds of :class:`BackgroundModel` and :func:`clean_mask`.

    Parameters
    ----------
    chroma_threshold : float
        Mahalanobis distance on ``(r, g)`` above which a pixel is foreground.
    intensity_threshold : float
        Standard deviations of intensity a change must also exceed to count.
    shadow_ratio, highlight_ratio : float
        Intensity ratios to the background still explained as shadow or highlight.
    dark_intensity : float
        ``R + G + B`` below which chromaticity is not used.
    chroma_std_floor : float
        Lower bound on the chromaticity standard deviation.
    intensity_std_floor : float
        Lower bound on the intensity standard deviation, ``R + G + B`` units.
    open_radius, close_radius : int
        Radii (pixels) of the elliptic opening and closing kernels; 0 skips.
    keep_fraction : float
        Components with at least this fraction of the largest one's area are kept; 1 keeps
        the largest only.
    max_hole_fraction : float
        Holes smaller than this fraction of the silhouette area are filled.
    min_join_area : int
        Fewest pixels of a component that unsure pixels join to the largest for it to be
        kept (see :func:`clean_mask`).
    learning_rate : float
        Rate of :meth:`BackgroundModel.update` at background pixels; 0 (default) freezes the
        model.
    texture_ncc : float
        Correlation of frame and background texture under which a changed pixel of a
        textured background is foreground; -1 here and in ``texture_ncc_dark`` turns the
        texture test off.
    texture_ncc_dark : float
        The same for pixels darker than the background, which are more likely a soft
        shadow's edge.
    texture_std : float
        Local standard deviation of the background's intensity (``R + G + B``) from which
        it counts as textured.
    texture_diff : float
        Standard deviations the intensity must be off for the texture test.
    texture_radius : int
        Half-size of the square correlation window, pixels.
    texture_snr : float
        Contrast, in noise standard deviations, from which the background's texture under
        a darker pixel would survive a shadow: the local standard deviation of its
        intensity, scaled by the frame's darkening there, over the pixel's. Where it is
        this strong and the texture is lost, the pixel is no shadow and does not count as
        shade in :func:`clean_mask` (dark grey trousers before lighter gravel); weaker
        texture drowns in a shadow's noise, and its loss proves nothing.
    shadow_reach : int
        Pixels (Chebyshev) below and beside what the colour tests found within which a
        column's lowest pixels that only the texture test found are dropped if they are
        darker than the background but at ``faint_shadow_ratio`` of it or more, and their
        texture is weak (under ``texture_snr``): the contact shadow under a shoe on a
        weakly textured floor, which the texture test alone marks (see :func:`_peeled`).
        Other such pixels go within ``texture_radius`` only.
    faint_shadow_ratio : float
        Least intensity ratio to the background of those pixels: a contact shadow's are
        0.82-0.95 in rendered scenes; dark trousers that only the texture test finds, at
        0.6, keep their bottom rows.
    fit_outlier_sd : float
        In :meth:`BackgroundModel.fit`, a pixel's samples further than this many robust
        standard deviations (from the shortest interval holding half of them, at least the
        floors above) from that interval's middle, in intensity or in chromaticity, are left
        out of its Gaussians. ``inf`` (default, the paper's fit) keeps every sample: a
        recording of the empty scene whose pixels flicker between states (leaves, a screen,
        a codec's ringing) keeps them all in the background. :data:`ROBUST_OUTLIER_SD` is
        for frames that may show the subject (the first frames of a video, or a video of the
        subject moving about given as its own background): someone passing through leaves
        no trace where a pixel shows the background in more than half of them.
    steady : bool
        Undo camera shake in :meth:`BackgroundModel.segment` (see *Camera shake*).
    """

    chroma_threshold: float = 5.0
    intensity_threshold: float = 4.0
    shadow_ratio: float = 0.55
    highlight_ratio: float = 1.15
    dark_intensity: float = 60.0
    chroma_std_floor: float = 0.006
    intensity_std_floor: float = 6.0
    open_radius: int = 1
    close_radius: int = 2
    keep_fraction: float = 1.0
    max_hole_fraction: float = 0.02
    min_join_area: int = 12
    learning_rate: float = 0.0
    texture_ncc: float = 0.4
    texture_ncc_dark: float = 0.25
    texture_std: float = 8.0
    texture_diff: float = 4.0
    texture_radius: int = 2
    texture_snr: float = 3.0
    shadow_reach: int = 6
    faint_shadow_ratio: float = 0.75
    fit_outlier_sd: float = math.inf
    steady: bool = True

    def __post_init__(self) -> None:
        for name in ("chroma_threshold", "intensity_threshold", "chroma_std_floor", "intensity_std_floor",
                     "texture_snr", "fit_outlier_sd"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BackgroundConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.shadow_ratio <= 1 <= self.highlight_ratio:
            raise ValueError("BackgroundConfig needs 0 < shadow_ratio <= 1 <= highlight_ratio")
        if not (-1 <= self.texture_ncc <= 1 and -1 <= self.texture_ncc_dark <= 1) or self.texture_radius < 1:
            raise ValueError("BackgroundConfig needs texture_ncc and texture_ncc_dark in [-1, 1] and "
                             "texture_radius >= 1")
        if not 0 < self.keep_fraction <= 1 or not 0 <= self.max_hole_fraction or not 0 <= self.learning_rate <= 1:
            raise ValueError("BackgroundConfig needs keep_fraction in (0, 1], max_hole_fraction >= 0, "
                             "learning_rate in [0, 1]")
        if self.min_join_area < 1:
            raise ValueError(f"BackgroundConfig.min_join_area must be >= 1, got {self.min_join_area!r}")
        if not 0 < self.faint_shadow_ratio <= 1:
            raise ValueError(f"BackgroundConfig.faint_shadow_ratio must be in (0, 1], got {self.faint_shadow_ratio!r}")
        if self.shadow_reach < 0:
            raise ValueError(f"BackgroundConfig.shadow_reach must be >= 0, got {self.shadow_reach!r}")


def _check_frame(frame: np.ndarray, shape: tuple[int, int] | None = None, name: str = "frame") -> np.ndarray:
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"{name} must be an (H, W, 3) uint8 BGR image, got {frame.dtype} of shape {frame.shape}")
    if shape is not None and frame.shape[:2] != shape:
        raise ValueError(f"{name} is {frame.shape[1]}x{frame.shape[0]} but the background model is "
                         f"{shape[1]}x{shape[0]} (width x height)")
    return np.ascontiguousarray(frame)


# --------------------------------------------------------------------------- kernels


@numba.njit(cache=True)
def _gain(frame, mean_chroma, inv_var, mean_i, chroma_t2, dark, step, min_samples, lo, hi):  # pragma: no cover
    H, W = mean_i.shape
    ratios = np.empty(((H + step - 1) // step) * ((W + step - 1) // step), np.float32)
    n = 0
    for r in range(0, H, step):
        for c in range(0, W, step):
            b = np.float32(frame[r, c, 0])
            g = np.float32(frame[r, c, 1])
            rr = np.float32(frame[r, c, 2])
            i = b + g + rr
            mu = mean_i[r, c]
            if i < dark or mu < dark:
                continue
            dr = rr / i - mean_chroma[r, c, 0]
            dg = g / i - mean_chroma[r, c, 1]
            if dr * dr * inv_var[r, c, 0] + dg * dg * inv_var[r, c, 1] < chroma_t2:
                ratios[n] = i / mu
                n += 1
    if n < min_samples:
        return 1.0
    return min(max(np.median(ratios[:n]), lo), hi)


@numba.njit(cache=True)
def _classify(frame, mean_chroma, inv_var, mean_i, inv_mean_i, inv_std_i, gain, chroma_t2, int_t, shadow,
              highlight, dark, out, unsure, shade):  # pragma: no cover - numba
    # unsure: background by these tests, but darkened beyond the noise as by a shadow;
    # shade: foreground and darker than the background (a shadow's core or rim, dark cloth)
    H, W = mean_i.shape
    one = np.float32(1.0)
    inv_gain = np.float32(1.0 / gain)
    dark_bg = np.float32(dark / gain)
    for r in range(H):
        for c in range(W):
            b = np.float32(frame[r, c, 0])
            g = np.float32(frame[r, c, 1])
            rr = np.float32(frame[r, c, 2])
            i = b + g + rr
            ig = i * inv_gain
            mu = mean_i[r, c]
            q = ig * inv_mean_i[r, c]
            di = (ig - mu) * inv_std_i[r, c]
            if (q < shadow and di < -int_t) or (q > highlight and di > int_t):
                out[r, c] = True
            elif i < dark or mu < dark_bg:
                out[r, c] = False
            else:
                inv = one / i
                dr = rr * inv - mean_chroma[r, c, 0]
                dg = g * inv - mean_chroma[r, c, 1]
                s = min(q, one)
                out[r, c] = (dr * dr * inv_var[r, c, 0] + dg * dg * inv_var[r, c, 1]) * (s * s) > chroma_t2
            unsure[r, c] = not out[r, c] and di < -int_t
            shade[r, c] = out[r, c] and q < one


def _peeled(mask: np.ndarray, colour: np.ndarray, radius: int, soft: np.ndarray | None = None,
            soft_radius: int = 0) -> np.ndarray:
    """``mask`` (H, W) bool less the texture test's reach below what the colour tests found.

    The texture test's window reaches ``radius`` pixels past the person: the floor below
    and beside a shoe loses its pattern with the shoe in the window, and the silhouette's
    lowest row lay 2 px below the true one on textured floors (the depth read 5 cm near at
    3 m). A column's lowest pixel, if the texture test alone found it within ``radius``
    (Chebyshev) of a pixel the colour tests found (``colour``), goes, over and over. So
    does one within ``soft_radius`` of them that is ``soft`` (darker than the background,
    whose weak texture a shadow would drown): the contact shadow under a shoe, which the
    colour tests take for the shadow it is and the texture test marks for 3-6 px on
    concrete. A foot that only the texture test finds keeps what lies further from the
    colour (its own reach cannot be told from it), and a column that runs out of the
    picture's bottom is left as it is.
    """
    def near(r: int) -> np.ndarray:
        k = 2 * r + 1
        return cv2.dilate(colour.view(np.uint8), np.ones((k, k), np.uint8)) > 0

    loose = mask & ~colour
    reach = loose & near(radius)
    if soft is not None and soft_radius > radius:
        reach |= loose & soft & near(soft_radius)
        radius = soft_radius
    out = mask.copy()
    h = mask.shape[0]
    rows = np.arange(h)[:, None]
    for _ in range(radius):
        # each column's lowest pixel, unless on the picture's bottom row (what lies beyond is not known)
        lowest = np.where(out.any(axis=0), h - 1 - np.argmax(out[::-1], axis=0), h - 1)
        gone = reach & (rows == lowest) & (lowest < h - 1)
        if not gone.any():
            break  # nothing more to peel
        out &= ~gone
    return out


def _near_mode(samples: np.ndarray, floor: float, k: float) -> np.ndarray:
    """(N, ...) bool: the samples within ``k`` robust standard deviations (at least ``floor``)
    of the middle of the shortest interval holding half of them (over axis 0).

    The shortest half finds the background's own cluster of a pixel's samples even where
    someone passing through is there in up to half the frames, in colours near the
    background's (their spread would widen a median's absolute deviation).
    """
    n = samples.shape[0]
    h = n // 2 + 1
    ordered = np.sort(samples, axis=0)
    widths = ordered[h - 1:] - ordered[:n - h + 1]
    lo = np.take_along_axis(ordered, np.argmin(widths, axis=0)[None], axis=0)[0]
    width = np.min(widths, axis=0)
    sd = np.maximum(width / SHORTEST_HALF_TO_SD, np.float32(floor))
    return np.abs(samples - (lo + 0.5 * width)) <= k * sd


def _chroma_intensity(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # (..., 3) uint8 BGR -> chroma (..., 2) float32 (r, g) and intensity (...) float32.
    f = frames.astype(np.float32)
    i = f.sum(axis=-1)
    safe = np.maximum(i, 1.0)
    chroma = np.stack([f[..., 2] / safe, f[..., 1] / safe], axis=-1)
    chroma[i < 1.0] = 1.0 / 3.0
    return chroma, i


# --------------------------------------------------------------------------- clean-up


def _ellipse(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _grown(person: np.ndarray) -> np.ndarray | None:
    """A silhouette grown by :data:`SHAKE_PERSON_MARGIN_PX` (None for an empty one)."""
    return cv2.dilate(person.astype(np.uint8), _ellipse(SHAKE_PERSON_MARGIN_PX)) > 0 if person.any() else None


@numba.njit(cache=True, inline="always")
def _find(parent, x):  # pragma: no cover - numba
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@numba.njit(cache=True)
def _run_components(mask, value, reach):  # pragma: no cover - numba
    # Runs of pixels equal to value and their connected components: runs in adjacent rows are
    # joined when their column ranges, widened by reach (1: 8-connectivity, 0: 4), overlap.
    # Returns row, start, end, label per run, the component count, and per component its area
    # and whether it touches the image border.
    H, W = mask.shape
    cap = H * ((W + 1) // 2 + 1)
    row = np.empty(cap, np.int32)
    start = np.empty(cap, np.int32)
    end = np.empty(cap, np.int32)
    parent = np.empty(cap, np.int32)
    n = 0
    prev_lo = 0
    prev_hi = 0
    for r in range(H):
        cur_lo = n
        j = prev_lo
        c = 0
        while c < W:
            if mask[r, c] != value:
                c += 1
                continue
            c0 = c
            while c < W and mask[r, c] == value:
                c += 1
            row[n] = r
            start[n] = c0
            end[n] = c
            parent[n] = n
            while j < prev_hi and end[j] + reach <= c0:
                j += 1
            k = j
            while k < prev_hi and start[k] < c + reach:
                a = _find(parent, k)
                b = _find(parent, n)
                if a != b:
                    parent[max(a, b)] = min(a, b)
                k += 1
            n += 1
        prev_lo, prev_hi = cur_lo, n
    label = np.empty(n, np.int32)
    ids = np.full(n, -1, np.int32)
    m = 0
    for i in range(n):
        root = _find(parent, i)
        if ids[root] < 0:
            ids[root] = m
            m += 1
        label[i] = ids[root]
    area = np.zeros(m, np.int64)
    border = np.zeros(m, np.bool_)
    for i in range(n):
        area[label[i]] += end[i] - start[i]
        if row[i] == 0 or row[i] == H - 1 or start[i] == 0 or end[i] == W:
            border[label[i]] = True
    return row[:n], start[:n], end[:n], label, m, area, border


@numba.njit(cache=True)
def _select_and_fill(mask, bridge, shade, prefer, keep_fraction, prefer_share, max_hole_fraction,
                     min_area):  # pragma: no cover - numba
    # Components of mask at least keep_fraction of the main one, and those that bridge (a
    # superset of mask) joins to it, of min_area, not mostly shade. The main one is the
    # largest, or the largest touching prefer if that has prefer_share of the largest's area
    # (then only components touching prefer count).
    H, W = mask.shape
    out = np.zeros((H, W), np.bool_)
    row, start, end, label, m, area, border = _run_components(mask, 1, 1)
    if m == 0:
        return out
    brow, bstart, bend, blabel, _, _, _ = _run_components(bridge, 1, 1)
    joined = np.empty((H, W), np.int32)
    for i in range(brow.size):
        joined[brow[i], bstart[i]:bend[i]] = blabel[i]
    group = np.full(m, -1, np.int32)
    shaded = np.zeros(m, np.int64)
    touches = np.zeros(m, np.bool_)
    for i in range(row.size):
        k = label[i]
        group[k] = joined[row[i], start[i]]
        for c in range(start[i], end[i]):
            if shade[row[i], c]:
                shaded[k] += 1
            if prefer[row[i], c]:
                touches[k] = True
    main = np.argmax(area)
    preferred = -1
    for k in range(m):
        if touches[k] and area[k] >= prefer_share * area[main] and (preferred < 0 or area[k] > area[preferred]):
            preferred = k
    if preferred >= 0:
        main = preferred
    need = keep_fraction * area[main]
    keep = np.zeros(m, np.bool_)
    total = 0
    for k in range(m):
        keep[k] = (area[k] >= need and (preferred < 0 or touches[k])) \
            or (group[k] == group[main] and area[k] >= min_area and 2 * shaded[k] < area[k])
        if keep[k]:
            total += area[k]
    for i in range(row.size):
        if keep[label[i]]:
            out[row[i], start[i]:end[i]] = True
    if max_hole_fraction <= 0:
        return out
    row, start, end, label, m, area, border = _run_components(out, False, 0)
    limit = max_hole_fraction * total
    for i in range(row.size):
        k = label[i]
        if not border[k] and area[k] < limit:
            out[row[i], start[i]:end[i]] = True
    return out


def clean_mask(mask: np.ndarray, *, config: BackgroundConfig = BackgroundConfig(),
               unsure: np.ndarray | None = None, shade: np.ndarray | None = None,
               prefer: np.ndarray | None = None) -> np.ndarray:
    """Morphological clean-up of a raw foreground mask (see the module docstring).

    Parameters
    ----------
    mask : (H, W) bool ndarray
    config : BackgroundConfig
    unsure : (H, W) bool ndarray, optional
        Background pixels that may be the person (:meth:`BackgroundModel.segment`). A
        component they join to the largest is kept with it (white shoes below grey trousers
        on grey paving) if it has ``config.min_join_area`` pixels, most of them not in
        ``shade``; the unsure pixels themselves are not kept.
    shade : (H, W) bool ndarray, optional
        Pixels of ``mask`` darker than the background (a shadow's core, which the shadow's
        unsure rim joins to the feet, or dark cloth).
    prefer : (H, W) bool ndarray, optional
        Where the person was (the last frame's silhouette, grown): the largest component
        touching it is kept instead of a larger one elsewhere (a lamp's light, a passer-by
        nearer the camera) if it has :data:`PREFER_SHARE` of that one's area.

    Returns
    -------
    (H, W) bool ndarray
        Empty when ``mask`` has no component left after opening.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise ValueError(f"mask must be an (H, W) bool array, got {mask.dtype} of shape {mask.shape}")
    m = np.ascontiguousarray(mask).view(np.uint8)
    if config.open_radius > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _ellipse(config.open_radius))
    if config.close_radius > 0:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _ellipse(config.close_radius))
    unsure, shade, prefer = (_like(a, mask, name) for a, name in ((unsure, "unsure"), (shade, "shade"),
                                                                  (prefer, "prefer")))
    return _select_and_fill(m, m | unsure.view(np.uint8), shade, prefer, float(config.keep_fraction),
                            PREFER_SHARE, float(config.max_hole_fraction), int(config.min_join_area))


def _like(a: np.ndarray | None, mask: np.ndarray, name: str) -> np.ndarray:
    """Optional bool array ``a`` of ``mask``'s shape, contiguous (all False when None)."""
    if a is None:
        return np.zeros(mask.shape, np.bool_)
    a = np.asarray(a)
    if a.shape != mask.shape or a.dtype != np.bool_:
        raise ValueError(f"{name} must be a {mask.shape} bool array, got {a.dtype} of shape {a.shape}")
    return np.ascontiguousarray(a)


# --------------------------------------------------------------------------- model


class BackgroundModel:
    """Per-pixel Gaussian colour background model (see the module docstring).

    Parameters
    ----------
    config : BackgroundConfig

    Attributes
    ----------
    mean_chroma, var_chroma : (H, W, 2) float32 ndarray
        Mean and (floored) variance of ``(r, g)``.
    mean_intensity, std_intensity : (H, W) float32 ndarray
        Mean and (floored) standard deviation of ``R + G + B`` at gain 1.
    gain : float
        Global gain of the last frame given to :meth:`apply`.
    """

    def __init__(self, *, config: BackgroundConfig = BackgroundConfig()) -> None:
        self.config = config
        self.mean_chroma: np.ndarray | None = None
        self.var_chroma: np.ndarray | None = None
        self.mean_intensity: np.ndarray | None = None
        self.std_intensity: np.ndarray | None = None
        self.gain = 1.0
        self.white_balance = np.ones(3)  # the last frame's B, G, R gains (mean 1)
        self.shift = np.zeros(2)  # the last frame's (dx, dy) against the background, pixels (undone)
        self._person: np.ndarray | None = None  # the last frame's person, grown (left out of the shift)
        self._last: tuple | None = None  # the last segmented frame (its shake undone), its mask and seen pixels

    @classmethod
    def from_frames(cls, frames, *, config: BackgroundConfig = BackgroundConfig()) -> BackgroundModel:
        """A model fitted to frames of the empty scene; see :meth:`fit`."""
        return cls(config=config).fit(frames)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the frames the model takes."""
        self._check_fitted()
        return self.mean_intensity.shape

    def _check_fitted(self) -> None:
        if self.mean_intensity is None:
            raise ValueError("the background model is not fitted: call fit(frames) first")

    def fit(self, frames: np.ndarray | Sequence[np.ndarray]) -> BackgroundModel:
        """Learn the per-pixel Gaussians from frames of the empty scene.

        Parameters
        ----------
        frames : (N, H, W, 3) uint8 ndarray or sequence of (H, W, 3) uint8 ndarrays
            BGR, N >= 1; each frame is divided by its global gain (its median ratio to the
            frames' median image on a grid, over the mean of those ratios) before the
            intensity statistics. With :attr:`BackgroundConfig.fit_outlier_sd` finite and
            ``MIN_ROBUST_FRAMES`` frames or more, a pixel's samples far from the cluster of
            most of them are left out of its Gaussians.

        Returns
        -------
        BackgroundModel
            ``self``.
        """
        if isinstance(frames, np.ndarray) and frames.ndim == 4:
            stack = frames
        else:
            frames = list(frames)
            if not frames:
                raise ValueError("frames must hold at least one background frame")
            first = _check_frame(frames[0], name="frames[0]")
            stack = np.stack([_check_frame(f, first.shape[:2], name=f"frames[{k}]") for k, f in enumerate(frames)])
        if stack.dtype != np.uint8 or stack.ndim != 4 or stack.shape[-1] != 3 or stack.shape[0] < 1:
            raise ValueError(f"frames must be (N, H, W, 3) uint8 BGR, got {stack.dtype} of shape {stack.shape}")
        cfg = self.config
        chroma, intensity = _chroma_intensity(stack)
        s = GAIN_GRID_STEP
        # each frame's gain: its median ratio to the frames' median image on the grid, which
        # someone passing through (a minority of each frame's pixels) does not move
        grid = intensity[:, ::s, ::s]
        ratios = grid / np.maximum(np.median(grid, axis=0), np.float32(1.0))
        gains = np.median(ratios.reshape(len(stack), -1), axis=1)
        gains = gains / max(float(gains.mean()), 1e-6)
        gains = np.clip(np.where(gains > 0, gains, 1.0), *GAIN_LIMITS).astype(np.float32)
        intensity /= gains[:, None, None]
        keep = np.ones(intensity.shape, np.float32)
        if len(stack) >= MIN_ROBUST_FRAMES and np.isfinite(cfg.fit_outlier_sd):
            # chromaticity only where it means something (as in the tests: not where dark)
            dark = np.median(intensity, axis=0) < cfg.dark_intensity
            inlier = _near_mode(intensity, cfg.intensity_std_floor, cfg.fit_outlier_sd) \
                & (_near_mode(chroma, cfg.chroma_std_floor, cfg.fit_outlier_sd).all(axis=-1) | dark)
            inlier |= ~inlier.any(axis=0)  # a pixel no sample of which agrees keeps them all
            keep = inlier.astype(np.float32)
        n = keep.sum(axis=0)
        mean_chroma = (chroma * keep[..., None]).sum(axis=0) / n[..., None]
        var_chroma = ((chroma - mean_chroma) ** 2 * keep[..., None]).sum(axis=0) / n[..., None]
        mean_intensity = (intensity * keep).sum(axis=0) / n
        var_intensity = ((intensity - mean_intensity) ** 2 * keep).sum(axis=0) / n
        self.mean_chroma = mean_chroma
        self.var_chroma = np.maximum(var_chroma, np.float32(cfg.chroma_std_floor**2))
        self.mean_intensity = np.maximum(mean_intensity, np.float32(1.0))
        self.std_intensity = np.maximum(np.sqrt(var_intensity), np.float32(cfg.intensity_std_floor))
        self._refresh()
        return self

    def _refresh(self) -> None:
        self._inv_var = np.ascontiguousarray(1.0 / self.var_chroma, dtype=np.float32)
        self._inv_std = np.ascontiguousarray(1.0 / self.std_intensity, dtype=np.float32)
        self._inv_mean = np.ascontiguousarray(1.0 / self.mean_intensity, dtype=np.float32)
        self.mean_chroma = np.ascontiguousarray(self.mean_chroma, dtype=np.float32)
        self.mean_intensity = np.ascontiguousarray(self.mean_intensity, dtype=np.float32)
        mu = self.mean_intensity
        # mean B, G, R on the gain grid (chromaticity times intensity), for the white balance
        s = GAIN_GRID_STEP
        r, g = self.mean_chroma[::s, ::s, 0], self.mean_chroma[::s, ::s, 1]
        self._grid_bgr = np.stack([1.0 - r - g, g, r], axis=-1) * mu[::s, ::s, None]
        self._box_mean = self._box(mu)
        self._box_var = np.maximum(self._box(mu * mu) - self._box_mean**2, 0.0)
        self._textured = self._box_var > np.float32(self.config.texture_std**2)
        self._window = cv2.createHanningWindow(mu.shape[::-1], cv2.CV_32F)  # for the camera's shift

    def _box(self, image: np.ndarray) -> np.ndarray:
        k = 2 * self.config.texture_radius + 1
        return cv2.boxFilter(image, -1, (k, k), borderType=cv2.BORDER_REFLECT)

    def _texture_lost(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H, W) each: textured background whose texture the frame does not show (bool);
        the frame's intensity over the background's (float32); and pixels whose texture a
        shadow would keep (:attr:`BackgroundConfig.texture_snr`, bool)."""
        cfg = self.config
        i = frame.sum(axis=2, dtype=np.float32) * np.float32(1.0 / self.gain)
        mu = self.mean_intensity
        mf = self._box(i)
        var_f = np.maximum(self._box(i * i) - mf * mf, 0.0)
        cov = self._box(i * mu) - mf * self._box_mean
        ncc = cov / np.sqrt(var_f * self._box_var + np.float32(1e-6))
        changed = np.abs(i - mu) > np.float32(cfg.texture_diff) * self.std_intensity
        ratio = i * self._inv_mean
        limit = np.where(ratio < 1, np.float32(cfg.texture_ncc_dark), np.float32(cfg.texture_ncc))
        scale = mf / np.maximum(self._box_mean, np.float32(1.0))
        strong = scale * scale * self._box_var > np.float32(cfg.texture_snr**2) * self.std_intensity**2
        return self._textured & changed & (ncc < limit), ratio, strong

    def estimate_gain(self, frame: np.ndarray) -> float:
        """Global gain of a frame relative to the background (1 = unchanged).

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray

        Returns
        -------
        float
        """
        self._check_fitted()
        frame = _check_frame(frame, self.shape)
        return self._gain(frame)

    def _gain(self, frame: np.ndarray) -> float:
        cfg = self.config
        return float(_gain(frame, self.mean_chroma, self._inv_var, self.mean_intensity,
                           np.float32(cfg.chroma_threshold**2), np.float32(cfg.dark_intensity),
                           GAIN_GRID_STEP, GAIN_MIN_SAMPLES, *GAIN_LIMITS))

    def _balanced(self, frame: np.ndarray) -> np.ndarray:
        """``frame`` divided by its channel gains against the background (see *White balance*); sets :attr:`white_balance`."""
        s = GAIN_GRID_STEP
        grid = frame[::s, ::s].astype(np.float32)
        bright = (grid.sum(axis=2) >= self.config.dark_intensity) & (self._grid_bgr.sum(axis=2) >= self.config.dark_intensity)
        self.white_balance = np.ones(3)
        if bright.sum() < GAIN_MIN_SAMPLES:
            return frame
        wb = np.median(grid[bright] / np.maximum(self._grid_bgr[bright], 1.0), axis=0)
        wb = wb / wb.mean()
        if np.abs(wb - 1.0).max() <= WHITE_BALANCE_MIN or not np.all(np.isfinite(wb)) or wb.min() <= 0:
            return frame
        self.white_balance = wb
        return np.clip(frame / wb.astype(np.float32) + np.float32(0.5), 0, 255).astype(np.uint8)

    def raw_mask(self, frame: np.ndarray) -> np.ndarray:
        """Per-pixel foreground test, before clean-up; sets :attr:`gain`.

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray
            BGR, the model's size.

        Returns
        -------
        (H, W) bool ndarray
        """
        return self._raw(frame)[0]

    def _raw(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`raw_mask`, the pixels darkened as by a shadow that it left as background, and
        its foreground pixels that are darker than the background."""
        self._check_fitted()
        frame = self._balanced(_check_frame(frame, self.shape))
        cfg = self.config
        self.gain = self._gain(frame)
        out = np.empty(self.shape, np.bool_)
        unsure = np.empty(self.shape, np.bool_)
        shade = np.empty(self.shape, np.bool_)
        _classify(frame, self.mean_chroma, self._inv_var, self.mean_intensity, self._inv_mean, self._inv_std,
                  self.gain, np.float32(cfg.chroma_threshold**2), np.float32(cfg.intensity_threshold),
                  np.float32(cfg.shadow_ratio), np.float32(cfg.highlight_ratio),
                  np.float32(cfg.dark_intensity), out, unsure, shade)
        if max(cfg.texture_ncc, cfg.texture_ncc_dark) > -1:
            lost, ratio, strong = self._texture_lost(frame)
            darker = ratio < 1
            faint = lost & darker & (ratio >= cfg.faint_shadow_ratio) & ~strong  # as a contact shadow
            out = _peeled(out | lost, out, cfg.texture_radius, faint, cfg.shadow_reach)
            shade = (shade | (lost & darker)) & ~(lost & strong) & out
        return out, unsure, shade

    def apply(self, frame: np.ndarray) -> np.ndarray:
        """The person's silhouette in a frame.

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray
            BGR, the model's size.

        Returns
        -------
        (H, W) bool ndarray
            :meth:`raw_mask` after :func:`clean_mask` (the mask of :meth:`segment`).
        """
        return self.segment(frame)[0]

    def segment(self, frame: np.ndarray, prefer: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The person's silhouette in a frame and the background pixels it is unsure of.

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray
            BGR, the model's size.
        prefer : (H, W) bool ndarray, optional
            The person's last known silhouette (of a frame a pose fitted): the component
            near it is the person, though another be larger (see :func:`clean_mask`).

        Returns
        -------
        mask : (H, W) bool ndarray
            As :meth:`apply`.
        unsure : (H, W) bool ndarray
            Pixels outside ``mask`` darker than the background beyond its noise but not
            enough to rule out a shadow: a cast shadow, or a dark part of the person (dark
            trousers before a lighter wall of the same hue) that the colour tests cannot
            tell from one.
        """
        frame = _check_frame(frame, self.shape)
        self.shift = np.zeros(2)
        raw = self._raw(frame)
        found, inside = None, None
        near = None if prefer is None else _grown(_like(prefer, raw[0], "prefer"))
        if self.config.steady:
            if self._person is None:  # a first look, to leave the person out of the shift
                found = self._finish(*raw, None, near)
                self._person = _grown(found[0])
            stray = raw[0] if self._person is None else raw[0] & ~self._person
            if stray.mean() >= SHAKE_STRAY_FRACTION:  # the background does not fit the frame
                shift = self.camera_shift(frame, self._person)
                h, w = self.shape
                if MIN_SHAKE_PX <= np.hypot(*shift) and np.abs(shift).max() <= MAX_SHAKE_FRACTION * w:
                    self.shift = shift
                    M = np.array([[1.0, 0.0, -shift[0]], [0.0, 1.0, -shift[1]]])
                    frame = cv2.warpAffine(frame, M, (w, h), flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_REPLICATE)
                    inside = cv2.warpAffine(np.ones((h, w), np.uint8), M, (w, h), flags=cv2.INTER_NEAREST,
                                            borderValue=0) > 0
                    found = self._finish(*self._raw(frame), inside, near)
        if found is None:
            found = self._finish(*raw, None, near)
        self._person = _grown(found[0])
        self._last = (frame, found[0], inside)
        return found

    def learn(self, rate: float) -> None:
        """Blend the frame last given to :meth:`segment` into the model, away from its person.

        The scene changes while a camera runs: the daylight moves, a lamp goes on, a chair is
        moved, and what the model does not know turns foreground for good. At ``rate``
        (:meth:`update`) the pixels outside the person's bounding box (see
        :data:`LEARN_MARGIN`) take the frame's colour (with its shake undone;
        the strip the shift brought in from beyond the picture is left alone).

        Parameters
        ----------
        rate : float
            In [0, 1]; 0 does nothing.
        """
        if self._last is None or rate == 0:
            return
        frame, mask, inside = self._last
        keep_out = np.zeros(mask.shape, np.bool_) if inside is None else ~inside
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if rows.size:
            m = int(math.ceil(LEARN_MARGIN * (rows[-1] - rows[0] + 1)))
            keep_out[max(rows[0] - m, 0):, max(cols[0] - m, 0):cols[-1] + m + 1] = True
        self.update(frame, keep_out, rate=rate)

    def _finish(self, raw: np.ndarray, unsure: np.ndarray, shade: np.ndarray,
                inside: np.ndarray | None, near: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`segment`'s mask and unsure pixels from :meth:`_raw`'s, foreground only ``inside`` (None: anywhere),
        the component ``near`` preferred (:func:`clean_mask`)."""
        if inside is not None:
            raw = raw & inside
            unsure = unsure & inside
        mask = clean_mask(raw, config=self.config, unsure=unsure, shade=shade, prefer=near)
        return mask, unsure & ~mask

    def camera_shift(self, frame: np.ndarray, person: np.ndarray | None = None) -> np.ndarray:
        """How far the picture of ``frame`` lies moved against the background, pixels.

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray
        person : (H, W) bool ndarray, optional
            Pixels to leave out (filled flat), where the person may be.

        Returns
        -------
        (2,) float64 ndarray
            ``(dx, dy)``: the frame shows a background point ``dx`` pixels to the right of and
            ``dy`` below where the background shows it.
        """
        self._check_fitted()
        frame = _check_frame(frame, self.shape)
        i = cv2.transform(frame.astype(np.float32), np.ones((1, 3), np.float32))  # B + G + R
        if person is not None and not person.all():
            # a flat patch has no structure to correlate (the background's own there would
            # pull the shift to 0)
            i = np.where(person, np.float32(i[~person].mean()), i)
        (dx, dy), _ = cv2.phaseCorrelate(self.mean_intensity, i, self._window)
        return np.array([dx, dy])

    def update(self, frame: np.ndarray, mask: np.ndarray, *, rate: float | None = None) -> None:
        """Blend a frame into the model at its background pixels (running mean and variance).

        Parameters
        ----------
        frame : (H, W, 3) uint8 ndarray
        mask : (H, W) bool ndarray
            Foreground of ``frame`` (these pixels are left alone).
        rate : float, optional
            Learning rate in [0, 1]; :attr:`BackgroundConfig.learning_rate` by default, and
            0 does nothing. The frame is white-balanced and its intensity divided by its
            estimated gain first.
        """
        self._check_fitted()
        frame = _check_frame(frame, self.shape)
        mask = np.asarray(mask)
        if mask.shape != self.shape or mask.dtype != np.bool_:
            raise ValueError(f"mask must be a {self.shape} bool array, got {mask.dtype} of shape {mask.shape}")
        rho = self.config.learning_rate if rate is None else float(rate)
        if not 0 <= rho <= 1:
            raise ValueError(f"rate must be in [0, 1], got {rho!r}")
        if rho == 0:
            return
        cfg = self.config
        frame = self._balanced(frame)
        chroma, intensity = _chroma_intensity(frame)
        intensity /= np.float32(self._gain(frame))
        w = np.where(mask, 0.0, rho).astype(np.float32)
        dc = chroma - self.mean_chroma
        self.mean_chroma = self.mean_chroma + w[..., None] * dc
        self.var_chroma = np.maximum((1 - w[..., None]) * self.var_chroma + w[..., None] * dc * dc,
                                     np.float32(cfg.chroma_std_floor**2))
        di = intensity - self.mean_intensity
        self.mean_intensity = np.maximum(self.mean_intensity + w * di, np.float32(1.0))
        var_i = (1 - w) * self.std_intensity**2 + w * di * di
        self.std_intensity = np.maximum(np.sqrt(var_i), np.float32(cfg.intensity_std_floor))
        self._refresh()


def mog2_masks(bg_frames, frames, *, config: BackgroundConfig = BackgroundConfig(),
               var_threshold: float = 16.0, detect_shadows: bool = True) -> np.ndarray:
    """OpenCV MOG2 masks for comparison, trained on the same background frames.

    MOG2 learns from ``bg_frames`` (history = their number), is then frozen (learning rate 0)
    for ``frames``; shadow pixels count as background; the masks get the same
    :func:`clean_mask` as :meth:`BackgroundModel.apply`.

    Parameters
    ----------
    bg_frames : (N, H, W, 3) uint8 ndarray or sequence of (H, W, 3) uint8 ndarrays
    frames : (M, H, W, 3) uint8 ndarray or sequence of (H, W, 3) uint8 ndarrays
    config : BackgroundConfig
        For the clean-up.
    var_threshold : float
        MOG2's squared Mahalanobis threshold.
    detect_shadows : bool

    Returns
    -------
    (M, H, W) bool ndarray
    """
    bg_frames, frames = list(bg_frames), list(frames)
    if not bg_frames:
        raise ValueError("bg_frames must hold at least one frame")
    shape = _check_frame(bg_frames[0], name="bg_frames[0]").shape[:2]
    mog = cv2.createBackgroundSubtractorMOG2(history=len(bg_frames), varThreshold=var_threshold,
                                             detectShadows=detect_shadows)
    for k, f in enumerate(bg_frames):
        mog.apply(_check_frame(f, shape, name=f"bg_frames[{k}]"), learningRate=-1)
    out = np.zeros((len(frames), *shape), np.bool_)
    for k, f in enumerate(frames):
        fg = mog.apply(_check_frame(f, shape, name=f"frames[{k}]"), learningRate=0)
        out[k] = clean_mask(fg == 255, config=config)
    return out
