"""``lcvn-bench compare A.scores.json B.scores.json``: two scored runs of one manifest, episode by episode.

The per-episode values come from the ``episodes`` block of each scores.json (``lcvn-bench score``
writes it for every split but the blind test split), or from the CSVs of ``score --episodes-csv``.
Episodes are paired by id; B - A is reported per metric (mean difference, how many episodes got
better or worse, the largest differences), and a PNG plot can be drawn (B against A per episode,
and the sorted differences), in the spirit of evo_res comparing two trajectory-error runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError

#: metric -> True when higher is better. Imagination metrics may carry "@n" (rollout step n).
NAV_METRICS = {"ate_m": False, "rpe_m": False, "rpe_rot_deg": False, "fde_m": False, "success": True}
FRAME_METRICS = {"ssim": True, "psnr": True, "lpips": False, "dreamsim": False}
#: two values closer than this are "the same" (float noise of one computation, not a change)
SAME_TOL = 1e-9


def higher_is_better(metric: str) -> bool | None:
    """Direction of a metric; None for a column that is not a metric."""
    if metric in NAV_METRICS:
        return NAV_METRICS[metric]
    return FRAME_METRICS.get(metric.split("@")[0])


@dataclass(frozen=True)
class MetricDiff:
    metric: str
    higher_is_better: bool
    n: int  # episodes with a value in both runs
    mean_a: float
    mean_b: float
    mean_diff: float  # mean of B - A over the paired episodes
    improved: int
    worsened: int
    same: int


@dataclass(frozen=True)
class EpisodeDiff:
    id: str
    a: float
    b: float
    diff: float  # B - A
    better: bool | None  # None: the same


@dataclass
class Comparison:
    a: str
    b: str
    split: str
    protocol: str
    manifest_sha256: str
    metric: str  # the metric of ``largest`` and of the plot
    metrics: list[MetricDiff]
    largest: list[EpisodeDiff]
    episodes: list[EpisodeDiff] = field(default_factory=list)  # every pair of ``metric``, by id

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("episodes")
        d["n_paired"] = len(self.episodes)
        return d


# ----------------------------------------------------------------------------------------------------
# Reading


def load_scores(path: Path) -> dict[str, Any]:
    """A scores.json object, or one line saying why the file is not one."""
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UsageError(f"{path}: not a readable scores.json ({exc})") from None
    if not isinstance(obj, dict) or not all(k in obj for k in ("protocol", "split", "manifest_sha256")):
        raise UsageError(f"{path}: not a scores.json object", hint="pass what `lcvn-bench score` wrote")
    return obj


def _number(v: Any) -> float | None:
    if v is None or v == "":
        return None
    if isinstance(v, bool) or v in ("True", "False"):
        return 1.0 if v in (True, "True") else 0.0
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _from_csv(path: Path) -> list[dict[str, Any]]:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the episodes CSV ({exc.strerror})") from None
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows or "id" not in rows[0]:
        raise UsageError(f"{path}: not an episodes CSV of `lcvn-bench score --episodes-csv` (no id column)")
    return rows


def episode_table(scores: Mapping[str, Any], where: str, csv_path: Path | None = None) -> dict[str, dict]:
    """id -> {metric: value} of one run; navigation metrics only for navigation-track episodes (the
    imagination part of a split is never scored for navigation)."""
    if csv_path is not None:
        rows: Sequence[Mapping[str, Any]] = _from_csv(csv_path)
    elif isinstance(scores.get("episodes"), list):
        rows = scores["episodes"]
    else:
        why = "the blind test split's scores.json holds none" if scores.get("split") == "test" else "none"
        raise UsageError(
            f"{where}: no per-episode values ({why}; it was written before `score` kept them)",
            hint="re-score it, or pass the CSVs of `score --episodes-csv` with --episodes-csv A.csv B.csv",
        )
    out: dict[str, dict] = {}
    for r in rows:
        if not isinstance(r, Mapping) or not isinstance(r.get("id"), str):
            raise UsageError(f"{where}: an episode without an id")
        nav = (r.get("track") or "navigation") != "imagination"
        vals = {}
        for k, v in r.items():
            d = higher_is_better(k)
            if d is None or (k in NAV_METRICS and not nav):
                continue
            x = _number(v)
            if x is not None:
                vals[k] = x
        out[r["id"]] = vals
    return out


# ----------------------------------------------------------------------------------------------------
# Comparing


def check_comparable(a: Mapping[str, Any], b: Mapping[str, Any], a_name: str, b_name: str) -> None:
    """Refuse, in one line, two scores that do not measure the same thing."""
    for what, get in (
        ("split", lambda s: s.get("split")),
        ("protocol", lambda s: (s.get("protocol") or {}).get("name")),
        ("protocol file", lambda s: (s.get("protocol") or {}).get("sha256")),
        ("manifest", lambda s: s.get("manifest_sha256")),
        ("length policy", lambda s: s.get("length_policy")),
    ):
        va, vb = get(a), get(b)
        if va != vb:
            short = (lambda v: str(v)[:12]) if what in ("manifest", "protocol file") else str
            raise UsageError(
                f"{a_name} and {b_name} are not comparable: {what} {short(va)} vs {short(vb)}",
                hint="compare two runs scored on the same manifest under the same protocol",
            )


def _better(metric: str, diff: float) -> bool | None:
    if abs(diff) <= SAME_TOL:
        return None
    return (diff > 0) == higher_is_better(metric)


def compare_scores(
    a: Mapping[str, Any],
    b: Mapping[str, Any],
    *,
    a_name: str = "A",
    b_name: str = "B",
    metric: str = "ate_m",
    top: int = 5,
    a_csv: Path | None = None,
    b_csv: Path | None = None,
) -> Comparison:
    """B - A, per metric and per episode, for two comparable scores."""
    check_comparable(a, b, a_name, b_name)
    ea, eb = episode_table(a, a_name, a_csv), episode_table(b, b_name, b_csv)
    if set(ea) != set(eb):
        only_a, only_b = len(set(ea) - set(eb)), len(set(eb) - set(ea))
        raise UsageError(
            f"{a_name} and {b_name} hold different episodes ({only_a} only in A, {only_b} only in B)",
            hint="the episodes CSV does not belong to its scores.json",
        )
    ids = sorted(ea)
    names = sorted({k for v in (*ea.values(), *eb.values()) for k in v}, key=_metric_order)
    if higher_is_better(metric) is None:
        raise UsageError(
            f"--metric {metric}: not a per-episode metric", hint=f"use one of {', '.join(names)}"
        )
    diffs = []
    for name in names:
        pairs = [(ea[i][name], eb[i][name]) for i in ids if name in ea[i] and name in eb[i]]
        if not pairs:
            continue
        d = [y - x for x, y in pairs]
        verdicts = [_better(name, x) for x in d]
        n = len(pairs)
        diffs.append(
            MetricDiff(
                metric=name,
                higher_is_better=bool(higher_is_better(name)),
                n=n,
                mean_a=sum(x for x, _ in pairs) / n,
                mean_b=sum(y for _, y in pairs) / n,
                mean_diff=sum(d) / n,
                improved=sum(v is True for v in verdicts),
                worsened=sum(v is False for v in verdicts),
                same=sum(v is None for v in verdicts),
            )
        )
    if metric not in {m.metric for m in diffs}:
        raise UsageError(
            f"--metric {metric}: no episode has it in both runs", hint=f"use one of {', '.join(names)}"
        )
    eps = [
        EpisodeDiff(i, ea[i][metric], eb[i][metric], eb[i][metric] - ea[i][metric], None)
        for i in ids
        if metric in ea[i] and metric in eb[i]
    ]
    eps = [EpisodeDiff(e.id, e.a, e.b, e.diff, _better(metric, e.diff)) for e in eps]
    largest = sorted(eps, key=lambda e: (-abs(e.diff), e.id))[: max(0, top)]
    return Comparison(
        a=a_name,
        b=b_name,
        split=str(a.get("split")),
        protocol=str((a.get("protocol") or {}).get("name")),
        manifest_sha256=str(a.get("manifest_sha256")),
        metric=metric,
        metrics=diffs,
        largest=largest,
        episodes=eps,
    )


def _metric_order(name: str) -> tuple[int, str]:
    base = name.split("@")[0]
    order = [*NAV_METRICS, *FRAME_METRICS]
    return (order.index(base) if base in order else len(order), name)


# ----------------------------------------------------------------------------------------------------
# Text


def render_text(c: Comparison) -> str:
    """The table of ``compare`` as the command prints it."""
    lines = [
        f"A {c.a}",
        f"B {c.b}",
        f"{c.split}, {c.protocol}, manifest {c.manifest_sha256[:12]}: B - A over paired episodes "
        "(better: lower error, higher SSIM / PSNR / success)",
        "",
        f"{'metric':<14}{'n':>6}{'mean A':>12}{'mean B':>12}{'B - A':>12}"
        f"{'better':>8}{'worse':>7}{'same':>6}",
    ]
    for m in c.metrics:
        lines.append(
            f"{m.metric:<14}{m.n:>6}{m.mean_a:>12.4f}{m.mean_b:>12.4f}{m.mean_diff:>+12.4f}"
            f"{m.improved:>8}{m.worsened:>7}{m.same:>6}"
        )
    if c.largest:
        lines += ["", f"largest {c.metric} differences (B - A):"]
        w = max(len(e.id) for e in c.largest)
        for e in c.largest:
            verdict = {True: "better", False: "worse", None: "same"}[e.better]
            lines.append(f"  {e.id:<{w}}  A {e.a:.4f}  B {e.b:.4f}  {e.diff:+.4f}  {verdict}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------
# Plot


_SIDE = 380  # each panel's square plot area, pixels
_MARGIN_L, _MARGIN_T, _MARGIN_B, _GAP = 70, 86, 50, 90
_GREEN, _RED, _GREY = (30, 140, 60), (200, 40, 40), (150, 150, 150)


def draw_plot(c: Comparison) -> Any:
    """Left: B against A per episode, the diagonal y = x (a point off it changed); right: the
    per-episode differences B - A, sorted. Green better, red worse, grey the same."""
    from PIL import Image, ImageDraw

    from lcvn_bench.drawing import font, nice_step

    w = _MARGIN_L + _SIDE + _GAP + _SIDE + 30
    h = _MARGIN_T + _SIDE + _MARGIN_B
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    f, small = font(14), font(11)
    m = next(x for x in c.metrics if x.metric == c.metric)
    title = f"{c.metric}: B - A = {m.mean_diff:+.4f} on average over {m.n} episodes"
    d.text((10, 8), title, fill="black", font=f)
    d.text((10, 28), f"A {c.a}", fill=(60, 60, 60), font=small)
    d.text((10, 42), f"B {c.b}", fill=(60, 60, 60), font=small)
    d.text(
        (10, 58),
        f"green: B better ({m.improved})   red: B worse ({m.worsened})   grey: same ({m.same})",
        fill="black",
        font=small,
    )
    colour = {True: _GREEN, False: _RED, None: _GREY}
    vals = [v for e in c.episodes for v in (e.a, e.b)]
    lo, hi = min(vals), max(vals)
    pad = (hi - lo) * 0.05 or 0.5
    lo, hi = lo - pad, hi + pad
    x0, y0 = _MARGIN_L, _MARGIN_T

    def sx(v: float) -> float:
        return x0 + (v - lo) / (hi - lo) * _SIDE

    def sy(v: float) -> float:
        return y0 + _SIDE - (v - lo) / (hi - lo) * _SIDE

    step = nice_step(hi - lo)
    t = math.ceil(lo / step) * step
    while t <= hi + 1e-12:
        label = f"{t + 0.0:g}"
        d.line((sx(t), y0, sx(t), y0 + _SIDE), fill=(232, 232, 232))
        d.line((x0, sy(t), x0 + _SIDE, sy(t)), fill=(232, 232, 232))
        d.text((sx(t) - 3 * len(label), y0 + _SIDE + 4), label, fill=(80, 80, 80), font=small)
        d.text((x0 - 8 - 6 * len(label), sy(t) - 6), label, fill=(80, 80, 80), font=small)
        t += step
    d.rectangle((x0, y0, x0 + _SIDE, y0 + _SIDE), outline=(150, 150, 150))
    d.line((sx(lo), sy(lo), sx(hi), sy(hi)), fill=(120, 120, 120), width=1)
    for e in c.episodes:
        px, py = sx(e.a), sy(e.b)
        d.ellipse((px - 3, py - 3, px + 3, py + 3), fill=colour[e.better])
    d.text((x0 + _SIDE / 2 - 40, y0 + _SIDE + 22), f"A: {c.metric}", fill="black", font=small)
    d.text((x0, y0 - 16), f"B: {c.metric}  (line: B = A)", fill="black", font=small)

    # right panel: sorted differences as bars about zero
    x1 = x0 + _SIDE + _GAP
    diffs = sorted(e.diff for e in c.episodes)
    span = max(abs(diffs[0]), abs(diffs[-1])) or 1.0
    span *= 1.05

    def dy(v: float) -> float:
        return y0 + _SIDE / 2 - v / span * (_SIDE / 2)

    step = nice_step(2 * span)
    t = -math.floor(span / step) * step
    while t <= span + 1e-12:
        label = f"{t + 0.0:+g}" if t else "0"
        d.line((x1, dy(t), x1 + _SIDE, dy(t)), fill=(232, 232, 232))
        d.text((x1 - 8 - 6 * len(label), dy(t) - 6), label, fill=(80, 80, 80), font=small)
        t += step
    d.rectangle((x1, y0, x1 + _SIDE, y0 + _SIDE), outline=(150, 150, 150))
    d.line((x1, dy(0), x1 + _SIDE, dy(0)), fill=(90, 90, 90))
    bw = _SIDE / len(diffs)
    for k, v in enumerate(diffs):
        verdict = _better(c.metric, v)
        a, b = x1 + k * bw, x1 + (k + 1) * bw - (1 if bw > 3 else 0)
        d.rectangle((a, min(dy(v), dy(0)), max(a, b), max(dy(v), dy(0))), fill=colour[verdict])
    d.text((x1, y0 - 16), f"B - A per episode, sorted ({len(diffs)} episodes)", fill="black", font=small)
    d.text((x1 + _SIDE / 2 - 50, y0 + _SIDE + 22), "episodes (sorted)", fill="black", font=small)
    return img


def write_plot(c: Comparison, path: Path) -> Path:
    from lcvn_bench.atomic import atomic_write_bytes

    buf = io.BytesIO()
    draw_plot(c).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
