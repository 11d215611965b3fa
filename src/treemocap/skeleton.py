"""The 27-joint skeleton as arrays (names, parents, offsets) and batched forward kinematics.

Convention
----------
The hierarchy is the CMU BVH one (see ``../shared/data/mocap/README.md``) with the finger
chain collapsed:

* 25 rotating joints, the CMU joints minus the six finger/thumb joints that CMU did not
  capture (``LeftFingerBase``, ``LeftHandIndex1``, ``LThumb`` and their right twins);
* 2 rigid hand-end joints (``LeftHandEnd``, ``RightHandEnd``) standing where the collapsed
  finger chain ends, so the hand has a length;
* 3 end sites (``HeadTop``, ``LeftToeEnd``, ``RightToeEnd``), as BVH ``End Site`` entries.

That makes the paper's 27 joints plus 3 end sites: 30 points in all, topologically sorted,
root first (``parents[0] == -1``).

A pose is a ``(D,) = (78,)`` float vector: the root position in metres (world frame, y up),
then for each rotating joint its three BVH Euler angles in **radians**, in the BVH channel
order Z, Y, X, so the local rotation is ``Rz(z) @ Ry(y) @ Rx(x)``. The first rotating joint
is the root, whose angles give the body orientation in the world. Euler angles in the
data's own order keep BVH reading and writing lossless and make the paper's "5 degrees in
any joint angle" rule and the per-joint motion variances direct to compute.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: Points of the skeleton: (name, parent name). Rotating joints first, in BVH order.
_HIERARCHY: tuple[tuple[str, str | None], ...] = (
    ("Hips", None),
    ("LHipJoint", "Hips"),
    ("LeftUpLeg", "LHipJoint"),
    ("LeftLeg", "LeftUpLeg"),
    ("LeftFoot", "LeftLeg"),
    ("LeftToeBase", "LeftFoot"),
    ("RHipJoint", "Hips"),
    ("RightUpLeg", "RHipJoint"),
    ("RightLeg", "RightUpLeg"),
    ("RightFoot", "RightLeg"),
    ("RightToeBase", "RightFoot"),
    ("LowerBack", "Hips"),
    ("Spine", "LowerBack"),
    ("Spine1", "Spine"),
    ("Neck", "Spine1"),
    ("Neck1", "Neck"),
    ("Head", "Neck1"),
    ("LeftShoulder", "Spine1"),
    ("LeftArm", "LeftShoulder"),
    ("LeftForeArm", "LeftArm"),
    ("LeftHand", "LeftForeArm"),
    ("RightShoulder", "Spine1"),
    ("RightArm", "RightShoulder"),
    ("RightForeArm", "RightArm"),
    ("RightHand", "RightForeArm"),
    ("LeftHandEnd", "LeftHand"),
    ("RightHandEnd", "RightHand"),
    ("HeadTop", "Head"),
    ("LeftToeEnd", "LeftToeBase"),
    ("RightToeEnd", "RightToeBase"),
)

NAMES: tuple[str, ...] = tuple(n for n, _ in _HIERARCHY)
PARENTS: np.ndarray = np.array(
    [-1 if p is None else NAMES.index(p) for _, p in _HIERARCHY], dtype=np.int64
)
INDEX: dict[str, int] = {n: i for i, n in enumerate(NAMES)}
N_POINTS = len(NAMES)  # 30
N_JOINTS = 27  # rotating joints + hand ends
N_ROT = 25  # joints with three Euler angles
POSE_DIM = 3 + 3 * N_ROT  # 78
END_SITES = NAMES[N_JOINTS:]

#: Rigid points: their CMU source joints are collapsed into them (offsets summed).
COLLAPSED = {
    "LeftHandEnd": ("LeftFingerBase", "LeftHandIndex1", "End Site"),
    "RightHandEnd": ("RightFingerBase", "RightHandIndex1", "End Site"),
}

#: The contract's 15 joints: point name, or (point, point) for a midpoint.
CONTRACT_JOINTS: dict[str, str | tuple[str, str]] = {
    "pelvis": "Hips",
    "neck": "Neck",
    "head": ("Head", "HeadTop"),
    "left_shoulder": "LeftArm",
    "left_elbow": "LeftForeArm",
    "left_wrist": "LeftHand",
    "right_shoulder": "RightArm",
    "right_elbow": "RightForeArm",
    "right_wrist": "RightHand",
    "left_hip": "LeftUpLeg",
    "left_knee": "LeftLeg",
    "left_ankle": "LeftFoot",
    "right_hip": "RightUpLeg",
    "right_knee": "RightLeg",
    "right_ankle": "RightFoot",
}
CONTRACT_NAMES: tuple[str, ...] = tuple(CONTRACT_JOINTS)


def _other_side(name: str) -> str:
    for a, b in (("Left", "Right"), ("LHip", "RHip"), ("left_", "right_")):
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    return name


#: Each point's counterpart on the other side of the body (itself on the mid-line).
MIRROR_POINTS: np.ndarray = np.array([INDEX[_other_side(n)] for n in NAMES], dtype=np.int64)
#: The same for the contract joints.
MIRROR_CONTRACT: np.ndarray = np.array([CONTRACT_NAMES.index(_other_side(n)) for n in CONTRACT_NAMES],
                                       dtype=np.int64)


def angle_slice(joint: str) -> slice:
    """Slice of the pose vector holding the (z, y, x) angles of a rotating joint."""
    j = INDEX[joint]
    if j >= N_ROT:
        raise ValueError(f"joint {joint!r} has no rotation channels")
    return slice(3 + 3 * j, 6 + 3 * j)


@dataclass(frozen=True)
class Skeleton:
    """Bone geometry of one body: rest offsets of the 30 points from their parents.

    Parameters
    ----------
    offsets : (30, 3) float ndarray
        Offset of each point from its parent in the parent's rest frame, metres.
        ``offsets[0]`` is the root's offset from the pose's root position (normally zero).
    """

    offsets: np.ndarray

    def __post_init__(self) -> None:
        off = np.asarray(self.offsets, dtype=np.float64)
        if off.shape != (N_POINTS, 3):
            raise ValueError(f"offsets must have shape ({N_POINTS}, 3), got {off.shape}")
        if not np.all(np.isfinite(off)):
            raise ValueError("offsets must be finite")
        off.setflags(write=False)
        object.__setattr__(self, "offsets", off)

    @property
    def lengths(self) -> np.ndarray:
        """(30,) float ndarray: bone length of each point to its parent, metres."""
        return np.linalg.norm(self.offsets, axis=1)

    def scaled(self, factor: float) -> "Skeleton":
        """The same skeleton with every bone multiplied by ``factor``."""
        return Skeleton(self.offsets * float(factor))


def stance_tilt(skeleton: Skeleton) -> float:
    """Radians to turn straight vertical legs back (about the root's x axis) so that the
    ankles lie under the root.

    The CMU root lies behind the hip joints, so vertical legs put the ankles that far before
    it (5 cm for a 1.70 m body); people standing still have them under it (the mocap's
    standing-still frames: the ankles 0.5 cm behind the root at the median, the quartiles
    6 cm behind and 3 cm before).
    """
    off = skeleton.offsets
    sides = (("LHipJoint", "Left"), ("RHipJoint", "Right"))
    forward = np.mean([off[INDEX[h], 2] + off[INDEX[f"{s}UpLeg"], 2] for h, s in sides])
    leg = np.mean([np.linalg.norm(off[INDEX[f"{s}Leg"]]) + np.linalg.norm(off[INDEX[f"{s}Foot"]])
                   for _, s in sides])
    return float(np.arcsin(np.clip(forward / leg, -1.0, 1.0))) if leg > 0 else 0.0


def euler_zyx_to_matrix(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices from BVH Z-Y-X Euler angles.

    Parameters
    ----------
    angles : (..., 3) float ndarray
        (z, y, x) angles in radians; the rotation is ``Rz(z) @ Ry(y) @ Rx(x)``.

    Returns
    -------
    (..., 3, 3) float64 ndarray
    """
    a = np.asarray(angles, dtype=np.float64)
    cz, cy, cx = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sz, sy, sx = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    m = np.empty(a.shape[:-1] + (3, 3))
    m[..., 0, 0] = cz * cy
    m[..., 0, 1] = cz * sy * sx - sz * cx
    m[..., 0, 2] = cz * sy * cx + sz * sx
    m[..., 1, 0] = sz * cy
    m[..., 1, 1] = sz * sy * sx + cz * cx
    m[..., 1, 2] = sz * sy * cx - cz * sx
    m[..., 2, 0] = -sy
    m[..., 2, 1] = cy * sx
    m[..., 2, 2] = cy * cx
    return m


def matrix_to_euler_zyx(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_zyx_to_matrix`: (..., 3, 3) -> (..., 3) (z, y, x) radians.

    At gimbal lock (y = +-90 degrees) x is set to 0 and z takes the whole rotation.
    """
    m = np.asarray(m, dtype=np.float64)
    sy = np.clip(-m[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    lock = np.abs(sy) > 1.0 - 1e-12
    z = np.where(lock, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    x = np.where(lock, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    return np.stack([z, y, x], axis=-1)


@numba.njit(cache=True, fastmath=False)
def _fk_kernel(poses, offsets, parents, n_rot, pos_out, rot_out):  # pragma: no cover - numba
    n = poses.shape[0]
    nj = offsets.shape[0]
    loc = np.empty((3, 3))
    for i in range(n):
        for j in range(nj):
            if j < n_rot:
                z = poses[i, 3 + 3 * j]
                y = poses[i, 4 + 3 * j]
                x = poses[i, 5 + 3 * j]
                cz, sz = np.cos(z), np.sin(z)
                cy, sy = np.cos(y), np.sin(y)
                cx, sx = np.cos(x), np.sin(x)
                loc[0, 0] = cz * cy
                loc[0, 1] = cz * sy * sx - sz * cx
                loc[0, 2] = cz * sy * cx + sz * sx
                loc[1, 0] = sz * cy
                loc[1, 1] = sz * sy * sx + cz * cx
                loc[1, 2] = sz * sy * cx - cz * sx
                loc[2, 0] = -sy
                loc[2, 1] = cy * sx
                loc[2, 2] = cy * cx
            else:
                for a in range(3):
                    for b in range(3):
                        loc[a, b] = 1.0 if a == b else 0.0
            p = parents[j]
            if p < 0:
                for a in range(3):
                    pos_out[i, j, a] = poses[i, a] + offsets[j, a]
                    for b in range(3):
                        rot_out[i, j, a, b] = loc[a, b]
            else:
                for a in range(3):
                    acc = pos_out[i, p, a]
                    for b in range(3):
                        acc += rot_out[i, p, a, b] * offsets[j, b]
                    pos_out[i, j, a] = acc
                    for b in range(3):
                        s = 0.0
                        for c in range(3):
                            s += rot_out[i, p, a, c] * loc[c, b]
                        rot_out[i, j, a, b] = s


def forward_kinematics(skeleton: Skeleton, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions and orientations of all 30 points for a batch of poses.

    Parameters
    ----------
    skeleton : Skeleton
    poses : (N, 78) or (78,) float ndarray
        Pose vectors (see module docstring).

    Returns
    -------
    positions : (N, 30, 3) float64 ndarray
        Point positions in world metres.
    rotations : (N, 30, 3, 3) float64 ndarray
        Global orientation of each point's frame (a rigid point has its parent's).
    """
    p = np.asarray(poses, dtype=np.float64)
    single = p.ndim == 1
    p = np.ascontiguousarray(np.atleast_2d(p))
    if p.shape[1] != POSE_DIM:
        raise ValueError(f"poses must have {POSE_DIM} columns, got shape {p.shape}")
    n = p.shape[0]
    pos = np.empty((n, N_POINTS, 3))
    rot = np.empty((n, N_POINTS, 3, 3))
    _fk_kernel(p, skeleton.offsets, PARENTS, N_ROT, pos, rot)
    if single:
        return pos[0], rot[0]
    return pos, rot


def joint_positions(skeleton: Skeleton, poses: np.ndarray) -> np.ndarray:
    """(N, 30, 3) float64 world positions of all points (see :func:`forward_kinematics`)."""
    return forward_kinematics(skeleton, poses)[0]


def contract_joints(positions: np.ndarray) -> np.ndarray:
    """The contract's 15 joints from the 30 skeleton points.

    Parameters
    ----------
    positions : (..., 30, D) float ndarray
        Skeleton points (D = 3 for world metres, 2 for pixels).

    Returns
    -------
    (..., 15, D) float ndarray, in the order of ``CONTRACT_NAMES``.
    """
    out = []
    for src in CONTRACT_JOINTS.values():
        if isinstance(src, tuple):
            out.append(0.5 * (positions[..., INDEX[src[0]], :] + positions[..., INDEX[src[1]], :]))
        else:
            out.append(positions[..., INDEX[src], :])
    return np.stack(out, axis=-2)


def mirror_poses(poses: np.ndarray) -> np.ndarray:
    """Poses reflected through the world plane x = 0: left and right exchange roles.

    Exact for a skeleton whose left and right offsets mirror each other in x (every body
    model's): the reflection ``M = diag(-1, 1, 1)`` turns each local rotation ``R`` into
    ``M R M``, which negates the Z and Y Euler angles and keeps X; the limbs swap sides.

    Parameters
    ----------
    poses : (N, 78) float ndarray

    Returns
    -------
    (N, 78) float64 ndarray
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != POSE_DIM:
        raise ValueError(f"poses must have shape (N, {POSE_DIM}), got {p.shape}")
    out = p.copy()
    out[:, 0] = -p[:, 0]
    ang = p[:, 3:].reshape(len(p), N_ROT, 3)[:, MIRROR_POINTS[:N_ROT]] * np.array([-1.0, -1.0, 1.0])
    out[:, 3:] = ang.reshape(len(p), -1)
    return out


def wrap_angles(a: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def continuous_euler(poses: np.ndarray) -> np.ndarray:
    """The same rotations with Euler angles that change as little as possible between frames.

    Each joint's (z, y, x) of a frame is replaced by whichever of its two equivalent triples,
    ``(z, y, x)`` or ``(z + pi, pi - y, x + pi)``, each angle shifted by whole turns, lies
    nearest the previous frame's: a turn through 180 degrees or past y = +-90 degrees then
    keeps its curves smooth in an animation tool (no spins when keys are interpolated).

    Parameters
    ----------
    poses : (F, 78) float ndarray
        Frames in order, radians.

    Returns
    -------
    (F, 78) float64 ndarray
        Same root positions and joint rotations; angles no longer wrapped.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != POSE_DIM:
        raise ValueError(f"poses must have shape (F, {POSE_DIM}), got {p.shape}")
    ang = np.ascontiguousarray(p[:, 3:]).reshape(len(p), N_ROT, 3)
    _continuous_euler(ang)
    return np.concatenate([p[:, :3], ang.reshape(len(p), -1)], axis=1)


@numba.njit(cache=True)
def _continuous_euler(ang):  # pragma: no cover - numba
    # in place over (F, J, 3) (z, y, x) angles
    two_pi = 2.0 * np.pi
    for f in range(1, ang.shape[0]):
        for j in range(ang.shape[1]):
            best = np.inf
            bz = by = bx = 0.0
            for alt in range(2):
                z, y, x = ang[f, j, 0], ang[f, j, 1], ang[f, j, 2]
                if alt:
                    z, y, x = z + np.pi, np.pi - y, x + np.pi
                pz, py, px = ang[f - 1, j, 0], ang[f - 1, j, 1], ang[f - 1, j, 2]
                z -= two_pi * np.round((z - pz) / two_pi)
                y -= two_pi * np.round((y - py) / two_pi)
                x -= two_pi * np.round((x - px) / two_pi)
                cost = abs(z - pz) + abs(y - py) + abs(x - px)
                if cost < best:
                    best, bz, by, bx = cost, z, y, x
            ang[f, j, 0], ang[f, j, 1], ang[f, j, 2] = bz, by, bx


def rest_pose() -> np.ndarray:
    """(78,) float64 zero pose: root at the origin, every joint angle zero."""
    return np.zeros(POSE_DIM)


def joints_from_dict(joints: dict, *, source: str = "joints_3d", key: str = "joints_3d", dim: int = 3) -> np.ndarray:
    """``(15, dim)`` float64 array of the contract joints from a POSES.jsonl ``key`` object.

    Extra joints are ignored; a missing joint or a value that is not ``dim`` finite numbers
    raises ``ValueError`` naming ``source`` and the joint.
    """
    if not isinstance(joints, dict):
        raise ValueError(f"{source}: {key} must be an object or null, got {type(joints).__name__}")
    out = np.empty((len(CONTRACT_NAMES), dim))
    for i, name in enumerate(CONTRACT_NAMES):
        if name not in joints:
            raise ValueError(f"{source}: {key} lacks joint {name!r}")
        v = joints[name]
        try:
            out[i] = np.asarray(v, dtype=np.float64).reshape(dim)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: joint {name!r} must be {dim} numbers, got {v!r}") from None
        if not np.all(np.isfinite(out[i])):
            raise ValueError(f"{source}: joint {name!r} is not finite: {v!r}")
    return out
