"""Gesture events from a stream of 3D joint positions (15 contract joints per frame).

Convention
----------
Joints are ``(15, 3)`` float arrays in world metres (y up, ground y = 0), rows in the order
of :data:`treemocap.skeleton.CONTRACT_NAMES`; ``None`` marks a frame with no person found.
Every feature is relative to the person's own body, so it does not depend on where the
camera stands: heights are taken relative to the person's shoulders and head or to the
standing pelvis height, lengths are divided by the arm length, and sideways means along the
person's own left-right axis (the horizontal direction from the right hip and shoulder to
the left ones).

The recogniser smooths each joint with a causal running median (which removes one-frame
outliers), estimates the body scale online from the first frames and updates it slowly, and
runs one small state machine per gesture with hysteresis (separate enter and re-arm
thresholds) and minimum hold times, so each execution of a gesture is reported once, at the
frame where it is recognised.
"""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, NamedTuple

import numpy as np

from .skeleton import CONTRACT_NAMES, joints_from_dict

#: The paper's five motions, by their contract names.
GESTURES: tuple[str, ...] = ("transform", "crouch", "side_step", "swing_right_arm",
                             "raise_lower_arms")

_J = {n: i for i, n in enumerate(CONTRACT_NAMES)}
_PELVIS, _NECK, _HEAD = _J["pelvis"], _J["neck"], _J["head"]
_LS, _LE, _LW = _J["left_shoulder"], _J["left_elbow"], _J["left_wrist"]
_RS, _RE, _RW = _J["right_shoulder"], _J["right_elbow"], _J["right_wrist"]
_LH, _RH = _J["left_hip"], _J["right_hip"]
_LA, _RA = _J["left_ankle"], _J["right_ankle"]


@dataclass(frozen=True)
class GestureConfig:
    """Thresholds of the gesture recogniser.

    Lengths marked "arm" are fractions of the person's arm length (shoulder to elbow to
    wrist), those marked "leg" fractions of the standing pelvis height above the lower
    ankle; times are seconds.

    Parameters
    ----------
    median_frames : int
        Length of the causal running median applied to every joint coordinate (odd; 5 frames
        remove single-frame outliers and add 2 frames of delay).
    max_gap_s : float
        A gap without a person longer than this resets the smoothing and every gesture.
    calibration_s : float
        Time of valid frames used to estimate the body scale before anything is reported.
    leg_rise_tau_s, leg_fall_tau_s : float
        Time constants with which the standing pelvis height follows a higher and a lower
        (not crouched) pelvis height.
    arm_tau_s : float
        Time constant of the arm-length estimate.
    crouch_enter, crouch_exit : float (leg)
        Pelvis height below which a crouch starts and above which the next one can start.
    crouch_hold_s : float
        How long the pelvis must stay below ``crouch_enter``.
    step_min : float (leg)
        Sideways pelvis shift within ``step_window_s`` that makes a side step.
    step_window_s : float
        Longest duration of a side step.
    step_max_forward : float
        Largest forward-backward shift allowed, as a fraction of the sideways shift (rejects
        walking, which moves the pelvis forward).
    step_max_turn_rad : float
        Largest change of the body's facing direction during a side step (rejects turning).
    step_smooth_s : float
        Time constant of the extra smoothing of the pelvis track used for side steps.
    step_settle_s, step_settle : float, float (leg)
        After a side step the next can start once the pelvis has stayed within a range of
        ``step_settle`` for ``step_settle_s``, or ``step_rearm_s`` after the last one; the
        next step is measured from there.
    step_rearm_s : float
    high : float (arm)
        A wrist is raised when it is this far above its shoulder.
    low : float (arm)
        A wrist is lowered when it is this far below its shoulder.
    side : float (arm)
        A wrist is out to the side when it is this far outside its shoulder along the body's
        left-right axis, and no lower than ``side_drop`` below the shoulder.
    side_drop : float (arm)
    chest : float (arm)
        A wrist is on the chest when it is this close to the chest point (``chest_at`` of the
        way from the neck to the pelvis).
    chest_at : float
    pose_hold_s : float
        How long a key pose (arms raised, arms out, hands on the chest) must be held.
    transform_max_s : float
        Longest time from arms out to hands on the chest.
    lower_max_s : float
        Longest time from both arms raised to both lowered ("quickly").
    """

    median_frames: int = 5
    max_gap_s: float = 0.5
    calibration_s: float = 0.5
    leg_rise_tau_s: float = 1.0
    leg_fall_tau_s: float = 30.0
    arm_tau_s: float = 2.0
    crouch_enter: float = 0.78
    crouch_exit: float = 0.88
    crouch_hold_s: float = 0.06
    step_min: float = 0.22
    step_window_s: float = 1.2
    step_max_forward: float = 0.6
    step_max_turn_rad: float = 0.5
    step_smooth_s: float = 0.1
    step_settle_s: float = 0.3
    step_settle: float = 0.06
    step_rearm_s: float = 2.0
    high: float = 0.65
    low: float = 0.6
    side: float = 0.5
    side_drop: float = 0.6
    chest: float = 0.72
    chest_at: float = 0.1
    pose_hold_s: float = 0.06
    transform_max_s: float = 2.5
    lower_max_s: float = 1.2

    def __post_init__(self) -> None:
        if self.median_frames < 1 or self.median_frames % 2 == 0:
            raise ValueError(f"median_frames must be a positive odd number, got {self.median_frames}")
        for name in ("max_gap_s", "calibration_s", "leg_rise_tau_s", "leg_fall_tau_s",
                     "arm_tau_s", "step_window_s", "step_settle_s", "step_rearm_s",
                     "transform_max_s", "lower_max_s", "step_min", "high", "low", "side",
                     "chest"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 0 < self.crouch_enter < self.crouch_exit < 1:
            raise ValueError("need 0 < crouch_enter < crouch_exit < 1, got "
                             f"{self.crouch_enter}, {self.crouch_exit}")


@dataclass(frozen=True)
class GestureEvent:
    """One recognised gesture: its name, and the frame and time (s) where it was recognised."""

    gesture: str
    frame: int
    time_s: float


class PoseFrame(NamedTuple):
    """One frame of a pose stream: ``joints`` is ``(15, 3)`` float64 metres, or None."""

    frame: int
    time_s: float
    joints: np.ndarray | None


class BodyFeatures(NamedTuple):
    """Per-frame body measurements, in metres (see :func:`body_features`)."""

    leg: np.ndarray
    arm: np.ndarray
    lateral: np.ndarray
    pelvis_xz: np.ndarray
    wrist_up: np.ndarray
    wrist_out: np.ndarray
    wrist_chest: np.ndarray


def body_features(joints: np.ndarray, *, chest_at: float = 0.1) -> BodyFeatures:
    """Body-relative measurements of a batch of frames.

    Parameters
    ----------
    joints : (N, 15, 3) float ndarray
        Contract joints, world metres, y up.
    chest_at : float
        Position of the chest point on the way from the neck (0) to the pelvis (1).

    Returns
    -------
    BodyFeatures
        ``leg (N,)``: pelvis height above the lower ankle; ``arm (N,)``: mean arm length;
        ``lateral (N, 2)``: unit (x, z) direction of the person's left; ``pelvis_xz (N, 2)``;
        ``wrist_up (N, 2)``: height of the (left, right) wrist above its shoulder;
        ``wrist_out (N, 2)``: distance of each wrist outside its shoulder along ``lateral``;
        ``wrist_chest (N, 2)``: distance of each wrist from the chest point.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (len(CONTRACT_NAMES), 3):
        raise ValueError(f"joints must have shape (N, {len(CONTRACT_NAMES)}, 3), got {j.shape}")
    leg = j[:, _PELVIS, 1] - np.minimum(j[:, _LA, 1], j[:, _RA, 1])
    bone = lambda a, b: np.linalg.norm(j[:, a] - j[:, b], axis=1)  # noqa: E731
    arm = 0.5 * (bone(_LS, _LE) + bone(_LE, _LW) + bone(_RS, _RE) + bone(_RE, _RW))
    across = (j[:, _LH] - j[:, _RH]) + (j[:, _LS] - j[:, _RS])
    lat = across[:, [0, 2]]
    lat = lat / np.maximum(np.linalg.norm(lat, axis=1, keepdims=True), 1e-9)
    wrists, shoulders = j[:, [_LW, _RW]], j[:, [_LS, _RS]]
    up = wrists[..., 1] - shoulders[..., 1]
    rel = (wrists - shoulders)[..., [0, 2]]
    out = np.einsum("nkc,nc->nk", rel, lat) * np.array([1.0, -1.0])
    chest = j[:, _NECK] + chest_at * (j[:, _PELVIS] - j[:, _NECK])
    to_chest = np.linalg.norm(wrists - chest[:, None, :], axis=2)
    return BodyFeatures(leg, arm, lat, j[:, _PELVIS][:, [0, 2]], up, out, to_chest)


class GestureRecognizer:
    """Online recogniser of the five gestures from one frame of joints at a time.

    Parameters
    ----------
    config : GestureConfig, optional

    Attributes
    ----------
    leg : float or None
        Current estimate of the standing pelvis height, metres (None before calibration).
    arm : float or None
        Current estimate of the arm length, metres.
    """

    def __init__(self, config: GestureConfig | None = None) -> None:
        self.config = config or GestureConfig()
        self.leg: float | None = None
        self.arm: float | None = None
        self._calib: list[tuple[float, float, float]] = []
        self._last_time: float | None = None
        self._reset_motion()

    def _reset_motion(self) -> None:
        self._window: deque[np.ndarray] = deque(maxlen=self.config.median_frames)
        self._crouched = False
        self._crouch_since: float | None = None
        self._steps: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._step_armed = True
        self._step_time = -math.inf
        self._pelvis: np.ndarray | None = None
        self._reset_arms()

    def _reset_arms(self) -> None:
        self._swing_armed = False
        self._swing_since: float | None = None
        self._both_up_since: float | None = None
        self._both_up_at: float | None = None
        self._out_since: float | None = None
        self._out_at: float | None = None
        self._chest_since: float | None = None

    def update(self, frame: int, time_s: float, joints: np.ndarray | None) -> list[GestureEvent]:
        """Feed one frame; returns the gestures recognised at this frame (usually none).

        Parameters
        ----------
        frame : int
            Frame number, copied into the events.
        time_s : float
            Frame time in seconds; must not decrease.
        joints : (15, 3) float ndarray or None
            Contract joints in world metres, or None when no person was found.
        """
        t = float(time_s)
        if self._last_time is not None and t < self._last_time:
            raise ValueError(f"time_s must not decrease: {t} after {self._last_time}")
        if joints is None:
            return []
        j = np.asarray(joints, dtype=np.float64)
        if j.shape != (len(CONTRACT_NAMES), 3):
            raise ValueError(f"joints must have shape ({len(CONTRACT_NAMES)}, 3), got {j.shape}")
        if not np.all(np.isfinite(j)):
            return []
        if self._last_time is not None and t - self._last_time > self.config.max_gap_s:
            self._reset_motion()
        dt = 0.0 if self._last_time is None else t - self._last_time
        self._last_time = t
        self._window.append(j)
        smooth = np.median(np.stack(self._window), axis=0)
        f = body_features(smooth[None], chest_at=self.config.chest_at)
        if not self._calibrate(t, float(f.leg[0]), float(f.arm[0])):
            return []
        self._adapt(dt, float(f.leg[0]), float(f.arm[0]))
        names = [*self._crouch(t, f), *self._side_step(t, dt, f), *self._arms(t, f)]
        return [GestureEvent(n, int(frame), t) for n in names]

    def _calibrate(self, t: float, leg: float, arm: float) -> bool:
        if self.leg is not None:
            return True
        self._calib.append((t, leg, arm))
        if t - self._calib[0][0] < self.config.calibration_s:
            return False
        values = np.array(self._calib)
        self.leg, self.arm = float(np.median(values[:, 1])), float(np.median(values[:, 2]))
        self._calib.clear()
        return True

    def _adapt(self, dt: float, leg: float, arm: float) -> None:
        c = self.config
        self.arm += (arm - self.arm) * (1.0 - math.exp(-dt / c.arm_tau_s))
        if leg > self.leg:
            self.leg += (leg - self.leg) * (1.0 - math.exp(-dt / c.leg_rise_tau_s))
        elif leg > c.crouch_exit * self.leg:
            self.leg += (leg - self.leg) * (1.0 - math.exp(-dt / c.leg_fall_tau_s))

    def _crouch(self, t: float, f: BodyFeatures) -> list[str]:
        c = self.config
        h = f.leg[0] / self.leg
        if self._crouched:
            if h > c.crouch_exit:
                self._crouched = False
            return []
        if h >= c.crouch_enter:
            self._crouch_since = None
            return []
        if self._crouch_since is None:
            self._crouch_since = t
        if t - self._crouch_since < c.crouch_hold_s:
            return []
        self._crouched = True
        return ["crouch"]

    def _side_step(self, t: float, dt: float, f: BodyFeatures) -> list[str]:
        c = self.config
        p, lat = f.pelvis_xz[0], f.lateral[0]
        if self._pelvis is None:
            self._pelvis = p
        self._pelvis = self._pelvis + (p - self._pelvis) * (1.0 - math.exp(-dt / c.step_smooth_s))
        p = self._pelvis
        steps = self._steps
        steps.append((t, p, lat))
        while t - steps[0][0] > max(c.step_window_s, c.step_settle_s):
            steps.popleft()
        if not self._step_armed:
            recent = np.array([q for s, q, _ in steps if t - s <= c.step_settle_s])
            settled = (steps[0][0] <= t - c.step_settle_s
                       and np.ptp(recent, axis=0).max() < c.step_settle * self.leg)
            if settled or t - self._step_time > c.step_rearm_s:
                self._step_armed = True
                steps.clear()
                steps.append((t, p, lat))
            return []
        cos_turn = math.cos(c.step_max_turn_rad)
        for s, q, lat0 in steps:
            if t - s > c.step_window_s or float(lat0 @ lat) < cos_turn:
                continue
            d = p - q
            side = float(d @ lat0)
            fwd = abs(float(d[0] * lat0[1] - d[1] * lat0[0]))
            if abs(side) > c.step_min * self.leg and fwd < c.step_max_forward * abs(side):
                self._step_armed = False
                self._step_time = t
                return ["side_step"]
        return []

    def _arms(self, t: float, f: BodyFeatures) -> list[str]:
        c = self.config
        up, out, chest = f.wrist_up[0] / self.arm, f.wrist_out[0] / self.arm, f.wrist_chest[0] / self.arm
        high, low = up > c.high, up < -c.low
        lateral = (out > c.side) & (up > -c.side_drop)
        on_chest = chest < c.chest

        def held(since: float | None, now: bool) -> float | None:
            return (since if since is not None else t) if now else None

        # transform: both arms out to the sides, then both hands on the chest
        self._out_since = held(self._out_since, bool(lateral.all()))
        if self._out_since is not None and t - self._out_since >= c.pose_hold_s:
            self._out_at = t
        self._chest_since = held(self._chest_since, bool(on_chest.all()))
        if (self._out_at is not None and self._chest_since is not None
                and t - self._chest_since >= c.pose_hold_s):
            if self._chest_since - self._out_at <= c.transform_max_s:
                self._reset_arms()
                return ["transform"]
            self._out_at = None
        # raise_lower_arms: both wrists raised, then both lowered quickly
        self._both_up_since = held(self._both_up_since, bool(high.all()))
        if self._both_up_since is not None and t - self._both_up_since >= c.pose_hold_s:
            self._both_up_at = t
            self._swing_armed = False
        if self._both_up_at is not None and low.all():
            quick = t - self._both_up_at <= c.lower_max_s
            self._both_up_at = None
            if quick:
                self._reset_arms()
                return ["raise_lower_arms"]
        # swing_right_arm: the right wrist from low to raised while the left one stays down
        if low[1]:
            self._swing_armed = True
        self._swing_since = held(self._swing_since, bool(high[1] and not up[0] > 0.0))
        if (self._swing_armed and self._swing_since is not None
                and t - self._swing_since >= c.pose_hold_s):
            self._reset_arms()
            return ["swing_right_arm"]
        return []


def detect_gestures(frames: Iterable[PoseFrame], *, config: GestureConfig | None = None) -> list[GestureEvent]:
    """All gestures in a pose stream, in time order (see :class:`GestureRecognizer`).

    Parameters
    ----------
    frames : iterable of PoseFrame or (frame, time_s, joints) tuples
        ``joints`` is a ``(15, 3)`` float ndarray or None.
    """
    rec = GestureRecognizer(config)
    events: list[GestureEvent] = []
    for frame, time_s, joints in frames:
        events.extend(rec.update(frame, time_s, joints))
    return events


def match_gestures(reference: list[GestureEvent], found: list[GestureEvent], *,
                   tolerance_s: float) -> tuple[list[tuple[GestureEvent, GestureEvent]], list[GestureEvent],
                                                list[GestureEvent]]:
    """Pair the gestures ``found`` with those of a ``reference`` list (e.g. from the true poses).

    In time order, each reference gesture takes the earliest unpaired found gesture of the
    same name within ``tolerance_s`` seconds of it.

    Returns
    -------
    pairs : list of (reference, found) GestureEvent
    missed : list of GestureEvent
        Reference gestures with no partner.
    extra : list of GestureEvent
        Found gestures with no partner.
    """
    free = sorted(found, key=lambda e: e.time_s)
    pairs, missed = [], []
    for ref in sorted(reference, key=lambda e: e.time_s):
        near = [e for e in free if e.gesture == ref.gesture and abs(e.time_s - ref.time_s) <= tolerance_s]
        if near:
            pairs.append((ref, near[0]))
            free.remove(near[0])
        else:
            missed.append(ref)
    return pairs, missed, free


def parse_pose_record(line: str, *, source: str = "<poses>") -> PoseFrame:
    """One POSES.jsonl line as a :class:`PoseFrame`; ``ValueError`` naming ``source`` if malformed."""
    try:
        rec = json.loads(line)
    except json.JSONDecodeError as e:
        raise ValueError(f"{source}: not valid JSON ({e.msg})") from None
    if not isinstance(rec, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(rec).__name__}")
    for key in ("frame", "time_s", "joints_3d"):
        if key not in rec:
            raise ValueError(f"{source}: missing field {key!r}")
    frame, time_s = rec["frame"], rec["time_s"]
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise ValueError(f"{source}: field 'frame' must be an integer, got {frame!r}")
    if isinstance(time_s, bool) or not isinstance(time_s, (int, float)) or not math.isfinite(time_s):
        raise ValueError(f"{source}: field 'time_s' must be a finite number, got {time_s!r}")
    joints = None if rec["joints_3d"] is None else joints_from_dict(rec["joints_3d"], source=source)
    return PoseFrame(frame, float(time_s), joints)


def read_poses_jsonl(path: str | Path) -> list[PoseFrame]:
    """Frames of a POSES.jsonl file (only ``frame``, ``time_s`` and ``joints_3d`` are read).

    Blank lines are skipped. Raises ``FileNotFoundError`` for a missing file and
    ``ValueError`` naming the file and line for a malformed line or decreasing ``time_s``.
    """
    path = Path(path)
    frames: list[PoseFrame] = []
    with path.open("r", encoding="utf-8") as fh:
        for number, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            source = f"{path}:{number}"
            pf = parse_pose_record(line, source=source)
            if frames and pf.time_s < frames[-1].time_s:
                raise ValueError(f"{source}: time_s {pf.time_s} is before the previous line's "
                                 f"{frames[-1].time_s}")
            frames.append(pf)
    return frames


def write_poses_jsonl(path: str | Path, joints: np.ndarray, *, fps: float = 30.0,
                      missing: np.ndarray | None = None) -> None:
    """Write ``(F, 15, 3)`` joints (metres) as a minimal POSES.jsonl: frame, time_s, joints_3d.

    ``missing`` is an optional ``(F,)`` bool mask of frames written with ``"joints_3d": null``.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (len(CONTRACT_NAMES), 3):
        raise ValueError(f"joints must have shape (F, {len(CONTRACT_NAMES)}, 3), got {j.shape}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    with Path(path).open("w", encoding="utf-8") as fh:
        for i, frame in enumerate(j):
            gone = missing is not None and bool(missing[i])
            rec = {"frame": i, "time_s": round(i / fps, 4),
                   "joints_3d": None if gone else {n: [round(float(v), 4) for v in p]
                                                    for n, p in zip(CONTRACT_NAMES, frame)}}
            fh.write(json.dumps(rec) + "\n")
