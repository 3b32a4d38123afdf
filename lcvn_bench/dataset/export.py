"""Export a build: Parquet shards + dataset card (06_dataset), LCVN folders (06_lcvn), and the test
ground truth kept private (06_private).

Every output folder is written into a staging folder next to it and swapped in at the end, so a
killed export leaves the previous export (or nothing), never a mix; the staging folder of a killed
run is removed by the next one.
"""

from __future__ import annotations

import importlib
import json
import shutil
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench import __version__
from lcvn_bench.dataset import blind
from lcvn_bench.dataset.card import display_name, render_card, synthetic_folder_note
from lcvn_bench.dataset.inputs import ExportRow, ParentStore, iter_rows
from lcvn_bench.dataset.leakcheck import (
    PrivateFacts,
    ThumbStore,
    check_release,
    frame_keys,
    publishable,
    refuse_leaks,
)
from lcvn_bench.dataset.rows import rows_to_table, to_dataset_row
from lcvn_bench.dataset.splits import GAPS_FILE, read_gaps, read_manifests
from lcvn_bench.errors import ConfigError, StoreError, UsageError
from lcvn_bench.hashing import sha256_file
from lcvn_bench.progress import track
from lcvn_bench.records import SPLITS, STYLES, VERIFIED_STATUSES
from lcvn_bench.streams.frame_check import check_frames
from lcvn_bench.tables import GroupedRows, TableWriter, atomic_write_bytes, provenance, read_table

#: Statuses whose text is published by default (a rejected or failed text is never published).
PUBLISHABLE: frozenset[str] = frozenset({"draft", "accepted", "edited"})


@dataclass(frozen=True)
class ExportConfig:
    publish_test_answers: bool = False  # True: the test split keeps frames + poses (no leaderboard)
    require_verified: bool = False  # True: only accepted/edited instructions are published
    shard_max_bytes: int = 256 << 20  # frame bytes per Parquet shard (before compression)
    lcvn_folders: bool = True  # also write 06_lcvn through lcvn_bench.lcvn_folder
    primary_style: str = "concise"  # the LCVN folder's single-string `instruction`
    pretty_name: str = "LCVN (lcvn-bench build)"
    synthetic: bool = False  # built from the demo world: the card and manifests say "synthetic demo data"

    @property
    def dataset_name(self) -> str:
        """The name the card and every manifest of this export record."""
        return display_name(self.pretty_name, self.synthetic)

    def __post_init__(self) -> None:
        if self.primary_style not in STYLES:
            raise ConfigError(f"primary_style must be one of {STYLES} (got {self.primary_style!r})")
        if self.shard_max_bytes < 1:
            raise ConfigError("shard_max_bytes must be positive")


@dataclass
class ExportReport:
    dataset_dir: str
    lcvn_dir: str | None
    private_dir: str | None
    splits: dict[str, dict[str, Any]] = field(default_factory=dict)
    # per style and status: every instruction of the exported splits (rejected and failed included,
    # whose texts are never published), and the published ones alone
    instruction_status: dict[str, dict[str, int]] = field(default_factory=dict)
    published_status: dict[str, dict[str, int]] = field(default_factory=dict)
    dropped: list[dict[str, str]] = field(default_factory=list)  # {id, split, reason}
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _BySegment(Mapping[str, Any]):
    """segment id -> a value made from that segment's rows of an Arrow table (``GroupedRows``):
    a dict per row held ~3 KB (segments) or ~2.5 KB (instructions), which made the export's memory
    grow with the build."""

    def __init__(self, rows: GroupedRows) -> None:
        self._rows = rows

    def _value(self, rows: list[dict[str, Any]]) -> Any:
        raise NotImplementedError

    def __getitem__(self, sid: str) -> Any:
        rows = self._rows.get(sid)
        if rows is None:
            raise KeyError(sid)
        return self._value(rows)

    def __contains__(self, sid: object) -> bool:
        return sid in self._rows

    def __iter__(self) -> Iterator[str]:
        return iter(self._rows.keys())

    def __len__(self) -> int:
        return len(self._rows)


class _Segments(_BySegment):
    """segment id -> segment row (``inputs.load_segments``)."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(GroupedRows(read_table(path, "segments"), "segment_id"))

    def _value(self, rows: list[dict[str, Any]]) -> dict[str, Any]:
        return dict(rows[-1])  # a repeated id: the last row, as load_segments keeps it


class _Instructions(_BySegment):
    """segment id -> style -> instruction row (``inputs.load_instructions``), checked the same
    way: an unknown style refuses."""

    def __init__(self, path: str | Path) -> None:
        import pyarrow as pa
        import pyarrow.compute as pc

        cols = ["segment_id", "style", "text", "status", "producer", "qa_flags"]
        table = read_table(path, "instructions", columns=cols)
        known = pc.fill_null(pc.is_in(table.column("style"), value_set=pa.array(STYLES)), False)
        if not pc.all(known).as_py():
            first = table.slice(int(pc.index(known, False).as_py()), 1).to_pylist()[0]
            raise StoreError(
                f"{path}: instruction of segment '{first['segment_id']}' has unknown style '{first['style']}'"
            )
        super().__init__(GroupedRows(table, "segment_id"))

    def _value(self, rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
        return {r["style"]: r for r in rows}


def _filter_instructions(row: ExportRow, allowed: frozenset[str]) -> ExportRow:
    """Keep the texts whose status is publishable; statuses stay, so a withheld text is visible."""
    t = row.traj
    t.instructions = {
        s: txt for s, txt in t.instructions.items() if t.instruction_status.get(s) in allowed and txt.strip()
    }
    return row


def _fresh(path: Path) -> Path:
    stage = path.with_name(f".{path.name}.staging")
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    return stage


def _swap_in(stage: Path, final: Path) -> None:
    old = final.with_name(f".{final.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        final.rename(old)
    stage.rename(final)
    if old.exists():
        shutil.rmtree(old)


class _ShardWriter:
    """Streams rows of one split into shards of about ``max_bytes`` frame bytes each, a row group
    (``ROW_GROUP`` rows) at a time: memory holds one row group, whatever the size of the split."""

    ROW_GROUP = 16

    def __init__(self, out_dir: Path, split: str, max_bytes: int, meta: dict[str, Any]) -> None:
        self.out_dir, self.split, self.max_bytes, self.meta = out_dir, split, max_bytes, meta
        self.buf: list[dict[str, Any]] = []
        self.part_bytes = 0
        self.parts: list[Path] = []
        self._open: TableWriter | None = None

    def add(self, row: dict[str, Any]) -> None:
        self.buf.append(row)
        self.part_bytes += sum(len(f["bytes"]) for f in row["frames"])
        if len(self.buf) >= self.ROW_GROUP or self.part_bytes >= self.max_bytes:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as a row group; close the shard once it holds ``max_bytes``."""
        if self.buf:
            if self._open is None:
                p = self.out_dir / f".{self.split}-{len(self.parts):05d}.part"
                self._open = TableWriter(p, "dataset", self.meta)
                self.parts.append(p)
            self._open.write(rows_to_table(self.buf))
            self.buf = []
        if self._open is not None and self.part_bytes >= self.max_bytes:
            self._open.close()
            self._open, self.part_bytes = None, 0

    def finish(self) -> list[Path]:
        self.flush()
        if self._open is not None:
            self._open.close()
            self._open = None
        n = len(self.parts)
        final = []
        for i, p in enumerate(self.parts):
            # Named by content: a reader that caches on file names (``datasets`` keys its cache on the
            # card's data_files) never mistakes another export's shard for this one.
            q = self.out_dir / f"{self.split}-{i:05d}-of-{n:05d}-{sha256_file(p)[:16]}.parquet"
            p.rename(q)
            final.append(q)
        return final


def export_dataset(
    store_dir: str | Path,
    segments_path: str | Path,
    instructions_path: str | Path | None,
    splits_dir: str | Path,
    dataset_dir: str | Path,
    *,
    lcvn_dir: str | Path | None = None,
    private_dir: str | Path | None = None,
    config: ExportConfig = ExportConfig(),
    build_info: Mapping[str, Any] | None = None,
) -> ExportReport:
    """Write the dataset of a build. ``build_info`` (build config, input hashes, split seed) goes into
    the card's provenance."""
    assignment = read_manifests(splits_dir)
    tracks = blind.read_tracks(splits_dir)  # the two parts of the blind test split
    gaps = read_gaps(splits_dir)  # test segments left out between published ones
    segments = _Segments(segments_path)
    instructions = _Instructions(instructions_path) if instructions_path is not None else {}
    parents = ParentStore(store_dir)
    missing = sorted(set(segments) - set(assignment) - gaps)
    if missing:
        raise UsageError(
            f"{splits_dir}: {len(missing)} segment(s) have no split (e.g. '{missing[0]}')",
            hint="re-run the split stage after segmentation",
        )
    allowed = VERIFIED_STATUSES if config.require_verified else PUBLISHABLE
    info = dict(build_info or {})
    meta = provenance("export", config, {k: str(v) for k, v in info.get("inputs", {}).items()})

    dataset_dir = Path(dataset_dir)
    ds_stage = _fresh(dataset_dir)
    (ds_stage / "data").mkdir()
    priv_stage = _fresh(Path(private_dir)) if private_dir else None
    report = ExportReport(
        str(dataset_dir), str(lcvn_dir) if lcvn_dir else None, str(private_dir) if private_dir else None
    )
    status_counts: dict[str, Counter[str]] = {s: Counter() for s in STYLES}
    published_counts: dict[str, Counter[str]] = {s: Counter() for s in STYLES}
    kept_by_split: dict[str, list[str]] = {}  # segment ids
    sources: set[str] = set()
    # A withheld test split is published under opaque ids, in their order, and leak-checked.
    withheld = not config.publish_test_answers
    pub_ids = _public_test_ids(assignment, segments, parents) if withheld else {}
    _, k_max = blind._blind_config()
    # test thumbnails, on disk beside the output: computed once for the revisit check and the leak check
    thumbs = ThumbStore(dataset_dir.parent)
    facts = PrivateFacts(k_max, thumbs=thumbs)
    pub_tracks = {pub_ids.get(i, i): t for i, t in tracks.items()}

    revisits = _withhold_revisits(
        assignment, segments, parents, instructions, pub_ids, pub_tracks, k_max, thumbs
    )
    if revisits:
        withheld_ids = sorted((pub_ids[i], r) for i, r in revisits.items())  # public order: says nothing
        report.dropped += [{"id": p, "split": "test", "reason": r} for p, r in withheld_ids]
        report.notes.append(
            f"test: {len(revisits)} segment(s) withheld: each would publish a view or pose another test "
            "segment keeps private (a place its recording comes back to)"
        )

    for split in SPLITS:
        ids = sorted(
            (i for i, s in assignment.items() if s == split and i not in revisits),
            key=lambda i: (pub_ids.get(i, i), i),
        )
        with_answers = split != "test" or config.publish_test_answers
        writer = _ShardWriter(ds_stage / "data", split, config.shard_max_bytes, meta)
        private = (
            _ShardWriter(priv_stage, f"{split}-full", config.shard_max_bytes, meta)
            if (priv_stage is not None and not with_answers)
            else None
        )
        kept: list[str] = []
        n_frames = 0
        rows = iter_rows(ids, split, segments, parents, instructions)
        for row in track(rows, total=len(ids), label=f"export {split}"):
            row = _filter_instructions(row, allowed)
            segment_id = row.traj.id
            row.traj.id = pub_ids.get(segment_id, segment_id)
            for s, st in row.traj.instruction_status.items():  # every decision, published or not
                status_counts[s][st] += 1
            parent = parents.get(row.traj.parent_traj_id)  # frames at their declared size, or refuse
            check_frames(row.traj.frames_jpeg, parent.width, parent.height, where=f"export: {row.traj.id}")
            if not row.traj.instructions:
                why = "no verified instruction" if config.require_verified else "no publishable instruction"
                st = ",".join(f"{k}={v}" for k, v in sorted(row.traj.instruction_status.items())) or "none"
                report.dropped.append({"id": row.traj.id, "split": split, "reason": f"{why} ({st})"})
                continue
            for s in row.traj.instructions:
                published_counts[s][row.traj.instruction_status[s]] += 1
            public = blind.public_row(row, split, with_answers, pub_tracks)
            writer.add(public)
            if not with_answers:
                facts.add(row.traj, segment_id, blind.track_of(pub_tracks, split, row.traj.id))
            if private is not None:
                private.add(to_dataset_row(row, with_answers=True))
            kept.append(segment_id)
            sources.add(row.traj.source)
            n_frames += len(public["frames"])  # published frames: a withheld split's T stays private
        shards = writer.finish()
        if private is not None:
            private.finish()
        kept_by_split[split] = kept
        report.splits[split] = {
            "rows": len(kept),
            "frames": n_frames,
            "shards": len(shards),
            "files": [f"data/{f.name}" for f in shards],
            "with_answers": with_answers,
        }

    if sum(v["rows"] for v in report.splits.values()) == 0:
        shutil.rmtree(ds_stage)
        if priv_stage is not None:
            shutil.rmtree(priv_stage)
        first = (
            report.dropped[0] if report.dropped else {"id": "-", "reason": "no trajectories in the splits"}
        )
        if config.require_verified:
            raise UsageError(
                f"export: none of the {len(report.dropped)} trajectories has a human-verified instruction "
                f"(e.g. {first['id']}: {first['reason']})",
                hint="nothing is human-verified yet: review the drafts first "
                "(--verify labelstudio, or --verify import --reviews FILE)",
            )
        raise UsageError(
            f"export: no trajectory has a publishable instruction (e.g. {first['id']}: {first['reason']})",
            hint="re-run annotate; rejected and failed texts are never published",
        )

    from lcvn_bench.builder.workdir import kill_hook

    kill_hook("export", "mid")  # test hook: shards staged, nothing swapped in yet
    report.instruction_status = {s: dict(sorted(c.items())) for s, c in status_counts.items()}
    if gaps:
        report.notes.append(
            f"test: {len(gaps)} gap segment(s) between published test segments left unpublished "
            f"(05_splits/{GAPS_FILE})"
        )
    report.published_status = {s: dict(sorted(c.items())) for s, c in published_counts.items()}
    card_info = {
        **report.to_dict(),
        # the folders by name only: this file ships with the dataset, and the same data built in two
        # places must give the same bytes (and no local path reaches the Hub)
        **{k: Path(v).name for k, v in report.to_dict().items() if k.endswith("_dir") and v},
        "package_version": __version__,
        "pretty_name": config.dataset_name,
        "synthetic": config.synthetic,
        "require_verified": config.require_verified,
        "test_with_answers": config.publish_test_answers,
        "split_seed": info.get("split_seed", "?"),
        "sources": sorted(sources),
        "provenance": {"lcvn_bench_version": __version__, "export_config": asdict(config), **info},
    }
    atomic_write_bytes(ds_stage / "README.md", render_card(card_info).encode())
    atomic_write_bytes(
        ds_stage / "export_report.json",
        (json.dumps(card_info, indent=2, sort_keys=True, default=str) + "\n").encode(),
    )

    kept_public = {s: [pub_ids.get(i, i) for i in ids] for s, ids in kept_by_split.items()}
    if not report.splits["test"]["with_answers"] and tracks:
        blind.write_public_tracks(ds_stage, pub_tracks, kept_public["test"])
    if priv_stage is not None:
        report.notes += _write_private_manifests(
            priv_stage, report, config, blind.manifest_tracks(pub_tracks, kept_public)
        )
        if pub_ids:
            blind.write_public_ids({i: pub_ids[i] for i in kept_by_split["test"]}, priv_stage)
    lcvn_stage = None
    if lcvn_dir is not None and config.lcvn_folders:
        answers = {s: v["with_answers"] for s, v in report.splits.items()}
        notes, lcvn_stage = _write_lcvn(
            Path(lcvn_dir), kept_by_split, answers, config, segments, parents, instructions, allowed, pub_ids
        )
        report.notes += notes

    leaks = check_release(ds_stage, lcvn_stage, facts)
    thumbs.close()
    if leaks:
        for stage in (ds_stage, priv_stage, lcvn_stage):
            if stage is not None:
                shutil.rmtree(stage, ignore_errors=True)
        refuse_leaks(leaks)
    _swap_in(ds_stage, dataset_dir)
    if lcvn_stage is not None and lcvn_dir is not None:
        _swap_in(lcvn_stage, Path(lcvn_dir))
    if priv_stage is not None and private_dir is not None:
        _swap_in(priv_stage, Path(private_dir))
    return report


def _withhold_revisits(
    assignment: Mapping[str, str],
    segments: Mapping[str, Any],
    parents: ParentStore,
    instructions: Mapping[str, Any],
    pub_ids: Mapping[str, str],
    pub_tracks: Mapping[str, str],
    k_max: int,
    thumbs: ThumbStore,
) -> dict[str, str]:
    """Segment id -> reason of the withheld test segments that cannot be published beside the others
    (``leakcheck.publishable``, by public id: the reasons go into the public export report; none
    when the test answers are published)."""
    if not pub_ids:
        return {}

    def keys(sid: str) -> np.ndarray:
        seg = segments[sid]
        frames = parents.get(seg["traj_id"]).frames_jpeg[int(seg["start"]) : int(seg["stop"])]
        return np.fromiter(frame_keys(frames), np.uint64, len(frames))

    # the test frames the other splits publish too (a recording duplicated into another split shows
    # a test trajectory's private frames there). Only keys of test frames are kept, in one sorted
    # array: ``publishable`` intersects this set with test frames.
    test_ids = sorted(i for i, s in assignment.items() if s == "test" and i in segments)
    test_frames = np.unique(np.concatenate([keys(sid) for sid in test_ids] or [np.zeros(0, np.uint64)]))
    elsewhere: set[int] = set()
    for sid, split in assignment.items():
        if split != "test" and sid in segments and len(test_frames):
            k = keys(sid)
            at = np.minimum(np.searchsorted(test_frames, k), len(test_frames) - 1)
            elsewhere.update(k[test_frames[at] == k].tolist())
    del test_frames
    ids = sorted((i for i, s in assignment.items() if s == "test"), key=lambda i: (pub_ids[i], i))
    rows = iter_rows(ids, "test", segments, parents, instructions)
    cands = (
        (pub_ids[r.traj.id], r.traj, blind.track_of(pub_tracks, "test", pub_ids[r.traj.id]))
        for r in track(rows, total=len(ids), label="export test: revisits")
    )
    segment_of = {p: i for i, p in pub_ids.items()}
    return {segment_of[p]: why for p, why in publishable(cands, k_max, elsewhere, thumbs).items()}


def _public_test_ids(
    assignment: Mapping[str, str], segments: Mapping[str, Any], parents: ParentStore
) -> dict[str, str]:
    """Segment id -> public id of the test split (``blind.public_ids``, keyed by its private poses)."""
    out = []
    for sid in sorted(i for i, s in assignment.items() if s == "test"):
        seg = segments[sid]
        parent = parents.get(seg["traj_id"])
        a, b = int(seg["start"]), int(seg["stop"])
        out.append((sid, parent.source, parent.xy_m[a:b], parent.yaw_rad[a:b]))
    return blind.public_ids(out)


def _rows_of(parquet_files: list[Path]) -> Iterator[ExportRow]:
    import pyarrow.parquet as pq

    from lcvn_bench.dataset.rows import from_dataset_row

    for f in parquet_files:
        for batch in pq.ParquetFile(f).iter_batches(batch_size=16):
            for r in batch.to_pylist():
                yield from_dataset_row(r)


def _write_private_manifests(
    priv: Path, report: ExportReport, config: ExportConfig, tracks: Mapping[str, str]
) -> list[str]:
    """Scorer manifests of the withheld splits, from the full private copies."""
    notes = []
    try:
        from lcvn_bench.scoring.manifest import build_manifest, write_manifest
    except ImportError:
        return [
            "06_private: scorer (lcvn_bench.scoring.manifest) not available; "
            "only the full Parquet copy written"
        ]
    for split, v in report.splits.items():
        if v["with_answers"] or v["rows"] == 0:
            continue
        files = sorted(priv.glob(f"{split}-full-*-of-*.parquet"))
        # Two passes over the private shards (poses, then frames) instead of holding every frame.
        manifest = build_manifest(
            (r.traj for r in _rows_of(files)),
            split,
            dataset=config.dataset_name,
            synthetic=config.synthetic,
            tracks=tracks,
            keep_frames=False,
        )
        scored = manifest["trajectories"]
        frames = ((r.traj.id, r.traj.frames_jpeg) for r in _rows_of(files) if r.traj.id in scored)
        write_manifest(manifest, priv / f"{split}_manifest.json", frames=frames)
        notes.append(f"{split}_manifest.json (private folder): ground truth of the withheld {split} split")
    return notes


def _lcvn_writer() -> Any:
    """The LCVN folder writer module (``write_split``), or None when it is not installed."""
    for name in ("lcvn_bench.lcvnfmt.write", "lcvn_bench.lcvn_folder"):
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    return None


def _write_lcvn(
    root: Path,
    kept_by_split: Mapping[str, list[str]],
    with_answers: Mapping[str, bool],
    config: ExportConfig,
    segments: Mapping[str, Any],
    parents: ParentStore,
    instructions: Mapping[str, Any],
    allowed: frozenset[str],
    pub_ids: Mapping[str, str],
) -> tuple[list[str], Path | None]:
    """The LCVN folders, staged (the caller swaps them in); ``pub_ids`` renames the test split's."""
    writer = _lcvn_writer()
    if writer is None:
        return ["06_lcvn: LCVN folder writer not available; folders not written"], None
    stage = _fresh(root)
    notes = []
    for split, ids in kept_by_split.items():
        if not ids:
            continue
        rows = iter_rows(ids, split, segments, parents, instructions)
        trajs = (_renamed(_filter_instructions(r, allowed).traj, pub_ids) for r in rows)
        if not with_answers[split]:
            trajs = (blind.public_trajectory(t) for t in trajs)
        rep = writer.write_split(stage, split, trajs, primary_style=config.primary_style)
        if getattr(rep, "fallbacks", None):
            notes.append(
                f"06_lcvn/{split}: {len(rep.fallbacks)} folder(s) use another style as `instruction`"
            )
    if config.synthetic:
        # the folder tree says what it is too (the manifest of an LCVN tree reads this front matter)
        atomic_write_bytes(stage / "README.md", synthetic_folder_note(config.dataset_name).encode())
    return notes, stage


def _renamed(t: Any, pub_ids: Mapping[str, str]) -> Any:
    t.id = pub_ids.get(t.id, t.id)
    return t
