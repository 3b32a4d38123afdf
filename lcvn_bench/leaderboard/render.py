"""Rendering the board: ``README.md`` (markdown), ``index.html`` (self-contained) and the paper rows.

Rendering is a pure function of the entries and the paper rows: no render-time timestamps, sorted
inputs, fixed number formats, so the same entries always give the same bytes and ``check_board``
can tell a stale board from a fresh one by comparing bytes.

The rows, their groups and order come from ``lcvn_bench.leaderboard.board``; this module writes
the markdown and the files, ``lcvn_bench.leaderboard.html`` the HTML page.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lcvn_bench.leaderboard.board import (
    APART_HEADING,
    APART_NOTE,
    CHECKS_HEADING,
    CHECKS_NOTE,
    IMG_COLUMNS,
    NAV_COLUMNS,
    PAPER_HEADING,
    PAPER_JSON,
    SYNTHETIC,
    SYNTHETIC_NOTE,
    UNKNOWN_MARK,
    UNKNOWN_NOTE,
    Group,
    board_title,
    fmt,
    groups,
    note_of,
    protocol_line,
    value,
)
from lcvn_bench.leaderboard.entries import held_out_status, is_check, load_entries
from lcvn_bench.leaderboard.html import render_html
from lcvn_bench.leaderboard.paper import (
    TABLE1,
    TABLE1_HEADLINE,
    TABLE1_SPLITS,
    TABLE2,
    TABLE2_HEADLINE,
    TABLE2_METRICS,
    TABLE2_SPLIT,
    paper_rows,
)
from lcvn_bench.tables import atomic_write_bytes

README = "README.md"
INDEX = "index.html"


def _md_cell(text: str) -> str:
    """Trusted text (the board's own) in a table cell: only the cell separator and line breaks."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def md_literal(text: str) -> str:
    """User-supplied text (a method name, a metric name from an entry) as literal markdown: a code
    span, in which nothing is markup (no HTML, links, images, emphasis, autolinks, mentions or
    emoji on GitHub), fenced by more backticks than the text holds in a row; ``|`` escaped for the
    table (GFM splits cells before reading code spans) and every control character a space."""
    s = "".join(" " if (ord(ch) < 32 or ord(ch) == 127) else ch for ch in str(text)).strip() or " "
    run = max((len(r) for r in re.findall(r"`+", s)), default=0)
    fence = "`" * (run + 1)
    pad = " " if s.startswith("`") or s.endswith("`") else ""
    return f"{fence}{pad}{s.replace('|', chr(92) + '|')}{pad}{fence}"


def _method_cell(e: Mapping[str, Any], g: Group) -> str:
    m = e["method"]
    name = md_literal(g.label(e))
    if m.get("uses_external_data"):
        name += " (external data)"
    if held_out_status(e) == "unknown" and not is_check(e):  # a check reads the answer anyway
        name += f" {UNKNOWN_MARK}"
    note = note_of(e)
    return f"{name} ({note})" if note else name


def _table(header: list[str], rows: list[list[str]], align: list[str]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def paper_markdown() -> list[str]:
    out = [f"## {PAPER_HEADING}", ""]
    data = paper_rows()
    out.append(f"> {data['note']}")
    out.append(
        f"> Source: *{data['paper']['title']}* ({data['paper']['authors']}, {data['paper']['date']}); "
        f"rows as printed, {PAPER_JSON} holds each value with its table and column."
    )
    out.append("")
    out.append("### Paper Table 1 (tab:planning_sota): navigation, as reported")
    out.append("")
    header = ["Method (paper)", "k"]
    for s in TABLE1_SPLITS:
        header += [f"{s} ATE", f"{s} RPE", f"{s} SR"]
    rows = []
    for method, k, vals in TABLE1:
        label = f"**{method}**" if (method, k) in TABLE1_HEADLINE else method
        rows.append([_md_cell(label), str(k), *(f"{v:.2f}" for v in vals)])
    out += _table(header, rows, [":---", "---:"] + ["---:"] * 9)
    out.append("")
    out.append(f"### Paper Table 2 (tab:frame_generation): imagination on {TABLE2_SPLIT}, as reported")
    out.append("")
    header = ["Method (paper)", "k", *TABLE2_METRICS]
    rows = []
    for method, k, vals in TABLE2:
        label = f"**{method}**" if (method, k) in TABLE2_HEADLINE else method
        rows.append([_md_cell(label), str(k), *(f"{v:.3f}" for v in vals)])
    out += _table(header, rows, [":---", "---:"] + ["---:"] * 8)
    out.append("")
    out.append("Bold: the configuration the paper selects (LCVN-Uni k = 2, LCVN-WM k = 4).")
    out.append("")
    return out


def _nav_rows(entries: Sequence[Mapping[str, Any]], g: Group, *, ranked: bool) -> list[list[str]]:
    return [
        [
            str(rank) if ranked else "—",
            _method_cell(e, g),
            *(fmt(value(e, c.key), c.digits) for c in NAV_COLUMNS),
            e["date"][:10],
            f"`{e['predictions_sha256'][:12]}`",
        ]
        for rank, e in enumerate(entries, start=1)
    ]


def render_markdown(entries: Sequence[Mapping[str, Any]]) -> str:
    """The board as markdown (``leaderboard/README.md``)."""
    out = [
        f"# {board_title(entries)}",
        "",
        "Language-conditioned visual navigation: from one start frame and an instruction, predict the whole "
        "trajectory (and, optionally, imagine the frames along it).",
        "",
        f"Scored with `lcvn-bench score` under {protocol_line(entries)}, length policy `hold`. "
        "Entries live in `entries/` (one JSON file per submission); the rules are in `RULES.md`. "
        "This page and `index.html` are generated by `lcvn-bench leaderboard build`: do not edit them by "
        "hand (`lcvn-bench leaderboard check` fails when they are stale).",
        "",
        "Navigation tables are sorted by SR (higher first), then ATE (lower first). ATE (steps) divides by "
        "each source's mean step s̄, which makes sources comparable.",
        "",
    ]
    gs = groups(entries)
    if any(g.synthetic for g in gs):
        out += [f"**{SYNTHETIC.capitalize()}.** {SYNTHETIC_NOTE}", ""]
    if not gs:
        out += ["*No scored entries yet.*", ""]
    for g in gs:
        out += [f"## Navigation: {g.title}", ""]
        out.append(f"Ground truth: manifest `{g.manifest_sha256[:12]}`, {g.n_episodes} episodes.")
        out.append("")
        header = ["#", "Method", *(c.label for c in NAV_COLUMNS), "Date", "Predictions"]
        align = ["---:", ":---"] + ["---:"] * len(NAV_COLUMNS) + [":---", ":---"]
        out += _table(header, _nav_rows(g.entries, g, ranked=True), align)
        out.append("")
        if g.apart:
            out += [f"### {APART_HEADING}: {g.title}", "", APART_NOTE, ""]
            out += _table(["", *header[1:]], _nav_rows(g.apart, g, ranked=False), align)
            out.append("")
        if g.checks:
            out += [f"### {CHECKS_HEADING}: {g.title}", "", CHECKS_NOTE, ""]
            out += _table(["", *header[1:]], _nav_rows(g.checks, g, ranked=False), align)
            out.append("")
        if g.imagination:
            out += [f"### Imagination: {g.title}", ""]
            header = ["#", "Method", *(c.label for c in IMG_COLUMNS), "Predictions"]
            rows = []
            for rank, e in enumerate(g.imagination, start=1):
                rows.append(
                    [
                        str(rank),
                        _method_cell(e, g),
                        *(fmt(value(e, c.key), c.digits) for c in IMG_COLUMNS),
                        f"`{e['predictions_sha256'][:12]}`",
                    ]
                )
            out += _table(header, rows, ["---:", ":---"] + ["---:"] * len(IMG_COLUMNS) + [":---"])
            out.append("")
            skipped = sorted({k for e in g.imagination for k in (e.get("skipped_metrics") or {})})
            if skipped:
                out.append(
                    f"— : not computed ({', '.join(md_literal(k) for k in skipped)} skipped by the scorer: "
                    "weights not available where it ran; see each entry's `skipped_metrics`)."
                )
                out.append("")
    if any(held_out_status(e) == "unknown" for g in gs for e in (*g.entries, *g.apart, *g.imagination)):
        out += [UNKNOWN_NOTE, ""]
    out += paper_markdown()
    return "\n".join(out).rstrip("\n") + "\n"


def paper_json() -> str:
    return json.dumps(paper_rows(), indent=2, ensure_ascii=False, sort_keys=False) + "\n"


def render_board(entries: Sequence[Mapping[str, Any]]) -> dict[str, bytes]:
    """Every generated file of the board, relative path -> bytes."""
    return {
        README: render_markdown(entries).encode("utf-8"),
        INDEX: render_html(entries).encode("utf-8"),
        PAPER_JSON: paper_json().encode("utf-8"),
    }


def build_board(entries_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """Render the board from ``entries_dir`` into ``out_dir``; returns the files written."""
    files = render_board(load_entries(entries_dir))
    out = Path(out_dir)
    written = []
    for rel, data in files.items():
        path = out / rel
        atomic_write_bytes(path, data)
        written.append(path)
    return written


def stale_files(entries_dir: str | Path, out_dir: str | Path) -> list[str]:
    """Generated files that are missing or differ from a fresh render (relative paths, sorted)."""
    files = render_board(load_entries(entries_dir))
    out = Path(out_dir)
    stale = []
    for rel, data in sorted(files.items()):
        path = out / rel
        if not path.is_file() or path.read_bytes() != data:
            stale.append(rel)
    return stale
