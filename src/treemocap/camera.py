"""Pinhole cameras (contract conventions) and world-to-pixel projection of (N, 3) points.

Convention
----------
World: metres, right-handed, y up, ground plane y = 0. Camera: OpenCV (x right, y down,
z forward); ``Xc = R @ X + t``; ``u = fx * Xc[0] / Xc[2] + cx``, ``v = fy * Xc[1] / Xc[2] + cy``.
Pixels are (x, y) = (u, v), origin at the top-left pixel's corner... centre conventions follow
OpenCV: pixel (u, v) covers [u - 0.5, u + 0.5] around integer u.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: The default webcam: 60 degrees horizontal field of view, 1.0 m high, level, the
#: subject about 3 m in front (at the world origin, facing the camera).
DEFAULT_HFOV_DEG = 60.0
DEFAULT_HEIGHT_M = 1.0
DEFAULT_DISTANCE_M = 3.0

_FIELDS = ("width", "height", "fx", "fy", "cx", "cy", "R", "t")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with its image size.

    Parameters
    ----------
    width, height : int
        Image size in pixels.
    fx, fy, cx, cy : float
        Intrinsics in pixels, for this image size.
    R : (3, 3) float ndarray
        World-to-camera rotation.
    t : (3,) float ndarray
        World-to-camera translation, metres.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        t = np.asarray(self.t, dtype=np.float64).reshape(3)
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError("camera R must be a rotation matrix")
        if self.width <= 0 or self.height <= 0 or self.fx <= 0 or self.fy <= 0:
            raise ValueError("camera width, height, fx and fy must be positive")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world metres."""
        return -self.R.T @ self.t

    def scaled(self, width: int, height: int) -> "Camera":
        """The same camera for an image resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return Camera(width, height, self.fx * sx, self.fy * sy,
                      (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.R, self.t)

    def shifted(self, dx: float, dy: float) -> "Camera":
        """The same camera with its picture moved ``dx`` pixels right and ``dy`` down."""
        return Camera(self.width, self.height, self.fx, self.fy, self.cx + dx, self.cy + dy, self.R, self.t)

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world metres -> (..., 3) camera-frame metres."""
        return np.asarray(points) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """(..., 3) world metres -> (..., 2) float pixels (u, v)."""
        pc = self.world_to_camera(points)
        z = pc[..., 2:3]
        return np.concatenate([self.fx * pc[..., 0:1] / z + self.cx,
                               self.fy * pc[..., 1:2] / z + self.cy], axis=-1)

    def pixel_ray(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 3) unit ray directions in world coordinates."""
        uv = np.asarray(uv, dtype=np.float64)
        d = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy,
                      np.ones(uv.shape[:-1])], axis=-1)
        d = d @ self.R  # R.T @ d for each
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def ground_point(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 3) world points where their rays meet y = 0 (NaN if never)."""
        d = self.pixel_ray(uv)
        c = self.center
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -c[1] / d[..., 1]
        s = np.where(s > 0, s, np.nan)
        return c + s[..., None] * d

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "R": self.R.tolist(), "t": self.t.tolist()}

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "camera") -> "Camera":
        """Build from a contract ``camera.json`` dict; ``ValueError`` names a bad field."""
        if not isinstance(d, dict):
            raise ValueError(f"{source}: expected a JSON object")
        for k in _FIELDS:
            if k not in d:
                raise ValueError(f"{source}: missing field {k!r}")
        try:
            vals = {k: float(d[k]) for k in ("fx", "fy", "cx", "cy")}
            w, h = int(d["width"]), int(d["height"])
        except (TypeError, ValueError):
            raise ValueError(f"{source}: width/height/fx/fy/cx/cy must be numbers") from None
        try:
            R = np.asarray(d["R"], dtype=np.float64)
            t = np.asarray(d["t"], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: fields 'R' and 't' must be numeric arrays") from None
        if R.shape != (3, 3):
            raise ValueError(f"{source}: field 'R' must be 3x3, got shape {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"{source}: field 't' must have 3 numbers, got shape {t.shape}")
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))
                and all(math.isfinite(v) for v in vals.values())):
            raise ValueError(f"{source}: camera values must be finite")
        try:
            return cls(w, h, vals["fx"], vals["fy"], vals["cx"], vals["cy"], R, t)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    @classmethod
    def load(cls, path: str | Path) -> "Camera":
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"{path}: file not found") from None
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a readable JSON file ({e})") from None
        return cls.from_dict(d, source=str(path))


def default_camera(width: int = 640, height: int = 480, *, hfov_deg: float = DEFAULT_HFOV_DEG,
                   height_m: float = DEFAULT_HEIGHT_M, distance_m: float = DEFAULT_DISTANCE_M) -> Camera:
    """The documented default webcam looking at the world origin along -z from z = distance."""
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
    t = np.array([0.0, height_m, distance_m])
    return Camera(width, height, f, f, width / 2.0, height / 2.0, R, t)


def look_at_camera(eye: np.ndarray, target: np.ndarray, *, width: int = 640, height: int = 480,
                   hfov_deg: float = DEFAULT_HFOV_DEG) -> Camera:
    """A level-rolled camera at ``eye`` (world m) looking at ``target`` (world m)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 1.0, 0.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_camera: view direction is vertical")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    f = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return Camera(width, height, f, f, width / 2.0, height / 2.0, R, -R @ eye)
