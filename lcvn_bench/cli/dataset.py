"""CLI: ``split``, ``export``, ``push`` and ``show`` — the dataset commands."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("split")
    def split(
        segments: Path = typer.Argument(..., help="SEGMENTS table (02_segments/segments.parquet)."),
        out: Path = typer.Option(
            ..., "--out", "-o", help="Folder for {split}.txt manifests and report.json/.md."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the split hash."),
        instructions: Path | None = typer.Option(
            None, "--instructions", help="INSTRUCTIONS table (status counts)."
        ),
        fixed: Path | None = typer.Option(
            None, "--fixed", help="Reuse splits: a manifest folder or a released LCVN root ({split}/{id}/)."
        ),
    ) -> int:
        """Assign trajectories to train / val_seen / val_unseen / test, whole recordings at a time.

        Seen sources go 80/10/10 to train / val_seen / test, TartanDrive 50/50 to val_unseen / test
        (the paper's proportions), by a seeded hash of the recording id: the same seed always gives
        the same, diffable manifests.

        Example: lcvn-bench split work/02_segments/segments.parquet --out work/05_splits --seed 0
        """
        from lcvn_bench.dataset.splits import SplitConfig, render_report, split_stage

        rep = split_stage(
            segments, out, config=SplitConfig(seed=seed), instructions_path=instructions, fixed_dir=fixed
        )
        typer.echo(render_report(rep))
        return 0

    @app.command("export")
    def export(
        store: Path = typer.Option(..., "--store", help="Trajectory store (01_trajectories)."),
        segments: Path = typer.Option(..., "--segments", help="SEGMENTS table."),
        instructions: Path = typer.Option(..., "--instructions", help="INSTRUCTIONS table (04_verified)."),
        splits: Path = typer.Option(..., "--splits", help="Split manifests folder (05_splits)."),
        out: Path = typer.Option(..., "--out", "-o", help="Dataset folder to write (06_dataset)."),
        lcvn: Path | None = typer.Option(None, "--lcvn", help="Also write LCVN folders here (06_lcvn)."),
        private: Path | None = typer.Option(
            None, "--private", help="Private test ground truth folder (06_private)."
        ),
        publish_test_answers: bool = typer.Option(
            False, "--publish-test-answers", help="Publish the test split's frames and poses too."
        ),
        require_verified: bool = typer.Option(
            False, "--require-verified", help="Only human-verified (accepted/edited) instructions."
        ),
        shard_mb: int = typer.Option(256, "--shard-mb", help="Frame megabytes per Parquet shard."),
    ) -> int:
        """Export the dataset: Parquet shards + dataset card (loads with datasets.load_dataset(DIR)),
        optional LCVN folders, and the test ground truth kept private.

        Example: lcvn-bench export --store w/01_trajectories --segments w/02_segments/segments.parquet
        --instructions w/04_verified/instructions.parquet --splits w/05_splits --out w/06_dataset
        --private w/06_private
        """
        from lcvn_bench.dataset.export import ExportConfig, export_dataset

        cfg = ExportConfig(
            publish_test_answers=publish_test_answers,
            require_verified=require_verified,
            shard_max_bytes=shard_mb << 20,
        )
        rep = export_dataset(
            store, segments, instructions, splits, out, lcvn_dir=lcvn, private_dir=private, config=cfg
        )
        for s, v in rep.splits.items():
            typer.echo(
                f"{s:<11} {v['rows']:>7} trajectories  {v['shards']} shard(s)"
                + ("" if v["with_answers"] else "  (answers withheld)")
            )
        if rep.dropped:
            typer.echo(f"{len(rep.dropped)} trajectory(ies) left out (see {out}/export_report.json)")
        for n in rep.notes:
            typer.echo(n)
        typer.echo(f"dataset: {out}")
        return 0

    @app.command("push")
    def push(
        dataset_dir: Path = typer.Argument(..., help="Exported dataset folder (06_dataset)."),
        repo_id: str = typer.Option(..., "--repo-id", help="Hub dataset repo, ORG/NAME."),
        private: bool = typer.Option(True, "--private/--public", help="Visibility when the repo is created."),
        revision: str | None = typer.Option(
            None, "--revision", help="Branch to push to (created if missing)."
        ),
        create_pr: bool = typer.Option(
            False, "--create-pr", help="Open a pull request instead of committing."
        ),
        token_file: Path | None = typer.Option(
            None, "--token-file", help="File holding the token (default: HF_TOKEN)."
        ),
        endpoint: str | None = typer.Option(
            None, "--endpoint", help="Hub endpoint (default: HF_ENDPOINT or the Hub)."
        ),
    ) -> int:
        """Push an exported dataset to the Hugging Face Hub (token from HF_TOKEN, never printed).

        Refuses folders holding private ground truth. Large folders are committed in resumable
        batches: re-running after an interruption uploads only what is missing.

        Example: HF_TOKEN=hf_... lcvn-bench push work/demo/06_dataset --repo-id my-org/lcvn-demo --private
        """
        from lcvn_bench.dataset.push import PushConfig, push_dataset

        cfg = PushConfig(
            repo_id=repo_id,
            private=private,
            revision=revision,
            create_pr=create_pr,
            token_file=str(token_file) if token_file else None,
            endpoint=endpoint,
        )
        res = push_dataset(dataset_dir, cfg)
        typer.echo(
            f"pushed {res.files} files ({res.bytes / 1e6:.1f} MB) in {res.commits} commit(s) via {res.method}"
        )
        typer.echo(res.pr_url or res.url)
        return 0

    @app.command("show")
    def show(
        target: Path = typer.Argument(..., help="Exported dataset (06_dataset) or build work directory."),
        traj_id: str | None = typer.Argument(None, help="Trajectory id to draw (omit with --index)."),
        out: Path | None = typer.Option(
            None, "--out", "-o", help="PNG file, .html card, or folder with --index."
        ),
        index: bool = typer.Option(False, "--index", help="Write a browsable HTML index of a split."),
        split: str | None = typer.Option(None, "--split", help="With --index: the split (default: all)."),
        workers: int = typer.Option(1, "--workers", "-j", help="With --index: processes drawing images."),
    ) -> int:
        """Draw one trajectory (frames strip, top-down path with turns and stops, the three
        instructions with status and QA flags) as a PNG or an HTML card; or write an HTML index.

        Example: lcvn-bench show work/demo/06_dataset recon_jackal_..._s0 --out card.png
        Example: lcvn-bench show work/demo/06_dataset --index --split val_seen --out work/demo/browse
        """
        from lcvn_bench.dataset.show import show_command

        typer.echo(show_command(target, traj_id, out=out, index=index, split=split, workers=workers))
        return 0
