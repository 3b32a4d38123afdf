"""Screenshots of ``lcvn-bench show --index`` (docs/images/index_{700,1400}.png), taken with headless
Chromium, and a check that the page's filters and sort agree with the data it was given.

    .venv/bin/python docs/make_index_images.py DATASET_DIR [--out /tmp/index]

The images in docs/ were made from the 1,000-trajectory store of ``benchmarks/bench_scale.py``
(``/tmp/lcvn-bench-scale/n1000/06_dataset`` after ``bench_scale.py --sizes 1000``).
Needs ``chromium`` on PATH (``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
from pathlib import Path

from lcvn_bench.dataset.show import write_index

IMAGES = Path(__file__).resolve().parent / "images"


def _chromium(*args: str) -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("chromium not found: apt-get install chromium")
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True).stdout


def check_page(index: Path) -> None:
    """Filters and sort through the URL hash, compared with the same selection done on rows.js."""
    js = (index.parent / "rows.js").read_text()
    rows = json.loads(js[len("window.LCVN_INDEX=") : -2])["rows"]

    def page(h: str) -> tuple[int, str | None]:
        dom = _chromium("--dump-dom", f"{index.resolve().as_uri()}#{h}")
        count = re.search(r'<span id="count">([\d,]+) of', dom)
        first = re.search(r'<div class="id">(?:<a [^>]*>)?([^<]*)', dom)
        assert count, "the page did not render (script error?)"
        return int(count.group(1).replace(",", "")), first.group(1) if first else None

    split = rows[0][2]
    in_split = sorted(r[0] for r in rows if r[2] == split)
    flagged = [r for r in rows if r[2] == split and any(r[9])]
    longest = max(rows, key=lambda r: (-1 if r[5] is None else r[5], r[0]))
    checks = {
        f"split={split}": (len(in_split), in_split[0] if in_split else None),
        f"split={split}&flag=%2B": (len(flagged), min((r[0] for r in flagged), default=None)),
        "flag=-": (sum(1 for r in rows if not any(r[9])), None),
        "sort=length&desc": (len(rows), longest[0]),
    }
    for h, (n, first) in checks.items():
        got_n, got_first = page(h)
        assert got_n == n and (first is None or got_first == first), (h, (got_n, got_first), (n, first))
        print(f"  #{h}: {got_n:,} rows, first {got_first} (matches rows.js)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", type=Path, help="an exported dataset (06_dataset)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/lcvn-index-images"))
    args = ap.parse_args()
    index = write_index(args.dataset, args.out, workers=2)
    check_page(index)
    for width in (700, 1400):
        png = IMAGES / f"index_{width}.png"
        _chromium(f"--window-size={width},1000", f"--screenshot={png}", index.resolve().as_uri())
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
