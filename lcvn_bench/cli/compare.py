"""CLI: ``compare`` — two scores.json files of one manifest, episode by episode."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import JSON_OPT_HELP, emit_json, path_argument, path_option, say


def register(app: typer.Typer) -> None:
    """Add this module's command to the root app."""

    @app.command("compare")
    def compare(
        scores: list[Path] = path_argument(
            "file",
            ...,
            metavar="A.scores.json B.scores.json",
            help="The two runs: A (the reference), then B (compared with it).",
        ),
        metric: str = typer.Option(
            "ate_m", "--metric", help="Metric of the largest differences and of the plot (ate_m, ssim, ...)."
        ),
        top: int = typer.Option(5, "--top", min=0, help="How many of the largest differences to list."),
        plot: Path | None = path_option(
            "out-file", None, "--plot", help="Also draw B against A per episode, and the differences (PNG)."
        ),
        episodes_csv: list[Path] | None = path_option(
            "file",
            None,
            "--episodes-csv",
            help="Twice, A's then B's: per-episode values from `score --episodes-csv` (for scores "
            "without an episodes block, e.g. the blind test split's).",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Compare two scored runs of the same manifest, episode by episode: per metric the mean of
        B - A and how many episodes got better or worse, then the largest differences.

        Refuses (exit 2) two scores of different splits, manifests, protocols or length policies.

        Example: lcvn-bench compare runs/a.scores.json runs/b.scores.json --plot runs/compare.png
        """
        from lcvn_bench.errors import UsageError
        from lcvn_bench.scoring.compare import compare_scores, load_scores, render_text, write_plot

        if len(scores) != 2:
            raise UsageError(f"give two scores.json files, A then B (got {len(scores)})")
        a, b = scores
        csvs = list(episodes_csv or [])
        if csvs and len(csvs) != 2:
            raise UsageError("--episodes-csv is given twice or not at all: A's CSV, then B's")
        c = compare_scores(
            load_scores(a),
            load_scores(b),
            a_name=str(a),
            b_name=str(b),
            metric=metric,
            top=top,
            a_csv=csvs[0] if csvs else None,
            b_csv=csvs[1] if csvs else None,
        )
        if plot is not None:
            write_plot(c, plot)
        if as_json:
            emit_json("compare", {**c.to_json(), "plot": None if plot is None else str(plot)})
            return 0
        typer.echo(render_text(c))
        if plot is not None:
            say(f"plot: {plot}")
        return 0
