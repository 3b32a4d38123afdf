"""Automatic QA of drafts against the trajectory they describe.

Each check returns flags ``"code: message"`` (the code is stable and machine-readable; the message
tells a reviewer what is wrong). Checks: turn directions and their order, hallucinated / missing
turns, the stop, backwards motion, landmark grounding (landmark style), length bounds per style and
truncation. Positional phrases ("on your left", "to the right of the door") are not turns.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

from lcvn_bench.annotate.metadata import TrajectoryMetadata

#: Flag codes and what they mean (docs/annotation.md lists the same).
CODES: dict[str, str] = {
    "empty": "the draft has no text",
    "truncated": "the draft does not end with a full sentence",
    "length_short": "fewer words than the style's lower bound",
    "length_long": "more words than the style's upper bound",
    "turn_hallucinated": "the draft names a turn but the path is straight",
    "turn_extra": "the draft names more turns than the path makes",
    "turn_missing": "the path makes a clear turn the draft does not name",
    "turn_direction": "a turn's direction contradicts the path (left vs right)",
    "turn_order": "the draft's turns are in a different order from the path's",
    "stop_missing": "the draft does not say where to stop",
    "reverse_as_forward": "the path moves backwards but the draft only describes forward motion",
    "reverse_hallucinated": "the draft describes backing up but the path never moves backwards",
    "landmark_missing": "the landmark-style draft names none of the segment's landmarks",
    "landmark_unseen": "the draft names a known landmark that was not detected in the segment",
}


@dataclass(frozen=True)
class QAConfig:
    # Word-count bounds per style: the paper's examples are 9-16 (concise), 45-60 (intricate) and
    # 17-27 (landmark) words; the bounds leave room either side.
    concise_words: tuple[int, int] = (4, 30)
    intricate_words: tuple[int, int] = (18, 110)
    landmark_words: tuple[int, int] = (8, 60)
    major_turn_deg: float = 45.0  # turns at least this sharp must be named; gentler ones may be
    require_stop: bool = True  # every route ends: the paper's instructions all say where to stop
    min_reverse_m: float = 0.5  # backwards stretches shorter than this need no mention

    def words(self, style: str) -> tuple[int, int]:
        return {"concise": self.concise_words, "intricate": self.intricate_words}.get(
            style, self.landmark_words
        )


_VERB = (
    r"(?:turn|turns|turning|bear|bears|bearing|veer|veers|veering|swing|swings|hang|make|makes|making|"
    r"take|takes|taking|go|goes|head|heads|heading|keep|curve|curves)"
)
_TURN_RE = re.compile(
    rf"\b(?P<uturn>u-?\s?turn|turn(?:s|ing)?\s+(?:a)?round|turn(?:s|ing)?\s+back)\b"
    rf"|\b{_VERB}\s+(?:a\s+|an\s+)?(?:(?:slight(?:ly)?|sharp(?:ly)?|hard|gentle|quick)\s+)?"
    rf"(?:to\s+(?:the|your)\s+)?(?P<dir1>left|right)(?:\s*-?\s*hand)?(?:\s+turn)?\b"
    rf"|\b(?P<dir2>left|right)(?:\s*-?\s*hand)?\s+turn\b"
)
_STOP_RE = re.compile(
    r"\b(?:stop|stops|stopping|halt|halts|come to (?:a )?(?:stop|rest|halt)|end (?:up|there|here)|"
    r"wait there|finish|arrive|arriving)\b"
)
_REVERSE_RE = re.compile(
    r"\b(?:back(?:s|ing)? up|reverse|reversing|backwards?|move back|step back|moving back)\b"
)
_WORD_RE = re.compile(r"[A-Za-z0-9'’-]+")


def mentioned_turns(text: str) -> list[str]:
    """Turn mentions in order: 'left', 'right' or 'around' (u-turn)."""
    out = []
    for m in _TURN_RE.finditer(text.lower()):
        out.append("around" if m.group("uturn") else (m.group("dir1") or m.group("dir2")))
    return out


def _matches(said: str, turn: Any) -> bool:
    if said == "around":
        return bool(turn.severity == "u-turn")
    return bool(said == turn.direction)


def _align(said: list[str], turns: Sequence[Any], required: list[bool]) -> bool:
    """Can the mentioned turns be matched, in order, to path turns so that every required one is named?"""

    @cache
    def ok(i: int, j: int) -> bool:
        if i == len(said):
            return not any(required[j:])
        if j == len(turns):
            return False
        if _matches(said[i], turns[j]) and ok(i + 1, j + 1):
            return True
        return not required[j] and ok(i, j + 1)

    return ok(0, 0)


def _seq(items: Iterable[str]) -> str:
    items = list(items)
    return " then ".join(items) if items else "nothing"


def check_turns(text: str, meta: TrajectoryMetadata, config: QAConfig = QAConfig()) -> list[str]:
    said = mentioned_turns(text)
    turns = list(meta.turns)
    required = [abs(t.angle_deg) >= config.major_turn_deg for t in turns]
    if _align(said, turns, required):
        return []
    path_all = [t.direction for t in turns]
    path_req = [t.direction for t, r in zip(turns, required, strict=True) if r]
    said_txt = _seq(said)
    if not turns:
        return [f"turn_hallucinated: draft says {said_txt}, but the path is straight"]
    if not said:
        return [f"turn_missing: draft names no turn, path turns {_seq(path_req)}"]
    if len(said) > len(turns):
        return [f"turn_extra: draft says {said_txt}, path turns only {_seq(path_all)}"]
    if len(said) < len(path_req):
        # Same directions in the same order as part of the path: a turn was left out.
        return [f"turn_missing: draft says {said_txt}, path turns {_seq(path_req)}"]
    ref = path_req if len(said) == len(path_req) else path_all[: len(said)]
    if len(said) == len(path_all):
        ref = path_all
    if sorted(said) == sorted(ref) and said != ref:
        return [f"turn_order: draft says {said_txt}, path turns {_seq(ref)}"]
    return [f"turn_direction: draft says {said_txt}, path turns {_seq(path_all)}"]


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9 ]+", " ", name.lower().replace("-", " ")).strip()


def _mentions(text_norm: str, name: str) -> bool:
    """Does the normalised text name ``name``: its head noun (or the plural) as a word?

    (The whole phrase can only appear where its head word does, so the head decides.)
    """
    words = _norm(name).split()
    if not words:
        return False
    if f" {' '.join(words)} " in text_norm:
        return True
    head = words[-1]
    return bool(re.search(rf"\b{re.escape(head)}(?:e?s)?\b", text_norm))


class LandmarkVocabulary:
    """Every landmark name of a build, indexed by head noun once: a draft is checked against it by
    looking up its own words, so the cost per draft does not grow with the size of the vocabulary
    (open-vocabulary VLM landmarks reach thousands of names at full size)."""

    def __init__(self, names: Iterable[str]) -> None:
        self.names = list(dict.fromkeys(names))
        self.heads: dict[str, list[int]] = {}
        for k, n in enumerate(self.names):
            words = _norm(n).split()
            if words:
                self.heads.setdefault(words[-1], []).append(k)

    def mentioned(self, text_norm: str) -> list[str]:
        """The names whose head noun (or its plural) is a word of the text, in vocabulary order."""
        hits: set[int] = set()
        for w in set(text_norm.split()):
            for head in {w, w[:-1] if w.endswith("s") else w, w[:-2] if w.endswith("es") else w}:
                hits.update(self.heads.get(head, ()))
        return [self.names[k] for k in sorted(hits)]


def check_landmarks(
    text: str,
    style: str,
    landmarks: Sequence[dict[str, Any]],
    vocabulary: Iterable[str] | LandmarkVocabulary,
) -> list[str]:
    norm = f" {_norm(text)} "
    seen = [lm["name"] for lm in landmarks]
    flags = []
    if style == "landmark":
        if not seen:
            flags.append(
                "landmark_missing: no landmark was detected in this segment; add one seen in the frames"
            )
        elif not any(_mentions(norm, n) for n in seen):
            flags.append(f"landmark_missing: draft names none of the detected landmarks ({', '.join(seen)})")
        seen_heads = {_norm(n).split()[-1] for n in seen if _norm(n)}
        vocab = vocabulary if isinstance(vocabulary, LandmarkVocabulary) else LandmarkVocabulary(vocabulary)
        unseen = [
            n for n in vocab.mentioned(norm) if n not in seen and _norm(n).split()[-1] not in seen_heads
        ]
        if unseen:
            flags.append(f"landmark_unseen: draft names {', '.join(unseen)}, not detected in this segment")
    return flags


def check_draft(
    text: str | None,
    style: str,
    meta: TrajectoryMetadata,
    landmarks: Sequence[dict[str, Any]] = (),
    *,
    vocabulary: Iterable[str] | LandmarkVocabulary = (),
    config: QAConfig = QAConfig(),
) -> list[str]:
    """All QA flags of one draft (an empty list when it passes)."""
    text = (text or "").strip()
    if not text:
        return ["empty: the draft has no text"]
    flags: list[str] = []
    if text[-1] not in ".!?\"'”)":
        flags.append("truncated: draft does not end with a full sentence")
    n_words = len(_WORD_RE.findall(text))
    lo, hi = config.words(style)
    if n_words < lo:
        flags.append(f"length_short: {n_words} words, the {style} style needs at least {lo}")
    elif n_words > hi:
        flags.append(f"length_long: {n_words} words, the {style} style allows at most {hi}")
    flags += check_turns(text, meta, config)
    low = text.lower()
    if config.require_stop and not _STOP_RE.search(low):
        flags.append("stop_missing: the route ends but the draft never says where to stop")
    back = sum(r.distance_m for r in meta.reverses if r.distance_m >= config.min_reverse_m)
    says_back = bool(_REVERSE_RE.search(low))
    if back > 0 and not says_back:
        flags.append(
            f"reverse_as_forward: path moves backwards {back:.1f} m, draft describes only forward motion"
        )
    elif says_back and not meta.reverses:
        flags.append("reverse_hallucinated: draft describes backing up, the path never moves backwards")
    flags += check_landmarks(text, style, landmarks, vocabulary)
    return flags


def flag_codes(flags: Iterable[str]) -> list[str]:
    return [f.split(":", 1)[0] for f in flags]
