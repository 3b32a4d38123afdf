"""The training-scale demo: more routes, same generator, every copy in its source's layout."""

from __future__ import annotations

from pathlib import Path

import pytest

from lcvn_bench.demo.tree import DEFAULT_RECORDINGS, training_scale_plan
from lcvn_bench.errors import UsageError
from lcvn_bench.sources.registry import match_layout


def test_one_route_is_the_default_tree() -> None:
    assert training_scale_plan(1) == list(enumerate(DEFAULT_RECORDINGS))


def test_copies_get_new_seeds_and_unique_paths_in_their_layout(tmp_path: Path) -> None:
    plan = training_scale_plan(3)
    broken = [s for s in DEFAULT_RECORDINGS if {"not_hdf5", "no_pickle"} & set(s.quirks)]
    regular = [s for s in DEFAULT_RECORDINGS if s not in broken]
    assert len(plan) == len(broken) + 3 * len(regular)
    assert len({i for i, _ in plan}) == len(plan)  # every recording its own seed index
    assert len({(s.source, s.rel_path) for _, s in plan}) == len(plan)
    assert sum("ros2_copies" in s.quirks for _, s in plan) == 1  # one set of ROS2 copies, as by default
    for _, spec in plan:
        if spec in broken:  # kept under its default path: the build's warnings stay the default's
            continue
        # place an empty file / folder where the copy goes: the layout rules must name its source
        target = tmp_path / spec.source / spec.rel_path
        target.parent.mkdir(parents=True, exist_ok=True)
        if spec.source == "go_stanford":
            target.mkdir()
            (target / "0.jpg").write_bytes(b"")
        else:
            target.write_bytes(b"")
        assert match_layout(target, check_topics=False)[0] == spec.source, spec.rel_path


def test_bad_route_counts_are_refused() -> None:
    with pytest.raises(UsageError):
        training_scale_plan(0)
    with pytest.raises(UsageError):
        training_scale_plan(100)
