"""Seeded, leakage-free splits at the recording level.

Everything cut from one raw recording lands in one split (``recording_id`` is the leakage unit), but
the paper's split sizes count trajectories. So recordings are ordered by a seeded hash
(``hashing.seeded_unit``) and handed out greedily: each recording goes to the split whose trajectory
count is furthest below its quota at that point. The result depends only on the seed and the set of
(id, source, recording) triples, never on file order or worker count, and the achieved fractions are
within one recording's worth of the targets (reported as achieved vs target).

Seen sources (``records.SEEN_SOURCES``) fill train / val_seen / test 80/10/10; TartanDrive
(``UNSEEN_SOURCES``) fills val_unseen / test 50/50, which reproduces the paper's 28,813 / 3,602 /
1,500 / 5,101 from its 36,016 seen and 3,000 unseen trajectories.

The blind test split publishes segments **with gaps** (``blind_gaps``): the segments of a trajectory
are contiguous, so the private goal frame of one segment would be the public start frame of the
next. Of the test segments of one trajectory, in frame order, a segment is published only when at
least ``MIN_GAP_FRAMES`` unpublished frames separate it from the previous published one; the others
are gap segments, listed in ``05_splits/test_gaps.txt``, in no split and never exported. The report
counts the published test split and the gaps apart.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench.errors import ConfigError, StoreError, UsageError
from lcvn_bench.hashing import seeded_unit, sha256_json
from lcvn_bench.records import SEEN_SOURCES, SPLITS, UNSEEN_SOURCES
from lcvn_bench.tables import atomic_write_bytes


@dataclass(frozen=True)
class SplitConfig:
    seed: int = 0
    # (split, fraction) per pool; fractions of one pool sum to 1.
    seen_fractions: tuple[tuple[str, float], ...] = (("train", 0.8), ("val_seen", 0.1), ("test", 0.1))
    unseen_fractions: tuple[tuple[str, float], ...] = (("val_unseen", 0.5), ("test", 0.5))
    seen_sources: tuple[str, ...] = SEEN_SOURCES
    unseen_sources: tuple[str, ...] = UNSEEN_SOURCES
    # True: every evaluation split first gets one recording of each source, where recordings allow
    stratify: bool = True

    def __post_init__(self) -> None:
        for name, fr in (("seen", self.seen_fractions), ("unseen", self.unseen_fractions)):
            total = sum(f for _, f in fr)
            if abs(total - 1.0) > 1e-9 or any(f < 0 for _, f in fr):
                raise ConfigError(f"{name}_fractions must be non-negative and sum to 1 (got {fr})")
            unknown = [s for s, _ in fr if s not in SPLITS]
            if unknown:
                raise ConfigError(
                    f"unknown split name(s) {unknown} in {name}_fractions", hint=f"use {SPLITS}"
                )
        both = set(self.seen_sources) & set(self.unseen_sources)
        if both:
            raise ConfigError(f"source(s) {sorted(both)} are both seen and unseen")

    def digest(self) -> str:
        return sha256_json(asdict(self))


@dataclass(frozen=True, slots=True)  # slots: one per benchmark trajectory, held for the whole stage
class SplitItem:
    """One benchmark trajectory to assign: its id, source and the recording it was cut from."""

    id: str
    source: str
    recording_id: str


@dataclass
class SplitResult:
    assignment: dict[str, str]  # trajectory id -> split
    recording_split: dict[str, str]  # recording id -> split
    targets: dict[str, dict[str, float]] = field(default_factory=dict)  # pool -> split -> fraction
    fixed_recordings: int = 0  # recordings whose split came from a fixed (reused) assignment

    def ids(self, split: str) -> list[str]:
        return sorted(i for i, s in self.assignment.items() if s == split)


def _pool_of(source: str, config: SplitConfig) -> str:
    if source in config.seen_sources:
        return "seen"
    if source in config.unseen_sources:
        return "unseen"
    raise ConfigError(
        f"source '{source}' is in neither the seen nor the unseen sources",
        hint="`lcvn-bench split` and `build-dataset` place sources they do not know with "
        "--custom-split unseen|seen; in Python, add it to SplitConfig.seen_sources or unseen_sources",
    )


def assign_splits(
    items: Iterable[SplitItem],
    config: SplitConfig = SplitConfig(),
    fixed: Mapping[str, str] | None = None,
) -> SplitResult:
    """Assign every item to a split, whole recordings at a time.

    ``fixed`` (trajectory id -> split, e.g. from an imported release or an earlier build) pins the
    recordings it names; the remaining recordings fill the quotas around them.
    """
    by_rec: dict[str, list[SplitItem]] = defaultdict(list)
    seen_ids: set[str] = set()
    for it in items:
        if it.id in seen_ids:
            raise StoreError(f"trajectory id '{it.id}' appears twice in the split input")
        seen_ids.add(it.id)
        by_rec[it.recording_id].append(it)

    rec_source: dict[str, str] = {}
    for rec, its in by_rec.items():
        sources = {i.source for i in its}
        if len(sources) != 1:
            raise StoreError(f"recording '{rec}' holds trajectories of several sources {sorted(sources)}")
        rec_source[rec] = sources.pop()

    pools = {"seen": dict(config.seen_fractions), "unseen": dict(config.unseen_fractions)}
    counts: dict[str, Counter[str]] = {"seen": Counter(), "unseen": Counter()}
    done: Counter[str] = Counter()
    rec_split: dict[str, str] = {}

    fixed = dict(fixed or {})
    for rec, its in by_rec.items():
        pinned = {fixed[i.id] for i in its if i.id in fixed}
        if not pinned:
            continue
        if len(pinned) > 1:
            raise UsageError(
                f"the fixed splits put recording '{rec}' in several splits {sorted(pinned)}",
                hint="a recording must stay in one split; fix the split manifests",
            )
        split = pinned.pop()
        pool = _pool_of(rec_source[rec], config)
        if split not in pools[pool]:
            raise UsageError(
                f"the fixed splits put recording '{rec}' ({rec_source[rec]}) in '{split}', "
                f"which is not a split of the {pool} pool ({sorted(pools[pool])})"
            )
        rec_split[rec] = split
        counts[pool][split] += len(its)
        done[pool] += len(its)
    n_fixed = len(rec_split)

    # Stable order: by source (so each source is spread over the splits in proportion), then by the
    # seeded hash of the recording id (the random part), then by id (ties, practically never).
    free = [r for r in by_rec if r not in rec_split]
    free.sort(key=lambda r: (rec_source[r], seeded_unit(r, config.seed), r))
    if config.stratify:
        for rec in _stratify(free, by_rec, rec_source, rec_split, pools, counts, config):
            pool = _pool_of(rec_source[rec], config)
            counts[pool][rec_split[rec]] += len(by_rec[rec])
            done[pool] += len(by_rec[rec])
        free = [r for r in free if r not in rec_split]
    for rec in free:
        pool = _pool_of(rec_source[rec], config)
        n = len(by_rec[rec])
        after = done[pool] + n
        fr = pools[pool]
        # The split most below its quota once this recording is counted; ties by the config's order.
        best = max(fr, key=lambda s: (fr[s] * after - counts[pool][s], fr[s]))
        rec_split[rec] = best
        counts[pool][best] += n
        done[pool] = after

    assignment = {i.id: rec_split[rec] for rec, its in by_rec.items() for i in its}
    return SplitResult(assignment, rec_split, targets=pools, fixed_recordings=n_fixed)


def _stratify(
    free: list[str],
    by_rec: Mapping[str, list[SplitItem]],
    rec_source: Mapping[str, str],
    rec_split: dict[str, str],
    pools: Mapping[str, Mapping[str, float]],
    counts: Mapping[str, Counter[str]],
    config: SplitConfig,
) -> list[str]:
    """Give every evaluation split one recording of each source first, where the recordings allow.

    For each source and each evaluation split of its pool (every split but the pool's largest, which
    is training or the largest evaluation split), the smallest free recording of that source goes to
    the split when the source keeps at least one recording for the largest split and the split stays
    within its trajectory quota. The quota fill of the remaining recordings then runs as before.
    Returns the recordings placed here (``rec_split`` is updated).
    """
    pool_total: Counter[str] = Counter()
    for rec, its in by_rec.items():
        pool_total[_pool_of(rec_source[rec], config)] += len(its)
    placed: list[str] = []
    load: dict[str, Counter[str]] = {p: Counter(c) for p, c in counts.items()}
    by_source: dict[str, list[str]] = defaultdict(list)
    for rec in free:  # already in seeded order within a source
        by_source[rec_source[rec]].append(rec)
    for src in sorted(by_source, key=lambda x: (seeded_unit(f"source/{x}", config.seed), x)):  # no favourite
        pool = _pool_of(src, config)
        fr = pools[pool]
        largest = max(fr, key=lambda s: (fr[s], s))
        have = {rec_split[r] for r in by_rec if r in rec_split and rec_source[r] == src}
        recs = sorted(by_source[src], key=lambda r: len(by_rec[r]))  # stable: seeded order on ties
        for split in fr:
            if split == largest or split in have or fr[split] == 0 or len(recs) <= 1:
                continue
            quota = fr[split] * pool_total[pool]
            rec = recs[0]
            if load[pool][split] + len(by_rec[rec]) > quota:
                continue
            recs.pop(0)
            rec_split[rec] = split
            load[pool][split] += len(by_rec[rec])
            placed.append(rec)
    return placed


def source_warnings(report: Mapping[str, Any], config: SplitConfig) -> list[str]:
    """One line per (evaluation split, source of its pool) with no trajectory of that source."""
    out = []
    per_source = report["per_source"]
    for pool_sources, fractions in (
        (config.seen_sources, config.seen_fractions),
        (config.unseen_sources, config.unseen_fractions),
    ):
        present = [s for s in pool_sources if s in per_source]
        for split, f in fractions:
            if f == 0 or split == "train":
                continue
            missing = [s for s in present if not per_source[s].get(split)]
            if missing:
                out.append(
                    f"split {split} has no trajectory of source(s) {', '.join(missing)}: "
                    "too few recordings of them to stratify; its scores do not cover them"
                )
    for part, counts in (report.get("test_tracks") or {}).items():
        missing = [s for s, c in per_source.items() if c.get("test") and not counts.get(s)]
        if missing and counts:
            out.append(f"the {part} part of test has no trajectory of source(s) {', '.join(missing)}")
    return out


def check_splits(items: Iterable[SplitItem], assignment: Mapping[str, str], config: SplitConfig) -> None:
    """Raise if a recording spans two splits or a source is in a split outside its pool."""
    rec_split: dict[str, str] = {}
    allowed = {
        "seen": {s for s, _ in config.seen_fractions},
        "unseen": {s for s, _ in config.unseen_fractions},
    }
    for it in items:
        split = assignment.get(it.id)
        if split is None:
            raise StoreError(f"trajectory '{it.id}' has no split")
        prev = rec_split.setdefault(it.recording_id, split)
        if prev != split:
            raise StoreError(f"recording '{it.recording_id}' is in two splits ({prev}, {split}): leakage")
        if split not in allowed[_pool_of(it.source, config)]:
            raise StoreError(f"trajectory '{it.id}' of source {it.source} is in split '{split}'")


# ----------------------------------------------------------------------------------------------------
# Gaps in the blind test split

#: Unpublished frames between two published test segments of one trajectory (2 s at 4 Hz): more than
#: the frames a pause or a slow camera repeats, so no public start frame equals or nearly equals the
#: private goal frame of the segment before it (the export's leak check verifies the frames).
MIN_GAP_FRAMES = 8
GAPS_FILE = "test_gaps.txt"
BLIND_SPLIT = "test"


@dataclass(frozen=True, slots=True)
class SegmentSpan:
    """Where a segment lies in its parent trajectory (frames [start, stop))."""

    id: str
    traj_id: str
    start: int
    stop: int


def blind_gaps(
    spans: Iterable[SegmentSpan], assignment: Mapping[str, str], min_gap: int = MIN_GAP_FRAMES
) -> set[str]:
    """The test segments left unpublished so that published ones are ``min_gap`` frames apart.

    Per parent trajectory, in frame order, greedily: the first segment is published, and each next
    one when it starts at least ``min_gap`` frames after the last published one stops. Segments of
    one parent usually have similar lengths, so about every other one is published.
    """
    by_parent: dict[str, list[SegmentSpan]] = defaultdict(list)
    for sp in spans:
        if assignment.get(sp.id) == BLIND_SPLIT:
            by_parent[sp.traj_id].append(sp)
    gaps: set[str] = set()
    for segs in by_parent.values():
        last_stop: int | None = None
        for sp in sorted(segs, key=lambda x: (x.start, x.stop, x.id)):
            if last_stop is None or sp.start >= last_stop + min_gap:
                last_stop = sp.stop
            else:
                gaps.add(sp.id)
    return gaps


def write_gaps(gaps: Iterable[str], out_dir: str | Path) -> Path:
    p = Path(out_dir) / GAPS_FILE
    atomic_write_bytes(p, "".join(f"{i}\n" for i in sorted(gaps)).encode())
    return p


def read_gaps(splits_dir: str | Path) -> set[str]:
    """The gap segments of a split folder (empty for splits made before gaps existed)."""
    p = Path(splits_dir) / GAPS_FILE
    if not p.is_file():
        return set()
    return {ln.strip() for ln in p.read_text(encoding="utf-8").splitlines() if ln.strip()}


# ----------------------------------------------------------------------------------------------------
# Manifests on disk


def write_manifests(result: SplitResult, out_dir: str | Path) -> dict[str, Path]:
    """Write ``{split}.txt`` (sorted ids, one per line) for every split, empty splits included."""
    out = Path(out_dir)
    paths = {}
    for split in SPLITS:
        ids = result.ids(split)
        p = out / f"{split}.txt"
        atomic_write_bytes(p, ("".join(f"{i}\n" for i in ids)).encode())
        paths[split] = p
    return paths


def read_manifests(path: str | Path) -> dict[str, str]:
    """Fixed splits: trajectory id -> split, from a manifest folder (``{split}.txt``) or from a released
    LCVN folder root (``{split}/{trajectory_id}/``)."""
    root = Path(path)
    if not root.is_dir():
        raise UsageError(f"{root}: not a directory of split manifests or LCVN split folders")
    out: dict[str, str] = {}
    found = False
    for split in SPLITS:
        txt = root / f"{split}.txt"
        sub = root / split
        if txt.is_file():
            ids = [ln.strip() for ln in txt.read_text(encoding="utf-8").splitlines() if ln.strip()]
        elif sub.is_dir():
            ids = sorted(d.name for d in sub.iterdir() if d.is_dir())
        else:
            continue
        found = True
        for i in ids:
            if out.setdefault(i, split) != split:
                raise UsageError(f"{root}: trajectory '{i}' is listed in both '{out[i]}' and '{split}'")
    if not found:
        raise UsageError(
            f"{root}: no split manifests found",
            hint=f"expected {', '.join(s + '.txt' for s in SPLITS)} or LCVN split folders",
        )
    return out


# ----------------------------------------------------------------------------------------------------
# Report


def split_report(
    items: Iterable[SplitItem],
    result: SplitResult,
    config: SplitConfig,
    instruction_rows: Iterable[Mapping[str, Any]] = (),
    tracks: Mapping[str, str] | None = None,
    gaps: Iterable[SplitItem] = (),
) -> dict[str, Any]:
    """Counts per split, per (source, split) and per (split, style, status); achieved vs target;
    the blind test split's parts per source (``tracks``) and its gap segments per source (``gaps``,
    not in ``items``); warnings for missing sources."""
    items = list(items)
    gap_items = list(gaps)
    per_split: Counter[str] = Counter()
    per_source: dict[str, Counter[str]] = defaultdict(Counter)
    recs: dict[str, set[str]] = defaultdict(set)
    pool_tot: Counter[str] = Counter()
    pool_split: dict[str, Counter[str]] = defaultdict(Counter)
    for it in items:
        s = result.assignment[it.id]
        per_split[s] += 1
        per_source[it.source][s] += 1
        recs[s].add(it.recording_id)
        pool = _pool_of(it.source, config)
        pool_tot[pool] += 1
        pool_split[pool][s] += 1
    status: dict[str, dict[str, Counter[str]]] = defaultdict(lambda: defaultdict(Counter))
    for row in instruction_rows:
        sp = result.assignment.get(str(row["segment_id"]))
        if sp is not None:
            status[sp][str(row["style"])][str(row["status"])] += 1
    pools = {}
    for pool, fr in result.targets.items():
        tot = pool_tot[pool]
        pools[pool] = {
            "trajectories": tot,
            "splits": {
                s: {
                    "target_fraction": f,
                    "target": round(f * tot, 1),
                    "achieved": pool_split[pool][s],
                    "achieved_fraction": round(pool_split[pool][s] / tot, 4) if tot else 0.0,
                }
                for s, f in fr.items()
            },
        }
    test_tracks: dict[str, Counter[str]] = defaultdict(Counter)
    for it in items:
        if tracks and it.id in tracks:
            test_tracks[tracks[it.id]][it.source] += 1
    report: dict[str, Any] = {
        "config": asdict(config),
        "trajectories": len(items),
        "recordings": len({i.recording_id for i in items}),
        "fixed_recordings": result.fixed_recordings,
        "per_split": {s: per_split[s] for s in SPLITS},
        "recordings_per_split": {s: len(recs[s]) for s in SPLITS},
        "per_source": {src: {s: c[s] for s in SPLITS} for src, c in sorted(per_source.items())},
        "pools": pools,
        "instruction_status": {
            s: {st: dict(sorted(c.items())) for st, c in sorted(status[s].items())}
            for s in SPLITS
            if s in status
        },
        "test_tracks": {t: dict(sorted(c.items())) for t, c in sorted(test_tracks.items())},
        "test_gaps": {
            "segments": len(gap_items),
            "min_gap_frames": MIN_GAP_FRAMES,
            "per_source": dict(sorted(Counter(i.source for i in gap_items).items())),
        },
    }
    report["warnings"] = source_warnings(report, config)
    return report


def render_report(report: Mapping[str, Any]) -> str:
    """The split report as Markdown tables (what ``05_splits/report.md`` holds)."""
    lines = [
        f"# Splits (seed {report['config']['seed']})",
        "",
        f"{report['trajectories']} trajectories from {report['recordings']} recordings"
        + (
            f"; {report['fixed_recordings']} recordings pinned by fixed splits"
            if report["fixed_recordings"]
            else ""
        ),
        "",
        "| source | " + " | ".join(SPLITS) + " | total |",
        "|---|" + "---:|" * (len(SPLITS) + 1),
    ]
    for src, c in report["per_source"].items():
        lines.append(f"| {src} | " + " | ".join(str(c[s]) for s in SPLITS) + f" | {sum(c.values())} |")
    ps = report["per_split"]
    lines.append("| **all** | " + " | ".join(f"**{ps[s]}**" for s in SPLITS) + f" | **{sum(ps.values())}** |")
    lines.append(
        "| recordings | " + " | ".join(str(report["recordings_per_split"][s]) for s in SPLITS) + " | |"
    )
    lines += [
        "",
        "| pool | split | target fraction | target | achieved | achieved fraction |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for pool, p in report["pools"].items():
        for s, v in p["splits"].items():
            lines.append(
                f"| {pool} | {s} | {v['target_fraction']:.3f} | {v['target']} | {v['achieved']} | "
                f"{v['achieved_fraction']:.4f} |"
            )
    if report.get("test_tracks"):
        lines += ["", "Blind test split (lcvn-v2): trajectories per part and source", ""]
        lines += [
            "| part | " + " | ".join(report["per_source"]) + " |",
            "|---|" + "---:|" * len(report["per_source"]),
        ]
        for part, c in report["test_tracks"].items():
            lines.append(f"| {part} | " + " | ".join(str(c.get(s, 0)) for s in report["per_source"]) + " |")
    gaps = report.get("test_gaps") or {}
    if gaps.get("segments"):
        lines += [
            "",
            f"Blind test split: {gaps['segments']} gap segment(s) left unpublished (in no split), so that "
            f"published test segments of one trajectory are at least {gaps['min_gap_frames']} frames apart: "
            + ", ".join(f"{s} {n}" for s, n in gaps["per_source"].items()),
        ]
    if report.get("warnings"):
        lines += ["", "**Warnings**", ""] + [f"- {w}" for w in report["warnings"]]
    if report["instruction_status"]:
        lines += [
            "",
            "| split | style | " + " | ".join(("draft", "failed", "accepted", "edited", "rejected")) + " |",
        ]
        lines.append("|---|---|" + "---:|" * 5)
        for s, styles in report["instruction_status"].items():
            for style, c in styles.items():
                lines.append(
                    f"| {s} | {style} | "
                    + " | ".join(
                        str(c.get(k, 0)) for k in ("draft", "failed", "accepted", "edited", "rejected")
                    )
                    + " |"
                )
    return "\n".join(lines) + "\n"


def write_report(report: Mapping[str, Any], out_dir: str | Path) -> None:
    out = Path(out_dir)
    atomic_write_bytes(out / "report.json", (json.dumps(report, indent=2, sort_keys=True) + "\n").encode())
    atomic_write_bytes(out / "report.md", render_report(report).encode())


# ----------------------------------------------------------------------------------------------------
# The split stage of a build


def items_from_segments(segments_path: str | Path) -> list[SplitItem]:
    """Split items from a SEGMENTS table (one benchmark trajectory per segment)."""
    return [it for it, _ in _segments(segments_path)]


def _segments(segments_path: str | Path) -> list[tuple[SplitItem, SegmentSpan]]:
    from lcvn_bench.tables import read_table

    cols = ["segment_id", "traj_id", "source", "recording_id", "start", "stop"]
    t = read_table(segments_path, "segments", columns=cols)
    return [
        (
            SplitItem(r["segment_id"], r["source"], r["recording_id"]),
            SegmentSpan(r["segment_id"], r["traj_id"], int(r["start"]), int(r["stop"])),
        )
        for r in t.to_pylist()
    ]


def split_stage(
    segments_path: str | Path,
    out_dir: str | Path,
    *,
    config: SplitConfig = SplitConfig(),
    instructions_path: str | Path | None = None,
    fixed_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Assign the segments of a build to splits and write manifests + report into ``out_dir``.

    The blind test split loses its gap segments (``blind_gaps``): they are written to
    ``test_gaps.txt`` and are in no split manifest."""
    from lcvn_bench.tables import read_table

    segs = _segments(segments_path)
    items = [it for it, _ in segs]
    fixed = read_manifests(fixed_dir) if fixed_dir else None
    result = assign_splits(items, config, fixed)
    check_splits(items, result.assignment, config)
    gaps = blind_gaps((sp for _, sp in segs), result.assignment)
    for g in gaps:
        del result.assignment[g]
    published = [it for it in items if it.id not in gaps]
    rows: Iterable[dict[str, Any]] = ()
    if instructions_path is not None:
        table = read_table(instructions_path, "instructions", columns=["segment_id", "style", "status"])
        # counted a batch at a time: a dict per row of the whole table held ~1.4 KB per segment
        rows = (r for b in table.to_batches(max_chunksize=4096) for r in b.to_pylist())
    from lcvn_bench.dataset.blind import assign_tracks, write_tracks

    tracks = assign_tracks(published, result.assignment, config.seed)
    report = split_report(published, result, config, rows, tracks, gaps=[it for it in items if it.id in gaps])
    write_manifests(result, out_dir)
    write_gaps(gaps, out_dir)
    write_tracks(tracks, out_dir)
    write_report(report, out_dir)
    return report
