"""CLI: ``score`` (predictions.jsonl -> scores.json under the manifest's protocol) and ``manifest``."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("score")
    def score(
        predictions: Path = typer.Argument(
            ..., help="predictions.jsonl (header line + one line per episode)."
        ),
        dataset: Path | None = typer.Option(
            None, "--dataset", help="Dataset dir (data/<split>-*.parquet or LCVN folders)."
        ),
        split: str | None = typer.Option(
            None, "--split", help="Split to score: val_seen, val_unseen, test, train."
        ),
        manifest: Path | None = typer.Option(
            None, "--manifest", help="Ground-truth manifest JSON (e.g. the private test manifest)."
        ),
        out: Path | None = typer.Option(
            None, "--out", help="Where to write scores.json (default: next to the predictions)."
        ),
        episodes_csv: Path | None = typer.Option(
            None, "--episodes-csv", help="Also write per-episode metrics as CSV."
        ),
        leaderboard_entry: Path | None = typer.Option(
            None, "--leaderboard-entry", help="Also write a leaderboard entry JSON."
        ),
        plots: Path | None = typer.Option(
            None, "--plots", help="Write best/median/worst episode plots (PNG) here."
        ),
        length_policy: str = typer.Option(
            "hold",
            "--length-policy",
            help="hold (protocol) or truncate (compat only, never for leaderboards).",
        ),
        torch_home: Path | None = typer.Option(
            None,
            "--torch-home",
            help="TORCH_HOME: hub/checkpoints/alexnet-owt-7be5be79.pth (LPIPS). Env LCVN_BENCH_TORCH_HOME.",
        ),
        lpips_weights: Path | None = typer.Option(
            None, "--lpips-weights", help="LPIPS linear-layer weights (default: the file shipped with lpips)."
        ),
        dreamsim_cache: Path | None = typer.Option(
            None,
            "--dreamsim-cache",
            help="DreamSim cache_dir with the ensemble checkpoints. Env: LCVN_BENCH_DREAMSIM_CACHE.",
        ),
        strict_weights: bool = typer.Option(
            False,
            "--strict-weights",
            help="Fail (exit 3) instead of skipping LPIPS/DreamSim when weights are missing.",
        ),
        device: str = typer.Option("cpu", "--device", help="torch device for LPIPS/DreamSim."),
        workers: int | None = typer.Option(
            None, "--workers", min=1, help="Processes for SSIM/PSNR (default: all cores; same values)."
        ),
        protocol: str | None = typer.Option(
            None,
            "--protocol",
            help="Protocol to score under (lcvn-v2, the default, or lcvn-v1); a --manifest must match.",
        ),
    ) -> int:
        """Score predictions under the manifest's protocol (default lcvn-v2) and write scores.json.

        Exit codes: 0 scored; 2 input rejected (every problem listed); 3 environment problem
        (missing weights with --strict-weights); 1 internal error.

        Example: lcvn-bench score preds/predictions.jsonl --dataset out/06_dataset --split val_seen
        --episodes-csv preds/episodes.csv --plots preds/plots
        """
        from lcvn_bench.scoring.cli_impl import run_score

        return run_score(
            predictions=predictions,
            dataset=dataset,
            split=split,
            manifest=manifest,
            out=out,
            episodes_csv=episodes_csv,
            leaderboard_entry=leaderboard_entry,
            plots=plots,
            length_policy=length_policy,
            torch_home=torch_home,
            lpips_weights=lpips_weights,
            dreamsim_cache=dreamsim_cache,
            strict_weights=strict_weights,
            device=device,
            workers=workers,
            protocol=protocol,
        )

    @app.command("manifest")
    def manifest_cmd(
        dataset: Path = typer.Option(
            ..., "--dataset", help="Dataset dir (data/<split>-*.parquet or LCVN folders)."
        ),
        split: str = typer.Option(..., "--split", help="Split to build the ground truth of."),
        out: Path = typer.Option(
            ..., "--out", help="Manifest JSON to write (frames go to <name>.frames.parquet beside it)."
        ),
        protocol: str | None = typer.Option(
            None, "--protocol", help="Protocol of the manifest (default lcvn-v2; lcvn-v1 stays available)."
        ),
    ) -> int:
        """Build the ground-truth manifest of a split (episodes, start-frame poses, GT actions, s̄).

        Excluded trajectories are listed in it with their reasons.

        Example: lcvn-bench manifest --dataset out/06_dataset --split val_seen --out val_seen.manifest.json
        """
        from lcvn_bench.scoring.cli_impl import run_manifest

        return run_manifest(dataset=dataset, split=split, out=out, protocol=protocol)
