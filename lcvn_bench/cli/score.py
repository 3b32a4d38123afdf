"""CLI: ``score`` (predictions.jsonl -> <stem>.scores.json under the manifest's protocol) and ``manifest``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from lcvn_bench.cli.common import (
    JSON_OPT_HELP,
    WORKDIR_HELP,
    check_path,
    dataset_and_layout,
    detail,
    emit_json,
    path_argument,
    path_option,
    verbosity,
    workdir_of,
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("score")
    def score(
        predictions: Path = path_argument(
            "input",
            ...,
            metavar="PREDICTIONS",
            help="predictions.jsonl (header line + one line per episode).",
        ),
        dataset: Path | None = path_option(
            "dir",
            None,
            "--dataset",
            help="Dataset dir (data/<split>-*.parquet or LCVN folders), or "
            f"{WORKDIR_HELP}; default: the one the predictions header names.",
        ),
        split: str | None = typer.Option(
            None,
            "--split",
            help="Split to score: val_seen, val_unseen, test, train (default: the header's split).",
        ),
        manifest: Path | None = path_option(
            "file", None, "--manifest", help="Ground-truth manifest JSON (e.g. the private test manifest)."
        ),
        out: Path | None = path_option(
            "out-file",
            None,
            "--out",
            "-o",
            help="Scores JSON to write (default: <predictions stem>.scores.json beside the predictions).",
        ),
        episodes_csv: Path | None = path_option(
            "out-file", None, "--episodes-csv", help="Also write per-episode metrics as CSV."
        ),
        leaderboard_entry: Path | None = path_option(
            "out-file", None, "--leaderboard-entry", help="Also write a leaderboard entry JSON."
        ),
        plots: Path | None = path_option(
            "out-dir", None, "--plots", help="Write best/median/worst episode plots (PNG) into this folder."
        ),
        length_policy: str = typer.Option(
            "hold",
            "--length-policy",
            help="hold (protocol) or truncate (compat only, never for leaderboards).",
        ),
        torch_home: Path | None = path_option(
            "weights-dir",
            None,
            "--torch-home",
            help="TORCH_HOME: hub/checkpoints/alexnet-owt-7be5be79.pth (LPIPS). Env LCVN_BENCH_TORCH_HOME.",
        ),
        lpips_weights: Path | None = path_option(
            "weights-file",
            None,
            "--lpips-weights",
            help="LPIPS linear-layer weights (default: the file shipped with lpips).",
        ),
        dreamsim_cache: Path | None = path_option(
            "weights-dir",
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
            None, "--workers", "-j", min=1, help="Processes for SSIM/PSNR (default: all cores; same values)."
        ),
        protocol: str | None = typer.Option(
            None,
            "--protocol",
            help="Protocol to score under (lcvn-v2, the default, or lcvn-v1); a --manifest must match.",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Score predictions under the manifest's protocol (default lcvn-v2) and write
        PREDICTIONS-stem.scores.json beside them.

        The dataset and split come from the options, else from the predictions header (`lcvn-bench
        baseline` records both), else from the build work directory the predictions lie in.

        Example: lcvn-bench score work/demo/predictions/straight.val_seen.jsonl

        Example: lcvn-bench score preds/predictions.jsonl --dataset out/06_dataset --split val_seen
          --episodes-csv preds/episodes.csv --plots preds/plots
        """
        import contextlib
        import io
        import sys

        from lcvn_bench.scoring.cli_impl import run_score

        if manifest is None:
            dataset, split = _dataset_and_split(predictions, dataset, split)
        out = out or predictions.with_name(f"{predictions.stem}.scores.json")
        detail(f"predictions {predictions}, dataset {dataset}, split {split}, manifest {manifest} -> {out}")
        # with --json the text summary goes to stderr and stdout carries the one JSON document
        # with --quiet the text summary is dropped
        redirect: Any = contextlib.nullcontext()
        if as_json:
            redirect = contextlib.redirect_stdout(sys.stderr)
        elif verbosity() < 0:
            redirect = contextlib.redirect_stdout(io.StringIO())
        with redirect:
            rc = run_score(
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
        if as_json:
            emit_json("score", {"scores_path": str(out), "scores": json.loads(out.read_text("utf-8"))}, rc)
        return rc

    @app.command("manifest")
    def manifest_cmd(
        dataset: Path | None = path_option(
            "dir",
            None,
            "--dataset",
            help=f"Dataset dir (data/<split>-*.parquet or LCVN folders), or {WORKDIR_HELP}.",
        ),
        split: str = typer.Option(..., "--split", help="Split to build the ground truth of."),
        out: Path = path_option(
            "out-file",
            ...,
            "--out",
            "-o",
            help="Manifest JSON to write (frames go to <name>.frames.parquet beside it).",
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

        data_dir, _ = dataset_and_layout(dataset)
        return run_manifest(dataset=data_dir, split=split, out=out, protocol=protocol)


def _header(path: Path) -> dict[str, Any]:
    """The predictions file's header line, or {} when it cannot be read (validation then reports why)."""
    try:
        with path.open("rb") as f:
            head = json.loads(f.readline(1 << 20).decode("utf-8"))
    except (OSError, ValueError):
        return {}
    return head if isinstance(head, dict) else {}


def _dataset_and_split(predictions: Path, dataset: Path | None, split: str | None) -> tuple[Path, str]:
    """Fill in --dataset and --split: the options, else the header, else the work directory."""
    from lcvn_bench.errors import UsageError

    check_path(predictions, "file", "PREDICTIONS")
    head = _header(predictions)
    split = split or (head.get("split") if isinstance(head.get("split"), str) else None)
    if dataset is None:
        extra = head.get("extra")
        named = extra.get("dataset") if isinstance(extra, dict) else None
        named = named if isinstance(named, str) else None
        if named and (predictions.parent / named).is_dir():
            dataset = predictions.parent / named
        else:
            wd = workdir_of(predictions) or workdir_of(None)
            if wd is not None and wd.dataset.is_dir():
                dataset = wd.dataset
    else:
        dataset, _ = dataset_and_layout(dataset)
    missing = [o for o, v in (("--dataset DIR", dataset), ("--split NAME", split)) if v is None]
    if missing or dataset is None or split is None:
        raise UsageError(
            f"{predictions}: needs {' and '.join(missing)}: the header and the folders around it name "
            f"no {'dataset' if dataset is None else 'split'}",
            hint="pass " + " ".join(missing) + ", or --manifest FILE",
        )
    return dataset, split
