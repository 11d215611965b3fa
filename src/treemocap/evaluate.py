"""Accuracy of tracked joints (F, 15, 3) against ground truth: MPJPE, PA-MPJPE, 2D error, PCK, loss, recovery."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .skeleton import CONTRACT_NAMES, joints_from_dict

#: A frame is "lost" when its mean joint error exceeds this, metres.
LOST_M = 0.150
#: After a forced loss, tracking has recovered once the error is back under this, metres.
RECOVERED_M = 0.100
#: PCK counts a joint as correct within this fraction of the head length.
PCK_FRACTION = 0.5

_I = {n: i for i, n in enumerate(CONTRACT_NAMES)}


def read_estimates(path: str | Path, n_frames: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Joints of a POSES.jsonl as arrays.

    Returns
    -------
    joints_3d : (F, 15, 3) float64 ndarray, NaN where no person was found
    joints_2d : (F, 15, 2) float64 ndarray, likewise (NaN too where a file has no ``joints_2d``)
    """
    j3, j2, _ = _read_records(Path(path), n_frames)
    return j3, j2


def read_truth(path: str | Path, n_frames: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth of the POSES.jsonl form, e.g. a synthetic scene's ``truth.jsonl``.

    A record with ``"visible": false`` or null joints has no person; ``"hidden": true``
    marks a frame hidden on purpose (for the recovery time). A folder means its
    ``truth.jsonl``.

    Returns
    -------
    joints_3d : (F, 15, 3) float64 ndarray, world metres, NaN where there is no person
    joints_2d : (F, 15, 2) float64 ndarray, pixels, likewise
    hidden : (F,) bool ndarray
    """
    path = Path(path)
    if path.is_dir():
        path = path / "truth.jsonl"
    return _read_records(path, n_frames)


def _read_records(path: Path, n_frames: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    recs = {}
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    with path.open(encoding="utf-8") as f:
        for ln, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                r = json.loads(line)
                frame = int(r["frame"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                raise ValueError(f"{path}:{ln}: not a POSES.jsonl record (needs \"frame\")") from None
            if frame < 0:
                raise ValueError(f"{path}:{ln}: negative frame {frame}")
            recs[frame] = (ln, r)
    n = n_frames if n_frames is not None else (max(recs) + 1 if recs else 0)
    j3 = np.full((n, 15, 3), np.nan)
    j2 = np.full((n, 15, 2), np.nan)
    hidden = np.zeros(n, bool)
    for f, (ln, r) in recs.items():
        if f >= n:
            continue
        hidden[f] = bool(r.get("hidden", False))
        if not r.get("joints_3d") or r.get("visible", True) is False:
            continue
        j3[f] = joints_from_dict(r["joints_3d"], source=f"{path}:{ln}")
        if r.get("joints_2d"):
            j2[f] = joints_from_dict(r["joints_2d"], source=f"{path}:{ln}", key="joints_2d", dim=2)
    return j3, j2, hidden


def procrustes_align(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """``pred`` (J, 3) moved onto ``truth`` (J, 3) by the best similarity transform (Umeyama)."""
    mp, mt = pred.mean(0), truth.mean(0)
    p, t = pred - mp, truth - mt
    u, s, vt = np.linalg.svd(p.T @ t)
    d = np.sign(np.linalg.det(u @ vt))
    D = np.diag([1.0, 1.0, d])
    R = u @ D @ vt
    scale = (s * np.diag(D)).sum() / max((p ** 2).sum(), 1e-12)
    return scale * p @ R + mt


def facing(joints: np.ndarray) -> np.ndarray:
    """(..., 15, 3) -> (..., 2) unit ground-plane direction the body's front faces (x, z)."""
    left = (joints[..., _I["left_hip"], :] - joints[..., _I["right_hip"], :]
            + joints[..., _I["left_shoulder"], :] - joints[..., _I["right_shoulder"], :])
    f = np.stack([-left[..., 2], left[..., 0]], axis=-1)
    return f / np.maximum(np.linalg.norm(f, axis=-1, keepdims=True), 1e-9)


def heading_error(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angle between the estimated and the true body fronts about the vertical (:func:`facing`).

    Parameters
    ----------
    pred, truth : (F, 15, 3) float ndarray
        World metres, NaN rows where missing.

    Returns
    -------
    (F,) float64 ndarray
        Degrees in [0, 180]; NaN where either is missing.
    """
    c = (facing(np.asarray(pred, np.float64)) * facing(np.asarray(truth, np.float64))).sum(-1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass(frozen=True)
class Metrics:
    """Accuracy over one sequence (frames where the truth has a person)."""

    frames: int
    found: float  # fraction of frames with an estimate
    mpjpe_mm: float
    pa_mpjpe_mm: float
    median_mm: float
    error_2d_px: float
    pck: float
    lost: float  # fraction of frames with error > LOST_M (or no estimate)
    front_back_ok: float  # fraction of frames whose facing is within 90 degrees of the truth
    recovery_frames: float | None  # frames after the last hidden frame until error < RECOVERED_M
    relock_frames: float | None = None  # ... until error is back to the median before the loss
    accel_mm: float = float("nan")  # acceleration error, mm per frame^2 (see :func:`acceleration_error`)
    rel_mpjpe_mm: float = float("nan")  # MPJPE of the joints relative to the pelvis (the pose, not its place)
    heading_deg: float = float("nan")  # median angle between the estimated and the true front (:func:`heading_error`)

    def as_dict(self) -> dict:
        return asdict(self)


def per_frame_error(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(F,) mean joint distance, metres (NaN where either is missing)."""
    return np.linalg.norm(pred - truth, axis=-1).mean(-1)


def relative_error(pred: np.ndarray, truth: np.ndarray, joints=slice(None)) -> np.ndarray:
    """Per-frame mean joint error with both skeletons' pelvis moved to the origin.

    Parameters
    ----------
    pred, truth : (F, 15, D) float ndarray
        World metres (D = 3) or pixels (D = 2), NaN rows where missing.
    joints : index into the 15 joints, optional
        The joints averaged over (default all; the pelvis's own error is 0).

    Returns
    -------
    (F,) float64 ndarray
        Metres (pixels for D = 2): the pose's error whatever the error of its place.
    """
    pelvis = _I["pelvis"]
    return per_frame_error(pred[:, joints] - pred[:, pelvis:pelvis + 1], truth[:, joints] - truth[:, pelvis:pelvis + 1])


def acceleration_error(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-frame acceleration error: how much jitter (or over-smoothing) the estimate adds.

    The mean over joints of ``|a_pred - a_truth|``, with ``a[f] = x[f+1] - 2 x[f] + x[f-1]``
    (metres per frame^2 at the sequence's frame rate), for frames whose neighbours and
    themselves have both an estimate and a truth.

    Parameters
    ----------
    pred, truth : (F, J, 3) float ndarray
        Metres, NaN rows where missing.

    Returns
    -------
    (F,) float64 ndarray
        NaN at the ends and where a frame of the three is missing.
    """
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    out = np.full(len(pred), np.nan)
    if len(pred) >= 3:
        def acc(x):
            return x[2:] - 2.0 * x[1:-1] + x[:-2]
        out[1:-1] = np.linalg.norm(acc(pred) - acc(truth), axis=-1).mean(-1)
    return out


def evaluate(pred3: np.ndarray, truth3: np.ndarray, *, pred2: np.ndarray | None = None,
             truth2: np.ndarray | None = None, hidden: np.ndarray | None = None) -> Metrics:
    """Metrics of predicted against true joints.

    Parameters
    ----------
    pred3, truth3 : (F, 15, 3) float ndarray
        World metres; NaN rows where there is no estimate / no person.
    pred2, truth2 : (F, 15, 2) float ndarray, optional
        Pixels.
    hidden : (F,) bool ndarray, optional
        Frames in which the person was hidden on purpose (for the recovery time).
    """
    has_truth = np.all(np.isfinite(truth3), axis=(1, 2))
    has_pred = np.all(np.isfinite(pred3), axis=(1, 2))
    both = has_truth & has_pred
    n = int(has_truth.sum())
    err = per_frame_error(pred3, truth3)
    joint_err = np.linalg.norm(pred3 - truth3, axis=-1)
    pa = [np.linalg.norm(procrustes_align(pred3[f], truth3[f]) - truth3[f], axis=-1).mean()
          for f in np.flatnonzero(both)]
    e2 = (np.linalg.norm(pred2 - truth2, axis=-1).mean(-1)[both].mean()
          if pred2 is not None and truth2 is not None and both.any() else float("nan"))
    head = 2.0 * np.linalg.norm(truth3[:, _I["head"]] - truth3[:, _I["neck"]], axis=-1)
    pck = (joint_err[both] <= PCK_FRACTION * head[both, None]).mean() if both.any() else float("nan")
    lost = (~has_pred[has_truth] | (err[has_truth] > LOST_M)).mean() if n else float("nan")
    turn = heading_error(pred3[both], truth3[both])
    fb = float((turn < 90.0).mean()) if both.any() else float("nan")
    rel = relative_error(pred3, truth3)
    accel = acceleration_error(pred3, truth3)
    accel_mm = float(np.nanmean(accel) * 1e3) if np.isfinite(accel).any() else float("nan")
    rec = relock = None
    if hidden is not None and hidden.any():
        last = int(np.flatnonzero(hidden)[-1])
        after = np.flatnonzero(has_truth & (np.arange(len(err)) > last))
        rec = _frames_until(err, has_pred, after, last, RECOVERED_M)
        before = both & (np.arange(len(err)) < int(np.flatnonzero(hidden)[0]))
        if before.any():
            relock = _frames_until(err, has_pred, after, last, max(RECOVERED_M, float(np.median(err[before]))))
    return Metrics(n, float(both.sum() / max(n, 1)), float(np.nanmean(err[both]) * 1e3) if both.any() else float("nan"),
                   float(np.mean(pa) * 1e3) if pa else float("nan"),
                   float(np.nanmedian(err[both]) * 1e3) if both.any() else float("nan"),
                   float(e2), float(pck), float(lost), float(fb), rec, relock, accel_mm,
                   float(np.mean(rel[both]) * 1e3) if both.any() else float("nan"),
                   float(np.median(turn)) if both.any() else float("nan"))


def _frames_until(err: np.ndarray, has_pred: np.ndarray, after: np.ndarray, last: int, level: float) -> float:
    """Frames after frame ``last`` until the first of ``after`` with an error under ``level`` (inf: never)."""
    ok = [f for f in after if has_pred[f] and err[f] < level]
    return float(ok[0] - last) if ok else float("inf")


def evaluate_scene(scene, poses_jsonl: str | Path) -> Metrics:
    """Metrics of a POSES.jsonl against a synthetic scene's truth (``treemocap.synth.Scene``)."""
    pred3, pred2 = read_estimates(poses_jsonl, scene.n_frames)
    truth3 = np.where(scene.visible[:, None, None], scene.joints_3d, np.nan)
    truth2 = np.where(scene.visible[:, None, None], scene.joints_2d, np.nan)
    return evaluate(pred3, truth3, pred2=pred2, truth2=truth2, hidden=scene.hidden)


def metrics_line(m: Metrics) -> str:
    """One human-readable accuracy line."""
    rec = "" if m.recovery_frames is None else f", recovery {m.recovery_frames:.0f} frames"
    return (f"MPJPE {m.mpjpe_mm:.0f} mm (PA {m.pa_mpjpe_mm:.0f} mm, pelvis-relative {m.rel_mpjpe_mm:.0f} mm, "
            f"median {m.median_mm:.0f} mm), "
            f"2D {m.error_2d_px:.1f} px, PCK@0.5head {m.pck:.2f}, lost {100 * m.lost:.0f}% of "
            f"{m.frames} frames, front/back right {100 * m.front_back_ok:.0f}%, heading {m.heading_deg:.0f} deg off (median), "
            f"acceleration error {m.accel_mm:.1f} mm/frame^2{rec}")
