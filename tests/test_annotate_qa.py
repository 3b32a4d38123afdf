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
