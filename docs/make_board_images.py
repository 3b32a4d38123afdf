"""Screenshots of the committed board (docs/images/leaderboard_{700,1400}px.png) with headless Chromium.

    .venv/bin/python docs/make_board_images.py [--board leaderboard/index.html]

Run after ``lcvn-bench leaderboard build``; tests/test_board_layout.py checks the same page for
overlapping, clipped and cut-off content at both widths. Needs ``chromium`` on PATH.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--board", default=str(ROOT / "leaderboard" / "index.html"))
    ap.add_argument("--height", type=int, default=1600)
    args = ap.parse_args()
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise SystemExit("chromium not found: apt-get install chromium")
    page = Path(args.board).resolve().as_uri()
    for w in (700, 1400):
        png = IMAGES / f"leaderboard_{w}px.png"
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
               f"--window-size={w},{args.height}", f"--screenshot={png}", page]  # fmt: skip
        subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True)
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
