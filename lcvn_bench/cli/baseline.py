"""CLI: ``baseline`` (run a reference baseline on a split and write predictions.jsonl)."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.errors import UsageError

BASELINE_NAMES = "stand-still, straight, retrieval, oracle, copy-last-frame"


HELP = (
    "Run a baseline on a split and write a predictions.jsonl the scorer accepts.\n\n"
    "stand-still stops at once; straight drives ahead at the training mean step for the training median "
    "length; retrieval replays the training trajectory with the nearest instruction (all-MiniLM-L6-v2); "
    "oracle replays the ground truth (an upper bound); copy-last-frame imagines every frame as the last "
    "context frame.\n\n"
    "Example: lcvn-bench baseline straight --dataset work/06_dataset --split val_seen "
    "--out preds/straight.jsonl"
)


def _options(pairs: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for p in pairs:
        key, sep, val = p.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--option {p!r} is not KEY=VALUE", hint="e.g. --option per_source=false")
        out[key.strip().replace("-", "_")] = val.strip()
    return out


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("baseline", help=HELP)
    def baseline(
        name: str = typer.Argument(..., help=f"Baseline to run: {BASELINE_NAMES}."),
        dataset: Path = typer.Option(..., "--dataset", help="Exported dataset dir (data/<split>-*.parquet)."),
        split: str = typer.Option(..., "--split", help="Split to predict: val_seen, val_unseen or test."),
        out: Path = typer.Option(
            ..., "--out", help="predictions.jsonl to write (frames go to <stem>.frames/)."
        ),
        manifest: Path | None = typer.Option(
            None,
            "--manifest",
            help="Ground-truth manifest (default: built from --dataset; the oracle and copy-last-frame "
            "need it for a test split published without answers).",
        ),
        train_split: str = typer.Option(
            "train", "--train-split", help="Split that straight/retrieval learn from."
        ),
        option: list[str] = typer.Option(
            [],
            "--option",
            "-o",
            help="Baseline option KEY=VALUE (repeatable). straight: per_source; retrieval: same_style, "
            "batch_size, cache_dir, model_path; copy-last-frame: context_frames, one_step, rollout_steps.",
        ),
    ) -> None:
        """Run a baseline on a split and write predictions.jsonl (see HELP)."""
        from lcvn_bench.baselines.run import run_baseline

        path = run_baseline(
            name, dataset, split, out, manifest=manifest, options=_options(option), train_split=train_split
        )
        typer.echo(f"wrote {path}")
