"""CLI: ``lcvn-bench build-dataset`` — the whole pipeline, resumable, in a numbered work directory."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("build-dataset")
    def build_dataset(
        out: Path = typer.Option(
            ..., "--out", "-o", help="Work directory (00_raw ... 06_dataset, reports/)."
        ),
        raw: Path | None = typer.Option(
            None, "--raw", help="Raw root holding the sources in their native layouts."
        ),
        demo: bool = typer.Option(
            False, "--demo", help="Build from the procedural demo world (written to 00_raw)."
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the demo world and of the splits."),
        demo_max_s: float | None = typer.Option(
            None,
            "--demo-max-seconds",
            help="Cap each demo recording to this many seconds (quick smoke build).",
        ),
        demo_routes: int = typer.Option(
            1,
            "--demo-routes",
            help="Training-scale demo: every regular demo recording on this many routes "
            "(8 gives ~8x the trajectories; see docs/models.md).",
        ),
        backend: str = typer.Option(
            "template", "--backend", help="Instruction drafting: template, qwen or openai."
        ),
        backend_option: list[str] = typer.Option(
            [],
            "--backend-option",
            help="KEY=VALUE option of the backend (repeatable), e.g. model=..., base_url=...",
        ),
        fixed_splits: Path | None = typer.Option(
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
        reviews: Path | None = typer.Option(
            None, "--reviews", help="With --verify import: the Label Studio JSON export."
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
        push: str | None = typer.Option(
            None, "--push", help="Push the dataset to this Hub repo id (ORG/NAME)."
        ),
        public: bool = typer.Option(
            False, "--public", help="With --push: create the repo public (default private)."
        ),
        until: str | None = typer.Option(None, "--until", help="Stop after this stage."),
        from_stage: str | None = typer.Option(None, "--from", help="Redo this stage and every later one."),
        fingerprint: str = typer.Option(
            "sha256",
            "--fingerprint",
            help="How finished outputs are checked: sha256 (content) or stat (size+mtime).",
        ),
    ) -> int:
        """Build the LCVN dataset end to end: ingest -> segment -> landmarks -> annotate -> verify ->
        split -> export [-> push].

        Each stage's output lives in a numbered folder of the work directory with a stamp of its
        config and inputs, so a re-run skips finished stages and redoes only what changed, and a
        killed build resumes where it stopped. With --verify none every instruction stays a
        machine draft (status 'draft'), and the report says so.

        Example: lcvn-bench build-dataset --demo --out work/demo
        Example: lcvn-bench build-dataset --raw /data/lcvn_raw --out work/lcvn --backend qwen -j 8
        """
        from lcvn_bench.build.pipeline import run_build
        from lcvn_bench.build.stages import BuildConfig
        from lcvn_bench.errors import UsageError

        opts = []
        for kv in backend_option:
            if "=" not in kv:
                raise UsageError(f"--backend-option '{kv}' is not KEY=VALUE")
            k, v = kv.split("=", 1)
            opts.append((k.strip(), v))
        if verify.startswith("import=") and reviews is None:
            verify, reviews = "import", Path(verify.split("=", 1)[1])
        config = BuildConfig(
            out=str(out),
            raw=str(raw) if raw else None,
            demo=demo,
            demo_seed=seed,
            demo_max_duration_s=demo_max_s,
            demo_routes=demo_routes,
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
            push_repo=push,
            push_private=not public,
            until=until,
            from_stage=from_stage,
            fingerprint=fingerprint,
        )

        def on_stage(name: str, i: int, n: int, status: str) -> None:
            typer.echo(
                f"[{i + 1}/{n}] {name}: {'up to date, skipped' if status == 'cached' else 'running'}",
                err=True,
            )

        report = run_build(config, on_stage=on_stage)
        typer.echo(report.render())
        return 0
