"""Screenshots of the pictures that explain a result (docs/images/viz_*): the frame strip of
``score --plots``, the HTML card of ``show --out X.html`` and the plot of ``compare``, each at 700
and 1400 px wide, taken with headless Chromium as docs/make_index_images.py does.

    .venv/bin/python docs/make_viz_images.py WORKDIR [--out /tmp/lcvn-viz]

WORKDIR is a demo build (``lcvn-bench build-dataset --demo --out WORKDIR``). The script runs the
commands a reader would (two baselines, ``score --plots``, ``show``, ``compare``) into ``--out``
and photographs the results. Needs ``chromium`` on PATH (``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import html
import json
import shutil
import subprocess
import sys
from pathlib import Path

IMAGES = Path(__file__).resolve().parent / "images"
WIDTHS = (700, 1400)


def _chromium(*args: str) -> None:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("chromium not found: apt-get install chromium")
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", *args]
    subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True)


def _cli(*args: str) -> str:
    exe = Path(sys.executable).with_name("lcvn-bench")
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True, check=True)
    return proc.stdout


def _picture_page(png: Path, title: str) -> Path:
    """A PNG in a page as a reader's browser shows it: at most the window's width."""
    page = png.with_suffix(".html")
    page.write_text(
        "<!doctype html><meta charset='utf-8'><title>" + html.escape(title) + "</title>"
        "<style>body{margin:12px;font-family:sans-serif}img{max-width:100%;height:auto}</style>"
        f"<p>{html.escape(title)}</p><img src='{png.name}'>",
        encoding="utf-8",
    )
    return page


def _shoot(page: Path, name: str, height: int) -> None:
    for w in WIDTHS:
        png = IMAGES / f"viz_{name}_{w}.png"
        _chromium(f"--window-size={w},{height}", f"--screenshot={png}", page.resolve().as_uri())
        print(f"wrote {png}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("workdir", type=Path, help="a demo build work directory")
    ap.add_argument("--out", type=Path, default=Path("/tmp/lcvn-viz"))
    args = ap.parse_args()
    wd, out = args.workdir, args.out
    out.mkdir(parents=True, exist_ok=True)
    runs = {}
    for name in ("straight", "copy-last-frame"):
        p = out / f"{name}.jsonl"
        _cli("baseline", name, "--dataset", str(wd), "--split", "val_seen", "--out", str(p))
        runs[name] = p
    _cli("score", str(runs["copy-last-frame"]), "--plots", str(out / "plots"), "-q")
    _cli("score", str(runs["straight"]), "-q")
    strip = out / "plots" / "worst_frames.png"
    _shoot(_picture_page(strip, "score --plots: worst_frames.png"), "strip", 700)
    ep = json.loads((out / "copy-last-frame.scores.json").read_text())["episodes"][0]["id"]
    _cli("show", str(wd), ep.split("#")[0], "--out", str(out / "card.html"))
    _shoot(out / "card.html", "card", 1100)
    _cli(
        "compare",
        str(out / "straight.scores.json"),
        str(out / "copy-last-frame.scores.json"),
        "--plot",
        str(out / "compare.png"),
    )
    _shoot(_picture_page(out / "compare.png", "compare --plot"), "compare", 700)


if __name__ == "__main__":
    main()
