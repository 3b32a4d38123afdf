"""Navigation metrics: oracle, integration, and a cross-check against a plain-loop implementation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_scoring_support import header, make_manifest, noisy_episodes, oracle_episodes

from lcvn_bench import geometry
from lcvn_bench.scoring.manifest import load_manifest
from lcvn_bench.scoring.navigation import integrate_batch, navigation_metrics
from lcvn_bench.scoring.predictions import write_predictions
from lcvn_bench.scoring.score import score_predictions


def _loop_poses(actions):
    """The spec's recursion, one step at a time: move in the current heading, then turn."""
    x = y = psi = 0.0
    out = [(x, y, psi)]
    for dx, dy, dpsi in actions:
        x, y = x + math.cos(psi) * dx - math.sin(psi) * dy, y + math.sin(psi) * dx + math.cos(psi) * dy
        psi += dpsi
        out.append((x, y, psi))
    return out


def _wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def _loop_metrics(pred, gt, sbar, policy):
    ph, pg = _loop_poses(pred), _loop_poses(gt)
    L, T = len(pred), len(gt) + 1
    n = max(L, T - 1) + 1 if policy == "hold" else min(L, T - 1) + 1
    ph = ph + [ph[-1]] * (n - len(ph))
    pg = pg + [pg[-1]] * (n - len(pg))
    ate = math.sqrt(sum((ph[i][0] - pg[i][0]) ** 2 + (ph[i][1] - pg[i][1]) ** 2 for i in range(n)) / n)
    se = sr = 0.0
    for i in range(n - 1):

        def rel(p, i=i):
            dx, dy, c, s = p[i + 1][0] - p[i][0], p[i + 1][1] - p[i][1], math.cos(p[i][2]), math.sin(p[i][2])
            return c * dx + s * dy, -s * dx + c * dy

        (ax, ay), (bx, by) = rel(ph), rel(pg)
        se += (ax - bx) ** 2 + (ay - by) ** 2
        sr += _wrap(_wrap(ph[i + 1][2] - ph[i][2]) - _wrap(pg[i + 1][2] - pg[i][2])) ** 2
    k = max(n - 1, 1)
    full_h = _loop_poses(pred)
    fde = math.hypot(full_h[L][0] - pg[T - 1][0], full_h[L][1] - pg[T - 1][1])
    return ate, math.sqrt(se / k), math.degrees(math.sqrt(sr / k)), fde, fde < sbar


@pytest.mark.parametrize("policy", ["hold", "truncate"])
def test_metrics_match_plain_loop_implementation(policy: str) -> None:
    rng = np.random.default_rng(42)
    preds, gts, sbars = [], [], []
    for _ in range(60):
        T = int(rng.integers(2, 30))
        L = int(rng.integers(0, 40))
        gts.append(
            np.column_stack([rng.uniform(0, 1, T - 1), rng.normal(0, 0.2, T - 1), rng.uniform(-3, 3, T - 1)])
        )
        preds.append(np.column_stack([rng.normal(0.3, 0.3, L), rng.normal(0, 0.3, L), rng.uniform(-3, 3, L)]))
        sbars.append(float(rng.uniform(0.1, 2.0)))
    nav = navigation_metrics(preds, gts, sbars, length_policy=policy)
    for i in range(60):
        ate, rpe, rrot, fde, ok = _loop_metrics(preds[i].tolist(), gts[i].tolist(), sbars[i], policy)
        assert nav.ate_m[i] == pytest.approx(ate, abs=1e-9)
        assert nav.rpe_m[i] == pytest.approx(rpe, abs=1e-9)
        assert nav.rpe_rot_deg[i] == pytest.approx(rrot, abs=1e-7)
        assert nav.fde_m[i] == pytest.approx(fde, abs=1e-9)
        assert bool(nav.success[i]) == ok


def test_batch_integration_is_bitwise_geometry_integrate_actions() -> None:
    rng = np.random.default_rng(1)
    acts = [rng.normal(0, 1, (int(rng.integers(0, 20)), 3)) for _ in range(20)]
    packed = np.zeros((20, 20, 3))
    for i, a in enumerate(acts):
        packed[i, : len(a)] = a
    xy, yaw = integrate_batch(packed)
    for i, a in enumerate(acts):
        gxy, gyaw = geometry.integrate_actions(a)
        assert np.array_equal(xy[i, : len(a) + 1], gxy) and np.array_equal(yaw[i, : len(a) + 1], gyaw)
        assert np.array_equal(xy[i, len(a) :], np.repeat(gxy[-1:], 20 - len(a) + 1, 0))  # hold


def test_integrating_gt_actions_reproduces_gt_poses(tmp_path: Path) -> None:
    m, _ = make_manifest(tmp_path, n=10)
    for tr in m["trajectories"].values():
        xy, yaw = geometry.integrate_actions(tr["actions"])
        assert np.max(np.abs(xy - np.asarray(tr["xy_m"]))) < 1e-9
        assert np.max(np.abs(geometry.wrap(yaw - np.asarray(tr["yaw_rad"])))) < 1e-9
        # the loop recursion of the spec agrees too
        lp = np.asarray(_loop_poses(tr["actions"]))
        assert np.max(np.abs(lp[:, :2] - np.asarray(tr["xy_m"]))) < 1e-9


def test_gt_oracle_scores_zero_error_and_full_success(tmp_path: Path) -> None:
    m, mpath = make_manifest(tmp_path, n=15)
    p = write_predictions(tmp_path / "oracle.jsonl", header(), oracle_episodes(m))
    s = score_predictions(p, load_manifest(mpath))
    nav = s["navigation"]
    assert nav["ate_m"] == 0.0 and nav["rpe_m"] == 0.0 and nav["rpe_rot_deg"] == 0.0 and nav["fde_m"] == 0.0
    assert nav["sr"] == 1.0 and nav["stop_rate"] == 1.0
    assert s["n_episodes"] == m["n_episodes"]
    assert set(nav["by_style"]) == {"concise", "intricate", "landmark"}


def test_hold_penalises_stopping_early_where_truncate_does_not(tmp_path: Path) -> None:
    m, _mpath = make_manifest(tmp_path, n=6, t_range=(8, 12))
    eps = [
        {"id": e["id"], "actions": m["trajectories"][e["trajectory"]]["actions"][:2], "stop": True}
        for e in m["episodes"]
    ]
    p = write_predictions(tmp_path / "short.jsonl", header(), eps)
    hold = score_predictions(p, m)
    trunc = score_predictions(p, m, length_policy="truncate")
    assert trunc["navigation"]["ate_m"] == 0.0 and trunc["navigation"]["rpe_m"] == 0.0
    assert hold["navigation"]["ate_m"] > 0.1 and hold["navigation"]["rpe_m"] > 0.0
    assert trunc["length_policy"] == "truncate" and trunc["leaderboard_eligible"] is False


def test_aggregates_are_means_over_all_episodes_and_breakdowns(tmp_path: Path) -> None:
    from lcvn_bench.scoring.score import score_with_details

    m, _ = make_manifest(tmp_path, n=12)
    p = write_predictions(tmp_path / "noisy.jsonl", header(), noisy_episodes(m, 3))
    det = score_with_details(p, m)
    ate = np.array([r["ate_m"] for r in det.rows])
    assert det.scores["navigation"]["ate_m"] == pytest.approx(ate.mean(), rel=1e-12)
    for src, block in det.scores["navigation"]["by_source"].items():
        sel = [r for r in det.rows if r["source"] == src]
        assert block["n_episodes"] == len(sel)
        assert block["fde_steps"] == pytest.approx(np.mean([r["fde_m"] / m["mean_step_m"][src] for r in sel]))
    assert det.scores["navigation"]["mean_gt_steps"] == pytest.approx(
        np.mean([r["gt_steps"] for r in det.rows])
    )


def test_success_threshold_is_strict() -> None:
    gt = [np.array([[1.0, 0.0, 0.0]])]
    exact = navigation_metrics([np.array([[0.5, 0.0, 0.0]])], gt, [0.5])
    assert exact.fde_m[0] == 0.5 and not exact.success[0]
    inside = navigation_metrics([np.array([[0.51, 0.0, 0.0]])], gt, [0.5])
    assert inside.success[0]
