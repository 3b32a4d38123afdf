"""Imagination scoring: one-step and rollout frames vs GT frames (SSIM, PSNR, LPIPS, DreamSim)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from lcvn_bench.errors import EnvironmentProblem, Problem, StoreError, UsageError, ValidationFailed
from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
from lcvn_bench.scoring.imagination import psnr, ssim
from lcvn_bench.scoring.manifest import gt_jpeg_frames, has_frames
from lcvn_bench.scoring.protocol import load_protocol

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


def score_imagination(
    preds: Predictions,
    manifest: Mapping[str, Any],
    rows: list[dict[str, Any]],
    *,
    weights: PerceptualWeights | None,
    strict_weights: bool,
    frame_metrics: Mapping[str, FrameMetric] | None,
) -> tuple[dict[str, Any], dict[str, str], dict[str, dict[str, str]]]:
    spec = preds.imagination
    assert spec is not None
    if not has_frames(manifest):
        raise UsageError(
            "imagination is declared but the manifest holds no GT frames",
            hint="keep <manifest>.frames.parquet next to the manifest JSON",
        )
    proto = load_protocol()
    metrics, skipped, hashes = _perceptual_metrics(weights, strict_weights, frame_metrics)
    names = ["ssim", "psnr", *metrics]
    k, n = spec.context_frames, spec.rollout_steps
    one: dict[str, list[float]] = {m: [] for m in names}
    roll: dict[str, list[list[float]]] = {m: [[] for _ in range(n)] for m in names}
    problems: list[Problem] = []
    pending: list[tuple[str, int, np.ndarray, np.ndarray, dict[str, Any]]] = []  # (kind, step, pred, gt, row)

    def flush() -> None:
        if not pending:
            return
        a = np.stack([p[2] for p in pending])
        b = np.stack([p[3] for p in pending])
        for name, m in metrics.items():
            d = m.distances(a, b)
            for (kind, step, _, _, row), v in zip(pending, d, strict=True):
                if kind == "one":
                    one[name].append(float(v))
                    row.setdefault(f"_{name}", []).append(float(v))
                else:
                    roll[name][step].append(float(v))
                    if step == n - 1:
                        row[f"{name}@{n}"] = float(v)
        pending.clear()

    by_id = {r["id"]: r for r in rows}
    cached_tid, gt_frames = None, []
    for e in manifest["episodes"]:
        ep = preds.episodes[e["id"]]
        row = by_id[e["id"]]
        if cached_tid != e["trajectory"]:
            jpegs = gt_jpeg_frames(manifest, e["trajectory"])
            if len(jpegs) != manifest["trajectories"][e["trajectory"]]["n_frames"]:
                raise StoreError(
                    f"manifest has {len(jpegs)} GT frames for {e['trajectory']}, expected one per pose"
                )
            gt_frames = [gt_frame_rgb(j) for j in jpegs]
            cached_tid = e["trajectory"]
        items: list[tuple[str, int, int, Any]] = []
        if ep.one_step is not None:
            items += [("one", t, t, p) for t, p in sorted(ep.one_step.items())]
        if ep.rollout is not None:
            items += [("roll", i, k + i, p) for i, p in enumerate(ep.rollout)]
        for kind, step, gt_index, p in items:
            try:
                img = load_png_rgb(p)
            except (OSError, ValueError, SyntaxError) as exc:
                problems.append(
                    Problem("E_IMAGE_UNREADABLE", f"{p}: cannot decode the PNG ({exc})", ep.line, ep.id)
                )
                continue
            gt = gt_frames[gt_index]
            s, q = ssim(img, gt), psnr(img, gt)
            if kind == "one":
                one["ssim"].append(s)
                one["psnr"].append(q)
                row.setdefault("_ssim", []).append(s)
                row.setdefault("_psnr", []).append(q)
            else:
                roll["ssim"][step].append(s)
                roll["psnr"][step].append(q)
                if step == n - 1:
                    row[f"ssim@{n}"], row[f"psnr@{n}"] = s, q
            if metrics:
                pending.append((kind, step, img, gt, row))
                if len(pending) >= _BATCH:
                    flush()
    flush()
    if problems:
        raise ValidationFailed(str(preds.path), problems[:50], total=len(problems))
    for r in rows:  # per-episode one-step means for the CSV
        for name in names:
            vals = r.pop(f"_{name}", None)
            r[name] = float(np.mean(vals)) if vals else None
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
        "n_one_step_frames": len(one["ssim"]),
        "n_rollout_episodes": len(roll["ssim"][n - 1]),
        "summary": summary,
        "rollout_curve": curves,
        "leaderboard_rollout_steps": lb_n,
    }
    return result, skipped, hashes
