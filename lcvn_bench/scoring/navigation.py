"""Navigation metrics of lcvn-v1 (ATE, RPE, RPE_rot, FDE, SR), float64, vectorised over episodes.

Episodes of different lengths are packed into (E, N_max) arrays. Predicted actions are padded with
zero actions, which is exactly the ``hold`` policy (a stopped agent stays where it stopped); GT poses
are the integration of the manifest's GT actions (equal to the stored start-frame poses to ~1e-12 m),
padded with zero actions too, so the GT oracle scores ATE = RPE = 0 exactly. The batch integration performs
the same floating-point operations
in the same order as ``geometry.integrate_actions`` (cumulative yaw, rotate, cumulative sum), so both
give bit-identical poses; a test checks it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lcvn_bench import geometry

F64 = NDArray[np.float64]
LENGTH_POLICIES = ("hold", "truncate")


@dataclass(frozen=True)
class NavigationBatch:
    """Per-episode navigation metrics (arrays of length E)."""

    ate_m: F64
    rpe_m: F64
    rpe_rot_deg: F64
    fde_m: F64
    success: NDArray[np.bool_]
    pred_steps: NDArray[np.int64]
    gt_steps: NDArray[np.int64]
    mean_step_m: F64  # s̄ of each episode's source

    @property
    def ate_steps(self) -> F64:
        return self.ate_m / self.mean_step_m

    @property
    def fde_steps(self) -> F64:
        return self.fde_m / self.mean_step_m


def _pack(arrays: Sequence[F64], n_max: int) -> F64:
    """Stack (n_i, 3) action arrays into (E, n_max, 3), padded with zero actions."""
    out = np.zeros((len(arrays), n_max, 3), dtype=np.float64)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return out


def integrate_batch(actions: F64) -> tuple[F64, F64]:
    """Poses (E, L+1, 2), yaw (E, L+1) from padded actions (E, L, 3); zero padding holds the pose."""
    e = actions.shape[0]
    yaw = np.concatenate([np.zeros((e, 1)), np.cumsum(actions[:, :, 2], axis=1)], axis=1)
    steps = geometry.rotate(actions[:, :, :2], yaw[:, :-1])
    xy = np.concatenate([np.zeros((e, 1, 2)), np.cumsum(steps, axis=1)], axis=1)
    return xy, geometry.wrap(yaw)


def navigation_metrics(
    pred_actions: Sequence[F64],
    gt_actions: Sequence[F64],
    mean_step_m: Sequence[float] | F64,
    length_policy: str = "hold",
) -> NavigationBatch:
    """Per-episode metrics for E episodes: ``pred_actions[i]`` (L_i, 3), ``gt_actions[i]`` (T_i - 1, 3)."""
    if length_policy not in LENGTH_POLICIES:
        raise ValueError(f"unknown length policy {length_policy!r}")
    n_ep = len(pred_actions)
    lens = np.array([len(a) for a in pred_actions], dtype=np.int64)
    t_gt = np.array([len(a) + 1 for a in gt_actions], dtype=np.int64)
    if n_ep == 0:
        z = np.zeros(0)
        return NavigationBatch(z, z, z, z, np.zeros(0, bool), lens, t_gt - 1, np.asarray(mean_step_m, float))
    n_full = np.maximum(lens, t_gt - 1) + 1  # hold: N = max(L, T-1) + 1
    n_max = int(n_full.max())
    acts = _pack([np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in pred_actions], n_max - 1)
    p_hat, psi_hat = integrate_batch(acts)
    gt = _pack([np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in gt_actions], n_max - 1)
    p_gt, psi_gt = integrate_batch(gt)

    n_used = n_full if length_policy == "hold" else np.minimum(lens, t_gt - 1) + 1
    idx = np.arange(n_max)
    pose_mask = idx[None, :] < n_used[:, None]  # (E, n_max)
    pair_mask = idx[None, : n_max - 1] < (n_used - 1)[:, None]  # (E, n_max-1)

    err2 = np.sum((p_hat - p_gt) ** 2, axis=2)
    ate = np.sqrt(np.sum(err2 * pose_mask, axis=1) / n_used)

    # Relative motion of each consecutive pair in the frame of the pair's first pose.
    rel_hat = geometry.rotate(np.diff(p_hat, axis=1), -psi_hat[:, :-1])
    rel_gt = geometry.rotate(np.diff(p_gt, axis=1), -psi_gt[:, :-1])
    rpe2 = np.sum((rel_hat - rel_gt) ** 2, axis=2)
    drot = geometry.wrap(geometry.wrap(np.diff(psi_hat, axis=1)) - geometry.wrap(np.diff(psi_gt, axis=1)))
    n_pairs = n_used - 1
    safe = np.maximum(n_pairs, 1)  # truncate with L = 0 has no pair: RPE is 0 there by definition
    rpe = np.sqrt(np.sum(rpe2 * pair_mask, axis=1) / safe)
    rpe_rot = np.degrees(np.sqrt(np.sum(drot**2 * pair_mask, axis=1) / safe))

    rows = np.arange(n_ep)
    goal = p_gt[rows, t_gt - 1]
    fde = np.linalg.norm(p_hat[rows, lens] - goal, axis=1)
    sbar = np.asarray(mean_step_m, dtype=np.float64)
    return NavigationBatch(
        ate_m=ate,
        rpe_m=rpe,
        rpe_rot_deg=rpe_rot,
        fde_m=fde,
        success=fde < sbar,
        pred_steps=lens,
        gt_steps=t_gt - 1,
        mean_step_m=sbar,
    )
