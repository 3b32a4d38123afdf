"""SE(2) helpers shared by every stage. numpy only.

Conventions (REP-103): x forward, y left, yaw counter-clockwise in radians. Positions in the units
of the input (metres unless a name says otherwise). All functions are vectorised over the leading
axis and return float64 arrays. The trigonometry is ``portable_math``'s, so stored poses and
actions (and the digests over them) are the same bits on every CPU.

Two kinds of per-step differences exist in this field and both are here:
- ``world_deltas``: the LCVN release's ``delta`` (world-frame dx, dy and wrapped dyaw), which is what
  the official loaders integrate;
- ``agent_actions``: the benchmark's actions, the step expressed in the agent's frame at the start of
  that step (what a policy outputs and what ``integrate_actions`` turns back into poses).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lcvn_bench import portable_math as pm

F64 = NDArray[np.float64]


def _half_open(a: F64) -> F64:
    """atan2 returns -pi itself for y = -0.0 or a y so small that -pi + y rounds to -pi (a heading
    of -180 degrees from a quaternion does): the interval is (-pi, pi], so -pi is written as pi."""
    return np.where(a <= -np.pi, np.pi, a)


def wrap(angle_rad: ArrayLike) -> F64:
    """Wrap angles to (-pi, pi] via atan2(sin a, cos a)."""
    a = np.asarray(angle_rad, dtype=np.float64)
    s, c = pm.sin_cos(a)
    return _half_open(pm.arctan2(s, c))


def rotate(xy: ArrayLike, angle_rad: ArrayLike) -> F64:
    """Rotate 2-D vectors ``xy`` (..., 2) counter-clockwise by ``angle_rad`` (broadcast over ...)."""
    v = np.asarray(xy, dtype=np.float64)
    a = np.asarray(angle_rad, dtype=np.float64)
    s, c = pm.sin_cos(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def yaw_from_quaternion(x: ArrayLike, y: ArrayLike, z: ArrayLike, w: ArrayLike) -> F64:
    """Heading of a quaternion: atan2(2(wz + xy), 1 - 2(y^2 + z^2)), in (-pi, pi]."""
    x, y, z, w = (np.asarray(v, dtype=np.float64) for v in (x, y, z, w))
    return _half_open(pm.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def to_start_frame(xy: ArrayLike, yaw_rad: ArrayLike) -> tuple[F64, F64]:
    """Re-express poses in the first pose's frame: p' = R(-psi0)(p - p0), psi' = wrap(psi - psi0)."""
    p = np.asarray(xy, dtype=np.float64)
    psi = np.asarray(yaw_rad, dtype=np.float64)
    if len(p) == 0:
        return p.reshape(0, 2), psi.reshape(0)
    return rotate(p - p[0], -psi[0]), wrap(psi - psi[0])


def world_deltas(xy: ArrayLike, yaw_rad: ArrayLike) -> F64:
    """(T-1, 3) world-frame steps (x[t+1]-x[t], y[t+1]-y[t], wrap(yaw[t+1]-yaw[t])): the LCVN ``delta``."""
    p = np.asarray(xy, dtype=np.float64)
    psi = np.asarray(yaw_rad, dtype=np.float64)
    return np.concatenate([np.diff(p, axis=0), wrap(np.diff(psi))[:, None]], axis=1).reshape(-1, 3)


def agent_actions(xy: ArrayLike, yaw_rad: ArrayLike) -> F64:
    """(T-1, 3) agent-frame actions a_t = (R(-psi_t)(p[t+1]-p[t]), wrap(psi[t+1]-psi[t]))."""
    p = np.asarray(xy, dtype=np.float64)
    psi = np.asarray(yaw_rad, dtype=np.float64)
    if len(p) < 2:
        return np.zeros((0, 3))
    step = rotate(np.diff(p, axis=0), -psi[:-1])
    return np.concatenate([step, wrap(np.diff(psi))[:, None]], axis=1)


def integrate_actions(
    actions: ArrayLike, start_xy: ArrayLike = (0.0, 0.0), start_yaw_rad: float = 0.0
) -> tuple[F64, F64]:
    """Poses (L+1, 2), (L+1,) from agent-frame actions (L, 3): move in the current heading, then turn.

    The exact inverse of ``agent_actions`` (up to rounding and yaw wrapping): yaw is accumulated
    unwrapped and wrapped once at the end, so no error builds up from repeated wrapping.
    """
    a = np.asarray(actions, dtype=np.float64).reshape(-1, 3)
    yaw = start_yaw_rad + np.concatenate([[0.0], np.cumsum(a[:, 2])])
    steps = rotate(a[:, :2], yaw[:-1])
    xy = np.asarray(start_xy, dtype=np.float64) + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return xy, wrap(yaw)


def integrate_world_deltas(
    deltas: ArrayLike, start_xy: ArrayLike = (0.0, 0.0), start_yaw_rad: float = 0.0
) -> tuple[F64, F64]:
    """Poses from LCVN world-frame ``delta`` rows: the inverse of ``world_deltas``."""
    d = np.asarray(deltas, dtype=np.float64).reshape(-1, 3)
    xy = np.asarray(start_xy, dtype=np.float64) + np.concatenate(
        [np.zeros((1, 2)), np.cumsum(d[:, :2], axis=0)]
    )
    yaw = wrap(start_yaw_rad + np.concatenate([[0.0], np.cumsum(d[:, 2])]))
    return xy, yaw


def forward_progress(xy: ArrayLike, yaw_rad: ArrayLike) -> F64:
    """(T-1,) signed forward component of each step, dx cos(yaw_t) + dy sin(yaw_t)."""
    return agent_actions(xy, yaw_rad)[:, 0]


def path_length(xy: ArrayLike) -> float:
    """Total travelled distance along a polyline (T, 2)."""
    p = np.asarray(xy, dtype=np.float64)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
