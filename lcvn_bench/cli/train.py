"""CLI: ``train`` (train a reference model: lcvn-bench train wm --preset tiny --dataset DIR --out RUN)."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import parse_options, path_option

HELP = (
    "Train a reference model on an exported dataset and write a run folder.\n\n"
    "RUN/model holds the EMA weights (config.json + model.safetensors) that predict --checkpoint RUN "
    "loads; RUN/checkpoint resumes exactly (re-run the same command); RUN/log.csv and RUN/loss.png are "
    "the loss curve. Progress: a bar on a terminal; one line per logged step on stdout otherwise (a log "
    "file, a batch job). Tiny presets train on the demo on CPU in minutes; S/B/L/XL are the GPU presets.\n\n"
    "Example: lcvn-bench train wm --preset tiny --dataset work/demo/06_dataset --out runs/wm-tiny "
    "--max-steps 2000"
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("train", help=HELP)
    def train(
        family: str = typer.Argument(..., help="Model family: wm (LCVN-WM), ac, uni."),
        dataset: str = typer.Option(..., "--dataset", help="Exported dataset dir or Hub id (org/name)."),
        out: Path = path_option(
            "out-dir", ..., "--out", "-o", help="Run folder (new, or an earlier run to resume)."
        ),
        preset: str = typer.Option("tiny", "--preset", help="Model size: tiny (CPU), S, B, L, XL."),
        split: str = typer.Option("train", "--split", help="Split to train on."),
        max_steps: int | None = typer.Option(None, "--max-steps", help="Training steps (preset default)."),
        batch_size: int | None = typer.Option(None, "--batch-size", help="Batch size (preset default)."),
        lr: float | None = typer.Option(None, "--lr", help="Peak learning rate (preset default)."),
        warmup_steps: int | None = typer.Option(None, "--warmup-steps", help="Linear warmup steps."),
        ema_decay: float | None = typer.Option(None, "--ema-decay", help="EMA decay of the saved weights."),
        checkpoint_every: int | None = typer.Option(
            None, "--checkpoint-every", help="Steps between checkpoints."
        ),
        log_every: int | None = typer.Option(
            None,
            "--log-every",
            help="Steps between log.csv rows and, when stdout is not a terminal, progress lines "
            "(step, loss, steps/s, ETA).",
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of initialisation, data order and noise."),
        device: str = typer.Option("cpu", "--device", help="cpu, cuda, cuda:1, ..."),
        precision: str = typer.Option("auto", "--precision", help="fp32, bf16 or auto (bf16 on CUDA)."),
        compile_: str = typer.Option("auto", "--compile", help="torch.compile: on, off, auto (on CUDA)."),
        threads: int = typer.Option(1, "--threads", help="CPU threads for torch (0: torch's default)."),
        wm: str | None = typer.Option(
            None, "--wm", help="ac only: the LCVN-WM run (or model folder, Hub id, demo) the agent trains in."
        ),
        option: list[str] = typer.Option(
            [], "--option", help="Model option KEY=VALUE (repeatable), e.g. use_language=false."
        ),
        no_resume: bool = typer.Option(
            False, "--no-resume", help="Refuse to continue an earlier run in --out."
        ),
        push: str | None = typer.Option(
            None, "--repo-id", help="Upload RUN/model to this Hub repo (org/name) when training ends."
        ),
    ) -> None:
        """Train a reference model (see HELP)."""
        from lcvn_bench.models.registry import load_object, model_by_family

        entry = model_by_family(family)
        overrides = {
            "max_steps": max_steps,
            "batch_size": batch_size,
            "lr": lr,
            "warmup_steps": warmup_steps,
            "ema_decay": ema_decay,
            "checkpoint_every": checkpoint_every,
            "log_every": log_every,
            "seed": seed,
            "device": device,
            "precision": precision,
            "compile": compile_,
            "threads": threads,
        }
        result = load_object(entry.trainer)(
            dataset,
            out,
            preset=preset,
            split=split,
            options={**parse_options(option, "use_language=false"), **({"wm": wm} if wm else {})},
            overrides=overrides,
            resume=not no_resume,
            push=push,
        )
        typer.echo(
            f"trained {entry.name} ({preset}) to step {result.steps}"
            + (f" (resumed at {result.resumed_from})" if result.resumed_from else "")
            + f" in {result.seconds:.1f} s; weights: {result.run_dir / 'model'}"
        )
