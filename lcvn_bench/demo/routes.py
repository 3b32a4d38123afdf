"""Scripted robot routes and the sensor logs recorded along them.

A route is a chain of unicycle primitives (constant linear speed v and turn rate w for a duration):
straight runs, left and right arcs, pauses (stops), and a reverse stretch. That makes the ground
truth a continuous-time pose function (``Route.pose_at``), sampled at each sensor's rate. The
cruise speed is scaled so that the mean distance covered per 0.25 s equals the source's
``MEAN_STEP_M`` (the datasets' ``metric_waypoint_spacing``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lcvn_bench import portable_math as pm
from lcvn_bench.demo.render import CameraConfig, Renderer
from lcvn_bench.demo.world import World, build_world
from lcvn_bench.geometry import wrap
from lcvn_bench.hashing import seeded_unit
from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.records import MEAN_STEP_M


#: Side of the pure red (255, 0, 0) RGB square in the top-left corner of every TartanDrive frame:
#: ``max(2, width // 64)`` pixels. Written as bgr8, it proves a reader swaps channels correctly.
def tartan_mark_side_px(width: int) -> int:
    return max(2, width // 64)


@dataclass(frozen=True)
class RobotProfile:
    """How one robot of one source records: rates, camera, and the demo / full frame sizes."""

    key: str  # "scand_spot", "scand_jackal", "huron", ...
    source: str  # records.SOURCES entry
    camera_hz: float
    odom_hz: float
    width: int  # default demo frame size
    height: int
    full_width: int  # the real dataset's frame size
    full_height: int
    hfov_deg: float = 90.0
    cam_height_m: float = 0.6
    fisheye: bool = False
    open_ground: bool = False  # off-road: no corridors or rooms
    odom_yaw_offset_rad: float = 0.0  # what the odometry reports minus the driving direction

    @property
    def mean_step_m(self) -> float:
        return MEAN_STEP_M[self.source]


PROFILES: dict[str, RobotProfile] = {
    "go_stanford": RobotProfile("go_stanford", "go_stanford", 4.0, 4.0, 160, 120, 160, 120, 70.0, 0.35),
    "recon": RobotProfile("recon", "recon", 4.0, 4.0, 160, 120, 160, 120, 75.0, 0.5),
    "scand_spot": RobotProfile("scand_spot", "scand", 15.0, 50.0, 640, 360, 1280, 720, 90.0, 0.7),
    "scand_jackal": RobotProfile("scand_jackal", "scand", 15.0, 50.0, 320, 240, 640, 480, 75.0, 0.45),
    "huron": RobotProfile("huron", "huron", 3.0, 20.0, 320, 240, 640, 480, 120.0, 0.9, fisheye=True),
    "tartan_drive": RobotProfile(
        "tartan_drive",
        "tartan_drive",
        20.0,
        50.0,
        256,
        128,
        1024,
        512,
        80.0,
        1.6,
        open_ground=True,
        odom_yaw_offset_rad=-math.pi / 2,
    ),
}


def profile_for(source: str, robot: str | None = None) -> RobotProfile:
    """The profile of ``source`` (``robot``: "spot" or "jackal" for SCAND)."""
    key = f"scand_{robot or 'spot'}" if source == "scand" else source
    if key not in PROFILES:
        raise KeyError(f"no demo robot profile for source={source!r} robot={robot!r}")
    return PROFILES[key]


@dataclass
class Route:
    """Unicycle primitives; ``kinds`` names each ("straight", "left", "right", "pause", "reverse")."""

    t_start_s: NDArray[np.float64]  # (K,)
    duration_s: NDArray[np.float64]  # (K,)
    v_mps: NDArray[np.float64]  # (K,)
    w_radps: NDArray[np.float64]  # (K,)
    pose0: NDArray[np.float64]  # (K, 3) pose at each primitive's start
    kinds: list[str] = field(default_factory=list)

    @property
    def total_s(self) -> float:
        return float(self.t_start_s[-1] + self.duration_s[-1])

    def pose_at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Pose(s) (x, y, driving yaw) at time(s) since the route start; clamped to the route ends."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        k = np.clip(np.searchsorted(self.t_start_s, t, side="right") - 1, 0, len(self.t_start_s) - 1)
        tau = np.clip(t - self.t_start_s[k], 0.0, self.duration_s[k])
        out = _advance(self.pose0[k], self.v_mps[k], self.w_radps[k], tau)
        return out[0] if np.ndim(t_s) == 0 else out

    def stops(self) -> list[tuple[float, float]]:
        """(start, end) seconds of every pause."""
        return [
            (float(s), float(s + d))
            for s, d, kind in zip(self.t_start_s, self.duration_s, self.kinds, strict=True)
            if kind == "pause"
        ]

    def to_json(self) -> dict[str, object]:
        return {
            "t_start_s": self.t_start_s.round(9).tolist(),
            "duration_s": self.duration_s.round(9).tolist(),
            "v_mps": self.v_mps.round(9).tolist(),
            "w_radps": self.w_radps.round(9).tolist(),
            "pose0": self.pose0.round(9).tolist(),
            "kinds": list(self.kinds),
        }


def _advance(
    p0: NDArray[np.float64], v: NDArray[np.float64], w: NDArray[np.float64], tau: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Exact unicycle integration from poses p0 (N, 3) with constant v, w for tau seconds."""
    p0 = np.atleast_2d(p0)
    x0, y0, th0 = p0[:, 0], p0[:, 1], p0[:, 2]
    th = th0 + w * tau
    small = np.abs(w) < 1e-9
    w_safe = np.where(small, 1.0, w)
    sin_th, cos_th = pm.sin_cos(th)
    sin_th0, cos_th0 = pm.sin_cos(th0)
    x_arc = x0 + v / w_safe * (sin_th - sin_th0)
    y_arc = y0 - v / w_safe * (cos_th - cos_th0)
    x = np.where(small, x0 + v * tau * cos_th0, x_arc)
    y = np.where(small, y0 + v * tau * sin_th0, y_arc)
    return np.stack([x, y, wrap(th)], axis=1)


def _loop(rng: np.random.Generator, sign: float, extras: set[str]) -> list[tuple[str, float, float, float]]:
    """One closed loop from the hub (the origin, heading +x) back to it: four straight sides and four
    90-degree arcs turning to ``sign`` (+1 left, -1 right), as (kind, duration, speed factor, turn
    rate). Lengths are in cruise-seconds (distance / cruise speed), so the loop closes whatever the
    cruise speed: opposite sides are equally long and the four arcs share one speed and turn rate.

    ``extras`` adds, inside the first side, a stop ("pause": a slow-down, then standing still) and
    a reverse stretch (backwards, then the same length forwards again), both closing as well.
    """
    a, b = float(rng.uniform(1.0, 3.0)), float(rng.uniform(1.0, 3.0))  # side lengths, cruise-s
    f_arc, w = 0.6, float(rng.uniform(0.5, 0.9))  # arc speed factor, turn rate (rad/s)
    out: list[tuple[str, float, float, float]] = []
    for side, length in enumerate((a, b, a, b)):
        f = float(rng.uniform(0.6, 1.4))  # each side its own speed: the speed is not a constant
        if side == 0 and extras:
            split = float(rng.uniform(0.3, 0.6)) * length
            out.append(("straight", split / f, f, 0.0))
            if "pause" in extras:
                out.append(("straight", 0.3 / 0.25, 0.25, 0.0))  # slow down before the stop
                out.append(("pause", float(rng.uniform(1.5, 3.0)), 0.0, 0.0))
                length -= 0.3  # the slow-down's distance
            if "reverse" in extras:
                back = float(rng.uniform(0.4, 0.8))
                out.append(("reverse", back / 0.4, -0.4, 0.0))
                out.append(("straight", back / f, f, 0.0))
            length -= split  # >= 0.4 a - 0.3 > 0: the side still closes
        out.append(("straight", length / f, f, 0.0))
        out.append(("left" if sign > 0 else "right", (math.pi / 2) / w, f_arc, sign * w))
    return out


def make_route(profile: RobotProfile, seed: int, duration_s: float) -> Route:
    """A seeded route of about ``duration_s`` seconds: closed loops that all leave from one hub.

    Each loop leaves the hub (the start pose) straight ahead and turns left or right at its first
    corner, so two trajectories that start at the hub share their start view and part ways at the
    first turn: only the instruction tells them apart. Between loops the robot stops at the hub.
    Sides change speed, corners their turn rate, and the first two loops (one left, one right)
    carry a stop and a reverse stretch, so even a short route has every manoeuvre. The cruise speed
    is solved so that the mean distance per 0.25 s is the source's ``MEAN_STEP_M``.
    """
    rng = np.random.default_rng([seed, *map(ord, profile.key)])
    first = 1.0 if rng.random() < 0.5 else -1.0
    prims: list[tuple[str, float, float, float]] = []
    t, n_loops = 0.0, 0
    while t < duration_s:
        if n_loops:
            prims.append(("pause", float(rng.uniform(1.5, 3.0)), 0.0, 0.0))  # at the hub
        sign = first if n_loops == 0 else -first if n_loops == 1 else (1.0 if rng.random() < 0.5 else -1.0)
        extras = (
            {"pause", "reverse"} if n_loops < 2 else {e for e in ("pause", "reverse") if rng.random() < 0.4}
        )
        prims += _loop(rng, sign, extras)
        t = sum(d for _, d, _, _ in prims)
        n_loops += 1
    # Drop what lies past duration_s and trim the last primitive so the route lasts duration_s.
    kept: list[tuple[str, float, float, float]] = []
    t = 0.0
    for kind, d, f, w in prims:
        if t >= duration_s:
            break
        kept.append((kind, min(d, max(0.5, duration_s - t)), f, w))
        t += d
    kinds = [k for k, _, _, _ in kept]
    dur = np.asarray([d for _, d, _, _ in kept])
    fac = np.asarray([f for _, _, f, _ in kept])
    w_rate = np.asarray([x for _, _, _, x in kept])
    # Mean |distance| per second = cruise * sum(|f| d) / sum(d); solve for cruise so it equals 4 steps.
    cruise = profile.mean_step_m * 4.0 * dur.sum() / float((np.abs(fac) * dur).sum())
    v = fac * cruise
    pose = np.zeros(3)
    pose0 = np.zeros((len(kinds), 3))
    starts = np.concatenate([[0.0], np.cumsum(dur)[:-1]])
    for i in range(len(kinds)):
        pose0[i] = pose
        pose = _advance(pose, v[i : i + 1], w_rate[i : i + 1], dur[i : i + 1])[0]
    return Route(starts, dur, v, w_rate, pose0, kinds)


class RenderedFrames(Sequence[NDArray[np.uint8]]):
    """Lazy frames: rendered on access, so long high-resolution recordings never sit in memory."""

    def __init__(
        self,
        renderer: Renderer,
        poses: NDArray[np.float64],
        post: Callable[[NDArray[np.uint8]], NDArray[np.uint8]] | None = None,
    ) -> None:
        self.renderer = renderer
        self.poses = poses
        self.post = post
        self._last: tuple[tuple[float, float, float], NDArray[np.uint8]] | None = None

    def __len__(self) -> int:
        return len(self.poses)

    @overload
    def __getitem__(self, i: int) -> NDArray[np.uint8]: ...
    @overload
    def __getitem__(self, i: slice) -> list[NDArray[np.uint8]]: ...
    def __getitem__(self, i: int | slice) -> NDArray[np.uint8] | list[NDArray[np.uint8]]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        x, y, yaw = (float(v) for v in self.poses[i])
        if self._last is not None and self._last[0] == (x, y, yaw):
            return self._last[1].copy()  # stopped: the same view again (writers access in order)
        img = self.renderer.render(x, y, yaw)
        img = self.post(img) if self.post is not None else img
        self._last = ((x, y, yaw), img.copy())
        return img


def _mark_red_corner(img: NDArray[np.uint8]) -> NDArray[np.uint8]:
    s = tartan_mark_side_px(img.shape[1])
    img[:s, :s] = (255, 0, 0)
    return img


@dataclass
class DemoRecording:
    """One recording of the demo: its world, route, stops and the sensor log recorded along it."""

    profile: RobotProfile
    seed: int
    world: World
    route: Route
    log: SensorLog
    start_ns: int
    stop_landmarks: list[str]  # per pause, the id of the landmark placed in view ("" if none fitted)

    def ground_truth(self, sample_hz: float = 10.0) -> dict[str, object]:
        """The ground-truth sidecar: dense route samples, the route definition, landmarks, stops."""
        n = int(self.route.total_s * sample_hz) + 1
        ts = np.arange(n) / sample_hz
        poses = self.route.pose_at(ts)
        stops = []
        for (s0, s1), lm_id in zip(self.route.stops(), self.stop_landmarks, strict=True):
            entry: dict[str, object] = {
                "t_start_ns": self.start_ns + round(s0 * 1e9),
                "t_end_ns": self.start_ns + round(s1 * 1e9),
                "xy_m": [round(float(v), 6) for v in self.route.pose_at(s0)[:2]],
                "landmark_id": lm_id,
            }
            if lm_id:
                lm = self.world.landmark(lm_id)
                entry["landmark_name"] = lm.kind
                entry["distance_m"] = round(
                    float(pm.hypot(*(np.asarray(lm.center_xy_m) - self.route.pose_at(s0)[:2]))), 4
                )
            stops.append(entry)
        return {
            "robot": self.profile.key,
            "source": self.profile.source,
            "seed": self.seed,
            "start_ns": self.start_ns,
            "mean_step_m": self.profile.mean_step_m,
            "odom_yaw_offset_rad": self.profile.odom_yaw_offset_rad,
            "samples": {
                "t_ns": [self.start_ns + round(float(t) * 1e9) for t in ts],
                "x_m": poses[:, 0].round(6).tolist(),
                "y_m": poses[:, 1].round(6).tolist(),
                "yaw_rad": poses[:, 2].round(6).tolist(),
            },
            "route": self.route.to_json(),
            "landmarks": [lm.to_json() for lm in self.world.landmarks],
            "stops": stops,
        }


def _stamps(
    rng: np.random.Generator, start_ns: int, offset_s: float, hz: float, duration_s: float, jitter_s: float
) -> NDArray[np.int64]:
    n = math.floor((duration_s - offset_s) * hz) + 1
    base = offset_s + np.arange(n) / hz
    t = base + rng.uniform(-jitter_s, jitter_s, n) if jitter_s > 0 else base
    return start_ns + np.round(np.clip(t, 0.0, duration_s) * 1e9).astype(np.int64)


def make_recording(
    source: str,
    seed: int,
    duration_s: float,
    *,
    robot: str | None = None,
    width: int | None = None,
    height: int | None = None,
    start_ns: int = 1_636_000_000_000_000_000,
) -> DemoRecording:
    """Route, world and sensor log of one demo recording. Same arguments, same data (bit for bit)."""
    profile = profile_for(source, robot)
    route = make_route(profile, seed, duration_s)
    dense = route.pose_at(np.arange(0.0, route.total_s + 1e-9, 0.1))
    stops_t = [s0 for s0, _ in route.stops()]
    stops = route.pose_at(np.asarray(stops_t)) if stops_t else np.zeros((0, 3))
    world_seed = int(seeded_unit(f"world/{profile.key}", seed) * 2**31)
    world, stop_landmarks = build_world(dense[:, :2], stops, world_seed, open_ground=profile.open_ground)
    camera = CameraConfig(
        width or profile.width,
        height or profile.height,
        hfov_deg=profile.hfov_deg,
        cam_height_m=profile.cam_height_m,
        fisheye=profile.fisheye,
    )
    rng = np.random.default_rng([seed, 7, *map(ord, profile.key)])
    if profile.camera_hz == profile.odom_hz:  # ReCon, GO Stanford: one row per tick, no clocks
        cam_t = odom_t = _stamps(rng, start_ns, 0.0, profile.camera_hz, route.total_s, 0.0)
    else:
        cam_t = _stamps(rng, start_ns, 0.05, profile.camera_hz, route.total_s, 0.002)
        odom_t = _stamps(rng, start_ns, 0.01, profile.odom_hz, route.total_s, 0.001)
    cam_pose = route.pose_at((cam_t - start_ns) / 1e9)
    odom_pose = route.pose_at((odom_t - start_ns) / 1e9)
    post = _mark_red_corner if profile.source == "tartan_drive" else None
    log = SensorLog(
        image_t_ns=cam_t,
        images=RenderedFrames(Renderer(world, camera), cam_pose, post),
        odom_t_ns=odom_t,
        odom_xy_m=odom_pose[:, :2],
        odom_yaw_rad=wrap(odom_pose[:, 2] + profile.odom_yaw_offset_rad),
    )
    return DemoRecording(profile, seed, world, route, log, start_ns, stop_landmarks)


def make_log(
    source: str,
    seed: int = 0,
    duration_s: float = 20.0,
    width: int | None = None,
    height: int | None = None,
    *,
    robot: str | None = None,
) -> SensorLog:
    """A small ``SensorLog`` of ``source`` for tests (TartanDrive: odometry yaw = driving yaw - pi/2)."""
    return make_recording(source, seed, duration_s, robot=robot, width=width, height=height).log
