"""Score a predictions file against a manifest under its protocol: the ``scores.json`` object."""

from __future__ import annotations

import datetime as _dt
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lcvn_bench import __version__
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.scoring import heldout
from lcvn_bench.scoring.manifest import gt_actions as _gt_actions
from lcvn_bench.scoring.manifest import track_of, validate_manifest
from lcvn_bench.scoring.navigation import LENGTH_POLICIES, NavigationBatch, navigation_metrics
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.validate import Predictions, read_predictions

if TYPE_CHECKING:  # perceptual imports torch lazily
    from lcvn_bench.scoring.perceptual import FrameMetric, PerceptualWeights

#: The split scored for the board from private ground truth (``dataset.blind.BLIND_SPLIT``).
BLIND_SPLIT = "test"
NAV_KEYS = ("ate_m", "rpe_m", "rpe_rot_deg", "fde_m", "sr", "ate_steps", "fde_steps")


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if len(x) else float("nan")


def _nav_summary(nav: NavigationBatch, sel: np.ndarray, stop: np.ndarray, blind: bool) -> dict[str, Any]:
    """The navigation block of a selection of episodes. For the blind split (``blind``) it holds no
    aggregate of the private ground truth beyond the scores themselves: no ``mean_gt_steps``."""
    out = {
        "n_episodes": int(sel.sum()),
        "ate_m": _mean(nav.ate_m[sel]),
        "rpe_m": _mean(nav.rpe_m[sel]),
        "rpe_rot_deg": _mean(nav.rpe_rot_deg[sel]),
        "fde_m": _mean(nav.fde_m[sel]),
        "sr": _mean(nav.success[sel].astype(np.float64)),
        "ate_steps": _mean(nav.ate_steps[sel]),
        "fde_steps": _mean(nav.fde_steps[sel]),
        "stop_rate": _mean(stop[sel].astype(np.float64)),
        "mean_pred_steps": _mean(nav.pred_steps[sel].astype(np.float64)),
    }
    if not blind:
        out["mean_gt_steps"] = _mean(nav.gt_steps[sel].astype(np.float64))
    return out


@dataclass
class ScoreDetails:
    scores: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)  # per episode, manifest order
    predictions: Predictions | None = None


def _package_versions(names: Sequence[str]) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def score_predictions(
    predictions_path: str | Path,
    manifest: Mapping[str, Any],
    *,
    length_policy: str = "hold",
    weights: PerceptualWeights | None = None,
    strict_weights: bool = False,
    workers: int | None = None,
    protocol: str | None = None,
) -> dict[str, Any]:
    """Validate and score ``predictions_path``; returns the scores.json object.

    Raises ``ValidationFailed`` (exit 2) for a rejected file, ``EnvironmentProblem`` (exit 3) for missing
    perceptual weights with ``strict_weights``.
    """
    return score_with_details(
        predictions_path,
        manifest,
        length_policy=length_policy,
        weights=weights,
        strict_weights=strict_weights,
        workers=workers,
        protocol=protocol,
    ).scores


def score_with_details(
    predictions_path: str | Path,
    manifest: Mapping[str, Any],
    *,
    length_policy: str = "hold",
    weights: PerceptualWeights | None = None,
    strict_weights: bool = False,
    frame_metrics: Mapping[str, FrameMetric] | None = None,
    workers: int | None = None,
    protocol: str | None = None,
) -> ScoreDetails:
    """As ``score_predictions`` plus per-episode rows. ``frame_metrics`` replaces the LPIPS/DreamSim
    builders (tests); an unverified metric is never reported. The manifest's protocol decides the
    rules; ``protocol``, when given, must be that protocol. ``workers``: processes for SSIM/PSNR
    (default all cores; the values do not depend on it)."""
    if length_policy not in LENGTH_POLICIES:
        raise UsageError(f"unknown length policy {length_policy!r}", hint="use hold (default) or truncate")
    validate_manifest(manifest)
    proto = load_protocol(manifest["protocol"]["name"])  # every shipped protocol stays scorable
    if protocol is not None and protocol != proto.name:
        raise StoreError(
            f"the manifest was built under protocol {proto.name}, not {protocol}",
            hint=f"rebuild it with `lcvn-bench manifest --protocol {protocol}`",
        )
    preds = read_predictions(predictions_path, manifest)

    eps = manifest["episodes"]
    trajs = manifest["trajectories"]
    sbar = manifest["mean_step_m"]
    pred_actions = [preds.episodes[e["id"]].actions for e in eps]
    gt_actions = [_gt_actions(manifest, e["trajectory"]) for e in eps]
    src = np.array([trajs[e["trajectory"]]["source"] for e in eps])
    style = np.array([e["style"] for e in eps])
    mstep = np.array([sbar[s] for s in src], dtype=np.float64)
    stop = np.array([preds.episodes[e["id"]].stop for e in eps], dtype=bool)
    track = np.array([track_of(manifest, e["trajectory"]) for e in eps])
    nav = navigation_metrics(pred_actions, gt_actions, mstep, length_policy=length_policy)

    # the imagination part of a blind split publishes its actions: it is never scored for navigation
    all_sel = track != "imagination"
    blind = manifest["split"] == BLIND_SPLIT  # its scores go back to submitters
    navigation = _nav_summary(nav, all_sel, stop, blind)
    navigation["by_style"] = {
        s: _nav_summary(nav, all_sel & (style == s), stop, blind)
        for s in proto.styles
        if (all_sel & (style == s)).any()
    }
    navigation["by_source"] = {
        s: _nav_summary(nav, all_sel & (src == s), stop, blind) for s in sorted(set(src[all_sel].tolist()))
    }

    rows = []
    for i, e in enumerate(eps):
        rows.append(
            {
                "id": e["id"],
                "source": src[i],
                "style": style[i],
                "gt_steps": int(nav.gt_steps[i]),
                "pred_steps": int(nav.pred_steps[i]),
                "stop": bool(stop[i]),
                "ate_m": float(nav.ate_m[i]),
                "rpe_m": float(nav.rpe_m[i]),
                "rpe_rot_deg": float(nav.rpe_rot_deg[i]),
                "fde_m": float(nav.fde_m[i]),
                "success": bool(nav.success[i]),
                "ate_steps": float(nav.ate_steps[i]),
                "fde_steps": float(nav.fde_steps[i]),
                "mean_step_m": float(mstep[i]),
                "track": str(track[i]),
            }
        )

    skipped: dict[str, str] = {}
    env_weights: dict[str, dict[str, str]] = {}
    imagination = None
    packages = ["numpy", "pyarrow", "pillow"]
    if preds.imagination is not None:
        from lcvn_bench.scoring.imagination_score import score_imagination  # lazy: not for navigation-only

        imagination, skipped, env_weights = score_imagination(
            preds,
            manifest,
            rows,
            weights=weights,
            strict_weights=strict_weights,
            frame_metrics=frame_metrics,
            workers=workers,
        )
        packages += ["torch", "lpips", "dreamsim"]
    elif strict_weights:
        pass  # nothing perceptual to compute: the flag has no effect

    scores: dict[str, Any] = {
        "protocol": proto.record(),
        "scorer": {"name": "lcvn-bench", "version": __version__},
        "split": manifest["split"],
        "manifest_sha256": manifest["sha256"],
        # which data the ground truth is: the board marks entries scored on the demo world's data
        "dataset": {"name": str(manifest.get("dataset") or ""), "synthetic": bool(manifest.get("synthetic"))},
        "predictions_sha256": preds.sha256,
        "length_policy": length_policy,
        "leaderboard_eligible": length_policy == "hold",
        "n_episodes": len(eps),
        "n_episodes_by_track": {t: int((track == t).sum()) for t in sorted(set(track.tolist()))},
        "n_excluded_trajectories": len(manifest.get("excluded", [])),
        "mean_step_m": dict(sbar),
        # the training record's digest and sizes (its lists stay with the predictions)
        "method": _method_block(preds.header.get("method"), preds.trained_on),
        "held_out": heldout.held_out(preds.trained_on, manifest),
        "navigation": navigation,
        "imagination": imagination,
        "skipped_metrics": skipped,
        # per-episode values for `lcvn-bench compare`; none for the blind split, whose scores go
        # back to submitters (one value per episode would tell more of the private ground truth)
        "episodes": None if blind else episode_values(rows),
        "environment": {
            "python": platform.python_version(),
            "packages": _package_versions(packages),
            "weights": env_weights,
        },
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    return ScoreDetails(scores=scores, rows=rows, predictions=preds)


#: The per-episode columns kept in scores.json (the CSV of ``--episodes-csv`` has every column).
EPISODE_KEYS = ("id", "track", "style", "ate_m", "rpe_m", "rpe_rot_deg", "fde_m", "success")


def episode_values(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The ``episodes`` block: id, track, style, the navigation metrics and any imagination means
    (``ssim``, ``psnr@8``, ...) of each episode, in manifest order."""
    out = []
    for r in rows:
        e = {k: r[k] for k in EPISODE_KEYS}
        e.update({k: v for k, v in r.items() if _is_frame_metric(k)})
        out.append(e)
    return out


def _is_frame_metric(key: str) -> bool:
    return key.split("@")[0] in ("ssim", "psnr", "lpips", "dreamsim")


def _method_block(method: Any, record: Mapping[str, Any] | None) -> Any:
    """The header's method block with its training record (inline or from its file) summarised."""
    if not isinstance(method, Mapping) or "trained_on" not in method:
        return method
    return {**method, "trained_on": heldout.summary(record)}


def leaderboard_entry(scores: Mapping[str, Any]) -> dict[str, Any]:
    """The leaderboard record of a scored submission (method block + metrics + hashes)."""
    if not scores.get("leaderboard_eligible"):
        raise UsageError(
            f"length policy {scores.get('length_policy')!r} is a compat mode; leaderboard entries need 'hold'"
        )
    nav = {k: scores["navigation"][k] for k in (*NAV_KEYS, "stop_rate", "n_episodes")}
    im = scores.get("imagination")
    return {
        "method": scores.get("method"),
        "split": scores["split"],
        "protocol": scores["protocol"],
        "scorer": scores["scorer"],
        "manifest_sha256": scores["manifest_sha256"],
        "dataset": scores.get("dataset") or {"name": "", "synthetic": False},
        "predictions_sha256": scores["predictions_sha256"],
        "length_policy": scores["length_policy"],
        "metrics": {"navigation": nav, "imagination": None if im is None else im.get("summary")},
        "skipped_metrics": scores.get("skipped_metrics", {}),
        "held_out": scores.get("held_out") or {"status": "unknown", "why": "scored before held-out checks"},
        "date": scores["date"],
    }


__all__ = ["ScoreDetails", "episode_values", "leaderboard_entry", "score_predictions", "score_with_details"]
