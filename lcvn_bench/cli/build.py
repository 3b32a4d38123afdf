"""CLI: ``lcvn-bench build-dataset`` — the whole pipeline, resumable, in a numbered work directory."""

from __future__ import annotations

from pathlib import Path

import typer

from lcvn_bench.cli.common import JSON_OPT_HELP, emit_json, parse_key_values, path_option, say


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("build-dataset")
    def build_dataset(
        out: Path = path_option(
            "out-dir", ..., "--out", "-o", help="Work directory (00_raw ... 06_dataset, reports/)."
        ),
        raw: Path | None = path_option(
            "dir", None, "--raw", help="Raw root holding the sources in their native layouts."
        ),
        config_file: Path | None = path_option(
            "file",
            None,
            "--config",
            help="With --raw: a TOML config, [source] for another robot's bags and/or [ingest] "
            "overrides (as `lcvn-bench ingest --config`, docs/ingestion.md).",
        ),
        custom_split: str = typer.Option(
            "unseen",
            "--custom-split",
            help="Where sources the benchmark does not know (a --config robot) go: unseen "
            "(val_unseen / test, as TartanDrive; the default) or seen (train / val_seen / test).",
        ),
        demo: bool = typer.Option(
            False, "--demo", help="Build from the procedural demo world (written to 00_raw)."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the demo world and of the splits."),
        max_seconds: float | None = typer.Option(
            None,
            "--max-seconds",
            help="With --demo: cap each demo recording at this many seconds (quick smoke build).",
        ),
        routes: int = typer.Option(
            1,
            "--routes",
            help="With --demo: the training-scale demo, every regular demo recording on this many routes "
            "(8 gives ~8x the trajectories; see docs/demo.md).",
        ),
        backend: str = typer.Option(
            "template", "--backend", help="Instruction drafting: template, qwen or openai."
        ),
        backend_option: list[str] = typer.Option(
            [],
            "--backend-option",
            help="KEY=VALUE option of the backend (repeatable), e.g. model=..., base_url=...",
        ),
        fixed_splits: Path | None = path_option(
            "path",
            None,
            "--fixed-splits",
            help="Reuse splits: a 05_splits folder or a released LCVN root ({split}/{id}/).",
        ),
        segment_backend: str = typer.Option(
            "heuristic", "--segment-backend", help="heuristic, qwen or openai."
        ),
        landmarks: str = typer.Option(
            "color", "--landmarks", help="Landmark finder: color (demo), qwen or openai."
        ),
        verify: str = typer.Option(
            "none", "--verify", help="none (drafts stay 'draft'), labelstudio (push/pull the review), import."
        ),
        reviews: Path | None = path_option(
            "file", None, "--reviews", help="With --verify import: the Label Studio JSON export."
        ),
        require_verified: bool = typer.Option(
            False, "--require-verified", help="Export only human-verified (accepted/edited) instructions."
        ),
        publish_test_answers: bool = typer.Option(
            False,
            "--publish-test-answers",
            help="Publish the test split's frames and poses (no leaderboard).",
        ),
        workers: int = typer.Option(
            1, "--workers", "-j", help="Parallel workers (processes, or Ray tasks in flight)."
        ),
        executor: str = typer.Option("process", "--executor", help="process (local pool) or ray."),
        ray_address: str | None = typer.Option(
            None, "--ray-address", help="Ray cluster address (default: local)."
        ),
        repo_id: str | None = typer.Option(
            None, "--repo-id", help="Push the dataset to this Hub dataset repo, ORG/NAME (as `push`)."
        ),
        private: bool = typer.Option(
            True, "--private/--public", help="With --repo-id: visibility when the repo is created."
        ),
        until: str | None = typer.Option(None, "--until", help="Stop after this stage."),
        from_stage: str | None = typer.Option(None, "--from", help="Redo this stage and every later one."),
        fingerprint: str = typer.Option(
            "sha256",
            "--fingerprint",
            help="How finished outputs are checked: sha256 (content) or stat (size+mtime).",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Build the LCVN dataset end to end: ingest -> segment -> landmarks -> annotate -> verify ->
        split -> export [-> push].

        Each stage's output lives in a numbered folder of the work directory with a stamp of its
        config and inputs, so a re-run skips finished stages and redoes only what changed, and a
        killed build resumes where it stopped. With --verify none every instruction stays a
        machine draft (status 'draft'), and the report says so.

        Every option is checked before the first stage runs. Ctrl-C names the interrupted stage;
        re-running the same command resumes (finished stages are skipped, and ingest and landmarks
        keep their finished recordings / trajectories). Exit code 4 when some raw recordings failed
        to ingest (the dataset is built from the rest; the report lists them).

        Example: lcvn-bench build-dataset --demo --out work/demo
        Example: lcvn-bench build-dataset --raw /data/lcvn_raw --out work/lcvn --backend qwen -j 8
        Example: lcvn-bench build-dataset --raw bags/ --config robot.toml --out work/robot
        """
        from lcvn_bench.builder.pipeline import run_build
        from lcvn_bench.builder.stages import BuildConfig

        opts = parse_key_values(backend_option, "--backend-option", "base_url=http://127.0.0.1:8000/v1")
        config = BuildConfig(
            out=str(out),
            raw=str(raw) if raw else None,
            demo=demo,
            demo_seed=seed,
            demo_max_duration_s=max_seconds,
            demo_routes=routes,
            split_seed=seed,
            fixed_splits=str(fixed_splits) if fixed_splits else None,
            segment_backend=segment_backend,
            landmark_method=landmarks,
            backend=backend,
            backend_options=tuple(opts),
            verify=verify,
            verify_file=str(reviews) if reviews else None,
            require_verified=require_verified,
            publish_test_answers=publish_test_answers,
            workers=workers,
            executor=executor,
            ray_address=ray_address,
            push_repo=repo_id,
            push_private=private,
            until=until,
            from_stage=from_stage,
            fingerprint=fingerprint,
            ingest_config=str(config_file) if config_file else None,
            custom_pool=custom_split,
        )

        def on_stage(name: str, i: int, n: int, status: str) -> None:
            say(
                f"[{i + 1}/{n}] {name}: {'up to date, skipped' if status == 'cached' else 'running'}",
                err=True,
            )

        report = run_build(config, on_stage=on_stage)
        if as_json:
            emit_json("build-dataset", report.to_dict(), report.exit_code)
        else:
            typer.echo(report.render())
        return report.exit_code
