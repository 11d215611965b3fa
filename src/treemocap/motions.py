"""Scripted pose sequences (F, 78) for gestures and test motions, on any skeleton.

Convention
----------
A motion is a list of keyframes over named degrees of freedom (``DOFS``), each measured
from the neutral standing pose of :func:`neutral_pose` (arms down along the body, legs
straight, the ankles under the root as people stand: :func:`treemocap.skeleton.stance_tilt`):
angles in degrees, root offsets in metres in the subject's own frame (``right`` = towards
the subject's right, ``fwd`` = where the subject faces). The CMU zero pose is a T-pose with
the legs splayed, so the neutral Z angles of the arms and upper legs are computed from the
skeleton's bone directions. Between keyframes every dof follows a minimum-jerk curve
``10s^3 - 15s^4 + 6s^5``.

Signs, checked with forward kinematics on the CMU skeleton: ``*_side`` raises an arm
sideways (90 = horizontal, 180 = straight up); ``*_fwd`` swings it forwards (90 =
horizontal in front, 180 = straight up); ``*_elbow`` and ``*_knee`` flex; ``*_hip`` swings a
thigh forwards; ``*_abd`` moves a leg away from the body; ``pitch`` leans the pelvis and
everything above it forwards; ``spine`` bends the back forwards and ``lean`` sideways to
the subject's right; ``turn`` is a yaw to the subject's left (counter-clockwise seen from
above, as world +y). The feet are kept flat through the ankle.

The subject faces world +z (the default camera) rotated by ``yaw`` about +y; the root
starts at ``start`` (x, z) and every frame is lifted so its lowest point (toe ends
included) is on the ground y = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .skeleton import (INDEX, POSE_DIM, Skeleton, angle_slice, euler_zyx_to_matrix,
                       joint_positions, matrix_to_euler_zyx, stance_tilt)

#: Degrees of freedom of a keyframe, from the neutral pose (metres for ``right``/``fwd``).
DOFS: tuple[str, ...] = (
    "right", "fwd", "turn", "pitch", "spine", "lean",
    "l_side", "l_fwd", "l_elbow", "r_side", "r_fwd", "r_elbow",
    "l_hip", "l_knee", "l_abd", "r_hip", "r_knee", "r_abd",
)
_D = {n: i for i, n in enumerate(DOFS)}

#: Motions that :func:`scripted` knows.
MOTIONS: tuple[str, ...] = (
    "idle", "transform", "crouch", "side_step", "swing_right_arm", "raise_lower_arms",
    "arm_swing", "point_right", "turn_around", "walk_sideways", "mixed",
)

#: The paper's five game gestures (the contract's gesture names).
GESTURES: tuple[str, ...] = ("transform", "crouch", "side_step", "swing_right_arm",
                             "raise_lower_arms")

#: Arms hang this far out from the body in the neutral pose, degrees.
ARM_REST_ABDUCTION_DEG = 6.0
#: Elbows are this much bent in the neutral pose, degrees.
ELBOW_REST_DEG = 8.0
#: Random variation per seed: keyframe durations and amplitudes vary by this fraction.
SEED_JITTER = 0.1
#: Length of a side step, metres.
SIDE_STEP_M = 0.4
#: Plausible limits of the dofs for sampled game poses, degrees: (low, high).
DOF_LIMITS: dict[str, tuple[float, float]] = {
    "pitch": (-10.0, 60.0), "spine": (-15.0, 45.0), "lean": (-20.0, 20.0),
    "l_side": (-10.0, 185.0), "l_fwd": (-45.0, 185.0), "l_elbow": (0.0, 150.0),
    "r_side": (-10.0, 185.0), "r_fwd": (-45.0, 185.0), "r_elbow": (0.0, 150.0),
    "l_hip": (-30.0, 130.0), "l_knee": (0.0, 150.0), "l_abd": (-10.0, 45.0),
    "r_hip": (-30.0, 130.0), "r_knee": (0.0, 150.0), "r_abd": (-10.0, 45.0),
}
#: Standard deviation of the per-dof jitter of sampled game poses, degrees.
GAME_POSE_JITTER_DEG = 6.0


@dataclass(frozen=True)
class _Key:
    """Reach ``pose`` (dof -> value, absent = neutral) ``dur`` seconds after the previous key."""

    dur: float
    pose: dict[str, float]


@dataclass(frozen=True)
class _Body:
    """What the keyframes need to know about the skeleton."""

    hip_half_width: float  # metres from the root to each hip joint, sideways
    leg: float  # hip to ankle, metres


def _body(skeleton: Skeleton) -> _Body:
    off = skeleton.offsets
    hw = abs(off[INDEX["LHipJoint"], 0] + off[INDEX["LeftUpLeg"], 0])
    lengths = skeleton.lengths
    leg = lengths[INDEX["LeftLeg"]] + lengths[INDEX["LeftFoot"]]
    return _Body(hip_half_width=float(hw), leg=float(leg))


def _down_angle(offset: np.ndarray) -> float:
    """Z rotation (radians) that turns a bone ``offset`` in the x-y plane to point straight down."""
    return float(-np.pi / 2 - np.arctan2(offset[1], offset[0]))


def _neutral_angles(skeleton: Skeleton) -> dict[str, float]:
    """Neutral Z angles (radians) of the upper arms and upper legs for this skeleton."""
    off = skeleton.offsets
    abd = np.radians(ARM_REST_ABDUCTION_DEG)
    return {
        "LeftArm": _down_angle(off[INDEX["LeftForeArm"]]) + abd,
        "RightArm": _wrap(_down_angle(off[INDEX["RightForeArm"]])) - abd,
        "LeftUpLeg": _down_angle(off[INDEX["LeftLeg"]]),
        "RightUpLeg": _down_angle(off[INDEX["RightLeg"]]),
    }


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _ground(skeleton: Skeleton, poses: np.ndarray) -> np.ndarray:
    """Lift each frame so its lowest point is at y = 0 (in place; returns ``poses``)."""
    poses[:, 1] = 0.0
    poses[:, 1] = -joint_positions(skeleton, poses)[:, :, 1].min(axis=1)
    return poses


def dofs_to_poses(skeleton: Skeleton, dofs: np.ndarray, *, yaw: float = 0.0,
                  start: tuple[float, float] | None = None) -> np.ndarray:
    """Pose vectors from dof values (see the module's Convention).

    Parameters
    ----------
    skeleton : Skeleton
    dofs : (F, len(DOFS)) float ndarray
        Dof values in the order of ``DOFS``: degrees, metres for ``right`` and ``fwd``.
    yaw : float
        Heading of the subject at ``turn = 0``, radians (0 = facing +z).
    start : (x, z) or None
        World position of the root at zero offset, metres; None for the origin.

    Returns
    -------
    (F, 78) float64 ndarray, each frame with its lowest point on the ground.
    """
    d = np.atleast_2d(np.asarray(dofs, dtype=np.float64))
    if d.ndim != 2 or d.shape[1] != len(DOFS):
        raise ValueError(f"dofs must have shape (F, {len(DOFS)}), got {np.shape(dofs)}")
    r = np.radians(d)
    col = {n: r[:, i] for n, i in _D.items()}
    neutral = _neutral_angles(skeleton)
    tilt = stance_tilt(skeleton)  # the neutral stance's thighs, back from vertical
    f = d.shape[0]
    p = np.zeros((f, POSE_DIM))

    def put(joint: str, axis: str, value: np.ndarray | float) -> None:
        p[:, angle_slice(joint).start + "zyx".index(axis)] = value

    heading = yaw + col["turn"]
    c, s = np.cos(yaw), np.sin(yaw)
    bx, bz = -d[:, _D["right"]], d[:, _D["fwd"]]  # body frame: +x is the subject's left
    x0, z0 = (0.0, 0.0) if start is None else (float(start[0]), float(start[1]))
    p[:, 0] = x0 + c * bx + s * bz
    p[:, 2] = z0 - s * bx + c * bz
    put("Hips", "y", heading)
    put("Hips", "x", col["pitch"])
    for joint in ("LowerBack", "Spine", "Spine1"):
        put(joint, "x", col["spine"] / 3)
        put(joint, "z", col["lean"] / 3)
    rest_elbow = np.radians(ELBOW_REST_DEG)
    put("LeftArm", "z", neutral["LeftArm"] + col["l_side"])
    put("LeftArm", "y", -col["l_fwd"])
    put("LeftForeArm", "y", -(col["l_elbow"] + rest_elbow))
    put("RightArm", "z", neutral["RightArm"] - col["r_side"])
    put("RightArm", "y", col["r_fwd"])
    put("RightForeArm", "y", col["r_elbow"] + rest_elbow)
    for side, up, leg, foot, sign in (("l", "LeftUpLeg", "LeftLeg", "LeftFoot", 1.0),
                                      ("r", "RightUpLeg", "RightLeg", "RightFoot", -1.0)):
        # Straighten the leg first (about z), so hip, knee and ankle flex in the body's
        # sagittal plane: hip = Rz(abd) Rx(-flex) Rz(n); knee and ankle Rz(-n) Rx(a) Rz(n).
        zero = np.zeros(f)
        straight = euler_zyx_to_matrix(np.array([neutral[up], 0.0, 0.0]))
        flex = col[f"{side}_hip"] - tilt
        hip = euler_zyx_to_matrix(np.stack([sign * col[f"{side}_abd"], zero, -flex], axis=1)) @ straight
        p[:, angle_slice(up)] = matrix_to_euler_zyx(hip)
        flat = -(col["pitch"] - flex + col[f"{side}_knee"])
        for joint, angle in ((leg, col[f"{side}_knee"]), (foot, flat)):
            bend = euler_zyx_to_matrix(np.stack([zero, zero, angle], axis=1))
            p[:, angle_slice(joint)] = matrix_to_euler_zyx(straight.T @ bend @ straight)
    return _ground(skeleton, p)


def neutral_pose(skeleton: Skeleton) -> np.ndarray:
    """(78,) float64 neutral standing pose: facing +z, arms down, feet on the ground at x=z=0."""
    return dofs_to_poses(skeleton, np.zeros((1, len(DOFS))))[0]


def _stance(body: _Body, root: float, left_foot: float, right_foot: float) -> dict[str, float]:
    """Dofs putting the root ``root`` m to the right and the feet at the given sideways spots."""
    hw, leg = body.hip_half_width, body.leg
    l_abd = np.degrees(np.arcsin(np.clip((root - hw - left_foot) / leg, -1, 1)))
    r_abd = np.degrees(np.arcsin(np.clip((right_foot - root - hw) / leg, -1, 1)))
    return {"right": root, "l_abd": float(l_abd), "r_abd": float(r_abd)}


def _lift(side: str) -> dict[str, float]:
    return {f"{side}_hip": 25.0, f"{side}_knee": 45.0}


# Each motion: keys, and events as (name, index of the key it starts at, index it ends at).
_Events = list[tuple[str, int, int]]


def _idle(body: _Body, rng: np.random.Generator, beats: int = 4) -> tuple[list[_Key], _Events]:
    keys = [_Key(0.0, {})]
    for k in range(beats):
        sway = (1 if k % 2 == 0 else -1) * rng.uniform(0.5, 1.0)
        keys.append(_Key(0.9, {"lean": 1.5 * sway, "right": 0.01 * sway,
                               "l_side": 2.0 * sway, "r_side": -2.0 * sway, "spine": 1.0}))
    keys.append(_Key(0.4, {}))
    return keys, []


def _transform(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    up = {"l_side": 110.0, "r_side": 110.0}
    # Upper arms forward at shoulder height, forearms folded across in front of the chest.
    chest = {"l_side": 82.0, "r_side": 74.0, "l_fwd": 95.0, "r_fwd": 95.0,
             "l_elbow": 110.0, "r_elbow": 110.0}
    keys = [_Key(0.0, {}), _Key(0.2, {}), _Key(0.8, up), _Key(0.2, up), _Key(0.6, chest),
            _Key(0.5, chest), _Key(0.7, {}), _Key(0.2, {})]
    return keys, [("transform", 1, 4)]


def _crouch(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    down = {"pitch": 35.0, "spine": 10.0, "l_hip": 115.0, "r_hip": 115.0,
            "l_knee": 125.0, "r_knee": 125.0, "l_side": 10.0, "r_side": 10.0,
            "l_fwd": 30.0, "r_fwd": 30.0, "l_elbow": 30.0, "r_elbow": 30.0}
    keys = [_Key(0.0, {}), _Key(0.2, {}), _Key(0.7, down), _Key(0.4, down), _Key(0.7, {}),
            _Key(0.2, {})]
    return keys, [("crouch", 1, 4)]


def _side_steps(body: _Body, side: float, n: int, step: float, name: str
                ) -> tuple[list[_Key], _Events]:
    """``n`` steps of ``step`` m to the right (side = 1) or left (-1), then as many back.

    The foot on the side of the motion leads, lifted half-way; then the other follows.
    """
    hw = body.hip_half_width

    def pose(left_at: float, right_at: float, root: float, lifted: str | None = None
             ) -> dict[str, float]:
        out = _stance(body, root, left_at - hw, right_at + hw)
        return {**out, **_lift(lifted)} if lifted else out

    keys = [_Key(0.0, {}), _Key(0.2, {})]
    events: _Events = []
    at = 0.0
    for direction in [side] * n + [-side] * n:
        to = at + direction * step
        mid = 0.5 * (at + to)
        lead = "r" if direction > 0 else "l"
        trail = "l" if lead == "r" else "r"
        feet = {lead: mid, trail: at}
        lead_up = pose(feet["l"], feet["r"], 0.85 * at + 0.15 * to, lead)
        feet = {lead: to, trail: at}
        wide = pose(feet["l"], feet["r"], mid)
        feet = {lead: to, trail: mid}
        trail_up = pose(feet["l"], feet["r"], 0.15 * at + 0.85 * to, trail)
        together = pose(to, to, to)
        k0 = len(keys) - 1
        keys += [_Key(0.25, lead_up), _Key(0.25, wide), _Key(0.25, trail_up),
                 _Key(0.25, together), _Key(0.3, together)]
        events.append((name, k0, len(keys) - 2))
        at = to
    keys.append(_Key(0.2, {}))
    return keys, events


def _side_step(body: _Body, rng: np.random.Generator, side: float) -> tuple[list[_Key], _Events]:
    return _side_steps(body, side, 1, SIDE_STEP_M, "side_step")


def _walk_sideways(body: _Body, rng: np.random.Generator, side: float
                   ) -> tuple[list[_Key], _Events]:
    keys, events = _side_steps(body, side, 3, 0.3, "walk_sideways")
    return keys, [("walk_sideways", events[0][1], events[-1][2])]


def _swing_right_arm(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    up = {"r_fwd": 170.0, "r_side": 10.0, "r_elbow": 10.0}
    keys = [_Key(0.0, {}), _Key(0.2, {}), _Key(0.6, up), _Key(0.2, up), _Key(0.6, {}),
            _Key(0.2, {})]
    return keys, [("swing_right_arm", 1, 4)]


def _raise_lower_arms(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    up = {"l_side": 165.0, "r_side": 165.0, "l_fwd": 10.0, "r_fwd": 10.0}
    keys = [_Key(0.0, {}), _Key(0.2, {}), _Key(0.7, up), _Key(0.2, up), _Key(0.35, {}),
            _Key(0.3, {})]
    return keys, [("raise_lower_arms", 1, 4)]


def _arm_swing(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    keys = [_Key(0.0, {}), _Key(0.2, {})]
    for _ in range(4):
        keys += [_Key(0.5, {"r_fwd": 45.0, "r_elbow": 15.0}), _Key(0.5, {"r_fwd": -30.0})]
    keys += [_Key(0.4, {}), _Key(0.2, {})]
    return keys, [("arm_swing", 1, len(keys) - 2)]


def _point_right(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    point = {"r_side": 80.0, "r_fwd": 40.0, "r_elbow": -ELBOW_REST_DEG}
    keys = [_Key(0.0, {}), _Key(0.2, {}), _Key(0.6, point), _Key(0.8, point), _Key(0.6, {}),
            _Key(0.2, {})]
    return keys, [("point_right", 1, 4)]


def _turn_around(body: _Body, rng: np.random.Generator) -> tuple[list[_Key], _Events]:
    keys = [_Key(0.0, {}), _Key(0.2, {})]
    steps = 8
    for k in range(1, steps + 1):
        lift = _lift("l" if k % 2 else "r")
        keys += [_Key(0.25, {"turn": 360.0 * (k - 0.5) / steps, **lift}),
                 _Key(0.25, {"turn": 360.0 * k / steps})]
    keys.append(_Key(0.2, {"turn": 360.0}))
    return keys, [("turn_around", 1, len(keys) - 2)]


_SIDED = {"side_step": _side_step, "walk_sideways": _walk_sideways}
_SIMPLE = {"idle": _idle, "transform": _transform, "crouch": _crouch,
           "swing_right_arm": _swing_right_arm, "raise_lower_arms": _raise_lower_arms,
           "arm_swing": _arm_swing, "point_right": _point_right, "turn_around": _turn_around}
#: The parts of "mixed", after a 4 s idle and each followed by a short one (about 30 s).
MIXED_PARTS: tuple[str, ...] = ("transform", "crouch", "side_step", "swing_right_arm",
                                "raise_lower_arms", "point_right", "turn_around")


def _keys(name: str, body: _Body, rng: np.random.Generator, seed: int
          ) -> tuple[list[_Key], _Events]:
    if name in _SIMPLE:
        return _SIMPLE[name](body, rng)
    if name in _SIDED:
        return _SIDED[name](body, rng, 1.0 if seed % 2 == 0 else -1.0)
    keys, events = _idle(body, rng)
    turned = 0.0  # a turn around ends a full turn on: later parts keep that heading
    for part in MIXED_PARTS:
        more, ev = _keys(part, body, rng, seed)
        base = len(keys) - 1
        events += [(n, a + base, b + base) for n, a, b in ev]
        end_turn = more[-1].pose.get("turn", 0.0)
        more = more[1:] + [_Key(k.dur, {**k.pose, "turn": end_turn})
                           for k in _idle(body, rng, beats=1)[0][1:]]
        keys += [_Key(k.dur, {**k.pose, "turn": k.pose.get("turn", 0.0) + turned}) for k in more]
        turned += end_turn
    return keys, events


def _sample(keys: list[_Key], durations: np.ndarray, fps: float) -> np.ndarray:
    """(F, len(DOFS)) dofs sampled at ``fps`` with minimum-jerk segments between keys."""
    values = np.zeros((len(keys), len(DOFS)))
    for k, key in enumerate(keys):
        for n, v in key.pose.items():
            values[k, _D[n]] = v
    times = np.cumsum(durations)
    t = np.arange(int(round(times[-1] * fps)) + 1) / fps
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(keys) - 2)
    span = np.maximum(times[seg + 1] - times[seg], 1e-12)
    s = np.clip((t - times[seg]) / span, 0.0, 1.0)
    s = s**3 * (10 - 15 * s + 6 * s**2)
    return values[seg] + s[:, None] * (values[seg + 1] - values[seg])


def _check(name: str, skeleton: Skeleton, fps: float, speed: float, amplitude: float) -> None:
    if name not in MOTIONS:
        raise ValueError(f"name must be one of {', '.join(MOTIONS)}; got {name!r}")
    if not isinstance(skeleton, Skeleton):
        raise ValueError(f"skeleton must be a Skeleton, got {type(skeleton).__name__}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed}")
    if not 0 <= amplitude <= 2:
        raise ValueError(f"amplitude must be in [0, 2], got {amplitude}")


def scripted_dofs(name: str, skeleton: Skeleton, *, fps: float = 30.0, speed: float = 1.0,
                  amplitude: float = 1.0, seed: int = 0
                  ) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    """Dof curves of a scripted motion; see :func:`scripted_with_events`.

    Returns
    -------
    dofs : (F, len(DOFS)) float64 ndarray
    events : list of (name, start_s, end_s)
    """
    _check(name, skeleton, fps, speed, amplitude)
    rng = np.random.default_rng(seed)
    keys, events = _keys(name, _body(skeleton), rng, seed)
    durations = np.array([k.dur for k in keys]) / speed
    durations[1:] *= rng.uniform(1 - SEED_JITTER, 1 + SEED_JITTER, len(keys) - 1)
    steps = max(1, int(np.ceil(durations.sum() * fps - 1e-9)))
    durations *= steps / (durations.sum() * fps)  # the last frame lands on the last key
    dofs = _sample(keys, durations, fps)
    scale = amplitude * rng.uniform(1 - SEED_JITTER, 1 + SEED_JITTER)
    scaled = np.array([n != "turn" for n in DOFS])  # a turn around stays a full turn
    dofs[:, scaled] *= scale
    times = np.cumsum(durations)
    return dofs, [(n, float(times[a]), float(times[b])) for n, a, b in events]


def scripted_with_events(name: str, skeleton: Skeleton, *, fps: float = 30.0,
                         speed: float = 1.0, amplitude: float = 1.0, seed: int = 0,
                         yaw: float = 0.0, start: tuple[float, float] | None = None
                         ) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    """A scripted motion and the time spans of its gestures.

    Parameters
    ----------
    name : str
        One of ``MOTIONS``.
    skeleton : Skeleton
    fps : float
        Frames per second.
    speed : float
        Playback speed: durations are divided by it.
    amplitude : float
        Scales every dof away from neutral (1 = the scripted size), except turning.
    seed : int
        Small random variation of durations and amplitude (+-``SEED_JITTER``) and of the
        idle sway; for ``side_step`` and ``walk_sideways`` an even seed steps to the
        subject's right first, an odd seed to the left.
    yaw : float
        Heading, radians, 0 = facing +z (the default camera).
    start : (x, z) or None
        Root position at the start, metres; None for the origin.

    Returns
    -------
    poses : (F, 78) float64 ndarray
        World metres, every frame's lowest point on the ground; the first and last frames
        are the neutral pose.
    events : list of (name, start_s, end_s)
        The key motion of each gesture in the clip, seconds from its first frame. A gesture
        ends when it is complete: ``transform`` with the arms on the chest, ``crouch`` and
        ``raise_lower_arms`` and ``swing_right_arm`` when back up or down, ``side_step``
        with both feet together at the new spot (the step back is a second ``side_step``).
    """
    dofs, events = scripted_dofs(name, skeleton, fps=fps, speed=speed, amplitude=amplitude,
                                 seed=seed)
    return dofs_to_poses(skeleton, dofs, yaw=yaw, start=start), events


def scripted(name: str, skeleton: Skeleton, *, fps: float = 30.0, speed: float = 1.0,
             amplitude: float = 1.0, seed: int = 0, yaw: float = 0.0,
             start: tuple[float, float] | None = None) -> np.ndarray:
    """(F, 78) float64 poses of a scripted motion; see :func:`scripted_with_events`."""
    return scripted_with_events(name, skeleton, fps=fps, speed=speed, amplitude=amplitude,
                                seed=seed, yaw=yaw, start=start)[0]


def game_pose_dofs(skeleton: Skeleton, *, variants: int = 12, fps: float = 10.0,
                   seed: int = 0) -> np.ndarray:
    """Dofs of the game gestures' poses, sampled with jitter within ``DOF_LIMITS``.

    Every gesture motion is sampled at ``fps`` for ``variants`` seeds and amplitudes
    (0.8-1.15), and each frame gets Gaussian jitter of ``GAME_POSE_JITTER_DEG`` on its
    angles, clipped to the limits. Root offsets and turns are zeroed: only the body pose
    counts.

    Returns
    -------
    (N, len(DOFS)) float64 ndarray
    """
    rng = np.random.default_rng(seed)
    parts = []
    for name in GESTURES:
        for v in range(variants):
            dofs, _ = scripted_dofs(name, skeleton, fps=fps, seed=v,
                                    amplitude=float(rng.uniform(0.8, 1.15)))
            parts.append(dofs)
    dofs = np.concatenate(parts)
    dofs[:, [_D["right"], _D["fwd"], _D["turn"]]] = 0.0
    for n, (lo, hi) in DOF_LIMITS.items():
        i = _D[n]
        dofs[:, i] = np.clip(dofs[:, i] + rng.normal(0, GAME_POSE_JITTER_DEG, len(dofs)), lo, hi)
    return dofs


def game_poses(skeleton: Skeleton, *, variants: int = 12, fps: float = 10.0,
               seed: int = 0) -> np.ndarray:
    """(N, 78) float64 game poses facing +z (see :func:`game_pose_dofs`)."""
    return dofs_to_poses(skeleton, game_pose_dofs(skeleton, variants=variants, fps=fps,
                                                  seed=seed))
