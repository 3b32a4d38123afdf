"""CLI: ``lcvn-bench ingest`` — raw recordings into the trajectory store."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import JSON_OPT_HELP, emit_json, path_argument, path_option
from lcvn_bench.sources.specs import SPECS  # plain data, no heavy imports


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("ingest")
    def ingest(
        raw_root: Path = path_argument(
            "path",
            ...,
            metavar="RAW_ROOT",
            help="Folder holding raw recordings in their native layouts, or one recording (a bag file, "
            "a rosbag2 folder, an HDF5 file, a trajectory folder).",
        ),
        out: Path = path_option(
            "out-dir", ..., "--out", "-o", help="Trajectory store to write (STORE/<source>/<key>.parquet)."
        ),
        source: list[str] = typer.Option(
            [],
            "--source",
            "-s",
            help=f"Only this source (repeatable): {', '.join(SPECS)}.",
        ),
        workers: int = typer.Option(
            1, "--workers", "-j", help="Recordings processed in parallel (process pool)."
        ),
        config: Path | None = path_option(
            "file",
            None,
            "--config",
            "-c",
            help="TOML/JSON file: [source] for another robot's bags, [ingest] option overrides.",
        ),
        size: str | None = typer.Option(
            None, "--size", help="Output frame size WIDTHxHEIGHT (default 160x120)."
        ),
        rate: float | None = typer.Option(None, "--rate", help="Sampling rate for bags, Hz (default 4)."),
        report: Path | None = path_option(
            "out-file", None, "--report", help="Where to write the JSON report (default STORE/_report.json)."
        ),
        decode_cpu_s: int = typer.Option(
            1800,
            "--decode-cpu-s",
            help="CPU seconds one recording may take to decode (its child process is stopped "
            "after that and the recording reported as failed); 0 = no limit.",
        ),
        decode_memory_mb: int = typer.Option(
            8192, "--decode-memory-mb", help="Address space of one recording's decoder, MiB; 0 = no limit."
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Ingest raw recordings (bags, ReCon HDF5, GO Stanford folders) into normalised trajectories.

        Detects each source from its layout, samples at a fixed rate, decodes only sampled frames,
        cuts at gaps and backward motion, and writes one Parquet part per recording. Re-runs skip
        finished recordings. Exit code 0: all written; 4: some recordings failed (see the report).

        Example: lcvn-bench ingest demo/raw --out work/01_trajectories --workers 2 --size 320x240
        """
        from dataclasses import replace

        from lcvn_bench.executor import ExecutorConfig
        from lcvn_bench.ingest.isolate import DecodeLimits
        from lcvn_bench.ingest.pipeline import ingest_tree
        from lcvn_bench.sources.bag_config import load_custom_config
        from lcvn_bench.streams.config import IngestConfig, parse_size

        custom = None
        cfg = IngestConfig()
        if config is not None:
            custom, cfg = load_custom_config(config, cfg)
        if size is not None:
            w, h = parse_size(size)
            cfg = replace(cfg, width=w, height=h)
        if rate is not None:
            cfg = replace(cfg, rate_hz=rate)
        result = ingest_tree(
            raw_root,
            out,
            sources=list(source) or None,
            config=cfg,
            executor=ExecutorConfig(workers=workers),
            custom=custom,
            report_path=report,
            limits=DecodeLimits(cpu_s=decode_cpu_s, memory_mb=decode_memory_mb),
        )
        if as_json:
            emit_json("ingest", result.to_dict(), result.exit_code)
        else:
            typer.echo(result.render())
        return result.exit_code
