"""Automatic QA on handcrafted good and bad drafts (the paper's examples among the good ones)."""

from __future__ import annotations

import pytest

from lcvn_bench.annotate.metadata import compute_metadata
from lcvn_bench.annotate.qa import check_draft, flag_codes, mentioned_turns
from lcvn_bench.annotate.synthetic import script_poses


def meta(moves):
    xy, yaw = script_poses(moves)
    return compute_metadata(xy, yaw, step_scale_m=0.25)


STRAIGHT = meta([("fwd", 30)])
LEFT = meta([("fwd", 12), ("turn", 90, 4), ("fwd", 10)])
LEFT_RIGHT = meta([("fwd", 10), ("turn", 90, 4), ("fwd", 10), ("turn", -90, 4), ("fwd", 8)])
BACK = meta([("fwd", 10), ("back", 6)])
LMS = [
    {"name": "red stall", "first_frame": 2, "last_frame": 20, "n_frames": 10, "side": "right"},
    {"name": "gray door", "first_frame": 5, "last_frame": 9, "n_frames": 4, "side": "ahead"},
]
VOCAB = ["red stall", "gray door", "green tree", "blue bench"]


def codes(text, style, m, lms=(), vocab=VOCAB):
    return flag_codes(check_draft(text, style, m, lms, vocabulary=vocab))


@pytest.mark.parametrize(
    ("text", "style", "m", "lms"),
    [
        ("Walk straight ahead and stop at the intersection.", "concise", STRAIGHT, ()),
        ("Walk straight ahead, turn left at the first corner, and stop along the wall.", "concise", LEFT, ()),
        (
            "Walk along the sidewalk until you reach a red stall ahead, and stop in front of it.",
            "landmark",
            STRAIGHT,
            LMS,
        ),
        (
            "Walk straight down the corridor, passing a glass-walled office on your left. Continue until you "
            "reach a gray door, then turn left and stop along the wall on your left.",
            "landmark",
            LEFT,
            LMS,
        ),
        (
            "You are on a wide sidewalk lined with trees on both sides. A pedestrian is approaching from the "
            "front. Continue walking until a red stall appears on your right, with three people gathered "
            "around "
            "it, and stop in front of the stall.",
            "intricate",
            STRAIGHT,
            LMS,
        ),
        (
            "Go forward, make a left turn, keep going, then take a right and come to a stop.",
            "concise",
            LEFT_RIGHT,
            (),
        ),
        ("Walk ahead a few steps, then back up a little and stop.", "concise", BACK, ()),
    ],
)
def test_good_drafts_pass(text, style, m, lms):
    assert check_draft(text, style, m, lms, vocabulary=VOCAB) == []


def test_positional_left_right_is_not_a_turn():
    assert mentioned_turns("passing a glass-walled office on your left, the door to the right of it") == []
    assert mentioned_turns("Turn left, make a right turn, take a sharp left, then turn around.") == [
        "left",
        "right",
        "left",
        "around",
    ]
    assert mentioned_turns("a left turn follows, then bear right") == ["left", "right"]


def test_turn_errors():
    flags = check_draft("Turn right then turn left and stop.", "concise", LEFT_RIGHT)
    assert flag_codes(flags) == ["turn_order"]
    assert "left then right" in flags[0]
    assert codes("Walk ahead, turn right and stop.", "concise", LEFT) == ["turn_direction"]
    assert codes("Walk ahead, turn left, and stop there now.", "concise", STRAIGHT) == ["turn_hallucinated"]
    assert codes("Walk straight ahead and stop by the wall.", "concise", LEFT) == ["turn_missing"]
    assert codes("Turn left and then stop near the wall.", "concise", LEFT_RIGHT) == ["turn_missing"]
    assert codes("Turn left, turn right, turn left and stop.", "concise", LEFT_RIGHT) == ["turn_extra"]


def test_stop_reverse_length_truncation():
    assert codes("Walk straight ahead along the corridor.", "concise", STRAIGHT) == ["stop_missing"]
    assert codes("Walk ahead for a while and then stop.", "concise", BACK) == ["reverse_as_forward"]
    assert codes("Back up a few meters and stop.", "concise", STRAIGHT) == ["reverse_hallucinated"]
    assert codes("Stop.", "concise", STRAIGHT) == ["length_short"]
    long_text = "Walk straight ahead past the trees and the benches. " * 12 + "Then stop."
    assert codes(long_text, "concise", STRAIGHT) == ["length_long"]
    assert "truncated" in codes("Walk straight ahead and then at the end you", "concise", STRAIGHT)
    assert codes("", "concise", STRAIGHT) == ["empty"]


def test_landmark_checks():
    assert codes("Walk straight ahead along the path and stop there.", "landmark", STRAIGHT, LMS) == [
        "landmark_missing"
    ]
    assert codes("Walk straight ahead along the path and stop there.", "landmark", STRAIGHT, ()) == [
        "landmark_missing"
    ]
    flags = check_draft(
        "Walk toward the green tree and stop in front of the red stall.",
        "landmark",
        STRAIGHT,
        LMS,
        vocabulary=VOCAB,
    )
    assert flag_codes(flags) == ["landmark_unseen"] and "green tree" in flags[0]
    # the concise style needs no landmark
    assert codes("Walk straight ahead and stop.", "concise", STRAIGHT, LMS) == []


def test_vocabulary_lookup_matches_a_scan_of_every_name():
    """The indexed vocabulary finds exactly what testing every name with a regex finds."""
    import random
    import re

    from lcvn_bench.annotate.qa import LandmarkVocabulary, _norm, check_landmarks

    def scan(text, seen, names):  # the rule written out: head noun or its plural, as a word
        norm = f" {_norm(text)} "
        heads_seen = {_norm(n).split()[-1] for n in seen if _norm(n)}
        out = []
        for n in dict.fromkeys(names):
            words = _norm(n).split()
            if n in seen or not words or words[-1] in heads_seen:
                continue
            if re.search(rf"\b{re.escape(words[-1])}(?:e?s)?\b", norm):
                out.append(n)
        return out

    rng = random.Random(7)
    nouns = ["door", "box", "bench", "tree", "stall", "sign", "bus", "glass", "class", "cart"]
    adjs = ["red", "gray", "big", "old", "blue-green", "tall"]
    names = [f"{a} {n}" for a in adjs for n in nouns] + ["door", "Bus-Stop", "glass office", "!!"]
    vocab = LandmarkVocabulary(names)
    fillers = ["walk", "to", "the", "stop", "left", "boxes", "doors", "buses", "glasses", "classes", "carts"]
    for _ in range(300):
        words = [rng.choice(fillers + nouns + adjs) for _ in range(rng.randint(3, 14))]
        text = " ".join(words).capitalize() + "."
        seen = [{"name": n} for n in rng.sample(names, rng.randint(0, 3))]
        got = check_landmarks(text, "landmark", seen, vocab)
        assert got == check_landmarks(text, "landmark", seen, names)  # plain list: same answer
        want = scan(text, [s["name"] for s in seen], names)
        unseen = [f for f in got if f.startswith("landmark_unseen")]
        assert unseen == ([f"landmark_unseen: draft names {', '.join(want)}, not detected in this segment"]
                          if want else []), text  # fmt: skip
