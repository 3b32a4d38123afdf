"""Trajectory metadata from poses: turns, straight runs, pauses, reverse motion and the final stop.

This is the "turning information" the coarse annotation stage gives the VLM beside the frames, what
the offline template drafter writes sentences from, and what automatic QA checks drafts against.
Poses are world-frame metres / radians (x forward, y left, yaw counter-clockwise), so a positive
heading change is a left turn. numpy only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from lcvn_bench.errors import ConfigError
from lcvn_bench.geometry import forward_progress

DEFAULT_RATE_HZ = 4.0


@dataclass(frozen=True)
class MetadataConfig:
    turn_rate_deg_s: float = 12.0  # smoothed heading rate above which a step counts as turning
    min_turn_deg: float = 30.0  # a turning stretch with less total heading change is a bend, not a turn
    slight_turn_deg: float = 55.0  # turns below this are "slight" (bear left / veer right)
    uturn_deg: float = 150.0  # turns above this are "u-turns" (turn around)
    smooth_frames: int = 3  # moving-average window on unwrapped yaw (odometry yaw is noisy)
    merge_gap_frames: int = 2  # same-direction turning stretches closer than this are one turn
    pause_step_frac: float = 0.15  # a step shorter than this fraction of step_scale_m is "not moving"
    min_pause_frames: int = 3  # steps; shorter stops are jitter
    reverse_step_frac: float = 0.15  # forward progress below -frac * step_scale_m is moving backwards
    min_reverse_m: float = 0.3  # reverse stretches shorter than this are jitter

    def __post_init__(self) -> None:
        if not 0 < self.slight_turn_deg <= self.uturn_deg:
            raise ConfigError("metadata: need 0 < slight_turn_deg <= uturn_deg")
        if self.smooth_frames < 1 or self.min_pause_frames < 1:
            raise ConfigError("metadata: smooth_frames and min_pause_frames must be >= 1")


@dataclass(frozen=True)
class TurnEvent:
    direction: str  # "left" or "right"
    angle_deg: float  # signed heading change over the turn, positive = left
    start_frame: int
    end_frame: int
    at_m: float  # distance along the path where the turn starts, metres
    severity: str  # "slight", "turn" or "u-turn"


@dataclass(frozen=True)
class Run:
    """A stretch of frames [start_frame, end_frame] (inclusive ends) and the distance covered in it."""

    start_frame: int
    end_frame: int
    distance_m: float


@dataclass(frozen=True)
class Pause:
    start_frame: int
    end_frame: int
    duration_s: float


@dataclass(frozen=True)
class TrajectoryMetadata:
    n_frames: int
    rate_hz: float
    duration_s: float
    path_length_m: float
    net_heading_deg: float  # heading change from first to last frame, positive = left
    turns: tuple[TurnEvent, ...] = ()
    straights: tuple[Run, ...] = ()
    pauses: tuple[Pause, ...] = ()
    reverses: tuple[Run, ...] = ()
    stop_frame: int = 0  # the last frame: where the route ends
    stop_at_m: float = 0.0
    ends_stationary: bool = False  # the robot stands still over the last frames
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def turn_sequence(self) -> list[str]:
        return [t.direction for t in self.turns]

    @property
    def is_straight(self) -> bool:
        return not self.turns

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["turn_sequence"] = self.turn_sequence
        return d


def _rate_hz(t_ns: np.ndarray | None, n: int) -> float:
    if t_ns is None or len(t_ns) < 2:
        return DEFAULT_RATE_HZ
    dt_s = np.diff(np.asarray(t_ns, dtype=np.int64)) / 1e9
    dt_s = dt_s[dt_s > 0]
    if len(dt_s) == 0:
        return DEFAULT_RATE_HZ
    return float(1.0 / np.median(dt_s))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive [a, b] index ranges where ``mask`` is True."""
    out: list[tuple[int, int]] = []
    start = None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(values) < 3:
        return values
    w = min(window, len(values))
    pad = w // 2
    padded = np.concatenate([np.full(pad, values[0]), values, np.full(w - 1 - pad, values[-1])])
    return np.convolve(padded, np.ones(w) / w, mode="valid")


def compute_metadata(
    xy_m: ArrayLike,
    yaw_rad: ArrayLike,
    *,
    step_scale_m: float,
    t_ns: ArrayLike | None = None,
    config: MetadataConfig = MetadataConfig(),
) -> TrajectoryMetadata:
    """Turns, straight runs, pauses, reverse stretches and the stop of one (sub-)trajectory."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    n = len(xy)
    rate = _rate_hz(None if t_ns is None else np.asarray(t_ns), n)
    if n < 2:
        return TrajectoryMetadata(
            n_frames=n, rate_hz=rate, duration_s=0.0, path_length_m=0.0, net_heading_deg=0.0
        )
    step_m = np.linalg.norm(np.diff(xy, axis=0), axis=1)  # (T-1,)
    along_m = np.concatenate([[0.0], np.cumsum(step_m)])  # (T,) distance at each frame
    yaw_u = np.unwrap(yaw)
    dyaw_deg = np.degrees(np.diff(_smooth(yaw_u, config.smooth_frames)))  # (T-1,)
    thr = config.turn_rate_deg_s / rate

    # Turning stretches: contiguous same-sign steps above the rate threshold, small gaps bridged.
    groups: list[list[int]] = []  # [sign, a, b] over step indices
    for sign in (1, -1):
        for a, b in _runs(sign * dyaw_deg >= thr):
            groups.append([sign, a, b])
    groups.sort(key=lambda g: g[1])
    merged: list[list[int]] = []
    for g in groups:
        if merged and merged[-1][0] == g[0] and g[1] - merged[-1][2] - 1 <= config.merge_gap_frames:
            merged[-1][2] = g[2]
        else:
            merged.append(list(g))
    turns: list[TurnEvent] = []
    turning = np.zeros(n - 1, dtype=bool)
    pad = config.smooth_frames // 2  # smoothing spreads a turn over this many extra steps each side
    for _sign, a0, b0 in merged:
        a, b = max(0, a0 - pad), min(n - 2, b0 + pad)
        angle = float(np.degrees(yaw_u[b + 1] - yaw_u[a]))
        if abs(angle) < config.min_turn_deg:
            continue
        turning[a : b + 1] = True
        mag = abs(angle)
        severity = (
            "u-turn" if mag >= config.uturn_deg else "slight" if mag < config.slight_turn_deg else "turn"
        )
        turns.append(
            TurnEvent(
                direction="left" if angle > 0 else "right",
                angle_deg=round(angle, 1),
                start_frame=int(a),
                end_frame=int(b + 1),
                at_m=round(float(along_m[a]), 2),
                severity=severity,
            )
        )

    # Pauses: steps that barely move and do not turn (a robot turning on the spot is not pausing).
    still = (step_m < config.pause_step_frac * step_scale_m) & ~turning
    pauses = [
        Pause(int(a), int(b + 1), round((b + 1 - a) / rate, 2))
        for a, b in _runs(still)
        if b - a + 1 >= config.min_pause_frames
    ]
    ends_stationary = bool(pauses) and pauses[-1].end_frame == n - 1

    fwd = forward_progress(xy, yaw)
    reverses = []
    for a, b in _runs(fwd < -config.reverse_step_frac * step_scale_m):
        dist = float(-fwd[a : b + 1].sum())
        if dist >= config.min_reverse_m:
            reverses.append(Run(int(a), int(b + 1), round(dist, 2)))

    # Straight runs: what lies between turns.
    straights = []
    cuts = [0] + [v for t in turns for v in (t.start_frame, t.end_frame)] + [n - 1]
    for a, b in zip(cuts[0::2], cuts[1::2], strict=True):
        if b > a:
            straights.append(Run(int(a), int(b), round(float(along_m[b] - along_m[a]), 2)))

    return TrajectoryMetadata(
        n_frames=n,
        rate_hz=round(rate, 3),
        duration_s=round((n - 1) / rate, 2),
        path_length_m=round(float(along_m[-1]), 2),
        net_heading_deg=round(float(np.degrees(yaw_u[-1] - yaw_u[0])), 1),
        turns=tuple(turns),
        straights=tuple(straights),
        pauses=tuple(pauses),
        reverses=tuple(reverses),
        stop_frame=n - 1,
        stop_at_m=round(float(along_m[-1]), 2),
        ends_stationary=ends_stationary,
    )


def describe_turn(t: TurnEvent) -> str:
    if t.severity == "u-turn":
        return f"u-turn ({t.direction}, {abs(t.angle_deg):.0f} deg)"
    kind = "slight " if t.severity == "slight" else ""
    return f"{kind}{t.direction} turn of {abs(t.angle_deg):.0f} deg"


def timeline(meta: TrajectoryMetadata) -> list[tuple[int, str, Any]]:
    """Events in path order: (frame, kind, event) with kind in straight/turn/pause/reverse/stop."""
    items: list[tuple[int, str, Any]] = []
    items += [(r.start_frame, "straight", r) for r in meta.straights]
    items += [(t.start_frame, "turn", t) for t in meta.turns]
    items += [(p.start_frame, "pause", p) for p in meta.pauses]
    items += [(r.start_frame, "reverse", r) for r in meta.reverses]
    order = {"straight": 0, "turn": 1, "pause": 2, "reverse": 3}
    items.sort(key=lambda it: (it[0], order[it[1]]))
    items.append((meta.stop_frame, "stop", None))
    return items


def render_metadata(meta: TrajectoryMetadata) -> str:
    """A compact text rendering for prompts (frame indices are relative to the sub-trajectory)."""
    lines = [
        f"{meta.n_frames} frames at {meta.rate_hz:g} Hz ({meta.duration_s:g} s); path length "
        f"{meta.path_length_m:.1f} m; net heading change {abs(meta.net_heading_deg):.0f} deg "
        f"{'left' if meta.net_heading_deg > 0 else 'right' if meta.net_heading_deg < 0 else ''}".rstrip(),
        "Turns in order: " + (", ".join(meta.turn_sequence) if meta.turns else "none (the path is straight)"),
        "Route:",
    ]
    k = 1
    for _frame, kind, ev in timeline(meta):
        if kind == "straight":
            if ev.distance_m < 0.05:
                continue
            text = f"straight {ev.distance_m:.1f} m (frames {ev.start_frame}-{ev.end_frame})"
        elif kind == "turn":
            text = f"{describe_turn(ev)} (frames {ev.start_frame}-{ev.end_frame}, after {ev.at_m:.1f} m)"
        elif kind == "pause":
            text = f"pause {ev.duration_s:g} s (frames {ev.start_frame}-{ev.end_frame})"
        elif kind == "reverse":
            text = f"moves backwards {ev.distance_m:.1f} m (frames {ev.start_frame}-{ev.end_frame})"
        else:
            still = ", standing still" if meta.ends_stationary else ""
            text = f"stop at frame {meta.stop_frame} after {meta.stop_at_m:.1f} m{still}"
        lines.append(f"  {k}. {text}")
        k += 1
    return "\n".join(lines)
