"""CLI: ``lcvn-bench inspect`` — what a raw recording (or a folder of them) holds."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import emit_json, path_argument

_HELP = (
    "Show what a recording holds, like `rosbag info`, and which source layout it matches.\n\n"
    "Topics/datasets, message types, counts, rates (count / duration, as rosbag info; the "
    "median-interval rate beside it), duration, UTC "
    "time range, size, compression and indexing, plus a check against the matched source's "
    "expected topics. For a folder, every recording beneath it is summarised per source. "
    "Unreadable files (truncated, unindexed, not a bag or HDF5) get a one-line error with the fix "
    "and count as errors: exit code 4 if any under a folder is unreadable.\n\n"
    "Example: lcvn-bench inspect "
    "demo/raw/scand/random_mdps/A_Spot_Library_Fountain_Tue_Nov_9_35.bag"
)


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("inspect", help=_HELP)
    def inspect_cmd(
        path: Path = path_argument(
            "path",
            ...,
            metavar="PATH",
            help="A ROS1 .bag, a ROS2 bag (folder with metadata.yaml, or its .db3/.mcap), a ReCon .hdf5, "
            "a GO Stanford frame folder, or any folder of recordings.",
        ),
        as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON instead of tables."),
        show_all: bool = typer.Option(
            False, "--all", help="In a folder, list every recording (default: 10 per source)."
        ),
    ) -> int:
        from lcvn_bench.inspect import inspect_path, render

        result = inspect_path(path)
        if as_json:
            emit_json("inspect", result.to_dict(), result.exit_code)
        else:
            typer.echo(render(result, limit=0 if show_all else 10))
        return result.exit_code
