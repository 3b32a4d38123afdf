"""What the ``score`` and ``manifest`` commands do (kept out of the CLI module so it stays thin)."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.errors import UsageError


def _manifest_for(
    dataset: Path | None, split: str | None, manifest: Path | None, protocol: str | None = None
) -> dict:
    from lcvn_bench.scoring.manifest import load_manifest, manifest_from_dataset
    from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL

    if manifest is not None:
        m = load_manifest(manifest)
        if split is not None and split != m["split"]:
            raise UsageError(f"--split {split} but the manifest is for split {m['split']!r}")
        return m
    if dataset is None or split is None:
        raise UsageError("give --dataset DIR --split NAME, or --manifest FILE")
    return manifest_from_dataset(dataset, split, protocol=protocol or DEFAULT_PROTOCOL)


def run_score(
    *,
    predictions: Path,
    dataset: Path | None,
    split: str | None,
    manifest: Path | None,
    out: Path | None,
    episodes_csv: Path | None,
    leaderboard_entry: Path | None,
    plots: Path | None,
    length_policy: str,
    torch_home: Path | None,
    lpips_weights: Path | None,
    dreamsim_cache: Path | None,
    strict_weights: bool,
    device: str,
    workers: int | None = None,
    protocol: str | None = None,
) -> int:
    from lcvn_bench.scoring.output import write_episodes_csv, write_json
    from lcvn_bench.scoring.perceptual import PerceptualWeights
    from lcvn_bench.scoring.score import leaderboard_entry as make_entry
    from lcvn_bench.scoring.score import score_with_details

    if leaderboard_entry is not None and length_policy != "hold":
        raise UsageError("--leaderboard-entry needs --length-policy hold (truncate is a compat mode)")
    m = _manifest_for(dataset, split, manifest, protocol)
    weights = PerceptualWeights.resolve(torch_home, lpips_weights, dreamsim_cache, device)
    det = score_with_details(
        predictions,
        m,
        length_policy=length_policy,
        weights=weights,
        strict_weights=strict_weights,
        workers=workers,
        protocol=protocol,
    )
    out = out or predictions.parent / "scores.json"
    write_json(det.scores, out)
    nav = det.scores["navigation"]
    n_img_part = det.scores.get("n_episodes_by_track", {}).get("imagination", 0)
    typer.echo(
        f"scored {nav['n_episodes']} episodes"
        + (f" (+ {n_img_part} of the imagination part, rollouts only)" if n_img_part else "")
        + " "
        f"({det.scores['split']}, {det.scores['protocol']['name']}, "
        f"{length_policy}): ATE {nav['ate_m']:.4f} m  RPE {nav['rpe_m']:.4f} m  SR {nav['sr']:.4f} -> {out}"
    )
    im = det.scores.get("imagination")
    if im:
        s = im["summary"]
        typer.echo("imagination: " + "  ".join(f"{k} {v:.4f}" for k, v in s.items() if v is not None))
    for name, why in det.scores["skipped_metrics"].items():
        typer.echo(f"skipped {name}: {why}", err=True)
    if episodes_csv is not None:
        write_episodes_csv(det.rows, episodes_csv)
    if leaderboard_entry is not None:
        write_json(make_entry(det.scores), leaderboard_entry)
    if plots is not None:
        from lcvn_bench.scoring.plots import write_plots

        files = write_plots(det, m, plots)
        typer.echo(f"wrote {len(files)} plot(s) to {plots}")
    return 0


def run_manifest(*, dataset: Path, split: str, out: Path, protocol: str | None = None) -> int:
    from lcvn_bench.scoring.manifest import manifest_from_dataset, write_manifest
    from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL

    m = manifest_from_dataset(dataset, split, protocol=protocol or DEFAULT_PROTOCOL)
    write_manifest(m, out)
    typer.echo(
        f"manifest of {split}: {m['n_episodes']} episodes from {len(m['trajectories'])} trajectories, "
        f"{len(m['excluded'])} excluded; sha256 {m['sha256'][:16]}... -> {out}"
    )
    return 0
