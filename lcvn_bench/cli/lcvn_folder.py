"""CLI: ``lcvn-bench import-lcvn`` — a released LCVN folder tree into this project's tables."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import path_argument, path_option

_HELP = (
    "Import a released LCVN folder tree so later stages can start from the release.\n\n"
    "Validates every folder (traj_data.pkl loaded with a restricted unpickler, len(delta) == "
    "T-1, frames named 0.jpg..n.jpg, a single-string instruction) and writes trajectories "
    "(synthetic 4 Hz clock), one whole-trajectory segment each, the instructions as "
    'human-verified rows (producer "lcvn-release") and the release\'s split manifests. Bad '
    "folders are skipped and listed in OUT/reports/import-lcvn.json. Exit code 0: all imported; "
    "4: some folders were skipped.\n\n"
    "Example: lcvn-bench import-lcvn ~/data/lcvn --out work/"
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("import-lcvn", help=_HELP)
    def import_lcvn_cmd(
        root: Path = path_argument(
            "dir",
            ...,
            metavar="ROOT",
            help="LCVN release root holding {train,val_seen,val_unseen,test}/<trajectory_id>/ folders.",
        ),
        out: Path = path_option(
            "out-dir",
            ...,
            "--out",
            "-o",
            help="Work directory to write (01_trajectories/, 04_verified/, 05_splits/, ...).",
        ),
        split: list[str] = typer.Option(
            [], "--split", "-s", help="Only this split (repeatable); default: every split folder present."
        ),
        default_style: str = typer.Option(
            "concise",
            "--default-style",
            help="Style a bare 'instruction' is filed under when a pickle has no 'instructions' dict.",
        ),
        strict: bool = typer.Option(
            False, "--strict", help="Reject the whole import if any folder is bad (default: skip and report)."
        ),
    ) -> int:
        from lcvn_bench.lcvn_folder import ImportConfig, import_lcvn

        cfg = ImportConfig(default_style=default_style, strict=strict)
        report = import_lcvn(root, out, splits=list(split) or None, config=cfg)
        per_split = ", ".join(f"{s} {r['ok'] - r['withheld']}" for s, r in report.splits.items())
        typer.echo(
            f"imported {report.trajectories} trajectories ({per_split}) and {report.instructions} "
            f"instructions into {out}"
        )
        if report.withheld_skipped:
            typer.echo(f"skipped {report.withheld_skipped} trajectories published without answers (no poses)")
        for s, r in report.splits.items():
            for line in r["problems"][:10]:
                typer.echo(f"skipped: {line}", err=True)
            if len(r["problems"]) > 10:
                typer.echo(f"skipped: ... {len(r['problems']) - 10} more in {s}", err=True)
        if report.recordings_in_several_splits:
            typer.echo(
                f"note: {len(report.recordings_in_several_splits)} recordings have trajectories in several "
                "splits (the release splits per trajectory)",
                err=True,
            )
        return 4 if any(r["bad_folders"] for r in report.splits.values()) else 0
