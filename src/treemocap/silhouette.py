"""Silhouettes as (H, W) bool masks, their row runs, weight maps and the three distances.

The likelihood of a pose compares the observed silhouette ``S_i`` with a model silhouette
``S_m`` by a weighted XOR over a fixed window ``w`` (paper, section 2.2, eq. 4-7)::

    d(S_i, S_m) = 1 / |w| * sum_{k in w} [S_i(k) != S_m(k)] * d(k)

with one of three per-pixel weights ``d(k)``, all computed from the observed silhouette:

* ``"xor"`` (eq. 4): ``d(k) = 1``.
* ``"wxor"`` (Chen's core-weighted XOR, eq. 5-6): ``d(k) = D(S_i)(k) + alpha * D(~S_i)(k)``.
* ``"nwxor"`` (the paper's normalized core-weighted XOR, eq. 7):
  ``d(k) = D(S_i)(k) + alpha * D(~S_i)(k) / (D(~S_i)(k) + D(S_skl)(k))``.

Observed background pixels that the background model marks unsure (they may be a dark part
of the person read as shadow) have ``d(k)`` multiplied by ``DistanceConfig.unsure_weight``.

``D(S_i)`` is the Euclidean distance transform of the silhouette: zero inside, the distance
in pixels to the nearest silhouette pixel outside. ``D(~S_i)`` is zero outside and, inside,
the distance to the nearest background pixel. ``S_skl`` is the shape skeleton, the ridge of
``D(~S_i)`` (see :func:`shape_skeleton`), and ``D(S_skl)`` the distance to it. Every
skeleton pixel thus gets the weight ``alpha`` under ``"nwxor"``, whatever the thickness of
the body part; under ``"wxor"`` it gets ``alpha`` times the local half-width. The paper's
prose writes the denominator as ``D(S_i) + D(S_skl)``, which is zero-over-skeleton-distance
inside the silhouette; we follow eq. 7 (``D(~S_i) + D(S_skl)``), the distance from the
contour through the pixel to the skeleton.

Convention
----------
Images are indexed ``[row, col]``; an offset ``(dx, dy)`` moves a model silhouette ``dx``
columns right and ``dy`` rows down. The window ``w`` is the whole image of the pyramid
level, ``|w| = H * W``, so distances of all model silhouettes for one frame and level are
comparable, and XOR distances are fractions of the image. Distance transforms are in
pixels of their level. The image border is not a contour: a silhouette cut off by the
image edge keeps its core weights up to the edge (as OpenCV and SciPy distance
transforms do). Model pixels that an offset moves outside the image count as observed
background, with the weight of the nearest image pixel (edge replication); the fast and the
reference paths use this one definition.

Distance transforms are exact Euclidean ones (Felzenszwalb and Huttenlocher's lower envelope
of parabolas) in Numba, equal to ``scipy.ndimage.distance_transform_edt`` and, here, faster
than single-threaded ``cv2.distanceTransform(..., DIST_MASK_PRECISE)``; the inner terms are
computed on the silhouette's bounding box only.

Silhouettes that are empty or fill the whole image have no contour; their weight map is 1
everywhere (plain XOR) for every kind.

Fast evaluation
---------------
For a fixed weight map ``W``::

    sum_k W(k) [S_i(k) != S_m(k)] = sum_k W(k) S_i(k) + sum_{k in S_m} W(k) (1 - 2 S_i(k))

so with ``A = W * (1 - 2 S_i)`` and its prefix sums ``P`` along rows (float64, a leading
zero column, padded by a margin for offsets), a model silhouette stored as row runs
``(row, start, end)`` costs ``(C + sum_runs P[row, end] - P[row, start]) / |w|``, with
``C = sum W * S_i``. :class:`FrameWeights` holds ``P`` and ``C`` per level for one frame,
:func:`distances` evaluates batches of :class:`Runs` in Numba, and
:func:`distance_reference` is the per-pixel definition that pins it down.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import cv2
import numba
import numpy as np

#: Pyramid level shapes ``(rows, cols)``, coarse to fine: the tree levels 1 to 3 of the paper.
LEVEL_SHAPES = ((60, 80), (120, 160), (240, 320))
#: Downsampling factor of each level relative to the finest.
LEVEL_FACTORS = (4, 2, 1)
#: A coarse pixel is foreground when at least this fraction of its fine pixels is.
PYRAMID_THRESHOLD = 0.5
#: The weight of mismatches inside the silhouette (Chen et al. use 5; the paper keeps it).
DEFAULT_ALPHA = 5.0
#: Weight factor of observed background pixels the background model was unsure of.
DEFAULT_UNSURE_WEIGHT = 0.3
#: The silhouette distances, named as on the command line.
DISTANCE_KINDS = ("xor", "wxor", "nwxor")
#: A skeleton pixel is a local maximum of D(~S) along some line with second difference at least
#: this (pixels); 1 on the axis of any bar of width >= 1, below 0.5 on the flanks of a blob.
RIDGE_MIN_CURVATURE = 0.5
#: Default largest offset (pixels of a level) that :func:`distances` may shift a silhouette by.
DEFAULT_MAX_OFFSET = 8
#: Rows and columns of a silhouette must fit in int16.
_MAX_SIDE = np.iinfo(np.int16).max

DistanceKind = Literal["xor", "wxor", "nwxor"]


@dataclass(frozen=True)
class DistanceConfig:
    """Which silhouette distance to use.

    Parameters
    ----------
    kind : {"xor", "wxor", "nwxor"}
        Plain XOR (eq. 4), core-weighted XOR (eq. 5-6) or normalized core-weighted XOR
        (eq. 7, the default).
    alpha : float
        Weight of misses inside the silhouette relative to the outside distance term; 5 as in
        Chen et al. and the paper.
    unsure_weight : float
        Factor on the weight of observed background pixels marked unsure (see
        :func:`level_weights`): 1 trusts them as background, 0 ignores them.
    """

    kind: DistanceKind = "nwxor"
    alpha: float = DEFAULT_ALPHA
    unsure_weight: float = DEFAULT_UNSURE_WEIGHT

    def __post_init__(self) -> None:
        if self.kind not in DISTANCE_KINDS:
            raise ValueError(f"distance kind must be one of {DISTANCE_KINDS}, got {self.kind!r}")
        if not np.isfinite(self.alpha) or self.alpha < 0:
            raise ValueError(f"distance alpha must be a finite number >= 0, got {self.alpha!r}")
        if not 0.0 <= self.unsure_weight <= 1.0:
            raise ValueError(f"unsure_weight must be in [0, 1], got {self.unsure_weight!r}")


# --------------------------------------------------------------------------- validation


def _check_mask(mask: np.ndarray, name: str = "mask") -> np.ndarray:
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise ValueError(f"{name} must be an (H, W) bool array, got {mask.dtype} of shape {mask.shape}")
    if min(mask.shape) < 1 or max(mask.shape) > _MAX_SIDE:
        raise ValueError(f"{name} sides must be between 1 and {_MAX_SIDE}, got shape {mask.shape}")
    return np.ascontiguousarray(mask)


# --------------------------------------------------------------------------- pyramid


@numba.njit(cache=True)
def _block_majority(mask, factor, threshold):  # pragma: no cover - numba
    H, W = mask.shape
    h, w = H // factor, W // factor
    need = threshold * factor * factor
    out = np.empty((h, w), np.bool_)
    for rr in range(h):
        for cc in range(w):
            n = 0
            for r in range(rr * factor, rr * factor + factor):
                for c in range(cc * factor, cc * factor + factor):
                    n += mask[r, c]
            out[rr, cc] = n >= need
    return out


def downsample(mask: np.ndarray, factor: int) -> np.ndarray:
    """Downsample a mask by area averaging and a 0.5 threshold.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        H and W divisible by ``factor``.
    factor : int
        Block side in pixels.

    Returns
    -------
    (H // factor, W // factor) bool ndarray
        True where at least half (:data:`PYRAMID_THRESHOLD`) of the block is True; a tie
        counts as foreground.
    """
    mask = _check_mask(mask)
    if factor < 1 or mask.shape[0] % factor or mask.shape[1] % factor:
        raise ValueError(f"mask shape {mask.shape} must be divisible by factor {factor}")
    if factor == 1:
        return mask.copy()
    return _block_majority(mask, factor, PYRAMID_THRESHOLD)


def pyramid(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three pyramid levels of a fine silhouette, coarse to fine.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        The finest level, normally 240 x 320 (:data:`LEVEL_SHAPES`); H and W divisible by 4.

    Returns
    -------
    tuple of (H/4, W/4), (H/2, W/2), (H, W) bool ndarrays
        Each coarse pixel is the area average of its block thresholded at 0.5
        (:func:`downsample`, here via ``cv2.resize`` with ``INTER_AREA``, which is the exact
        block mean for integer factors); both coarse levels come from the finest one directly.
    """
    mask = _check_mask(mask)
    if mask.shape[0] % 4 or mask.shape[1] % 4:
        raise ValueError(f"mask shape must be divisible by 4, got {mask.shape}")
    H, W = mask.shape
    f = mask.astype(np.float32)
    # INTER_AREA with an integer factor is the exact block mean (k / 4 and k / 16 in float32).
    half = cv2.resize(f, (W // 2, H // 2), interpolation=cv2.INTER_AREA)
    quarter = cv2.resize(f, (W // 4, H // 4), interpolation=cv2.INTER_AREA)
    return quarter >= PYRAMID_THRESHOLD, half >= PYRAMID_THRESHOLD, mask.copy()


# --------------------------------------------------------------------------- row runs


@dataclass(frozen=True, eq=False)
class Runs:
    """A batch of N silhouettes of one shape as horizontal runs of foreground pixels.

    Run ``j`` covers pixels ``[row[j], start[j]:end[j]]``; the runs of silhouette ``i`` are
    ``offsets[i]:offsets[i + 1]``, sorted by row then column, never empty or touching.

    Attributes
    ----------
    row, start, end : (R,) int16 ndarray
        Row, first column and one-past-last column of each run.
    offsets : (N + 1,) int64 ndarray
        Start of each silhouette's runs; ``offsets[0] == 0``, ``offsets[-1] == R``.
    shape : tuple of int
        ``(H, W)`` of the masks.
    """

    row: np.ndarray
    start: np.ndarray
    end: np.ndarray
    offsets: np.ndarray
    shape: tuple[int, int]
    _flat: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("row", "start", "end"):
            a = getattr(self, name)
            if a.dtype != np.int16 or a.ndim != 1:
                raise ValueError(f"Runs.{name} must be a 1-D int16 array, got {a.dtype} {a.shape}")
        if not (self.row.shape == self.start.shape == self.end.shape):
            raise ValueError("Runs.row, start and end must have the same length")
        o = self.offsets
        if o.dtype != np.int64 or o.ndim != 1 or o.size < 1 or o[0] != 0 or o[-1] != self.row.size:
            raise ValueError("Runs.offsets must be int64 (N + 1,) from 0 to the number of runs")
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))

    def __len__(self) -> int:
        return self.offsets.size - 1

    @property
    def n_runs(self) -> int:
        """Total number of runs R."""
        return int(self.row.size)

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays, bytes."""
        return self.row.nbytes + self.start.nbytes + self.end.nbytes + self.offsets.nbytes

    def flat_positions(self, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """Each run's start and end as positions in a row-major table of row length ``stride``.

        Kept after the first call for a stride (8 bytes a run): a batch scored whole at
        one offset (the top level, every frame) then reads two positions a run instead of
        three coordinates.

        Returns
        -------
        start, end : (R,) int32 ndarray
            ``row * stride + start`` and ``row * stride + end``.
        """
        if stride not in self._flat:
            if self.shape[0] * stride >= 2 ** 31:
                raise ValueError(f"a table of {self.shape[0]} rows of {stride} is too large for int32 positions")
            first = self.row.astype(np.int32) * np.int32(stride)
            self._flat[stride] = (first + self.start, first + self.end)
        return self._flat[stride]

    def subset(self, indices: np.ndarray | Sequence[int]) -> Runs:
        """The silhouettes ``indices`` (any order, repeats allowed) as a new batch.

        Parameters
        ----------
        indices : (M,) int array-like

        Returns
        -------
        Runs
            With ``M`` silhouettes.
        """
        idx = _check_indices(indices, len(self))
        lo = self.offsets[idx]
        counts = self.offsets[idx + 1] - lo
        new_offsets = np.zeros(idx.size + 1, np.int64)
        np.cumsum(counts, out=new_offsets[1:])
        take = np.repeat(lo - new_offsets[:-1], counts) + np.arange(new_offsets[-1], dtype=np.int64)
        return Runs(self.row[take], self.start[take], self.end[take], new_offsets, self.shape)


def _check_indices(indices, n: int) -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
        raise ValueError(f"indices must be a 1-D integer array, got {idx.dtype} of shape {idx.shape}")
    idx = idx.astype(np.int64, copy=False)
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"indices must lie in [0, {n}), got range [{idx.min()}, {idx.max()}]")
    return idx


@numba.njit(cache=True)
def _count_runs(masks):  # pragma: no cover - numba
    N, H, W = masks.shape
    counts = np.zeros(N, np.int64)
    for i in range(N):
        n = 0
        for r in range(H):
            prev = False
            for c in range(W):
                v = masks[i, r, c]
                if v and not prev:
                    n += 1
                prev = v
        counts[i] = n
    return counts


@numba.njit(cache=True)
def _fill_runs(masks, offsets, row, start, end):  # pragma: no cover - numba
    N, H, W = masks.shape
    for i in range(N):
        j = offsets[i]
        for r in range(H):
            c = 0
            while c < W:
                if masks[i, r, c]:
                    c0 = c
                    while c < W and masks[i, r, c]:
                        c += 1
                    row[j] = r
                    start[j] = c0
                    end[j] = c
                    j += 1
                else:
                    c += 1


def masks_to_runs(masks: np.ndarray) -> Runs:
    """Encode a batch of masks as row runs.

    Parameters
    ----------
    masks : (N, H, W) bool ndarray
        H and W at most 32767.

    Returns
    -------
    Runs
    """
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.dtype != np.bool_:
        raise ValueError(f"masks must be an (N, H, W) bool array, got {masks.dtype} of shape {masks.shape}")
    if max(masks.shape[1:]) > _MAX_SIDE:
        raise ValueError(f"mask sides must be at most {_MAX_SIDE}, got shape {masks.shape[1:]}")
    masks = np.ascontiguousarray(masks)
    counts = _count_runs(masks)
    offsets = np.zeros(masks.shape[0] + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    R = int(offsets[-1])
    row, start, end = (np.empty(R, np.int16) for _ in range(3))
    _fill_runs(masks, offsets, row, start, end)
    return Runs(row, start, end, offsets, (masks.shape[1], masks.shape[2]))


@numba.njit(cache=True)
def _paint_runs(offsets, row, start, end, out):  # pragma: no cover - numba
    for i in range(offsets.size - 1):
        for j in range(offsets[i], offsets[i + 1]):
            for c in range(start[j], end[j]):
                out[i, row[j], c] = True


def runs_to_masks(runs: Runs, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Decode row runs into masks.

    Parameters
    ----------
    runs : Runs
    shape : (H, W), optional
        Defaults to ``runs.shape``; must hold every run.

    Returns
    -------
    (N, H, W) bool ndarray
    """
    H, W = runs.shape if shape is None else (int(shape[0]), int(shape[1]))
    if runs.n_runs and (runs.row.max() >= H or runs.end.max() > W or runs.row.min() < 0 or runs.start.min() < 0):
        raise ValueError(f"runs of shape {runs.shape} do not fit in shape {(H, W)}")
    out = np.zeros((len(runs), H, W), np.bool_)
    _paint_runs(runs.offsets, runs.row, runs.start, runs.end, out)
    return out


def concatenate_runs(batches: Sequence[Runs]) -> Runs:
    """Join batches of the same shape into one, in order.

    Parameters
    ----------
    batches : sequence of Runs

    Returns
    -------
    Runs
    """
    if not batches:
        raise ValueError("batches must hold at least one Runs")
    shape = batches[0].shape
    for b in batches:
        if b.shape != shape:
            raise ValueError(f"all batches must have shape {shape}, got {b.shape}")
    counts = np.concatenate([np.diff(b.offsets) for b in batches])
    offsets = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    return Runs(
        np.concatenate([b.row for b in batches]),
        np.concatenate([b.start for b in batches]),
        np.concatenate([b.end for b in batches]),
        offsets,
        shape,
    )


_RUN_FIELDS = ("row", "start", "end", "offsets")


def runs_to_arrays(runs: Runs, *, prefix: str = "") -> dict[str, np.ndarray]:
    """Runs as plain arrays, for ``np.savez`` (no pickles).

    Parameters
    ----------
    runs : Runs
    prefix : str
        Prepended to every key, to store several batches (e.g. pyramid levels) in one file.

    Returns
    -------
    dict of str to ndarray
        Keys ``row, start, end`` (int16), ``offsets`` (int64) and ``shape`` ((2,) int64).
    """
    out = {prefix + name: getattr(runs, name) for name in _RUN_FIELDS}
    out[prefix + "shape"] = np.array(runs.shape, np.int64)
    return out


def runs_from_arrays(arrays, *, prefix: str = "") -> Runs:
    """Inverse of :func:`runs_to_arrays`; accepts a dict or an opened ``.npz``.

    Parameters
    ----------
    arrays : mapping of str to ndarray
    prefix : str

    Returns
    -------
    Runs
    """
    missing = [prefix + k for k in (*_RUN_FIELDS, "shape") if prefix + k not in arrays]
    if missing:
        raise ValueError(f"runs arrays lack keys {missing}")
    shape = np.asarray(arrays[prefix + "shape"])
    return Runs(*(np.asarray(arrays[prefix + k]) for k in _RUN_FIELDS), (int(shape[0]), int(shape[1])))


def runs_area(runs: Runs) -> np.ndarray:
    """Pixel count of each silhouette.

    Returns
    -------
    (N,) int64 ndarray
    """
    cum = np.zeros(runs.n_runs + 1, np.int64)
    np.cumsum(runs.end.astype(np.int64) - runs.start, out=cum[1:])
    return cum[runs.offsets[1:]] - cum[runs.offsets[:-1]]


@numba.njit(cache=True)
def _bboxes(offsets, row, start, end, out):  # pragma: no cover - numba
    for i in range(offsets.size - 1):
        lo, hi = offsets[i], offsets[i + 1]
        if lo == hi:
            continue
        c0 = start[lo]
        c1 = end[lo]
        for j in range(lo, hi):
            c0 = min(c0, start[j])
            c1 = max(c1, end[j])
        out[i, 0] = row[lo]
        out[i, 1] = c0
        out[i, 2] = row[hi - 1] + 1
        out[i, 3] = c1


def runs_bbox(runs: Runs) -> np.ndarray:
    """Bounding box of each silhouette.

    Returns
    -------
    (N, 4) int64 ndarray
        ``(row0, col0, row1, col1)`` with exclusive ends, so the box is
        ``mask[row0:row1, col0:col1]``; all zeros for an empty silhouette.
    """
    out = np.zeros((len(runs), 4), np.int64)
    _bboxes(runs.offsets, runs.row, runs.start, runs.end, out)
    return out


# --------------------------------------------------------------------------- distance transforms


@numba.njit(cache=True)
def _edt_rows(f, out, v, z):  # pragma: no cover - numba
    # Felzenszwalb-Huttenlocher lower envelope of parabolas along each row of squared column
    # distances f (inf where a column has no feature); writes Euclidean distances to out.
    H, W = f.shape
    for r in range(H):
        k = -1
        for q in range(W):
            fq = f[r, q]
            if fq == np.inf:
                continue
            hq = fq + q * q
            s = -np.inf
            while k >= 0:
                p = v[k]
                s = (hq - (f[r, p] + p * p)) / (2.0 * (q - p))
                if s <= z[k]:
                    k -= 1
                else:
                    break
            k += 1
            v[k] = q
            z[k] = s if k > 0 else -np.inf
        if k < 0:
            for q in range(W):
                out[r, q] = np.inf
            continue
        j = 0
        for q in range(W):
            while j < k and z[j + 1] < q:
                j += 1
            p = v[j]
            out[r, q] = np.sqrt((q - p) * (q - p) + f[r, p])


@numba.njit(cache=True)
def _edt(features):  # pragma: no cover - numba
    # Euclidean distance from every pixel to the nearest True pixel of features; inf if none.
    H, W = features.shape
    g = np.empty((H, W), np.float64)
    big = np.inf
    for c in range(W):
        g[0, c] = 0.0 if features[0, c] else big
    for r in range(1, H):
        for c in range(W):
            g[r, c] = 0.0 if features[r, c] else g[r - 1, c] + 1.0
    for r in range(H - 2, -1, -1):
        for c in range(W):
            d = g[r + 1, c] + 1.0
            if d < g[r, c]:
                g[r, c] = d
    for r in range(H):
        for c in range(W):
            g[r, c] = g[r, c] * g[r, c]
    out = np.empty((H, W), np.float32)
    v = np.empty(W, np.int64)
    z = np.empty(W, np.float64)
    _edt_rows(g, out, v, z)
    return out


def distance_transform(features: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance to the nearest True pixel.

    Parameters
    ----------
    features : (H, W) bool ndarray

    Returns
    -------
    (H, W) float32 ndarray
        Pixels; 0 on features, ``inf`` everywhere when there are none. Equal to
        ``scipy.ndimage.distance_transform_edt(~features)`` (the image border is not a feature).
    """
    return _edt(_check_mask(features, "features"))


_RIDGE_DR = (0, 1, 1, 1)
_RIDGE_DC = (1, 0, 1, -1)


@numba.njit(cache=True)
def _ridge(d, mask, min_curvature):  # pragma: no cover - numba
    # Pixels of mask where d is a local maximum along one of the four lines through the pixel
    # (horizontal, vertical, both diagonals) with second difference >= min_curvature. A
    # neighbour equal to the pixel (a two-pixel plateau, the axis of an even-width bar) is
    # stepped over; a longer plateau or a rise behind it is no ridge. Lines leaving the array
    # are not tested (the padding is +inf).
    H, W = d.shape
    p = np.full((H + 4, W + 4), np.inf, np.float32)
    p[2 : H + 2, 2 : W + 2] = d
    out = np.zeros((H, W), np.bool_)
    for r in range(H):
        for c in range(W):
            if not mask[r, c]:
                continue
            x = p[r + 2, c + 2]
            for t in range(4):
                dr = _RIDGE_DR[t]
                dc = _RIDGE_DC[t]
                a = p[r + 2 - dr, c + 2 - dc]
                if a > x:
                    continue
                if a == x:
                    a = p[r + 2 - 2 * dr, c + 2 - 2 * dc]
                    if a >= x:
                        continue
                b = p[r + 2 + dr, c + 2 + dc]
                if b > x:
                    continue
                if b == x:
                    b = p[r + 2 + 2 * dr, c + 2 + 2 * dc]
                    if b >= x:
                        continue
                if 2.0 * x - a - b >= min_curvature:
                    out[r, c] = True
                    break
    return out


def _inner_box(mask: np.ndarray) -> tuple[slice, slice] | None:
    # The silhouette's bounding box grown by one pixel (clipped to the image): it holds every
    # silhouette pixel's nearest background pixel and every skeleton pixel.
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    H, W = mask.shape
    return (
        slice(max(rows[0] - 1, 0), min(rows[-1] + 2, H)),
        slice(max(cols[0] - 1, 0), min(cols[-1] + 2, W)),
    )


def shape_skeleton(mask: np.ndarray, *, min_curvature: float = RIDGE_MIN_CURVATURE) -> np.ndarray:
    """The shape skeleton: the ridge of the inner distance transform ``D(~S)``.

    A silhouette pixel is on the skeleton when ``D(~S)`` there is at least that of both
    neighbours along one of the four lines through it (horizontal, vertical, diagonals) and
    the second difference along that line is at least ``min_curvature``. This costs one pass
    over the distance transform, unlike thinning (``skimage.morphology.skeletonize`` takes
    milliseconds at 320 x 240), and marks the axis of every bar of width >= 1 (second
    difference 1 or 2) while leaving the flanks of a blob, whose second differences come from
    contour curvature and pixel rounding and stay below 0.5, alone. It is not thin or
    connected everywhere; only its distance transform is used.

    Parameters
    ----------
    mask : (H, W) bool ndarray
    min_curvature : float
        Pixels.

    Returns
    -------
    (H, W) bool ndarray
        Inside ``mask``; empty for an empty mask.
    """
    mask = _check_mask(mask)
    box = _inner_box(mask)
    out = np.zeros(mask.shape, np.bool_)
    if box is None:
        return out
    m = np.ascontiguousarray(mask[box])
    out[box] = _ridge(_edt(~m), m, float(min_curvature))
    return out


# --------------------------------------------------------------------------- weight maps


@numba.njit(cache=True)
def _combine(d_in, d_skl, mask, alpha, normalize, r0, c0, out):  # pragma: no cover - numba
    # out holds D(S), zero inside; write the inner term of the box at (r0, c0) into it.
    h, w = d_in.shape
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                x = d_in[r, c]
                out[r0 + r, c0 + c] = alpha * x / (x + d_skl[r, c]) if normalize else alpha * x


def weight_map(mask: np.ndarray, *, kind: DistanceKind = "nwxor", alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """Per-pixel mismatch weight ``d(k)`` of an observed silhouette.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        The observed silhouette ``S_i``.
    kind : {"xor", "wxor", "nwxor"}
        See the module docstring (eq. 4, 6 and 7).
    alpha : float
        Weight of the inner term.

    Returns
    -------
    (H, W) float32 ndarray
        ``1`` for ``"xor"``. Otherwise ``D(S)`` (pixels) outside the silhouette and
        ``alpha * D(~S)`` (``"wxor"``) or ``alpha * D(~S) / (D(~S) + D(S_skl))``
        (``"nwxor"``, in ``(0, alpha]``, ``alpha`` on the skeleton) inside. All ones when the
        silhouette is empty or fills the image.
    """
    cfg = DistanceConfig(kind, float(alpha))
    mask = _check_mask(mask)
    if cfg.kind == "xor":
        return np.ones(mask.shape, np.float32)
    box = _inner_box(mask)
    if box is None or mask.all():
        return np.ones(mask.shape, np.float32)
    out = _edt(mask)  # D(S): zero inside, distance to the silhouette outside
    m = np.ascontiguousarray(mask[box])
    d_in = _edt(~m)  # D(~S) on the box
    normalize = cfg.kind == "nwxor"
    d_skl = _edt(_ridge(d_in, m, RIDGE_MIN_CURVATURE)) if normalize else d_in
    _combine(d_in, d_skl, m, np.float32(cfg.alpha), normalize, box[0].start, box[1].start, out)
    return out


# --------------------------------------------------------------------------- per-frame tables


@numba.njit(cache=True)
def _prefix_table(weight, mask, margin):  # pragma: no cover - numba
    # Row prefix sums of A = W (1 - 2 S) over the image padded by margin (outside: observed
    # background with the edge-replicated weight), and C = sum W S.
    H, W = weight.shape
    Hp, Wp = H + 2 * margin, W + 2 * margin
    P = np.empty((Hp, Wp + 1), np.float64)
    const = 0.0
    for rp in range(Hp):
        r = min(max(rp - margin, 0), H - 1)
        in_row = r == rp - margin
        acc = 0.0
        P[rp, 0] = 0.0
        for cp in range(Wp):
            c = min(max(cp - margin, 0), W - 1)
            x = np.float64(weight[r, c])
            if in_row and c == cp - margin and mask[r, c]:
                const += x
                acc -= x
            else:
                acc += x
            P[rp, cp + 1] = acc
    return P, const


@dataclass(frozen=True, eq=False)
class LevelWeights:
    """One pyramid level of an observed frame, ready for :func:`distances`.

    Attributes
    ----------
    mask : (H, W) bool ndarray
        The observed silhouette at this level.
    weight : (H, W) float32 ndarray
        Its weight map (:func:`weight_map`).
    prefix : (H + 2 M, W + 2 M + 1) float64 ndarray
        Row prefix sums of ``weight * (1 - 2 mask)`` padded by ``M = max_offset``.
    constant : float
        ``sum(weight * mask)``.
    max_offset : int
        Largest ``|dx|`` or ``|dy|`` allowed, pixels.
    """

    mask: np.ndarray
    weight: np.ndarray
    prefix: np.ndarray
    constant: float
    max_offset: int

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the level."""
        return self.mask.shape

    @property
    def window_area(self) -> int:
        """``|w| = H * W``, the normalisation of every distance."""
        return self.mask.shape[0] * self.mask.shape[1]


def level_weights(
    mask: np.ndarray, *, config: DistanceConfig = DistanceConfig(), max_offset: int = DEFAULT_MAX_OFFSET,
    unsure: np.ndarray | None = None, outside: np.ndarray | None = None,
) -> LevelWeights:
    """Weight map and prefix table of one observed silhouette, any shape.

    Parameters
    ----------
    mask : (H, W) bool ndarray
    config : DistanceConfig
    max_offset : int
        Largest offset :func:`distances` may apply, pixels; the table is padded by it.
    unsure : (H, W) bool ndarray, optional
        Background pixels the background model could not tell from the person (darkened as
        by a shadow, see :class:`treemocap.background.BackgroundModel`); their weight is
        multiplied by ``config.unsure_weight``.
    outside : (H, W) bool ndarray, optional
        Background pixels the camera did not see (beyond the input image's edges); their
        weight is 0, so a model is not charged for a body part out of the picture.

    Returns
    -------
    LevelWeights
    """
    mask = _check_mask(mask)
    if int(max_offset) != max_offset or max_offset < 0:
        raise ValueError(f"max_offset must be an integer >= 0, got {max_offset!r}")
    weight = weight_map(mask, kind=config.kind, alpha=config.alpha)
    for name, where, factor in (("unsure", unsure, config.unsure_weight), ("outside", outside, 0.0)):
        if where is not None:
            where = _check_mask(where, name)
            if where.shape != mask.shape:
                raise ValueError(f"{name} must have the mask's shape {mask.shape}, got {where.shape}")
            weight = np.where(where & ~mask, np.float32(factor), np.float32(1.0)) * weight
    prefix, const = _prefix_table(weight, mask, int(max_offset))
    return LevelWeights(mask, weight, prefix, float(const), int(max_offset))


@dataclass(frozen=True, eq=False)
class FrameWeights:
    """An observed frame's three pyramid levels (:class:`LevelWeights`), coarse to fine."""

    levels: tuple[LevelWeights, ...]
    config: DistanceConfig

    def __getitem__(self, level: int) -> LevelWeights:
        return self.levels[level]


def frame_weights(
    mask: np.ndarray, *, config: DistanceConfig = DistanceConfig(), max_offset: int = DEFAULT_MAX_OFFSET,
    unsure: np.ndarray | None = None, outside: np.ndarray | None = None,
) -> FrameWeights:
    """Build the distance tables of an observed silhouette for all pyramid levels.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        The finest level, normally 240 x 320; see :func:`pyramid`.
    config : DistanceConfig
    max_offset : int
        Largest offset in pixels of each level.
    unsure, outside : (H, W) bool ndarray, optional
        As for :func:`level_weights`, at the finest level (their pyramids are taken).

    Returns
    -------
    FrameWeights
        ``levels[0]`` is H/4 x W/4, ``levels[2]`` is H x W.
    """
    masks = pyramid(mask)
    unsures = pyramid(unsure) if unsure is not None else (None,) * len(masks)
    outsides = pyramid(outside) if outside is not None else (None,) * len(masks)
    levels = tuple(level_weights(m, config=config, max_offset=max_offset, unsure=u, outside=o)
                   for m, u, o in zip(masks, unsures, outsides))
    return FrameWeights(levels, config)


# --------------------------------------------------------------------------- distances

#: A batch at one offset of at least this share of a Runs' silhouettes reads the runs'
#: table positions (:meth:`Runs.flat_positions`, kept): the top level, scored whole every
#: frame, in about 70% of the time. Smaller batches (a few children at the finer levels, whose
#: tables would take 140 MB) work them out as they go.
FLAT_BATCH_SHARE = 0.25


@numba.njit(cache=True, fastmath=True)
def _distances(prefix, constant, inv_area, margin, offsets, row, start, end, indices, shifts, out):  # pragma: no cover
    # shifts: (M, K, 2), each silhouette's own offsets
    K = shifts.shape[1]
    flat = prefix.ravel()
    stride = prefix.shape[1]
    longest = 0
    if K > 1:
        for a in range(indices.size):
            longest = max(longest, offsets[indices[a] + 1] - offsets[indices[a]])
    # a silhouette's runs as flat-table positions, once for all its offsets
    ls = np.empty(longest, np.int64)
    le = np.empty(longest, np.int64)
    for a in range(indices.size):
        i = indices[a]
        lo, n = offsets[i], offsets[i + 1] - offsets[i]
        if K == 1:  # one offset: not worth the copy
            base = (shifts[a, 0, 1] + margin) * stride + shifts[a, 0, 0] + margin
            acc = 0.0
            for j in range(lo, lo + n):
                b = base + np.int64(row[j]) * stride
                acc += flat[b + end[j]] - flat[b + start[j]]
            out[a, 0] = (constant + acc) * inv_area
            continue
        for j in range(n):
            b = np.int64(row[lo + j]) * stride
            ls[j] = b + start[lo + j]
            le[j] = b + end[lo + j]
        for k in range(K):
            base = (shifts[a, k, 1] + margin) * stride + shifts[a, k, 0] + margin
            acc = 0.0
            for j in range(n):
                acc += flat[base + le[j]] - flat[base + ls[j]]
            out[a, k] = (constant + acc) * inv_area


@numba.njit(cache=True, fastmath=True)
def _distances_flat(flat, constant, inv_area, offsets, flat_start, flat_end, indices, out):  # pragma: no cover
    # one offset for all, the table positions of the runs given (Runs.flat_positions)
    for a in range(indices.size):
        i = indices[a]
        acc = 0.0
        for j in range(offsets[i], offsets[i + 1]):
            acc += flat[flat_end[j]] - flat[flat_start[j]]
        out[a] = (constant + acc) * inv_area


def distances(
    weights: FrameWeights | LevelWeights,
    level: int | None,
    runs: Runs,
    *,
    indices: np.ndarray | None = None,
    offsets: np.ndarray | None = None,
) -> np.ndarray:
    """Silhouette distances of a batch of model silhouettes to the observed frame.

    Parameters
    ----------
    weights : FrameWeights or LevelWeights
        From :func:`frame_weights` (then ``level`` picks the level) or :func:`level_weights`
        (then ``level`` is ignored; pass None).
    level : int
        Pyramid level, 0 (coarse, 80 x 60) to 2 (fine, 320 x 240).
    runs : Runs
        Model silhouettes of the level's shape.
    indices : (M,) int array-like, optional
        Which silhouettes of ``runs`` to evaluate; all by default.
    offsets : (K, 2) int array-like, optional
        Image offsets ``(dx, dy)`` in pixels of the level, each at most ``max_offset`` in
        absolute value; ``[(0, 0)]`` by default.

    Returns
    -------
    (M, K) float32 ndarray
        ``sum_k d(k) [S_i(k) != S_m(k)] / (H * W)`` for each silhouette and offset.
    """
    idx = np.arange(len(runs), dtype=np.int64) if indices is None else _check_indices(indices, len(runs))
    shifts = np.zeros((1, 2), np.int64) if offsets is None else np.asarray(offsets)
    if shifts.ndim != 2 or shifts.shape[1] != 2 or not np.issubdtype(shifts.dtype, np.integer):
        raise ValueError(f"offsets must be a (K, 2) integer array of (dx, dy), got {shifts.dtype} {shifts.shape}")
    if shifts.shape[0] == 1 and FLAT_BATCH_SHARE * len(runs) <= idx.size:
        # one offset for a large batch: the runs' kept table positions, the table shifted once
        lw = _level_of(weights, level, runs)
        _check_offset_bound(shifts, lw)
        dx, dy = (int(v) for v in shifts[0])
        m = lw.max_offset
        stride = lw.prefix.shape[1]
        flat_start, flat_end = runs.flat_positions(stride)
        out = np.empty((idx.size, 1), np.float32)
        _distances_flat(lw.prefix.ravel()[(dy + m) * stride + dx + m:], lw.constant, 1.0 / lw.window_area,
                        runs.offsets, flat_start, flat_end, idx, out[:, 0])
        return out
    return distances_each(weights, level, runs, idx, np.broadcast_to(shifts, (idx.size,) + shifts.shape))


def _check_offset_bound(shifts: np.ndarray, lw: LevelWeights) -> None:
    if shifts.size and np.abs(shifts).max() > lw.max_offset:
        raise ValueError(f"offsets must be at most {lw.max_offset} pixels, got {np.abs(shifts).max()}")


def _level_of(weights: FrameWeights | LevelWeights, level: int | None, runs: Runs) -> LevelWeights:
    lw = weights if isinstance(weights, LevelWeights) else weights.levels[level]
    if runs.shape != lw.shape:
        raise ValueError(f"runs have shape {runs.shape} but the level has shape {lw.shape}")
    return lw


def distances_each(
    weights: FrameWeights | LevelWeights, level: int | None, runs: Runs, indices: np.ndarray, offsets: np.ndarray
) -> np.ndarray:
    """:func:`distances` with offsets of their own for each silhouette.

    Parameters
    ----------
    weights, level, runs
        As for :func:`distances`.
    indices : (M,) int array-like
        Which silhouettes of ``runs`` to evaluate.
    offsets : (M, K, 2) int array-like
        ``(dx, dy)`` pixels per silhouette and trial, each at most ``max_offset``.

    Returns
    -------
    (M, K) float32 ndarray
        ``distances(weights, level, runs, indices=[i], offsets=offsets[a])`` in row ``a``.
    """
    lw = _level_of(weights, level, runs)
    idx = _check_indices(indices, len(runs))
    shifts = np.asarray(offsets)
    if shifts.ndim != 3 or shifts.shape[0] != idx.size or shifts.shape[2] != 2 \
            or not np.issubdtype(shifts.dtype, np.integer):
        raise ValueError(f"offsets must be a ({idx.size}, K, 2) integer array of (dx, dy), "
                         f"got {shifts.dtype} {shifts.shape}")
    _check_offset_bound(shifts, lw)
    # writeable too: a read-only array would compile the kernel anew (seconds, mid-stream)
    shifts = np.require(shifts, np.int64, ("C", "W"))
    out = np.empty(shifts.shape[:2], np.float32)
    _distances(
        lw.prefix, lw.constant, 1.0 / lw.window_area, lw.max_offset,
        runs.offsets, runs.row, runs.start, runs.end, idx, shifts, out,
    )
    return out


def mask_distances(weights: FrameWeights | LevelWeights, level: int | None, masks: np.ndarray,
                   offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """:func:`distances` of model silhouettes given as masks, at one offset.

    For a few small masks rendered on the fly this is cheaper than converting them to runs.

    Parameters
    ----------
    weights : FrameWeights or LevelWeights
        As for :func:`distances`.
    level : int or None
        As for :func:`distances`.
    masks : (N, H, W) bool ndarray
        Model silhouettes of the level's shape.
    offset : (dx, dy)
        Pixels the models move right and down, each at most ``max_offset``.

    Returns
    -------
    (N,) float64 ndarray
        Equal to ``distances(weights, level, masks_to_runs(masks), offsets=[offset])[:, 0]``
        up to rounding.
    """
    lw = weights if isinstance(weights, LevelWeights) else weights.levels[level]
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1:] != lw.shape or masks.dtype != bool:
        raise ValueError(f"masks must be a (N, {lw.shape[0]}, {lw.shape[1]}) bool array, got {masks.dtype} {masks.shape}")
    dx, dy = (int(v) for v in offset)
    _check_offset_bound(np.array([dx, dy]), lw)
    m = lw.max_offset
    h, w = lw.shape
    # the padded per-pixel cost W (1 - 2 S) is the prefix table's row differences
    cost = np.diff(lw.prefix, axis=1)[m + dy:m + dy + h, m + dx:m + dx + w]
    return (lw.constant + _masked_sums(masks, cost)) / lw.window_area


@numba.njit(cache=True)
def _masked_sums(masks, cost):  # pragma: no cover - numba
    # (N,) sums of cost (H, W) over each mask's pixels, in pixel order
    n, h, w = masks.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for v in range(h):
            for u in range(w):
                if masks[i, v, u]:
                    acc += cost[v, u]
        out[i] = acc
    return out


def distance_reference(
    obs_mask: np.ndarray, model_mask: np.ndarray, weight: np.ndarray, offset: tuple[int, int] = (0, 0)
) -> float:
    """Per-pixel weighted XOR distance: the definition :func:`distances` must match.

    Parameters
    ----------
    obs_mask, model_mask : (H, W) bool ndarray
    weight : (H, W) float ndarray
        Weight map of ``obs_mask``.
    offset : (dx, dy)
        Pixels the model moves right and down; model pixels moved off the image meet observed
        background with the weight of the nearest image pixel.

    Returns
    -------
    float
        ``sum |weight| over mismatches / (H * W)``.
    """
    obs_mask, model_mask = _check_mask(obs_mask, "obs_mask"), _check_mask(model_mask, "model_mask")
    weight = np.asarray(weight, np.float64)
    if not (obs_mask.shape == model_mask.shape == weight.shape):
        raise ValueError(f"shapes differ: {obs_mask.shape}, {model_mask.shape}, {weight.shape}")
    dx, dy = int(offset[0]), int(offset[1])
    m = max(abs(dx), abs(dy))
    H, W = obs_mask.shape
    obs = np.pad(obs_mask, m)
    wt = np.pad(weight, m, mode="edge")
    model = np.zeros_like(obs)
    model[m + dy : m + dy + H, m + dx : m + dx + W] = model_mask
    return float(np.sum(wt * (obs != model)) / (H * W))
