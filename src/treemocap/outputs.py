"""Tracking outputs: POSES.jsonl lines, BVH of the estimated angles, overlay frames, timing tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from .body import BodyModel
from .bvh import write_bvh
from .camera import Camera
from .skeleton import CONTRACT_NAMES, POSE_DIM, continuous_euler

#: Contract-joint pairs drawn as bones in overlays.
BONES = (("pelvis", "neck"), ("neck", "head"), ("neck", "left_shoulder"), ("neck", "right_shoulder"),
         ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"),
         ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"),
         ("pelvis", "left_hip"), ("pelvis", "right_hip"), ("left_hip", "left_knee"),
         ("left_knee", "left_ankle"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"))


def _r(x: float, nd: int) -> float:
    return round(float(x), nd)


def pose_record(result) -> dict:
    """The POSES.jsonl object of a :class:`treemocap.tracker.FrameResult`."""
    rec = {"frame": int(result.frame), "time_s": _r(result.time_s, 4)}
    if result.joints_3d is None:
        rec.update(joints_3d=None, joints_2d=None, root=None, occluded=[])
        if result.unfit:  # a silhouette was seen, but no pose fits it
            rec["distance"] = _r(result.distance, 5)
    else:
        rec["joints_3d"] = {n: [_r(v, 4) for v in p] for n, p in zip(CONTRACT_NAMES, result.joints_3d)}
        rec["joints_2d"] = {n: [_r(v, 2) for v in p] for n, p in zip(CONTRACT_NAMES, result.joints_2d)}
        rec["root"] = [_r(v, 4) for v in result.root]
        rec["occluded"] = list(result.occluded)
        rec["angles_deg"] = [_r(v, 2) for v in np.degrees(result.pose[3:])]
        rec["node"] = int(result.node)
        rec["distance"] = _r(result.distance, 5) if math.isfinite(result.distance) else None
        rec["spread_m"] = _r(result.spread_m, 4) if math.isfinite(result.spread_m) else None
    if result.image_shift is not None:
        rec["shake_px"] = [_r(v, 2) for v in result.image_shift]
    rec["ms"] = {k: _r(v, 2) for k, v in result.ms.items()}
    return rec


class JsonlWriter:
    """POSES.jsonl, one line per frame, flushed as each frame is done."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", encoding="utf-8")

    def write(self, result) -> None:
        self._f.write(json.dumps(pose_record(result)) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class BvhCollector:
    """Collects estimated poses and writes them as BVH; frames without a person repeat the last.

    The skeleton written is the body model's scaled by the tracker's size factor (fixed
    after the first frames), so the file's joints are the reported ``joints_3d``.
    """

    def __init__(self, path: str | Path, body: BodyModel, fps: float) -> None:
        self.path = Path(path)
        self.body = body
        self.fps = float(fps)
        self.poses: list[np.ndarray] = []
        self.scales: list[float] = []
        self._pending = 0

    def add(self, pose: np.ndarray | None, scale: float = 1.0) -> None:
        if pose is None:
            if self.poses:
                self.poses.append(self.poses[-1])
            else:
                self._pending += 1
            return
        if self._pending:
            self.poses.extend([pose] * self._pending)
            self._pending = 0
        self.poses.append(np.asarray(pose, float))
        self.scales.append(float(scale))

    def close(self) -> None:
        if not self.poses:
            # no person was ever found: a valid file in the rest pose
            self.poses = [np.zeros(POSE_DIM)] * max(1, self._pending)
        scale = self.scales[-1] if self.scales else 1.0
        write_bvh(self.path, self.body.skeleton.scaled(scale), continuous_euler(np.stack(self.poses)),
                  frame_time=1.0 / self.fps)


def draw_overlay(frame: np.ndarray, result, body: BodyModel | None, camera: Camera, *,
                 fps: float | None = None) -> np.ndarray:
    """The estimated model drawn over a frame (paper, Figure 5).

    Parameters
    ----------
    frame : (H, W, 3) uint8 BGR
    result : FrameResult
    body : BodyModel or None
        When given, the posed mesh's part labels are blended over the frame.
    camera : Camera
        Camera of ``frame``'s resolution.

    Returns
    -------
    (H, W, 3) uint8 BGR
    """
    out = frame.copy()
    if result.joints_3d is not None:
        if body is not None and result.pose is not None:
            from .render import render_labels

            try:
                labels = render_labels(body, result.pose[None], camera)[0]
            except ValueError:  # a part reaches behind the camera: the skeleton alone is drawn
                labels = np.zeros(out.shape[:2], np.uint8)
            palette = _palette()
            m = labels > 0
            out[m] = (0.45 * out[m] + 0.55 * palette[labels[m]]).astype(np.uint8)
        pts = {n: tuple(int(round(v)) for v in p) for n, p in zip(CONTRACT_NAMES, result.joints_2d)}
        for a, b in BONES:
            cv2.line(out, pts[a], pts[b], (255, 255, 255), 2, cv2.LINE_AA)
        for n, p in pts.items():
            col = (0, 0, 255) if n in result.occluded else (0, 255, 255)
            cv2.circle(out, p, 3, col, -1, cv2.LINE_AA)
    else:
        cv2.putText(out, "no person", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 255), 2)
    if fps is not None:
        cv2.putText(out, f"{fps:5.1f} fps", (10, out.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                    (0, 255, 0), 2)
    return out


def _palette() -> np.ndarray:
    rng = np.random.default_rng(3)
    p = rng.integers(60, 255, size=(32, 3)).astype(np.float32)
    p[0] = 0
    return p


def timing_table(ms: dict[str, list[float]]) -> list[tuple[str, float, float, float]]:
    """Rows (name, min, max, avg) in ms per frame, like the paper's Table 1."""
    rows = []
    for name in ("capture", "pose", "total"):
        v = np.asarray(ms.get(name, []), float)
        if v.size:
            rows.append((name, float(v.min()), float(v.max()), float(v.mean())))
    return rows
