"""CLI: ``predict`` (run a reference model or your own Predictor on a split: predictions.jsonl)."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import WORKDIR_HELP, dataset_and_layout, parse_options, path_option

HELP = (
    "Run a model on a split and write a predictions.jsonl the scorer accepts (imagined frames go to "
    "<stem>.frames/).\n\n"
    "--model is a registered model (lcvn-wm, ...) or package.module:Class, any subclass of "
    "lcvn_bench.predictors.interface.Predictor. --checkpoint is a training run folder, a saved model folder, "
    "a Hub id (org/name) or demo (the checkpoint bundled in the package).\n\n"
    "Example: lcvn-bench predict --model lcvn-wm --checkpoint runs/wm-tiny --dataset work/demo/06_dataset "
    "--split val_seen --out preds/wm.jsonl"
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("predict", help=HELP)
    def predict(
        model: str = typer.Option(..., "--model", help="Registered model name or package.module:Class."),
        dataset: Path = path_option(
            "dir", ..., "--dataset", help=f"Exported dataset dir (data/<split>-*.parquet), or {WORKDIR_HELP}."
        ),
        split: str = typer.Option(..., "--split", help="Split to predict: val_seen, val_unseen or test."),
        out: Path = path_option("out-file", ..., "--out", "-o", help="predictions.jsonl to write."),
        checkpoint: str | None = typer.Option(
            None, "--checkpoint", help="Run folder, model folder, Hub id or demo."
        ),
        manifest: Path | None = path_option(
            "file", None, "--manifest", help="Ground-truth manifest (default: built from --dataset)."
        ),
        num_samples: int | None = typer.Option(
            None, "--num-samples", help="Stochastic policies: rollouts per episode (lcvn-wm-ac)."
        ),
        seed: int | None = typer.Option(None, "--seed", help="Seed of a stochastic predictor (lcvn-wm-ac)."),
        option: list[str] = typer.Option(
            [], "--option", help="Predictor option KEY=VALUE (repeatable), e.g. ddim_steps=10."
        ),
    ) -> None:
        """Run a model on a split (see HELP)."""
        from lcvn_bench.models.predict import run_model

        data_dir, _ = dataset_and_layout(dataset)
        path = run_model(
            model,
            data_dir,
            split,
            out,
            checkpoint=checkpoint,
            options={
                **parse_options(option, "ddim_steps=10"),
                **({"num_samples": str(num_samples)} if num_samples is not None else {}),
                **({"seed": str(seed)} if seed is not None else {}),
            },
            manifest=manifest,
        )
        typer.echo(f"wrote {path}")
