"""Where the annotation resources (style guidelines, prompts, output schemas) live.

In a checkout or an editable install they are the repository's top-level ``annotation/`` folder;
an installed wheel carries the same files as ``lcvn_bench/_annotation`` (package data).
"""

from __future__ import annotations

from pathlib import Path

from lcvn_bench.errors import EnvironmentProblem

_PACKAGE_DIR = Path(__file__).resolve().parent.parent  # .../lcvn_bench


def annotation_dir() -> Path:
    """The folder holding ``guidelines/``, ``prompts/`` and ``schemas/``."""
    packaged = _PACKAGE_DIR / "_annotation"
    checkout = _PACKAGE_DIR.parent / "annotation"
    # A wheel has the packaged copy; a checkout has the top-level folder (checked first so that an
    # edit of annotation/ in a checkout is what runs, never a stale packaged copy).
    for candidate in (checkout, packaged):
        if (candidate / "prompts").is_dir():
            return candidate
    raise EnvironmentProblem(
        f"annotation resources not found (looked in {checkout} and {packaged})",
        hint="reinstall lcvn-bench; the wheel must include lcvn_bench/_annotation",
    )


def resource_path(*parts: str) -> Path:
    """A file under the annotation folder, e.g. ``resource_path("prompts", "draft_v1.md")``."""
    path = annotation_dir().joinpath(*parts)
    if not path.is_file():
        raise EnvironmentProblem(f"annotation resource {path} is missing", hint="reinstall lcvn-bench")
    return path
