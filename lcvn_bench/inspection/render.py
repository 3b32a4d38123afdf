"""Text tables for ``inspect`` (the default output; ``--json`` prints the records instead)."""

from __future__ import annotations

import os
from collections import Counter

from lcvn_bench.inspection.model import InspectResult, RecordingInfo, TreeInfo, utc_iso
from lcvn_bench.sources.specs import (
    TRAJ_PICKLE,
)


def _human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if size < 1024 or unit == "TiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n} B"


def _table(header: list[str], rows: list[list[str]], right: set[int] = frozenset()) -> list[str]:  # type: ignore[assignment]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(r: list[str]) -> str:
        cells = [
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    return [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]


def render_recording(info: RecordingInfo) -> str:
    out = [
        f"path:        {info.path}",
        f"format:      {info.format}",
        f"size:        {_human_size(info.size_bytes)} ({info.size_bytes} bytes)",
    ]
    if info.kind.startswith("ros"):
        idx = {True: ", indexed", False: ", not indexed (no summary section)", None: ""}[info.indexed]
        chunks = f", {info.chunks} chunks" if info.chunks is not None else ""
        out.append(f"storage:     compression {info.compression}{idx}{chunks}")
        dur = f"{info.duration_s:.3f} s" if info.duration_s is not None else "- (no messages)"
        start = "-" if info.start_ns is None else info.start_ns
        end = "-" if info.end_ns is None else info.end_ns
        out += [
            f"duration:    {dur}",
            f"start:       {utc_iso(info.start_ns)} ({start} ns)",
            f"end:         {utc_iso(info.end_ns)} ({end} ns)",
            f"messages:    {info.message_count}",
        ]
    elif info.kind == "hdf5":
        out.append(f"storage:     compression {info.compression}")
        out.append(
            f"rows:        {info.message_count} (no timestamps; ~{info.duration_s or 0:.1f} s at 4 Hz)"
        )
    else:
        out.append(f"frames:      {info.frames} (no timestamps; ~{info.duration_s or 0:.1f} s at 4 Hz)")
    verdict = info.layout or "none"
    out.append(f"layout:      {verdict} ({info.layout_reason})")
    if info.topics:
        rows = [
            [
                t.name,
                t.msgtype,
                str(t.count),
                f"{t.rate_hz:.2f}" if t.rate_hz else "-",
                f"{t.median_rate_hz:.2f}" if t.median_rate_hz else "-",
                f"{t.max_gap_s:.3f}" if t.max_gap_s is not None else "-",
            ]
            for t in info.topics
        ]
        out += ["topics:"] + [
            "  " + ln
            for ln in _table(
                ["topic", "type", "msgs", "Hz", "median Hz", "max gap s"], rows, right={2, 3, 4, 5}
            )
        ]
    if info.datasets:
        rows = [
            [d.name, d.dtype, "x".join(map(str, d.shape)) or "scalar", d.compression or "-"]
            for d in info.datasets
        ]
        out += ["datasets:"] + [
            "  " + ln for ln in _table(["dataset", "dtype", "shape", "compression"], rows)
        ]
    if info.pickle_keys:
        out += [f"{TRAJ_PICKLE}:"] + [f"  {k}: {v}" for k, v in info.pickle_keys.items()]
    out += [f"  ok:      {c}" for c in info.checks]
    out += [f"  problem: {p}" for p in info.problems]
    return "\n".join(out)


def render_tree(tree: TreeInfo, limit: int = 10) -> str:
    out = [f"root: {tree.path}", ""]
    rows = []
    for source, t in sorted(tree.per_source.items()):
        rows.append(
            [
                source,
                str(t.recordings),
                str(t.unreadable),
                str(t.messages),
                f"{t.duration_s:.1f}",
                _human_size(t.size_bytes),
            ]
        )
    if rows:
        out += _table(
            ["source", "recordings", "unreadable", "msgs/rows", "duration s", "size"],
            rows,
            right={1, 2, 3, 4, 5},
        )
    else:
        out.append("no recordings of a known source layout found")
    by_source: dict[str, list[RecordingInfo]] = {}
    for r in tree.recordings:
        by_source.setdefault(r.layout or "no source layout", []).append(r)
    for source, recs in sorted(by_source.items()):
        out += ["", f"{source}:"]
        shown = recs if limit <= 0 else recs[:limit]
        for r in shown:
            rel = os.path.relpath(r.path, tree.path)
            if r.error:
                out.append(f"  {rel}: ERROR {r.error}")
                continue
            dur = f"{r.duration_s:.1f} s" if r.duration_s is not None else "-"
            n_topics = f", {len(r.topics)} topics" if r.topics else ""
            flag = f"  [{len(r.problems)} problem(s)]" if r.problems else ""
            out.append(f"  {rel}: {r.kind}, {r.message_count} msgs/rows{n_topics}, {dur}{flag}")
        if len(recs) > len(shown):
            out.append(f"  ... {len(recs) - len(shown)} more (--all to list every recording)")
    if tree.unmatched:
        out += ["", "not matching any source layout:"]
        out += [f"  {os.path.relpath(u['path'], tree.path)}: {u['reason']}" for u in tree.unmatched]
    kinds = Counter(r.kind for r in tree.recordings if not r.error)
    if kinds:
        out += ["", "formats: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items()))]
    return "\n".join(out)


def render(result: InspectResult, limit: int = 10) -> str:
    if result.recording is not None:
        return render_recording(result.recording)
    assert result.tree is not None
    return render_tree(result.tree, limit)
