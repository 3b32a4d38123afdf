"""CLI: ``baseline`` (run a reference baseline on a split and write predictions.jsonl)."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import (
    JSON_OPT_HELP,
    WORKDIR_HELP,
    check_path,
    dataset_and_layout,
    emit_json,
    parse_options,
    path_option,
)
from lcvn_bench.errors import UsageError

BASELINE_NAMES = "stand-still, straight, constant-speed, retrieval, oracle, copy-last-frame"


HELP = (
    "Run a baseline on a split and write a predictions.jsonl the scorer accepts.\n\n"
    "stand-still stops at once; straight drives ahead at the training mean step for the training median "
    "length; constant-speed repeats the training mean action (turning included) for the training median "
    "length, the control a learned agent must beat; retrieval replays the training trajectory with the "
    "nearest instruction (all-MiniLM-L6-v2); "
    "oracle replays the ground truth (an upper bound); copy-last-frame imagines every frame as the last "
    "context frame.\n\n"
    "In a build work directory (or with --dataset WORKDIR) the dataset is its 06_dataset and the "
    "predictions go to WORKDIR/predictions/NAME.SPLIT.jsonl.\n\n"
    "Example: lcvn-bench baseline straight --dataset work/demo --split val_seen\n\n"
    "Example: lcvn-bench baseline retrieval --dataset work/demo/06_dataset --split val_seen "
    "--out preds/retrieval.jsonl --option same_style=true"
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("baseline", help=HELP)
    def baseline(
        name: str = typer.Argument(..., help=f"Baseline to run: {BASELINE_NAMES}."),
        dataset: Path | None = path_option(
            "dir",
            None,
            "--dataset",
            help=f"Exported dataset dir (data/<split>-*.parquet), or {WORKDIR_HELP}.",
        ),
        split: str = typer.Option(..., "--split", help="Split to predict: val_seen, val_unseen or test."),
        out: Path | None = path_option(
            "out-file",
            None,
            "--out",
            "-o",
            help="predictions.jsonl to write (frames go to <stem>.frames/; default in a work directory: "
            "WORKDIR/predictions/NAME.SPLIT.jsonl).",
        ),
        manifest: Path | None = path_option(
            "file",
            None,
            "--manifest",
            help="Ground-truth manifest (default: built from --dataset; the oracle and copy-last-frame "
            "need it for a test split published without answers).",
        ),
        train_split: str = typer.Option(
            "train", "--train-split", help="Split that straight, constant-speed and retrieval learn from."
        ),
        option: list[str] = typer.Option(
            [],
            "--option",
            help="Baseline option KEY=VALUE (repeatable). straight, constant-speed: per_source; "
            "retrieval: same_style, "
            "batch_size, cache_dir, model_path; copy-last-frame: context_frames, one_step, rollout_steps.",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> None:
        from lcvn_bench.predictors.runner import run_predictor

        data_dir, wd = dataset_and_layout(dataset)
        if out is None:
            if wd is None:
                raise UsageError(
                    "--out is needed: the dataset is not inside a build work directory",
                    hint="e.g. --out preds/straight.jsonl",
                )
            out = check_path(wd.root / "predictions" / f"{name}.{split}.jsonl", "out-file", "--out")
        path = run_predictor(
            name,
            data_dir,
            split,
            out,
            manifest=manifest,
            options=parse_options(option, "per_source=false"),
            train_split=train_split,
        )
        if as_json:
            emit_json("baseline", {"predictions_path": str(path), "baseline": name, "split": split})
        else:
            typer.echo(f"wrote {path}")
