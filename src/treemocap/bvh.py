"""BVH motion files: parsed hierarchies with (F, C) channel arrays, conversion to pose vectors, writing.

Convention
----------
Rotation channels are Euler angles in degrees applied in the order listed (the standard BVH
reading: ``CHANNELS 3 Zrotation Yrotation Xrotation`` means ``Rz @ Ry @ Rx``). Lengths are
in the file's own unit; :func:`bvh_to_poses` converts to metres (CMU files use
(1/0.45) inch units, about 0.0564 m; files written here are in metres).
"""

from __future__ import annotations

import gzip
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .skeleton import (COLLAPSED, INDEX, N_POINTS, N_ROT, NAMES, PARENTS, POSE_DIM, Skeleton,
                       euler_zyx_to_matrix, matrix_to_euler_zyx)

#: Guards against absurd inputs.
MAX_JOINTS = 1024
MAX_FRAMES = 5_000_000
MAX_CHANNELS_PER_JOINT = 9

#: One CMU ASF length unit in metres ((1/0.45) inch).
CMU_UNIT_M = 0.0254 / 0.45

_VALID_CHANNELS = {"Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation"}


class BvhError(ValueError):
    """A malformed BVH file; the message names the file and line."""


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file.

    Attributes
    ----------
    names : tuple of str
        Joint names in file order; end sites are named ``"<parent>/End Site"``.
    parents : (J,) int ndarray
        Parent index of each joint, -1 for the root.
    offsets : (J, 3) float64 ndarray
        OFFSET values in the file's unit.
    channels : tuple of tuple of str
        Channel names of each joint (empty for end sites).
    motion : (F, C) float64 ndarray
        Channel values per frame, C = total number of channels.
    frame_time : float
        Seconds per frame.
    path : str
        Where it came from, for messages.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray
    frame_time: float
    path: str = "<bvh>"

    @property
    def channel_index(self) -> list[int]:
        """Start column of each joint's channels in ``motion``."""
        starts, c = [], 0
        for ch in self.channels:
            starts.append(c)
            c += len(ch)
        return starts

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


def _open_text(path: Path) -> str:
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
                return f.read()
        return path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise BvhError(f"{path}: file not found") from None
    except (OSError, EOFError) as e:
        raise BvhError(f"{path}: cannot read ({e})") from None


def read_bvh(path: str | Path) -> BvhClip:
    """Read a BVH file (plain or ``.bvh.gz``).

    Raises
    ------
    BvhError
        For any malformed content, naming the file and line.
    """
    path = Path(path)
    return parse_bvh(_open_text(path), source=str(path))


def parse_bvh(text: str, *, source: str = "<bvh>") -> BvhClip:
    """Parse BVH text; see :func:`read_bvh`."""
    lines = text.splitlines()
    tokens: list[tuple[str, int]] = []
    motion_line = None
    for ln, line in enumerate(lines, start=1):
        stripped = line.strip()
        if stripped.upper().startswith("MOTION"):
            motion_line = ln
            break
        for tok in stripped.replace("{", " { ").replace("}", " } ").split():
            tokens.append((tok, ln))
    if not tokens or tokens[0][0].upper() != "HIERARCHY":
        raise BvhError(f"{source}:1: expected HIERARCHY")
    if motion_line is None:
        raise BvhError(f"{source}:{len(lines)}: no MOTION section (file truncated?)")

    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []
    pos = 1
    pending: int | None = None

    def need(k: int) -> None:
        if pos + k > len(tokens):
            raise BvhError(f"{source}:{tokens[-1][1]}: hierarchy ends early (file truncated?)")

    while pos < len(tokens):
        tok, ln = tokens[pos]
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            need(2)
            if up == "ROOT" and (names or stack):
                raise BvhError(f"{source}:{ln}: a second ROOT is not supported")
            if up == "JOINT" and not stack:
                raise BvhError(f"{source}:{ln}: JOINT outside of any joint")
            name = tokens[pos + 1][0]
            if len(names) >= MAX_JOINTS:
                raise BvhError(f"{source}:{ln}: more than {MAX_JOINTS} joints")
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = len(names) - 1
            pos += 2
        elif up == "END":
            need(2)
            if not stack:
                raise BvhError(f"{source}:{ln}: End Site outside of any joint")
            names.append(f"{names[stack[-1]]}/End Site")
            parents.append(stack[-1])
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            pending = len(names) - 1
            pos += 2
        elif tok == "{":
            if pending is None:
                raise BvhError(f"{source}:{ln}: unexpected '{{'")
            stack.append(pending)
            pending = None
            pos += 1
        elif tok == "}":
            if not stack:
                raise BvhError(f"{source}:{ln}: unbalanced '}}'")
            stack.pop()
            pos += 1
        elif up == "OFFSET":
            need(4)
            if not stack:
                raise BvhError(f"{source}:{ln}: OFFSET outside of any joint")
            try:
                vals = [float(tokens[pos + k][0]) for k in (1, 2, 3)]
            except ValueError:
                raise BvhError(f"{source}:{ln}: OFFSET needs three numbers") from None
            if not all(math.isfinite(v) for v in vals):
                raise BvhError(f"{source}:{ln}: OFFSET is not finite")
            offsets[stack[-1]] = vals
            pos += 4
        elif up == "CHANNELS":
            need(2)
            if not stack:
                raise BvhError(f"{source}:{ln}: CHANNELS outside of any joint")
            try:
                n = int(tokens[pos + 1][0])
            except ValueError:
                raise BvhError(f"{source}:{ln}: CHANNELS needs a count") from None
            if not 0 <= n <= MAX_CHANNELS_PER_JOINT:
                raise BvhError(f"{source}:{ln}: bad channel count {n}")
            need(2 + n)
            ch = tuple(tokens[pos + 2 + k][0] for k in range(n))
            bad = [c for c in ch if c not in _VALID_CHANNELS]
            if bad:
                raise BvhError(f"{source}:{ln}: unknown channel {bad[0]!r} "
                               f"(wrong channel count for joint {names[stack[-1]]!r}?)")
            channels[stack[-1]] = ch
            pos += 2 + n
        elif tok in _VALID_CHANNELS:
            raise BvhError(f"{source}:{ln}: wrong channel count: extra channel {tok!r}")
        else:
            raise BvhError(f"{source}:{ln}: unexpected token {tok!r}")
    if stack:
        raise BvhError(f"{source}:{motion_line}: hierarchy has unclosed braces")
    if not names:
        raise BvhError(f"{source}:{motion_line}: no joints")

    # MOTION header
    ln = motion_line
    header: dict[str, str] = {}
    while len(header) < 2:
        if ln >= len(lines):
            raise BvhError(f"{source}:{ln}: MOTION header incomplete (file truncated?)")
        line = lines[ln].strip()
        ln += 1
        if not line:
            continue
        key, _, val = line.partition(":")
        key = key.strip().lower()
        if key not in ("frames", "frame time"):
            raise BvhError(f"{source}:{ln}: expected 'Frames:' or 'Frame Time:', got {line[:40]!r}")
        header[key] = val.strip()
    try:
        n_frames = int(header["frames"])
        frame_time = float(header["frame time"])
    except ValueError:
        raise BvhError(f"{source}:{ln}: bad Frames or Frame Time value") from None
    if not 0 <= n_frames <= MAX_FRAMES:
        raise BvhError(f"{source}:{ln}: frame count {n_frames} out of range (max {MAX_FRAMES})")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise BvhError(f"{source}:{ln}: Frame Time must be positive")

    n_ch = sum(len(c) for c in channels)
    data_lines = [l for l in lines[ln:ln + n_frames + 1000] if l.strip()]
    if len(data_lines) < n_frames:
        raise BvhError(f"{source}:{len(lines)}: {n_frames} frames declared, "
                       f"{len(data_lines)} found (file truncated?)")
    if len(data_lines) > n_frames:
        raise BvhError(f"{source}:{ln + n_frames + 1}: more frame lines than the {n_frames} declared")
    try:
        motion = np.array(" ".join(data_lines).split(), dtype=np.float64)
    except ValueError:
        motion = None
    if motion is None or motion.size != n_frames * n_ch:
        for i, l in enumerate(data_lines):
            parts = l.split()
            try:
                [float(p) for p in parts]
            except ValueError:
                raise BvhError(f"{source}:{ln + 1 + i}: frame {i} has a value that is not a number") from None
            if len(parts) != n_ch:
                raise BvhError(f"{source}:{ln + 1 + i}: frame {i} has {len(parts)} values, "
                               f"the hierarchy has {n_ch} channels")
    motion = motion.reshape(n_frames, n_ch)
    bad = ~np.isfinite(motion)
    if bad.any():
        i = int(np.argwhere(bad.any(axis=1))[0, 0])
        raise BvhError(f"{source}:{ln + 1 + i}: frame {i} has a NaN or infinite value")
    return BvhClip(tuple(names), np.asarray(parents, dtype=np.int64), np.asarray(offsets, dtype=np.float64),
                   tuple(channels), motion, frame_time, source)


def _channel_rotation(names: tuple[str, ...], values: np.ndarray) -> np.ndarray:
    """(F, k) degrees in the listed channel order -> (F, 3, 3) rotations."""
    out = np.broadcast_to(np.eye(3), values.shape[:1] + (3, 3)).copy()
    for k, ch in enumerate(names):
        if not ch.endswith("rotation"):
            continue
        a = np.radians(values[:, k])
        c, s = np.cos(a), np.sin(a)
        m = np.zeros(values.shape[:1] + (3, 3))
        ax = "XYZ".index(ch[0])
        i, j = [(1, 2), (2, 0), (0, 1)][ax]
        m[:, ax, ax] = 1.0
        m[:, i, i] = c
        m[:, j, j] = c
        m[:, i, j] = -s
        m[:, j, i] = s
        out = out @ m
    return out


def guess_unit(clip: BvhClip) -> float:
    """Metres per file unit, guessed from the skeleton's leg length (m, CMU units or cm)."""
    idx = {n: i for i, n in enumerate(clip.names)}
    leg = 0.0
    for n in ("LeftUpLeg", "LeftLeg", "LeftFoot"):
        if n in idx:
            leg += float(np.linalg.norm(clip.offsets[idx[n]]))
    if leg <= 0:
        leg = float(np.linalg.norm(clip.offsets, axis=1).sum()) / 4.0
    if leg < 3.0:
        return 1.0
    if leg < 40.0:
        return CMU_UNIT_M
    if leg < 400.0:
        return 0.01
    return 0.001


def bvh_skeleton(clip: BvhClip, *, unit: float | None = None) -> Skeleton:
    """Our 30-point skeleton from a BVH hierarchy with CMU joint names, in metres.

    Collapsed finger chains give the hand ends; end sites give the head top and toe ends.
    """
    unit = guess_unit(clip) if unit is None else unit
    idx = {n: i for i, n in enumerate(clip.names)}
    off = np.zeros((N_POINTS, 3))
    for j, name in enumerate(NAMES):
        if j < N_ROT:
            if name not in idx:
                raise BvhError(f"{clip.path}: joint {name!r} missing from the hierarchy")
            off[j] = clip.offsets[idx[name]]
            continue
        parent = NAMES[PARENTS[j]]
        if name in COLLAPSED:
            chain = COLLAPSED[name]
            node = parent
            total = np.zeros(3)
            ok = True
            for link in chain:
                key = f"{node}/End Site" if link == "End Site" else link
                if key not in idx:
                    ok = False
                    break
                total += clip.offsets[idx[key]]
                node = key
            if ok:
                off[j] = total
                continue
        key = f"{parent}/End Site"
        if key not in idx:
            raise BvhError(f"{clip.path}: no end site below {parent!r} for {name!r}")
        off[j] = clip.offsets[idx[key]]
    return Skeleton(off * unit)


def bvh_to_poses(clip: BvhClip, *, unit: float | None = None) -> np.ndarray:
    """Pose vectors (F, 78) from a BVH clip with CMU joint names.

    Root position is converted to metres; angles to radians in Z-Y-X order (channels in
    another order are converted through rotation matrices).
    """
    unit = guess_unit(clip) if unit is None else unit
    idx = {n: i for i, n in enumerate(clip.names)}
    starts = clip.channel_index
    n = clip.motion.shape[0]
    poses = np.zeros((n, POSE_DIM))
    root = 0
    rch = clip.channels[root]
    for axis, ch in enumerate(("Xposition", "Yposition", "Zposition")):
        if ch in rch:
            poses[:, axis] = clip.motion[:, starts[root] + rch.index(ch)] * unit
    for j in range(N_ROT):
        name = NAMES[j]
        if name not in idx:
            raise BvhError(f"{clip.path}: joint {name!r} missing from the hierarchy")
        k = idx[name]
        ch = clip.channels[k]
        rot = [c for c in ch if c.endswith("rotation")]
        vals = clip.motion[:, starts[k]:starts[k] + len(ch)]
        if tuple(rot) == ("Zrotation", "Yrotation", "Xrotation"):
            cols = [ch.index(c) for c in rot]
            poses[:, 3 + 3 * j:6 + 3 * j] = np.radians(vals[:, cols])
        elif rot:
            poses[:, 3 + 3 * j:6 + 3 * j] = matrix_to_euler_zyx(_channel_rotation(ch, vals))
    return poses


def _fmt(v: float) -> str:
    return f"{v:.9g}"


def write_bvh(path: str | Path, skeleton: Skeleton, poses: np.ndarray, *, frame_time: float) -> None:
    """Write poses as a BVH file in metres with our 30-point hierarchy.

    Parameters
    ----------
    path : str or Path
        Output file (``.gz`` suffix writes gzip).
    skeleton : Skeleton
    poses : (F, 78) float ndarray
    frame_time : float
        Seconds per frame.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if poses.shape[1] != POSE_DIM:
        raise ValueError(f"poses must have {POSE_DIM} columns, got {poses.shape}")
    out = io.StringIO()
    out.write("HIERARCHY\n")
    children = {j: [k for k in range(N_POINTS) if PARENTS[k] == j] for j in range(N_POINTS)}

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        o = skeleton.offsets[j]
        if j >= N_ROT:
            out.write(f"{pad}End Site\n{pad}{{\n{pad}  OFFSET {_fmt(o[0])} {_fmt(o[1])} {_fmt(o[2])}\n{pad}}}\n")
            return
        kind = "ROOT" if j == 0 else "JOINT"
        out.write(f"{pad}{kind} {NAMES[j]}\n{pad}{{\n")
        out.write(f"{pad}  OFFSET {_fmt(o[0])} {_fmt(o[1])} {_fmt(o[2])}\n")
        if j == 0:
            out.write(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n")
        else:
            out.write(f"{pad}  CHANNELS 3 Zrotation Yrotation Xrotation\n")
        for c in children[j]:
            emit(c, depth + 1)
        out.write(f"{pad}}}\n")

    emit(0, 0)
    out.write(f"MOTION\nFrames: {poses.shape[0]}\nFrame Time: {_fmt(frame_time)}\n")
    vals = np.concatenate([poses[:, :3], np.degrees(poses[:, 3:])], axis=1)
    for row in vals:
        out.write(" ".join(f"{v:.10g}" for v in row))
        out.write("\n")
    path = Path(path)
    if path.suffix == ".gz":
        with gzip.open(path, "wt", encoding="utf-8") as f:
            f.write(out.getvalue())
    else:
        path.write_text(out.getvalue())


def skeleton_index(name: str) -> int:
    """Index of a skeleton point by its BVH name."""
    return INDEX[name]


__all__ = ["BvhClip", "BvhError", "read_bvh", "parse_bvh", "bvh_skeleton", "bvh_to_poses",
           "write_bvh", "guess_unit", "CMU_UNIT_M", "euler_zyx_to_matrix"]
