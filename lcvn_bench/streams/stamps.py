"""Header stamps: which topics' stamps can be trusted as a clock, and where they cut a trajectory.

Sampling always runs on record time (when the recorder received a message). Header stamps are a
second clock set by the publisher; real odometry often has a *frozen* stamp (one value for every
message, or mostly repeats) or one *far* from record time (a robot clock hundreds of days off).
``diagnose`` finds those cases per topic; ``IngestConfig.stamps`` decides what they do:

- ``"record"``: header stamps are ignored.
- ``"header"``: every new message's stamp must advance (a repeat cuts as ``frozen_stamp``, a step
  back as ``nonmonotonic_stamp``), whatever the topic's stamps look like.
- ``"auto"`` (default): as ``"header"`` for topics whose stamps look like a clock; a topic whose
  stamps are frozen or far off is reported and left on record time (not checked), so a recording
  with frozen odometry stamps still yields its trajectories.

The two clocks must also agree with each other (``skewed_samples``, modes ``"header"`` and
``"auto"``): a message whose header-minus-record offset is more than ``max_clock_skew_s`` from its
topic's median offset was recorded at the wrong time (a block of odometry recorded 5 s early is
sampled 5 s too soon: poses from the future, a jump of metres in one step). Its samples are dropped
as ``clock_skew`` and the report says how many and by how much. A frozen topic is not checked (its
offset grows with time by construction); a far-off one is (a constant offset is still a clock).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

OK = ""

#: A topic whose repeated stamps make up at least this share of its new-message steps is frozen.
FROZEN_SHARE = 0.5
#: A topic whose median |header - record| exceeds this many seconds is far off (not the same clock).
FAR_OFF_S = 3600.0


@dataclass(frozen=True)
class StampFinding:
    """Why a topic's header stamps are not a clock."""

    role: str  # "image" or "pose"
    topic: str
    problem: str  # "frozen" or "far_off"
    detail: str

    def line(self, used_record_time: bool) -> str:
        tail = "record time used" if used_record_time else "checked anyway (stamps='header')"
        return f"{self.role} topic {self.topic}: header stamps {self.detail}; {tail}"


def _distinct_messages(
    ordinals: NDArray[np.int64], *arrays: NDArray[np.int64]
) -> tuple[NDArray[np.int64], ...]:
    """The rows of ``arrays`` where a new message starts (ordinal >= 0 and different from before)."""
    o = np.asarray(ordinals, dtype=np.int64)
    if not len(o):
        return tuple(np.zeros(0, dtype=np.int64) for _ in arrays)
    new = np.ones(len(o), dtype=bool)
    new[1:] = o[1:] != o[:-1]
    new &= o >= 0
    return tuple(np.asarray(a, dtype=np.int64)[new] for a in arrays)


def diagnose(
    role: str,
    topic: str,
    ordinals: NDArray[np.int64],
    stamps_ns: NDArray[np.int64],
    record_ns: NDArray[np.int64],
) -> StampFinding | None:
    """Whether a topic's header stamps (of the sampled messages) are frozen or far off record time.

    Zero stamps (never set by the publisher) are not a clock either, but they are not checked
    anywhere, so they are not reported.
    """
    stamps, record = _distinct_messages(ordinals, stamps_ns, record_ns)
    set_ = stamps != 0
    stamps, record = stamps[set_], record[set_]
    if len(stamps) < 2:
        return None
    repeats = int(np.sum(stamps[1:] == stamps[:-1]))
    if repeats >= FROZEN_SHARE * (len(stamps) - 1):
        distinct = len(np.unique(stamps))
        what = "one value" if distinct == 1 else f"{distinct} distinct values"
        return StampFinding(
            role, topic, "frozen", f"frozen ({what} for {len(stamps)} sampled messages, {repeats} repeats)"
        )
    offset_s = float(np.median(np.abs(stamps - record))) / 1e9
    if offset_s > FAR_OFF_S:
        days = offset_s / 86400
        return StampFinding(
            role, topic, "far_off", f"far from record time (median offset {offset_s:.0f} s = {days:.1f} days)"
        )
    return None


def stamp_step_reasons(ordinals: NDArray[np.int64], stamps_ns: NDArray[np.int64]) -> list[str]:
    """Per step: "frozen_stamp" / "nonmonotonic_stamp" when a new message's header stamp does not
    advance past the previous sample's message, else "". A repeated message (same ordinal) is not a
    stamp problem, and zero stamps (publisher never set them) are not checked.
    """
    out = []
    for k in range(len(ordinals) - 1):
        o0, o1, s0, s1 = ordinals[k], ordinals[k + 1], stamps_ns[k], stamps_ns[k + 1]
        if o0 < 0 or o1 < 0 or o0 == o1 or s0 == 0 or s1 == 0:
            out.append(OK)
        elif s1 == s0:
            out.append("frozen_stamp")
        elif s1 < s0:
            out.append("nonmonotonic_stamp")
        else:
            out.append(OK)
    return out


def checked_step_reasons(
    mode: str,
    role: str,
    topic: str,
    ordinals: NDArray[np.int64],
    stamps_ns: NDArray[np.int64],
    record_ns: NDArray[np.int64],
) -> tuple[list[str], str | None]:
    """(step reasons from this topic's stamps under ``mode``, the report line of a finding or None)."""
    n_steps = max(len(ordinals) - 1, 0)
    if mode == "record":
        return [OK] * n_steps, None
    finding = diagnose(role, topic, ordinals, stamps_ns, record_ns)
    if finding is not None and mode == "auto":
        return [OK] * n_steps, finding.line(used_record_time=True)
    note = finding.line(used_record_time=False) if finding is not None else None
    return stamp_step_reasons(ordinals, stamps_ns), note


def skewed_samples(
    mode: str,
    role: str,
    topic: str,
    ordinals: NDArray[np.int64],
    stamps_ns: NDArray[np.int64],
    record_ns: NDArray[np.int64],
    tolerance_ns: int,
) -> tuple[NDArray[np.bool_], str | None]:
    """(per sample: its message's header and record clocks disagree by more than ``tolerance_ns``
    beyond the topic's median offset, the report line when any does). ``tolerance_ns`` 0: no check."""
    o = np.asarray(ordinals, dtype=np.int64)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    record = np.asarray(record_ns, dtype=np.int64)
    none = np.zeros(len(o), dtype=bool)
    if mode == "record" or tolerance_ns <= 0 or len(o) < 2:
        return none, None
    finding = diagnose(role, topic, o, stamps, record)
    if finding is not None and finding.problem == "frozen":
        return none, None
    s_d, r_d = _distinct_messages(o, stamps, record)
    set_ = s_d != 0
    if int(np.sum(set_)) < 2:
        return none, None
    median = int(np.median(s_d[set_] - r_d[set_]))
    deviation = np.abs((stamps - record) - median)
    skewed = (o >= 0) & (stamps != 0) & (deviation > tolerance_ns)
    if not skewed.any():
        return none, None
    worst = float(deviation[skewed].max()) / 1e9
    messages = len(np.unique(o[skewed]))
    return skewed, (
        f"{role} topic {topic}: {messages} message(s) recorded up to {worst:.2f} s off their header "
        f"stamps (beyond max_clock_skew_s {tolerance_ns / 1e9:g} s of the median offset "
        f"{median / 1e9:.2f} s); {int(skewed.sum())} sample(s) dropped as clock_skew"
    )
