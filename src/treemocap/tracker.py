"""Per-frame tracking: frame -> silhouette -> canonical alignment -> tree filter -> 3D pose.

Alignment
---------
Tree silhouettes are rendered with the subject above the canonical ground point ``anchor``
(see :mod:`treemocap.tree`). Each observed silhouette is warped into that placement: its
lowest pixel is taken as the body's lowest point on the ground plane, which with the
camera gives the subject's ground position ``G`` (corrected by the previous pose's lowest
point relative to its root), and a person at camera depth ``z`` looks like the canonical one
scaled by ``z0 / z`` about their ground point. The remaining misalignment is searched as
image offsets per node, coarse to fine. The reported root is ``G`` plus the found offset,
and the pose is turned by the difference between the viewing directions from ``G`` and
from ``anchor``. A subject taller or shorter than the body model gets a size factor, measured
over the first frames (the standing height the silhouette shows against the model's own)
and then fixed, which scales the warp and the reported joints about the ground point. A
silhouette wider than the model's (loose clothes, a fuller body) is likewise measured and
then thinned sideways before it is matched (:meth:`Tracker._measure_girth`).

Where no camera.json is given, the camera's pitch (and, from a walk, its height) can be fitted
to the first silhouettes of the subject upright (:func:`calibrate_camera`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numba
import numpy as np

from .body import PARTS, get_body, neutral_pose, put_on_floor, standing_pose
from .camera import DEFAULT_HEIGHT_M, Camera, CameraFit, LevelView, fit_camera, placed, top_heights
from .filter import FilterConfig, TreeFilter, occlusion_sigma, smallest
from .render import outline_hidden_parts, render_coverage, render_labels, render_silhouettes
from .silhouette import (DEFAULT_UNSURE_WEIGHT, DistanceConfig, distances, distances_each, frame_weights, level_weights,
                         distance_transform, mask_distances, pyramid, runs_bbox)
from .skeleton import (CONTRACT_NAMES, INDEX, MIRROR_CONTRACT, PARENTS, POSE_DIM, angle_slice, contract_joints,
                       euler_zyx_to_matrix, forward_kinematics, matrix_to_euler_zyx, mirror_poses,
                       wrap_angles)
from .tree import (MOTION_SIGMA_FPS, TRACK_RESOLUTION, PoseTree, canonical_anchor, foot_pixels,
                   yaw_to_camera)

log = logging.getLogger(__name__)

#: Which body part each contract joint belongs to (for occlusion), and the joints whose
#: uncertainty follows it (eq. 9 inflates the variance of everything the part moves).
JOINT_PART = {
    "pelvis": "torso", "neck": "torso", "head": "head",
    "left_shoulder": "l_upper_arm", "left_elbow": "l_forearm", "left_wrist": "l_hand",
    "right_shoulder": "r_upper_arm", "right_elbow": "r_forearm", "right_wrist": "r_hand",
    "left_hip": "l_thigh", "left_knee": "l_shin", "left_ankle": "l_foot",
    "right_hip": "r_thigh", "right_knee": "r_shin", "right_ankle": "r_foot",
}
_PART_MOVES = {
    "l_upper_arm": ("left_elbow", "left_wrist"), "l_forearm": ("left_wrist",),
    "r_upper_arm": ("right_elbow", "right_wrist"), "r_forearm": ("right_wrist",),
    "l_thigh": ("left_knee", "left_ankle"), "l_shin": ("left_ankle",),
    "r_thigh": ("right_knee", "right_ankle"), "r_shin": ("right_ankle",),
    "head": ("head",), "l_hand": ("left_wrist",), "r_hand": ("right_wrist",),
    "l_foot": ("left_ankle",), "r_foot": ("right_ankle",), "torso": (),
}


def _part_bits_to_joints() -> tuple[np.ndarray, np.ndarray]:
    """(14, 15) bool: contract joints in each part; joints whose motion each part drives."""
    own = np.zeros((len(PARTS), len(CONTRACT_NAMES)), bool)
    moved = np.zeros_like(own)
    for j, name in enumerate(CONTRACT_NAMES):
        own[PARTS.index(JOINT_PART[name]), j] = True
    for p, part in enumerate(PARTS):
        for name in _PART_MOVES[part]:
            moved[p, CONTRACT_NAMES.index(name)] = True
    return own, moved


_OWN, _MOVED = _part_bits_to_joints()

#: Largest say, metres, of the chosen pose's own lowest point before/behind its root in the
#: depth estimate, beyond the tree's typical one at the tracked heading
#: (:func:`typical_contact`, ``CONTACT_HEADINGS`` headings), for a subject who walks or
#: does not stand (a stride, a crouch); a subject standing (:meth:`Tracker._standing`) has
#: the typical one: which pose a silhouette shows tells little of where the toes are
#: before the pelvis, and given that say the scripted standing scenes read 4-11 cm near.
CONTACT_DEPTH_M = 0.06
CONTACT_HEADINGS = 16
#: :func:`typical_contact`'s poses: both ankles at most ``CONTACT_FEET_DOWN_M`` over the
#: floor, the root at ``CONTACT_UPRIGHT`` of the body's standing root height or more; a
#: heading with fewer than ``CONTACT_MIN_POSES`` of them keeps the standing body's.
CONTACT_FEET_DOWN_M = 0.15
CONTACT_UPRIGHT = 0.95
CONTACT_MIN_POSES = 50
#: Usable frames over which the subject's size factor is measured before it is frozen.
SCALE_FRAMES = 15
#: Frames with a hand above the head (:func:`head_on_top`) do not count for the size,
#: unless no other frame came in this many.
SCALE_WAIT_FRAMES = 90
#: Once frozen, the size follows a subject who stood up: where SIZE_RISE_FRAMES frames in
#: a row had their planted feet dropped for a head on top that the size put nearer, and
#: their median height stands SIZE_RISE_RATIO times the frozen one or more, those frames
#: are the size (a start crouching or bent over).
SIZE_RISE_FRAMES = 30
SIZE_RISE_RATIO = 1.05
HEAD_DEPTH_M = 0.12
#: Nearest camera depth of the subject's ground point, metres (the body stays in front of the camera).
MIN_DEPTH_M = 1.0
#: A silhouette no pose fits closer than this (bottom-level distance) shows no person: a
#: background that is not the video's, a moved camera or a light switched on make most of
#: the picture foreground (0.93 for a wrong background). The bench's worst tracked frame, a
#: runner half in the picture, scores 0.42.
MAX_FIT_DISTANCE = 0.6
#: Arrays of the tracker larger than this are constant tables, not per-frame state.
STATE_MAX_SIZE = 64
HAND_SPAN_M = 0.14
#: Height of a hand raised over the head, as a fraction of the standing height (a fresh
#: track with the feet out of the picture ranges on it where the top is not a head).
RAISED_HAND_REACH = 1.2
#: The highest a subject standing on the ground reaches, as a fraction of the standing
#: height (hands raised over the head, with a margin for the size's error).
TALLEST_REACH = 1.5
HEAD_OFFSET_M = 0.12
#: The held depth is a robust straight line (:func:`local_depth`) through the depth readings
#: of the last DEPTH_WINDOW_S seconds, time-weighted with that standard deviation, where at
#: least half of its frames have one; else, and on the size's reading, the reading's weight
#: against the held depth, nearer and further than it (a lost foot reads far), per frame at
#: MOTION_SIGMA_FPS (:func:`per_frame_gain`).
DEPTH_WINDOW_S = 0.5
DEPTH_SMOOTHING = 0.4
DEPTH_SMOOTHING_AWAY = 0.15
#: Fastest a subject's ground point may move in depth, metres per second: a person running
#: (walking pace left a run towards the camera 0.4 m behind), or walking where only the
#: silhouette's size tells the depth (a weak reading, taken around the held depth).
MAX_SPEED_M_S = 5.0
MAX_SIZED_SPEED_M_S = 2.5
#: Depth readings RELOCK_FRAMES frames (0.5 s at 30 fps; 5 followed a background model that lost
#: the feet of a subject walking away) in a row at least RELOCK_RATIO times the held depth
#: (or at most its inverse) and within RELOCK_SPREAD (log) of each other replace it.
RELOCK_RATIO = 1.25
RELOCK_FRAMES = 15
RELOCK_SPREAD = 0.1
#: A track that starts on a silhouette at the picture's left or right edge (a person
#: entering, whose lowest pixel need be no foot) takes each depth reading as it is while
#: the silhouette stays there and for ENTERING_FRAMES frames after.
ENTERING_FRAMES = 5
#: Depth from the top row: the top pixel's ray must climb at least this slope and the
#: top point lie this far above or below the camera to tell distance.
TOP_MIN_SLOPE = 0.03
TOP_MIN_RISE_M = 0.15
#: With the feet out of the picture, the top is ranged on only where it lies this far above
#: or below the camera: nearer its height, a 5 cm error in the top's height (the subject's
#: size unmeasured, a pose off) moves the depth by over 10%, and the size tells better.
TOP_RANGE_RISE_M = 0.5
#: Only a pose whose wrists are this far below the head centre has the head on top.
HANDS_BELOW_HEAD_M = 0.1
#: Depth readings from the feet and from the top agree within this many metres.
DEPTH_AGREEMENT_M = 0.25
#: How far the pose's top point may lie from the subject's top, metres (hair, a lean the
#: silhouette does not show): the top's depth reading is good to this over its height
#: above the camera, times the depth. Feet read further than the top by more than that
#: (and ``DEPTH_AGREEMENT_M``) may have been lost (:meth:`Tracker.ground_position`).
TOP_HEIGHT_SD_M = 0.05
#: A lowest pixel within this many pixels of the row where legs were lost in the last
#: LOST_ROW_FRAMES frames or more in a row is no foot either, where there is no top to
#: check it against (a desk's edge stays put while a hand goes up).
LOST_ROW_PX = 2.0
LOST_ROW_FRAMES = 10
#: The model's standing height is gauged at the canonical place, else up to this far beyond
#: it in these steps, metres (:meth:`Tracker._standing_model_height`).
MODEL_GAUGE_REACH_M = 2.0
MODEL_GAUGE_STEP_M = 0.25
#: A subject whose silhouette runs out of the picture's bottom stands at most this much
#: further than the floor seen at its lowest pixel, m (a leg or a hand reaching forward).
BOTTOM_REACH_M = 0.5
#: Height of the tallest subject, metres (see :meth:`Tracker.ground_position`).
TALLEST_SUBJECT_M = 2.0
#: Body parts the refinement swaps, by the joints whose angles move them (the spine carries
#: the arms and head); a swap must lower the silhouette distance by this fraction.
LIMBS: dict[str, tuple[str, ...]] = {
    "left arm": ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand"),
    "right arm": ("RightShoulder", "RightArm", "RightForeArm", "RightHand"),
    "left leg": ("LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"),
    "right leg": ("RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"),
    "spine": ("LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head"),
}
LIMB_CHANNELS: tuple[np.ndarray, ...] = tuple(
    np.concatenate([np.arange(POSE_DIM)[angle_slice(j)] for j in joints]) for joints in LIMBS.values())
LIMB_GAIN = 0.03
#: A donor's part must differ from the chosen pose's by this much in some angle, radians.
LIMB_MIN_CHANGE = math.radians(5.0)
#: A subject stands (:meth:`Tracker._standing`) where the root is this share of a standing
#: subject's hip height or more above the ground ...
STANDING_MIN_HIP = 0.8
#: ... and it has not moved over the ground faster than this over the last window (a
#: walker's legs stride, as the body's do).
STANDING_MAX_SPEED_M_S = 0.3
STANDING_WINDOW_S = 0.5
#: :meth:`Tracker._upright_in_depth`: the body's segments (from the joint that turns them to
#: their end) whose lean along the line of sight a front view of a standing subject cannot see.
UPRIGHT_SEGMENTS: tuple[tuple[str, str], ...] = (
    ("LowerBack", "Neck"), ("Neck", "HeadTop"), ("LeftUpLeg", "LeftLeg"), ("RightUpLeg", "RightLeg"),
    ("LeftLeg", "LeftFoot"), ("RightLeg", "RightFoot"))
#: A lean along the line of sight of more than this share of the segment's length (49
#: degrees) foreshortens it in the silhouette and is kept as it is.
UPRIGHT_MAX_LEAN = 0.75
#: Level (0 = 80x60: coarse enough to see a limb's placement, not its outline's noise) at
#: which limb swaps are rendered and compared.
LIMB_LEVEL = 0
#: Arm postures the tree's near nodes lack (an arm pointing sideways where the database only
#: has walks and dances at that heading): the database's distinct arm postures, elbow and
#: wrist from the clavicle's root on cells of ARM_LIBRARY_CELL_M, grouped on cells of
#: ARM_GROUP_CELL_M. They are tried when the refined pose leaves ARM_RESCUE_PX level-0 pixels
#: of the silhouette unexplained or explains as many that are not there (each at least
#: ARM_RESCUE_DIST_PX from the other), the arm whose shoulder is nearer those pixels first:
#: group representatives, then the members of the ARM_GROUPS_TRIED best groups; a library
#: arm must lower the distance by ARM_LIBRARY_GAIN.
ARM_LIBRARY_CELL_M = 0.15
ARM_GROUP_CELL_M = 0.35
ARM_GROUPS_TRIED = 3
ARM_RESCUE_PX = 20
ARM_RESCUE_DIST_PX = 2.0
ARM_LIBRARY_GAIN = 0.1
#: The tree holds each pose at two headings only (:mod:`treemocap.mocap`), so the chosen one
#: may come turned from the subject's while its parts fit: where the refined pose's distance
#: at LIMB_LEVEL stays over HEADING_RETRY_DISTANCE, the refinement is repeated on the tree
#: pose turned about the vertical by each of HEADING_RETRY_DEG, and a turned result that
#: lowers the distance by HEADING_RETRY_GAIN is taken.
HEADING_RETRY_DISTANCE = 0.08
HEADING_RETRY_DEG = (-30.0, -15.0, 15.0, 30.0)
HEADING_RETRY_GAIN = 0.05
#: A cast shadow on the floor reaches at most this far behind the subject's ground point, m;
#: unsure pixels (:meth:`Tracker.process_mask`) over nearer floor are taken as background.
SHADOW_REACH_M = 1.0
#: Girth (:meth:`Tracker._measure_girth`): the silhouette's outline lies on average this many
#: canonical 320x240 pixels outside the chosen pose's, the median over the first GIRTH_FRAMES
#: frames that show the whole subject (then fixed, as the size is); the observed silhouette is
#: thinned (or widened) sideways by the whole pixels it exceeds GIRTH_MARGIN_PX by, at most
#: GIRTH_MAX_PX. The margin: unclothed bodies of other sizes than the model's read -0.7 to
#: +1.3 px on 26 dev and bench scenes (a pose the tree lacks reads wider too), and thinning
#: those by 1 px changed nothing on average.
GIRTH_FRAMES = 30
GIRTH_MAX_PX = 4
GIRTH_MARGIN_PX = 0.25
#: The narrowest a run is thinned to (:func:`sideways`), pixels.
SIDEWAYS_MIN_PX = 3
_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
_SHOULDERS = [CONTRACT_NAMES.index("left_shoulder"), CONTRACT_NAMES.index("right_shoulder")]
#: Depth from size (feet cut off): factors of the last depth tried, the posterior's poses
#: scored, and the offset search radius (middle-level pixels).
SIZE_FACTORS = np.array([0.86, 0.93, 1.0, 1.07, 1.15])
SIZE_NODES = 16
SIZE_OFFSET_RADIUS = 2
#: A reading from a top that may be no head (:meth:`Tracker._doubtful_top`) stands only
#: within this factor of the size's (a subject bent over a ball 1.3 m before a webcam read
#: 6.8 m away on a fresh track; one entering at the picture's side 2 m away read 3.6 m from
#: a shoulder).
TOP_SIZE_AGREEMENT = 1.5
#: Depth from size on a fresh track: camera depths tried, metres (a person stands 1 to 8 m
#: from a webcam), against the top-level poses turned at most FRESH_YAW from the camera.
FRESH_DEPTHS_M = np.geomspace(MIN_DEPTH_M, 8.0, 12)
FRESH_YAW = math.radians(45.0)
#: Front/back choice: a body and its twin closer than FACING_SPLIT (seen nearly side on)
#: are not told apart; otherwise the twin must face the predicted front by FACING_MARGIN
#: more closely to be reported. The predicted front follows each reported one by
#: FACING_GAIN and turns at a rate smoothed by TURN_GAIN (both per frame at MOTION_SIGMA_FPS:
#: :func:`per_frame_gain`), never faster than MAX_TURN_RAD_S.
FACING_SPLIT = math.radians(60.0)
FACING_MARGIN = math.radians(10.0)
#: A subject whose root moved faster than WALK_FACING_SPEED_M_S over each half of the last
#: WALK_FACING_WINDOW_S, the halves' directions within WALK_FACING_AGREE (the depth's
#: jitter moves a subject standing by 0.2 m, not on and on), walks forwards: the predicted
#: front is the direction of the motion (a walk away from the camera shows a back that the
#: silhouette tells from a front no better than chance), where the body or its twin faces
#: within WALK_FACING_AGREE of it (a side step does not). The window is short enough to
#: take a walk entering the picture early on and long enough not to take a dance step's travel.
WALK_FACING_SPEED_M_S = 0.5
WALK_FACING_WINDOW_S = 0.7
WALK_FACING_AGREE = math.radians(45.0)
#: A walk turns the predicted front by more than a right angle only at WALK_TURN_SPEED_M_S
#: or more over each half: a dance's step backwards, with the depth's jitter along the line
#: of sight, passes for a slower walk (the dance clip 05_03's 0.2-0.9 m/s), a walk does not
#: (0.9-1.6 m/s in the clips).
WALK_TURN_SPEED_M_S = 0.8
FACING_GAIN = 0.5
TURN_GAIN = 0.15
MAX_TURN_RAD_S = math.radians(180.0)


#: Output smoothing (:class:`PoseSmoother`): the speeds' own cutoff, Hz; the lever arm, m, that
#: turns a rotation's rate into a speed for the cutoff's rise, and the root speed's weight in it
#: (the root's depth is smoothed already); larger steps than the next two are jumps, taken a
#: frame late if they last; for its first SMOOTH_WARMUP_S a fresh stream passes unchanged.
SMOOTH_DERIVATIVE_HZ = 1.0
SMOOTH_LEVER_M = 0.5
SMOOTH_ROOT_GAIN = 10.0
SMOOTH_WARMUP_S = 0.3
SMOOTH_RESET_RAD = math.radians(90.0)
SMOOTH_RESET_M = 0.5
#: :class:`LagSmoother`'s depth fit (:func:`local_depth`): the share of a window's frames
#: that must have a depth reading; the standard deviation of its time weights, in lags; the
#: Huber threshold in robust standard deviations, and the factor on a residual further away
#: (a lost foot reads far); the least noise assumed (m); and the reweighting rounds.
DEPTH_FIT_MIN_SHARE = 0.5
DEPTH_FIT_SIGMA = 1.0
DEPTH_FIT_HUBER = 2.0
DEPTH_FIT_FAR = 3.0
DEPTH_FIT_NOISE_M = 0.03
DEPTH_FIT_ITERATIONS = 4


def occluded_mask(bits: int) -> tuple[np.ndarray, np.ndarray]:
    """Occluded contract joints from a part bitmask: (joints in hidden parts, joints to inflate)."""
    hidden = np.array([(bits >> p) & 1 for p in range(len(PARTS))], bool)
    return _OWN[hidden].any(axis=0), (_MOVED[hidden].any(axis=0) | _OWN[hidden].any(axis=0))


@dataclass(frozen=True)
class TrackerConfig:
    """Tracking options.

    Attributes
    ----------
    distance : str
        Silhouette distance: "nwxor", "wxor" or "xor".
    dynamics : str
        "occlusion" (eq. 9 with ``filter.occlusion_factor``) or "plain" (DM1).
    filter : FilterConfig
    sigma_rel : float
        Likelihood width as a fraction of the frame's best distance at each level (the
        paper's experimentally set sigma, made independent of level and distance kind).
    offset_radius : (int, int, int)
        Offsets searched per node at each level, pixels of the level (top around 0, lower
        levels around twice the parent's best).
    adapt_scale : bool
        Measure the subject's size relative to the body model from silhouette heights over
        the first frames (:class:`HeightGauge`) and scale the warp and the reported joints
        by it (a model of another size still fits).
    adapt_girth : bool
        Measure how much wider the silhouette is than the model's over the first frames
        (loose clothes, a fuller body) and thin it sideways by that before matching
        (:meth:`Tracker._measure_girth`).
    refine_top : int
        Top-level nodes (best at zero offset) that get the top level's offset search.
    min_area : float
        Fewest foreground pixels, as a fraction of the 320x240 image, to count as a person.
    refine_limbs : int
        After the tree search, each limb (and the spine) of the chosen pose may take its
        angles from one of the ``refine_limbs`` nodes nearest the frame at the top and at
        the bottom level, where that explains the silhouette better (a raised arm and a
        stride the database never held together); 0 reports the tree's pose as it is.
    unsure_weight : float
        Weight, relative to sure background, of the frame's pixels the background model
        could not tell from the person (see :meth:`Tracker.process_mask`).
    smooth_hz : float
        Cutoff, Hz, of the low-pass over the reported pose of a subject at rest (the 1-euro
        filter of :class:`PoseSmoother`); 0 reports each frame's estimate as it is.
    smooth_beta : float
        How fast the cutoff rises with speed, Hz per m/s: fast motion is followed with
        little lag, jitter at rest is removed.
    frontal_bias : float
        Concentration of the uniform prior towards facing the camera (0 = uniform, the
        default: after the first frame a bias towards the front drags a subject turned
        20 degrees towards facing the camera, and its arms with it).
    initial_bias : float
        The same for the first frame of a track (people start facing the camera; the
        silhouette alone cannot tell front from back).
    depth_lean_kept : float
        Share of the chosen pose's lean towards or away from the camera (torso, head, thighs,
        shins) that is reported for a standing subject (:meth:`Tracker._upright_in_depth`);
        the rest is taken back to the standing pose's. 1 reports the tree's pose as it is.
    """

    distance: str = "nwxor"
    dynamics: str = "occlusion"
    filter: FilterConfig = field(default_factory=FilterConfig)
    sigma_rel: float = 0.2
    offset_radius: tuple[int, int, int] = (2, 1, 1)
    min_area: float = 0.004
    adapt_scale: bool = True
    adapt_girth: bool = True
    refine_top: int = 96
    refine_limbs: int = 12
    unsure_weight: float = DEFAULT_UNSURE_WEIGHT
    smooth_hz: float = 0.5
    smooth_beta: float = 0.25
    frontal_bias: float = 0.0
    initial_bias: float = 8.0
    depth_lean_kept: float = 0.5

    def __post_init__(self) -> None:
        if self.distance not in ("nwxor", "wxor", "xor"):
            raise ValueError(f"distance must be nwxor, wxor or xor, got {self.distance!r}")
        if self.dynamics not in ("occlusion", "plain"):
            raise ValueError(f"dynamics must be occlusion or plain, got {self.dynamics!r}")
        if not 0.0 <= self.depth_lean_kept <= 1.0:
            raise ValueError(f"depth_lean_kept must be in [0, 1], got {self.depth_lean_kept}")
        if not (self.smooth_hz >= 0.0 and self.smooth_beta >= 0.0):
            raise ValueError(f"smooth_hz and smooth_beta must be >= 0, got {self.smooth_hz}, {self.smooth_beta}")


def per_frame_gain(gain: float, dt: float) -> float:
    """The share of a step to take in a frame ``dt`` seconds long, for ``gain`` per frame at
    ``MOTION_SIGMA_FPS``: so a track follows its readings as fast in time at any frame rate
    (two frames at 60 fps take the share one frame at 30 fps does; one frame at 15 fps, that
    of two)."""
    return 1.0 - (1.0 - gain) ** (dt * MOTION_SIGMA_FPS)


def _descendants(joint: int) -> np.ndarray:
    """(30,) bool: ``joint`` and the joints below it in the skeleton."""
    out = np.zeros(len(PARENTS), bool)
    out[joint] = True
    for j in range(joint + 1, len(PARENTS)):  # parents come before their children
        out[j] = PARENTS[j] >= 0 and out[PARENTS[j]]
    return out


def _grid(r: int) -> np.ndarray:
    g = np.arange(-r, r + 1)
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2).astype(np.int64)


def _turn_about_y(angle: float) -> np.ndarray:
    """(3, 3) rotation about world +y by ``angle`` radians (+z turns towards +x)."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _shortest_turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) rotation turning direction ``a`` (3,) onto ``b`` (3,) about their common normal:
    scipy's ``Rotation.align_vectors`` for one pair, in scalar arithmetic at a tenth of its
    cost (a frame turns up to six segments). Directions within 25 degrees of opposite are
    turned by a half turn about a normal of ``a``, then onto ``b``."""
    ax, ay, az = (float(v) for v in a)
    bx, by, bz = (float(v) for v in b)
    na, nb = math.sqrt(ax * ax + ay * ay + az * az), math.sqrt(bx * bx + by * by + bz * bz)
    ax, ay, az, bx, by, bz = ax / na, ay / na, az / na, bx / nb, by / nb, bz / nb
    c = ax * bx + ay * by + az * bz
    if c < -0.9:
        n = np.cross([ax, ay, az], [1.0, 0.0, 0.0] if abs(ax) < 0.9 else [0.0, 1.0, 0.0])
        n /= np.linalg.norm(n)
        return _shortest_turn(np.array([-ax, -ay, -az]), np.array([bx, by, bz])) @ (2.0 * np.outer(n, n) - np.eye(3))
    kx, ky, kz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx  # sin(angle) times the axis
    f = 1.0 / (1.0 + c)  # (1 - cos) / sin^2
    return np.array([[c + f * kx * kx, f * kx * ky - kz, f * kx * kz + ky],
                     [f * kx * ky + kz, c + f * ky * ky, f * ky * kz - kx],
                     [f * kx * kz - ky, f * ky * kz + kx, c + f * kz * kz]])


def _forward_yaw(joints: np.ndarray) -> np.ndarray:
    """(N, 15, 3) joints -> (N,) heading of the body's front, radians (0 = facing +z)."""
    i = {n: k for k, n in enumerate(CONTRACT_NAMES)}
    left = (joints[:, i["left_hip"]] - joints[:, i["right_hip"]]
            + joints[:, i["left_shoulder"]] - joints[:, i["right_shoulder"]])
    # forward = left x up
    fx, fz = -left[:, 2], left[:, 0]
    return np.arctan2(fx, fz)


class _TreeView:
    """The tree as the filter sees it: per-level node features, children and spread."""

    def __init__(self, tree: PoseTree, frontal_bias: float, initial_bias: float) -> None:
        self.child_offsets = tuple(lv.child_offsets for lv in tree.levels)
        rel = tree.joints - np.array([tree.anchor[0], 0.0, tree.anchor[2]], np.float32)
        self.features = tuple(rel[lv.rep].reshape(len(lv), -1) for lv in tree.levels)
        spread = []
        for lv in range(3):
            if lv < 2:
                parent = tree.levels[lv + 1].parent
                child_f = self.features[lv + 1]
            else:
                parent = np.repeat(np.arange(len(tree.levels[2])), np.diff(tree.levels[2].child_offsets))
                child_f = rel[tree.leaf_poses].reshape(tree.n_poses, -1)
            d = (child_f - self.features[lv][parent]).reshape(-1, 15, 3)
            spread.append(float(np.sqrt((d ** 2).sum(-1).mean())))
        self.spread = tuple(spread)
        # each node's front relative to facing the camera, radians
        self.yaw = tuple(_forward_yaw(tree.joints[lv.rep]) - tree.facing_yaw for lv in tree.levels)
        self.bias = tuple(np.exp(frontal_bias * (np.cos(y) - 1.0)) for y in self.yaw)
        self.init_bias = tuple(np.exp(initial_bias * (np.cos(y) - 1.0)) for y in self.yaw)


@dataclass
class FrameResult:
    """The estimate for one frame (``joints_3d`` None when no person was found)."""

    frame: int
    time_s: float
    joints_3d: np.ndarray | None = None  # (15, 3) world metres
    joints_2d: np.ndarray | None = None  # (15, 2) input pixels
    root: np.ndarray | None = None  # (3,) world metres
    pose: np.ndarray | None = None  # (78,) pose vector in the world (model skeleton times scale)
    scale: float = 1.0  # subject size over the body model's
    occluded: list[str] = field(default_factory=list)
    node: int = -1
    distance: float = float("nan")
    spread_m: float = float("nan")
    unfit: bool = False  # a silhouette was seen but no pose fits it (:data:`MAX_FIT_DISTANCE`)
    image_shift: np.ndarray | None = None  # (2,) input pixels camera shake moved the picture by (undone)
    mask: np.ndarray | None = None  # (240, 320) bool observed silhouette
    ms: dict = field(default_factory=dict)
    # set with the pose by the tracker (the reading may stay None):
    depth_m: float | None = None  # camera depth of the ground point the root was placed at
    depth_reading_m: float | None = None  # the frame's own reading of it (None: none, or entering)
    depth_axis: np.ndarray | None = None  # (3,) world metres the root moves per metre of that depth
    walk_yaw: float | None = None  # yaw (about +y, 0 = +z) of a walk that set the front, radians


class Tracker:
    """Tracks one person through a sequence of silhouettes.

    Parameters
    ----------
    tree : PoseTree
    camera : Camera
        The input video's camera (any resolution; must be the tree's camera up to scale).
    config : TrackerConfig
    arm_libraries : list, optional
        :func:`arm_libraries_of` ``tree``, for trackers that share one tree (built if None).
    """

    def __init__(self, tree: PoseTree, camera: Camera, config: TrackerConfig = TrackerConfig(), *,
                 arm_libraries: list | None = None) -> None:
        self.tree = tree
        self.camera = camera
        # frames are tracked as the camera turned level sees them, as the tree was rendered
        self._level = LevelView(camera.scaled(*TRACK_RESOLUTION))
        self.cam = self._level.camera
        self.config = config
        self.view = _TreeView(tree, config.frontal_bias, config.initial_bias)
        self.filter = TreeFilter(self.view, config.filter)
        self.dist_config = DistanceConfig(kind=config.distance, unsure_weight=config.unsure_weight)
        r = config.offset_radius
        self.max_offset = int(r[0] * 4 + r[1] * 2 + r[2] + 2)
        self._anchor = np.asarray(tree.anchor, float)
        self._z0 = float(self.cam.world_to_camera(self._anchor)[2])
        self._g0 = self.cam.project(self._anchor)
        self._contact_offset = np.zeros(3)  # lowest point of the last pose relative to its root column
        self._contact_say = CONTACT_DEPTH_M  # how far it may move the depth from the typical one
        self._depth: float | None = None  # camera depth of the subject's ground point, m
        self._readings: dict[int, tuple[float, float]] = {}  # frame: clock time, depth reading (:meth:`_relock`)
        self._frame = 0
        self._entering = 0  # frames left of taking depth readings as they are (:data:`ENTERING_FRAMES`)
        self._reading: float | None = None  # the last call's depth reading (:meth:`ground_position`)
        # image row (bottom edge) below which the last frame's silhouette is taken as cut off
        # though the picture goes on: its lowest pixel is no foot (:meth:`ground_position`)
        self._cut_row: float | None = None
        # the last such row, and the frames in a row it lay there (when last counted)
        self._lost_row, self._lost_frames, self._lost_at = 0.0, 0, -1
        self._feet_at: np.ndarray | None = None  # lowest pixel (u, v) of the last feet a top agreed with
        self._foot = np.full(2, np.nan)  # the last frame's lowest pixel (u, v)
        self._ground_u = 0.0  # and its column of the ground point
        self._prev_depth: float | None = None
        self._last_time: float | None = None
        self._clock = 0.0  # the frames' time, each step clipped as ``_dt`` is: always advancing, s
        self._walk: list[tuple[float, float, float]] = []  # clock time, root x, z of the last frames
        self._dt = 1 / 30
        self._occluded_bits = 0
        box = runs_bbox(tree.levels[2].runs)
        self._node_tops = np.stack([box[:, 0], 0.5 * (box[:, 1] + box[:, 3])], axis=1)  # (N, 2) row, column
        self._girth_samples: list[float] = []  # outline offsets of the first whole frames, px
        self._girth_px = 0  # sideways thinning of the observed silhouette (< 0: widening), px
        self._girth_frame = -1  # the frame of the last reading
        self._top_height: float | None = None  # top of the last pose above the ground, m
        # poses whose top is the head (hands below it), which moves slowly enough to range on
        hj = tree.joints[:, :, 1]
        head, wrists = CONTRACT_NAMES.index("head"), [CONTRACT_NAMES.index(n) for n in ("left_wrist", "right_wrist")]
        self._head_on_top = hj[:, wrists].max(axis=1) < hj[:, head] - HANDS_BELOW_HEAD_M
        self._facing: float | None = None  # yaw of the reported body front, radians
        self._turn = 0.0  # its rate, radians per second
        self._frames_lost = 0
        self._log_scale = 0.0  # log of subject size / model size
        self._heights: list[float] = []  # standing heights of frames with the head on top
        self._seen_heights: list[float] = []  # of every measurable frame
        self._risen: list[float] = []  # heights of the last frames in a row with planted feet dropped
        self._feet_row: float | None = None  # image row of the feet when last read (see _measure_scale)
        self._body = get_body(tree.body_id)
        self._rest_pose = standing_pose(self._body.skeleton)  # (78,) at the origin, facing +z
        rest, rest_rot = forward_kinematics(self._body.skeleton, self._rest_pose[None])
        self._rest_rotations = rest_rot[0]  # (30, 3, 3) the standing pose's, facing +z
        self._rest_positions = rest[0]  # (30, 3) its joints, metres
        # (30,) bool per segment of UPRIGHT_SEGMENTS: the joints its turning joint moves
        self._upright_below = [_descendants(INDEX[a]) for a, _ in UPRIGHT_SEGMENTS]
        head_m = rest[0, INDEX["HeadTop"], 1] - rest[0, INDEX["Neck"], 1]
        self._head_rows = int(math.ceil(head_m * self.cam.fy / self._z0))  # canonical rows of head and neck
        self._grids = [_grid(r) for r in config.offset_radius]  # offsets searched per level
        self._size_grid = _grid(SIZE_OFFSET_RADIUS)
        fresh = (np.cos(self.view.yaw[0]) > math.cos(FRESH_YAW)) & self._head_on_top[tree.levels[0].rep]
        self._fresh_nodes = np.flatnonzero(fresh) if fresh.any() else np.arange(len(tree.levels[0]))
        self._smoother = PoseSmoother(config.smooth_hz, config.smooth_beta) if config.smooth_hz > 0 else None
        h, w = tree.levels[LIMB_LEVEL].runs.shape
        self._limb_cam = tree.camera.scaled(w, h)
        self._hidden_cam = tree.camera.scaled(*tree.levels[1].runs.shape[::-1])
        self._canonical_cam = tree.camera.scaled(*TRACK_RESOLUTION)
        moving = [_moves_with(self._body, joints[0]) for joints in LIMBS.values()]
        self._limb_meshes = [_submesh(self._body, m) for m in moving]
        # bit k: the triangles that stay when limb k moves (one render gives every limb's rest)
        self._rest_bits = _group_bits([~m for m in moving])
        self._arm_library = arm_libraries if arm_libraries is not None else arm_libraries_of(tree)
        self._view = _horizontal(self.cam.R[2])  # horizontal viewing direction
        # where the lowest pixel's ground point lies along it, from the root, for a body
        # standing at each heading (0 = facing the camera): toes, side or heels
        self._standing_contact = contact_by_heading(self._body, tree.camera)
        self._contact = typical_contact(tree, self._view, self._body.root_height_m, self._standing_contact)
        if config.adapt_scale:
            self._gauge = HeightGauge(camera)  # on level frames, as the tracker's
            self._model_height = self._standing_model_height()
        self._heading: float | None = None  # body front relative to facing the camera, radians
        self._hand_top = False  # set by :meth:`_feet_and_top`

    def _standing_model_height(self) -> float | None:
        """The body model's standing height as :class:`HeightGauge` reads it, metres: at the
        canonical place, else at the nearest place up to ``MODEL_GAUGE_REACH_M`` beyond it
        whose silhouette clears the picture's bottom (a camera 2.5 m from the origin shows
        the canonical subject's toes on its bottom row); None when there is none."""
        anchor, _ = canonical_anchor(self.cam)
        for step in np.arange(0.0, MODEL_GAUGE_REACH_M + 1e-9, MODEL_GAUGE_STEP_M):
            h = self._gauge(standing_silhouette(self._body, self.cam, ground=anchor + step * self._view),
                            toe_m=float(self._standing_contact[0]))
            if h is not None:
                return h
        return None

    # -- alignment ------------------------------------------------------------------
    def ground_position(self, mask: np.ndarray) -> tuple[np.ndarray, float] | None:
        """The subject's ground point ``G`` and the warp scale ``k`` (z / z0), or None.

        Depth comes from the lowest pixel (the body's lowest point on the ground) minus the
        lowest point's offset from the root: the tree's typical one at the tracked heading
        (:func:`typical_contact`), moved at most ``CONTACT_DEPTH_M`` towards the current pose
        estimate's where the subject does not stand still upright; where no feet are read,
        from the top pixel with the height of the pose's top point (:meth:`_top_depth`);
        which of them count is :meth:`_feet_and_top`'s. The top checks the feet but is not
        averaged with them: the database's poses stand lower than people (bent knees, a
        forward lean), so a pose's top reads a standing subject near. With no top to range
        on, :meth:`_size_depth` tells, over the whole range of depths on a fresh track. A
        silhouette that runs out of the picture's bottom reads no further than
        :meth:`_below_bottom`. The held depth follows the readings (:meth:`_held_depth`);
        when nothing can be read the last depth is kept. The lateral position is the
        silhouette's median column, which does not depend on the pose estimate, so a wrong
        estimate cannot drag the alignment away.
        """
        self._cut_row = None
        rows = np.flatnonzero(mask.any(axis=1))
        if rows.size == 0:
            return None
        foot = foot_pixels(mask[None])[0]
        self._foot = foot
        u_med = median_column(mask)
        from_feet, from_top = self._feet_and_top(mask, rows[0], foot, u_med)
        sized = from_feet is None and from_top is None
        if sized:
            # feet out of the picture (walking up to the camera, a close webcam) and no top
            # to range on (out of it too, a raised hand, or level with the camera): the
            # silhouette's size tells
            from_top = self._size_depth(mask, u_med, self._depth)
        elif from_feet is None and from_top is not None and self._doubtful_top(mask, rows[0]):
            # the top may be no head: the size (searched over every depth on a fresh track,
            # around the held one after) must not say otherwise
            size = self._size_depth(mask, u_med, self._depth)
            if size is not None and abs(math.log(from_top / size)) > math.log(TOP_SIZE_AGREEMENT):
                from_top, sized = size, True
        depth = from_top if from_feet is None else from_feet
        far = self._below_bottom(foot) if from_feet is None else math.inf
        if depth is not None and depth > far:
            # legs that run out of the picture's bottom stand nearer than the floor seen
            # there: a fresh track starts there, a held one takes no reading
            depth = far if self._depth is None else None
        self._reading = depth if depth is not None and MIN_DEPTH_M < depth < 50 else None
        self._ground_u = u_med
        depth = self._held_depth(self._reading, sized)
        if depth is None:
            return None
        G = self._ground_at(depth, u_med)
        if G is None:
            return None
        self._depth = float(self.cam.world_to_camera(G)[2])
        return G, self._depth / self._z0

    def _feet_and_top(self, mask: np.ndarray, top_row: int, foot: np.ndarray,
                      u_med: float) -> tuple[float | None, float | None]:
        """The depth readings (camera depth, metres, or None) from the feet and from the top.

        Where the feet read further than the top by more than ``DEPTH_AGREEMENT_M`` and than
        ``TOP_HEIGHT_SD_M`` makes of the top's reading, and the silhouette's size
        (:meth:`_size_depth`, scored above the lowest pixel) sides with the top, the lowest
        pixel ``foot`` (u, v) is taken for no foot (legs the background model lost, or a
        desk before them): the feet are not read and ``_cut_row`` is set, so the rows below
        it are not scored (:meth:`_below_picture`). On a fresh track, whose size is unknown,
        the feet are checked so against the head of a ``TALLEST_SUBJECT_M`` subject; with no
        top to check them against, a lowest pixel where legs were lost ``LOST_ROW_FRAMES``
        frames in a row is no foot either. A lowest pixel within ``LOST_ROW_PX`` rows of feet
        that a top agreed with, read in every frame since, is read as the feet whatever
        the top reads. Where the feet are out of the picture, the top is
        ranged on only if it looks like a head (:func:`head_on_top`) and lies
        ``TOP_RANGE_RISE_M`` or more above or below the camera; on a fresh track, at the
        height of the subject standing upright (``RAISED_HAND_REACH`` of it for a raised
        hand).
        """
        self._hand_top = False  # whether a fresh track's top reading takes the top for a raised hand
        # how far the lowest point lies before or behind the root is what silhouettes tell
        # worst (the toes' place seen from the front): the typical one at the tracked
        # heading, moved at most ``_contact_say`` towards the pose's; the pose's own across
        # the line of sight
        view = self._view
        along = float(self._contact_offset @ view)
        typical = self._typical_contact()
        say = self._contact_say
        offset = self._contact_offset + (np.clip(along, typical - say, typical + say) - along) * view
        at_side = self._level.at_side(mask)
        from_feet = None
        if self._above_bottom(foot):
            g = self.cam.ground_point(foot)
            if np.all(np.isfinite(g)) and self._could_stand_at(g, top_row):
                from_feet = float(self.cam.world_to_camera(g - offset)[2])
            elif not at_side:
                self._cut_row = float(foot[1])  # legs lost, not beyond the picture's side
        top = self._top_height
        fresh_check = False
        if from_feet is None:
            # with no feet to check it against, range on the top only where the silhouette's
            # top looks like a head too (the pose may not have followed a hand raised over it)
            head = head_on_top(mask, (self._z0 if self._depth is None else self._depth) / self.cam.fx)
            if self._depth is None:  # a fresh track: the subject standing upright, or a hand raised over the head
                top = self._standing_height * (1.0 if head else RAISED_HAND_REACH)
                self._hand_top = not head
            elif not head:
                top = None
            if top is not None and abs(top - self.cam.center[1]) < TOP_RANGE_RISE_M:
                top = None  # a camera near head height: the top's height error swamps its depth
        elif (self._depth is None and top is None or not self._size_settled) and not at_side \
                and head_on_top(mask, (self._z0 if self._depth is None else self._depth) / self.cam.fx):
            # a fresh track, or the size still being measured (a first frame of a subject
            # rising from a crouch reads short), the subject all in the picture's width:
            # the feet are checked against the head of the tallest subject (only legs lost
            # read further than that), not against a top the size is not yet known for
            top, fresh_check = TALLEST_SUBJECT_M, True
        from_top = self._top_depth(mask, top_row, top) if top_row > 1 and top is not None else None
        # a lowest pixel within LOST_ROW_PX rows of feet a head on top agreed with, read in
        # every frame since, is the feet still, whatever the top reads: they stay put when a
        # hand goes up over the head faster than the pose follows (the top reads near); legs
        # the background model loses move it up, a side step only across
        stayed = from_feet is not None and self._feet_at is not None \
            and abs(foot[1] - self._feet_at[1]) <= LOST_ROW_PX
        apart = from_feet is not None and from_top is not None and from_feet - from_top > max(
            DEPTH_AGREEMENT_M, from_top * TOP_HEIGHT_SD_M / abs(top - self.cam.center[1]))
        if from_top is not None and from_feet is not None and not apart and not fresh_check:
            self._feet_at = foot.copy()
        if apart and not stayed:
            # the feet read further than the top, by more than the top's height error
            # makes of it: a hand raised over the head (the top reads near), or legs the
            # background model lost (the lowest pixel is no foot and reads far); the
            # silhouette's size tells which
            self._cut_row = float(foot[1])  # legs or not, what lies below them is not scored
            sized_at = self._size_depth(mask, u_med, self._depth)
            if sized_at is not None and abs(math.log(from_top / sized_at)) < abs(math.log(from_feet / sized_at)):
                from_feet = None
                if fresh_check:  # the pose's top where it has one (a held track)
                    from_top = self._top_depth(mask, top_row, self._standing_height if self._top_height is None
                                               else self._top_height)
            else:
                self._cut_row = None
        elif from_feet is not None and from_top is None and self._lost_frames >= LOST_ROW_FRAMES \
                and abs(foot[1] - self._lost_row) <= LOST_ROW_PX:
            # no top to check the feet against (a hand raised over the head), but the lowest
            # pixel lies where legs were lost frame after frame: still no foot (a desk's edge)
            from_feet = None
            self._cut_row = float(foot[1])
        if from_feet is None:
            self._feet_at = None
        if from_feet is not None:
            self._lost_frames = 0
            self._feet_row = float(foot[1])
            if fresh_check:
                from_top = None  # the tallest subject's top was a check, no reading
        elif self._cut_row is not None and self._lost_at != self._frame:
            near = self._lost_frames > 0 and abs(self._cut_row - self._lost_row) <= LOST_ROW_PX
            self._lost_frames = self._lost_frames + 1 if near else 1
            self._lost_row, self._lost_at = self._cut_row, self._frame
        return from_feet, from_top

    def _above_bottom(self, foot: np.ndarray) -> bool:
        """Whether lowest pixel ``foot`` (u, v, NaN for none) lies above the picture's bottom
        row: a silhouette that ends there is in the picture."""
        return bool(np.all(np.isfinite(foot)) and self._level.rows_below(*foot) > 0.0)

    def _below_bottom(self, foot: np.ndarray) -> float:
        """Farthest camera depth, metres, of a subject whose lowest pixel ``foot`` (u, v) lies
        on the picture's bottom edge: the floor seen there plus ``BOTTOM_REACH_M`` (inf when
        it lies above the edge, or the floor is not seen there).

        What runs out of the bottom stands above the floor, so nearer than the floor seen
        at that pixel; a subject's top alone, ranged with an adult's height on a fresh
        track, read a child 2.5 m away with the feet just out of the picture at 18 m.
        """
        g = self.cam.ground_point(foot)
        if self._above_bottom(foot) or not np.all(np.isfinite(g)):
            return math.inf
        return float(self.cam.world_to_camera(g)[2]) + BOTTOM_REACH_M

    def _doubtful_top(self, mask: np.ndarray, top_row: int) -> bool:
        """Whether the top that level ``mask`` was ranged on may be no head: on a fresh track,
        a top taken for a raised hand over a body the picture shows across (cut by its side,
        the body has no size to tell); later, a top whose first ``HEAD_DEPTH_M`` runs into
        the picture's side (a shoulder of a subject entering close, the head beyond it)."""
        if not self._level.at_side(mask):
            return self._hand_top
        if self._depth is None:
            return False
        top = mask.copy()
        top[top_row + max(1, int(round(HEAD_DEPTH_M * self.cam.fx / self._depth))):] = False
        return self._level.at_side(top)

    def _held_depth(self, reading: float | None, sized: bool) -> float | None:
        """The subject's camera depth, metres, after this frame's ``reading`` (None: keep the held one).

        ``sized``: the reading came from the silhouette's size alone.
        """
        if reading is None:
            return self._depth
        if self._relock(reading) or self._entering > 0 or self._depth is None:
            return reading  # the held depth is wrong, or comes from a person entering: take the reading
        # The recent readings' line follows a subject walking towards or away without lag,
        # and a foot lost by the background model, which moves the lowest pixel up and reads
        # far, does not bend it; the size's reading is taken around the held depth and would
        # follow it, so it is only smoothed in. No reading moves the subject faster than a
        # person runs.
        since = self._window_start
        recent = np.array([tz for tz in self._readings.values() if tz[0] > since])
        if not sized and 2 * len(recent) * self._dt >= DEPTH_WINDOW_S:
            t = recent[:, 0] - self._clock
            target = local_depth(t, recent[:, 1], np.exp(-0.5 * (t / DEPTH_WINDOW_S) ** 2))
        else:
            rate = per_frame_gain(DEPTH_SMOOTHING if reading < self._depth else DEPTH_SMOOTHING_AWAY, self._dt)
            target = self._depth + rate * (reading - self._depth)
        limit = (MAX_SIZED_SPEED_M_S if sized else MAX_SPEED_M_S) * self._dt
        return self._depth + float(np.clip(target - self._depth, -limit, limit))

    @property
    def _standing_height(self) -> float:
        """The subject's standing height, metres: the body model's at the subject's scale."""
        return math.exp(self._log_scale) * self._body.height_m

    def _could_stand_at(self, ground: np.ndarray, top: int) -> bool:
        """Whether a subject standing on ``ground`` (the lowest pixel's ground point) could
        reach up to silhouette row ``top``: ``TALLEST_REACH`` of the body's height at the
        subject's scale.

        A silhouette that runs higher has no foot at its lowest pixel: a slice of a person
        near the camera and mostly beyond the picture's side, whose lowest pixel is a hip or
        a hand, reads as standing 10 m away.
        """
        reach = TALLEST_REACH * self._standing_height
        v = self.cam.project(ground + np.array([0.0, reach, 0.0]))[1]
        return not np.isfinite(v) or top >= v

    @property
    def _window_start(self) -> float:
        """Clock time after which a reading lies within the held depth's ``DEPTH_WINDOW_S``."""
        return self._clock - DEPTH_WINDOW_S + 1e-9  # the margin: times summed from clipped steps

    def _relock(self, reading: float) -> bool:
        """Whether ``reading`` and the readings of the ``RELOCK_FRAMES - 1`` frames before it
        all lie ``RELOCK_RATIO`` or more off the held depth, on one side, and within
        ``RELOCK_SPREAD`` of their median: a lock on a wrong depth, not motion.

        The held depth moves at most at ``MAX_SPEED_M_S``; a track started on a wrong depth
        (a person entering at the picture's side, whose lowest pixel is no foot, beyond
        what ``ENTERING_FRAMES`` covers) would otherwise stay metres off for seconds.
        Called more than once for a frame, the last reading counts.
        """
        frame = self._frame
        seen = self._readings  # kept for the held depth's line too (DEPTH_WINDOW_S)
        seen[frame] = (self._clock, reading)
        since = self._window_start
        for f in [f for f, (t, _) in seen.items() if f <= frame - RELOCK_FRAMES and t <= since]:
            del seen[f]
        run = [z for f, (_, z) in seen.items() if f > frame - RELOCK_FRAMES]
        if self._depth is None or len(run) < RELOCK_FRAMES:
            return False
        r = np.log(np.array(run) / self._depth)
        off = math.log(RELOCK_RATIO)
        return bool(((r > off).all() or (r < -off).all()) and np.abs(r - np.median(r)).max() <= RELOCK_SPREAD)

    def _typical_contact(self) -> float:
        """:func:`typical_contact` at the tracked heading (facing the camera on a fresh track)."""
        table = self._contact
        x = (0.0 if self._heading is None else self._heading) / (2 * math.pi) * table.size % table.size
        i = int(x)
        f = x - i
        return float((1.0 - f) * table[i] + f * table[(i + 1) % table.size])

    def _ground_at(self, depth: float, u: float) -> np.ndarray | None:
        """(3,) ground point at camera depth ``depth`` seen in image column ``u``, or None."""
        x = (u - self.cam.cx) * depth / self.cam.fx
        r, t = self.cam.R[:, 1], self.cam.t
        if abs(r[1]) < 1e-6:
            return None
        y = t[1] - (r[0] * (x - t[0]) + r[2] * (depth - t[2])) / r[1]
        G = self.cam.R.T @ (np.array([x, y, depth]) - t)
        G[1] = 0.0
        return G

    def _size_depth(self, mask: np.ndarray, u_med: float, depth: float | None = None) -> float | None:
        """Camera depth at which the silhouette's size fits the poses best, or None.

        The frame is warped into the canonical placement at depths around ``depth`` (the
        last one: ``SIZE_FACTORS`` of it, scored at the middle level against the posterior's
        best poses) or, on a fresh track, over the whole range a person stands at
        (``FRESH_DEPTHS_M``, scored at the top level against every top-level pose facing
        the camera), with a small offset search and per pixel of the warped silhouette (a
        nearer depth shrinks it, and with it the cost of a part the poses do not explain,
        such as a waving hand); a parabola through the best score and its neighbours gives
        the depth.
        """
        tree = self.tree
        if depth is not None:
            if self.filter.nodes.size == 0:
                return None
            nodes = self.filter.nodes[np.argsort(-self.filter.log_w, kind="stable")[:SIZE_NODES]]
            level, nodes, depths = 1, np.unique(tree.levels[2].parent[nodes]), depth * SIZE_FACTORS
        else:
            level, nodes, depths = 0, self._fresh_nodes, FRESH_DEPTHS_M
        scale = self.size_factor
        grid = self._size_grid
        places = []
        for z in depths:
            G = self._ground_at(float(z), u_med)
            if G is None:
                return None
            places.append((G, float(self.cam.world_to_camera(G)[2]) / self._z0 / scale))
        # every depth is scored on the same rows: those above the picture's bottom edge at
        # all of them (a nearer depth sees less of the canonical image, which would
        # otherwise cost less)
        below = [b for b in (self._below_picture(mask, G, k) for G, k in places) if b is not None]
        below = np.logical_or.reduce(below) if below else None
        scores = []
        for G, k in places:
            canon = sideways(self.canonical_mask(mask, G, k), self._girth_px, keep_top=self._head_rows)
            if below is not None:
                canon &= ~below
            lw = level_weights(pyramid(canon)[level], config=self.dist_config, max_offset=SIZE_OFFSET_RADIUS + 1,
                               outside=None if below is None else pyramid(below)[level])
            d = float(distances(lw, None, tree.levels[level].runs, indices=nodes, offsets=grid).min())
            scores.append(d / max(float(lw.mask.mean()), 1e-6))
        scores = np.log(np.maximum(scores, 1e-9))
        logz = np.log(depths)
        i = int(np.argmin(scores))
        best = logz[i]
        if 0 < i < len(depths) - 1:
            a, b, c = scores[i - 1:i + 2]
            curve = a - 2 * b + c
            if curve > 1e-9:
                best += 0.5 * (a - c) / curve * (logz[i + 1] - logz[i])
        return math.exp(best)

    def _top_depth(self, mask: np.ndarray, top: int, height: float) -> float | None:
        """Camera depth of the subject's ground point from the silhouette's top row, or None.

        The top pixel's ray reaches ``height`` (metres above the ground: the last pose's top
        point, scaled to the subject) at the subject's distance; None where the ray meets
        that height too obliquely to tell distance (a top near the camera's height).
        """
        ut = float(np.flatnonzero(mask[top]).mean())
        d = self.cam.pixel_ray(np.array([ut, top - 0.5]))
        c = self.cam.center
        dh = float(np.hypot(d[0], d[2]))
        rise = height - c[1]
        if d[1] * rise <= 0 or abs(d[1]) < TOP_MIN_SLOPE * dh or abs(rise) < TOP_MIN_RISE_M:
            return None
        dist = rise * dh / d[1]
        g = c + d * (dist / dh)
        g[1] = 0.0
        depth = float(self.cam.world_to_camera(g)[2])
        return depth if MIN_DEPTH_M < depth < 50 else None

    def _node_top_height(self, node: int, off: np.ndarray) -> float:
        """Height above the ground, metres, of the top of level-2 ``node`` seen at offset ``off``.

        The canonical top pixel's ray met with the vertical plane through the anchor that
        faces the camera (the model's own size; times the subject's scale for the subject).
        """
        top, u = self._node_tops[node]
        d = self.cam.pixel_ray(np.array([u + off[0], top + off[1] - 0.5]))
        c = self.cam.center
        n = _horizontal(c - self._anchor)
        s = ((self._anchor - c) @ n) / (d @ n)
        return float((c + s * d)[1])

    def _above_shadows(self, unsure: np.ndarray, G: np.ndarray) -> np.ndarray:
        """``unsure`` (240, 320) without the rows that show the floor within ``SHADOW_REACH_M`` of ground point ``G``.

        The subject's own floor shadow lies there; above, the floor behind the subject is too
        far for it, and an unsure pixel is more likely a dark part of the person.
        """
        reach = G + SHADOW_REACH_M * self._view
        v = self.cam.project(reach)[1]
        if not np.isfinite(v) or self.cam.world_to_camera(reach)[2] <= 0:
            return unsure
        out = unsure.copy()
        out[max(int(math.floor(v)), 0):] = False
        return out

    def canonical_mask(self, mask: np.ndarray, G: np.ndarray, k: float) -> np.ndarray:
        """Warp an observed (240, 320) mask into the canonical placement."""
        M = np.array([[k, 0.0, 0.0], [0.0, k, 0.0]])
        M[:, 2] = self._g0 - k * self.cam.project(G)
        out = cv2.warpAffine(mask.astype(np.uint8) * 255, M, TRACK_RESOLUTION, flags=cv2.INTER_LINEAR,
                             borderValue=0)
        return out > 127

    def _below_picture(self, mask: np.ndarray, G: np.ndarray, k: float) -> np.ndarray | None:
        """(240, 320) bool: the canonical rows that :meth:`canonical_mask` fills from below the
        input image's bottom edge, where observed ``mask`` runs off it, or from below the
        row where the frame's silhouette was taken as cut off (:meth:`ground_position`);
        else None.

        Every pose has its legs there, so they may cost nothing. Beyond the other edges only
        some poses have a part (a raised or outstretched arm): making those free would favour
        them, and they are charged as background.
        """
        n = TRACK_RESOLUTION[1]
        if self._cut_row is not None:
            end = self._cut_row
        elif self._level.at_bottom(mask):
            end = self._level.bottom_edge(mask)
        else:
            return None
        # canonical row y shows image row (y - t) / k
        t = self._g0[1] - k * self.cam.project(G)[1]
        below = np.arange(n) > t + end * k
        return np.repeat(below[:, None], TRACK_RESOLUTION[0], axis=1) if below.any() else None

    # -- filter ----------------------------------------------------------------------
    def _likelihood(self, fw, found: dict):
        """The filter's likelihood callback for one frame; records each node's best offset."""
        tree = self.tree
        cfg = self.config
        grids = self._grids

        def lik(level: int, nodes: np.ndarray) -> np.ndarray:
            runs = tree.levels[level].runs
            if level == 0:
                # all nodes at the aligned position, then the offset search on the best few
                dmin = distances(fw, 0, runs, indices=nodes)[:, 0]
                off = np.zeros((nodes.size, 2), np.int64)
                sel = smallest(dmin, cfg.refine_top)
                d = distances(fw, 0, runs, indices=nodes[sel], offsets=grids[0])
                k = np.argmin(d, axis=1)
                dmin[sel] = d[np.arange(sel.size), k]
                off[sel] = grids[0][k]
            else:
                # each node's offsets: around twice its parent's best
                prev_nodes, prev_off = found[level - 1]
                parents = tree.levels[level].parent[nodes]
                by = np.argsort(prev_nodes)
                centre = 2 * prev_off[by[np.searchsorted(prev_nodes, parents, sorter=by)]]
                g = np.clip(grids[level][None] + centre[:, None], -self.max_offset, self.max_offset)
                d = distances_each(fw, level, runs, nodes, g)
                k = np.argmin(d, axis=1)
                rows = np.arange(nodes.size)
                dmin = d[rows, k]
                off = g[rows, k]
            found[level] = (nodes, off)
            found[f"d{level}"] = dmin
            sigma = max(cfg.sigma_rel * float(dmin.min()), 1e-6)
            return -0.5 * (dmin.astype(np.float64) / sigma) ** 2

        return lik

    def process_mask(self, mask: np.ndarray, frame: int, time_s: float, unsure: np.ndarray | None = None
                     ) -> FrameResult:
        """Track one observed silhouette.

        Parameters
        ----------
        mask : (240, 320) bool ndarray
            Observed silhouette at the tracking resolution, as the camera sees it (a rolled
            camera's is turned level here: :class:`treemocap.camera.LevelView`).
        frame : int
        time_s : float
        unsure : (240, 320) bool ndarray, optional
            Background pixels of ``mask`` that may be the person (a dark part the background
            model read as shadow); they count less in the silhouette distance
            (:attr:`treemocap.silhouette.DistanceConfig.unsure_weight`).
        """
        res = FrameResult(frame, time_s, mask=mask)
        given = mask
        mask = self._level(mask)
        unsure = None if unsure is None else self._level(unsure)
        self._frame = frame
        self._dt = float(np.clip(time_s - self._last_time, 1 / 120, 1.0)) if self._last_time is not None else 1 / 30
        self._last_time = time_s
        self._clock += self._dt
        self._prev_depth = self._depth
        before = self._state()
        area = mask.mean()
        gp = self.ground_position(mask) if area >= self.config.min_area else None
        if gp is None:
            return self._lost(res)
        if self.config.adapt_scale:
            self._measure_scale(mask)
        fresh = self.filter.nodes.size == 0
        at_side = self._level.at_side(mask)
        if at_side and (fresh or self._entering > 0):
            self._entering = ENTERING_FRAMES
        else:
            self._entering = max(self._entering - 1, 0)
        res = self._track(res, mask, unsure, *gp)
        if fresh:
            # the first pose's own lowest point fixes the depth: redo the frame with it
            self.filter.reset()
            self._depth = self._prev_depth = None
            gp = self.ground_position(mask)
            if gp is not None:
                res = self._track(FrameResult(frame, time_s, mask=given), mask, unsure, *gp)
        if res.distance > MAX_FIT_DISTANCE:
            # no person: undo what the frame measured (depth, size, girth, the posterior)
            self._restore(before)
            return self._lost(FrameResult(frame, time_s, mask=given, distance=res.distance, unfit=True))
        self._frames_lost = 0
        if res.pose is not None and self._depth is not None:
            res.depth_m = self._depth
            res.depth_reading_m = None if self._entering > 0 else self._reading
            u = self._ground_u
            res.depth_axis = self._ground_at(self._depth + 1.0, u) - self._ground_at(self._depth, u)
        if self._smoother is not None and res.pose is not None:
            self.report(res, self._smoother(res.pose, time_s))
        return res

    def _state(self) -> dict:
        """What a frame may change of the track: every attribute but the large constant tables
        (arrays of over :data:`STATE_MAX_SIZE` values), containers copied, and the posterior."""
        state = {k: v.copy() if isinstance(v, (list, dict, np.ndarray)) else v for k, v in vars(self).items()
                 if not (isinstance(v, np.ndarray) and v.size > STATE_MAX_SIZE)}
        state["filter posterior"] = (self.filter.nodes, self.filter.log_w)
        return state

    def _restore(self, state: dict) -> None:
        """Put the track back as :meth:`_state` found it."""
        state = dict(state)
        self.filter.nodes, self.filter.log_w = state.pop("filter posterior")
        vars(self).update(state)

    def _lost(self, res: FrameResult) -> FrameResult:
        """``res`` as a frame with no person; after more than 3 in a row the track starts afresh."""
        self._frames_lost += 1
        if self._smoother is not None:
            self._smoother.reset()
        self.filter.widen(2.0)
        if self._frames_lost > 3:
            self.filter.reset()
            self._facing = self._heading = None
            self._lost_frames = 0
        return res

    @property
    def girth_px(self) -> int:
        """Pixels (canonical 320x240) the observed silhouette is thinned by on each side before matching.

        Negative: widened. 0 until measured (:meth:`_measure_girth`), and with
        :attr:`TrackerConfig.adapt_girth` off.
        """
        return self._girth_px

    @property
    def size_factor(self) -> float:
        """The subject's size over the body model's (1 until measured)."""
        return math.exp(self._log_scale)

    @property
    def _size_settled(self) -> bool:
        """Whether the size factor no longer changes as a new track's does: gauged on
        ``SCALE_FRAMES`` frames (any, a hand over the head too), or never gauged."""
        return not self.config.adapt_scale or self._model_height is None or len(self._seen_heights) >= SCALE_FRAMES

    @property
    def size_measured(self) -> bool:
        """Whether a silhouette has shown the subject's height (head and feet in the picture)."""
        return bool(self._seen_heights)

    def report(self, res: FrameResult, pose: np.ndarray) -> None:
        """Report world ``pose`` (78,) in ``res``: its joints from the body model at the subject's scale."""
        joints = contract_joints(forward_kinematics(self._body.skeleton.scaled(res.scale), pose[None])[0])[0]
        res.pose, res.root = pose, pose[:3].copy()
        res.joints_3d, res.joints_2d = joints, self.camera.project(joints)

    def _track(self, res: FrameResult, mask: np.ndarray, unsure: np.ndarray | None, G: np.ndarray, k: float
               ) -> FrameResult:
        scale = self.size_factor
        observed = self.canonical_mask(mask, G, k / scale)
        canon = sideways(observed, self._girth_px, keep_top=self._head_rows)
        if unsure is not None:
            unsure = self.canonical_mask(self._above_shadows(unsure, G), G, k / scale)
        below = self._below_picture(mask, G, k / scale)
        fw = frame_weights(canon, config=self.dist_config, max_offset=self.max_offset, unsure=unsure,
                           outside=below)
        found: dict = {}
        lik = self._likelihood(fw, found)
        cfg = self.config
        # a joint moves about as far as the time between frames lets it
        base = self.tree.motion_sigma.astype(np.float64) * (cfg.filter.motion_scale * self._dt * MOTION_SIGMA_FPS)
        if cfg.dynamics == "occlusion":
            _, inflate = occluded_mask(self._occluded_bits)
            sig = occlusion_sigma(base, inflate, cfg.filter.occlusion_factor)
        else:
            sig = base
        diag = self.filter.update(lik, sig)
        j = int(np.argmax(diag.log_post[2]))
        node = int(diag.nodes[2][j])
        off = found[2][1][j]
        d_best = float(found["d2"][j])
        pose_i = int(self.tree.levels[2].rep[node])
        if cfg.adapt_girth and len(self._girth_samples) < GIRTH_FRAMES and self._girth_frame != self._frame \
                and not (self._level.at_top(mask) or self._level.at_side(mask)):
            self._girth_frame = self._frame  # a fresh track's first frame is tracked twice
            self._measure_girth(observed, node, off, TRACK_RESOLUTION[1] if below is None
                                else int(np.argmax(below[:, 0])))
        # the chosen pose's own lowest point refines the depth of the reported root
        rot, _ = self._view_rotation(G)
        contact = self.tree.contact[pose_i].astype(np.float64) - self.tree.poses[pose_i, :3]
        contact[1] = 0.0
        self._contact_offset = scale * (rot @ contact)
        self._contact_say = 0.0 if self._standing(self.tree.poses[pose_i], off, scale) else CONTACT_DEPTH_M
        self._top_height = scale * self._node_top_height(node, off) if self._head_on_top[pose_i] else None
        self._depth = self._prev_depth
        refined = self.ground_position(mask)
        k = cfg.refine_limbs
        if k > 0:
            near = np.concatenate([self.tree.levels[lv].rep[diag.nodes[lv][smallest(found[f"d{lv}"], k)]]
                                   for lv in (0, 2)])
            pose, joints = self._refine_limbs(fw, pose_i, off, np.unique(near))
        else:
            pose, joints = self.tree.poses[pose_i].astype(np.float64), self.tree.joints[pose_i].astype(np.float64)
        if below is not None:
            pose, joints = self._unseen_legs(pose, joints, off, int(np.argmax(below[:, 0])), scale)
        ground = G if refined is None else refined[0]
        self._fill(res, pose_i, pose, joints, ground, scale, off)
        # front or back is told from the pose the silhouette chose, before it is stood upright
        twin = self._choose_facing(res)
        upright = self._upright_in_depth(pose, joints, off, scale)
        if upright is not None:
            self._place(res, *upright, ground, scale, off)
            if twin:
                self.turn_round(res, occluded=False)  # its occluded joints were turned with it
        if twin:
            n = self._plane_normal(res.root)
            self._contact_offset = self._contact_offset - 2.0 * (self._contact_offset @ n) * n
        self._walk = [w for w in self._walk if w[0] > self._clock - max(STANDING_WINDOW_S, WALK_FACING_WINDOW_S)] \
            + [(self._clock, float(res.root[0]), float(res.root[2]))]
        res.node = node
        res.distance = d_best
        w = np.exp(self.filter.log_w)
        f = self.view.features[2][self.filter.nodes].reshape(-1, 15, 3)
        mean = (w[:, None, None] * f).sum(0)
        res.spread_m = float(np.sqrt((w * ((f - mean) ** 2).sum(-1).mean(-1)).sum()))
        return res

    def _unseen_legs(self, pose: np.ndarray, joints: np.ndarray, off: np.ndarray, cut: int, scale: float
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Canonical ``pose`` (78,) / ``joints`` (15, 3) with each leg below the picture standing straight.

        Rows from ``cut`` on (canonical 320x240, at offset ``off``) are below the picture's
        bottom edge, where every pose's legs cost nothing: a leg whose knee lies there was
        the chosen pose's guess, bent or striding as its mocap frame was (a subject before a
        close webcam, 1.3 m away: the knees 7-21 cm off). Where the root stands at
        :data:`STANDING_MIN_HIP` of a standing subject's hip height or more, such a leg
        is reported as the standing pose's (:func:`treemocap.body.standing_pose`), vertical
        in the world at the body's heading; a lower root (sitting, crouching) or one on the
        move (:meth:`_walking`) keeps the guess.
        """
        uv = self._canonical_cam.project(joints) + np.asarray(off, float)
        unseen = [side for side in ("left", "right") if uv[CONTRACT_NAMES.index(f"{side}_knee"), 1] > cut]
        if not unseen or not self._standing(pose, off, scale):
            return pose, joints
        from .mocap import heading

        rest = self._rest_pose
        _, rot = forward_kinematics(self._body.skeleton, pose)
        turn = _turn_about_y(float(heading(pose[None])[0]))
        out = pose.copy()
        for side in unseen:
            ch = LIMB_CHANNELS[list(LIMBS).index(f"{side} leg")]
            out[ch] = rest[ch]
            # the thigh's world orientation the standing pose's, turned to the body's heading
            up = "LeftUpLeg" if side == "left" else "RightUpLeg"
            i = INDEX[up]
            out[angle_slice(up)] = matrix_to_euler_zyx(rot[PARENTS[i]].T @ turn @ self._rest_rotations[i])
        return out, contract_joints(forward_kinematics(self._body.skeleton, out[None])[0])[0]

    def _upright_in_depth(self, pose: np.ndarray, joints: np.ndarray, off: np.ndarray, scale: float
                          ) -> tuple[np.ndarray, np.ndarray] | None:
        """Canonical ``pose`` (78,) / ``joints`` (15, 3) with its lean along the line of sight
        taken part of the way back to the standing pose's (None: the subject does not stand,
        or no segment was turned).

        A silhouette shows how far a segment leans sideways but not how far towards or away
        from the camera while it leans little (a 15-degree lean shortens it by 3%), so that
        lean is the tree pose's guess, and the database's poses lean forward far more than
        people do (its distinct poses are mostly of sports and climbing: the head 12 cm
        before the pelvis and the knees 17 cm at the median, against 3 cm behind and 5 cm
        before when standing), so a subject standing before the camera was reported leaning
        and with bent knees. For a standing subject (:meth:`_standing`) each of
        :data:`UPRIGHT_SEGMENTS` (torso, head, thighs, shins) keeps its direction across the
        picture and its length, and its lean along the horizontal line of sight from the
        camera, beyond the standing pose's at the body's heading, is cut to
        ``config.depth_lean_kept`` of it. A lean over :data:`UPRIGHT_MAX_LEAN` of the
        segment's length shows in the silhouette and is kept. Each segment's lean is its own
        in the tree pose (a head that leans with the torso is not cut twice).
        """
        keep = self.config.depth_lean_kept
        if keep >= 1.0 or not self._standing(pose, off, scale):
            return None
        from .mocap import heading

        turn = _turn_about_y(float(heading(pose[None])[0]))
        up = np.array([0.0, 1.0, 0.0])
        given, rot = forward_kinematics(self._body.skeleton, pose)
        pos = given.copy()  # as the segments above are turned
        sight = self._canonical_cam.center - pose[:3]
        d = np.array([sight[0], 0.0, sight[2]]) / math.hypot(sight[0], sight[2])  # towards the camera
        across_dir = np.cross(up, d)
        out = pose.copy()
        changed = False
        for (a, b), below in zip(UPRIGHT_SEGMENTS, self._upright_below):
            ia, ib = INDEX[a], INDEX[b]
            standing = float(turn @ (self._rest_positions[ib] - self._rest_positions[ia]) @ d)
            seg = given[ib] - given[ia]  # as the tree pose has it
            lean = float(seg @ d) - standing
            length = float(np.linalg.norm(seg))
            if abs(lean) > UPRIGHT_MAX_LEAN * length:
                continue
            across = float(seg @ across_dir)
            depth = standing + keep * lean
            vertical2 = length ** 2 - across ** 2 - depth ** 2
            if vertical2 <= 0.0:
                continue
            new = across * across_dir + depth * d + math.copysign(math.sqrt(vertical2), seg[1]) * up
            turned = _shortest_turn(pos[ib] - pos[ia], new)
            out[angle_slice(a)] = matrix_to_euler_zyx(rot[PARENTS[ia]].T @ turned @ rot[ia])
            # the part below the joint turns with it
            rot[below] = turned @ rot[below]
            pos[below] = pos[ia] + (pos[below] - pos[ia]) @ turned.T
            changed = True
        if not changed:
            return None
        return out, contract_joints(pos)

    def _standing(self, pose: np.ndarray, off: np.ndarray, scale: float) -> bool:
        """Whether canonical ``pose`` at image offset ``off`` stands: its root at
        :data:`STANDING_MIN_HIP` of a standing subject's hip height or more, not walking."""
        hip = scale * pose[1] + self._offset_m(off, scale)[1]
        return hip >= STANDING_MIN_HIP * scale * self._body.root_height_m and not self._walking()

    def _walking(self) -> bool:
        """Whether the root moved faster than :data:`STANDING_MAX_SPEED_M_S` over the last
        :data:`STANDING_WINDOW_S` (walking: the guessed legs stride, as the body's do)."""
        # this frame's root is not in the list yet: the window ends at the last frame's
        walk = [w for w in self._walk if w[0] > self._clock - self._dt - STANDING_WINDOW_S]
        if len(walk) < 2 or walk[-1][0] - walk[0][0] < 0.5 * STANDING_WINDOW_S:
            return False
        (t0, x0, z0), (t1, x1, z1) = walk[0], walk[-1]
        return math.hypot(x1 - x0, z1 - z0) > STANDING_MAX_SPEED_M_S * (t1 - t0)

    def _walk_motion(self, root: np.ndarray) -> tuple[float, float] | None:
        """Yaw (radians about +y, 0 = +z) of the root's motion over the last
        :data:`WALK_FACING_WINDOW_S` to ``root`` (3,), and the slower half's speed (m/s),
        where it walks on (see :data:`WALK_FACING_SPEED_M_S`); else None."""
        if not self._walk or self._clock - self._walk[0][0] < 0.9 * WALK_FACING_WINDOW_S:
            return None
        t0, x0, z0 = self._walk[0]
        t1, x1, z1 = min(self._walk, key=lambda w: abs(w[0] - 0.5 * (t0 + self._clock)))
        halves = np.array([[x1 - x0, z1 - z0], [float(root[0]) - x1, float(root[2]) - z1]])
        speed = float(np.min(np.hypot(*halves.T) / np.maximum([t1 - t0, self._clock - t1], 1e-9)))
        if speed <= WALK_FACING_SPEED_M_S:
            return None
        yaws = np.arctan2(halves[:, 0], halves[:, 1])
        if _angle(float(yaws[1] - yaws[0])) >= WALK_FACING_AGREE:
            return None
        return math.atan2(*halves.sum(axis=0)), speed

    def _offset_m(self, off: np.ndarray, scale: float) -> np.ndarray:
        """(3,) world metres the canonical image offset ``off`` (dx, dy) px moves the subject by, at its depth."""
        s = np.array([off[0] / self.cam.fx, off[1] / self.cam.fy, 0.0]) * self._z0 * scale
        return self.cam.R.T @ s

    def _measure_girth(self, observed: np.ndarray, node: int, off: np.ndarray, cut: int) -> None:
        """Take one frame's girth reading: how far the silhouette's outline lies outside the pose's.

        The canonical silhouette ``observed`` (240, 320) of a frame that shows the subject
        but for the legs below the picture (canonical rows from ``cut`` on), against
        bottom-level ``node``'s at offset ``off`` (dx, dy) above that row: their area
        difference over the outline's length, in pixels (a subject in loose clothes, or
        fuller than the model, reads positive). Areas barely depend on where the limbs are,
        so a pose that is off does not move it much. The median of the first
        :data:`GIRTH_FRAMES` readings sets :attr:`girth_px` for the rest of the session.
        """
        edge = observed & ~cv2.erode(observed.astype(np.uint8), _CROSS).astype(bool)
        outline = int(edge[:cut - 1].sum())  # the row at the picture's edge is no outline
        if outline == 0:
            return
        runs = self.tree.levels[2].runs
        lo, hi = runs.offsets[node], runs.offsets[node + 1]
        above = runs.row[lo:hi].astype(np.int64) + int(off[1]) < cut
        area = int((runs.end[lo:hi] - runs.start[lo:hi])[above].sum())
        self._girth_samples.append((int(observed[:cut].sum()) - area) / outline)
        if len(self._girth_samples) == GIRTH_FRAMES:
            g = float(np.median(self._girth_samples))
            self._girth_px = int(math.copysign(min(math.floor(max(abs(g) - GIRTH_MARGIN_PX, 0.0)), GIRTH_MAX_PX), g))
            log.info("silhouette outline %.1f px outside the model's: thinned by %d px", g, self._girth_px)

    def _measure_scale(self, mask: np.ndarray) -> None:
        """Measure the subject's size relative to the model from silhouette heights.

        The median of :class:`HeightGauge` over the first ``SCALE_FRAMES`` measurable frames
        of a session that show the head on top (:func:`head_on_top`; people start upright)
        against the model's own standing silhouette, then frozen: a person does not change
        size, and a fixed factor keeps the BVH skeleton exact; only a subject who stood up
        since (see ``SIZE_RISE_FRAMES``) changes it. Until such a frame comes, every
        measurable frame counts; after ``SCALE_WAIT_FRAMES`` of them, all do. A frame whose
        lowest pixel was taken for no foot (:meth:`ground_position`) is not measured.
        """
        frozen = len(self._heights) >= SCALE_FRAMES
        # once frozen, a lowest pixel dropped for a top that the size puts elsewhere, but
        # moved at most LOST_ROW_PX a frame since it was last read as the feet (legs lost
        # jump), is the feet still: a subject who stood up since
        planted = frozen and self._cut_row is not None and self._feet_row is not None \
            and abs(self._cut_row - self._feet_row) <= LOST_ROW_PX
        if planted:
            self._feet_row = self._cut_row
        if self._model_height is None or (self._cut_row is not None and not planted):
            return
        h = self._gauge(mask, toe_m=self._typical_contact() if self._walking() else None)
        if h is None:
            return
        head = self._depth is None or head_on_top(mask, self._depth / self.cam.fx)
        if frozen:
            if not planted:
                self._risen = []  # feet the size agrees with (a hand swung overhead reads tall too)
            elif head:
                self._risen = (self._risen + [h])[-SIZE_RISE_FRAMES:]
                if len(self._risen) == SIZE_RISE_FRAMES \
                        and np.median(self._risen) >= SIZE_RISE_RATIO * np.median(self._heights):
                    self._heights, self._risen = self._risen, []
                    self._size_from(self._heights)
                    # the planted feet are the feet, whatever a top the old size chose reads
                    self._feet_at = self._foot.copy()
            return
        self._seen_heights.append(h)
        if head or len(self._seen_heights) > SCALE_WAIT_FRAMES:
            self._heights.append(h)
        # until a frame shows the head on top (hands down), every frame says something
        self._size_from(self._heights or self._seen_heights)

    def _size_from(self, heights: list[float]) -> None:
        """Set the size factor to the median of standing ``heights`` (m) over the model's."""
        self._log_scale = float(np.clip(math.log(float(np.median(heights)) / self._model_height), -0.5, 0.4))

    def _unseen_bits(self, pose: np.ndarray) -> int:
        """Bitmask of the parts the silhouette of canonical ``pose`` (78,) does not show (eq. 9).

        Rendered as the tree's middle level sees it (160x120: fine enough for a part's
        outline, at a quarter of the bottom level's pixels); a part counts when little of
        its edge lies on the outline (:func:`treemocap.render.outline_hidden_parts`):
        hidden behind the body or in front of it alike, the silhouette says nothing of
        where it is.
        """
        labels = render_labels(self._body, pose[None], self._hidden_cam)
        hidden = outline_hidden_parts(labels)[0]
        hidden[PARTS.index("torso")] = False  # the core: its edge is mostly where limbs join
        return int((hidden.astype(np.int64) << np.arange(len(PARTS))).sum())

    def _refine_limbs(self, fw, pose_i: int, off: np.ndarray, cands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The chosen tree pose with body parts swapped in from other poses that fit the frame well.

        Each part (:data:`LIMBS`) of tree pose ``pose_i`` is tried with that part's angles
        from each of the poses ``cands`` (of the nodes nearest the frame), rendered at level
        :data:`LIMB_LEVEL` in the canonical placement and scored against the frame at the
        chosen offset. Every part whose best swap lowers the distance by ``LIMB_GAIN`` takes
        it; if the swaps together score worse than the best one alone, that one is kept.
        Where the result still leaves an arm's worth of the silhouette unexplained, the arms
        are also tried from the arm library (:func:`arm_library`) on the pose with those
        swaps, so that a part a donor mended does not hide what the arm gains. Where the
        result still fits poorly, the whole refinement is tried again on the tree pose turned
        by each of :data:`HEADING_RETRY_DEG` (see there).

        Returns
        -------
        pose : (78,) float64 ndarray
            Canonical placement, radians.
        joints : (15, 3) float64 ndarray
            Its contract joints, metres.
        """
        from .mocap import rotate_heading

        chosen = self.tree.poses[pose_i].astype(np.float64)
        pose, joints, d = self._refined(fw, chosen, self.tree.joints[pose_i].astype(np.float64), pose_i, off, cands)
        if d > HEADING_RETRY_DISTANCE:
            for turn in np.radians(HEADING_RETRY_DEG):
                turned = rotate_heading(chosen[None], turn, move_position=False)[0]
                found = self._refined(fw, turned, None, pose_i, off, cands)
                if found[2] < (1.0 - HEADING_RETRY_GAIN) * d:
                    pose, joints, d = found
        return pose, joints

    def _refined(self, fw, base: np.ndarray, base_joints: np.ndarray | None, pose_i: int, off: np.ndarray,
                 cands: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """:meth:`_refine_limbs`' part swaps on ``base`` (78,), tree pose ``pose_i`` or it turned
        (``base_joints``: its contract joints, or None to compute them): the pose, its contract
        joints and its distance at :data:`LIMB_LEVEL`."""
        tree = self.tree
        cands = cands[cands != pose_i]
        shift = tuple(np.round(np.asarray(off, float) / 2 ** (2 - LIMB_LEVEL)).astype(np.int64))
        donors = tree.poses[cands].astype(np.float64)
        cover = render_coverage(self._body, base[None], self._limb_cam, self._rest_bits)
        trials, masks, spans = [base[None]], [cover != 0], []
        for k, (ch, limb) in enumerate(zip(LIMB_CHANNELS, self._limb_meshes)):
            # donors whose part is posed as the chosen one's add nothing
            new = np.abs(wrap_angles(donors[:, ch] - base[ch])).max(axis=1) > LIMB_MIN_CHANGE
            start = sum(len(t) for t in trials)
            spans.append((start, start + int(new.sum())))
            if not new.any():
                continue
            t = np.repeat(base[None], int(new.sum()), axis=0)
            t[:, ch] = donors[new][:, ch]
            trials.append(t)
            # the rest of the body does not move with the part: render it once
            masks.append(self._with_rest(limb, t, cover, k))
        trials = np.concatenate(trials)
        d = mask_distances(fw, LIMB_LEVEL, np.concatenate(masks), shift)
        swaps: dict[int, tuple[float, np.ndarray]] = {}  # part -> (distance, its angles)
        for k, (ch, (a, b)) in enumerate(zip(LIMB_CHANNELS, spans)):
            if b > a:
                j = a + int(np.argmin(d[a:b]))
                if d[j] < (1.0 - LIMB_GAIN) * d[0]:
                    swaps[k] = (float(d[j]), trials[j, ch])
        best = base.copy()
        for k, (_, angles) in swaps.items():
            best[LIMB_CHANNELS[k]] = angles
        # every triangle stays for some part: the coverage is the silhouette too
        cover_best = render_coverage(self._body, best[None], self._limb_cam, self._rest_bits) if swaps else cover
        sil = cover_best != 0
        where = self._unexplained(fw, sil[0], shift)
        if where is not None:
            # the arm whose shoulder is nearer the unexplained pixels first, the other if
            # they are still there; tried on the pose with the swaps so far
            d_best = mask_distances(fw, LIMB_LEVEL, sil, shift)[0] if swaps else d[0]
            shoulders = self._limb_cam.project(tree.joints[pose_i][_SHOULDERS].astype(np.float64)) + shift
            for k in np.argsort(np.linalg.norm(shoulders - where, axis=1)):
                found = self._library_arm(fw, best, cover_best, int(k), shift)
                if found is None or found[0] >= (1.0 - ARM_LIBRARY_GAIN) * d_best:
                    continue
                swaps[int(k)] = found
                best[LIMB_CHANNELS[k]] = found[1]
                d_best = found[0]
                cover_best = render_coverage(self._body, best[None], self._limb_cam, self._rest_bits)
                sil = cover_best != 0
                if self._unexplained(fw, sil[0], shift) is None:
                    break
        if not swaps:
            if base_joints is None:
                base_joints = contract_joints(forward_kinematics(self._body.skeleton, base[None])[0])[0]
            return base, base_joints, float(d[0])
        # one swap was scored on the whole pose as it is; several are scored together
        k = min(swaps, key=lambda i: swaps[i][0])
        d_out = float(swaps[k][0])
        if len(swaps) > 1:
            together = float(mask_distances(fw, LIMB_LEVEL, sil, shift)[0])
            if together > d_out:
                best = base.copy()
                best[LIMB_CHANNELS[k]] = swaps[k][1]
            else:
                d_out = together
        return best, contract_joints(forward_kinematics(self._body.skeleton, best[None])[0])[0], d_out

    def _with_rest(self, limb, trials: np.ndarray, cover: np.ndarray, k: int) -> np.ndarray:
        """Silhouettes (N, h, w) of part ``k`` posed by ``trials`` over the rest of the body in ``cover``."""
        return render_silhouettes(limb, trials, self._limb_cam) | ((cover >> k) & 1).astype(bool)

    def _unexplained(self, fw, silhouette: np.ndarray, shift: tuple[int, int]) -> np.ndarray | None:
        """Where a model ``silhouette`` (h, w) of level 0 at ``shift`` misses (or adds) an arm's worth.

        Counts the observed pixels at least ``ARM_RESCUE_DIST_PX`` from the model's
        silhouette, and the model's pixels in the picture as far from the observed one.

        Returns
        -------
        (2,) float64 ndarray or None
            The middle ``(u, v)`` of the more numerous kind, level-0 pixels of the frame;
            None when neither reaches ``ARM_RESCUE_PX``.
        """
        obs = fw.levels[LIMB_LEVEL].mask
        h, w = obs.shape
        model = np.zeros_like(obs)
        dx, dy = shift
        model[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = \
            silhouette[max(-dy, 0):h - max(dy, 0), max(-dx, 0):w - max(dx, 0)]
        if not model.any() or not obs.any():
            return None
        missed = obs & (distance_transform(model) >= ARM_RESCUE_DIST_PX)
        # model pixels the distance does not charge (weight 0: below the picture) are not extra
        added = model & (distance_transform(obs) >= ARM_RESCUE_DIST_PX) & (fw.levels[LIMB_LEVEL].weight > 0)
        far = missed if missed.sum() >= added.sum() else added
        if far.sum() < ARM_RESCUE_PX:
            return None
        v, u = np.nonzero(far)
        return np.array([u.mean(), v.mean()])

    def _library_arm(self, fw, base: np.ndarray, cover: np.ndarray, k: int,
                     shift: tuple[int, int]) -> tuple[float, np.ndarray] | None:
        """The best arm ``k`` (0 left, 1 right) of the library on ``base``: (distance, angles) or None."""
        angles, group, reps = self._arm_library[k]
        ch = LIMB_CHANNELS[k]

        def score(rows: np.ndarray) -> np.ndarray:
            t = np.repeat(base[None], rows.size, axis=0)
            t[:, ch] = angles[rows]
            return mask_distances(fw, LIMB_LEVEL, self._with_rest(self._limb_meshes[k], t, cover, k), shift)

        if reps.size == 0:
            return None
        d_reps = score(reps)
        groups = smallest(d_reps, ARM_GROUPS_TRIED)
        rows = np.flatnonzero(np.isin(group, groups))
        d = score(rows)
        j = int(np.argmin(d))
        return float(d[j]), angles[rows[j]]

    def _plane_normal(self, root: np.ndarray) -> np.ndarray:
        """(3,) horizontal unit direction from the camera to ``root``."""
        return _horizontal(np.asarray(root, float) - self.cam.center)

    def _yaw_to_camera(self, point: np.ndarray) -> float:
        """Heading (radians about +y, 0 = facing +z) that faces the camera from ``point``."""
        return yaw_to_camera(self.cam, point)

    def _choose_facing(self, res: FrameResult) -> bool:
        """Report the estimate or its :func:`view_twin`, whichever keeps the body's turn going.

        A silhouette shows a body and its twin (reflected front to back across the plane
        through the root facing the camera) alike, so the tree's choice between them is
        close to chance. The front is predicted from a smoothed track of the reported ones
        and its rate of turn (facing the camera on a fresh track); the twin is taken when
        the two are told apart (more than ``FACING_SPLIT``) and it is nearer the prediction
        by more than ``FACING_MARGIN``. Returns whether the twin was taken.
        """
        yaw = float(_forward_yaw(res.joints_3d[None])[0])
        turned = replace(res)
        self.turn_round(turned)
        yaw_twin = float(_forward_yaw(turned.joints_3d[None])[0])
        if self._facing is None:
            predicted = self._yaw_to_camera(res.root)
        else:
            predicted = self._facing + self._turn * self._dt
        motion = self._walk_motion(res.root)
        walk = None if motion is None else motion[0]
        if walk is not None and _angle(walk - predicted) > math.pi / 2 and motion[1] <= WALK_TURN_SPEED_M_S:
            walk = None  # too slow to turn the front round
        if walk is not None and min(_angle(yaw - walk), _angle(yaw_twin - walk)) < WALK_FACING_AGREE:
            predicted = walk  # not a side step: one of the two faces about the way it moves
            res.walk_yaw = walk
        twin = (_angle(yaw_twin - yaw) > FACING_SPLIT
                and _angle(yaw_twin - predicted) + FACING_MARGIN < _angle(yaw - predicted))
        if twin:
            res.joints_3d, res.pose, res.joints_2d, res.occluded = \
                turned.joints_3d, turned.pose, turned.joints_2d, turned.occluded
            yaw = yaw_twin
        if self._facing is None:
            self._facing, self._turn = yaw, 0.0
        else:
            step = per_frame_gain(FACING_GAIN, self._dt) * float(wrap_angles(yaw - predicted))
            self._facing = predicted + step
            rate = np.clip(self._turn + step / self._dt, -MAX_TURN_RAD_S, MAX_TURN_RAD_S)
            gain = per_frame_gain(TURN_GAIN, self._dt)
            self._turn = float((1.0 - gain) * self._turn + gain * rate)
        self._heading = float(wrap_angles(self._facing - self._yaw_to_camera(res.root)))
        return twin

    def turn_round(self, res: FrameResult, *, occluded: bool = True) -> None:
        """Set ``res``'s joints, pose and 2D joints to their :func:`view_twin`'s, and (unless
        ``occluded`` is False) which joints are occluded: the twin's left is the body's right."""
        res.joints_3d, res.pose = view_twin(res.joints_3d, res.pose, self._plane_normal(res.root))
        res.joints_2d = self.camera.project(res.joints_3d)
        if occluded:
            hidden = np.isin(CONTRACT_NAMES, res.occluded)[MIRROR_CONTRACT]
            res.occluded = [n for n, h in zip(CONTRACT_NAMES, hidden) if h]

    def _view_rotation(self, ground: np.ndarray) -> tuple[np.ndarray, float]:
        """Rotation about +y (3, 3) and angle turning the canonical view into the view from ``ground``."""
        dyaw = self._yaw_to_camera(ground) - self.tree.facing_yaw
        return _turn_about_y(dyaw), dyaw

    def _fill(self, res: FrameResult, pose_i: int, pose: np.ndarray, joints: np.ndarray, G: np.ndarray,
              scale: float, off: np.ndarray) -> None:
        """Place the canonical ``pose`` / ``joints`` (tree pose ``pose_i``, maybe refined) in the
        world (:meth:`_place`) and take the parts its silhouette does not show."""
        self._place(res, pose, joints, G, scale, off)
        res.scale = scale
        bits = int(self.tree.occluded[pose_i])
        self._occluded_bits = self._unseen_bits(pose)
        hidden, _ = occluded_mask(bits)
        res.occluded = [n for n, h in zip(CONTRACT_NAMES, hidden) if h]

    def _place(self, res: FrameResult, pose: np.ndarray, joints: np.ndarray, G: np.ndarray,
               scale: float, off: np.ndarray) -> None:
        """Set ``res``'s joints, pose and root: canonical ``pose`` / ``joints`` placed in the
        world at ground point ``G``, image offset ``off`` and size ``scale``."""
        from .mocap import heading, set_heading

        anchor = self._anchor
        dw = self._offset_m(off, scale)
        root_ground = G + np.array([dw[0], 0.0, dw[2]])
        lift = np.array([0.0, dw[1], 0.0])
        rot, dyaw = self._view_rotation(root_ground)
        joints = scale * ((joints - anchor) @ rot.T) + root_ground + lift
        pose = set_heading(pose[None], heading(pose[None]) + dyaw)[0]
        pose[:3] = scale * ((pose[:3] - anchor) @ rot.T) + root_ground + lift
        res.joints_3d = joints
        res.joints_2d = self.camera.project(joints)
        res.root = pose[:3].copy()
        res.pose = pose


class PoseSmoother:
    """The 1-euro filter (Casiez, Roussel and Vogel, CHI 2012) over a stream of pose vectors.

    The root position and each joint's rotation are low-passed with a cutoff that rises with
    their own smoothed speed: ``min_cutoff_hz + beta * speed``, the speed in m/s for the root
    (times :data:`SMOOTH_ROOT_GAIN`) and, for a rotation, its rate in rad/s times
    :data:`SMOOTH_LEVER_M`. A still subject's jitter goes, a fast swing is followed with little
    lag, and the filter is causal: live output keeps its latency. Rotations are filtered as
    rotations (along the shortest arc), so Euler angles that jump between equivalent values
    do not disturb them. A rotation that steps by more than :data:`SMOOTH_RESET_RAD` is held
    for one frame and taken as it comes when the next frame still has it (a front/back
    flip), dropped when not (one frame's estimate turned round); a root that steps by more
    than :data:`SMOOTH_RESET_M` restarts the filter. A fresh stream (a new track, a relock after a loss) has no past to
    smooth with: its first :data:`SMOOTH_WARMUP_S` pass unchanged, the speeds tracked from them.

    Parameters
    ----------
    min_cutoff_hz : float
        Cutoff at rest, Hz (> 0).
    beta : float
        Cutoff rise, Hz per m/s (>= 0).
    """

    def __init__(self, min_cutoff_hz: float, beta: float) -> None:
        if not (min_cutoff_hz > 0.0 and beta >= 0.0):
            raise ValueError(f"need min_cutoff_hz > 0 and beta >= 0, got {min_cutoff_hz}, {beta}")
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.beta = float(beta)
        self.reset()

    def reset(self) -> None:
        """Forget the stream: the next pose passes unchanged."""
        self._t: float | None = None

    def __call__(self, pose: np.ndarray, time_s: float) -> np.ndarray:
        """The smoothed (78,) float64 pose (metres, radians) for ``pose`` seen at ``time_s``."""
        pose = np.asarray(pose, np.float64)
        if pose.shape != (POSE_DIM,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be a finite ({POSE_DIM},) array, got shape {pose.shape}")
        rot = euler_zyx_to_matrix(pose[3:].reshape(-1, 3))
        dt = None if self._t is None else time_s - self._t
        if dt is None or not dt > 0.0 or np.linalg.norm(pose[:3] - self._root) > SMOOTH_RESET_M:
            self._t, self._start, self._root, self._rot = float(time_s), float(time_s), pose[:3].copy(), rot
            self._root_speed, self._rate, self._held = np.zeros(3), np.zeros(len(rot)), np.zeros(len(rot), bool)
            return pose.copy()
        a_d = _smoothing_factor(SMOOTH_DERIVATIVE_HZ, dt)
        step = pose[:3] - self._root
        self._root_speed += a_d * (np.abs(step) / dt - self._root_speed)
        # a fresh track (a relock) has no past to smooth with: its first estimates pass as they are
        rest = self.min_cutoff_hz if time_s - self._start >= SMOOTH_WARMUP_S else math.inf
        cut = rest + self.beta * SMOOTH_ROOT_GAIN * self._root_speed
        self._root = self._root + _smoothing_factor(cut, dt) * step
        _smooth_rotations(self._rot, rot, self._rate, self._held, a_d, dt, rest,
                          self.beta * SMOOTH_LEVER_M, SMOOTH_RESET_RAD)
        self._t = float(time_s)
        return np.concatenate([self._root, matrix_to_euler_zyx(self._rot).ravel()])


class WalkRevision:
    """Holds tracked frames ``hold`` frames, and turns round those a walk later shows facing back.

    A silhouette tells front from back close to chance: a track's first steps, before
    :data:`WALK_FACING_WINDOW_S` of walk sets the front (:meth:`Tracker._choose_facing`),
    may face the wrong way (walking away from the camera at the start of a video, the
    subject is reported facing it). When the first frame of a track (the frames since the
    last without a person) comes whose front a walk set (:attr:`FrameResult.walk_yaw`),
    each held frame of that walk (within the window before it) facing more than 90
    degrees off the way it went is turned round (``turn_round``,
    :meth:`Tracker.turn_round`) where the twin faces within ``WALK_FACING_AGREE`` of it.
    Later walks are left to the tracker: by then the track's turning sets the front, and
    a dancer's steps backwards would turn a right front round.

    Parameters
    ----------
    hold : int
        Frames of delay (>= 0; 0 passes frames on as they come, revising none).
    turn_round : callable
        ``turn_round(result)`` sets ``result`` to its view twin.
    """

    def __init__(self, hold: int, turn_round: Callable[[FrameResult], None]) -> None:
        if hold < 0:
            raise ValueError(f"hold must be >= 0 frames, got {hold}")
        self.hold = int(hold)
        self._turn_round = turn_round
        self._items: list[tuple[FrameResult, object]] = []
        self._walked = False  # whether a walk set a front since the last frame without a person

    def push(self, result: FrameResult, payload: object = None) -> list[tuple[FrameResult, object]]:
        """Add the next frame's ``result`` (and a ``payload`` kept with it).

        Returns
        -------
        list of (FrameResult, payload)
            The frames now ready, in order.
        """
        if result.pose is None:
            self._walked = False
        elif result.walk_yaw is not None and not self._walked:
            self._walked = True
            for i in range(len(self._items) - 1, -1, -1):
                held, payload_i = self._items[i]
                if held.pose is None or result.time_s - held.time_s > WALK_FACING_WINDOW_S:
                    break
                if _angle(float(_forward_yaw(held.joints_3d[None])[0]) - result.walk_yaw) > math.pi / 2:
                    twin = replace(held)
                    self._turn_round(twin)
                    if _angle(float(_forward_yaw(twin.joints_3d[None])[0]) - result.walk_yaw) < WALK_FACING_AGREE:
                        self._items[i] = (twin, payload_i)
        self._items.append((result, payload))
        out = self._items[:max(0, len(self._items) - self.hold)]
        del self._items[:len(out)]
        return out

    def flush(self) -> list[tuple[FrameResult, object]]:
        """The frames still held."""
        out, self._items = self._items, []
        return out


class LagSmoother:
    """Fixed-lag smoothing of tracked frames: each frame comes out ``lag`` frames late, its
    pose the Gaussian-weighted mean of the raw poses from ``lag`` frames before it to ``lag``
    after (standard deviation ``lag / 3`` frames).

    For files, where latency costs nothing (BVH for animation): unlike the causal
    :class:`PoseSmoother`, the frames after a frame are used too, so the output neither lags
    the motion nor jitters. Frames without a person, and root steps of more than
    :data:`SMOOTH_RESET_M`, split the stream: a frame is smoothed with its own stretch only.
    Rotations are averaged as rotations (the weighted sum projected back onto the rotation
    group), each joint over the frames whose rotation of it lies within
    :data:`SMOOTH_RESET_RAD` of the window's most typical one (a front/back flip or one
    frame's estimate turned round is not averaged with the rest); frames whose body is
    turned round against the window's (the root rotation) are left out altogether, so a
    flip lands on its own frame and a one-frame flip is smoothed away.

    The depth is fitted again from the frames' own depth readings
    (:attr:`FrameResult.depth_reading_m`; :func:`local_depth`) with those after the frame
    too: the tracker's causal depth has only those before it, and the end of a line fitted
    to them is its least certain point. Where at least :data:`DEPTH_FIT_MIN_SHARE` of
    the window's frames have a reading, every frame of it is moved along its ground line
    (:attr:`FrameResult.depth_axis`) to the depth fitted at the frame out before the poses
    are averaged.

    Parameters
    ----------
    lag : int
        Frames of delay (>= 0; 0 passes frames on as they come).
    report : callable
        ``report(result, pose)`` sets ``result``'s pose, root and joints from a world pose
        (78,) (:meth:`Tracker.report`).
    """

    def __init__(self, lag: int, report: Callable[[FrameResult, np.ndarray], None]) -> None:
        if lag < 0:
            raise ValueError(f"lag must be >= 0 frames, got {lag}")
        self.lag = int(lag)
        self._report = report
        # (result, payload, stretch, the result as it came: its pose raw after the result's is smoothed)
        self._items: list[tuple[FrameResult, object, int, FrameResult]] = []
        self._next = 0  # index in _items of the next frame out
        self._stretch = 0

    def push(self, result: FrameResult, payload: object = None) -> list[tuple[FrameResult, object]]:
        """Add the next frame's raw ``result`` (and a ``payload`` kept with it, e.g. the frame).

        Returns
        -------
        list of (FrameResult, payload)
            The frames now ready, in order, their poses smoothed.
        """
        if result.pose is None:
            self._stretch += 1
        elif self._items:
            last = self._items[-1][0]
            if last.pose is None or np.linalg.norm(result.pose[:3] - last.pose[:3]) > SMOOTH_RESET_M:
                self._stretch += 1
        self._items.append((result, payload, self._stretch, replace(result)))
        out = []
        while len(self._items) - 1 - self._next >= self.lag:
            out.append(self._emit())
        return out

    def flush(self) -> list[tuple[FrameResult, object]]:
        """The frames still held, smoothed with what came after them."""
        out = []
        while self._next < len(self._items):
            out.append(self._emit())
        return out

    def _emit(self) -> tuple[FrameResult, object]:
        c = self._next
        res, payload, stretch, _ = self._items[c]
        lo = max(0, c - self.lag)
        if res.pose is not None and self.lag > 0:
            window = [(i - c, raw) for i, (_, _, k, raw) in enumerate(self._items[lo:c + self.lag + 1], lo)
                      if k == stretch]
            offsets = np.array([o for o, _ in window], np.float64)
            weights = np.exp(-0.5 * (offsets / (self.lag / 3.0)) ** 2)
            poses = np.stack([r.pose for _, r in window])
            z = np.array([np.nan if r.depth_reading_m is None else r.depth_reading_m for _, r in window])
            has = np.isfinite(z)
            if has.sum() >= DEPTH_FIT_MIN_SHARE * (2 * self.lag + 1):
                t = offsets[has]
                fitted = local_depth(t, z[has], np.exp(-0.5 * (t / (DEPTH_FIT_SIGMA * self.lag)) ** 2))
                for k, (_, r) in enumerate(window):
                    if r.depth_axis is not None:
                        poses[k, :3] += (fitted - r.depth_m) * r.depth_axis
            self._report(res, smooth_poses(poses, weights))
        self._next += 1
        # keep the frames the next ones' windows reach back to
        drop = max(0, self._next - self.lag)
        if drop:
            del self._items[:drop]
            self._next -= drop
        return res, payload


def smooth_poses(poses: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean of world poses, rotations averaged as rotations (see :class:`LagSmoother`).

    Parameters
    ----------
    poses : (N, 78) float ndarray
        Metres and radians.
    weights : (N,) float ndarray
        Non-negative, not all zero.

    Returns
    -------
    (78,) float64 ndarray
    """
    poses = np.asarray(poses, np.float64)
    w = np.asarray(weights, np.float64)
    if poses.ndim != 2 or poses.shape[1] != POSE_DIM or w.shape != poses.shape[:1] or not (w >= 0).all() \
            or not w.sum() > 0:
        raise ValueError(f"need (N, {POSE_DIM}) poses and (N,) non-negative weights, got {poses.shape}, {w.shape}")
    rot = euler_zyx_to_matrix(poses[:, 3:].reshape(len(poses), -1, 3))  # (N, J, 3, 3)
    mean, w_frames = _rotation_means(rot, w, 1.0 + 2.0 * math.cos(SMOOTH_RESET_RAD))
    root = (w_frames[:, None] * poses[:, :3]).sum(axis=0) / w_frames.sum()
    return np.concatenate([root, matrix_to_euler_zyx(mean).ravel()])


@numba.njit(cache=True)
def _near_typical(sim, j, wt, limit):  # pragma: no cover - numba
    # frames within the limit of joint j's most typical weighted frame (the first of equals)
    n = wt.size
    best, typical = -np.inf, 0
    for i in range(n):
        if wt[i] > 0:
            score = 0.0
            for k in range(n):
                score += sim[j, i, k] * wt[k]
            if score > best:
                best, typical = score, i
    return sim[j, typical] > limit


@numba.njit(cache=True)
def _rotation_means(rot, w, limit):  # pragma: no cover - numba
    # smooth_poses' rotations: (J, 3, 3) means and the frames' weights after the root's check
    n, nj = rot.shape[0], rot.shape[1]
    # similarity of each pair of frames per joint: trace(Ri^T Rk), over ``limit`` within the reset angle
    sim = np.empty((nj, n, n))
    for j in range(nj):
        for i in range(n):
            for k in range(i, n):
                acc = 0.0
                for a in range(3):
                    for b in range(3):
                        acc += rot[i, j, a, b] * rot[k, j, a, b]
                sim[j, i, k] = acc
                sim[j, k, i] = acc
    w_frames = w * _near_typical(sim, 0, w, limit)  # frames turned round against the window leave altogether
    out = np.empty((nj, 3, 3))
    for j in range(nj):
        wj = w_frames * _near_typical(sim, j, w_frames, limit)
        m = np.zeros((3, 3))
        for i in range(n):
            for a in range(3):
                for b in range(3):
                    m[a, b] += wj[i] * rot[i, j, a, b]
        u, _, vt = np.linalg.svd(m)
        r = u @ vt
        u[:, 2] *= np.sign(np.linalg.det(r))
        out[j] = u @ vt
    return out, w_frames


def local_depth(offsets: np.ndarray, depths: np.ndarray, weights: np.ndarray) -> float:
    """The depth at offset 0 of a robust weighted straight-line fit to depth readings.

    Iteratively reweighted least squares with Huber weights: a reading more than
    :data:`DEPTH_FIT_HUBER` robust standard deviations (1.4826 times the median absolute
    residual, at least :data:`DEPTH_FIT_NOISE_M`) off the line, or :data:`DEPTH_FIT_FAR`
    times less further away, counts for less, so a lost foot's or a raised hand's reading
    does not bend it.

    Parameters
    ----------
    offsets : (N,) float ndarray
        Time from the point fitted, in frames or seconds alike (negative: before it).
    depths : (N,) float ndarray
        Camera depths, metres.
    weights : (N,) float ndarray
        Non-negative, not all zero.

    Returns
    -------
    float
        Metres.
    """
    return float(_local_depth(np.ascontiguousarray(offsets, np.float64), np.ascontiguousarray(depths, np.float64),
                              np.ascontiguousarray(weights, np.float64), DEPTH_FIT_ITERATIONS, DEPTH_FIT_NOISE_M,
                              DEPTH_FIT_FAR, DEPTH_FIT_HUBER))


@numba.njit(cache=True)
def _local_depth(t, z, w0, iterations, floor, far, huber):  # pragma: no cover - numba
    w = w0.copy()
    r = np.empty_like(z)
    a = 0.0
    for _ in range(iterations):
        # weighted least squares of z = a + b t, in closed form
        sw = st = stt = sz = stz = 0.0
        for i in range(t.size):
            sw += w[i]
            st += w[i] * t[i]
            stt += w[i] * t[i] * t[i]
            sz += w[i] * z[i]
            stz += w[i] * t[i] * z[i]
        det = sw * stt - st * st
        if det > 1e-12 * max(sw * stt, 1e-300):
            a, b = (stt * sz - st * stz) / det, (sw * stz - st * sz) / det
        else:  # the readings of one frame: their mean
            a, b = sz / sw, 0.0
        for i in range(t.size):
            r[i] = z[i] - (a + b * t[i])
        noise = max(1.4826 * np.median(np.abs(r)), floor)
        for i in range(t.size):
            e = far * r[i] if r[i] > 0 else -r[i]
            w[i] = w0[i] / max(1.0, e / (huber * noise))
    return a


@numba.njit(cache=True)
def _smoothing_factor(cutoff_hz, dt):  # pragma: no cover - numba
    """Share of a new sample a first-order low-pass at ``cutoff_hz`` takes after ``dt`` s (1 at inf)."""
    return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff_hz * dt))


@numba.njit(cache=True)
def _smooth_rotations(rot, new, rate, held, a_d, dt, min_cutoff, gain, reset):  # pragma: no cover - numba
    """One 1-euro step of (J, 3, 3) rotations ``rot`` towards ``new``, in place (``rate``: rad/s;
    ``held``: a jump seen in the last frame and not yet taken)."""
    for j in range(rot.shape[0]):
        r = rot[j].T @ new[j]  # from the smoothed rotation to the new one
        c = min(max(0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0), -1.0), 1.0)
        theta = math.acos(c)
        if theta > reset:
            # a jump: held for one frame, taken if the next frame still has it (a flip, not a glitch)
            if held[j]:
                rot[j] = new[j]
                rate[j] = 0.0
            held[j] = not held[j]
            continue
        held[j] = False
        rate[j] += a_d * (theta / dt - rate[j])
        if theta < 1e-12:
            continue
        a = _smoothing_factor(min_cutoff + gain * rate[j], dt)
        s = 2.0 * math.sin(theta)
        kx, ky, kz = (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
        phi = a * theta
        sp, cp = math.sin(phi), 1.0 - math.cos(phi)
        # Rodrigues: I + sin(phi) K + (1 - cos(phi)) K^2 about the unit axis k
        step = np.array([
            [1.0 - cp * (ky * ky + kz * kz), -sp * kz + cp * kx * ky, sp * ky + cp * kx * kz],
            [sp * kz + cp * kx * ky, 1.0 - cp * (kx * kx + kz * kz), -sp * kx + cp * ky * kz],
            [-sp * ky + cp * kx * kz, sp * kx + cp * ky * kz, 1.0 - cp * (kx * kx + ky * ky)]])
        rot[j] = rot[j] @ step


class HeightGauge:
    """Standing height of a subject, metres, from single silhouettes seen by a camera.

    The lowest pixel gives a ground point, corrected by where that pixel falls for a model
    standing upright at a known place (the toes reach forward and the soles' front edge is
    what the camera sees lowest); the top pixel's ray is met with the vertical plane
    through the subject's feet facing the camera.

    Parameters
    ----------
    camera : Camera
        Any resolution; silhouettes are measured at ``TRACK_RESOLUTION`` as the camera
        turned level sees them (:attr:`level`).
    """

    def __init__(self, camera: Camera) -> None:
        from .body import select_body

        self.level = LevelView(camera.scaled(*TRACK_RESOLUTION))
        self.cam = self.level.camera
        foot = foot_pixels(standing_silhouette(select_body(height=1.70), self.cam)[None])[0]
        anchor, _ = canonical_anchor(self.cam)
        self._toe = self.cam.ground_point(foot) - anchor if np.all(np.isfinite(foot)) else np.zeros(3)

    def __call__(self, mask: np.ndarray, toe_m: float | None = None) -> float | None:
        """Height in metres of the (240, 320) bool silhouette ``mask`` (level: :attr:`level`
        of the camera's), or None where the silhouette is too small or touches the picture's
        top or bottom edge.

        ``toe_m``: where the lowest pixel's ground point lies from the subject's root along
        the camera's horizontal viewing direction, metres (negative: nearer; seen from behind
        it is the heels, not the toes, :func:`contact_by_heading`); default: that of the 1.70 m
        model standing facing the camera."""
        ends = _extents(mask, self.level)
        if ends is None:
            return None
        foot, top = ends
        toe = self._toe if toe_m is None else toe_m * _horizontal(self.cam.R[2])
        g = self.cam.ground_point(foot) - toe
        if not np.all(np.isfinite(g)):
            return None
        c = self.cam.center
        n = _horizontal(c - g)
        d = self.cam.pixel_ray(top)
        denom = d @ n
        if abs(denom) < 1e-9:
            return None
        h = float((c + ((g - c) @ n) / denom * d)[1])
        return h if 0.3 < h < 3.0 else None


def _extents(mask: np.ndarray, level: LevelView | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Lowest pixel (:func:`foot_pixels`) and top pixel (the top row's middle, at its upper
    edge), (u, v) each, of a silhouette with 10 or more rows of 2 pixels that touches neither
    the picture's top (within a row) nor its bottom row (those of ``level``'s picture where
    given, else the array's); else None."""
    rows = np.flatnonzero(mask.sum(axis=1) >= 2)
    if rows.size < 10:
        return None
    low, high = np.flatnonzero(mask[rows[-1]]), np.flatnonzero(mask[rows[0]])
    if level is None:
        near_edge = rows[-1] >= mask.shape[0] - 1 or rows[0] <= 1
    else:
        near_edge = min(level.rows_below(u, rows[-1]) for u in (low[0], low[-1])) <= 0 \
            or min(level.rows_above(u, rows[0]) for u in (high[0], high[-1])) <= 1
    if near_edge:
        return None
    top = np.array([high.mean(), rows[0] - 0.5])
    return foot_pixels(mask[None])[0], top


def at_picture_side(mask: np.ndarray) -> bool:
    """Whether silhouette ``mask`` (H, W) bool touches the picture's left or right edge."""
    return bool(mask[:, 0].any() or mask[:, -1].any())


def head_on_top(mask: np.ndarray, metres_per_px: float) -> bool:
    """Whether the top of a silhouette may be a head, not a hand raised over it.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        A non-empty silhouette.
    metres_per_px : float
        Size of a pixel at the subject's distance.

    Returns
    -------
    bool
        False when the top ``HEAD_DEPTH_M`` of the silhouette falls apart into separate
        pieces (both hands up) or is one piece at most ``HAND_SPAN_M`` wide more than
        ``HEAD_OFFSET_M`` from the silhouette's median column (one hand up); True otherwise
        (a body bent over shows its back or head on top, wide or off-centre).
    """
    rows = np.flatnonzero(mask.any(axis=1))
    n = max(1, int(round(HEAD_DEPTH_M / metres_per_px)))
    cols = mask[rows[0]:rows[0] + n].any(axis=0)
    on = np.flatnonzero(cols)
    if np.any(np.diff(on) > 1):
        return False
    span = (on[-1] - on[0] + 1) * metres_per_px
    offset = abs(0.5 * (on[0] + on[-1]) - median_column(mask)) * metres_per_px
    return bool(span > HAND_SPAN_M or offset <= HEAD_OFFSET_M)


def sideways(mask: np.ndarray, px: int, *, keep_top: int = 0) -> np.ndarray:
    """``mask`` (H, W) bool with each row's runs thinned by ``px`` pixels at each end (widened if negative).

    Sideways only: clothes widen the limbs and the body but leave the soles, which place
    the subject, where they are. The ``keep_top`` rows from the silhouette's top (a head
    and neck, bare) stay as they are, and a run keeps at least :data:`SIDEWAYS_MIN_PX` of
    its width (a foot seen from the front, a hand), so no row empties and the silhouette's
    top and bottom stay; an end at the picture's edge, where the body goes on, stays too.
    """
    if abs(px) > GIRTH_MAX_PX:
        raise ValueError(f"px must be within +-{GIRTH_MAX_PX}, got {px}")
    if px == 0:
        return mask
    return _sideways(np.ascontiguousarray(mask, dtype=np.bool_), int(px), SIDEWAYS_MIN_PX, int(keep_top))


@numba.njit(cache=True)
def _sideways(mask, px, min_width, keep_top):  # pragma: no cover - numba
    h, w = mask.shape
    out = np.zeros_like(mask)
    top = h
    for y in range(h):
        if top == h and mask[y].any():
            top = y
        if y < top + keep_top:
            out[y] = mask[y]
            continue
        x = 0
        while x < w:
            if not mask[y, x]:
                x += 1
                continue
            a = x
            while x < w and mask[y, x]:
                x += 1
            b = x
            ends = (a > 0) + (b < w)  # ends inside the picture, which move
            g = min(px, max((b - a - min_width) // max(ends, 1), 0)) if px > 0 else px
            lo = a if a == 0 else max(a + g, 0)
            hi = b if b == w else min(b - g, w)
            out[y, lo:hi] = True
    return out


def _horizontal(v: np.ndarray) -> np.ndarray:
    """(3,) unit vector of ``v`` with its vertical (y) part removed."""
    h = np.array([v[0], 0.0, v[2]], dtype=np.float64)
    return h / max(float(np.linalg.norm(h)), 1e-9)


def median_column(mask: np.ndarray) -> float:
    """Median column (pixels) of the True pixels of a non-empty (H, W) bool ``mask``.

    Equal to ``np.median(np.nonzero(mask)[1])``, from the column counts.
    """
    return _median_column(np.asarray(mask, bool))


@numba.njit(cache=True)
def _median_column(mask):  # pragma: no cover - numba
    h, w = mask.shape
    counts = np.zeros(w, np.int64)
    for v in range(h):
        for u in range(w):
            if mask[v, u]:
                counts[u] += 1
    n = counts.sum()
    # the columns of the ((n - 1) // 2)-th and (n // 2)-th pixels in column order
    lo, hi, seen = -1, -1, 0
    for u in range(w):
        seen += counts[u]
        if lo < 0 and seen > (n - 1) // 2:
            lo = u
        if seen > n // 2:
            hi = u
            break
    return 0.5 * (lo + hi)


def standing_silhouette(body, cam: Camera, turn: np.ndarray | float = 0.0, *,
                        ground: np.ndarray | None = None) -> np.ndarray:
    """Silhouettes of ``body`` standing upright, arms down, at the canonical place.

    Parameters
    ----------
    body : BodyModel
    cam : Camera
    turn : float or (N,) float ndarray
        Heading relative to facing the camera, radians (positive turns about +y).
    ground : (3,) float ndarray, optional
        World ground point to stand on instead, metres (facing the camera from there).

    Returns
    -------
    (H, W) bool ndarray, or (N, H, W) for an array ``turn``.
    """
    from .mocap import heading, set_heading

    anchor, facing = canonical_anchor(cam)
    if ground is not None:
        anchor = np.asarray(ground, np.float64)
        facing = yaw_to_camera(cam, anchor)
    turns = np.atleast_1d(np.asarray(turn, np.float64))
    pose = standing_pose(body.skeleton, arm_down_deg=70.0)
    pose[0], pose[2] = anchor[0], anchor[2]
    poses = np.repeat(pose[None], turns.size, axis=0)
    poses = put_on_floor(body, set_heading(poses, heading(poses) + facing + turns), per_frame=True)
    masks = render_silhouettes(body, poses, cam)
    return masks if np.ndim(turn) else masks[0]


def contact_by_heading(body, cam: Camera, n: int = CONTACT_HEADINGS) -> np.ndarray:
    """Where the lowest pixel's ground point lies from the root of ``body`` standing upright.

    Parameters
    ----------
    body : BodyModel
    cam : Camera
    n : int
        Headings ``2 pi k / n`` from facing the camera.

    Returns
    -------
    (n,) float64 ndarray
        Metres along the camera's horizontal viewing direction (negative: nearer the camera),
        at the canonical place: the toes' front facing the camera, a foot's side seen from
        the side, the heels from behind, each with the ray's run down to the ground.
    """
    anchor, _ = canonical_anchor(cam)
    view = _horizontal(cam.R[2])
    feet = foot_pixels(standing_silhouette(body, cam, 2 * np.pi * np.arange(n) / n))
    ground = np.array([cam.ground_point(f) if np.all(np.isfinite(f)) else anchor for f in feet])
    along = (ground - anchor) @ view
    return np.where(np.isfinite(along), along, 0.0)


def typical_contact(tree: PoseTree, view: np.ndarray, root_height_m: float, fallback: np.ndarray) -> np.ndarray:
    """Where the lowest pixel's ground point lies from the root, by heading, over the tree's
    poses standing upright on both feet (see ``CONTACT_FEET_DOWN_M``).

    People stand otherwise than the body model's standing pose (:func:`contact_by_heading`):
    the database's poses seen side on have the near foot's edge 5 cm less before the root,
    from the front their toes 2 cm more. Per heading ``2 pi k / n`` the mean of the middle
    half of the poses turned within ``1.5 pi / n`` of it; a heading with fewer than
    ``CONTACT_MIN_POSES`` keeps ``fallback``'s.

    Parameters
    ----------
    tree : PoseTree
    view : (3,) float ndarray
        The camera's horizontal viewing direction, unit.
    root_height_m : float
        The body's standing root height.
    fallback : (n,) float ndarray
        Metres, by heading (:func:`contact_by_heading`).

    Returns
    -------
    (n,) float64 ndarray
        Metres along ``view`` (negative: nearer the camera).
    """
    n = len(fallback)
    joints = tree.joints.astype(np.float64)
    root = tree.poses[:, :3].astype(np.float64)
    along = ((tree.contact.astype(np.float64) - root) * [1.0, 0.0, 1.0]) @ view
    yaw = _forward_yaw(joints) - tree.facing_yaw
    ankles = [CONTRACT_NAMES.index("left_ankle"), CONTRACT_NAMES.index("right_ankle")]
    standing = (joints[:, ankles, 1] < CONTACT_FEET_DOWN_M).all(axis=1) & (root[:, 1] > CONTACT_UPRIGHT * root_height_m)
    out = np.asarray(fallback, np.float64).copy()
    for k in range(n):
        near = standing & (np.abs(wrap_angles(yaw - 2 * np.pi * k / n)) < 1.5 * np.pi / n)
        if near.sum() >= CONTACT_MIN_POSES:
            v = along[near]
            lo, hi = np.percentile(v, [25, 75])
            out[k] = v[(v >= lo) & (v <= hi)].mean()
    return out


def _moves_with(body, joint: str) -> np.ndarray:
    """(T,) bool: the triangles of ``body`` that move with ``joint``'s angles."""
    return _descendants(INDEX[joint])[body.vertex_joint[body.triangles]].any(axis=1)


def _group_bits(groups: list[np.ndarray]) -> np.ndarray:
    """(T,) uint8 with bit k set for the triangles in (T,) bool ``groups[k]`` (at most eight)."""
    bits = np.zeros(groups[0].shape, np.uint8)
    for k, g in enumerate(groups):
        bits |= g.astype(np.uint8) << k
    return bits


def arm_library(body, poses: np.ndarray, limb: str, *, batch: int = 8192
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The distinct postures of one arm among ``poses``, in groups (see ``ARM_LIBRARY_CELL_M``).

    Postures are told apart by the elbow and the wrist of ``body`` standing upright with the
    arm's angles (:data:`LIMB_CHANNELS`), from the root of the clavicle, on a grid of
    ``ARM_LIBRARY_CELL_M`` cells (the first posture of each cell stays); groups are cells of
    ``ARM_GROUP_CELL_M``, each stood for by its posture nearest the cell's middle.

    Parameters
    ----------
    body : BodyModel
    poses : (N, 78) float ndarray
    limb : {"left arm", "right arm"}

    Returns
    -------
    angles : (M, C) float64 ndarray
        The arm's channels of each distinct posture, radians.
    group : (M,) int64 ndarray
        Each posture's group, ``0 .. G-1``.
    reps : (G,) int64 ndarray
        The posture that stands for each group.
    """
    joints = LIMBS[limb]
    ch = LIMB_CHANNELS[list(LIMBS).index(limb)]
    arms = np.asarray(poses, np.float64)[:, ch]
    arms = arms[np.sort(_first_rows(arms)[0])]
    upright = neutral_pose(root_height_m=body.root_height_m)
    feats = []
    for lo in range(0, len(arms), batch):
        p = np.repeat(upright[None], len(arms[lo:lo + batch]), axis=0)
        p[:, ch] = arms[lo:lo + batch]
        pos = forward_kinematics(body.skeleton, p)[0]
        root = pos[:, INDEX[joints[0]]]
        feats.append(np.concatenate([pos[:, INDEX[joints[2]]] - root, pos[:, INDEX[joints[3]]] - root], axis=1))
    f = np.concatenate(feats) if feats else np.zeros((0, 6))
    first = np.sort(_first_rows(np.floor(f / ARM_LIBRARY_CELL_M).astype(np.int64))[0])
    cells = np.floor(f[first] / ARM_GROUP_CELL_M)
    _, group = _first_rows(cells.astype(np.int64))
    # each group's posture nearest the middle of its cell stands for it
    off_centre = np.linalg.norm(f[first] - (cells + 0.5) * ARM_GROUP_CELL_M, axis=1)
    order = np.lexsort((off_centre, group))
    reps = order[np.r_[True, np.diff(group[order]) != 0]]
    return arms[first], group, reps


def arm_libraries_of(tree: PoseTree) -> list:
    """:func:`arm_library` of the left and the right arm of ``tree``'s body and poses."""
    body = get_body(tree.body_id)
    return [arm_library(body, tree.poses, limb) for limb in ("left arm", "right arm")]


def _first_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows of 2-D ``a`` (bytewise): the index of each one's first row, and each row's distinct row.

    Returns
    -------
    first : (K,) int64 ndarray
    inverse : (N,) int64 ndarray
        Values ``0 .. K-1``, indexing ``first``.
    """
    a = np.ascontiguousarray(a)
    rows = a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    return first.astype(np.int64), inverse.reshape(-1).astype(np.int64)


def _submesh(body, triangles: np.ndarray):
    """``body`` cut down to the selected (T,) bool ``triangles`` and the vertices they use."""
    from dataclasses import replace

    tris = body.triangles[triangles]
    used, inverse = np.unique(tris, return_inverse=True)  # only the vertices in use get posed
    return replace(body, vertices_local=body.vertices_local[used], vertex_joint=body.vertex_joint[used],
                   normals_local=body.normals_local[used],
                   triangles=inverse.reshape(tris.shape).astype(body.triangles.dtype),
                   triangle_part=body.triangle_part[triangles])


def _angle(a: float) -> float:
    """Size of an angle difference, radians in [0, pi]."""
    return abs(float(wrap_angles(a)))


def view_twin(joints: np.ndarray, pose: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The body reflected front to back: same silhouette, the other side facing the camera.

    The reflection is through the vertical plane through the root with horizontal unit
    ``normal`` (the viewing direction); left and right exchange roles, so the joints keep
    their meaning. Seen from the camera (orthographically) the twin's silhouette is the
    body's own.

    Parameters
    ----------
    joints : (15, 3) float ndarray
        Contract joints, world metres.
    pose : (78,) float ndarray
        The pose vector, its root at ``pose[:3]``.
    normal : (3,) float ndarray
        Unit, horizontal.

    Returns
    -------
    joints : (15, 3) float64 ndarray
    pose : (78,) float64 ndarray
    """
    from .mocap import rotate_heading

    root = np.asarray(pose[:3], float)
    n = np.asarray(normal, float)
    rel = np.asarray(joints, float) - root
    out_joints = (rel - 2.0 * (rel @ n)[:, None] * n + root)[MIRROR_CONTRACT]
    q = np.asarray(pose, float).copy()
    q[:3] = 0.0
    # reflection with normal R_y(a) x = R_y(2a) applied after the reflection x -> -x
    a = math.atan2(-n[2], n[0])
    q = rotate_heading(mirror_poses(q[None]), 2.0 * a)[0]
    q[:3] = root
    return out_joints, q


def estimate_height(masks: list[np.ndarray], camera: Camera) -> float | None:
    """Subject height in metres from upright silhouettes (240x320) seen by ``camera``.

    The median of :class:`HeightGauge` over the frames, or None when no frame measures.
    """
    gauge = HeightGauge(camera)
    hs = [h for h in (gauge(gauge.level(m)) for m in masks) if h is not None]
    return float(np.median(hs)) if hs else None


#: :func:`calibrate_camera`: fewest frames showing the subject whole and upright.
CALIBRATION_MIN_FRAMES = 5


def upright_extents(masks: list[np.ndarray], subject_height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and top pixels (u, v) of the silhouettes that show a subject whole and upright.

    Parameters
    ----------
    masks : list of (240, 320) bool ndarray
    subject_height_m : float
        For the head test (:func:`head_on_top`), the metres a pixel spans at the subject.

    Returns
    -------
    feet, tops : (N, 2) float ndarray
        Of the N silhouettes that touch no edge of the picture and have the head on top: the
        lowest pixel (:func:`foot_pixels`) and the top row's middle, at the row's upper edge.
    """
    feet, tops = [], []
    for mask in masks:
        ends = _extents(mask)
        if ends is None or at_picture_side(mask):
            continue
        rows = np.flatnonzero(mask.sum(axis=1) >= 2)
        if head_on_top(mask, subject_height_m / (rows[-1] - rows[0] + 1)) and np.all(np.isfinite(ends[0])):
            feet.append(ends[0])
            tops.append(ends[1])
    return np.array(feet, np.float64).reshape(-1, 2), np.array(tops, np.float64).reshape(-1, 2)


def calibrate_camera(masks: list[np.ndarray], lens: Camera, body, *, subject_height_m: float | None = None,
                     camera_height_m: float | None = None) -> CameraFit:
    """The camera's height and pitch from silhouettes of a subject standing or walking upright.

    The body model standing facing the camera gives where the lowest pixel's ground point
    lies before the head and how high the top pixel reaches (:func:`top_heights`), first as
    the level default camera sees it, then as the camera fitted to that sees it, and
    :func:`treemocap.camera.fit_camera` fits the frames to them.

    Parameters
    ----------
    masks : list of (240, 320) bool ndarray
        Silhouettes at the tracking resolution.
    lens : Camera
        The camera's intrinsics at the input's resolution (its pose is not used).
    body : BodyModel
        The subject's body model; ``subject_height_m`` (default: the model's) scales it.
    camera_height_m : float, optional
        Known camera height (else fitted).

    Returns
    -------
    CameraFit
        Its camera has ``lens``'s resolution.

    Raises
    ------
    ValueError
        Where fewer than :data:`CALIBRATION_MIN_FRAMES` silhouettes show the subject whole
        and upright.
    """
    scale = 1.0 if subject_height_m is None else subject_height_m / body.height_m
    small = lens.scaled(*TRACK_RESOLUTION)
    feet, tops = upright_extents(masks, body.height_m * scale)
    if len(feet) < CALIBRATION_MIN_FRAMES:
        raise ValueError(f"{len(feet)} of {len(masks)} frames show the subject whole and upright "
                         f"(at least {CALIBRATION_MIN_FRAMES} needed)")
    height, pitch = DEFAULT_HEIGHT_M, 0.0
    toe_m = top_m = None
    for _ in range(2):
        cam = placed(small, height, pitch)
        standing = standing_silhouette(body, cam)
        foot, top = upright_extents([standing], body.height_m)
        if len(foot):  # else (a steep view) keep the level camera's
            toe_m = float(-((cam.ground_point(foot[0]) - canonical_anchor(cam)[0]) @ _horizontal(cam.R[2])))
            top_m = float(top_heights(cam, foot, top, toe_m)[0][0])
        if toe_m is None:
            raise ValueError("the body model standing is not seen whole by the default camera")
        fit = fit_camera(feet, tops, small, subject_top_m=top_m * scale, toe_m=toe_m * scale,
                         camera_height_m=camera_height_m)
        height, pitch = fit.height_m, fit.pitch_deg
    return replace(fit, camera=placed(lens, height, pitch))
