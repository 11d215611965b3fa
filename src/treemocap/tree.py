"""The pose tree: three levels of silhouette clusters (80x60, 160x120, 320x240) over the pose database.

Each node holds a representative pose (the cluster's minimax medoid), its silhouette at the
level's resolution as row runs, the cluster radius (largest normalized XOR distance from the
representative to a member, the filter's pruning scale), the 15 contract joints of the
representative (canonical placement) and which body parts it hides. Leaves are the poses of
the pose database, grouped under the bottom-level nodes.

Clustering
----------
Hierarchical pairwise clustering driven by the maximum within-cluster distance of each level
(paper, section 2.1). Exact complete linkage needs all N^2 distances, which does not fit
here, so each level is built in three steps:

1. candidate neighbours: a k-NN index (k-d tree) on PCA features of 40x30 block-averaged
   silhouettes (squared Euclidean distance on 0/1 images is the XOR count);
2. exact XOR distances at the level's resolution, from the row runs, for candidate pairs;
3. greedy agglomeration: items in order of how many candidates lie within the bound seed a
   cluster, and a candidate joins only if its exact distance to *every* member is within the
   bound. So every pair in a cluster is within the bound: the diameter bound holds exactly,
   whatever the index missed (it can only make clusters smaller).

The items of a level are the representatives of the level below: poses for the bottom level,
bottom nodes for the middle, middle nodes for the top.

Canonical placement
-------------------
Model silhouettes are rendered with the root above the ground point ``anchor`` (the world
origin when the camera sees a person standing there whole, else the nearest ground point
ahead of the camera where it does),
the lowest mesh vertex on the ground, heading measured from "facing the camera". The tracker warps each
observed silhouette into this placement.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numba
import numpy as np
from scipy.spatial import cKDTree

from . import cache
from .camera import Camera, LevelView
from .silhouette import (LEVEL_SHAPES, Runs, concatenate_runs, masks_to_runs, pyramid,
                         runs_from_arrays, runs_to_arrays, runs_to_masks)
from .skeleton import contract_joints, forward_kinematics

log = logging.getLogger(__name__)

TREE_VERSION = 1
#: Render and encode this many poses at a time (memory: ~77 kB per 320x240 label image).
RENDER_BATCH = 512
TRACK_RESOLUTION = (320, 240)
#: The canonical place (:func:`canonical_anchor`): ground points this far ahead of the camera
#: in these steps, metres; the world origin counts from ``ANCHOR_NEAREST_M``.
ANCHOR_MIN_M, ANCHOR_MAX_M, ANCHOR_STEP_M = 3.0, 10.0, 0.1
ANCHOR_NEAREST_M = 1.0
#: A person is seen whole from the feet to this height, with the feet this fraction of the
#: image height above its bottom edge.
WHOLE_HEIGHT_M = 2.0
WHOLE_MARGIN = 0.03

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class TreeConfig:
    """How a tree is built.

    Attributes
    ----------
    thresholds : (3,) floats
        Maximum within-cluster normalized XOR distance (fraction of the level's image) at the
        top, middle and bottom level.
    neighbours : int
        Candidate neighbours per item from the k-NN index (bounds the cluster size).
    pca_dims : int
        Dimension of the k-NN features.
    knn_eps : float
        Approximation factor of the k-NN search (scipy ``cKDTree.query(eps=...)``): candidates
        only, every cluster is checked with exact distances.
    seed : int
    """

    thresholds: tuple[float, float, float] = (0.035, 0.022, 0.01)
    neighbours: int = 24
    pca_dims: int = 24
    knn_eps: float = 3.0
    seed: int = 0


@dataclass(frozen=True)
class TreeLevel:
    """One level of the tree.

    Attributes
    ----------
    runs : Runs
        Node silhouettes at the level's resolution.
    rep : (n,) int32 ndarray
        Pose index (into ``PoseTree.poses``) of each node's representative.
    parent : (n,) int32 ndarray
        Node of the level above (-1 for the top level).
    child_offsets : (n + 1,) int64 ndarray
        Children of node i are nodes ``child_offsets[i]:child_offsets[i+1]`` of the level
        below (for the bottom level: entries of ``PoseTree.leaf_poses``).
    radius : (n,) float32 ndarray
        Largest normalized XOR distance, at this level's resolution, from the representative
        to a child's representative.
    """

    runs: Runs
    rep: np.ndarray
    parent: np.ndarray
    child_offsets: np.ndarray
    radius: np.ndarray

    def __len__(self) -> int:
        return int(self.rep.size)

    def children(self, i: int) -> np.ndarray:
        return np.arange(self.child_offsets[i], self.child_offsets[i + 1])


@dataclass(frozen=True)
class PoseTree:
    """A built pose tree for one body model and camera.

    Attributes
    ----------
    levels : tuple of 3 TreeLevel
        Top (80x60), middle (160x120), bottom (320x240).
    poses : (N, 78) float32 ndarray
        All database poses in canonical placement (world metres, radians).
    joints : (N, 15, 3) float32 ndarray
        Contract joints of every pose, world metres, canonical placement.
    occluded : (N,) uint16 ndarray
        Bit p set when body part p+1 gets no pixel at 320x240.
    leaf_poses : (N,) int32 ndarray
        Pose indices grouped by bottom node (see ``levels[2].child_offsets``).
    contact : (N, 3) float32 ndarray
        Ground point seen below each pose's lowest silhouette pixel (:func:`foot_pixels`),
        world metres, canonical placement.
    body_id : str
    camera : Camera
        The 320x240 camera the silhouettes were rendered with: the given one turned level
        about its optical axis (:class:`treemocap.camera.LevelView`).
    anchor : (3,) float ndarray
        Canonical ground point below the root, world metres.
    facing_yaw : float
        World heading (radians about +y, 0 = facing +z) that faces the camera from ``anchor``.
    motion_sigma : (15,) float32 ndarray
        Per-joint standard deviation of frame-to-frame joint motion at 30 fps, metres.
    info : dict
        Build summary (thresholds, counts, times).
    """

    levels: tuple[TreeLevel, TreeLevel, TreeLevel]
    poses: np.ndarray
    joints: np.ndarray
    occluded: np.ndarray
    leaf_poses: np.ndarray
    contact: np.ndarray
    body_id: str
    camera: Camera
    anchor: np.ndarray
    facing_yaw: float
    motion_sigma: np.ndarray
    info: dict = field(default_factory=dict)

    @property
    def n_poses(self) -> int:
        return int(self.poses.shape[0])


# --------------------------------------------------------------------------- placement


def canonical_anchor(camera: Camera) -> tuple[np.ndarray, float]:
    """The canonical ground point and the heading facing the camera from it.

    The world origin where a person standing there is seen whole (:func:`_seen_whole`), else
    the nearest ground point from ``ANCHOR_MIN_M`` to ``ANCHOR_MAX_M`` ahead of the camera
    where one is (a 16:9 webcam shows the feet of a person 3 m away only just, or not), else
    the point ``ANCHOR_MIN_M`` ahead.

    Returns
    -------
    anchor : (3,) float ndarray, world metres with y = 0
    facing_yaw : float, radians
    """
    origin = np.zeros(3)
    if _seen_whole(camera, origin):
        anchor = origin
    else:
        fwd = camera.R[2].copy()
        fwd[1] = 0.0
        if np.linalg.norm(fwd) < 1e-6:
            raise ValueError("camera looks straight up or down: no canonical subject position")
        fwd /= np.linalg.norm(fwd)
        c = camera.center
        ahead = [np.array([c[0], 0.0, c[2]]) + d * fwd
                 for d in np.arange(ANCHOR_MIN_M, ANCHOR_MAX_M + 1e-9, ANCHOR_STEP_M)]
        anchor = next((a for a in ahead if _seen_whole(camera, a)), ahead[0])
    return anchor, yaw_to_camera(camera, anchor)


def yaw_to_camera(camera: Camera, point: np.ndarray) -> float:
    """Heading (radians about +y, 0 = facing +z) that faces ``camera`` from world ``point`` (3,)."""
    d = camera.center - np.asarray(point, np.float64)
    return float(math.atan2(d[0], d[2]))


def _seen_whole(camera: Camera, ground: np.ndarray) -> bool:
    """Whether a person standing on ``ground`` (3,) is in the image from the feet to
    ``WHOLE_HEIGHT_M``, the feet at least ``WHOLE_MARGIN`` of the height above the bottom edge."""
    z = camera.world_to_camera(ground)[2]
    if not ANCHOR_NEAREST_M <= z <= ANCHOR_MAX_M:
        return False
    uv = camera.project(np.stack([ground, ground + np.array([0.0, WHOLE_HEIGHT_M, 0.0])]))
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0)
    return bool(inside.all() and uv[0, 1] <= (1.0 - WHOLE_MARGIN) * camera.height)


def foot_pixels(masks: np.ndarray) -> np.ndarray:
    """The lowest point of each silhouette, where the body meets the ground.

    The lowest row holding at least two pixels (one-pixel noise ignored), and the middle of
    the columns covered by it and the three rows above.

    Parameters
    ----------
    masks : (N, H, W) bool ndarray

    Returns
    -------
    (N, 2) float64 ndarray
        ``(u, v)`` pixels, ``v`` at the bottom edge of the row; NaN for empty masks.
    """
    masks = np.asarray(masks, bool)
    if masks.ndim != 3:
        raise ValueError(f"masks must be (N, H, W), got shape {masks.shape}")
    return _foot_pixels(masks)


@numba.njit(cache=True)
def _foot_pixels(masks):  # pragma: no cover - numba
    n, h, w = masks.shape
    out = np.full((n, 2), np.nan)
    for i in range(n):
        vb = -1
        for v in range(h - 1, -1, -1):
            count = 0
            for u in range(w):
                if masks[i, v, u]:
                    count += 1
            if count >= 2:
                vb = v
                break
        if vb < 0:
            continue
        lo, hi = w, -1
        for v in range(max(0, vb - 3), vb + 1):
            for u in range(w):
                if masks[i, v, u]:
                    lo, hi = min(lo, u), max(hi, u)
        out[i, 0] = 0.5 * (lo + hi)
        out[i, 1] = vb + 0.5
    return out


# --------------------------------------------------------------------------- exact XOR


@numba.njit(cache=True)
def _pair_xor(offsets, row, start, end, a, b):  # pragma: no cover - numba
    ia, ha = offsets[a], offsets[a + 1]
    ib, hb = offsets[b], offsets[b + 1]
    area = 0
    for j in range(ia, ha):
        area += end[j] - start[j]
    for j in range(ib, hb):
        area += end[j] - start[j]
    inter = 0
    while ia < ha and ib < hb:
        ra, rb = row[ia], row[ib]
        if ra < rb:
            ia += 1
        elif rb < ra:
            ib += 1
        else:
            lo = max(start[ia], start[ib])
            hi = min(end[ia], end[ib])
            if hi > lo:
                inter += hi - lo
            if end[ia] < end[ib]:
                ia += 1
            else:
                ib += 1
    return area - 2 * inter


@numba.njit(cache=True)
def _neighbour_xor(offsets, row, start, end, items, nb, out):  # pragma: no cover - numba
    for i in range(nb.shape[0]):
        for k in range(nb.shape[1]):
            j = nb[i, k]
            out[i, k] = -1 if j < 0 else _pair_xor(offsets, row, start, end, items[i], items[j])


def pair_xor(runs: Runs, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact XOR pixel counts between silhouettes ``a[k]`` and ``b[k]`` of ``runs``.

    Parameters
    ----------
    runs : Runs
    a, b : (M,) int ndarray

    Returns
    -------
    (M,) int64 ndarray
    """
    a = np.ascontiguousarray(a, np.int64).ravel()
    b = np.ascontiguousarray(b, np.int64).ravel()
    out = np.empty(a.size, np.int64)
    _pairs_kernel(runs.offsets, runs.row, runs.start, runs.end, a, b, out)
    return out


@numba.njit(cache=True)
def _pairs_kernel(offsets, row, start, end, a, b, out):  # pragma: no cover - numba
    for k in range(a.size):
        out[k] = _pair_xor(offsets, row, start, end, a[k], b[k])


@numba.njit(cache=True)
def _greedy_clusters(offsets, row, start, end, items, nb, nbd, order, bound, max_members):  # pragma: no cover
    n = items.size
    label = -np.ones(n, np.int64)
    members = np.empty(max_members, np.int64)
    n_clusters = 0
    for oi in range(n):
        i = order[oi]
        if label[i] >= 0:
            continue
        c = n_clusters
        n_clusters += 1
        label[i] = c
        members[0] = i
        m = 1
        for k in range(nb.shape[1]):
            j = nb[i, k]
            if j < 0 or label[j] >= 0 or nbd[i, k] < 0 or nbd[i, k] > bound:
                continue
            ok = True
            for q in range(1, m):
                if _pair_xor(offsets, row, start, end, items[j], items[members[q]]) > bound:
                    ok = False
                    break
            if ok and m < max_members:
                label[j] = c
                members[m] = j
                m += 1
    return label, n_clusters


@numba.njit(cache=True)
def _medoids(offsets, row, start, end, items, by, bounds):  # pragma: no cover - numba
    n_clusters = bounds.size - 1
    rep = np.empty(n_clusters, np.int64)
    radius = np.empty(n_clusters, np.int64)
    for c in range(n_clusters):
        lo, hi = bounds[c], bounds[c + 1]
        best, best_r = by[lo], 1 << 62
        for a in range(lo, hi):
            r = 0
            for b in range(lo, hi):
                if a != b:
                    d = _pair_xor(offsets, row, start, end, items[by[a]], items[by[b]])
                    if d > r:
                        r = d
            if r < best_r:
                best, best_r = by[a], r
        rep[c] = best
        radius[c] = best_r
    return rep, radius


def _features(runs80: Runs, dims: int, rng: np.random.Generator) -> np.ndarray:
    """(n, dims) float32 PCA features of 40x30 block means of 80x60 silhouettes."""
    n = len(runs80)
    feats = np.empty((n, 30 * 40), np.float32)
    for lo in range(0, n, 4096):
        m = runs_to_masks(runs80.subset(np.arange(lo, min(n, lo + 4096)))).astype(np.float32)
        feats[lo:lo + m.shape[0]] = m.reshape(-1, 30, 2, 40, 2).mean(axis=(2, 4)).reshape(m.shape[0], -1)
    sample = feats[rng.choice(n, size=min(n, 6000), replace=False)]
    mean = sample.mean(axis=0)
    _, _, vt = np.linalg.svd(sample - mean, full_matrices=False)
    return ((feats - mean) @ vt[:dims].T).astype(np.float32)


def cluster_level(runs: Runs, items: np.ndarray, feats: np.ndarray, bound: float, *,
                  neighbours: int, eps: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cluster silhouettes under a maximum within-cluster distance.

    Parameters
    ----------
    runs : Runs
        Silhouettes at the level's resolution (indexed by ``items``).
    items : (n,) int ndarray
        Which silhouettes of ``runs`` to cluster.
    feats : (n, d) float32 ndarray
        k-NN features of the items.
    bound : float
        Maximum normalized XOR distance (fraction of the image) within a cluster.
    neighbours : int

    Returns
    -------
    label : (n,) int64 ndarray
        Cluster of each item, 0..C-1.
    rep : (C,) int64 ndarray
        Item index of each cluster's representative (minimax medoid).
    radius : (C,) float32 ndarray
        Largest normalized distance from the representative to a member.
    """
    n = items.size
    area = runs.shape[0] * runs.shape[1]
    bound_px = int(math.floor(bound * area))
    k = min(neighbours + 1, n)
    _, nb = cKDTree(feats).query(feats, k=k, eps=eps, workers=-1)
    nb = np.asarray(nb, np.int64).reshape(n, k)[:, 1:] if k > 1 else np.zeros((n, 0), np.int64)
    nbd = np.empty(nb.shape, np.int64)
    _neighbour_xor(runs.offsets, runs.row, runs.start, runs.end, items.astype(np.int64), nb, nbd)
    srt = np.argsort(nbd, axis=1, kind="stable")
    nb = np.take_along_axis(nb, srt, axis=1)
    nbd = np.take_along_axis(nbd, srt, axis=1)
    density = (nbd <= bound_px).sum(axis=1)
    order = np.lexsort((np.arange(n), -density)).astype(np.int64)
    label, n_clusters = _greedy_clusters(runs.offsets, runs.row, runs.start, runs.end,
                                         items.astype(np.int64), nb, nbd, order, bound_px, k)
    by = np.argsort(label, kind="stable").astype(np.int64)
    bounds = np.searchsorted(label[by], np.arange(n_clusters + 1)).astype(np.int64)
    rep, radius_px = _medoids(runs.offsets, runs.row, runs.start, runs.end, items.astype(np.int64),
                              by, bounds)
    radius = (radius_px / area).astype(np.float32)
    return label, rep, radius


# --------------------------------------------------------------------------- build


def _render_all(body, poses: np.ndarray, camera: Camera, progress: Progress | None):
    from .render import render_labels

    runs = [[], [], []]
    occluded = np.zeros(poses.shape[0], np.uint16)
    n = poses.shape[0]
    feet = np.empty((n, 2))
    for lo in range(0, n, RENDER_BATCH):
        labels = render_labels(body, poses[lo:lo + RENDER_BATCH], camera)
        present = np.zeros((labels.shape[0], 16), bool)
        for p in range(1, 16):
            present[:, p] = (labels == p).any(axis=(1, 2))
        bits = (~present[:, 1:15]).astype(np.uint16) << np.arange(14, dtype=np.uint16)
        occluded[lo:lo + labels.shape[0]] = bits.sum(axis=1).astype(np.uint16)
        sil = labels > 0
        feet[lo:lo + labels.shape[0]] = foot_pixels(sil)
        levels = [[], [], []]
        for m in sil:
            for lv, x in enumerate(pyramid(m)):
                levels[lv].append(x)
        for lv in range(3):
            runs[lv].append(masks_to_runs(np.stack(levels[lv])))
        if progress:
            progress("render", min(n, lo + RENDER_BATCH), n)
    return [concatenate_runs(r) for r in runs], occluded, feet


#: Frame rate at which ``PoseTree.motion_sigma`` is measured.
MOTION_SIGMA_FPS = 30.0


def _motion_sigma(mocap_dir: Path | None) -> np.ndarray:
    """Per contract joint std of root-relative 30 fps frame-to-frame motion, metres."""
    from .bvh import bvh_skeleton, bvh_to_poses, read_bvh
    from .mocap import HELD_OUT_CLIPS, clip_id, list_clips

    clips = [c for c in list_clips(cache.mocap_dir(mocap_dir)) if clip_id(c) not in HELD_OUT_CLIPS]
    rng = np.random.default_rng(0)
    steps = []
    for path in rng.permutation(np.array(clips, dtype=object))[:12]:
        clip = read_bvh(path)
        p = bvh_to_poses(clip)[1::4]
        j = contract_joints(forward_kinematics(bvh_skeleton(clip), p)[0])
        j = j - j[:, :1] * np.array([1.0, 0.0, 1.0])
        steps.append(np.linalg.norm(np.diff(j, axis=0), axis=-1))
    s = np.concatenate(steps)
    return np.sqrt((s ** 2).mean(axis=0)).astype(np.float32)


def build_tree(body, camera: Camera, *, mocap_dir: str | Path | None = None,
               config: TreeConfig = TreeConfig(), database=None,
               progress: Progress | None = None) -> PoseTree:
    """Build the pose tree of a body model seen by a camera.

    Parameters
    ----------
    body : treemocap.body.BodyModel
    camera : Camera
        Any resolution; silhouettes are rendered with its 320x240 version, turned level (a
        rolled camera's tree is its level twin's).
    mocap_dir : path, optional
        Mocap folder (see ``treemocap.cache.mocap_dir``).
    config : TreeConfig
    database : treemocap.mocap.PoseDatabase, optional
        Use these poses instead of the cached pose database (tests, small trees).
    progress : callable(stage, done, total), optional

    Returns
    -------
    PoseTree
    """
    from .body import put_on_floor
    from .mocap import heading, load_pose_database, set_heading

    t0 = time.perf_counter()
    times = {}
    cam = LevelView(camera.scaled(*TRACK_RESOLUTION)).camera  # a rolled camera's tree is its level twin's
    anchor, facing = canonical_anchor(cam)
    db = database if database is not None else load_pose_database(mocap_dir)
    poses = put_on_floor(body, db.poses(body.skeleton), per_frame=True)
    poses = set_heading(poses, heading(poses) + facing)
    poses[:, 0] += anchor[0]
    poses[:, 2] += anchor[2]
    n = poses.shape[0]
    pos = forward_kinematics(body.skeleton, poses)[0]
    joints = contract_joints(pos).astype(np.float32)
    times["prepare"] = time.perf_counter() - t0

    t = time.perf_counter()
    runs, occluded, feet = _render_all(body, poses, cam, progress)
    contact = cam.ground_point(feet)
    low = pos[np.arange(n), np.argmin(pos[:, :, 1], axis=1)]
    bad = ~np.all(np.isfinite(contact), axis=1)
    contact[bad] = low[bad] * np.array([1.0, 0.0, 1.0])
    contact = contact.astype(np.float32)
    times["render"] = time.perf_counter() - t

    t = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    feats = _features(runs[0], config.pca_dims, rng)
    times["index"] = time.perf_counter() - t

    t = time.perf_counter()
    items = np.arange(n, dtype=np.int64)  # pose indices of the current items
    item_feats = feats
    labels, reps, radii = [None] * 3, [None] * 3, [None] * 3
    for step, lv in enumerate((2, 1, 0)):
        lab, rep, rad = cluster_level(runs[lv], items, item_feats, config.thresholds[lv],
                                      neighbours=config.neighbours, eps=config.knn_eps)
        labels[lv], reps[lv], radii[lv] = lab, items[rep], rad
        items, item_feats = items[rep], item_feats[rep]
        if progress:
            progress("cluster", step + 1, 3)
    times["cluster"] = time.perf_counter() - t

    # Order: top nodes as found; middle nodes by parent; bottom nodes by parent; poses by bottom node.
    n_top = reps[0].size
    top_order = np.arange(n_top)
    mid_parent = labels[0]  # parent top cluster of each middle node
    mid_order = np.argsort(mid_parent, kind="stable")
    mid_new = np.empty_like(mid_order)
    mid_new[mid_order] = np.arange(mid_order.size)
    bot_parent = mid_new[labels[1]]  # parent (new middle index) of each bottom node
    bot_order = np.argsort(bot_parent, kind="stable")
    bot_new = np.empty_like(bot_order)
    bot_new[bot_order] = np.arange(bot_order.size)
    pose_parent = bot_new[labels[2]]
    leaf_poses = np.argsort(pose_parent, kind="stable").astype(np.int32)

    def csr(parent_sorted: np.ndarray, n_parent: int) -> np.ndarray:
        return np.searchsorted(parent_sorted, np.arange(n_parent + 1)).astype(np.int64)

    lv_top = TreeLevel(runs[0].subset(reps[0][top_order]), reps[0][top_order].astype(np.int32),
                       -np.ones(n_top, np.int32), csr(mid_parent[mid_order], n_top),
                       radii[0][top_order])
    lv_mid = TreeLevel(runs[1].subset(reps[1][mid_order]), reps[1][mid_order].astype(np.int32),
                       mid_parent[mid_order].astype(np.int32),
                       csr(bot_parent[bot_order], mid_order.size), radii[1][mid_order])
    lv_bot = TreeLevel(runs[2].subset(reps[2][bot_order]), reps[2][bot_order].astype(np.int32),
                       bot_parent[bot_order].astype(np.int32),
                       csr(pose_parent[leaf_poses], bot_order.size), radii[2][bot_order])
    try:
        sigma = _motion_sigma(mocap_dir)
    except (ValueError, ImportError):
        sigma = np.full(15, 0.02, np.float32)
    info = {"thresholds": list(config.thresholds), "nodes": [len(lv_top), len(lv_mid), len(lv_bot)],
            "poses": n, "times_s": {k: round(v, 2) for k, v in times.items()},
            "build_s": round(time.perf_counter() - t0, 2), "config": asdict(config)}
    return PoseTree((lv_top, lv_mid, lv_bot), poses.astype(np.float32), joints, occluded, leaf_poses,
                    contact, body.id, cam, anchor, facing, sigma, info)


# --------------------------------------------------------------------------- storage


def _camera_key(camera: Camera) -> list:
    c = LevelView(camera.scaled(*TRACK_RESOLUTION)).camera
    anchor, _ = canonical_anchor(c)  # where the trees are rendered: the rule placing it may change
    return [round(v, 4) for v in (c.fx, c.fy, c.cx, c.cy, *c.R.ravel(), *c.t, *anchor)]


def tree_key(body_id: str, camera: Camera, config: TreeConfig, db_key: str) -> str:
    """Cache key of a tree: body, camera, build options, pose database and format version."""
    return cache.fingerprint(TREE_VERSION, body_id, _camera_key(camera), asdict(config), db_key)


def save_tree(path: str | Path, tree: PoseTree, *, key: str) -> None:
    """Write a tree as a versioned, checksummed ``.npz`` (atomic)."""
    arrays: dict[str, np.ndarray] = {
        "poses": tree.poses, "joints": tree.joints, "occluded": tree.occluded,
        "leaf_poses": tree.leaf_poses, "contact": tree.contact,
        "anchor": np.asarray(tree.anchor, np.float64), "motion_sigma": tree.motion_sigma,
    }
    for i, lv in enumerate(tree.levels):
        arrays.update(runs_to_arrays(lv.runs, prefix=f"l{i}_"))
        arrays[f"l{i}_rep"] = lv.rep
        arrays[f"l{i}_parent"] = lv.parent
        arrays[f"l{i}_child_offsets"] = lv.child_offsets
        arrays[f"l{i}_radius"] = lv.radius
    info = dict(tree.info, body_id=tree.body_id, camera=tree.camera.to_dict(),
                facing_yaw=tree.facing_yaw)
    cache.save_npz(path, arrays, version=TREE_VERSION, key=key, info=info)


def load_tree(path: str | Path, *, key: str | None = None) -> PoseTree:
    """Read a tree written by :func:`save_tree`.

    Raises
    ------
    treemocap.cache.CacheError
        Missing, corrupt, stale (``key`` differs) or of another version.
    """
    arrays, meta = cache.load_npz(path, version=TREE_VERSION, key=key)
    info = dict(meta["info"])
    try:
        levels = tuple(TreeLevel(runs_from_arrays(arrays, prefix=f"l{i}_"), arrays[f"l{i}_rep"],
                                 arrays[f"l{i}_parent"], arrays[f"l{i}_child_offsets"],
                                 arrays[f"l{i}_radius"]) for i in range(3))
        cam = Camera.from_dict(info.pop("camera"), source=str(path))
        return PoseTree(levels, arrays["poses"], arrays["joints"], arrays["occluded"],
                        arrays["leaf_poses"], arrays["contact"], info.pop("body_id"), cam,
                        arrays["anchor"], float(info.pop("facing_yaw")), arrays["motion_sigma"], info)
    except (KeyError, ValueError) as e:
        raise cache.CacheError(f"{path}: malformed tree file ({e})") from None


def tree_path(body_id: str, key: str) -> Path:
    return cache.cache_dir() / f"tree-{body_id}-{key}.npz"


def get_tree(body, camera: Camera, *, mocap_dir: str | Path | None = None,
             config: TreeConfig = TreeConfig(), rebuild: bool = False,
             progress: Progress | None = None, out_dir: str | Path | None = None) -> tuple[PoseTree, Path]:
    """Load the cached tree of ``body`` and ``camera``, building it when missing or stale.

    Returns
    -------
    tree : PoseTree
    path : Path
        The cache file.
    """
    from .mocap import database_key, load_pose_database

    key = tree_key(body.id, camera, config, database_key(mocap_dir))
    path = (Path(out_dir) / f"tree-{body.id}-{key}.npz") if out_dir else tree_path(body.id, key)
    if not rebuild and path.exists():
        try:
            return load_tree(path, key=key), path
        except cache.CacheError as e:
            log.warning("rebuilding tree: %s", e)
    db = load_pose_database(mocap_dir, progress=progress)
    tree = build_tree(body, camera, mocap_dir=mocap_dir, config=config, database=db, progress=progress)
    if progress:
        progress("write", 0, 1)
    save_tree(path, tree, key=key)
    if progress:
        progress("write", 1, 1)
    return tree, path


def tree_summary(tree: PoseTree) -> dict:
    """Counts, thresholds and sizes for ``tree-info``."""
    return {"body": tree.body_id, "poses": tree.n_poses,
            "nodes": [len(lv) for lv in tree.levels],
            "resolutions": [f"{s[1]}x{s[0]}" for s in LEVEL_SHAPES],
            "thresholds": tree.info.get("thresholds"),
            "mean_radius": [float(lv.radius.mean()) for lv in tree.levels],
            "runs_mb": sum(lv.runs.nbytes for lv in tree.levels) / 1e6,
            "build_s": tree.info.get("build_s"), "times_s": tree.info.get("times_s")}


def tree_sheet(tree: PoseTree, path: str | Path, *, rows: int = 6, children: int = 6, seed: int = 0) -> None:
    """Draw sample top nodes with their middle children and a middle node's bottom children
    (like the paper's Figure 2) to a PNG.

    Each row: a top node (80x60, shown enlarged), its first ``children`` middle nodes
    (160x120), then the bottom nodes (320x240) of the first middle child.
    """
    import cv2

    cell = (120, 160)  # rows, cols of one drawn silhouette
    rng = np.random.default_rng(seed)
    top = tree.levels[0]
    picks = rng.choice(len(top), size=min(rows, len(top)), replace=False)
    canvas = np.full((len(picks) * (cell[0] + 8) + 8, (2 * children + 2) * (cell[1] + 8) + 8, 3), 255, np.uint8)

    def paint(level: int, node: int, r: int, c: int, colour) -> None:
        m = runs_to_masks(tree.levels[level].runs.subset([node]))[0].astype(np.uint8)
        img = cv2.resize(m, (cell[1], cell[0]), interpolation=cv2.INTER_NEAREST)
        y, x = 8 + r * (cell[0] + 8), 8 + c * (cell[1] + 8)
        tile = np.full((cell[0], cell[1], 3), 235, np.uint8)
        tile[img > 0] = colour
        canvas[y:y + cell[0], x:x + cell[1]] = tile

    for r, t in enumerate(picks):
        paint(0, int(t), r, 0, (40, 40, 160))
        mids = top.children(int(t))[:children]
        for c, m in enumerate(mids):
            paint(1, int(m), r, 1 + c, (40, 140, 40))
        if mids.size:
            for c, b in enumerate(tree.levels[1].children(int(mids[0]))[:children]):
                paint(2, int(b), r, 2 + children + c, (150, 80, 20))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), canvas):
        raise ValueError(f"{path}: cannot write image")
