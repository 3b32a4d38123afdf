"""Trajectory metadata on scripted paths: the turn sequence, angles, runs, pauses and reverses are known."""

from __future__ import annotations

import numpy as np
import pytest

from lcvn_bench.annotate.metadata import MetadataConfig, compute_metadata, render_metadata
from lcvn_bench.annotate.synthetic import script_poses


def meta_of(moves, **kw):
    xy, yaw = script_poses(moves)
    return compute_metadata(xy, yaw, step_scale_m=0.25, **kw)


@pytest.mark.parametrize(
    ("moves", "expected"),
    [
        ([("fwd", 20)], []),
        ([("fwd", 10), ("turn", 90, 4), ("fwd", 10)], ["left"]),
        ([("fwd", 10), ("turn", -90, 4), ("fwd", 10)], ["right"]),
        ([("fwd", 8), ("turn", 90, 4), ("fwd", 8), ("turn", -90, 5), ("fwd", 8)], ["left", "right"]),
        (
            [
                ("fwd", 8),
                ("turn", -60, 6),
                ("fwd", 8),
                ("turn", -120, 6),
                ("fwd", 4),
                ("turn", 45, 4),
                ("fwd", 6),
            ],
            ["right", "right", "left"],
        ),
        # a turn across the +-pi wrap: heading goes from 170 deg to -100 deg (a 90 deg left)
        ([("turn", 170, 10), ("fwd", 10), ("turn", 90, 4), ("fwd", 10)], ["left", "left"]),
    ],
)
def test_turn_sequence(moves, expected):
    assert meta_of(moves).turn_sequence == expected


def test_turn_angles_positions_and_severity():
    m = meta_of(
        [
            ("fwd", 10),
            ("turn", 90, 4),
            ("fwd", 10),
            ("turn", -40, 6),
            ("fwd", 6),
            ("turn", 180, 8),
            ("fwd", 3),
        ]
    )
    angles = [t.angle_deg for t in m.turns]
    assert [round(a / 10) * 10 for a in angles] == [90, -40, 180]
    assert [t.severity for t in m.turns] == ["turn", "slight", "u-turn"]
    first = m.turns[0]
    assert 8 <= first.start_frame <= 10 and 14 <= first.end_frame <= 16
    assert first.at_m == pytest.approx(first.start_frame * 0.25, abs=1e-6)  # distance along the straight


def test_gentle_bend_is_not_a_turn_and_slow_turns_are():
    assert meta_of([("fwd", 10), ("turn", 15, 10), ("fwd", 10)]).is_straight
    slow = meta_of([("fwd", 6), ("turn", -90, 20), ("fwd", 6)])  # 4.5 deg per frame (18 deg/s)
    assert slow.turn_sequence == ["right"]


def test_pause_straights_stop_and_reverse():
    m = meta_of([("fwd", 12), ("stand", 6), ("fwd", 8), ("back", 4), ("stand", 4)])
    assert len(m.pauses) == 2
    assert m.pauses[0].start_frame == 12 and m.pauses[0].end_frame == 18
    assert m.pauses[0].duration_s == pytest.approx(1.5)
    assert m.ends_stationary
    assert len(m.reverses) == 1 and m.reverses[0].distance_m == pytest.approx(1.0)
    assert m.stop_frame == m.n_frames - 1
    assert m.path_length_m == pytest.approx((12 + 8 + 4) * 0.25)
    assert [s.distance_m for s in m.straights] == [pytest.approx(m.path_length_m)]


def test_turning_in_place_is_not_a_pause():
    xy = np.zeros((15, 2))
    yaw = np.radians(np.concatenate([np.zeros(5), np.linspace(0, 90, 6)[1:], np.full(5, 90.0)]))
    m = compute_metadata(xy, yaw, step_scale_m=0.25)
    assert m.turn_sequence == ["left"]
    assert all(not (p.start_frame < 8 < p.end_frame) for p in m.pauses)


def test_rate_from_timestamps_and_rendering():
    xy, yaw = script_poses([("fwd", 8), ("turn", -90, 4), ("fwd", 8)])
    t_ns = np.arange(len(xy)) * 500_000_000  # 2 Hz
    m = compute_metadata(xy, yaw, step_scale_m=0.25, t_ns=t_ns)
    assert m.rate_hz == pytest.approx(2.0)
    assert m.duration_s == pytest.approx((len(xy) - 1) / 2)
    text = render_metadata(m)
    assert "Turns in order: right" in text and "stop at frame" in text and "right turn of 90 deg" in text
    assert "straight" in render_metadata(meta_of([("fwd", 5)])).lower()


def test_tiny_inputs_and_config_validation():
    assert compute_metadata(np.zeros((1, 2)), np.zeros(1), step_scale_m=1.0).n_frames == 1
    with pytest.raises(Exception, match="slight_turn_deg"):
        MetadataConfig(slight_turn_deg=200, uturn_deg=150)
