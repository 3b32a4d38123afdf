"""CLI: ``lcvn-bench demo`` — write the procedural demo tree (all five raw formats)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("demo")
    def demo(
        out_dir: Path = typer.Argument(..., help="Folder to create (must be new or empty)."),
        seed: int = typer.Option(0, "--seed", help="World, route and sensor seed: same seed, same bytes."),
        scale: int = typer.Option(
            1,
            "--scale",
            help="1: small demo frames. 2 or more: real frame sizes, recordings SCALE times longer.",
        ),
        full_res: bool = typer.Option(False, "--full-res", help="Shorthand for --scale 2 when --scale is 1."),
        workers: int = typer.Option(2, "--workers", "-j", help="Recordings written in parallel (processes)."),
        max_duration: float | None = typer.Option(
            None,
            "--max-duration",
            help="Cap every recording at this many seconds of robot time (smoke runs).",
        ),
        routes: int = typer.Option(
            1,
            "--routes",
            help="Training-scale demo: every regular recording on this many different routes.",
        ),
    ) -> int:
        """Write raw recordings of all five sources, rendered in a seeded procedural world.

        OUT_DIR/raw/<source>/: SCAND, HuRoN, TartanDrive bags, ReCon HDF5, GO Stanford folders, with quirks.

        OUT_DIR/ros2/scand/: sqlite3 and mcap copies of one SCAND bag (outside raw/, no duplicates).

        OUT_DIR/ground_truth/: true routes, landmarks and stops. OUT_DIR/demo.json: the manifest.

        Example: lcvn-bench demo work/00_raw && lcvn-bench ingest work/00_raw/raw --out work/01_trajectories
        """
        from lcvn_bench.demo.tree import write_demo_tree

        manifest = write_demo_tree(
            out_dir,
            seed=seed,
            scale=2 if full_res and scale == 1 else scale,
            workers=workers,
            max_duration_s=max_duration,
            routes=routes,
        )
        typer.echo(summary(manifest, out_dir))
        return 0


def summary(manifest: dict[str, Any], out_dir: Path) -> str:
    """A short per-source table: recordings, frames, odometry messages, size; then the total time."""
    rows = [f"{'source':<13} {'recordings':>10} {'frames':>8} {'odom':>8} {'MB':>8}"]
    total_mb = 0.0
    for source, paths in manifest["sources"].items():
        recs = [r for r in manifest["recordings"] if r["source"] == source]
        mb = sum(r["bytes"] for r in recs) / 1e6
        total_mb += mb
        frames = sum(r["frames"] for r in recs)
        odom = sum(r["odom"] for r in recs)
        rows.append(f"{source:<13} {len(paths):>10} {frames:>8} {odom:>8} {mb:>8.1f}")
    copies = [c["path"] for r in manifest["recordings"] for c in r.get("ros2_copies", [])]
    rows.append(f"ROS2 copies: {', '.join(copies) or 'none'}")
    seconds = manifest["seconds"]
    rows.append(
        f"wrote {total_mb:.1f} MB of raw recordings to {out_dir} in {seconds:.1f} s (manifest: demo.json)"
    )
    return "\n".join(rows)
