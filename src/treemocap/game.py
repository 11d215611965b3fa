"""The ninja game: a pygame loop fed by a pose stream.

The player's body drives an avatar: it mirrors the tracked pose live, turns into a ninja on
``transform``, throws a fire ring on ``swing_right_arm`` and calls down lightning on
``raise_lower_arms``; the opponent attacks with a high throw (avoided by ``crouch``) and a
low sweep (avoided by ``side_step``), each announced by a warning before it lands.

Pose streams are :class:`PoseSource` objects polled by the game loop, which never blocks on
pose estimation: a live tracker runs in a worker thread and hands its frames over through a
queue, the loop draws at its own rate with the newest pose and runs every frame through the
gesture recogniser. Game rules live in :class:`GameState` (pure, advanced by
``step(dt, gestures, pose)``); drawing is separate (:func:`draw`).

Convention: the avatar is drawn as a mirror image, from the world x (subject's left when
facing the default camera) and y (up) of the joints, in an orthographic front view.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, NamedTuple, Protocol, Sequence

import numpy as np

from .gestures import GESTURES, GestureConfig, GestureRecognizer, read_poses_jsonl
from .skeleton import CONTRACT_NAMES

log = logging.getLogger(__name__)

#: Window size (pixels) and frame rate of the game loop.
SCREEN_SIZE = (960, 540)
GAME_FPS = 60.0
#: Drawing scale (pixels per metre), ground line (pixel row) and the two fighters' columns.
PX_PER_M = 190.0
GROUND_ROW = 470
PLAYER_COL = 270
OPPONENT_COL = 730
#: Keys of ``--keyboard`` play (pygame key names) and the gesture each stands for.
KEY_GESTURES = {"t": "transform", "down": "crouch", "left": "side_step", "right": "side_step",
                "space": "swing_right_arm", "up": "raise_lower_arms"}
#: Attack kinds and the gesture that avoids each.
DODGES = {"high": "crouch", "low": "side_step"}
#: Player attacks: gesture -> projectile kind.
SPELLS = {"swing_right_arm": "fire_ring", "raise_lower_arms": "lightning"}

#: A neutral standing pose (15 contract joints, metres) for keyboard play.
STANDING_JOINTS = np.array([
    [0.0, 0.98, 0.0], [0.0, 1.21, 0.0], [0.0, 1.43, 0.0],
    [0.2, 1.26, 0.0], [0.23, 0.99, 0.0], [0.25, 0.8, 0.0],
    [-0.2, 1.26, 0.0], [-0.23, 0.99, 0.0], [-0.25, 0.8, 0.0],
    [0.09, 0.87, 0.0], [0.09, 0.45, 0.0], [0.09, 0.04, 0.0],
    [-0.09, 0.87, 0.0], [-0.09, 0.45, 0.0], [-0.09, 0.04, 0.0]])
BONES = (("pelvis", "neck"), ("neck", "head"), ("neck", "left_shoulder"),
         ("neck", "right_shoulder"), ("left_shoulder", "left_elbow"),
         ("left_elbow", "left_wrist"), ("right_shoulder", "right_elbow"),
         ("right_elbow", "right_wrist"), ("pelvis", "left_hip"), ("pelvis", "right_hip"),
         ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
         ("right_knee", "right_ankle"))
_J = {n: i for i, n in enumerate(CONTRACT_NAMES)}


# --- pose sources --------------------------------------------------------------------------

class PoseSample(NamedTuple):
    """One frame of a pose stream.

    ``joints`` is a ``(15, 3)`` float array of contract joints in world metres, or None when
    no person was found; ``fps`` is the source's frame rate as measured so far.
    """

    frame: int
    time_s: float
    joints: np.ndarray | None
    fps: float


class PoseSource(Protocol):
    """Where the game gets poses from; ``poll`` never blocks."""

    def poll(self, now_s: float) -> list[PoseSample]:
        """Samples that became available since the last call, oldest first.

        ``now_s`` is the game's clock (seconds since the game started); a replay uses it to
        release frames at their own time stamps, a live source ignores it.
        """
        ...

    @property
    def finished(self) -> bool:
        """True once the source has nothing more to give."""
        ...

    def close(self) -> None: ...


class _RateMeter:
    """Frames per second over a sliding window of time stamps."""

    def __init__(self, window: int = 30) -> None:
        self._times: deque[float] = deque(maxlen=window)

    def tick(self, t: float) -> float:
        self._times.append(t)
        if len(self._times) < 2 or self._times[-1] <= self._times[0]:
            return 0.0
        return (len(self._times) - 1) / (self._times[-1] - self._times[0])


class ReplaySource:
    """A recorded POSES.jsonl replayed at its own time stamps.

    Parameters
    ----------
    path : str or Path
        POSES.jsonl (see the contract); read whole on construction.
    speed : float
        Playback speed (2 = twice as fast).
    """

    def __init__(self, path: str | Path, *, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.frames = read_poses_jsonl(path)
        if not self.frames:
            raise ValueError(f"{path}: no frames")
        self.speed = float(speed)
        self._next = 0
        self._meter = _RateMeter()
        self._t0 = self.frames[0].time_s

    def poll(self, now_s: float) -> list[PoseSample]:
        out = []
        while (self._next < len(self.frames)
               and self.frames[self._next].time_s - self._t0 <= now_s * self.speed):
            f = self.frames[self._next]
            out.append(PoseSample(f.frame, f.time_s, f.joints, self._meter.tick(f.time_s)))
            self._next += 1
        return out

    @property
    def finished(self) -> bool:
        return self._next >= len(self.frames)

    def close(self) -> None:
        self._next = len(self.frames)


class _Stop(Exception):
    """Raised inside a producer's callback to end it when the source is closed."""


class ThreadedPoseSource:
    """Runs a blocking pose producer in a worker thread and queues its frames.

    Parameters
    ----------
    produce : callable
        ``produce(emit)`` runs until its input ends, calling ``emit(frame, time_s, joints)``
        for every frame (``joints`` a ``(15, 3)`` array or None). ``emit`` raises an internal
        exception once :meth:`close` was called; ``produce`` should let it propagate.
    """

    def __init__(self, produce: Callable[[Callable[[int, float, np.ndarray | None], None]], None]
                 ) -> None:
        self._queue: queue.SimpleQueue[PoseSample] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._error: BaseException | None = None
        self._meter = _RateMeter()
        self._thread = threading.Thread(target=self._run, args=(produce,), daemon=True,
                                        name="treemocap-poses")
        self._thread.start()

    def _emit(self, frame: int, time_s: float, joints: np.ndarray | None) -> None:
        if self._stop.is_set():
            raise _Stop
        fps = self._meter.tick(time.monotonic())
        j = None if joints is None else np.asarray(joints, dtype=np.float64).reshape(len(CONTRACT_NAMES), 3)
        self._queue.put(PoseSample(int(frame), float(time_s), j, fps))

    def _run(self, produce) -> None:
        try:
            produce(self._emit)
        except _Stop:
            pass
        except BaseException as e:  # handed to the game loop, which re-raises it
            self._error = e
        finally:
            self._done.set()

    def poll(self, now_s: float) -> list[PoseSample]:
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                break
        if self._error is not None and not out:
            raise self._error
        return out

    @property
    def finished(self) -> bool:
        return self._done.is_set() and self._queue.empty()

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout)


def iterator_source(samples: Iterable[tuple[int, float, np.ndarray | None]]) -> ThreadedPoseSource:
    """A :class:`ThreadedPoseSource` over any iterable of ``(frame, time_s, joints)``."""

    def produce(emit) -> None:
        for frame, time_s, joints in samples:
            emit(frame, time_s, joints)

    return ThreadedPoseSource(produce)


def tracker_source(input: str, *, background: str | None = None, out: str | Path | None = None,
                   **job_options) -> ThreadedPoseSource:
    """Live poses from ``treemocap track``'s pipeline, run in a worker thread.

    Parameters
    ----------
    input : str
        ``camera:N`` or a video file or frame folder (see the contract's ``track``).
    background : str or None
        The empty scene; without it pass ``background_frames=N``.
    out : str or Path or None
        Where the tracker writes POSES.jsonl; None for a temporary file.
    **job_options
        Further fields of ``treemocap.pipeline.TrackJob`` (``camera``, ``subject``, ...).

    Raises
    ------
    RuntimeError
        When the tracking pipeline (``treemocap.pipeline``) is not available.
    """
    try:
        from .pipeline import TrackJob, run_track
    except ImportError as e:
        raise RuntimeError(f"live input {input!r} needs the tracker (treemocap.pipeline), which "
                           f"could not be imported: {e}") from e
    if out is None:
        import tempfile

        out = Path(tempfile.mkdtemp(prefix="treemocap-game-")) / "poses.jsonl"
    job = TrackJob(input=str(input), out=Path(out), background=background, **job_options)

    def produce(emit) -> None:
        run_track(job, on_frame=lambda r: emit(r.frame, r.time_s, r.joints_3d))

    return ThreadedPoseSource(produce)


# --- game rules ----------------------------------------------------------------------------

@dataclass(frozen=True)
class GameConfig:
    """Rules and timing of the game (seconds, health points).

    Parameters
    ----------
    health : float
        Starting health of the player and of the opponent.
    first_attack_s : float
        Delay from the transformation to the opponent's first attack.
    attack_interval_s : (float, float)
        Range of the pause between an attack landing and the next warning.
    warning_s : float
        Time from an attack's warning to its landing; the dodge must happen in it.
    attack_damage : float
        Damage of an attack that is not avoided.
    spell_damage : dict
        Damage of each player attack (projectile kind -> points).
    spell_flight_s : float
        Time a player attack takes to reach the opponent.
    spell_cooldown_s : float
        Shortest time between two player attacks.
    dodge_score : int
        Points for each avoided attack (damage dealt also scores, one point per health point).
    """

    health: float = 100.0
    first_attack_s: float = 2.5
    attack_interval_s: tuple[float, float] = (2.5, 4.5)
    warning_s: float = 1.8
    attack_damage: float = 25.0
    spell_damage: dict = field(default_factory=lambda: {"fire_ring": 10.0, "lightning": 20.0})
    spell_flight_s: float = 0.6
    spell_cooldown_s: float = 0.4
    dodge_score: int = 10

    def __post_init__(self) -> None:
        if not self.health > 0:
            raise ValueError(f"health must be positive, got {self.health}")
        lo, hi = self.attack_interval_s
        if not 0 <= lo <= hi:
            raise ValueError(f"attack_interval_s must be (lo, hi) with 0 <= lo <= hi, got {self.attack_interval_s}")
        if not self.warning_s > 0:
            raise ValueError(f"warning_s must be positive, got {self.warning_s}")
        if set(self.spell_damage) != set(SPELLS.values()):
            raise ValueError(f"spell_damage must have keys {sorted(SPELLS.values())}, got {sorted(self.spell_damage)}")


@dataclass
class Attack:
    """An opponent attack: its kind (``high`` or ``low``), warning and landing times (s)."""

    kind: str
    warn_at: float
    lands_at: float
    dodged: bool = False


@dataclass
class Spell:
    """A player attack in flight: kind, launch and hit times (s)."""

    kind: str
    cast_at: float
    hits_at: float


class GameState:
    """The game's rules, independent of drawing and input.

    Phases: ``"human"`` (waiting for the player to transform), ``"fight"``, then ``"won"``
    or ``"lost"``. The opponent attacks only during the fight.

    Parameters
    ----------
    config : GameConfig, optional
    rng : numpy.random.Generator, optional
        Draws the attack kinds and pauses; seeded 0 when omitted.
    """

    def __init__(self, config: GameConfig | None = None, *, rng: np.random.Generator | None = None) -> None:
        self.config = config or GameConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.time = 0.0
        self.phase = "human"
        self.player_health = self.config.health
        self.opponent_health = self.config.health
        self.score = 0
        self.attack: Attack | None = None
        self.next_attack_at = math.inf
        self.spells: list[Spell] = []
        self.pose: np.ndarray | None = None
        self.last_gesture: tuple[str, float] | None = None
        self.dodged = 0
        self.hits_taken = 0
        self._last_spell = -math.inf

    @property
    def transformed(self) -> bool:
        """True once the player has become the ninja."""
        return self.phase != "human"

    @property
    def over(self) -> bool:
        return self.phase in ("won", "lost")

    def step(self, dt: float, gestures: Sequence[str] = (), pose: np.ndarray | None = None) -> list[str]:
        """Advance the game by ``dt`` seconds after the given gestures.

        Parameters
        ----------
        dt : float
            Seconds since the last step (>= 0).
        gestures : sequence of str
            Gesture names recognised since the last step (see ``treemocap.gestures.GESTURES``).
        pose : (15, 3) float ndarray or None
            The newest tracked pose; None keeps the previous one.

        Returns
        -------
        list of str
            What happened, e.g. ``"transformed"``, ``"warning:high"``, ``"dodged:high"``,
            ``"hit:low"``, ``"cast:fire_ring"``, ``"struck:lightning"``, ``"won"``, ``"lost"``.
        """
        if not dt >= 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        for g in gestures:
            if g not in GESTURES:
                raise ValueError(f"gestures: unknown gesture {g!r}; expected one of {', '.join(GESTURES)}")
        if pose is not None:
            self.pose = np.asarray(pose, dtype=np.float64)
        self.time += dt
        events: list[str] = []
        if self.over:
            return events
        c = self.config
        for g in gestures:
            self.last_gesture = (g, self.time)
            if g == "transform" and self.phase == "human":
                self.phase = "fight"
                self.next_attack_at = self.time + c.first_attack_s
                events.append("transformed")
            elif self.phase == "fight" and g in SPELLS and self.time - self._last_spell >= c.spell_cooldown_s:
                kind = SPELLS[g]
                self.spells.append(Spell(kind, self.time, self.time + c.spell_flight_s))
                self._last_spell = self.time
                events.append(f"cast:{kind}")
            if self.attack is not None and not self.attack.dodged and DODGES[self.attack.kind] == g:
                self.attack.dodged = True
        if self.phase != "fight":
            return events
        for s in [s for s in self.spells if s.hits_at <= self.time]:
            self.spells.remove(s)
            damage = c.spell_damage[s.kind]
            self.opponent_health = max(0.0, self.opponent_health - damage)
            self.score += int(damage)
            events.append(f"struck:{s.kind}")
        if self.opponent_health <= 0:
            self.phase = "won"
            self.attack = None
            return events + ["won"]
        if self.attack is None and self.time >= self.next_attack_at:
            kind = "high" if self.rng.random() < 0.5 else "low"
            self.attack = Attack(kind, self.time, self.time + c.warning_s)
            events.append(f"warning:{kind}")
        if self.attack is not None and self.time >= self.attack.lands_at:
            a = self.attack
            if a.dodged:
                self.score += c.dodge_score
                self.dodged += 1
                events.append(f"dodged:{a.kind}")
            else:
                self.player_health = max(0.0, self.player_health - c.attack_damage)
                self.hits_taken += 1
                events.append(f"hit:{a.kind}")
            self.attack = None
            self.next_attack_at = self.time + float(self.rng.uniform(*c.attack_interval_s))
            if self.player_health <= 0:
                self.phase = "lost"
                events.append("lost")
        return events


# --- drawing -------------------------------------------------------------------------------

def load_pygame():
    """Import pygame, or fail with a message naming the ``game`` extra."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as e:
        raise ImportError("the game needs pygame: pip install 'treemocap[game]'") from e
    return pygame


def joints_to_screen(joints: np.ndarray, *, col: float, x0: float, scale: float = PX_PER_M,
                     ground: float = GROUND_ROW) -> np.ndarray:
    """``(15, 2)`` float pixel (x, y) of joints drawn as a mirror image.

    World +x (the subject's left when facing the camera) goes to the screen's left, so the
    avatar moves like the player's reflection; ``x0`` is the world x drawn at column ``col``.
    """
    j = np.asarray(joints, dtype=np.float64)
    return np.stack([col - (j[:, 0] - x0) * scale, ground - j[:, 1] * scale], axis=1)


def _fighter(pg, surf, pts: np.ndarray, *, body, limb, head, width: int, ninja: bool) -> None:
    p = {n: tuple(int(round(v)) for v in pts[i]) for n, i in _J.items()}
    for a, b in BONES:
        colour = body if (a, b) in (("pelvis", "neck"), ("neck", "left_shoulder"),
                                    ("neck", "right_shoulder")) else limb
        pg.draw.line(surf, colour, p[a], p[b], width)
        pg.draw.circle(surf, colour, p[b], width // 2)
    pg.draw.circle(surf, body, p["pelvis"], width // 2 + 2)
    r = max(8, int(0.45 * math.dist(p["neck"], p["head"])))
    pg.draw.circle(surf, head, p["head"], r)
    if ninja:  # hood with eye slit and a red headband
        pg.draw.circle(surf, (25, 25, 40), p["head"], r)
        hx, hy = p["head"]
        pg.draw.rect(surf, (235, 200, 170), (hx - r + 3, hy - r // 4, 2 * r - 6, r // 3))
        pg.draw.line(surf, (200, 20, 30), (hx - r, hy - r // 2), (hx + r, hy - r // 2), 4)
        pg.draw.line(surf, (200, 20, 30), (hx + r, hy - r // 2), (hx + r + 14, hy - r // 2 + 10), 3)


def _star(cx: float, cy: float, r: float, angle: float, points: int = 4) -> list[tuple[float, float]]:
    out = []
    for k in range(2 * points):
        rr = r if k % 2 == 0 else 0.35 * r
        a = angle + k * math.pi / points
        out.append((cx + rr * math.cos(a), cy + rr * math.sin(a)))
    return out


def draw(surface, state: GameState, fonts: dict, *, tracker_fps: float, game_fps: float,
         x0: float = 0.0, keyboard: bool = False) -> None:
    """Draw one frame of the game onto a pygame surface.

    Parameters
    ----------
    surface : pygame.Surface
    state : GameState
    fonts : dict
        pygame fonts ``"big"``, ``"mid"`` and ``"small"``.
    tracker_fps, game_fps : float
        Shown in the corner.
    x0 : float
        World x of the player's resting place (drawn at the player's column).
    """
    pg = load_pygame()
    w, h = surface.get_size()
    t = state.time
    # sky, mountains, ground
    for row in range(0, GROUND_ROW, 6):
        k = row / GROUND_ROW
        pg.draw.rect(surface, (int(40 + 120 * k), int(30 + 60 * k), int(80 + 60 * k)), (0, row, w, 6))
    pg.draw.circle(surface, (250, 240, 200), (w // 2, 120), 50)
    pg.draw.polygon(surface, (50, 40, 70), [(0, GROUND_ROW), (180, 300), (380, GROUND_ROW)])
    pg.draw.polygon(surface, (60, 45, 80), [(300, GROUND_ROW), (560, 260), (820, GROUND_ROW)])
    pg.draw.polygon(surface, (45, 35, 65), [(640, GROUND_ROW), (860, 320), (w, GROUND_ROW)])
    pg.draw.rect(surface, (70, 90, 50), (0, GROUND_ROW, w, h - GROUND_ROW))
    pg.draw.line(surface, (40, 60, 30), (0, GROUND_ROW), (w, GROUND_ROW), 3)

    # opponent: a horned oni, bobbing; leans back when hit
    bob = 4 * math.sin(3 * t)
    opp = STANDING_JOINTS * 1.12
    opp_pts = joints_to_screen(opp, col=OPPONENT_COL, x0=0.0)
    opp_pts[:, 1] += bob
    if state.attack is not None:  # arm raised to throw or sweep
        rs, re, rw = _J["left_shoulder"], _J["left_elbow"], _J["left_wrist"]
        up = -1 if state.attack.kind == "high" else 1
        opp_pts[re] = opp_pts[rs] + (-38, 30 * up - 10)
        opp_pts[rw] = opp_pts[re] + (-40, 30 * up - 10)
    _fighter(pg, surface, opp_pts, body=(150, 30, 30), limb=(190, 50, 40), head=(210, 70, 50),
             width=16, ninja=False)
    hx, hy = opp_pts[_J["head"]]
    for s in (-1, 1):
        pg.draw.polygon(surface, (240, 230, 200), [(hx + 10 * s, hy - 14), (hx + 22 * s, hy - 40), (hx + 4 * s, hy - 18)])
    pg.draw.circle(surface, (255, 240, 60), (int(hx - 7), int(hy - 3)), 4)
    pg.draw.circle(surface, (255, 240, 60), (int(hx + 7), int(hy - 3)), 4)

    # player
    pose = state.pose if state.pose is not None else STANDING_JOINTS
    pts = joints_to_screen(pose, col=PLAYER_COL, x0=x0)
    if state.transformed:
        _fighter(pg, surface, pts, body=(20, 20, 35), limb=(35, 35, 55), head=(25, 25, 40),
                 width=14, ninja=True)
        belt = pts[_J["pelvis"]]
        pg.draw.circle(surface, (200, 20, 30), (int(belt[0]), int(belt[1])), 8)
    else:
        _fighter(pg, surface, pts, body=(60, 110, 190), limb=(225, 190, 160), head=(235, 200, 170),
                 width=10, ninja=False)

    # attacks
    a = state.attack
    if a is not None:
        left = a.lands_at - t
        frac = 1.0 - left / state.config.warning_s
        y = GROUND_ROW - (1.45 if a.kind == "high" else 0.12) * PX_PER_M
        if int(t * 6) % 2 == 0:
            pg.draw.polygon(surface, (255, 220, 0), [(OPPONENT_COL, 110), (OPPONENT_COL - 26, 160), (OPPONENT_COL + 26, 160)])
            surface.blit(fonts["big"].render("!", True, (30, 0, 0)), (OPPONENT_COL - 6, 118))
        text = "HIGH ATTACK - CROUCH!" if a.kind == "high" else "LOW SWEEP - STEP ASIDE!"
        label = fonts["mid"].render(text, True, (255, 230, 80))
        surface.blit(label, (w // 2 - label.get_width() // 2, 80))
        pg.draw.rect(surface, (255, 230, 80), (w // 2 - 150, 112, int(300 * min(frac, 1.0)), 8))
        x = OPPONENT_COL - 60 - (OPPONENT_COL - PLAYER_COL - 60) * min(frac, 1.0) ** 2
        if a.kind == "high":
            pg.draw.polygon(surface, (210, 210, 225), _star(x, y, 22, 8 * t))
        else:
            pg.draw.ellipse(surface, (120, 200, 255), (x - 50, y - 14, 100, 28), 5)
        if a.dodged:
            surface.blit(fonts["mid"].render("DODGED", True, (120, 255, 120)), (PLAYER_COL - 40, 140))

    # player attacks
    for s in state.spells:
        frac = min(max((t - s.cast_at) / max(s.hits_at - s.cast_at, 1e-6), 0.0), 1.0)
        if s.kind == "fire_ring":
            x = PLAYER_COL + (OPPONENT_COL - PLAYER_COL) * frac
            y = GROUND_ROW - 1.5 * PX_PER_M - 60 * math.sin(math.pi * frac)
            for rr, col in ((34, (255, 120, 0)), (26, (255, 200, 40)), (18, (255, 80, 0))):
                pg.draw.circle(surface, col, (int(x), int(y)), rr, 5)
        else:
            xs = OPPONENT_COL
            pts_l = [(xs + (18 if k % 2 else -18), int(frac * (GROUND_ROW - 250) * k / 8)) for k in range(9)]
            pg.draw.lines(surface, (255, 255, 120), False, pts_l, 6)

    # HUD
    def bar(x: int, label: str, value: float, colour) -> None:
        pg.draw.rect(surface, (30, 30, 30), (x, 20, 300, 22))
        pg.draw.rect(surface, colour, (x, 20, int(300 * value / state.config.health), 22))
        pg.draw.rect(surface, (240, 240, 240), (x, 20, 300, 22), 2)
        surface.blit(fonts["small"].render(label, True, (255, 255, 255)), (x, 46))

    bar(20, "NINJA" if state.transformed else "PLAYER", state.player_health, (60, 200, 80))
    bar(w - 320, "ONI", state.opponent_health, (220, 60, 50))
    score = fonts["mid"].render(f"SCORE {state.score}", True, (255, 255, 255))
    surface.blit(score, (w // 2 - score.get_width() // 2, 20))
    info = f"tracker {tracker_fps:4.1f} fps   game {game_fps:4.1f} fps" + ("   [keyboard]" if keyboard else "")
    surface.blit(fonts["small"].render(info, True, (220, 220, 220)), (20, h - 26))
    if state.last_gesture is not None and t - state.last_gesture[1] < 1.5:
        g = fonts["mid"].render(state.last_gesture[0].replace("_", " "), True, (255, 255, 255))
        surface.blit(g, (PLAYER_COL - g.get_width() // 2, GROUND_ROW + 8))
    if state.phase == "human":
        hint = fonts["mid"].render("Raise both arms to the sides, then fold them on your chest", True,
                                   (255, 255, 255))
        surface.blit(hint, (w // 2 - hint.get_width() // 2, 80))
    if state.over:
        shade = pg.Surface((w, h), pg.SRCALPHA)
        shade.fill((0, 0, 0, 150))
        surface.blit(shade, (0, 0))
        text = "YOU WIN!" if state.phase == "won" else "YOU LOSE"
        big = fonts["big"].render(text, True, (255, 220, 60) if state.phase == "won" else (255, 80, 80))
        surface.blit(big, (w // 2 - big.get_width() // 2, h // 2 - 60))
        sc = fonts["mid"].render(f"score {state.score}", True, (255, 255, 255))
        surface.blit(sc, (w // 2 - sc.get_width() // 2, h // 2 + 10))


# --- the loop ------------------------------------------------------------------------------

@dataclass
class GameResult:
    """What a run of :func:`run_game` ended with."""

    state: GameState
    frames: int
    gestures: list = field(default_factory=list)
    events: list = field(default_factory=list)


def run_game(source: PoseSource | None, *, keyboard: bool = False, frames: int | None = None,
             screenshot: str | Path | None = None, realtime: bool = True,
             config: GameConfig | None = None, gesture_config: GestureConfig | None = None,
             seed: int = 0, rng: np.random.Generator | None = None, fps: float = GAME_FPS, size: tuple[int, int] = SCREEN_SIZE,
             linger_s: float = 3.0) -> GameResult:
    """Play the game in a pygame window until it is closed, ``frames`` are drawn, or the
    source ends (plus ``linger_s``).

    Parameters
    ----------
    source : PoseSource or None
        The pose stream; None for keyboard-only play.
    keyboard : bool
        Also take gestures from the keys in ``KEY_GESTURES``.
    frames : int or None
        Stop after this many drawn frames.
    screenshot : str or Path or None
        Save the last drawn frame as an image here.
    realtime : bool
        Pace the loop at ``fps`` on the wall clock; False advances the game clock by
        ``1 / fps`` per frame as fast as possible (headless tests, screenshots).
    seed : int
        Seeds the opponent's choices.
    rng : numpy.random.Generator or None
        The opponent's choices from this generator instead of ``seed``.

    Returns
    -------
    GameResult
    """
    if source is None and not keyboard:
        raise ValueError("give a pose source or keyboard=True")
    if frames is not None and frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    pg = load_pygame()
    pg.display.init()
    pg.font.init()
    try:
        surface = pg.display.set_mode(size)
        pg.display.set_caption("treemocap ninja")
        fonts = {"big": pg.font.Font(None, 96), "mid": pg.font.Font(None, 36), "small": pg.font.Font(None, 24)}
        clock = pg.time.Clock()
        state = GameState(config, rng=rng if rng is not None else np.random.default_rng(seed))
        recognizer = GestureRecognizer(gesture_config)
        keys = {pg.key.key_code(k): g for k, g in KEY_GESTURES.items()}
        result = GameResult(state, 0)
        tracker_fps, game_meter, game_fps = 0.0, _RateMeter(), 0.0
        x0: float | None = None
        dt, ended_at = 0.0, None
        running = True
        while running:
            gestures: list[str] = []
            for ev in pg.event.get():
                if ev.type == pg.QUIT or (ev.type == pg.KEYDOWN and ev.key == pg.K_ESCAPE):
                    running = False
                elif keyboard and ev.type == pg.KEYDOWN and ev.key in keys:
                    gestures.append(keys[ev.key])
            pose = None
            if source is not None:
                for s in source.poll(state.time + dt):
                    tracker_fps = s.fps
                    found = recognizer.update(s.frame, s.time_s, s.joints)
                    gestures += [e.gesture for e in found]
                    result.gestures += found
                    if s.joints is not None:
                        pose = s.joints
                if pose is not None:
                    pelvis_x = float(pose[_J["pelvis"], 0])
                    x0 = pelvis_x if x0 is None else x0 + 0.01 * (pelvis_x - x0)
            elif state.pose is None:
                pose = STANDING_JOINTS
            result.events += [(round(state.time + dt, 3), e) for e in state.step(dt, gestures, pose)]
            draw(surface, state, fonts, tracker_fps=tracker_fps, game_fps=game_fps,
                 x0=0.0 if x0 is None else x0, keyboard=keyboard)
            pg.display.flip()
            result.frames += 1
            if frames is not None and result.frames >= frames:
                break
            if source is not None and source.finished and not keyboard:
                ended_at = state.time if ended_at is None else ended_at
                if frames is None and state.time - ended_at >= linger_s:
                    break
            dt = clock.tick(fps) / 1000.0 if realtime else 1.0 / fps
            game_fps = game_meter.tick(time.monotonic() if realtime else state.time)
        if screenshot is not None:
            Path(screenshot).parent.mkdir(parents=True, exist_ok=True)
            pg.image.save(surface, str(screenshot))
        return result
    finally:
        if source is not None:
            source.close()
        pg.display.quit()
        pg.font.quit()

