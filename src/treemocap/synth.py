"""Synthetic scenes: a shaded, clothed body model over a photograph, written as video + truth.

A scene folder holds:

* ``video.mp4``: the person over the background photograph, with camera noise, a slow
  illumination flicker and an optional soft floor shadow (``frames/`` of PNGs instead when
  OpenCV cannot write MPEG-4);
* ``background.mp4``: ``background_frames`` frames of the empty scene with the same kind of
  noise and flicker, no person and no shadow (``background/`` of PNGs as the fallback);
* ``camera.json``: the camera, contract format;
* ``truth.jsonl``: one object per frame in the form of the contract's POSES.jsonl, so the
  gesture reader and benchmarks take it as it is: ``frame``, ``time_s``, ``joints_3d``
  (the 15 contract joints, world metres), ``joints_2d`` (pixels), ``root`` (world metres),
  plus ``visible`` (the person is rendered and at least ``VISIBLE_FRACTION`` of the
  silhouette lies inside the image), ``hidden`` (``--hide``) and ``pose`` (the (78,) pose
  vector). Hidden frames have ``joints_3d``, ``joints_2d``, ``root`` and ``pose`` null; a
  person who walked out of the image keeps the joints but gets ``visible: false``;
* ``masks/NNNNNN.png``: the true person silhouette of each frame, 0 / 255 (the folder is a
  valid ``--silhouettes`` input of ``treemocap track``). Shadows are not in the masks;
* ``scene.json``: the configuration, the motion source, the colours and the background used.

Convention
----------
Placement (:func:`place`): the motion is put on the ground as a whole (``mocap.place_on_ground``,
``per_frame=False``), then turned rigidly about the vertical axis so that with ``yaw_deg = 0``
its first frame faces the camera; ``yaw_deg`` turns it further, counter-clockwise seen from
above (the ``mocap.heading`` sense: with the default camera, 90 turns the subject's front to
world +x, the image's right, so a forward walk crosses the image to the right). Last, the
whole motion is shifted so that its first root position is at ``offset = (x, z)`` (world
metres). The motion's own translation is kept: a walk may leave the image, and such frames
are frames without a person (``visible: false``). Then the body's soles are put on y = 0,
frame by frame as the motion's lowest vertex drifts over ``GROUND_WINDOW_S`` (CMU capture
floors are not level: clips drift up to 11 cm above their first steps), keeping brief flights.

Time: scene frame ``i`` is at ``time_s = i / fps``; clips are subsampled from 120 fps by
nearest frame, and ``frames = (a, b)`` counts output frames.
"""

from __future__ import annotations

import colorsys
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import cv2
import numpy as np

from . import body as body_mod
from . import mocap, motions
from .cache import mocap_dir
from .camera import Camera, default_camera
from .render import render_buffers, render_silhouettes
from .skeleton import CONTRACT_NAMES, INDEX, contract_joints, forward_kinematics, wrap_angles

log = logging.getLogger(__name__)

#: Scene file names.
VIDEO_FILE = "video.mp4"
BACKGROUND_FILE = "background.mp4"
VIDEO_FRAMES_DIR = "frames"
BACKGROUND_FRAMES_DIR = "background"
CAMERA_FILE = "camera.json"
TRUTH_FILE = "truth.jsonl"
MASKS_DIR = "masks"
SCENE_FILE = "scene.json"
SCENE_VERSION = 4

#: A 1.70 m man (JIS L4004).
DEFAULT_BODY = "M02"

#: Photographs shipped with scikit-image that show no person (tried in this order by seed).
BACKGROUNDS = ("coffee", "rocket", "chelsea", "stereo_motorcycle", "brick", "gravel", "grass")

#: A frame counts as visible when at least this fraction of the silhouette is inside the image.
VISIBLE_FRACTION = 0.3
#: Scale of the low-resolution padded render that measures the part of a cut-off silhouette
#: outside the image (it sees one image size beyond each border).
OUTSIDE_RENDER_SCALE = 0.25
#: A frame with a skeleton point nearer the camera plane than this (metres) is not rendered
#: (the mesh must stay in front of the renderer's near plane).
NEAR_M = 0.5
#: The floor under a motion follows its lowest vertex's drift over this many seconds (a
#: capture floor that is not level); shorter flights stay flights.
GROUND_WINDOW_S = 1.0

#: Direction the light travels in the world: down, away from the default camera and to the
#: image's right (the light is above, behind the camera, to the left).
LIGHT_DIRECTION = np.array([0.35, -1.0, -0.45]) / np.linalg.norm([0.35, -1.0, -0.45])
AMBIENT = 0.4
#: Shadow: background brightness factor lost under a full shadow, and its blur in metres
#: at the subject's distance.
SHADOW_DARKEN = 0.3
SHADOW_BLUR_M = 0.06
#: The shadow is drawn at a resolution where its blur is this many pixels (speed).
SHADOW_BLUR_LOWRES_PX = 2.0
#: Hair on the head: surface normals pointing up (head frame y) beyond HAIR_UP, or backwards
#: (head frame -z) beyond HAIR_BACK.
HAIR_UP = 0.35
HAIR_BACK = 0.15
#: Number of pre-drawn Gaussian noise fields, each shifted at random per frame.
NOISE_BANK = 4
NOISE_PAD = 32
#: Flicker: two sines of these frequency ranges (Hz) and weights.
FLICKER_HZ = ((0.15, 0.5), (0.6, 1.5))
FLICKER_WEIGHTS = (0.65, 0.35)
#: Highest output frame rate: that of the mocap clips, which are subsampled, never interpolated.
MOCAP_FPS = 120.0

#: Garment of each body part (body.PARTS names); "skin" parts are bare: short sleeves.
GARMENTS = {
    "torso": "shirt", "head": "skin",
    "l_upper_arm": "shirt", "l_forearm": "skin", "l_hand": "skin",
    "r_upper_arm": "shirt", "r_forearm": "skin", "r_hand": "skin",
    "l_thigh": "trousers", "l_shin": "trousers", "l_foot": "shoes",
    "r_thigh": "trousers", "r_shin": "trousers", "r_foot": "shoes",
}
#: Parts that loose clothes (:attr:`SynthConfig.loose`) widen, and the most they may add, m.
LOOSE_PARTS = tuple(p for p, g in GARMENTS.items() if g in ("shirt", "trousers"))
MAX_LOOSE_M = 0.15
#: Poses rendered over an exposure (:attr:`SynthConfig.exposure`), the frame's own in the middle.
EXPOSURE_SAMPLES = 5

#: Shadow-casting segments of the skeleton: (point, point, half-width m for a 1.70 m body).
_SHADOW_SEGMENTS = (
    ("Hips", "Neck", 0.15), ("LeftArm", "RightArm", 0.06), ("LeftUpLeg", "RightUpLeg", 0.09),
    ("Neck", "HeadTop", 0.09),
    ("LeftArm", "LeftForeArm", 0.05), ("LeftForeArm", "LeftHand", 0.04),
    ("LeftHand", "LeftHandEnd", 0.04),
    ("RightArm", "RightForeArm", 0.05), ("RightForeArm", "RightHand", 0.04),
    ("RightHand", "RightHandEnd", 0.04),
    ("LeftUpLeg", "LeftLeg", 0.07), ("LeftLeg", "LeftFoot", 0.05), ("LeftFoot", "LeftToeEnd", 0.045),
    ("RightUpLeg", "RightLeg", 0.07), ("RightLeg", "RightFoot", 0.05),
    ("RightFoot", "RightToeEnd", 0.045),
)
_SHADOW_ENDS = np.array([[INDEX[a], INDEX[b]] for a, b, _ in _SHADOW_SEGMENTS])
_REFERENCE_HEIGHT_M = 1.70
#: Unit circle in the ground plane, 8 points: the cross-section of a shadow capsule's end.
_RING = np.stack([np.cos(np.arange(8) * np.pi / 4), np.zeros(8), np.sin(np.arange(8) * np.pi / 4)], axis=-1)
for _a in (LIGHT_DIRECTION, _SHADOW_ENDS, _RING):
    _a.setflags(write=False)


@dataclass(frozen=True)
class SynthConfig:
    """How a synthetic scene is made.

    Parameters
    ----------
    width, height : int
        Output size in pixels.
    fps : float
        Output frame rate; clips (120 fps) are subsampled to it.
    body : str or None
        Body model id (``treemocap bodies``); None = ``DEFAULT_BODY``.
    camera : Camera or None
        The camera (its intrinsics are scaled to ``width`` x ``height``); None =
        ``default_camera(width, height)``.
    frames : (int, int) or None
        Output frames ``[a, b)`` of the motion to render; None = all.
    hide : (int, int) or None
        Scene frames ``[a, b)`` in which the person is not rendered.
    seed : int
        Seeds colours, background choice, noise and flicker.
    shadow : bool
        Cast a soft shadow on the floor (video only, never in the masks).
    background : str or None
        An image file, or one of ``BACKGROUNDS``; None = ``BACKGROUNDS[seed % 7]``.
    yaw_deg : float
        Extra turn of the subject about the vertical axis, degrees (see module Convention).
    offset : (float, float)
        World (x, z) of the first root position, metres.
    noise : float
        Standard deviation of the per-pixel Gaussian camera noise, grey levels.
    flicker : float
        Largest relative gain change of the global illumination (0.04 = +-4 %).
    background_frames : int
        Number of frames in ``background.mp4``.
    loose : float
        Thickness of loose clothes over the shirt and trousers parts, metres
        (:func:`treemocap.body.loosened`): the silhouette widens, the joints stay.
    exposure : float
        The camera's exposure as a fraction of the frame interval (0.5: 1/60 s at 30 fps):
        the person is rendered at ``EXPOSURE_SAMPLES`` poses over it and the images averaged
        (motion blur); 0 renders the frame's pose alone. Masks and truth are the frame's pose.
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    body: str | None = None
    camera: Camera | None = field(default=None, repr=False)
    frames: tuple[int, int] | None = None
    hide: tuple[int, int] | None = None
    seed: int = 0
    shadow: bool = True
    background: str | None = None
    yaw_deg: float = 0.0
    offset: tuple[float, float] = (0.0, 0.0)
    noise: float = 3.0
    flicker: float = 0.04
    background_frames: int = 30
    loose: float = 0.0
    exposure: float = 0.0

    def __post_init__(self) -> None:
        if int(self.width) < 16 or int(self.height) < 16:
            raise ValueError(f"size must be at least 16x16 pixels, got {self.width}x{self.height}")
        if not (0 < self.fps <= MOCAP_FPS):
            raise ValueError(f"fps must be in (0, {MOCAP_FPS:g}], got {self.fps}")
        for name in ("frames", "hide"):
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and 0 <= r[0] < r[1]):
                raise ValueError(f"{name} must be a range a:b with 0 <= a < b, got {r}")
        if self.noise < 0 or not math.isfinite(self.noise):
            raise ValueError(f"noise must be >= 0, got {self.noise}")
        if not (0 <= self.flicker < 0.5):
            raise ValueError(f"flicker must be in [0, 0.5), got {self.flicker}")
        if self.background_frames < 1:
            raise ValueError(f"background_frames must be >= 1, got {self.background_frames}")
        if not (0 <= self.exposure <= 1):
            raise ValueError(f"exposure must be a fraction of the frame interval in [0, 1], got {self.exposure}")
        if not (0 <= self.loose <= MAX_LOOSE_M):
            raise ValueError(f"loose must be in [0, {MAX_LOOSE_M}] m, got {self.loose}")
        if len(self.offset) != 2 or not all(math.isfinite(v) for v in self.offset):
            raise ValueError(f"offset must be two finite numbers (x, z), got {self.offset}")


@dataclass(frozen=True)
class Scene:
    """A synthetic scene folder and its truth.

    Attributes
    ----------
    path : Path
        The scene folder.
    video, background : Path
        The video and the empty-scene video (an ``.mp4`` file or a folder of PNG frames).
    camera : Camera
    fps : float
    joints_3d : (F, 15, 3) float64 ndarray
        Contract joints in world metres (order ``CONTRACT_NAMES``), NaN in hidden frames.
    joints_2d : (F, 15, 2) float64 ndarray
        The same joints in pixels, NaN in hidden frames.
    poses : (F, 78) float64 ndarray
        True pose vectors, NaN in hidden frames.
    visible : (F,) bool ndarray
        Rendered, with at least ``VISIBLE_FRACTION`` of the silhouette inside the image.
    hidden : (F,) bool ndarray
        Frames hidden by ``--hide``.
    mask_paths : tuple of Path
        One PNG per frame, person = 255.
    info : dict
        The contents of ``scene.json``.
    """

    path: Path
    video: Path
    background: Path
    camera: Camera
    fps: float
    joints_3d: np.ndarray = field(repr=False)
    joints_2d: np.ndarray = field(repr=False)
    poses: np.ndarray = field(repr=False)
    visible: np.ndarray = field(repr=False)
    hidden: np.ndarray = field(repr=False)
    mask_paths: tuple[Path, ...] = field(repr=False)
    info: dict = field(repr=False, compare=False)

    @property
    def n_frames(self) -> int:
        return len(self.visible)

    def mask(self, frame: int) -> np.ndarray:
        """(H, W) bool ndarray: the true person silhouette of one frame."""
        if not 0 <= frame < self.n_frames:
            raise ValueError(f"frame must be in [0, {self.n_frames}), got {frame}")
        m = cv2.imread(str(self.mask_paths[frame]), cv2.IMREAD_GRAYSCALE)
        if m is None:
            raise ValueError(f"{self.mask_paths[frame]}: unreadable mask")
        return m > 127

    def masks(self) -> np.ndarray:
        """(F, H, W) bool ndarray: all true silhouettes."""
        return np.stack([self.mask(i) for i in range(self.n_frames)])


def parse_range(text: str, *, name: str) -> tuple[int, int]:
    """``"A:B"`` -> (A, B) with 0 <= A < B; ``ValueError`` naming the option ``name``."""
    parts = text.split(":")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"{name}: expected A:B (two integers), got {text!r}") from None
    if not 0 <= a < b:
        raise ValueError(f"{name}: expected 0 <= A < B, got {text!r}")
    return a, b


def parse_size(text: str, *, name: str = "--size") -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); ``ValueError`` naming the option ``name``."""
    parts = text.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"{name}: expected WIDTHxHEIGHT, e.g. 640x480, got {text!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"{name}: width and height must be at least 16, got {text!r}")
    return w, h


def parse_pair(text: str, *, name: str) -> tuple[float, float]:
    """``"X,Z"`` -> (X, Z) floats; ``ValueError`` naming the option ``name``."""
    try:
        x, z = (float(p) for p in text.split(","))
    except ValueError:
        raise ValueError(f"{name}: expected two numbers X,Z, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(z)):
        raise ValueError(f"{name}: values must be finite, got {text!r}")
    return x, z


# --- motion -----------------------------------------------------------------------------

def clip_path(clip: str, *, directory: str | Path | None = None) -> Path:
    """The BVH file of a clip id (e.g. ``"07_01"``) in the mocap folder.

    Raises
    ------
    ValueError
        If no clip has that id, naming it and the folder.
    """
    folder = mocap_dir(directory)
    for p in mocap.list_clips(folder):
        if mocap.clip_id(p) == clip:
            return Path(p)
    raise ValueError(f"clip {clip!r} not found in {folder}")


def clip_poses(path: str | Path, skeleton, *, fps: float) -> np.ndarray:
    """A mocap clip retargeted to ``skeleton`` and subsampled to ``fps`` (nearest frame).

    Parameters
    ----------
    path : str or Path
        The clip's BVH file (see :func:`clip_path`).
    skeleton : Skeleton
    fps : float
        At most the clip's own rate.

    Returns
    -------
    (F, 78) float64 ndarray
    """
    poses, src_skeleton, src_fps = mocap.load_clip(path)
    if fps > src_fps + 1e-9:
        raise ValueError(f"fps must be at most the clip's own {src_fps:g}, got {fps:g}")
    idx = np.round(np.arange(0.0, len(poses) - 0.5, src_fps / fps)).astype(np.int64)
    return mocap.retarget(poses[idx], src_skeleton, skeleton)


def place(poses: np.ndarray, skeleton, camera: Camera, *, yaw_deg: float = 0.0,
          offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Put a motion on the ground, facing the camera turned by ``yaw_deg``, starting at ``offset``.

    Parameters
    ----------
    poses : (F, 78) float ndarray
    skeleton : Skeleton
    camera : Camera
    yaw_deg : float
        Extra turn about +y, degrees (see module Convention).
    offset : (float, float)
        World (x, z) of the first root position, metres.

    Returns
    -------
    (F, 78) float64 ndarray
    """
    p = mocap.place_on_ground(skeleton, np.asarray(poses, dtype=np.float64), per_frame=False)
    to_cam = camera.center - np.array([offset[0], 0.0, offset[1]])
    facing = math.atan2(to_cam[0], to_cam[2])
    turn = facing + math.radians(yaw_deg) - mocap.heading(p[:1])[0]
    p = mocap.rotate_heading(p, turn, move_position=True)
    p[:, 0] += offset[0] - p[0, 0]
    p[:, 2] += offset[1] - p[0, 2]
    return p


# --- appearance -------------------------------------------------------------------------

def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return 255.0 * r, 255.0 * g, 255.0 * b


def random_colours(rng: np.random.Generator) -> dict[str, tuple[float, float, float]]:
    """One outfit: RGB (0-255) colours of shirt, trousers, skin, hair and shoes."""
    trousers = [(0.60, 0.55, 0.45), (0.09, 0.35, 0.65), (0.0, 0.0, 0.18), (0.0, 0.0, 0.45),
                (0.95, 0.45, 0.35), (0.28, 0.40, 0.35)]
    hair = [(0.07, 0.5, 0.12), (0.07, 0.6, 0.3), (0.11, 0.55, 0.75), (0.0, 0.0, 0.6), (0.03, 0.7, 0.45)]
    shoes = [(0.0, 0.0, 0.1), (0.0, 0.0, 0.9), (0.06, 0.6, 0.35), (0.6, 0.4, 0.5)]
    skin = [(0.07, 0.23, 1.0), (0.06, 0.31, 0.95), (0.09, 0.53, 0.88), (0.08, 0.67, 0.78),
            (0.08, 0.74, 0.55), (0.06, 0.59, 0.35)]
    jitter = rng.uniform(-0.04, 0.04, size=3)

    def pick(options):
        h, s, v = options[rng.integers(len(options))]
        return _hsv(h + jitter[0], min(1.0, max(0.0, s + jitter[1])), min(1.0, max(0.05, v + jitter[2])))

    return {
        "shirt": _hsv(rng.uniform(), rng.uniform(0.25, 0.85), rng.uniform(0.35, 0.9)),
        "trousers": pick(trousers),
        "skin": pick(skin),
        "hair": pick(hair),
        "shoes": pick(shoes),
    }


def _palette_bgr(colours: dict[str, tuple[float, float, float]]) -> np.ndarray:
    """(16, 3) float32 BGR colour per label (0 = background, 15 = hair)."""
    pal = np.zeros((len(body_mod.PARTS) + 2, 3), np.float32)
    for i, part in enumerate(body_mod.PARTS):
        pal[i + 1] = colours[GARMENTS[part]][::-1]
    pal[-1] = colours["hair"][::-1]
    return pal


def shade(labels: np.ndarray, normals: np.ndarray, palette: np.ndarray, *, light_camera: np.ndarray,
          head_up: np.ndarray, head_forward: np.ndarray, ambient: float = AMBIENT
          ) -> tuple[np.ndarray, np.ndarray]:
    """Lambert-shaded colours of the person's pixels.

    Parameters
    ----------
    labels : (H, W) uint8 ndarray
        Part labels (0 background, ``i + 1`` for ``body.PARTS[i]``).
    normals : (H, W, 3) float ndarray
        Camera-frame unit surface normals.
    palette : (16, 3) float ndarray
        Colour per label, index 15 for hair.
    light_camera : (3,) float ndarray
        Unit direction towards the light, camera frame.
    head_up, head_forward : (3,) float ndarray
        The head's up (y) and forward (z) axes, camera frame.
    ambient : float
        Brightness of a surface facing away from the light.

    Returns
    -------
    index : (P,) int64 ndarray
        Flat indices of the person's pixels.
    colours : (P, 3) float32 ndarray
        Their shaded colours.
    """
    flat = labels.reshape(-1)
    index = np.flatnonzero(flat)
    lab = flat[index].astype(np.int64)
    n = normals.reshape(-1, 3)[index]
    head_label = body_mod.PARTS.index("head") + 1
    on_head = np.flatnonzero(lab == head_label)
    if on_head.size:
        nh = n[on_head]
        hair = (nh @ head_up > HAIR_UP) | (nh @ head_forward < -HAIR_BACK)
        lab[on_head[hair]] = len(palette) - 1
    light = np.clip(n @ light_camera.astype(np.float32), 0.0, 1.0)
    gain = (ambient + (1.0 - ambient) * light).astype(np.float32)
    return index, palette[lab] * gain[:, None]


def load_background(source: str | Path, width: int, height: int) -> np.ndarray:
    """A photograph resized to cover ``width`` x ``height`` and centre-cropped.

    Parameters
    ----------
    source : str or Path
        An image file, or a name in ``BACKGROUNDS`` (a scikit-image sample photograph).

    Returns
    -------
    (height, width, 3) uint8 ndarray, BGR.
    """
    path = Path(source)
    if path.is_file():
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"background: {path} is not a readable image")
    elif str(source) in BACKGROUNDS:
        import skimage.data

        img = getattr(skimage.data, str(source))()
        if isinstance(img, tuple):  # stereo pairs
            img = img[0]
        img = np.asarray(img)
        img = (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2
               else cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2BGR))
    else:
        raise ValueError(f"background: {source!r} is neither an image file nor one of "
                         f"{', '.join(BACKGROUNDS)}")
    h, w = img.shape[:2]
    s = max(width / w, height / h)
    nw, nh = max(width, round(w * s)), max(height, round(h * s))
    img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    y0, x0 = (nh - height) // 2, (nw - width) // 2
    return np.ascontiguousarray(img[y0:y0 + height, x0:x0 + width])


def flicker_gains(n: int, *, fps: float, amplitude: float, rng: np.random.Generator) -> np.ndarray:
    """(n,) float32 smooth global gains in ``[1 - amplitude, 1 + amplitude]``."""
    t = np.arange(n) / fps
    g = np.zeros(n)
    for (lo, hi), w in zip(FLICKER_HZ, FLICKER_WEIGHTS):
        g += w * np.sin(2 * np.pi * rng.uniform(lo, hi) * t + rng.uniform(0, 2 * np.pi))
    return (1.0 + amplitude * g).astype(np.float32)


class _Noise:
    """Per-pixel Gaussian noise: a bank of pre-drawn fields, one taken at a random shift per frame."""

    def __init__(self, bank: np.ndarray, height: int, width: int, rng: np.random.Generator) -> None:
        self.bank, self.h, self.w, self.rng = bank, height, width, rng

    @staticmethod
    def draw_bank(height: int, width: int, sigma: float, rng: np.random.Generator) -> np.ndarray:
        """(NOISE_BANK, height + NOISE_PAD, width + NOISE_PAD, 3) float32 fields of std ``sigma``."""
        shape = (NOISE_BANK, height + NOISE_PAD, width + NOISE_PAD, 3)
        return sigma * rng.standard_normal(shape, dtype=np.float32)

    def field(self) -> np.ndarray:
        k, dy, dx = self.rng.integers(NOISE_BANK), *self.rng.integers(NOISE_PAD + 1, size=2)
        return self.bank[k, dy:dy + self.h, dx:dx + self.w]


def _finish(img: np.ndarray, gain: float, noise: _Noise | None) -> np.ndarray:
    """Gain, noise, clip: float32 BGR -> uint8 BGR."""
    out = img * gain if noise is None else cv2.scaleAdd(img, float(gain), noise.field())
    np.clip(out, 0.0, 255.0, out=out)
    return out.astype(np.uint8)


def shadow_mask(points: np.ndarray, camera: Camera, *, height_m: float,
                light: np.ndarray = LIGHT_DIRECTION) -> tuple[np.ndarray, tuple[slice, slice]] | None:
    """Soft floor shadow of a posed skeleton, in the image.

    The skeleton's segments, thickened to capsules, are projected along ``light`` onto
    y = 0, drawn at a reduced resolution, blurred and scaled back up.

    Parameters
    ----------
    points : (30, 3) float ndarray
        Skeleton points, world metres.
    camera : Camera
    height_m : float
        Body height, scales the segment widths.
    light : (3,) float ndarray
        Direction the light travels, world frame, pointing down.

    Returns
    -------
    strength : (h, w) float32 ndarray in [0, 1]
        Shadow strength over the image region ``region``.
    region : (slice, slice)
        Rows and columns of the image it covers.
    Or None when no shadow falls in front of the camera.
    """
    ground = points - (points[:, 1:2] / light[1]) * light[None, :]
    radii = np.array([w for _, _, w in _SHADOW_SEGMENTS]) * (height_m / _REFERENCE_HEIGHT_M)
    ends = ground[_SHADOW_ENDS]  # (S, 2, 3)
    rings = (ends[:, :, None, :] + radii[:, None, None, None] * _RING[None, None]).reshape(len(radii), -1, 3)
    z = camera.world_to_camera(rings)[..., 2]
    keep = np.all(z > NEAR_M, axis=1)
    if not keep.any():
        return None
    uv = camera.project(rings[keep])
    sigma = max(0.5, camera.fy * SHADOW_BLUR_M / float(z[keep].mean()))
    margin = 3.0 * sigma
    lo = np.maximum(np.floor(uv.reshape(-1, 2).min(axis=0) - margin), 0).astype(int)
    hi = np.minimum(np.ceil(uv.reshape(-1, 2).max(axis=0) + margin),
                    [camera.width, camera.height]).astype(int)
    if np.any(hi <= lo):
        return None
    k = max(1.0, sigma / SHADOW_BLUR_LOWRES_PX)
    size = np.maximum(np.round((hi - lo) / k).astype(int), 1)
    small = np.zeros((size[1], size[0]), np.uint8)
    for poly in uv:
        hull = cv2.convexHull(np.round((poly - lo) / k * 16).astype(np.int32))
        cv2.fillConvexPoly(small, hull, 255, lineType=cv2.LINE_AA, shift=4)
    small = cv2.GaussianBlur(small, (0, 0), sigma / k)
    strength = cv2.resize(small, (int(hi[0] - lo[0]), int(hi[1] - lo[1])), interpolation=cv2.INTER_LINEAR)
    return strength.astype(np.float32) * (1.0 / 255.0), (slice(lo[1], hi[1]), slice(lo[0], hi[0]))


def _inside_fraction(body, pose: np.ndarray, camera: Camera, mask: np.ndarray) -> float:
    """Fraction of the silhouette inside the image (padded low-resolution render if cut)."""
    if not mask.any():
        return 0.0
    if not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()):
        return 1.0
    k = OUTSIDE_RENDER_SCALE
    w, h = round(camera.width * k), round(camera.height * k)
    padded = Camera(3 * w, 3 * h, camera.fx * k, camera.fy * k, (camera.cx + 0.5) * k - 0.5 + w,
                    (camera.cy + 0.5) * k - 0.5 + h, camera.R, camera.t)
    sil = render_silhouettes(body, pose[None], padded)[0]
    total = int(sil.sum())
    return 1.0 if total == 0 else float(sil[h:2 * h, w:2 * w].sum()) / total


# --- writing ----------------------------------------------------------------------------

class _FrameSink:
    """An mp4v video, or a folder of PNG frames when OpenCV cannot write MPEG-4."""

    def __init__(self, out_dir: Path, video_name: str, folder_name: str, fps: float,
                 width: int, height: int) -> None:
        self.path = out_dir / video_name
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        self.count = 0
        if not self.writer.isOpened():
            log.warning("OpenCV cannot write %s; writing PNG frames to %s/ instead", video_name, folder_name)
            self.writer = None
            self.path.unlink(missing_ok=True)
            self.path = out_dir / folder_name
            self.path.mkdir(exist_ok=True)

    def write(self, frame: np.ndarray) -> None:
        if self.writer is not None:
            self.writer.write(frame)
        else:
            cv2.imwrite(str(self.path / f"{self.count:06d}.png"), frame)
        self.count += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


def _person_frame(background: np.ndarray, body, pose: np.ndarray, points: np.ndarray,
                  rotations: np.ndarray, camera: Camera, palette: np.ndarray, light_camera: np.ndarray,
                  *, shadow: bool) -> tuple[np.ndarray, np.ndarray]:
    """The shaded person (and shadow) over a float32 BGR background; returns (image, mask)."""
    labels, _, normals = render_buffers(body, pose, camera)
    img = background.copy()
    cast = shadow_mask(points, camera, height_m=body.height_m) if shadow else None
    if cast is not None:
        strength, region = cast
        img[region] *= (1.0 - SHADOW_DARKEN * strength)[..., None]
    head = rotations[INDEX["Head"]]
    index, colour = shade(labels, normals, palette, light_camera=light_camera,
                          head_up=camera.R @ head[:, 1], head_forward=camera.R @ head[:, 2])
    img.reshape(-1, 3)[index] = colour
    return img, labels > 0


def exposure_poses(poses: np.ndarray, i: int, exposure: float, n: int = EXPOSURE_SAMPLES) -> np.ndarray:
    """Poses (n, 78) over an exposure centred on frame ``i`` of ``poses`` (F, 78).

    At ``exposure`` (a fraction of the frame interval) spread evenly, each between the two
    frames about it: root positions linearly, angles along their shorter way round; the
    motion's first and last frames hold at its ends.
    """
    t = np.clip(i + exposure * (np.linspace(0.0, 1.0, n) - 0.5), 0, len(poses) - 1)
    j = np.minimum(np.floor(t).astype(np.int64), len(poses) - 2) if len(poses) > 1 else np.zeros(n, np.int64)
    f = (t - j)[:, None]
    a = poses[j]
    b = poses[np.minimum(j + 1, len(poses) - 1)]
    step = b - a
    step[:, 3:] = wrap_angles(step[:, 3:])
    return a + f * step


def _exposed(centre: np.ndarray, background: np.ndarray, body, poses: np.ndarray, camera: Camera,
             palette: np.ndarray, light_camera: np.ndarray, *, shadow: bool) -> np.ndarray:
    """The mean of the person's images at ``poses`` (n, 78) over ``background``; the middle one is ``centre``."""
    points, rotations = forward_kinematics(body.skeleton, poses)
    total = np.zeros_like(background)
    for k in range(len(poses)):
        if k == len(poses) // 2:
            total += centre
            continue
        total += _person_frame(background, body, poses[k], points[k], rotations[k], camera, palette,
                               light_camera, shadow=shadow)[0]
    return total / len(poses)


def _r(a: np.ndarray, digits: int) -> list:
    return np.round(np.asarray(a, dtype=np.float64), digits).tolist()


def synthesize(out_dir: str | Path, *, clip: str | None = None, motion: str | None = None,
               poses: np.ndarray | None = None, config: SynthConfig = SynthConfig(),
               mocap_directory: str | Path | None = None,
               progress: Callable[[int, int], None] | None = None) -> Scene:
    """Render a synthetic scene with its ground truth into ``out_dir``.

    Exactly one motion source is given: a mocap ``clip`` id, a scripted ``motion`` name
    (``treemocap.motions.scripted``), or raw ``poses`` for the body's skeleton at
    ``config.fps``. The motion is placed as described in the module Convention.

    Parameters
    ----------
    out_dir : str or Path
        Scene folder, created if needed; existing scene files are overwritten.
    clip : str, optional
        Mocap clip id such as ``"07_01"``, found in ``mocap_dir(mocap_directory)``.
    motion : str, optional
        Scripted motion name.
    poses : (F, 78) float ndarray, optional
        Poses for the body's own skeleton.
    config : SynthConfig
    mocap_directory : str or Path, optional
        Where the clips are (default: ``cache.mocap_dir()``).
    progress : callable (done, total), optional
        Called after each frame.

    Returns
    -------
    Scene
        The scene as :func:`load_scene` reads it back.
    """
    if sum(x is not None for x in (clip, motion, poses)) != 1:
        raise ValueError("give exactly one motion source: clip, motion or poses")
    cfg = config
    # Cheap checks first: building the body models takes seconds.
    path = clip_path(clip, directory=mocap_directory) if clip is not None else None
    if motion is not None and motion not in motions.MOTIONS:
        raise ValueError(f"motion must be one of {', '.join(motions.MOTIONS)}; got {motion!r}")
    bg_name = cfg.background if cfg.background is not None else BACKGROUNDS[cfg.seed % len(BACKGROUNDS)]
    background = load_background(bg_name, cfg.width, cfg.height).astype(np.float32)
    body_id = cfg.body if cfg.body is not None else DEFAULT_BODY
    body = body_mod.get_body(body_id)
    if cfg.loose > 0:
        body = body_mod.loosened(body, cfg.loose, LOOSE_PARTS)
    skel = body.skeleton
    cam = cfg.camera if cfg.camera is not None else default_camera(cfg.width, cfg.height)
    if (cam.width, cam.height) != (cfg.width, cfg.height):
        cam = cam.scaled(cfg.width, cfg.height)

    start_s = (cfg.frames[0] if cfg.frames is not None else 0) / cfg.fps
    if path is not None:
        src = clip_poses(path, skel, fps=cfg.fps)
        source = {"clip": clip, "held_out": clip in mocap.HELD_OUT_CLIPS}
    elif motion is not None:
        src, events = motions.scripted_with_events(motion, skel, fps=cfg.fps, seed=cfg.seed)
        # Gesture spans in scene seconds (they may start before the scene's first frame).
        source = {"motion": motion,
                  "events": [[e, round(s0 - start_s, 4), round(s1 - start_s, 4)] for e, s0, s1 in events]}
    else:
        src = np.asarray(poses, dtype=np.float64)
        if src.ndim != 2 or src.shape[1] != 78 or len(src) == 0:
            raise ValueError(f"poses must have shape (F, 78) with F >= 1, got {src.shape}")
        source = {"poses": len(src)}
    a, b = cfg.frames if cfg.frames is not None else (0, len(src))
    if b > len(src):
        raise ValueError(f"frames {a}:{b} past the end of the motion ({len(src)} frames at {cfg.fps:g} fps)")
    placed = place(src[a:b], skel, cam, yaw_deg=cfg.yaw_deg, offset=cfg.offset)
    # Soles, not joints, on y = 0, following the capture floor's drift.
    placed = body_mod.put_on_floor(body, placed, per_frame=False, window=max(1, round(GROUND_WINDOW_S * cfg.fps)))
    n = len(placed)
    hidden = np.zeros(n, bool)
    if cfg.hide is not None:
        hidden[cfg.hide[0]:cfg.hide[1]] = True

    seeds = np.random.SeedSequence(cfg.seed).spawn(4)
    rng_look, rng_flicker, rng_noise, rng_bg_noise = (np.random.default_rng(s) for s in seeds)
    colours = random_colours(rng_look)
    palette = _palette_bgr(colours)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / SCENE_FILE).unlink(missing_ok=True)  # written last: no scene.json = unfinished
    (out / MASKS_DIR).mkdir(exist_ok=True)
    for old in (out / MASKS_DIR).glob("*.png"):
        old.unlink()
    cam.save(out / CAMERA_FILE)

    points, rotations = forward_kinematics(skel, placed)
    joints3 = contract_joints(points)
    joints2 = cam.project(joints3)
    light_cam = cam.R @ -LIGHT_DIRECTION
    cam_z = cam.world_to_camera(points)[..., 2]

    gains = flicker_gains(n + cfg.background_frames, fps=cfg.fps, amplitude=cfg.flicker, rng=rng_flicker)
    noise = bg_noise = None
    if cfg.noise > 0:
        bank = _Noise.draw_bank(cfg.height, cfg.width, cfg.noise, rng_noise)
        noise = _Noise(bank, cfg.height, cfg.width, rng_noise)
        bg_noise = _Noise(bank, cfg.height, cfg.width, rng_bg_noise)
    visible = np.zeros(n, bool)

    sink = _FrameSink(out, VIDEO_FILE, VIDEO_FRAMES_DIR, cfg.fps, cfg.width, cfg.height)
    try:
        with open(out / TRUTH_FILE, "w") as truth:
            for i in range(n):
                img, mask, fraction = background, np.zeros((cfg.height, cfg.width), bool), 0.0
                if not hidden[i] and cam_z[i].min() > NEAR_M:
                    img, mask = _person_frame(background, body, placed[i], points[i], rotations[i], cam,
                                              palette, light_cam, shadow=cfg.shadow)
                    fraction = _inside_fraction(body, placed[i], cam, mask)
                    if cfg.exposure > 0:
                        img = _exposed(img, background, body, exposure_poses(placed, i, cfg.exposure), cam,
                                       palette, light_cam, shadow=cfg.shadow)
                visible[i] = fraction >= VISIBLE_FRACTION
                sink.write(_finish(img, gains[i], noise))
                cv2.imwrite(str(out / MASKS_DIR / f"{i:06d}.png"), mask.astype(np.uint8) * 255,
                            [cv2.IMWRITE_PNG_BILEVEL, 1])
                line = {"frame": i, "time_s": round(i / cfg.fps, 6),
                        "joints_3d": None, "joints_2d": None, "root": None,
                        "visible": bool(visible[i]), "hidden": bool(hidden[i]),
                        "inside_fraction": round(fraction, 4), "pose": None}
                if not hidden[i]:
                    line["joints_3d"] = dict(zip(CONTRACT_NAMES, _r(joints3[i], 5)))
                    line["joints_2d"] = (dict(zip(CONTRACT_NAMES, _r(joints2[i], 3)))
                                         if cam_z[i].min() > NEAR_M else None)
                    line["root"] = _r(placed[i, :3], 5)
                    line["pose"] = _r(placed[i], 6)
                truth.write(json.dumps(line) + "\n")
                if progress is not None:
                    progress(i + 1, n)
    finally:
        sink.close()

    bg_sink = _FrameSink(out, BACKGROUND_FILE, BACKGROUND_FRAMES_DIR, cfg.fps, cfg.width, cfg.height)
    try:
        for k in range(cfg.background_frames):
            bg_sink.write(_finish(background, gains[n + k], bg_noise))
    finally:
        bg_sink.close()

    info = {
        "version": SCENE_VERSION,
        "source": source,
        "body": body_id,
        "frames": [a, b],
        "n_frames": n,
        "video": sink.path.name,
        "background_video": bg_sink.path.name,
        "background_image": str(bg_name),
        "colours_rgb": {k: [round(c, 1) for c in v] for k, v in colours.items()},
        "config": {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name != "camera"} | {"body": body_id},
    }
    (out / SCENE_FILE).write_text(json.dumps(info, indent=1))
    log.info("synthesized %d frames (%d visible) into %s", n, int(visible.sum()), out)
    return load_scene(out)


# --- reading ----------------------------------------------------------------------------

def _read_json(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: scene file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable JSON file ({e})") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return d


def _joint_array(value, path: Path, line: int, key: str, dim: int) -> np.ndarray:
    if value is None:
        return np.full((len(CONTRACT_NAMES), dim), np.nan)
    try:
        arr = np.array([value[name] for name in CONTRACT_NAMES], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{path}: line {line}: field {key!r} must map the 15 contract joints "
                         f"to {dim} numbers each") from None
    if arr.shape != (len(CONTRACT_NAMES), dim):
        raise ValueError(f"{path}: line {line}: field {key!r} must hold {dim} numbers per joint")
    return arr


def load_scene(path: str | Path) -> Scene:
    """Read a scene folder written by :func:`synthesize`.

    Raises
    ------
    ValueError
        If a scene file is missing or corrupt, naming the file (and line).
    """
    root = Path(path)
    if not root.is_dir():
        raise ValueError(f"{root}: scene folder not found")
    info = _read_json(root / SCENE_FILE)
    try:
        n = int(info["n_frames"])
        fps = float(info["config"]["fps"])
        video, background = root / info["video"], root / info["background_video"]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{root / SCENE_FILE}: missing or bad field (n_frames, config.fps, "
                         "video, background_video)") from None
    camera = Camera.load(root / CAMERA_FILE)
    for p in (video, background):
        if not p.exists():
            raise ValueError(f"{p}: scene video not found")

    truth_path = root / TRUTH_FILE
    try:
        lines = truth_path.read_text().splitlines()
    except FileNotFoundError:
        raise ValueError(f"{truth_path}: scene file not found") from None
    if len(lines) != n:
        raise ValueError(f"{truth_path}: {len(lines)} lines, scene.json says {n} frames")
    j3 = np.empty((n, len(CONTRACT_NAMES), 3))
    j2 = np.empty((n, len(CONTRACT_NAMES), 2))
    poses = np.full((n, 78), np.nan)
    visible = np.zeros(n, bool)
    hidden = np.zeros(n, bool)
    for i, text in enumerate(lines):
        try:
            d = json.loads(text)
        except json.JSONDecodeError:
            raise ValueError(f"{truth_path}: line {i + 1} is not JSON") from None
        if not isinstance(d, dict) or d.get("frame") != i:
            raise ValueError(f"{truth_path}: line {i + 1}: expected an object with frame {i}")
        j3[i] = _joint_array(d.get("joints_3d"), truth_path, i + 1, "joints_3d", 3)
        j2[i] = _joint_array(d.get("joints_2d"), truth_path, i + 1, "joints_2d", 2)
        if d.get("pose") is not None:
            p = np.asarray(d["pose"], dtype=np.float64)
            if p.shape != (78,):
                raise ValueError(f"{truth_path}: line {i + 1}: field 'pose' must hold 78 numbers")
            poses[i] = p
        visible[i] = bool(d.get("visible", False))
        hidden[i] = bool(d.get("hidden", False))

    masks = tuple(root / MASKS_DIR / f"{i:06d}.png" for i in range(n))
    missing = [m for m in masks if not m.is_file()]
    if missing:
        raise ValueError(f"{missing[0]}: mask file not found ({len(missing)} missing)")
    for a in (j3, j2, poses, visible, hidden):
        a.setflags(write=False)
    return Scene(root, video, background, camera, fps, j3, j2, poses, visible, hidden, masks, info)
