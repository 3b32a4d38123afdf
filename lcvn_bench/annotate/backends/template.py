"""Offline rule-based drafter: natural, varied sentences in the three styles from the trajectory
metadata and the pre-extracted landmarks, with no model. It is the default backend, so a build runs
end to end without a GPU; its drafts are what human reviewers start from when no VLM is available.

Variation is seeded by the segment id, so the same segment always gets the same draft and
neighbouring segments read differently.
"""

from __future__ import annotations

import json
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult, parse_output
from lcvn_bench.hashing import sha256_bytes

_STRAIGHT = ("walk straight ahead", "go straight", "head forward", "proceed straight", "keep going forward")
_CONTINUE = ("continue straight", "keep walking forward", "carry on straight", "continue forward")
_TURN = ("turn {d}", "make a {d} turn", "take a {d} turn", "turn {d}")
_SLIGHT = ("bear {d}", "veer slightly {d}", "bear {d}")
_UTURN = ("turn around", "make a U-turn")
_STOP = ("stop", "come to a stop", "stop there")
_REVERSE = ("back up for about {m}", "move backwards about {m}")
_PAUSE = ("pause for a moment", "wait briefly")
_ORDINAL = ("first", "second", "third", "fourth", "fifth")


def _metres(d: float) -> str:
    d = max(1.0, round(d))
    return "one meter" if d == 1 else f"{d:.0f} meters"


def _seconds(t: float) -> str:
    t = max(1.0, round(t))
    return "one second" if t == 1 else f"{t:.0f} seconds"


def _article(name: str) -> str:
    return ("an " if name[:1].lower() in "aeiou" else "a ") + name


def _side(lm: dict[str, Any]) -> str:
    side = lm.get("side", "ahead")
    return "ahead" if side == "ahead" else f"on your {side}"


class _Writer:
    def __init__(self, meta: dict[str, Any], landmarks: list[dict[str, Any]], rng: random.Random) -> None:
        self.meta = meta
        self.lms = sorted(landmarks, key=lambda lm: (lm["first_frame"], lm["name"]))
        self.rng = rng
        self.named: set[str] = set()

    def pick(self, options: Sequence[str]) -> str:
        return self.rng.choice(list(options))

    def ref(self, name: str) -> str:
        """'a red stall' the first time, 'the red stall' afterwards."""
        if name in self.named:
            return "the " + name
        self.named.add(name)
        return _article(name)

    def landmark_near(self, frame: int, before: int = 8, after: int = 2) -> dict[str, Any] | None:
        near = [
            lm for lm in self.lms if lm["first_frame"] - after <= frame and lm["last_frame"] >= frame - before
        ]
        return max(near, key=lambda lm: lm["n_frames"]) if near else None

    def events(self) -> list[tuple[str, dict[str, Any]]]:
        m = self.meta
        items: list[tuple[int, int, str, dict[str, Any]]] = []
        items += [(s["start_frame"], 0, "straight", s) for s in m["straights"] if s["distance_m"] >= 0.5]
        items += [(t["start_frame"], 1, "turn", t) for t in m["turns"]]
        items += [(p["start_frame"], 2, "pause", p) for p in m["pauses"] if p["end_frame"] < m["stop_frame"]]
        items += [(r["start_frame"], 3, "reverse", r) for r in m["reverses"]]
        items.sort(key=lambda it: (it[0], it[1]))
        # A reverse stretch replaces the straight run it lies in (never call backing up "forward").
        out: list[tuple[str, dict[str, Any]]] = []
        for _f, _o, kind, ev in items:
            if kind == "straight" and any(
                r["start_frame"] <= ev["end_frame"]
                and r["end_frame"] >= ev["start_frame"]
                and r["distance_m"] >= 0.5 * ev["distance_m"]
                for r in m["reverses"]
            ):
                continue
            out.append((kind, ev))
        return out

    def turn_phrase(self, t: dict[str, Any], k: int, where: str) -> str:
        d = t["direction"]
        if t["severity"] == "u-turn":
            return self.pick(_UTURN)
        if t["severity"] == "slight":
            return self.pick(_SLIGHT).format(d=d)
        verb = self.pick(_TURN).format(d=d)
        if where == "landmark":
            lm = self.landmark_near(t["start_frame"])
            if lm is not None:
                return self.pick(("at {lm}, {v}", "when you reach {lm}, {v}")).format(
                    lm=self.ref(lm["name"]), v=verb
                )
        if where in ("corner", "landmark"):
            return f"{verb} at the {_ORDINAL[min(k, 4)]} corner" if self.rng.random() < 0.5 else verb
        if where == "plain":
            return verb
        return f"{verb} after about {_metres(t['at_m'])}" if t["at_m"] >= 2 else verb

    def stop_landmark(self) -> dict[str, Any] | None:
        end = self.meta["stop_frame"]
        return self.landmark_near(end, before=max(4, self.meta["n_frames"] // 4), after=0)

    def stop_phrase(self, style: str) -> str:
        stop = self.pick(_STOP)
        lm = self.stop_landmark()
        if lm is not None and style != "concise":
            return self.pick(
                ("stop in front of {lm}", "stop next to {lm}", "come to a stop beside {lm}")
            ).format(lm=self.ref(lm["name"]))
        return stop

    def route(self, style: str) -> list[str]:
        clauses: list[str] = []
        n_turns = 0
        first_straight = True
        said_distance = False  # the previous clause gave a distance: the next turn needs none
        stop_lm = self.stop_landmark()
        for kind, ev in self.events():
            if kind == "straight":
                verb = self.pick(_STRAIGHT if first_straight else _CONTINUE)
                first_straight = False
                if style == "landmark":
                    passing = [
                        lm
                        for lm in self.lms
                        if ev["start_frame"] <= lm["first_frame"] <= ev["end_frame"]
                        and lm["name"] not in self.named
                        and (stop_lm is None or lm["name"] != stop_lm["name"])  # kept for the stop
                    ]
                    if passing:
                        lm = passing[0]
                        if lm["side"] == "ahead":
                            verb += f" toward {self.ref(lm['name'])}"
                        else:
                            verb += f", passing {self.ref(lm['name'])} {_side(lm)}"
                        clauses.append(verb)
                        said_distance = False
                        continue
                said_distance = ev["distance_m"] >= 2 and (style == "intricate" or self.rng.random() < 0.5)
                if said_distance:
                    verb += f" for about {_metres(ev['distance_m'])}"
                clauses.append(verb)
            elif kind == "turn":
                where = {"concise": "corner", "landmark": "landmark"}.get(style, "distance")
                clauses.append(self.turn_phrase(ev, n_turns, "plain" if said_distance else where))
                said_distance = False
                n_turns += 1
            elif kind == "pause" and style == "intricate":
                clauses.append(self.pick(_PAUSE))
            elif kind == "reverse":
                clauses.append(self.pick(_REVERSE).format(m=_metres(ev["distance_m"])))
        if not clauses:
            clauses.append("stay where you are")
        return clauses

    def join(self, clauses: list[str], stop: str) -> str:
        parts = [*clauses, stop]
        if len(parts) == 2:
            text = f"{parts[0]} and {parts[1]}"
        else:
            text = ", ".join(parts[:-1]) + self.pick((", and ", ", then ")) + parts[-1]
        return text[0].upper() + text[1:] + "."

    def concise(self) -> str:
        return self.join(self.route("concise"), self.stop_phrase("concise"))

    def landmark(self) -> str:
        return self.join(self.route("landmark"), self.stop_phrase("landmark"))

    def intricate(self) -> str:
        sentences = []
        scene = [lm for lm in self.lms if lm["n_frames"] >= 2][:3]
        if scene:
            first = scene[0]
            sentences.append(
                self.pick(("You will see {lm} {side}.", "Along the way, {lm} appears {side}.")).format(
                    lm=self.ref(first["name"]), side=_side(first)
                )
            )
            lead = ["Further on", "A little later", "Then"]
            for i, lm in enumerate(scene[1:]):
                sentences.append(f"{lead[i % 3]}, {self.ref(lm['name'])} comes into view {_side(lm)}.")
        elif (at_stop := self.stop_landmark()) is not None:
            # the stop names a landmark: the scene sentence must not say there is nothing to see
            until = self.ref(at_stop["name"])
            sentences.append(f"Little stands out along the way until {until} near the end.")
        else:
            sentences.append(
                self.pick(
                    (
                        "You are on an open path with no distinctive objects nearby.",
                        "The way ahead is plain, with nothing distinctive in view.",
                    )
                )
            )
        route = self.route("intricate")
        stop = self.stop_phrase("intricate")
        sentences.append(self.join(route, stop))
        m = self.meta
        sentences.append(
            f"The whole route is about {_metres(m['path_length_m'])} long and takes about "
            f"{_seconds(m['duration_s'])}."
        )
        return " ".join(sentences)


def draft_texts(context: dict[str, Any], seed_key: str) -> dict[str, str]:
    """The template drafts for the requested styles of one segment."""
    out = {}
    for style in context["styles"]:
        seed = int(sha256_bytes(f"{seed_key}\x00{style}".encode())[:12], 16)
        writer = _Writer(context["metadata"], list(context.get("landmarks", [])), random.Random(seed))
        out[style] = getattr(writer, style)()
    return out


@dataclass
class TemplateBackend:
    """The offline drafter (no model): metadata + landmarks -> three-style sentences."""

    name: str = "template"
    model_id: str = "template-v1"

    def generate_json(self, requests: Sequence[BackendRequest]) -> list[BackendResult]:
        results = []
        for req in requests:
            if req.task != "draft":
                results.append(
                    BackendResult(text="", error=f"the template backend cannot do task '{req.task}'")
                )
                continue
            text = json.dumps(draft_texts(req.context, req.item_id))
            results.append(parse_output(text, req.schema))
        return results
