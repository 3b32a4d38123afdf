"""Versioned prompt files and style guidelines (under ``annotation/``), their hashes, and rendering.

A prompt file is a ``string.Template`` (``$name`` placeholders, so JSON braces need no escaping).
The prompt hash of a draft row is sha256 over the prompt template file and that style's guideline
file: changing either re-drafts exactly the rows it affects.
"""

from __future__ import annotations

import itertools
import json
from functools import cache
from string import Template
from typing import Any

from lcvn_bench.annotate.metadata import TrajectoryMetadata, render_metadata
from lcvn_bench.annotate.resources import resource_path
from lcvn_bench.hashing import sha256_bytes

DRAFT_PROMPT = "draft_v1.md"
SEGMENT_PROMPT = "segment_v1.md"
LANDMARKS_PROMPT = "landmarks_v1.md"
GUIDELINES = {"concise": "concise.md", "intricate": "intricate.md", "landmark": "landmark.md"}
SCHEMAS = {"draft": "draft_v1.json", "segment": "segment_v1.json", "landmarks": "landmarks_v1.json"}


@cache
def _read(*parts: str) -> bytes:
    return resource_path(*parts).read_bytes()


def prompt_text(name: str) -> str:
    return _read("prompts", name).decode("utf-8")


def guideline_text(style: str) -> str:
    return _read("guidelines", GUIDELINES[style]).decode("utf-8")


def schema(task: str, styles: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The JSON schema of a task's answer; for drafts, restricted to the requested styles."""
    s: dict[str, Any] = json.loads(_read("schemas", SCHEMAS[task]))
    s.pop("$schema", None)
    if task == "draft" and styles is not None:
        s["properties"] = {k: v for k, v in s["properties"].items() if k in styles}
        s["required"] = [k for k in s["required"] if k in styles]
    return s


def draft_prompt_hash(style: str) -> str:
    return sha256_bytes(_read("prompts", DRAFT_PROMPT) + b"\x00" + _read("guidelines", GUIDELINES[style]))


def task_prompt_hash(name: str) -> str:
    return sha256_bytes(_read("prompts", name))


def render_landmarks(summary: list[dict[str, Any]]) -> str:
    if not summary:
        return "  none detected"
    return "\n".join(
        f"  - {lm['name']}: frames {lm['first_frame']}-{lm['last_frame']} ({lm['n_frames']} frames), "
        f"{'ahead' if lm['side'] == 'ahead' else 'on the ' + lm['side']}"
        for lm in summary
    )


def render_draft_prompt(
    meta: TrajectoryMetadata,
    landmarks: list[dict[str, Any]],
    styles: tuple[str, ...],
    frame_indices: list[int],
) -> str:
    guidelines = "\n\n".join(f"### Style '{s}'\n{guideline_text(s).strip()}" for s in styles)
    note = f"{len(frame_indices)} frames: frames {_ranges(frame_indices)} of {meta.n_frames}"
    return Template(prompt_text(DRAFT_PROMPT)).substitute(
        metadata=render_metadata(meta),
        landmarks=render_landmarks(landmarks),
        guidelines=guidelines,
        keys=", ".join(f'"{s}"' for s in styles),
        frame_note=note,
    )


def render_task_prompt(name: str, **values: Any) -> str:
    return Template(prompt_text(name)).substitute({k: str(v) for k, v in values.items()})


def _ranges(idx: list[int]) -> str:
    if len(idx) > 2:
        steps = {b - a for a, b in itertools.pairwise(idx)}
        if len(steps) == 1:
            return f"{idx[0]}..{idx[-1]} every {steps.pop()}"
    return ", ".join(map(str, idx))


def sample_indices(start: int, stop: int, max_frames: int) -> list[int]:
    """Up to ``max_frames`` frame indices spread evenly over [start, stop), first and last included."""
    n = stop - start
    if n <= max_frames:
        return list(range(start, stop))
    import numpy as np

    return sorted({round(v) for v in np.linspace(start, stop - 1, max_frames)})
