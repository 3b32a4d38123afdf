"""The committed boards in headless Chromium at 700 and 1400 px: no two texts of a scatter overlap, no
text is clipped by its picture, no table is cut off (at 1400 px every column is in view without
scrolling; at 700 px a wide table scrolls inside its frame), and the page never scrolls sideways.
A page made to fail each check shows the checks can fail."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BOARDS = [ROOT / "leaderboard" / "index.html", ROOT / "leaderboard" / "demo-train" / "index.html"]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(CHROMIUM is None, reason="needs chromium on PATH (apt-get install chromium)"),
]

#: Measures the laid-out page and writes the findings into it (read back with --dump-dom).
PROBE = r"""
<script>
window.addEventListener('load', () => {
  const out = {overflow_px: document.documentElement.scrollWidth - window.innerWidth,
               overlaps: [], clipped: [], cut_tables: [], scrolled_tables: []};
  const hit = (a, b) => a.left < b.right - 0.5 && b.left < a.right - 0.5 &&
                        a.top < b.bottom - 0.5 && b.top < a.bottom - 0.5;
  document.querySelectorAll('svg').forEach((svg, k) => {
    const r = svg.getBoundingClientRect();
    const bs = Array.from(svg.querySelectorAll('text')).map(t => [t.textContent, t.getBoundingClientRect()]);
    for (let i = 0; i < bs.length; i++) {
      const b = bs[i][1];
      const out_x = b.left < r.left - 0.5 || b.right > r.right + 0.5;
      if (out_x || b.top < r.top - 0.5 || b.bottom > r.bottom + 0.5) out.clipped.push([k, bs[i][0]]);
      for (let j = i + 1; j < bs.length; j++)
        if (hit(b, bs[j][1])) out.overlaps.push([k, bs[i][0], bs[j][0]]);
    }
  });
  document.querySelectorAll('table').forEach((t, k) => {
    const p = t.parentElement;
    if (t.scrollWidth > p.clientWidth + 1) {
      const scrolls = ['auto', 'scroll'].includes(getComputedStyle(p).overflowX);
      (scrolls ? out.scrolled_tables : out.cut_tables).push(k);
    }
  });
  const pre = document.createElement('pre');
  pre.id = 'layout-report';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>
"""


def layout(page: Path, width: int, tmp_path: Path) -> dict:
    probe = tmp_path / f"{page.parent.name}-{width}.html"
    text = page.read_text(encoding="utf-8")
    probe.write_text(text.replace("</body>", PROBE + "</body>") if "</body>" in text else text + PROBE)
    assert CHROMIUM is not None
    r = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         f"--window-size={width},900", "--virtual-time-budget=3000", "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    m = re.search(r'<pre id="layout-report">(.*?)</pre>', r.stdout, re.S)
    assert m, r.stderr[-1000:]
    return json.loads(html.unescape(m.group(1)))


@pytest.mark.parametrize("width", [700, 1400])
@pytest.mark.parametrize("board", BOARDS, ids=lambda p: p.parent.name)
def test_committed_board_lays_out_cleanly(board: Path, width: int, tmp_path: Path) -> None:
    out = layout(board, width, tmp_path)
    assert out["overflow_px"] <= 0, out
    assert out["overlaps"] == [] and out["clipped"] == [], out
    assert out["cut_tables"] == [], out
    if width >= 1400:
        assert out["scrolled_tables"] == [], out  # every column in view


def test_the_checks_can_fail(tmp_path: Path) -> None:
    bad = tmp_path / "bad.html"
    bad.write_text(
        "<!doctype html><html><body>"
        '<svg width="100" height="40"><text x="10" y="20">method A</text><text x="12" y="22">method B</text>'
        '<text x="90" y="20">clipped label</text></svg>'
        '<div style="width:300px;overflow:hidden"><table><tr>'
        + "".join(f"<td>column{i}</td>" for i in range(30))
        + "</tr></table></div></body></html>",
        encoding="utf-8",
    )
    out = layout(bad, 700, tmp_path)
    assert out["overlaps"] and out["clipped"] and out["cut_tables"]
