"""Rendering the board: ``README.md`` (markdown), ``index.html`` (self-contained) and the paper rows.

Rendering is a pure function of the entries and the paper rows: no render-time timestamps, sorted
inputs, fixed number formats, so the same entries always give the same bytes and ``check_board``
can tell a stale board from a fresh one by comparing bytes.

Entries are grouped by (split, manifest hash): two manifests of one split are two different ground
truths (a demo build and the released data, say) and are never ranked together. Within a group the
navigation table is sorted by SR (descending), then ATE (ascending), then method name and predictions
hash; the imagination table (entries that declared imagination) by one-step SSIM, then PSNR.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcvn_bench.leaderboard.entries import BOARD_SPLITS, load_entries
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
PAPER_JSON = "paper/lcvn_paper.json"
PAPER_HEADING = "Reported in the paper, not reproduced here"


@dataclass(frozen=True)
class Column:
    key: str  # path in the entry: "nav.sr", "img.ssim@8", "method", ...
    label: str
    digits: int = 3
    higher_is_better: bool | None = None


NAV_COLUMNS = (
    Column("nav.sr", "SR ↑", 3, True),
    Column("nav.ate_m", "ATE (m) ↓", 3, False),
    Column("nav.rpe_m", "RPE (m) ↓", 3, False),
    Column("nav.rpe_rot_deg", "RPE rot (°) ↓", 2, False),
    Column("nav.fde_m", "FDE (m) ↓", 3, False),
    Column("nav.ate_steps", "ATE (steps) ↓", 2, False),
    Column("nav.stop_rate", "Stop rate", 3, None),
    Column("nav.n_episodes", "Episodes", 0, None),
)
IMG_COLUMNS = (
    Column("img.context_frames", "k", 0, None),
    Column("img.ssim", "SSIM ↑", 3, True),
    Column("img.psnr", "PSNR ↑", 3, True),
    Column("img.lpips", "LPIPS ↓", 3, False),
    Column("img.dreamsim", "DreamSim ↓", 3, False),
    Column("img.ssim@8", "SSIM@8 ↑", 3, True),
    Column("img.psnr@8", "PSNR@8 ↑", 3, True),
    Column("img.lpips@8", "LPIPS@8 ↓", 3, False),
    Column("img.dreamsim@8", "DreamSim@8 ↓", 3, False),
)


@dataclass(frozen=True)
class Group:
    split: str
    manifest_sha256: str
    entries: tuple[dict[str, Any], ...]  # navigation order
    imagination: tuple[dict[str, Any], ...]  # imagination order (entries with imagination metrics)
    title: str


def value(entry: Mapping[str, Any], key: str) -> Any:
    kind, _, name = key.partition(".")
    metrics = entry["metrics"]
    if kind == "nav":
        return metrics["navigation"].get(name)
    if kind == "img":
        return (metrics.get("imagination") or {}).get(name)
    raise KeyError(key)


def fmt(v: Any, digits: int) -> str:
    if v is None:
        return "—"
    if digits == 0:
        return str(int(v))
    return f"{float(v):.{digits}f}"


def _nav_key(e: Mapping[str, Any]) -> tuple[Any, ...]:
    nav = e["metrics"]["navigation"]
    return (-nav["sr"], nav["ate_m"], e["method"]["name"], e["predictions_sha256"])


def _img_key(e: Mapping[str, Any]) -> tuple[Any, ...]:
    im = e["metrics"]["imagination"] or {}

    def desc(v: Any) -> float:
        return -float(v) if v is not None else float("inf")

    return (desc(im.get("ssim")), desc(im.get("psnr")), e["method"]["name"], e["predictions_sha256"])


def groups(entries: Sequence[Mapping[str, Any]]) -> list[Group]:
    """Entries grouped by (protocol, split, manifest): the board's protocol first, splits in
    benchmark order, manifests by hash; entries scored under another protocol come after, apart
    (their numbers are not comparable: lcvn-v2 changed the imagination targets)."""
    from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL, PROTOCOLS

    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for e in entries:
        by.setdefault((e["protocol"]["name"], e["split"], e["manifest_sha256"]), []).append(dict(e))
    order = [DEFAULT_PROTOCOL, *sorted({k[0] for k in by} - {DEFAULT_PROTOCOL}, key=PROTOCOLS.index)]
    out = []
    for proto, split in ((p, s) for p in order for s in BOARD_SPLITS):
        keys = sorted(k for k in by if k[:2] == (proto, split))
        for _, split_, man in keys:
            es = by[(proto, split_, man)]
            title = split if len(keys) == 1 else f"{split} (manifest {man[:12]})"
            if proto != DEFAULT_PROTOCOL:
                title += f", scored under {proto} (shown apart: not comparable with {DEFAULT_PROTOCOL})"
            out.append(
                Group(
                    split=split,
                    manifest_sha256=man,
                    entries=tuple(sorted(es, key=_nav_key)),
                    imagination=tuple(
                        sorted((e for e in es if e["metrics"].get("imagination")), key=_img_key)
                    ),
                    title=title,
                )
            )
    return out


def _md_escape(text: str) -> str:
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _method_cell(e: Mapping[str, Any]) -> str:
    m = e["method"]
    name = _md_escape(m["name"])
    if m.get("uses_external_data"):
        name += " (external data)"
    return name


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
        rows.append([_md_escape(label), str(k), *(f"{v:.2f}" for v in vals)])
    out += _table(header, rows, [":---", "---:"] + ["---:"] * 9)
    out.append("")
    out.append(f"### Paper Table 2 (tab:frame_generation): imagination on {TABLE2_SPLIT}, as reported")
    out.append("")
    header = ["Method (paper)", "k", *TABLE2_METRICS]
    rows = []
    for method, k, vals in TABLE2:
        label = f"**{method}**" if (method, k) in TABLE2_HEADLINE else method
        rows.append([_md_escape(label), str(k), *(f"{v:.3f}" for v in vals)])
    out += _table(header, rows, [":---", "---:"] + ["---:"] * 8)
    out.append("")
    out.append("Bold: the configuration the paper selects (LCVN-Uni k = 2, LCVN-WM k = 4).")
    out.append("")
    return out


def protocol_line(entries: Sequence[Mapping[str, Any]]) -> str:
    protos = sorted({(e["protocol"]["name"], e["protocol"]["sha256"]) for e in entries})
    if not protos:
        from lcvn_bench.scoring.protocol import load_protocol

        p = load_protocol()
        protos = [(p.name, p.sha256)]
    return ", ".join(f"`{n}` (protocol file sha256 `{h[:12]}`)" for n, h in protos)


def render_markdown(entries: Sequence[Mapping[str, Any]]) -> str:
    """The board as markdown (``leaderboard/README.md``)."""
    out = [
        "# LCVN leaderboard",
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
    if not gs:
        out += ["*No scored entries yet.*", ""]
    for g in gs:
        n_ep = g.entries[0]["metrics"]["navigation"]["n_episodes"]
        out += [f"## Navigation: {g.title}", ""]
        out.append(f"Ground truth: manifest `{g.manifest_sha256[:12]}`, {n_ep} episodes.")
        out.append("")
        header = ["#", "Method", *(c.label for c in NAV_COLUMNS), "Date", "Predictions"]
        rows = []
        for rank, e in enumerate(g.entries, start=1):
            rows.append(
                [
                    str(rank),
                    _method_cell(e),
                    *(fmt(value(e, c.key), c.digits) for c in NAV_COLUMNS),
                    e["date"][:10],
                    f"`{e['predictions_sha256'][:12]}`",
                ]
            )
        out += _table(header, rows, ["---:", ":---"] + ["---:"] * len(NAV_COLUMNS) + [":---", ":---"])
        out.append("")
        if g.imagination:
            out += [f"### Imagination: {g.title}", ""]
            header = ["#", "Method", *(c.label for c in IMG_COLUMNS), "Predictions"]
            rows = []
            for rank, e in enumerate(g.imagination, start=1):
                rows.append(
                    [
                        str(rank),
                        _method_cell(e),
                        *(fmt(value(e, c.key), c.digits) for c in IMG_COLUMNS),
                        f"`{e['predictions_sha256'][:12]}`",
                    ]
                )
            out += _table(header, rows, ["---:", ":---"] + ["---:"] * len(IMG_COLUMNS) + [":---"])
            out.append("")
            skipped = sorted({k for e in g.imagination for k in (e.get("skipped_metrics") or {})})
            if skipped:
                out.append(
                    f"— : not computed ({', '.join(skipped)} skipped by the scorer: weights not available "
                    "where it ran; see each entry's `skipped_metrics`)."
                )
                out.append("")
    out += paper_markdown()
    return "\n".join(out).rstrip("\n") + "\n"


def paper_json() -> str:
    return json.dumps(paper_rows(), indent=2, ensure_ascii=False, sort_keys=False) + "\n"


def render_board(entries: Sequence[Mapping[str, Any]]) -> dict[str, bytes]:
    """Every generated file of the board, relative path -> bytes."""
    from lcvn_bench.leaderboard.html import render_html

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
