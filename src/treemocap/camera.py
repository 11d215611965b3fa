"""Pinhole cameras (contract conventions) and world-to-pixel projection of (N, 3) points.

Convention
----------
World: metres, right-handed, y up, ground plane y = 0. Camera: OpenCV (x right, y down,
z forward); ``Xc = R @ X + t``; ``u = fx * Xc[0] / Xc[2] + cx``, ``v = fy * Xc[1] / Xc[2] + cy``.
Pixels are (x, y) = (u, v), origin at the top-left pixel's corner... centre conventions follow
OpenCV: pixel (u, v) covers [u - 0.5, u + 0.5] around integer u.

Cameras without a camera.json: :func:`default_camera` (the documented webcam),
:func:`pitched_camera` (level-rolled, any height and pitch), and :func:`fit_camera`, which
finds height and pitch from the lowest and top pixels of an upright subject of known height.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares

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


def pitched_camera(width: int, height: int, *, hfov_deg: float = DEFAULT_HFOV_DEG, height_m: float = DEFAULT_HEIGHT_M,
                   pitch_deg: float = 0.0, distance_m: float = DEFAULT_DISTANCE_M) -> Camera:
    """A level-rolled camera ``height_m`` above the ground at ``distance_m`` along +z from the
    world origin, looking along -z and pitched ``pitch_deg`` down (negative: up).

    ``pitch_deg`` 0 with the other defaults is :func:`default_camera`.
    """
    pitch = math.radians(pitch_deg)
    if not abs(pitch) < math.pi / 2:
        raise ValueError(f"camera pitch must be within +-90 degrees, got {pitch_deg}")
    eye = np.array([0.0, height_m, distance_m])
    forward = np.array([0.0, -math.sin(pitch), -math.cos(pitch)])
    return look_at_camera(eye, eye + forward, width=width, height=height, hfov_deg=hfov_deg)


def rolled_camera(camera: Camera, roll_deg: float) -> Camera:
    """``camera`` turned ``roll_deg`` degrees about its optical axis (counter-clockwise in
    the picture); :class:`LevelView` turns it back."""
    a = math.radians(roll_deg)
    Rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    return Camera(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, Rz @ camera.R,
                  Rz @ camera.t)


#: :class:`LevelView`: a camera rolled less than this (radians) counts as level.
LEVEL_ROLL_RAD = 1e-6


class LevelView:
    """The picture as the camera would see it turned about its optical axis until level.

    Silhouettes, the pose tree and the depth readings take image rows for the world's
    vertical; a rolled camera (its x axis not horizontal) tilts the subject in the picture,
    and a person's median column then misses their ground point by the tilt. Turning about
    the optical axis moves no world point in depth and maps the image by an affine warp
    (exact for a pinhole), so the rolled picture is warped to the level camera's and tracked
    as that camera's. The edge tests (:meth:`at_bottom`, :meth:`at_side`, :meth:`at_top`,
    :meth:`rows_below`) are the picture's own edges, mapped into the warped image.

    Parameters
    ----------
    camera : Camera
        The camera at the resolution of the images to warp.

    Attributes
    ----------
    camera : Camera
        Level: the same centre, intrinsics and optical axis, its x axis horizontal.
    affine : (2, 3) float64 ndarray or None
        Pixel map from ``camera``'s image to the level one; None where it is level already
        (or looks straight up or down, where no turn levels it).
    """

    def __init__(self, camera: Camera) -> None:
        R = camera.R
        # turn x' = cos a x + sin a y about z with x' horizontal and y' pointing down
        n = math.hypot(R[0, 1], R[1, 1])
        a = math.atan2(R[0, 1], -R[1, 1]) if n > 1e-9 else 0.0
        self.affine = None
        self.camera = camera
        self._back = np.eye(3)[:2]  # level pixel -> the picture's pixel
        if abs(a) >= LEVEL_ROLL_RAD:
            c, s = math.cos(a), math.sin(a)
            Rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
            K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])
            A = K @ Rz @ np.linalg.inv(K)
            self.affine = A[:2]
            self._back = np.linalg.inv(A)[:2]
            R, t = Rz @ R, Rz @ camera.t
            R[np.abs(R) < 1e-12] = 0.0  # the level twin's zeros, exactly (its tree's cache key)
            t[np.abs(t) < 1e-12] = 0.0
            self.camera = Camera(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, R, t)
        # the level pixels on the picture's last row, first row and side columns (flat indices)
        h, w = camera.height, camera.width
        v, u = np.mgrid[0:h, 0:w]
        b = self._back
        su, sv = b[0, 0] * u + b[0, 1] * v + b[0, 2], b[1, 0] * u + b[1, 1] * v + b[1, 2]
        self._bottom = np.flatnonzero((sv >= h - 1.5) & (sv < h + 0.5))
        self._top = np.flatnonzero((sv <= 0.5) & (sv > -1.5))
        self._side = np.flatnonzero(((su <= 0.5) & (su > -1.5)) | ((su >= w - 1.5) & (su < w + 0.5)))

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """``image`` (H, W) bool as the level camera sees it; pixels from beyond the picture False."""
        if self.affine is None:
            return image
        h, w = image.shape
        out = cv2.warpAffine(image.astype(np.uint8) * 255, self.affine, (w, h), flags=cv2.INTER_LINEAR,
                             borderValue=0)
        return out > 127

    def at_bottom(self, mask: np.ndarray) -> bool:
        """Whether level (H, W) bool ``mask`` reaches the picture's bottom row."""
        return bool(mask.ravel()[self._bottom].any())

    def at_top(self, mask: np.ndarray) -> bool:
        """Whether level (H, W) bool ``mask`` reaches the picture's top row."""
        return bool(mask.ravel()[self._top].any())

    def at_side(self, mask: np.ndarray) -> bool:
        """Whether level (H, W) bool ``mask`` reaches the picture's left or right column."""
        return bool(mask.ravel()[self._side].any())

    def rows_below(self, u: float, v: float) -> float:
        """Rows of the picture below level point ``(u, v)`` (0: on its bottom row), pixels."""
        b = self._back[1]
        return self.camera.height - 1.0 - float(b[0] * u + b[1] * v + b[2])

    def rows_above(self, u: float, v: float) -> float:
        """Rows of the picture above level point ``(u, v)`` (0: on its top row), pixels."""
        b = self._back[1]
        return float(b[0] * u + b[1] * v + b[2])

    def bottom_edge(self, mask: np.ndarray) -> float:
        """The level row of the picture's bottom edge (the last row's lower edge) under level
        (H, W) bool ``mask``: its highest over the columns the mask covers."""
        cols = np.flatnonzero(mask.any(axis=0))
        ends = np.array([cols[0], cols[-1]], float) if cols.size else np.array([0.0, self.camera.width - 1.0])
        b = self._back[1]  # the row where the picture's row h - 0.5 crosses each column
        return float(((self.camera.height - 0.5 - b[2] - b[0] * ends) / b[1]).min())

#: :func:`fit_camera`: standard deviation of a frame's top height about the subject's, metres
#: (a pixel at 3 m, hair, a nod); frames further off than OUTLIER_SD of it are not upright (a
#: crouch, a bow) and left out. The frames' errors are shared (the same hair, the same
#: stance), so together they count as at most INDEPENDENT_FRAMES. The priors where the frames
#: leave the camera free: its height about the default's, its pitch about level.
TOP_SD_M = 0.03
OUTLIER_SD = 3.0
INDEPENDENT_FRAMES = 10
CAMERA_HEIGHT_SD_M = 0.4
PITCH_SD_DEG = 20.0
#: The camera height counts as measured where its standard deviation from the frames alone is
#: under HEIGHT_TOLD_SD_M and the subject's distance ranged over HEIGHT_TOLD_RANGE_M (5th to 95th
#: percentile) in them: at one distance height and pitch trade, and the fit's own spread
#: misses how a stride's lowest pixel differs from a stance's.
HEIGHT_TOLD_SD_M = 0.1
HEIGHT_TOLD_RANGE_M = 1.0


@dataclass(frozen=True)
class CameraFit:
    """A camera fitted to a subject's silhouettes (:func:`fit_camera`).

    Attributes
    ----------
    camera : Camera
    height_m, pitch_deg, distance_m : float
        Camera height above the ground, pitch down, and the subject's median distance along
        the ground. The camera stands where the default one does, ``DEFAULT_DISTANCE_M``
        along +z from the world origin, looking along -z: the world frame is the default's.
    height_sd_m : float
        The camera height's standard deviation from the frames alone (inf where it was given).
    distance_range_m : float
        How far the subject's distance ranged over the frames (5th to 95th percentile), m.
    rms_m : float
        RMS of the frames' top heights about the subject's.
    frames : int
    """

    camera: Camera
    height_m: float
    pitch_deg: float
    distance_m: float
    height_sd_m: float
    distance_range_m: float
    rms_m: float
    frames: int

    @property
    def height_measured(self) -> bool:
        """Whether the frames told the camera height (else it is the prior or the given one)."""
        return self.height_sd_m < HEIGHT_TOLD_SD_M and self.distance_range_m >= HEIGHT_TOLD_RANGE_M


def top_heights(cam: Camera, feet: np.ndarray, tops: np.ndarray, toe_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Heights reached by upright subjects' top pixels, and their distances along the ground.

    Parameters
    ----------
    cam : Camera
    feet, tops : (N, 2) float ndarray
        Each silhouette's lowest pixel (on the ground) and top pixel, (u, v).
    toe_m : float
        How far the lowest pixel's ground point lies before the head, towards the camera, m.

    Returns
    -------
    heights : (N,) float ndarray
        Metres above the ground where the top pixel's ray meets the vertical plane, facing
        the camera, ``toe_m`` beyond the lowest pixel's ground point (NaN where the lowest
        pixel's ray never meets the ground).
    distances : (N,) float ndarray
        The ground points' horizontal distances from the camera, metres.
    """
    c = cam.center
    ground = cam.ground_point(feet)
    off = (ground - c)[:, [0, 2]]
    r = np.linalg.norm(off, axis=1)
    dt = cam.pixel_ray(tops)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = off / r[:, None]
        st = (r + toe_m) / np.einsum("ij,ij->i", dt[:, [0, 2]], n)
    return c[1] + st * dt[:, 1], r


def placed(lens: Camera, height_m: float, pitch_deg: float) -> Camera:
    """``lens``'s picture and intrinsics where :func:`pitched_camera` puts a camera
    (``DEFAULT_DISTANCE_M`` from the world origin)."""
    at = pitched_camera(lens.width, lens.height, height_m=height_m, pitch_deg=pitch_deg)
    return Camera(lens.width, lens.height, lens.fx, lens.fy, lens.cx, lens.cy, at.R, at.t)


def fit_camera(feet: np.ndarray, tops: np.ndarray, lens: Camera, *, subject_top_m: float, toe_m: float,
               camera_height_m: float | None = None, prior_height_m: float = DEFAULT_HEIGHT_M) -> CameraFit:
    """The camera's height and pitch from an upright subject of known height.

    Each frame's lowest pixel (on the ground) and top pixel (the top of the head) are one
    subject's: the lowest pixel's ray meets the ground, and the top pixel's ray must reach
    ``subject_top_m`` in the vertical plane ``toe_m`` beyond that point. With the camera
    height given, one frame tells the pitch; with it free, frames at different distances
    tell both (at one distance a higher camera pitched further down sees the same), so it is
    fitted with a weak prior (``prior_height_m``, :data:`CAMERA_HEIGHT_SD_M`).

    Parameters
    ----------
    feet, tops : (N, 2) float ndarray
        Lowest and top pixel (u, v) of each frame's silhouette, in pixels of ``lens``.
    lens : Camera
        The camera's picture size and intrinsics (its pose is not used).
    subject_top_m : float
        Height of the subject's silhouette top when upright, metres.
    toe_m : float
        How far the lowest pixel's ground point lies before the head, towards the camera, m.
    camera_height_m : float, optional
        The camera's height above the ground, if known.
    prior_height_m : float

    Returns
    -------
    CameraFit
        Its camera is ``lens`` placed and pitched so.

    Raises
    ------
    ValueError
        With no frame, or where no camera explains the frames (a top below the feet).
    """
    feet, tops = np.asarray(feet, np.float64).reshape(-1, 2), np.asarray(tops, np.float64).reshape(-1, 2)
    if len(feet) == 0 or len(feet) != len(tops):
        raise ValueError("fit_camera needs one top pixel for each lowest pixel, and at least one frame")
    fixed = camera_height_m is not None
    weight = math.sqrt(min(1.0, INDEPENDENT_FRAMES / len(feet)))

    def unpack(x: np.ndarray) -> tuple[float, float]:
        return (float(camera_height_m), float(x[0])) if fixed else (float(x[0]), float(x[1]))

    def misfit(x: np.ndarray) -> np.ndarray:
        h, pitch = unpack(x)
        y, _ = top_heights(placed(lens, h, math.degrees(pitch)), feet, tops, toe_m)
        return np.nan_to_num((y - subject_top_m) / TOP_SD_M, nan=1e3)

    def residuals(x: np.ndarray, keep: np.ndarray, robust: bool = False) -> np.ndarray:
        h, pitch = unpack(x)
        prior = [math.degrees(pitch) / PITCH_SD_DEG] + ([] if fixed else [(h - prior_height_m) / CAMERA_HEIGHT_SD_M])
        r = misfit(x)[keep]
        if robust:  # the Cauchy loss on the frames alone, not on the priors
            r = np.sign(r) * np.sqrt(np.log1p(r * r))
        return np.append(weight * r, prior)

    # start from the best of a grid (the robust loss: crouches do not count)
    pitches = np.radians(np.arange(-40.0, 50.5, 1.0))
    heights = [camera_height_m] if fixed else np.arange(0.3, 3.05, 0.1)
    grid = [([p] if fixed else [hh, p]) for hh in heights for p in pitches]
    keep = np.ones(len(feet), bool)
    x0 = np.array(min(grid, key=lambda x: float(np.sum(residuals(np.array(x), keep, True) ** 2))))
    lo = [-math.radians(60.0)] if fixed else [0.1, -math.radians(60.0)]
    hi = [math.radians(60.0)] if fixed else [4.0, math.radians(60.0)]
    sol = least_squares(residuals, x0, bounds=(lo, hi), args=(keep, True))
    keep = np.abs(misfit(sol.x)) < OUTLIER_SD
    if not keep.any():
        raise ValueError("no camera explains the silhouettes as a subject of the given height")
    sol = least_squares(residuals, sol.x, bounds=(lo, hi), args=(keep,))
    h, pitch = unpack(sol.x)
    y, r = top_heights(placed(lens, h, math.degrees(pitch)), feet[keep], tops[keep], toe_m)
    sd = math.inf
    if not fixed:
        J = sol.jac[:-2]  # the frames' rows alone
        info = J.T @ J
        if abs(np.linalg.det(info)) > 1e-12:
            sd = float(math.sqrt(max(np.linalg.inv(info)[0, 0], 0.0)))
    distance = float(np.median(r)) + toe_m
    cam = placed(lens, h, math.degrees(pitch))
    rms = float(np.sqrt(np.mean((y - subject_top_m) ** 2)))
    spread = float(np.percentile(r, 95) - np.percentile(r, 5))
    return CameraFit(cam, h, math.degrees(pitch), distance, sd, spread, rms, int(keep.sum()))
