"""Imagination scoring: one-step and rollout frames vs GT frames (SSIM, PSNR, LPIPS, DreamSim)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lcvn_bench.errors import EnvironmentProblem, Problem, StoreError, UsageError, ValidationFailed
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
from lcvn_bench.scoring.imagination import psnr, ssim
from lcvn_bench.scoring.manifest import gt_jpeg_frames, has_frames, stale_of
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.targets import rules_of

if TYPE_CHECKING:
    from lcvn_bench.scoring.perceptual import FrameMetric, PerceptualWeights
    from lcvn_bench.scoring.validate import Predictions

_BATCH = 32


def _perceptual_metrics(
    weights: PerceptualWeights | None, strict: bool, override: Mapping[str, FrameMetric] | None
) -> tuple[dict[str, Any], dict[str, str], dict[str, dict[str, str]]]:
    """Build the usable perceptual metrics; return (metrics, skipped reasons, weight hashes)."""
    skipped: dict[str, str] = {}
    hashes: dict[str, dict[str, str]] = {}
    metrics: dict[str, Any] = {}
    if override is not None:
        for name in ("lpips", "dreamsim"):
            m = override.get(name)
            if m is None:
                skipped[name] = "metric not provided"
            elif not m.verified:
                # Guard: numbers from random or unchecked weights never reach a scores file.
                skipped[name] = "model weights not verified (random or unknown weights); not reported"
                if strict:
                    raise EnvironmentProblem(f"{name}: weights not verified")
            else:
                metrics[name] = m
                hashes[name] = dict(m.files)
        return metrics, skipped, hashes
    from lcvn_bench.scoring import perceptual as pc

    w = weights or pc.PerceptualWeights.resolve()
    for name, check_fn, build_fn in (
        ("lpips", pc.check_lpips_weights, pc.build_lpips),
        ("dreamsim", pc.check_dreamsim_weights, pc.build_dreamsim),
    ):
        chk = check_fn(w)
        if not chk.ok:
            if strict:
                raise EnvironmentProblem(
                    f"{name} cannot be computed: {chk.reason}",
                    hint="give the weight locations, or drop --strict-weights to skip it",
                )
            skipped[name] = chk.reason
            continue
        metrics[name] = build_fn(w, chk)
        hashes[name] = dict(chk.files)
    return metrics, skipped, hashes


def _summ(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


@dataclass(frozen=True)
class _Item:
    kind: str  # "one" or "roll"
    step: int  # one-step: t; rollout: entry (0-based)
    gt_index: int
    path: Path
    episode: int  # position of the episode in the manifest


def _frame_scores(job: tuple[list[bytes], list[tuple[int, Path]]]) -> list[tuple[float, float] | str]:
    """SSIM and PSNR of (GT index, frame file) pairs of one trajectory; a str is a decode error.

    Module level, so a process pool can run it; the values do not depend on where it runs.
    """
    jpegs, pairs = job
    gt: dict[int, Any] = {}
    out: list[tuple[float, float] | str] = []
    for gi, p in pairs:
        try:
            img = load_png_rgb(p)
        except (OSError, ValueError, SyntaxError) as exc:
            out.append(f"cannot decode the PNG ({exc})")
            continue
        if gi not in gt:
            gt[gi] = gt_frame_rgb(jpegs[gi])
        out.append((ssim(img, gt[gi]), psnr(img, gt[gi])))
    return out


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


#: Below this many frames a process pool costs more to start than it saves.
_MIN_FRAMES_FOR_POOL = 64


def score_imagination(
    preds: Predictions,
    manifest: Mapping[str, Any],
    rows: list[dict[str, Any]],
    *,
    weights: PerceptualWeights | None,
    strict_weights: bool,
    frame_metrics: Mapping[str, FrameMetric] | None,
    workers: int | None = None,
) -> tuple[dict[str, Any], dict[str, str], dict[str, dict[str, str]]]:
    """Imagination block of scores.json. SSIM/PSNR run over ``workers`` processes (default: all
    cores); the result is identical for any worker count."""
    spec = preds.imagination
    assert spec is not None
    if not has_frames(manifest):
        raise UsageError(
            "imagination is declared but the manifest holds no GT frames",
            hint="keep <manifest>.frames.parquet next to the manifest JSON",
        )
    proto = load_protocol(manifest["protocol"]["name"])
    rules = rules_of(proto)
    metrics, skipped, hashes = _perceptual_metrics(weights, strict_weights, frame_metrics)
    names = ["ssim", "psnr", *metrics]
    k, n = spec.context_frames, spec.rollout_steps
    eps = manifest["episodes"]

    # 1. the frames to score, grouped by trajectory (a trajectory's styles share the GT frames)
    groups: dict[str, list[_Item]] = {}
    n_stale_skipped = 0
    for i, e in enumerate(eps):
        ep = preds.episodes[e["id"]]
        tid = e["trajectory"]
        stale = stale_of(manifest, tid)
        n_frames = int(manifest["trajectories"][tid]["n_frames"])
        items = groups.setdefault(tid, [])
        for t, p in sorted((ep.one_step or {}).items()):
            if rules.scored(t, stale):
                items.append(_Item("one", t, t, p, i))
            else:
                n_stale_skipped += 1
        for j, p in enumerate(ep.rollout or []):
            if rules.in_at_m(k, n, j + 1, n_frames, stale):
                items.append(_Item("roll", j, rules.rollout_gt_index(k, j), p, i))
            else:
                n_stale_skipped += 1
    tids = [t for t, items in groups.items() if items]
    jobs = []
    for tid in tids:
        jpegs = gt_jpeg_frames(manifest, tid)
        if len(jpegs) != manifest["trajectories"][tid]["n_frames"]:
            raise StoreError(f"manifest has {len(jpegs)} GT frames for {tid}, expected one per pose")
        jobs.append((jpegs, [(it.gt_index, it.path) for it in groups[tid]]))

    # 2. SSIM / PSNR, in parallel, results in input order
    n_total = sum(len(j[1]) for j in jobs)
    w = default_workers() if workers is None else workers
    if w < 1:
        raise UsageError(f"--workers must be at least 1 (got {w})")
    config = ExecutorConfig(workers=w if n_total >= _MIN_FRAMES_FOR_POOL else 1)
    results = list(map_ordered(_frame_scores, jobs, config))

    # 3. aggregate in manifest order
    one: dict[str, list[float]] = {m: [] for m in names}
    roll: dict[str, list[list[float]]] = {m: [[] for _ in range(n)] for m in names}
    per_ep_one: dict[int, dict[str, list[float]]] = {}
    per_ep_last: dict[int, dict[str, float]] = {}
    problems: list[Problem] = []
    for tid, res in zip(tids, results, strict=True):
        for it, r in zip(groups[tid], res, strict=True):
            ep = preds.episodes[eps[it.episode]["id"]]
            if isinstance(r, str):
                written, jpath = preds.frame_refs.get(it.path, (it.path.name, "$.imagination"))
                problems.append(Problem("E_IMAGE_UNREADABLE", f"{written}: {r}", ep.line, ep.id, jpath))
                continue
            _add(it, {"ssim": r[0], "psnr": r[1]}, one, roll, per_ep_one, per_ep_last, n)
    if problems:
        raise ValidationFailed(str(preds.path), problems[:50], total=len(problems))
    if metrics:
        _perceptual_pass(groups, tids, manifest, metrics, one, roll, per_ep_one, per_ep_last, n)
    for i, row in enumerate(rows):  # per-episode one-step means for the CSV
        vals = per_ep_one.get(i, {})
        for name in names:
            row[name] = float(np.mean(vals[name])) if vals.get(name) else None
        for name, last in per_ep_last.get(i, {}).items():
            row[f"{name}@{n}"] = last
    lb_n = int(proto.data["imagination"]["leaderboard_rollout_steps"])
    summary: dict[str, Any] = {}
    for name in ["ssim", "psnr", "lpips", "dreamsim"]:
        summary[name] = _summ(one[name]) if name in names and spec.one_step else None
        summary[f"{name}@{n}"] = _summ(roll[name][n - 1]) if name in names else None
        if n >= lb_n and n != lb_n:
            summary[f"{name}@{lb_n}"] = _summ(roll[name][lb_n - 1]) if name in names else None
    curves = {name: [_summ(roll[name][i]) for i in range(n)] for name in names}
    result = {
        "context_frames": k,
        "one_step_declared": spec.one_step,
        "rollout_steps": n,
        "target_start": rules.fixed_start,
        "n_one_step_frames": len(one["ssim"]),
        "n_rollout_episodes": len(roll["ssim"][n - 1]),
        "n_rollout_episodes_at": {str(m): len(roll["ssim"][m - 1]) for m in sorted({n, lb_n}) if m <= n},
        "n_stale_frames_skipped": n_stale_skipped,
        "summary": summary,
        "rollout_curve": curves,
        "leaderboard_rollout_steps": lb_n,
    }
    return result, skipped, hashes


def _add(
    it: _Item,
    values: Mapping[str, float],
    one: dict[str, list[float]],
    roll: dict[str, list[list[float]]],
    per_ep_one: dict[int, dict[str, list[float]]],
    per_ep_last: dict[int, dict[str, float]],
    n: int,
) -> None:
    for name, v in values.items():
        if it.kind == "one":
            one[name].append(v)
            per_ep_one.setdefault(it.episode, {}).setdefault(name, []).append(v)
        else:
            roll[name][it.step].append(v)
            if it.step == n - 1:
                per_ep_last.setdefault(it.episode, {})[name] = v


def _perceptual_pass(
    groups: Mapping[str, list[_Item]],
    tids: list[str],
    manifest: Mapping[str, Any],
    metrics: Mapping[str, Any],
    one: dict[str, list[float]],
    roll: dict[str, list[list[float]]],
    per_ep_one: dict[int, dict[str, list[float]]],
    per_ep_last: dict[int, dict[str, float]],
    n: int,
) -> None:
    """LPIPS / DreamSim in this process (torch), in batches, in the same order as SSIM/PSNR."""
    pending: list[tuple[_Item, np.ndarray, np.ndarray]] = []

    def flush() -> None:
        if not pending:
            return
        a = np.stack([p[1] for p in pending])
        b = np.stack([p[2] for p in pending])
        for name, m in metrics.items():
            d = m.distances(a, b)
            for (it, _, _), v in zip(pending, d, strict=True):
                _add(it, {name: float(v)}, one, roll, per_ep_one, per_ep_last, n)
        pending.clear()

    for tid in tids:
        jpegs = gt_jpeg_frames(manifest, tid)
        gt: dict[int, np.ndarray] = {}
        for it in groups[tid]:
            if it.gt_index not in gt:
                gt[it.gt_index] = gt_frame_rgb(jpegs[it.gt_index])
            pending.append((it, load_png_rgb(it.path), gt[it.gt_index]))
            if len(pending) >= _BATCH:
                flush()
    flush()
