"""Body models: closed triangle meshes with per-triangle part labels, rigidly skinned to the skeleton.

The 30 built-in bodies are the JIS dress sizes of ``data/body_sizes.csv`` (10 men, 14 women,
6 children; see ``shared/data/bodies/README.md``). Each body is built from its height and
girths alone:

* **Skeleton.** Bone directions are those of the CMU skeleton (subject 07, left/right
  symmetrized; shipped as :data:`_DIRECTIONS`, so no mocap file is read), so CMU poses drive
  every body alike. Bone lengths are fractions of the height after Winter (2009),
  *Biomechanics and Motor Control of Human Movement*, 4th ed., fig. 4.1 (from Drillis &
  Contini, 1966). The ``Head`` joint sits at chin level and ``HeadTop`` at the vertex, so the
  contract's head centre (their midpoint) is the centre of the head. Children get a larger
  head (:func:`_head_fraction`); the rest of their body keeps the adult proportions.
* **Mesh.** Each of the 14 parts of :data:`PARTS` is one or more closed lofted tubes (rings of
  ellipses or super-ellipses closed by a pole at each end): an elliptic torso through the
  hip, waist and chest girths, capsule-like limbs, an ellipsoid head with a neck, box-like
  hands and feet. Limb girths are fixed ratios to the chest or hip girth (:data:`_LIMB_GIRTH`,
  rough adult survey proportions, not fitted to data).
* **Skinning.** Rigid: every vertex belongs to one skeleton point and is stored in that
  point's rest frame, so a pose places it at ``R_j @ local + p_j`` with ``R_j, p_j`` from
  :func:`treemocap.skeleton.forward_kinematics`. Tubes that span several joints (the torso,
  the neck) have rings on different joints, so bending stretches their triangles instead of
  tearing them.
* **Weight.** Mesh volume (divergence theorem, per part, in the standing pose) times
  :data:`DENSITY_KG_M3`. Parts overlap at the joints and the overlaps are *not* subtracted,
  so the weight runs a few per cent high; it only serves to match ``--subject weight=W``.

Convention
----------
The mesh is built in the *standing pose* (:func:`neutral_pose` with ``arm_down_deg=0``): root
at the origin, legs vertical, arms straight out to the sides (the CMU T-pose), facing +z, y up.
Its floor is ``root_height_m`` below the root. Part labels are ``1 + PARTS.index(name)``; 0 is
left for the image background.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .skeleton import (INDEX, N_POINTS, NAMES, PARENTS, POSE_DIM, Skeleton, angle_slice, euler_zyx_to_matrix,
                       forward_kinematics, matrix_to_euler_zyx, stance_tilt)

#: Body parts; the label of a part is its index + 1 (0 = background).
PARTS: tuple[str, ...] = (
    "torso", "head",
    "l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm", "r_hand",
    "l_thigh", "l_shin", "l_foot", "r_thigh", "r_shin", "r_foot",
)
N_PARTS = len(PARTS)

#: Joints whose rotation moves each part relative to its parent part.
PART_JOINTS: dict[str, tuple[str, ...]] = {
    "torso": ("LowerBack", "Spine", "Spine1"),
    "head": ("Neck", "Neck1", "Head"),
    "l_upper_arm": ("LeftShoulder", "LeftArm"),
    "l_forearm": ("LeftForeArm",),
    "l_hand": ("LeftHand",),
    "r_upper_arm": ("RightShoulder", "RightArm"),
    "r_forearm": ("RightForeArm",),
    "r_hand": ("RightHand",),
    "l_thigh": ("LHipJoint", "LeftUpLeg"),
    "l_shin": ("LeftLeg",),
    "l_foot": ("LeftFoot", "LeftToeBase"),
    "r_thigh": ("RHipJoint", "RightUpLeg"),
    "r_shin": ("RightLeg",),
    "r_foot": ("RightFoot", "RightToeBase"),
}

#: Body density, kg per cubic metre.
DENSITY_KG_M3 = 1010.0

#: Where the body sizes live (shipped with the package).
SIZES_CSV = Path(__file__).with_name("data") / "body_sizes.csv"
GROUPS = ("men", "women", "children")

#: CMU bone directions (subject 07, metres, left/right symmetrized), in the parent's rest
#: frame; only the direction is used. Points with a zero CMU offset stay at their parent.
_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "LeftUpLeg": (0.0999, -0.0982, 0.0480),
    "LeftLeg": (math.sin(math.radians(20.0)), -math.cos(math.radians(20.0)), 0.0),
    "LeftToeBase": (0.0090, -0.0247, 0.1098),
    "LeftToeEnd": (0.0, 0.0, 1.0),
    "Spine": (0.0, 0.1264, -0.0021),
    "Spine1": (0.0, 0.1237, -0.0108),
    "Neck1": (0.0, 0.0808, 0.0156),
    "Head": (0.0, 0.0825, -0.0184),
    "HeadTop": (0.0, 0.0856, -0.0082),
    "LeftArm": (0.1840, 0.0530, 0.0110),
    "LeftForeArm": (1.0, 0.0, 0.0),
}
_DIRECTIONS["LeftFoot"] = _DIRECTIONS["LeftLeg"]
_DIRECTIONS["LeftHand"] = _DIRECTIONS["LeftHandEnd"] = _DIRECTIONS["LeftForeArm"]

#: The CMU rest pose splays each leg 20 degrees outward; the standing pose turns it vertical.
_LEG_SPLAY_RAD = math.radians(20.0)

#: Segment proportions, fractions of the (adult-equivalent) height H (Winter 2009, fig. 4.1).
_ADULT_HEAD = 0.130  # chin to vertex
_ANKLE_HEIGHT = 0.039
_SHANK = 0.246  # knee to ankle
_THIGH = 0.245  # hip to knee
_HIP_JOINT_HALF_WIDTH = 0.0606  # lateral hip-joint offset from the pelvis centre (CMU 07)
_SHOULDER_HEIGHT = 0.800  # shoulder joint centre, just below the acromion (0.818)
_SHOULDER_HALF_WIDTH = 0.112  # shoulder joint centre from the mid-line
_UPPER_ARM = 0.186
_FOREARM = 0.146
_HAND = 0.108
_FOOT = 0.152
_FOOT_WIDTH = 0.055
_HEEL_BEHIND_ANKLE = 0.22  # fraction of the foot length
_BALL_FROM_ANKLE = 0.50  # horizontal, fraction of the foot length

#: Limb girths: (part end, ratio, "chest" or "hip") -- rough adult proportions.
_LIMB_GIRTH: dict[str, tuple[float, str]] = {
    "upper_arm_top": (0.32, "chest"), "upper_arm_mid": (0.30, "chest"),
    "elbow": (0.26, "chest"), "forearm_mid": (0.25, "chest"), "wrist": (0.18, "chest"),
    "thigh_top": (0.54, "hip"), "thigh_mid": (0.48, "hip"), "knee": (0.40, "hip"),
    "calf": (0.39, "hip"), "ankle": (0.24, "hip"), "neck": (0.40, "chest"),
}

#: Torso rings: (height fraction of H, girth mix (hip, waist, chest) weights, width/depth).
_TORSO_RINGS: tuple[tuple[float, tuple[float, float, float], float], ...] = (
    (0.480, (0.88, 0.0, 0.0), 1.45),
    (0.510, (1.00, 0.0, 0.0), 1.45),
    (0.560, (0.50, 0.50, 0.0), 1.40),
    (0.620, (0.0, 1.00, 0.0), 1.35),
    (0.680, (0.0, 0.50, 0.50), 1.35),
    (0.720, (0.0, 0.0, 1.00), 1.40),
    (0.760, (0.0, 0.0, 0.98), 1.55),
    (0.795, (0.0, 0.0, 0.80), 2.10),
)
_TORSO_POLES = (0.465, 0.805)

#: Ring resolution of each kind of tube (vertices per ring).
_SEGMENTS = {"torso": 20, "limb": 10, "head": 14, "neck": 10, "hand": 8, "foot": 8}


def _head_fraction(group: str, height_m: float) -> float:
    """Head height (chin to vertex) over stature: 1/7.7 for adults, up to ~1/5.6 at 1 m."""
    if group != "children":
        return _ADULT_HEAD
    return float(np.interp(height_m, [1.0, 1.5], [0.180, 0.145]))


@dataclass(frozen=True, eq=False)
class BodyModel:
    """One built-in body: sizes, skeleton and rigidly skinned mesh.

    Attributes
    ----------
    id, group, jis_code : str
        ``"M01"``.., ``"men"``/``"women"``/``"children"``, the JIS size code.
    height_m, chest_m, waist_m, hip_m : float
        Stature and girths from the size table, metres.
    weight_kg : float
        Mesh volume times :data:`DENSITY_KG_M3` (overlaps at joints not subtracted).
    skeleton : Skeleton
    vertices_local : (V, 3) float32 ndarray
        Vertex positions in the rest frame of their skeleton point, metres.
    vertex_joint : (V,) int64 ndarray
        Skeleton point (index into ``treemocap.skeleton.NAMES``) each vertex is attached to.
    triangles : (T, 3) int32 ndarray
        Vertex indices, counter-clockwise seen from outside (outward normals).
    triangle_part : (T,) uint8 ndarray
        Part label 1..14 of each triangle (``PARTS[label - 1]``).
    normals_local : (V, 3) float32 ndarray
        Unit vertex normals in the rest frame of their skeleton point.
    root_height_m : float
        Height of the root (Hips) above the floor in the standing pose.
    """

    id: str
    group: str
    jis_code: str
    height_m: float
    chest_m: float
    waist_m: float
    hip_m: float
    weight_kg: float
    skeleton: Skeleton
    vertices_local: np.ndarray
    vertex_joint: np.ndarray
    triangles: np.ndarray
    triangle_part: np.ndarray
    normals_local: np.ndarray
    root_height_m: float

    def __post_init__(self) -> None:
        for name in ("vertices_local", "vertex_joint", "triangles", "triangle_part", "normals_local"):
            getattr(self, name).setflags(write=False)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices_local.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])


# --------------------------------------------------------------------------- skeleton


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _mirror(name: str) -> str:
    """Left twin of a right point name."""
    return name.replace("Right", "Left").replace("RHip", "LHip")


def build_skeleton(height_m: float, *, group: str = "men") -> Skeleton:
    """A skeleton of CMU bone directions and anthropometric lengths for a stature.

    Parameters
    ----------
    height_m : float
        Stature in metres (floor to vertex, standing).
    group : {"men", "women", "children"}
        Children get a larger head fraction.

    Returns
    -------
    Skeleton
        Standing in :func:`neutral_pose`, the vertex is ``height_m`` above the floor.
    """
    if not height_m > 0:
        raise ValueError(f"height_m must be positive, got {height_m}")
    f_head = _head_fraction(group, height_m)
    head = f_head * height_m
    hb = height_m * (1.0 - f_head) / (1.0 - _ADULT_HEAD)  # adult-equivalent height below the chin
    chin = height_m - head
    hip_joint = (_ANKLE_HEIGHT + _SHANK + _THIGH) * hb
    up_leg = _unit(_DIRECTIONS["LeftUpLeg"])
    up_leg_len = _HIP_JOINT_HALF_WIDTH * hb / up_leg[0]
    root = hip_joint - up_leg[1] * up_leg_len  # up_leg[1] < 0
    arm = _unit(_DIRECTIONS["LeftArm"])
    arm_len = _SHOULDER_HALF_WIDTH * hb / arm[0]
    neck_base = _SHOULDER_HEIGHT * hb - arm[1] * arm_len
    # Vertical chains: split a rise between bones in proportion to their CMU rises.
    spine_scale = (neck_base - root) / (_DIRECTIONS["Spine"][1] + _DIRECTIONS["Spine1"][1])
    neck_scale = (chin - neck_base) / (_DIRECTIONS["Neck1"][1] + _DIRECTIONS["Head"][1])
    toe_base = _unit(_DIRECTIONS["LeftToeBase"])
    toe_base_len = _BALL_FROM_ANKLE * _FOOT * hb / toe_base[2]
    toe_end_len = (1.0 - _HEEL_BEHIND_ANKLE - _BALL_FROM_ANKLE) * _FOOT * hb
    lengths = {
        "LeftUpLeg": up_leg_len, "LeftLeg": _THIGH * hb, "LeftFoot": _SHANK * hb,
        "LeftToeBase": toe_base_len, "LeftToeEnd": toe_end_len,
        "Spine": spine_scale * np.linalg.norm(_DIRECTIONS["Spine"]),
        "Spine1": spine_scale * np.linalg.norm(_DIRECTIONS["Spine1"]),
        "Neck1": neck_scale * np.linalg.norm(_DIRECTIONS["Neck1"]),
        "Head": neck_scale * np.linalg.norm(_DIRECTIONS["Head"]),
        "HeadTop": head / _unit(_DIRECTIONS["HeadTop"])[1],
        "LeftArm": arm_len, "LeftForeArm": _UPPER_ARM * hb, "LeftHand": _FOREARM * hb,
        "LeftHandEnd": _HAND * hb,
    }
    off = np.zeros((N_POINTS, 3))
    for j, name in enumerate(NAMES):
        left = _mirror(name)
        if left not in lengths:
            continue  # zero CMU offset
        v = _unit(_DIRECTIONS[left]) * lengths[left]
        if left != name:
            v = v * np.array([-1.0, 1.0, 1.0])
        off[j] = v
    return Skeleton(off)


def neutral_pose(*, root_height_m: float = 0.0, arm_down_deg: float = 0.0) -> np.ndarray:
    """The standing pose: legs vertical, arms lowered from the T-pose, facing +z.

    Parameters
    ----------
    root_height_m : float
        Root (Hips) height; a body's ``root_height_m`` puts its feet on the floor y = 0.
    arm_down_deg : float
        How far both arms are lowered from horizontal, degrees (0 = T-pose, 90 = hanging).

    Returns
    -------
    (78,) float64 ndarray
    """
    pose = np.zeros(POSE_DIM)
    pose[1] = root_height_m
    pose[angle_slice("LeftUpLeg")][0] = -_LEG_SPLAY_RAD
    pose[angle_slice("RightUpLeg")][0] = _LEG_SPLAY_RAD
    a = math.radians(arm_down_deg)
    pose[angle_slice("LeftArm")][0] = -a
    pose[angle_slice("RightArm")][0] = a
    return pose


def standing_pose(skeleton: Skeleton, *, arm_down_deg: float = 0.0) -> np.ndarray:
    """How people stand: :func:`neutral_pose` with the ankles under the root.

    Both thighs are turned back by :func:`treemocap.skeleton.stance_tilt`, the feet kept level.

    Parameters
    ----------
    skeleton : Skeleton
    arm_down_deg : float
        As for :func:`neutral_pose`.

    Returns
    -------
    (78,) float64 ndarray, the root at the origin (the soles 2 mm above ``-root_height_m``
    for 1.70 m: the turned legs reach less far down).
    """
    pose = neutral_pose(arm_down_deg=arm_down_deg)
    _, rot = forward_kinematics(skeleton, pose)
    tilt = stance_tilt(skeleton)
    c, s = math.cos(tilt), math.sin(tilt)
    back = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])  # about x, the feet towards -z
    for side in ("Left", "Right"):
        up, foot = INDEX[f"{side}UpLeg"], INDEX[f"{side}Foot"]
        thigh = back @ rot[up]
        pose[angle_slice(f"{side}UpLeg")] = matrix_to_euler_zyx(rot[PARENTS[up]].T @ thigh)
        shin = thigh @ euler_zyx_to_matrix(pose[angle_slice(f"{side}Leg")])
        pose[angle_slice(f"{side}Foot")] = matrix_to_euler_zyx(shin.T @ rot[foot])  # the foot kept level
    return pose


# --------------------------------------------------------------------------- mesh


def _ellipse_semi_axes(girth: float, aspect: float) -> tuple[float, float]:
    """Semi-axes (a, b), a = aspect * b, of an ellipse with perimeter ``girth`` (Ramanujan II)."""
    h = ((aspect - 1.0) / (aspect + 1.0)) ** 2
    factor = math.pi * (1.0 + 3.0 * h / (10.0 + math.sqrt(4.0 - 3.0 * h)))
    b = girth / (factor * (aspect + 1.0))
    return aspect * b, b


def _loft(centers, u_axes, v_axes, a, b, *, segments: int, exponent: float,
          poles: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube through rings of super-ellipses, capped by a pole vertex at each end.

    Ring ``r`` has centre ``centers[r]`` and points ``c + a cos' u + b sin' v`` with
    ``cos' = sign(cos) |cos|^(2/exponent)`` (exponent 2: ellipse; larger: box-like).

    Returns
    -------
    vertices : (R * segments + 2, 3) float64 ndarray
        Ring vertices ring by ring, then the start and end poles.
    triangles : (2 * segments * R, 3) int ndarray
        Outward-facing.
    """
    phi = 2.0 * np.pi * np.arange(segments) / segments
    c, s = np.cos(phi), np.sin(phi)
    e = 2.0 / exponent
    cu = np.sign(c) * np.abs(c) ** e
    sv = np.sign(s) * np.abs(s) ** e
    rings = (np.asarray(centers)[:, None, :]
             + (np.asarray(a)[:, None] * cu)[..., None] * np.asarray(u_axes)[:, None, :]
             + (np.asarray(b)[:, None] * sv)[..., None] * np.asarray(v_axes)[:, None, :])
    n_rings = rings.shape[0]
    verts = np.concatenate([rings.reshape(-1, 3), np.asarray(poles, dtype=np.float64)])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    tris = []
    for r in range(n_rings - 1):
        i0, i1 = r * segments, (r + 1) * segments
        tris.append(np.stack([i0 + k, i0 + k1, i1 + k1], axis=1))
        tris.append(np.stack([i0 + k, i1 + k1, i1 + k], axis=1))
    start, end = n_rings * segments, n_rings * segments + 1
    last = (n_rings - 1) * segments
    tris.append(np.stack([np.full(segments, start), k1, k], axis=1))
    tris.append(np.stack([np.full(segments, end), last + k, last + k1], axis=1))
    tris = np.concatenate(tris)
    if _signed_volume(verts, tris) < 0:
        tris = tris[:, ::-1]
    return verts, tris


def _signed_volume(verts: np.ndarray, tris: np.ndarray) -> float:
    """Volume enclosed by a closed triangle mesh (divergence theorem), positive if outward."""
    p = verts[tris]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0)


def _frame(axis: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (u, v) completing ``axis`` to an orthonormal frame, u closest to ``up``."""
    u = up - axis * (up @ axis)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


class _MeshBuilder:
    """Collects tubes of the standing body: world vertices, owning points, parts."""

    def __init__(self) -> None:
        self.verts: list[np.ndarray] = []
        self.joints: list[np.ndarray] = []
        self.tris: list[np.ndarray] = []
        self.parts: list[np.ndarray] = []
        self.n = 0

    def add(self, part: str, verts: np.ndarray, tris: np.ndarray, joints: np.ndarray) -> None:
        self.verts.append(verts)
        self.joints.append(np.asarray(joints, dtype=np.int64))
        self.tris.append(tris + self.n)
        self.parts.append(np.full(len(tris), PARTS.index(part) + 1, dtype=np.uint8))
        self.n += len(verts)

    def tube(self, part: str, centers, a, b, ring_joints, *, axis, up, kind: str,
             exponent: float = 2.0, poles=None) -> None:
        """A tube along ``axis`` (one direction for all rings); poles default to the end centres."""
        centers = np.asarray(centers, dtype=np.float64)
        seg = _SEGMENTS[kind]
        u, v = _frame(_unit(axis), _unit(up))
        n = len(centers)
        if poles is None:
            poles = (centers[0], centers[-1])
        verts, tris = _loft(centers, np.tile(u, (n, 1)), np.tile(v, (n, 1)), a, b,
                            segments=seg, exponent=exponent, poles=poles)
        ring_joints = np.asarray(ring_joints)
        joints = np.concatenate([np.repeat(ring_joints, seg), ring_joints[[0, -1]]])
        self.add(part, verts, tris, joints)

    def capsule(self, part: str, p0, p1, radii, joint: int, *, up) -> None:
        """A round limb from ``p0`` to ``p1``: radii at start, middle, end; rounded ends."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        length = float(np.linalg.norm(d))
        d /= length
        r0, rm, r1 = radii
        t = np.array([-0.6 * r0, 0.0, 0.5 * length, length, length + 0.6 * r1])
        r = np.array([0.8 * r0, r0, rm, r1, 0.8 * r1])
        self.tube(part, p0 + t[:, None] * d, r, r, np.full(5, joint), axis=d, up=up, kind="limb",
                  poles=(p0 - r0 * d, p1 + r1 * d))


def _build_mesh(skel: Skeleton, group: str, height_m: float, chest: float, waist: float,
                hip: float) -> dict[str, np.ndarray | float]:
    f_head = _head_fraction(group, height_m)
    hb = height_m * (1.0 - f_head) / (1.0 - _ADULT_HEAD)
    pos, rot = forward_kinematics(skel, neutral_pose())
    floor = pos[INDEX["LeftFoot"], 1] - _ANKLE_HEIGHT * hb
    girth_of = {"chest": chest, "hip": hip}

    def radius(name: str) -> float:
        ratio, base = _LIMB_GIRTH[name]
        return ratio * girth_of[base] / (2.0 * math.pi)

    m = _MeshBuilder()
    x_axis, y_axis, z_axis = np.eye(3)

    # Torso: rings on the joint of the spine segment they sit in.
    levels = [floor + f * hb for f, _, _ in _TORSO_RINGS]
    spine_y = [pos[INDEX[n], 1] for n in ("Hips", "Spine", "Spine1")]
    owners = ("LowerBack", "Spine", "Spine1")
    a_t, b_t, joints_t = [], [], []
    for (_, mix, aspect), y in zip(_TORSO_RINGS, levels):
        g = mix[0] * hip + mix[1] * waist + mix[2] * chest
        a, b = _ellipse_semi_axes(g, aspect)
        a_t.append(a)
        b_t.append(b)
        above = [k for k, ys in enumerate(spine_y) if y >= ys]
        joints_t.append(INDEX["Hips"] if not above else INDEX[owners[above[-1]]])
    centers = [(0.0, y, 0.0) for y in levels]
    poles = (np.array([0.0, floor + _TORSO_POLES[0] * hb, 0.0]),
             np.array([0.0, floor + _TORSO_POLES[1] * hb, 0.0]))
    m.tube("torso", centers, a_t, b_t, joints_t, axis=y_axis, up=x_axis, kind="torso", poles=poles)

    # Neck (labelled head) from inside the torso into the head; then the head ellipsoid.
    base, top = pos[INDEX["Neck"]], pos[INDEX["Head"]]
    rn = radius("neck")
    neck_c = np.array([base - 0.02 * hb * y_axis, base, 0.5 * (base + top), top])
    neck_j = [INDEX["Neck"] if c[1] < pos[INDEX["Neck1"], 1] else INDEX["Neck1"] for c in neck_c]
    m.tube("head", neck_c, [1.1 * rn] * 4, [rn] * 4, neck_j, axis=y_axis, up=x_axis, kind="neck")
    head_h = f_head * height_m
    centre = 0.5 * (pos[INDEX["Head"]] + pos[INDEX["HeadTop"]])
    theta = np.pi * np.arange(1, 8) / 8.0
    hc = centre - np.outer(0.5 * head_h * np.cos(theta), y_axis)
    m.tube("head", hc, 0.5 * 0.67 * head_h * np.sin(theta), 0.5 * 0.85 * head_h * np.sin(theta),
           np.full(7, INDEX["Head"]), axis=y_axis, up=x_axis, kind="head",
           poles=(centre - 0.5 * head_h * y_axis, centre + 0.5 * head_h * y_axis))

    for side, sign in (("Left", "l_"), ("Right", "r_")):
        j = {n: INDEX[n.replace("Left", side)] for n in
             ("LeftArm", "LeftForeArm", "LeftHand", "LeftHandEnd", "LeftUpLeg", "LeftLeg",
              "LeftFoot", "LeftToeBase", "LeftToeEnd")}
        p = {n: pos[i] for n, i in j.items()}
        m.capsule(sign + "upper_arm", p["LeftArm"], p["LeftForeArm"],
                  (radius("upper_arm_top"), radius("upper_arm_mid"), radius("elbow")),
                  j["LeftArm"], up=z_axis)
        m.capsule(sign + "forearm", p["LeftForeArm"], p["LeftHand"],
                  (radius("elbow"), radius("forearm_mid"), radius("wrist")),
                  j["LeftForeArm"], up=z_axis)
        m.capsule(sign + "thigh", p["LeftUpLeg"], p["LeftLeg"],
                  (radius("thigh_top"), radius("thigh_mid"), radius("knee")),
                  j["LeftUpLeg"], up=x_axis)
        m.capsule(sign + "shin", p["LeftLeg"], p["LeftFoot"],
                  (radius("knee"), radius("calf"), radius("ankle")), j["LeftLeg"], up=x_axis)
        # Hand: a flat box-like tube, palm down, breadth along z.
        wrist, tip = p["LeftHand"], p["LeftHandEnd"]
        lh = float(np.linalg.norm(tip - wrist))
        d = (tip - wrist) / lh
        breadth = 0.44 * lh
        t = np.array([-0.05, 0.0, 0.45, 0.80, 1.0]) * lh
        ah = breadth * np.array([0.30, 0.38, 0.50, 0.46, 0.30])
        m.tube(sign + "hand", wrist + t[:, None] * d, ah, 0.30 * breadth * np.ones(5),
               np.full(5, j["LeftHand"]), axis=d, up=z_axis, kind="hand", exponent=3.0,
               poles=(wrist - 0.08 * lh * d, wrist + 1.03 * lh * d))
        # Foot: a heel-to-ball box on the ankle and a toe box on the ball of the foot.
        ankle, ball, toe = p["LeftFoot"], p["LeftToeBase"], p["LeftToeEnd"]
        lf = _FOOT * hb
        half_w = 0.5 * _FOOT_WIDTH * hb
        heel_z = ankle[2] - _HEEL_BEHIND_ANKLE * lf
        for zs, tops, widths, joint in (
            ((heel_z, heel_z + 0.08 * lf, ankle[2], ball[2] + 0.03 * lf),
             (0.045, 0.060, 0.062, 0.030), (0.70, 0.80, 0.90, 1.00), j["LeftFoot"]),
            ((ball[2] - 0.03 * lf, toe[2] - 0.08 * lf, toe[2]),
             (0.030, 0.022, 0.016), (1.00, 0.90, 0.70), j["LeftToeBase"]),
        ):
            tops = np.asarray(tops) * hb
            fc = np.array([[ankle[0], floor + 0.5 * h, z] for z, h in zip(zs, tops)])
            m.tube(sign + "foot", fc, half_w * np.asarray(widths), 0.5 * tops, np.full(len(zs), joint),
                   axis=z_axis, up=x_axis, kind="foot", exponent=4.0)

    verts = np.concatenate(m.verts)
    joints = np.concatenate(m.joints)
    tris = np.concatenate(m.tris).astype(np.int32)
    parts = np.concatenate(m.parts)
    volume = _signed_volume(verts, tris)  # a sum over closed parts
    normals = _vertex_normals(verts, tris)
    local = np.einsum("vba,vb->va", rot[joints], verts - pos[joints])
    local_n = np.einsum("vba,vb->va", rot[joints], normals)
    return {"vertices_local": local.astype(np.float32), "vertex_joint": joints,
            "triangles": tris, "triangle_part": parts,
            "normals_local": local_n.astype(np.float32),
            "volume": volume, "root_height_m": float(-floor)}


def _vertex_normals(verts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """(V, 3) unit normals: area-weighted sums of the adjacent triangles' normals."""
    p = verts[tris]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n = np.zeros_like(verts)
    for k in range(3):
        np.add.at(n, tris[:, k], fn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# --------------------------------------------------------------------------- the 30 bodies


def _read_sizes(path: Path = SIZES_CSV) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for i, row in enumerate(rows, start=2):
        for key in ("id", "group", "jis_code", "height_cm", "chest_cm", "waist_cm", "hip_cm"):
            if not row.get(key):
                raise ValueError(f"{path}: line {i}: missing field {key!r}")
        if row["group"] not in GROUPS:
            raise ValueError(f"{path}: line {i}: group must be one of {GROUPS}, got {row['group']!r}")
    return rows


def make_body(id: str, group: str, jis_code: str, height_m: float, chest_m: float,
              waist_m: float, hip_m: float) -> BodyModel:
    """Build one body model from its sizes (see the module docstring)."""
    for name, v in (("height_m", height_m), ("chest_m", chest_m), ("waist_m", waist_m), ("hip_m", hip_m)):
        if not v > 0:
            raise ValueError(f"{name} must be positive, got {v}")
    if group not in GROUPS:
        raise ValueError(f"group must be one of {GROUPS}, got {group!r}")
    skel = build_skeleton(height_m, group=group)
    mesh = _build_mesh(skel, group, height_m, chest_m, waist_m, hip_m)
    return BodyModel(
        id=id, group=group, jis_code=jis_code, height_m=height_m, chest_m=chest_m,
        waist_m=waist_m, hip_m=hip_m, weight_kg=DENSITY_KG_M3 * float(mesh["volume"]),
        skeleton=skel, vertices_local=mesh["vertices_local"], vertex_joint=mesh["vertex_joint"],
        triangles=mesh["triangles"], triangle_part=mesh["triangle_part"],
        normals_local=mesh["normals_local"], root_height_m=float(mesh["root_height_m"]))


@functools.lru_cache(maxsize=1)
def load_bodies() -> tuple[BodyModel, ...]:
    """The 30 built-in bodies in table order (men, women, children); built once, immutable."""
    return tuple(
        make_body(r["id"], r["group"], r["jis_code"], float(r["height_cm"]) / 100.0,
                  float(r["chest_cm"]) / 100.0, float(r["waist_cm"]) / 100.0,
                  float(r["hip_cm"]) / 100.0)
        for r in _read_sizes())


def get_body(id: str) -> BodyModel:
    """The built-in body with this id (``"M01"`` .. ``"C06"``); ``ValueError`` lists the ids."""
    for b in load_bodies():
        if b.id == id:
            return b
    ids = ", ".join(b.id for b in load_bodies())
    raise ValueError(f"unknown body id {id!r}; valid ids: {ids}")


def loosened(body: BodyModel, thickness_m: float, parts: tuple[str, ...]) -> BodyModel:
    """``body`` in loose clothes: the surface of ``parts`` moved ``thickness_m`` out, across each part.

    A first-order garment (a baggy shirt or trousers): each vertex moves along its normal
    less the part of it along the part's long axis (its largest spread in the standing
    pose), so the silhouette of those parts widens by about the thickness on each side
    while their ends, the body's height, the soles and every joint stay.

    Parameters
    ----------
    body : BodyModel
    thickness_m : float
        Metres, >= 0.
    parts : tuple of str
        Names from :data:`PARTS`.

    Returns
    -------
    BodyModel
        Same id, sizes and skeleton; the weight is the unclothed body's.
    """
    if not (math.isfinite(thickness_m) and thickness_m >= 0):
        raise ValueError(f"thickness_m must be a finite number >= 0, got {thickness_m}")
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown body parts {unknown}; valid: {', '.join(PARTS)}")
    # in the standing pose (world axes), then back to each vertex's skeleton point frame
    rest = posed_vertices(body, neutral_pose()).astype(np.float64)
    rot = forward_kinematics(body.skeleton, neutral_pose()[None])[1][0, body.vertex_joint]
    normals = np.einsum("vab,vb->va", rot, body.normals_local.astype(np.float64))
    move = np.zeros_like(rest)
    for part in parts:
        idx = np.unique(body.triangles[body.triangle_part == 1 + PARTS.index(part)])
        axis = np.linalg.svd(rest[idx] - rest[idx].mean(axis=0), full_matrices=False)[2][0]
        move[idx] = normals[idx] - (normals[idx] @ axis)[:, None] * axis
    local = body.vertices_local + thickness_m * np.einsum("vba,vb->va", rot, move)
    return replace(body, vertices_local=local.astype(np.float32))


def select_body(*, height: float | None = None, chest: float | None = None,
                waist: float | None = None, hip: float | None = None,
                weight: float | None = None) -> BodyModel:
    """The built-in body nearest to the given measurements.

    Each given field's difference is divided by that field's standard deviation over the 30
    bodies; the body with the smallest sum of squares wins (the first in table order on ties).

    Parameters
    ----------
    height, chest, waist, hip : float, optional
        Stature and girths in metres.
    weight : float, optional
        Kilograms.
    """
    given = {k: v for k, v in (("height_m", height), ("chest_m", chest), ("waist_m", waist),
                               ("hip_m", hip), ("weight_kg", weight)) if v is not None}
    if not given:
        raise ValueError("select_body: give at least one of height, chest, waist, hip, weight")
    for k, v in given.items():
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"select_body: {k.split('_')[0]} must be a positive number, got {v}")
    bodies = load_bodies()
    cost = np.zeros(len(bodies))
    for k, v in given.items():
        values = np.array([getattr(b, k) for b in bodies])
        cost += ((values - v) / values.std()) ** 2
    return bodies[int(np.argmin(cost))]


def posed_vertices(body: BodyModel, poses: np.ndarray) -> np.ndarray:
    """World positions of the body's vertices for a batch of poses.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) or (78,) float ndarray

    Returns
    -------
    (N, V, 3) or (V, 3) float32 ndarray, world metres.
    """
    single = np.ndim(poses) == 1
    pos, rot = forward_kinematics(body.skeleton, np.atleast_2d(poses))
    j = body.vertex_joint
    out = np.einsum("nvab,vb->nva", rot[:, j], body.vertices_local.astype(np.float64)) + pos[:, j]
    out = out.astype(np.float32)
    return out[0] if single else out


def mesh_floor(body: BodyModel, poses: np.ndarray, *, batch: int = 2048) -> np.ndarray:
    """Height of the lowest mesh vertex of each pose (the sole is below the foot joints).

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray

    Returns
    -------
    (N,) float64 ndarray, world metres.
    """
    poses = np.atleast_2d(poses)
    out = np.empty(len(poses))
    for lo in range(0, len(poses), batch):
        out[lo:lo + batch] = posed_vertices(body, poses[lo:lo + batch])[..., 1].min(axis=1)
    return out


def put_on_floor(body: BodyModel, poses: np.ndarray, *, per_frame: bool,
                 percentile: float | None = None, window: int | None = None) -> np.ndarray:
    """Poses shifted vertically so the mesh stands on y = 0.

    Per frame (each pose's lowest vertex on the floor), or for a whole motion so that jumps
    stay jumps: with ``window``, by a height that follows the lowest vertex's slow drift (its
    ``percentile`` over ``window`` frames, then a Gaussian of a quarter of that), so a clip
    whose capture floor was not level still stands on y = 0 and flights shorter than the
    window leave it; without, by one shift, the ``percentile`` of all the lowest vertices.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray
    per_frame : bool
    percentile : float, optional
        Percent; default 2 for one shift per motion, 25 in a window (a foot dipping into
        the floor in a few frames of the capture does not lift the others off it).
    window : int or None
        Frames of the drifting floor (>= 1); None = one shift.

    Returns
    -------
    (N, 78) float64 ndarray
    """
    p = np.array(poses, dtype=np.float64, ndmin=2)
    low = mesh_floor(body, p)
    if per_frame:
        p[:, 1] -= low
    elif window is None:
        p[:, 1] -= np.percentile(low, 2.0 if percentile is None else percentile)
    else:
        if window < 1:
            raise ValueError(f"window must be >= 1 frame, got {window}")
        from scipy.ndimage import gaussian_filter1d, percentile_filter

        floor = percentile_filter(low, 25.0 if percentile is None else percentile, size=window, mode="nearest")
        if window > 1:
            floor = gaussian_filter1d(floor, window / 4.0, mode="nearest")
        p[:, 1] -= floor
    return p
