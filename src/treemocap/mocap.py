"""Mocap clips as (F, 78) pose arrays, retargeting, and the pose database (N, 78) of distinct poses.

Convention
----------
Poses are the vectors of :mod:`treemocap.skeleton`. The *heading* of a pose is the yaw of
the root's forward axis (its local +z, the CMU subjects' facing direction at rest: a CMU
walk goes that way) about world +y, in radians: 0 faces +z, which is towards the default
camera; pi/2 faces +x.

The pose database follows the paper: "the only poses stored are those that differ at least
5 degrees in any joint angle from other poses". Two poses differ by the L-inf norm of their
body-joint Euler angle differences, wrapped to +-180 degrees, over the channels that are
not constant in the data (root orientation and position excluded). The kept set is greedy
and exact: no two kept poses are closer than 5 degrees and every frame read is within 5
degrees of a kept one (see :func:`distinct_poses`).

Held-out clips (``HELD_OUT_CLIPS``) stay out of the database so that scenes rendered from
them test generalisation: walks 02_02, 07_05 and 08_04, the dance with turn step and
folding arms 05_03, the basketball dribble 06_02, the run 09_05, the golf swing 64_08, the
wave 113_27 and the playground clip 01_08 (climb, sit, lower self to ground).

Yaw coverage: a person may face any way, most often the camera, so every kept body pose is
stored twice with its root pitch and roll unchanged: once with a heading drawn uniformly on
the circle and once with a heading drawn uniformly within +-45 degrees of facing the camera.
The game poses of :mod:`treemocap.motions` (arms raised, arms on the chest, crouching,
sideways steps, the right arm overhead), which the mocap mostly lacks, are added the same
way after their own 5-degree thinning.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from . import cache, motions
from .bvh import bvh_skeleton, bvh_to_poses, read_bvh
from .skeleton import (INDEX, POSE_DIM, Skeleton, euler_zyx_to_matrix, joint_positions,
                       matrix_to_euler_zyx)

log = logging.getLogger(__name__)

#: Clips kept out of the pose database and pose trees, for evaluation.
HELD_OUT_CLIPS: tuple[str, ...] = ("02_02", "05_03", "06_02", "07_05", "08_04", "09_05",
                                   "64_08", "113_27", "01_08")
#: Poses closer than this in every body-joint angle are the same pose, degrees.
MIN_POSE_DIFF_DEG = 5.0
#: Frontal copies get a heading within this many degrees of facing the camera.
FRONTAL_HEADING_DEG = 45.0
#: A whole clip is grounded at this percentile of its per-frame lowest points.
GROUND_PERCENTILE = 2.0
#: Channels whose range over the data is below this count as constant, degrees.
CONSTANT_CHANNEL_DEG = 1e-6
#: The 5-degree rule's search grid: cells in this many channels, hashed to this many buckets.
GRID_CHANNELS = 4
GRID_BUCKETS = 1 << 20
#: Bump when the database build changes, so cached databases are rebuilt.
CODE_VERSION = 2
#: Format version of the cached ``.npz``.
CACHE_VERSION = 1

Progress = Callable[[str, int, int], None]


def list_clips(mocap_dir: str | Path) -> list[Path]:
    """All ``*.bvh`` and ``*.bvh.gz`` files below ``mocap_dir``, sorted by path."""
    d = Path(mocap_dir)
    if not d.is_dir():
        raise ValueError(f"{d}: mocap folder not found")
    return sorted([*d.rglob("*.bvh"), *d.rglob("*.bvh.gz")])


def clip_id(path: str | Path) -> str:
    """The clip's name without folders and suffixes: ``.../01/01_02.bvh.gz`` -> ``"01_02"``."""
    name = Path(path).name
    for suffix in (".gz", ".bvh"):
        name = name.removesuffix(suffix)
    return name


def load_clip(path: str | Path) -> tuple[np.ndarray, Skeleton, float]:
    """Poses of a CMU BVH clip without the converter's T-pose frame 0 and all-zero frames.

    Returns
    -------
    poses : (F, 78) float64 ndarray
        Metres and radians, in the file's own placement.
    skeleton : Skeleton
    fps : float
    """
    clip = read_bvh(path)
    keep = np.any(clip.motion != 0.0, axis=1)
    keep[0] = False
    return bvh_to_poses(clip)[keep], bvh_skeleton(clip), clip.fps


def leg_length(skeleton: Skeleton) -> float:
    """Hip-to-ankle length, metres, the mean of both legs."""
    lengths = skeleton.lengths
    return float(np.mean([lengths[INDEX[a]] + lengths[INDEX[b]]
                          for a, b in (("LeftLeg", "LeftFoot"), ("RightLeg", "RightFoot"))]))


def place_on_ground(skeleton: Skeleton, poses: np.ndarray, *, per_frame: bool,
                    percentile: float = GROUND_PERCENTILE) -> np.ndarray:
    """Shift the root height so the lowest skeleton point (toe ends included) is at y = 0.

    Parameters
    ----------
    skeleton : Skeleton
    poses : (N, 78) float ndarray
    per_frame : bool
        True: every frame on its own (database poses). False: one shift for the whole
        clip, by the ``percentile`` of the per-frame lowest points, so jumps stay jumps.

    Returns
    -------
    (N, 78) float64 ndarray, a new array.
    """
    out = _as_poses(poses, "poses").copy()
    if len(out) == 0:
        return out
    lowest = joint_positions(skeleton, out)[:, :, 1].min(axis=1)
    out[:, 1] -= lowest if per_frame else np.percentile(lowest, percentile)
    return out


def retarget(poses: np.ndarray, src: Skeleton, dst: Skeleton, *,
             ground: str | None = "clip") -> np.ndarray:
    """Poses of ``src`` for the body ``dst`` (same hierarchy, other bone lengths).

    Angles are copied; the root translation is scaled by the ratio of leg lengths. Then
    ``ground`` = ``"clip"`` puts the clip on the ground as a whole, ``"frame"`` every frame
    on its own (see :func:`place_on_ground`), None leaves the height as scaled.

    Returns
    -------
    (N, 78) float64 ndarray
    """
    if ground not in ("clip", "frame", None):
        raise ValueError(f"ground must be 'clip', 'frame' or None, got {ground!r}")
    out = _as_poses(poses, "poses").copy()
    out[:, :3] *= leg_length(dst) / leg_length(src)
    if ground is None:
        return out
    return place_on_ground(dst, out, per_frame=ground == "frame")


def heading(poses: np.ndarray) -> np.ndarray:
    """(N,) float64 heading of each pose, radians in [-pi, pi] (see the Convention)."""
    p = _as_poses(poses, "poses")
    forward = euler_zyx_to_matrix(p[:, 3:6])[:, :, 2]
    return np.arctan2(forward[:, 0], forward[:, 2])


def rotate_heading(poses: np.ndarray, angle: np.ndarray | float, *,
                   move_position: bool = True) -> np.ndarray:
    """Turn poses about world +y by ``angle`` radians (scalar or (N,)), pitch and roll kept.

    With ``move_position`` the root's x, z turn about the world origin too, so a whole clip
    turns rigidly.

    Returns
    -------
    (N, 78) float64 ndarray, a new array.
    """
    out = _as_poses(poses, "poses").copy()
    a = np.broadcast_to(np.asarray(angle, dtype=np.float64), (len(out),))
    c, s = np.cos(a), np.sin(a)
    turn = np.zeros((len(out), 3, 3))
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 1, 1], turn[:, 2, 0], turn[:, 2, 2] = c, s, 1, -s, c
    out[:, 3:6] = matrix_to_euler_zyx(turn @ euler_zyx_to_matrix(out[:, 3:6]))
    if move_position:
        x, z = out[:, 0].copy(), out[:, 2].copy()
        out[:, 0], out[:, 2] = c * x + s * z, -s * x + c * z
    return out


def set_heading(poses: np.ndarray, yaw: np.ndarray | float, *,
                move_position: bool = False) -> np.ndarray:
    """Poses turned about world +y to heading ``yaw`` (radians, scalar or (N,)).

    The root's pitch and roll stay; its Z-Y-X Euler angles are rewritten. With
    ``move_position`` the root's x, z turn about the origin by the same per-frame angle.

    Returns
    -------
    (N, 78) float64 ndarray
    """
    p = _as_poses(poses, "poses")
    return rotate_heading(p, np.asarray(yaw, dtype=np.float64) - heading(p),
                          move_position=move_position)


def _as_poses(poses: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != POSE_DIM:
        raise ValueError(f"{name} must have shape (N, {POSE_DIM}), got {p.shape}")
    return p


# --- the 5-degree rule ---------------------------------------------------------------------

@numba.njit(cache=True)
def _linf_wrapped(a, b):  # pragma: no cover - numba
    worst = 0.0
    for c in range(a.shape[0]):
        d = abs(a[c] - b[c])
        if d > 180.0:
            d = 360.0 - d
        if d > worst:
            worst = d
    return worst


@numba.njit(cache=True)
def _thin_sequences(deg, starts, min_deg):  # pragma: no cover - numba
    keep = np.zeros(deg.shape[0], np.bool_)
    for k in range(starts.shape[0] - 1):
        last = starts[k]
        if last < starts[k + 1]:
            keep[last] = True
        for i in range(starts[k] + 1, starts[k + 1]):
            if _linf_wrapped(deg[i], deg[last]) >= min_deg:
                keep[i] = True
                last = i
    return keep


@numba.njit(cache=True)
def _greedy_grid(deg, order, keep, head, nxt, grid_ch, min_deg):  # pragma: no cover - numba
    """Greedy pass over ``order``, marking accepted rows in ``keep``.

    Kept rows are chained per hash bucket of their cells (``min_deg`` wide, periodic) in the
    ``grid_ch`` channels: a pose closer than ``min_deg`` in every channel lies in one of
    the 3^g neighbouring cells, so only their buckets are searched.
    """
    g = grid_ch.shape[0]
    n_cells = int(round(360.0 / min_deg))
    cell = 360.0 / n_cells
    n_buckets = head.shape[0]
    cidx = np.empty(g, np.int64)
    for i in order:
        for a in range(g):
            cidx[a] = int(deg[i, grid_ch[a]] / cell) % n_cells
        ok = True
        for code in range(3**g):
            key = 0
            rem = code
            for a in range(g):
                key = key * n_cells + (cidx[a] + rem % 3 - 1) % n_cells
                rem //= 3
            j = head[key % n_buckets]
            while j >= 0 and ok:
                ok = _linf_wrapped(deg[i], deg[j]) >= min_deg
                j = nxt[j]
            if not ok:
                break
        if ok:
            keep[i] = True
            key = 0
            for a in range(g):
                key = key * n_cells + cidx[a]
            nxt[i] = head[key % n_buckets]
            head[key % n_buckets] = i


def distinct_poses(angles: np.ndarray, *, min_angle: float = np.radians(MIN_POSE_DIFF_DEG),
                   seed: int = 0, sequences: np.ndarray | None = None) -> np.ndarray:
    """Indices of a greedy set of poses that differ pairwise by ``min_angle`` in some angle.

    Exact greedy: each sequence is thinned against its last kept frame first (neighbouring
    frames are alike), the survivors go through a greedy pass in a seeded random order,
    then the frames the first step dropped, in case the pose that covered one was dropped.
    Each candidate is compared (wrapped L-inf) with the kept poses in its neighbouring
    cells of a periodic grid over the ``GRID_CHANNELS`` most spread channels. So no two kept
    poses are closer than ``min_angle`` and every pose is within ``min_angle`` of a kept one.

    Parameters
    ----------
    angles : (N, C) float ndarray
        The angles that count, radians; differences are wrapped to +-pi.
    min_angle : float
        Radians, at most 90 degrees.
    seed : int
        Order of the greedy pass.
    sequences : (N,) int ndarray or None
        Sequence label of each pose, each sequence in consecutive rows; None: one sequence.

    Returns
    -------
    (K,) int64 ndarray, sorted.
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"angles must be 2-D (N, C), got shape {a.shape}")
    if not 0 < min_angle <= np.pi / 2:
        raise ValueError(f"min_angle must be in (0, pi/2] radians, got {min_angle}")
    n = len(a)
    if n == 0 or a.shape[1] == 0:
        return np.arange(min(n, 1), dtype=np.int64)
    deg = np.mod(np.degrees(a), 360.0)
    deg[deg >= 360.0] = 0.0
    # Most spread channels first: the grid uses them and mismatches show up early.
    spread = 1.0 - np.abs(np.exp(1j * np.radians(deg)).mean(axis=0))
    deg = np.ascontiguousarray(deg[:, np.argsort(-spread, kind="stable")])
    min_deg = float(np.degrees(min_angle))
    if sequences is None:
        starts = np.array([0, n])
    else:
        labels = np.asarray(sequences)
        if labels.shape != (n,):
            raise ValueError(f"sequences must have shape ({n},), got {labels.shape}")
        starts = np.concatenate([[0], np.flatnonzero(np.diff(labels)) + 1, [n]])
    first = _thin_sequences(deg, starts.astype(np.int64), min_deg)
    rng = np.random.default_rng(seed)
    keep = np.zeros(n, np.bool_)
    head = np.full(GRID_BUCKETS, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    grid = np.arange(min(GRID_CHANNELS, deg.shape[1]), dtype=np.int64)
    for chosen in (first, ~first):
        _greedy_grid(deg, rng.permutation(np.flatnonzero(chosen)), keep, head, nxt, grid, min_deg)
    return np.flatnonzero(keep)


def active_channels(angles: np.ndarray) -> np.ndarray:
    """Columns of ``angles (N, 75)`` the 5-degree rule uses: body joints, not constant.

    Returns
    -------
    (C,) int64 ndarray of column indices into the 75 angles (root orientation excluded).
    """
    a = np.degrees(np.asarray(angles, dtype=np.float64)[:, 3:])
    spread = a.max(axis=0) - a.min(axis=0) if len(a) else np.zeros(a.shape[1])
    return np.flatnonzero(spread > CONSTANT_CHANNEL_DEG) + 3


# --- the database ----------------------------------------------------------------------------

@dataclass(frozen=True)
class PoseDatabase:
    """Distinct poses: their angles and where each came from.

    The first ``2 * n_body`` rows are mocap poses (the random-heading copies, then the
    frontal copies, in the same order), the rest the generated game poses likewise.

    Attributes
    ----------
    angles : (N, 75) float32 ndarray
        The rotational part of the pose vector (root orientation first), radians.
    source : (N,) int32 ndarray
        Index into ``clips``, -1 for generated game poses.
    frame : (N,) int32 ndarray
        Frame in the clip, counting from the first frame :func:`load_clip` returns; for a
        game pose its index among the generated ones.
    clips : tuple of str
        Clip ids.
    frames_read, n_body, n_game : int
        Mocap frames read; distinct body poses and distinct game poses before the heading
        copies.
    build_s : float
        Seconds the build took.
    """

    angles: np.ndarray
    source: np.ndarray
    frame: np.ndarray
    clips: tuple[str, ...]
    frames_read: int = 0
    n_body: int = 0
    n_game: int = 0
    build_s: float = 0.0

    def __len__(self) -> int:
        return len(self.angles)

    def poses(self, skeleton: Skeleton) -> np.ndarray:
        """(N, 78) float64 poses on ``skeleton``: root at x = z = 0, each frame on the ground."""
        p = np.zeros((len(self.angles), POSE_DIM))
        p[:, 3:] = self.angles
        return place_on_ground(skeleton, p, per_frame=True)


def _with_headings(angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(2N, 75): a random-heading copy and a frontal copy of each pose."""
    p = np.zeros((len(angles), POSE_DIM))
    p[:, 3:] = angles
    spread = np.radians(FRONTAL_HEADING_DEG)
    anywhere = set_heading(p, rng.uniform(-np.pi, np.pi, len(p)))
    frontal = set_heading(p, rng.uniform(-spread, spread, len(p)))
    return np.concatenate([anywhere, frontal])[:, 3:]


def build_pose_database(mocap_dir: str | Path, *, seed: int = 0, include_held_out: bool = False,
                        progress: Progress | None = None) -> PoseDatabase:
    """Build the pose database from the clips below ``mocap_dir`` (see the module notes).

    Parameters
    ----------
    mocap_dir : str or Path
    seed : int
        Seeds the greedy order, the headings and the game poses.
    include_held_out : bool
        Also use ``HELD_OUT_CLIPS``.
    progress : callable(stage, done, total) or None
        Called as the build goes on.

    Raises
    ------
    ValueError
        If the folder has no usable clip.
    """
    t0 = time.perf_counter()
    tick = progress or (lambda stage, done, total: None)
    paths = [p for p in list_clips(mocap_dir)
             if include_held_out or clip_id(p) not in HELD_OUT_CLIPS]
    if not paths:
        raise ValueError(f"{mocap_dir}: no BVH clips to build the pose database from")
    parts, skeletons = [], []
    for k, path in enumerate(paths):
        poses, sk, _ = load_clip(path)
        parts.append(poses[:, 3:])
        skeletons.append(sk)
        tick("read clips", k + 1, len(paths))
    angles = np.concatenate(parts)
    sequences = np.repeat(np.arange(len(parts)), [len(a) for a in parts])
    frames = np.concatenate([np.arange(len(a)) for a in parts])
    channels = active_channels(angles)
    tick("distinct poses", 0, 2)
    body = distinct_poses(angles[:, channels], seed=seed, sequences=sequences)
    tick("distinct poses", 1, 2)
    game_all = motions.game_poses(skeletons[0], seed=seed)[:, 3:]  # angles only: any body
    game = game_all[distinct_poses(game_all[:, channels], seed=seed)]
    tick("distinct poses", 2, 2)
    rng = np.random.default_rng(seed)
    out = np.concatenate([_with_headings(angles[body], rng), _with_headings(game, rng)])
    tick("headings", 1, 1)
    n_game = len(game)
    db = PoseDatabase(
        angles=out.astype(np.float32),
        source=np.concatenate([np.tile(sequences[body], 2), np.full(2 * n_game, -1)]
                              ).astype(np.int32),
        frame=np.concatenate([np.tile(frames[body], 2), np.tile(np.arange(n_game), 2)]
                             ).astype(np.int32),
        clips=tuple(clip_id(p) for p in paths), frames_read=len(angles), n_body=len(body),
        n_game=n_game, build_s=time.perf_counter() - t0)
    log.info("pose database: %d clips, %d frames, %d body poses, %d game poses, %d in all, %.1f s",
             len(paths), db.frames_read, db.n_body, db.n_game, len(db), db.build_s)
    return db


def pose_database_path(*, seed: int = 0, include_held_out: bool = False) -> Path:
    """Where :func:`load_pose_database` caches a database with these options."""
    return cache.cache_dir() / f"posedb-s{seed}{'-all' if include_held_out else ''}.npz"


def database_key(mocap_dir: str | Path | None = None, *, seed: int = 0,
                 include_held_out: bool = False) -> str:
    """Cache key of the pose database built from a mocap folder with these options: the clip
    files (names, sizes, times), ``CODE_VERSION`` and the options; cheap (no clip is read)."""
    folder = cache.mocap_dir(mocap_dir)
    return cache.fingerprint(cache.files_fingerprint(list_clips(folder)), CODE_VERSION, seed,
                             include_held_out)


def load_pose_database(mocap_dir: str | Path | None = None, *, rebuild: bool = False,
                       progress: Progress | None = None, seed: int = 0,
                       include_held_out: bool = False) -> PoseDatabase:
    """The pose database from the cache, built (and cached) when missing, stale or corrupt.

    ``mocap_dir`` is resolved by :func:`treemocap.cache.mocap_dir`. The cache key covers
    the clip files (names, sizes, times), ``CODE_VERSION`` and the options.
    """
    folder = cache.mocap_dir(mocap_dir)
    key = database_key(folder, seed=seed, include_held_out=include_held_out)
    path = pose_database_path(seed=seed, include_held_out=include_held_out)
    if not rebuild:
        try:
            arrays, meta = cache.load_npz(path, version=CACHE_VERSION, key=key)
            info = meta["info"]
            return PoseDatabase(arrays["angles"], arrays["source"], arrays["frame"],
                                tuple(str(c) for c in arrays["clips"]),
                                frames_read=int(info["frames_read"]), n_body=int(info["n_body"]),
                                n_game=int(info["n_game"]), build_s=float(info["build_s"]))
        except (cache.CacheError, KeyError) as e:
            log.info("rebuilding the pose database: %s", e)
    db = build_pose_database(folder, seed=seed, include_held_out=include_held_out,
                             progress=progress)
    cache.save_npz(path, {"angles": db.angles, "source": db.source, "frame": db.frame,
                          "clips": np.array(db.clips, dtype=str)},
                   version=CACHE_VERSION, key=key,
                   info={"frames_read": db.frames_read, "n_body": db.n_body,
                         "n_game": db.n_game, "build_s": db.build_s})
    return db


__all__ = ["HELD_OUT_CLIPS", "PoseDatabase", "active_channels", "build_pose_database",
           "clip_id", "distinct_poses", "heading", "leg_length", "list_clips", "load_clip",
           "load_pose_database", "place_on_ground", "pose_database_path", "retarget",
           "rotate_heading", "set_heading"]
