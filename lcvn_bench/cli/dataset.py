"""CLI: ``split``, ``export``, ``push`` and ``show`` — the dataset commands."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from lcvn_bench.cli.common import (
    JSON_OPT_HELP,
    WORKDIR_HELP,
    check_path,
    detail,
    emit_json,
    from_workdir,
    path_argument,
    path_option,
    say,
    workdir_of,
)

if TYPE_CHECKING:
    from lcvn_bench.builder.stages import BuildConfig
    from lcvn_bench.builder.workdir import WorkDir


def register(app: typer.Typer) -> None:
    """Add this module's commands to the root app."""

    @app.command("split")
    def split(
        target: Path | None = path_argument(
            "path",
            None,
            metavar="SEGMENTS|WORKDIR",
            help=f"SEGMENTS table (02_segments/segments.parquet), or {WORKDIR_HELP}.",
        ),
        out: Path | None = path_option(
            "out-dir",
            None,
            "--out",
            "-o",
            help="Folder for {split}.txt manifests and report.json/.md (default: WORKDIR/05_splits).",
        ),
        seed: int = typer.Option(0, "--seed", help="Seed of the split hash."),
        instructions: Path | None = path_option(
            "file",
            None,
            "--instructions",
            help="INSTRUCTIONS table, for the status counts (default: WORKDIR/04_verified, else 03_drafts).",
        ),
        fixed_splits: Path | None = path_option(
            "path",
            None,
            "--fixed-splits",
            help="Reuse splits: a manifest folder or a released LCVN root ({split}/{id}/).",
        ),
        custom_split: str = typer.Option(
            "unseen",
            "--custom-split",
            help="Where sources the benchmark does not know (another robot's) go: unseen "
            "(val_unseen / test; the default) or seen (train / val_seen / test).",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Assign trajectories to train / val_seen / val_unseen / test, whole recordings at a time.

        Seen sources go 80/10/10 to train / val_seen / test, TartanDrive 50/50 to val_unseen / test
        (the paper's proportions), by a seeded hash of the recording id: the same seed always gives
        the same, diffable manifests.

        Example: lcvn-bench split work/demo --seed 0
        Example: lcvn-bench split work/02_segments/segments.parquet --out work/05_splits --seed 0
        """
        from lcvn_bench.builder.stages import CUSTOM_POOLS, split_config
        from lcvn_bench.dataset.splits import render_report, split_stage
        from lcvn_bench.errors import UsageError

        if custom_split not in CUSTOM_POOLS:
            raise UsageError(f"--custom-split {custom_split}: use one of {', '.join(CUSTOM_POOLS)}")

        wd = workdir_of(target)
        if target is not None and target.is_file():
            segments = target
            wd = wd if wd is not None and target.absolute() == wd.segments else None
        else:
            segments = from_workdir(None, wd, "segments", "SEGMENTS", "file", "lcvn-bench segment")
        out = from_workdir(out, wd, "splits", "--out", "out-dir")
        if instructions is None and wd is not None:
            instructions = next((p for p in (wd.verified, wd.drafts) if p.is_file()), None)
        detail(f"segments {segments}, instructions {instructions} -> {out}")
        rep = split_stage(
            segments,
            out,
            config=split_config(segments, seed, custom_split),
            instructions_path=instructions,
            fixed_dir=fixed_splits,
        )
        if as_json:
            emit_json("split", rep)
            return 0
        say(render_report(rep))
        return 0

    @app.command("export")
    def export(
        workdir: Path | None = path_argument(
            "dir", None, metavar="WORKDIR", help=f"The inputs' {WORKDIR_HELP}; options override."
        ),
        store: Path | None = path_option(
            "path", None, "--store", help="Trajectory store (default: WORKDIR/01_trajectories)."
        ),
        segments: Path | None = path_option(
            "file", None, "--segments", help="SEGMENTS table (default: WORKDIR/02_segments)."
        ),
        instructions: Path | None = path_option(
            "file",
            None,
            "--instructions",
            help="INSTRUCTIONS table (default: WORKDIR/04_verified/instructions.parquet).",
        ),
        splits: Path | None = path_option(
            "dir", None, "--splits", help="Split manifests folder (default: WORKDIR/05_splits)."
        ),
        out: Path | None = path_option(
            "out-dir", None, "--out", "-o", help="Dataset folder to write (default: WORKDIR/06_dataset)."
        ),
        lcvn: Path | None = path_option(
            "out-dir", None, "--lcvn", help="Also write LCVN folders here (default: WORKDIR/06_lcvn)."
        ),
        private: Path | None = path_option(
            "out-dir",
            None,
            "--private",
            help="Private test ground truth folder (default: WORKDIR/06_private).",
        ),
        publish_test_answers: bool = typer.Option(
            False, "--publish-test-answers", help="Publish the test split's frames and poses too."
        ),
        require_verified: bool = typer.Option(
            False, "--require-verified", help="Only human-verified (accepted/edited) instructions."
        ),
        shard_mb: int = typer.Option(256, "--shard-mb", help="Frame megabytes per Parquet shard."),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Export the dataset: Parquet shards + dataset card (loads with datasets.load_dataset(DIR)),
        optional LCVN folders, and the test ground truth kept private.

        Example: lcvn-bench export work/demo

        Example: lcvn-bench export --store w/01_trajectories --segments w/02_segments/segments.parquet
          --instructions w/04_verified/instructions.parquet --splits w/05_splits --out w/06_dataset
          --private w/06_private
        """
        from lcvn_bench.builder.stages import export_stage, is_synthetic, recorded_build, stage_inputs
        from lcvn_bench.dataset.export import ExportConfig, export_dataset

        given = (store, segments, instructions, splits, out, lcvn, private)
        explicit = all(p is not None for p in given[:5])
        wd = None if explicit and workdir is None else workdir_of(workdir)
        if wd is not None and all(p is None for p in given):
            # A work directory alone: the export stage exactly as build-dataset runs it (the build
            # config it recorded, the same input digests), so both give byte-identical outputs.
            build = recorded_build(wd)
            for attr, option, made_by in (
                ("trajectories", "--store", "lcvn-bench ingest"),
                ("segments", "--segments", "lcvn-bench segment"),
                ("verified", "--instructions", "lcvn-bench verify"),
                ("splits", "--splits", "lcvn-bench split"),
            ):
                check_path(getattr(wd, attr), "path", option, hint=f"make it with `{made_by}`")
            detail(f"work directory {wd.root} (build config: {'recorded' if build else 'none'})")
            counts = export_stage(
                wd,
                stage_inputs(wd, "export", build.fingerprint if build else "sha256"),
                build=build,
                raw_root=_raw_root(wd, build),
                publish_test_answers=publish_test_answers or bool(build and build.publish_test_answers),
                require_verified=require_verified or bool(build and build.require_verified),
                shard_max_bytes=shard_mb << 20,
            )
            if as_json:
                emit_json("export", counts)
                return 0
            for s, n in counts["splits"].items():
                say(
                    f"{s:<11} {n:>7} trajectories  {counts['shards'][s]} shard(s)"
                    + ("" if counts["with_answers"][s] else "  (answers withheld)")
                )
            if counts["dropped"]:
                say(f"{counts['dropped']} trajectory(ies) left out (see {wd.dataset}/export_report.json)")
            for n in counts["notes"]:
                say(n)
            typer.echo(f"dataset: {wd.dataset}")
            return 0
        store = from_workdir(store, wd, "trajectories", "--store", "path")
        segments = from_workdir(segments, wd, "segments", "--segments", "file")
        instructions = from_workdir(instructions, wd, "verified", "--instructions", "file")
        splits = from_workdir(splits, wd, "splits", "--splits", "dir", "lcvn-bench split")
        out = from_workdir(out, wd, "dataset", "--out", "out-dir")
        if wd is not None:
            lcvn = lcvn or wd.lcvn
            private = private or wd.private
        detail(f"store {store}, segments {segments}, instructions {instructions}, splits {splits} -> {out}")
        around = wd or workdir_of(store)
        cfg = ExportConfig(
            publish_test_answers=publish_test_answers,
            require_verified=require_verified,
            shard_max_bytes=shard_mb << 20,
            synthetic=around is not None and is_synthetic(_raw_root(around, recorded_build(around))),
        )
        rep = export_dataset(
            store, segments, instructions, splits, out, lcvn_dir=lcvn, private_dir=private, config=cfg
        )
        if as_json:
            emit_json("export", {**rep.to_dict(), "dataset": str(out)})
            return 0
        for s, v in rep.splits.items():
            say(
                f"{s:<11} {v['rows']:>7} trajectories  {v['shards']} shard(s)"
                + ("" if v["with_answers"] else "  (answers withheld)")
            )
        if rep.dropped:
            say(f"{len(rep.dropped)} trajectory(ies) left out (see {out}/export_report.json)")
        for n in rep.notes:
            say(n)
        typer.echo(f"dataset: {out}")
        return 0

    @app.command("push")
    def push(
        target: Path | None = path_argument(
            "dir",
            None,
            metavar="DATASET|WORKDIR",
            help=f"Exported dataset folder (06_dataset), or {WORKDIR_HELP}.",
        ),
        repo_id: str = typer.Option(..., "--repo-id", help="Hub dataset repo, ORG/NAME."),
        private: bool = typer.Option(True, "--private/--public", help="Visibility when the repo is created."),
        revision: str | None = typer.Option(
            None, "--revision", help="Branch to push to (created if missing)."
        ),
        create_pr: bool = typer.Option(
            False, "--create-pr", help="Open a pull request instead of committing."
        ),
        token_file: Path | None = path_option(
            "file",
            None,
            "--token-file",
            help="File holding the token (default: HF_TOKEN, then the login saved by `hf auth login`).",
        ),
        endpoint: str | None = typer.Option(
            None, "--endpoint", help="Hub endpoint (default: HF_ENDPOINT or the Hub)."
        ),
        dry_run: bool = typer.Option(
            False,
            "--dry-run",
            help="Check the card and list what would be uploaded, and where; no network, no token.",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Push an exported dataset to the Hugging Face Hub (the token is never printed).

        The token is found as huggingface_hub finds it: --token-file, HF_TOKEN, then the token saved
        by `hf auth login`. Refuses folders holding private ground truth. Large folders are
        committed in resumable batches: re-running after an interruption uploads only what is
        missing.

        --revision BRANCH pushes to that branch (created from main if missing); --create-pr opens a
        pull request against main (the Hub opens pull requests against the default branch only, so
        the two are not combined).

        Example: lcvn-bench push work/demo --repo-id my-org/lcvn-demo --dry-run
        Example: lcvn-bench push work/demo --repo-id my-org/lcvn-demo --private
        Example: lcvn-bench push work/demo --repo-id my-org/lcvn-demo --revision v1
        """
        from lcvn_bench.dataset.push import PushConfig, plan_push, push_dataset

        dataset_dir = _dataset_of(target)
        cfg = PushConfig(
            repo_id=repo_id,
            private=private,
            revision=revision,
            create_pr=create_pr,
            token_file=str(token_file) if token_file else None,
            endpoint=endpoint,
        )
        if dry_run:
            plan = plan_push(dataset_dir, cfg)
            if as_json:
                emit_json("push", {"dry_run": True, **plan.to_dict()})
                return 0
            say(f"card checked: {', '.join(f'{s} ({len(f)} shard(s))' for s, f in plan.splits.items())}")
            for path, n in plan.files:
                typer.echo(f"{n:>12,}  {path}")
            typer.echo(
                f"dry run: would push {len(plan.files)} files ({plan.bytes / 1e6:.1f} MB) to "
                f"{plan.repo_id}, {plan.target}; nothing was sent"
            )
            return 0
        res = push_dataset(dataset_dir, cfg)
        if as_json:
            emit_json("push", {"dry_run": False, **{k: v for k, v in vars(res).items()}})
            return 0
        say(
            f"pushed {res.files} files ({res.bytes / 1e6:.1f} MB) in {res.commits} commit(s) via {res.method}"
        )
        typer.echo(res.pr_url or res.url)
        return 0

    @app.command("show")
    def show(
        target: Path = path_argument(
            "dir",
            Path("."),
            metavar="DATASET|WORKDIR",
            help=f"Exported dataset (06_dataset), or {WORKDIR_HELP}.",
        ),
        traj_id: str | None = typer.Argument(None, help="Trajectory id to draw (omit with --index)."),
        out: Path | None = path_option(
            "out-path",
            None,
            "--out",
            "-o",
            help="Card to write (.png or .html; default ID.png), or with --index the index folder "
            "(default: WORKDIR/browse).",
        ),
        index: bool = typer.Option(False, "--index", help="Write a browsable HTML index of a split."),
        split: str | None = typer.Option(None, "--split", help="With --index: the split (default: all)."),
        workers: int = typer.Option(1, "--workers", "-j", help="With --index: processes drawing images."),
        cards: bool = typer.Option(
            True, "--cards/--no-cards", help="With --index: write a card per row, linked from its id."
        ),
        private: bool = typer.Option(
            False,
            "--private",
            help="Draw a test trajectory's private ground truth (the build's 06_private), labelled "
            "as private; without it only published data is drawn.",
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_OPT_HELP),
    ) -> int:
        """Draw one trajectory (frames strip, top-down path with turns and stops, the three
        instructions with status and QA flags) as a PNG, or as an HTML card with a slider through
        the frames and the frame's place on the path; or write an HTML index whose rows link to
        such cards.

        Example: lcvn-bench show work/demo recon_jackal_..._s0 --out card.png
        Example: lcvn-bench show work/demo --index --split val_seen --out work/demo/browse
        """
        from lcvn_bench.dataset.show import show_command

        if index:
            wd = workdir_of(target)
            if out is None and wd is not None:
                out = wd.root / "browse"
            if out is not None:
                check_path(out, "out-dir", "--out", hint="with --index, --out names the index folder")
        elif out is not None:
            check_path(out, "out-file", "--out", hint="a card is one .png or .html file")
        written = show_command(
            target, traj_id, out=out, index=index, split=split, workers=workers, private=private, cards=cards
        )
        if as_json:
            kind, _, path = written.partition(": ")
            path, private_note, _ = path.partition(" (private")
            emit_json("show", {kind: path, "private": bool(private_note)})
        else:
            typer.echo(written)
        return 0


def _raw_root(wd: WorkDir, build: BuildConfig | None) -> Path | None:
    """The raw root a work directory was ingested from: the recorded build's, else its demo tree."""
    if build is not None and build.raw:
        return Path(build.raw)
    return wd.raw / "raw" if wd.raw.is_dir() else None


def _dataset_of(target: Path | None) -> Path:
    """The exported dataset folder named by ``target``: the folder itself, or a work directory's
    06_dataset."""
    wd = workdir_of(target)
    if wd is not None and (target is None or target.absolute() == wd.root):
        return check_path(wd.dataset, "dir", "DATASET", hint=f"run `lcvn-bench export {wd.root}`")
    if target is None:
        from lcvn_bench.errors import UsageError

        raise UsageError("no DATASET given and the current folder is not a build work directory")
    return target
