"""Every place that defines an instruction style says what the LCVN paper says (Sec. 3.1)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The paper's definitions (Sec. 3.1), as the words each definition must carry.
PAPER = {
    "concise": ("directional cues",),
    "intricate": ("objects", "people"),
    "landmark": ("landmark",),
}
#: Wordings that contradict the paper (the old reviewer guide defined intricate by the movements).
WRONG = {"intricate": ("full sequence of movements",), "concise": ("overall motion",)}


def _guide_rows() -> dict[str, str]:
    text = (ROOT / "annotation/labelstudio/reviewer_guide.md").read_text()
    rows = {}
    for line in text.splitlines():
        m = re.match(r"^\| (concise|intricate|landmark) \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def _definitions() -> dict[str, dict[str, str]]:
    guide = _guide_rows()
    readme = (ROOT / "annotation/README.md").read_text()
    docs = (ROOT / "docs/annotation.md").read_text()
    out: dict[str, dict[str, str]] = {}
    for style in PAPER:
        guideline = (ROOT / f"annotation/guidelines/{style}.md").read_text().split("\n\n")[1]
        readme_def = re.search(rf"\*\*{style}\*\*[^;.]*[;.]", readme)
        docs_def = re.search(rf"\*\*{style}\*\* \([^)]*\): [^\n]*(\n  [^\n]*)*", docs)
        assert readme_def and docs_def, style
        out[style] = {
            "reviewer guide": guide[style],
            "guideline": guideline,
            "annotation/README.md": readme_def.group(0),
            "docs/annotation.md": docs_def.group(0),
        }
    return out


@pytest.mark.parametrize("style", sorted(PAPER))
def test_every_style_definition_says_what_the_paper_says(style: str) -> None:
    for where, text in _definitions()[style].items():
        low = text.lower()
        for word in PAPER[style]:
            assert word in low, f"{where}: the {style} definition lacks {word!r}: {text!r}"
        for wrong in WRONG.get(style, ()):
            assert wrong not in low, f"{where}: {wrong!r} is not the paper's {style} style"


def test_annotation_readme_says_what_the_folder_holds() -> None:
    text = (ROOT / "annotation/README.md").read_text()
    for folder in ("guidelines/", "prompts/", "schemas/", "labelstudio/"):
        assert f"`{folder}`" in text and (ROOT / "annotation" / folder).is_dir()
    assert "How prompts are versioned" in text and "prompt_hash" in text
