"""The stages of a build, each a small adapter around the library function that does the work.

A stage declares the stages it reads (``deps``), the part of the build config that changes its output
(``config``: worker count and executor are never part of it, since outputs do not depend on them), the
paths it writes (``outputs``) and how to run (``run``, returning the counts for the report).
"""

from __future__ import annotations

import shutil
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from lcvn_bench.builder.workdir import WorkDir
from lcvn_bench.errors import ConfigError, UsageError
from lcvn_bench.executor import EXECUTORS, ExecutorConfig
from lcvn_bench.redact import mask_options

VERIFY_MODES = ("none", "labelstudio", "import")
#: Where a source the benchmark does not know (a robot of one's own, ingested with --config) goes:
#: "unseen" (the default: val_unseen / test, as TartanDrive) or "seen" (train / val_seen / test).
CUSTOM_POOLS = ("unseen", "seen")
#: BuildConfig fields that control how a build runs, not what it writes.
RUN_CONTROL = (
    "workers",
    "executor",
    "ray_address",
    "until",
    "from_stage",
    "fingerprint",
    "push_repo",
    "push_private",
)


@dataclass(frozen=True)
class BuildConfig:
    out: str
    raw: str | None = None  # raw root with the sources' layouts; or demo=True
    demo: bool = False
    demo_seed: int = 0
    demo_scale: int = 1
    demo_max_duration_s: float | None = None  # cap each demo recording (quick smoke builds and tests)
    demo_routes: int = 1  # >= 2: the training-scale demo (every regular recording on that many routes)
    split_seed: int = 0
    fixed_splits: str | None = None  # reuse splits: a manifest folder or a released LCVN root
    segment_backend: str = "heuristic"  # "heuristic" or a VLM backend name
    landmark_method: str = "color"  # "color" or a VLM backend name
    backend: str = "template"  # instruction drafting: template | qwen | openai
    backend_options: tuple[tuple[str, str], ...] = ()  # key=value options of the backend (model, url)
    verify: str = "none"  # none | labelstudio | import
    verify_file: str | None = None  # --verify import --reviews FILE: a Label Studio JSON export
    require_verified: bool = False
    publish_test_answers: bool = False
    workers: int = 1
    executor: str = "process"
    ray_address: str | None = None
    push_repo: str | None = None
    push_private: bool = True
    until: str | None = None
    from_stage: str | None = None
    fingerprint: str = "sha256"  # how outputs are digested for the stamps: sha256 | stat
    ingest_config: str | None = None  # --config: a TOML with [source] (another robot) and/or [ingest]
    custom_pool: str = "unseen"  # where sources the benchmark does not know go in the splits

    def __post_init__(self) -> None:
        if self.demo == bool(self.raw):
            raise UsageError("give exactly one of --raw RAW_ROOT or --demo")
        if self.verify not in VERIFY_MODES:
            raise UsageError(
                f"unknown --verify mode '{self.verify}'", hint=f"use one of {', '.join(VERIFY_MODES)}"
            )
        if (self.verify == "import") != bool(self.verify_file):
            raise UsageError("--verify import needs the Label Studio export file: --reviews FILE")
        if self.require_verified and self.verify == "none":
            raise UsageError(
                "--require-verified with --verify none: no instruction can be human-verified",
                hint="review the drafts (--verify labelstudio) or import reviews "
                "(--verify import --reviews FILE)",
            )
        if self.custom_pool not in CUSTOM_POOLS:
            raise UsageError(
                f"--custom-split {self.custom_pool}: not a pool", hint=f"use one of {', '.join(CUSTOM_POOLS)}"
            )
        if self.executor not in EXECUTORS:
            raise UsageError(f"unknown executor '{self.executor}'", hint=f"use one of {', '.join(EXECUTORS)}")
        if self.workers < 1:
            raise UsageError("--workers must be at least 1")
        names = stage_names(self)
        for opt, val in (("--until", self.until), ("--from", self.from_stage)):
            if val is not None and val not in names:
                raise UsageError(
                    f"{opt} {val}: not a stage of this build", hint=f"stages: {', '.join(names)}"
                )

    @property
    def executor_config(self) -> ExecutorConfig:
        return ExecutorConfig(kind=self.executor, workers=self.workers, ray_address=self.ray_address)

    @property
    def options(self) -> dict[str, Any]:
        """Backend options with CLI strings turned into numbers / booleans where they read as such."""
        return {k: _coerce(v) for k, v in self.backend_options}

    def recorded(self) -> dict[str, Any]:
        """What the outputs record of the config: ``public()`` without the options that control how
        a build runs (workers, executor, resumption), which never change what it writes."""
        d = self.public()
        for k in RUN_CONTROL:
            d.pop(k, None)
        if self.ingest_config:  # by name (its content is in the ingest stage's key): no local path
            d["ingest_config"] = Path(self.ingest_config).name
        return d

    def public(self) -> dict[str, Any]:
        """The resolved config as recorded with the outputs (option values that look secret are masked)."""
        d = asdict(self)
        d["backend_options"] = mask_options(self.backend_options)
        return d


def _coerce(text: str) -> Any:
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            continue
    return text


@dataclass
class Context:
    config: BuildConfig
    wd: WorkDir
    inputs: dict[str, str] = field(default_factory=dict)  # dep stage -> its output digest

    @property
    def raw_root(self) -> Path:
        if self.config.demo:
            return self.wd.raw / "raw"
        return Path(self.config.raw or "")


@dataclass(frozen=True)
class Stage:
    name: str
    deps: tuple[str, ...]
    config: Callable[[BuildConfig], dict[str, Any]]
    outputs: Callable[[WorkDir], list[Path]]
    run: Callable[[Context], dict[str, Any]]
    label: str = ""


def _fresh_dir(path: Path) -> Path:
    """An empty hidden staging folder next to ``path`` (a killed run's leftovers removed)."""
    stage = path.with_name(f".{path.name}.staging")
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    return stage


def _replace_dir(stage: Path, final: Path) -> None:
    if final.exists():
        shutil.rmtree(final)
    stage.rename(final)


# ----------------------------------------------------------------------------------------------------
# Adapters


def run_demo(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.demo.tree import write_demo_tree

    stage = _fresh_dir(ctx.wd.raw)
    write_demo_tree(
        stage,
        seed=ctx.config.demo_seed,
        scale=ctx.config.demo_scale,
        workers=ctx.config.workers,
        max_duration_s=ctx.config.demo_max_duration_s,
        routes=ctx.config.demo_routes,
    )
    _replace_dir(stage, ctx.wd.raw)
    files = [f for f in (ctx.wd.raw / "raw").rglob("*") if f.is_file()]
    return {
        "files": len(files),
        "bytes": sum(f.stat().st_size for f in files),
        "raw_root": str(ctx.wd.raw / "raw"),
    }


def run_ingest(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.ingest.pipeline import ingest_tree

    if not ctx.raw_root.is_dir():
        raise UsageError(f"{ctx.raw_root}: raw root does not exist", hint="pass --raw RAW_ROOT or --demo")
    from lcvn_bench.streams.config import IngestConfig

    # The demo stage rewrites its recordings on every run: identify them by content, since size +
    # mtime (the default) would differ between two identical builds and enter the tables' provenance.
    cfg = IngestConfig(fingerprint="sha256") if ctx.config.demo else IngestConfig()
    custom = None
    if ctx.config.ingest_config:
        from lcvn_bench.sources.bag_config import load_custom_config

        custom, cfg = load_custom_config(Path(ctx.config.ingest_config), cfg)
    rep = ingest_tree(
        ctx.raw_root, ctx.wd.trajectories, config=cfg, executor=ctx.config.executor_config, custom=custom
    )
    totals = rep.totals()
    statuses = Counter(r.status for r in rep.recordings)
    if not totals["trajectories"]:
        raise UsageError(
            f"ingest of {ctx.raw_root} produced no trajectories ({totals['failed']} recordings failed)",
            hint=f"see {ctx.wd.trajectories / '_report.json'}",
        )
    return {
        **{k: totals[k] for k in ("recordings", "trajectories", "frames", "metres", "failed")},
        "statuses": dict(sorted(statuses.items())),
        "failed_recordings": [f"{r.recording_id}: {r.error}" for r in rep.failed][:20],
        "items": totals["recordings"],
    }


def run_segment(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.annotate.segment import segment_store

    c = ctx.config
    rep = segment_store(
        ctx.wd.trajectories,
        ctx.wd.segments,
        backend=c.segment_backend,
        backend_options=c.options if c.segment_backend != "heuristic" else None,
        executor=c.executor_config,
    )
    return _report_dict(rep, ctx.wd.segments, "segments")


def run_landmarks(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.annotate.landmarks import LandmarkConfig, landmarks_store

    c = ctx.config
    rep = landmarks_store(
        ctx.wd.trajectories,
        ctx.wd.landmarks,
        config=LandmarkConfig(method=c.landmark_method),
        backend_options=c.options if c.landmark_method != "color" else None,
        executor=c.executor_config,
    )
    return _report_dict(rep, ctx.wd.landmarks, "landmarks")


def run_annotate(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.annotate.drafting import annotate_segments
    from lcvn_bench.records import STYLES

    c = ctx.config
    rep = annotate_segments(
        ctx.wd.trajectories,
        ctx.wd.segments,
        ctx.wd.drafts,
        styles=STYLES,
        backend=c.backend,
        backend_options=c.options,
        landmarks_path=ctx.wd.landmarks,
        executor=c.executor_config,
    )
    return _report_dict(rep, ctx.wd.drafts, "instructions")


def run_verify(ctx: Context) -> dict[str, Any]:
    """Carry the drafts into 04_verified, keeping every earlier human decision (``merge_drafts``: a
    verified row is never overwritten by a new draft), then apply reviews (an imported Label Studio
    export, or pushed to and pulled from a Label Studio server). With ``--verify none`` every
    instruction stays a draft, and the report says so. Re-running is idempotent."""
    from lcvn_bench.annotate.drafting import merge_drafts
    from lcvn_bench.tables import provenance, read_table, write_table

    drafts = read_table(ctx.wd.drafts, "instructions")
    table = (
        merge_drafts(read_table(ctx.wd.verified, "instructions"), drafts)
        if ctx.wd.verified.is_file()
        else drafts
    )
    mode = ctx.config.verify
    meta = provenance("verify", {"mode": mode, "file": ctx.config.verify_file}, ctx.inputs)
    write_table(table, ctx.wd.verified, "instructions", meta)
    extra: dict[str, Any] = {}
    if mode == "import":
        from lcvn_bench.verify.offline import import_reviews

        path = Path(ctx.config.verify_file or "")
        if not path.is_file():
            raise UsageError(
                f"{path}: review export file not found", hint="export the Label Studio project as JSON"
            )
        extra["import"] = _small(import_reviews(path, ctx.wd.verified, ctx.wd.verified))
    elif mode == "labelstudio":
        from lcvn_bench.verify.client import pull_reviews, push_for_review
        from lcvn_bench.verify.config import LabelStudioConfig, frames_root_from_env

        ls = LabelStudioConfig.from_env()
        root = frames_root_from_env()
        if root is None:
            raise UsageError(
                "--verify labelstudio needs the server's local-files document root",
                hint="set LCVN_BENCH_LS_ROOT (see docs/building-the-dataset.md, Label Studio set-up)",
            )
        extra["push"] = _small(
            push_for_review(
                ctx.wd.verified, ctx.wd.segments, ctx.wd.trajectories, config=ls, frames_root=root
            )
        )
        extra["pull"] = _small(pull_reviews(ctx.wd.verified, config=ls, out_path=ctx.wd.verified))
    table = read_table(ctx.wd.verified, "instructions")
    status = Counter(table.column("status").to_pylist())
    verified = status.get("accepted", 0) + status.get("edited", 0)
    out = {
        "items": table.num_rows,
        "status": dict(sorted(status.items())),
        "verified": verified,
        "mode": mode,
        **extra,
    }
    if status.get("draft", 0):
        out["note"] = (
            f"{status.get('draft', 0)} of {table.num_rows} instructions are machine drafts, "
            "not human-verified "
            f"(status 'draft'; --verify {mode})"
        )
    return out


def _small(rep: Any) -> dict[str, Any]:
    d = (
        rep.to_dict()
        if hasattr(rep, "to_dict")
        else (asdict(rep) if hasattr(rep, "__dataclass_fields__") else {})
    )
    return {k: v for k, v in d.items() if isinstance(v, (int, float, str, bool)) or v is None}


def split_config(segments_path: Path, seed: int, custom_pool: str = "unseen") -> Any:
    """The split config of a build (and of ``lcvn-bench split``, the same function): the paper's
    pools, with every source the benchmark does not know (another robot's) in ``custom_pool``."""
    from dataclasses import replace

    import pyarrow.parquet as pq

    from lcvn_bench.dataset.splits import SplitConfig

    cfg = SplitConfig(seed=seed)
    present = set(pq.read_table(segments_path, columns=["source"]).column("source").to_pylist())
    custom = tuple(sorted(present - set(cfg.seen_sources) - set(cfg.unseen_sources)))
    if not custom:
        return cfg
    if custom_pool == "seen":
        return replace(cfg, seen_sources=(*cfg.seen_sources, *custom))
    return replace(cfg, unseen_sources=(*cfg.unseen_sources, *custom))


def run_split(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.dataset.splits import split_stage

    rep = split_stage(
        ctx.wd.segments,
        ctx.wd.splits,
        config=split_config(ctx.wd.segments, ctx.config.split_seed, ctx.config.custom_pool),
        instructions_path=ctx.wd.verified,
        fixed_dir=ctx.config.fixed_splits,
    )
    return {"items": rep["trajectories"], "per_split": rep["per_split"], "recordings": rep["recordings"]}


def is_synthetic(raw_root: Path | None) -> bool:
    """Built from the procedural demo world (``--demo``, or a raw root inside a tree ``lcvn-bench
    demo`` wrote): the card, its manifests and every score of it then say "synthetic demo data"."""
    return raw_root is not None and any((d / "demo.json").is_file() for d in (raw_root, raw_root.parent))


def run_export(ctx: Context) -> dict[str, Any]:
    return export_stage(
        ctx.wd,
        ctx.inputs,
        build=ctx.config,
        raw_root=ctx.raw_root,
        publish_test_answers=ctx.config.publish_test_answers,
        require_verified=ctx.config.require_verified,
    )


def export_stage(
    wd: WorkDir,
    inputs: dict[str, str],
    *,
    build: BuildConfig | None,
    raw_root: Path | None,
    publish_test_answers: bool,
    require_verified: bool,
    shard_max_bytes: int | None = None,
) -> dict[str, Any]:
    """The export of a work directory, as ``build-dataset`` runs it and as ``lcvn-bench export
    WORKDIR`` runs it alone (``build`` is then the recorded build config, None when the work directory
    was made stage by stage): the same inputs give the same bytes either way."""
    from lcvn_bench.dataset.export import ExportConfig, export_dataset

    cfg = ExportConfig(
        publish_test_answers=publish_test_answers,
        require_verified=require_verified,
        synthetic=(build is not None and build.demo) or is_synthetic(raw_root),
    )
    if shard_max_bytes is not None:
        cfg = replace(cfg, shard_max_bytes=shard_max_bytes)
    info: dict[str, Any] = {"inputs": inputs, "split_seed": split_seed(wd, build)}
    if build is not None:
        info["build_config"] = build.recorded() | {
            "out": ".",
            "publish_test_answers": publish_test_answers,
            "require_verified": require_verified,
        }
    rep = export_dataset(
        wd.trajectories,
        wd.segments,
        wd.verified,
        wd.splits,
        wd.dataset,
        lcvn_dir=wd.lcvn,
        private_dir=wd.private,
        config=cfg,
        build_info=info,
    )
    return {
        "items": sum(v["rows"] for v in rep.splits.values()),
        "splits": {s: v["rows"] for s, v in rep.splits.items()},
        "shards": {s: v["shards"] for s, v in rep.splits.items()},
        "with_answers": {s: v["with_answers"] for s, v in rep.splits.items()},
        "instruction_status": rep.instruction_status,
        "dropped": len(rep.dropped),
        "notes": rep.notes,
        "dataset": str(wd.dataset),
    }


def split_seed(wd: WorkDir, build: BuildConfig | None) -> Any:
    """The seed the split stage used, from its own report (so a split re-run alone with another
    ``--seed`` is recorded as it was made); the build's seed, else "?", when it has no report."""
    import json

    try:
        return json.loads((wd.splits / "report.json").read_text())["config"]["seed"]
    except (OSError, ValueError, KeyError, TypeError):
        return build.split_seed if build is not None else "?"


def recorded_build(wd: WorkDir) -> BuildConfig | None:
    """The build config ``build-dataset`` recorded in ``wd`` (build_config.json), or None."""
    import json

    path = wd.root / "build_config.json"
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text())
        names = set(BuildConfig.__dataclass_fields__)
        d = {k: v for k, v in d.items() if k in names}
        d["backend_options"] = tuple(
            sorted((str(k), str(v)) for k, v in (d.get("backend_options") or {}).items())
        )
        d["out"] = str(wd.root)
        return BuildConfig(**d)
    except (ValueError, TypeError, UsageError) as exc:
        raise UsageError(
            f"{path}: not a build config this version reads ({exc})",
            hint="re-run build-dataset, or give the stage's inputs as options",
        ) from exc


def stage_inputs(wd: WorkDir, name: str, fingerprint: str = "sha256") -> dict[str, str]:
    """What a stage run alone records as its inputs: the digests of its dependencies' outputs, as
    ``build-dataset`` records them (the same function over the same files)."""
    from lcvn_bench.builder.workdir import digest_outputs

    out = {}
    for dep in STAGES[name].deps:
        paths = STAGES[dep].outputs(wd)
        if dep != "demo" and all(p.exists() for p in paths):
            out[dep] = digest_outputs(paths, fingerprint)
    return out


def run_push(ctx: Context) -> dict[str, Any]:
    from lcvn_bench.dataset.push import PushConfig, push_dataset

    res = push_dataset(
        ctx.wd.dataset, PushConfig(repo_id=ctx.config.push_repo or "", private=ctx.config.push_private)
    )
    return {"items": res.files, "url": res.url, "method": res.method}


# ----------------------------------------------------------------------------------------------------


def _report_dict(rep: Any, out_path: Path, kind: str) -> dict[str, Any]:
    from lcvn_bench.tables import read_table

    d = (
        rep.to_dict()
        if hasattr(rep, "to_dict")
        else (asdict(rep) if hasattr(rep, "__dataclass_fields__") else {})
    )
    rows = read_table(out_path, kind).num_rows
    small = {
        k: v
        for k, v in d.items()
        if isinstance(v, (int, float, str, bool)) or (isinstance(v, list) and len(v) < 20)
    }
    return {**small, "items": rows}


def _cfg(*keys: str) -> Callable[[BuildConfig], dict[str, Any]]:
    return lambda c: {
        k: (getattr(c, k) if k != "backend_options" else c.public()["backend_options"]) for k in keys
    }


def _demo_key(c: BuildConfig) -> dict[str, Any]:
    key = _cfg("demo_seed", "demo_scale", "demo_max_duration_s")(c)
    if c.demo_routes != 1:  # absent by default, so builds made before the option stay up to date
        key["demo_routes"] = c.demo_routes
    return key


def _ingest_key(c: BuildConfig) -> dict[str, Any]:
    key: dict[str, Any] = {"raw": None if c.demo else str(Path(c.raw or "").resolve())}
    if c.ingest_config:  # by content: editing the robot's config re-ingests (absent: old stamps hold)
        from lcvn_bench.hashing import sha256_file

        key["config"] = sha256_file(c.ingest_config)
    return key


def _split_key(c: BuildConfig) -> dict[str, Any]:
    key = {"split_seed": c.split_seed, "fixed": _fixed_digest(c.fixed_splits)}
    if c.custom_pool != "unseen":
        key["custom_pool"] = c.custom_pool
    return key


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage(
            "demo",
            (),
            _demo_key,
            lambda w: [w.raw],
            run_demo,
            "demo world",
        ),
        Stage(
            "ingest",
            ("demo",),
            _ingest_key,
            lambda w: [w.trajectories],
            run_ingest,
            "ingest",
        ),
        Stage(
            "segment", ("ingest",), _cfg("segment_backend"), lambda w: [w.segments], run_segment, "segment"
        ),
        Stage(
            "landmarks",
            ("ingest",),
            _cfg("landmark_method"),
            lambda w: [w.landmarks],
            run_landmarks,
            "landmarks",
        ),
        Stage(
            "annotate",
            ("ingest", "segment", "landmarks"),
            _cfg("backend", "backend_options"),
            lambda w: [w.drafts],
            run_annotate,
            "annotate",
        ),
        Stage(
            "verify",
            ("annotate",),
            _cfg("verify", "verify_file"),
            lambda w: [w.verified],
            run_verify,
            "verify",
        ),
        Stage(
            "split",
            ("segment", "verify"),
            _split_key,
            lambda w: [w.splits],
            run_split,
            "split",
        ),
        Stage(
            "export",
            ("ingest", "segment", "verify", "split"),
            _cfg("require_verified", "publish_test_answers"),
            lambda w: [w.dataset, w.lcvn, w.private],
            run_export,
            "export",
        ),
        Stage("push", ("export",), _cfg("push_repo", "push_private"), lambda w: [], run_push, "push"),
    )
}


def _fixed_digest(path: str | None) -> str | None:
    """The fixed splits enter the split stage's key by content, so editing them redoes the split."""
    if path is None:
        return None
    from lcvn_bench.dataset.splits import read_manifests
    from lcvn_bench.hashing import sha256_json

    return sha256_json(sorted(read_manifests(path).items()))


def stage_names(config: BuildConfig) -> list[str]:
    names = list(STAGES)
    if not config.demo:
        names.remove("demo")
    if not config.push_repo:
        names.remove("push")
    return names


def check_config(config: BuildConfig) -> None:
    """Every check that can be made before the first stage runs, so a build never fails after
    minutes of work on an option it could have refused at once: backend names and their options
    (each error names its option), input paths, the review and push set-ups."""
    from lcvn_bench.annotate.backends.base import backend_names, check_backend

    if config.fingerprint not in ("sha256", "stat"):
        raise ConfigError(f"--fingerprint must be sha256 or stat (got {config.fingerprint!r})")
    vlm = [n for n in backend_names() if n != "template"]
    for option, value, own in (
        ("--segment-backend", config.segment_backend, "heuristic"),
        ("--landmarks", config.landmark_method, "color"),
    ):
        if value == own:
            continue
        if value not in vlm:
            looks_like_path = "/" in value or "." in value
            raise UsageError(
                f"{option} {value!r}: unknown method"
                + (" (it names the method, not a file)" if looks_like_path else ""),
                hint=f"use one of {', '.join([own, *vlm])}",
            )
        check_backend(value, config.options, option=option)
    check_backend(config.backend, config.options, option="--backend")
    if config.raw is not None:
        raw = Path(config.raw)
        if not raw.is_dir():
            what = (
                "is a file; expected the folder holding the raw recordings"
                if raw.exists()
                else "does not exist"
            )
            raise UsageError(f"--raw {raw}: {what}")
    if config.ingest_config is not None:
        from lcvn_bench.sources.bag_config import load_custom_config

        if not Path(config.ingest_config).is_file():
            raise UsageError(f"--config {config.ingest_config}: no such file")
        load_custom_config(Path(config.ingest_config))  # a bad key or value: refused before any stage
        if config.demo:
            raise UsageError("--config is for --raw recordings of another robot, not --demo")
    if config.fixed_splits is not None and not Path(config.fixed_splits).exists():
        raise UsageError(f"--fixed-splits {config.fixed_splits}: does not exist")
    if config.verify_file is not None and not Path(config.verify_file).is_file():
        raise UsageError(
            f"--reviews {config.verify_file}: no such file", hint="export the Label Studio project as JSON"
        )
    if config.verify == "labelstudio":
        from lcvn_bench.verify.config import LabelStudioConfig, frames_root_from_env

        LabelStudioConfig.from_env()
        if frames_root_from_env() is None:
            raise UsageError(
                "--verify labelstudio needs the server's local-files document root",
                hint="set LCVN_BENCH_LS_ROOT (see docs/building-the-dataset.md, Label Studio set-up)",
            )
    if config.push_repo:
        from lcvn_bench.dataset.push import PushConfig, resolve_token

        PushConfig(repo_id=config.push_repo, private=config.push_private)
        resolve_token()
    if config.executor == "ray":
        from lcvn_bench.optional import require

        require("ray", extra="scale", purpose="--executor ray")
