"""A small synthetic build with a blind test split (private manifest beside the release), as the
export writes it: the fixture of the tests that submit to or inspect the blind split."""

from __future__ import annotations

from pathlib import Path

from lcvn_bench.dataset.export import ExportConfig, export_dataset
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build


def write_blind_build(root: Path, frames_per_traj: int = 24) -> Path:
    """root/06_dataset (public), root/06_lcvn, root/06_private (the test answers); returns root."""
    p = write_synthetic_build(root / "in", frames_per_traj=frames_per_traj)
    split_stage(p["segments"], root / "05", instructions_path=p["instructions"])
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        root / "05",
        root / "06_dataset",
        lcvn_dir=root / "06_lcvn",
        private_dir=root / "06_private",
        config=ExportConfig(),
        build_info={"split_seed": 0},
    )
    return root
