"""The Hugging Face ``datasets`` view of an exported dataset."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError
from lcvn_bench.optional import require


def load_lcvn(dataset_dir: str | Path, **kwargs: Any) -> Any:
    """``datasets.DatasetDict`` of an exported dataset folder (frames decode as ``List(Image())``).

    The folder's README.md card names the splits and the features, so this is exactly
    ``datasets.load_dataset(dataset_dir)``; a pushed copy loads the same way by its repo id.
    """
    d = Path(dataset_dir)
    if not (d / "README.md").is_file() or not (d / "data").is_dir():
        raise UsageError(
            f"{d}: not an exported dataset (README.md + data/ expected)", hint="run lcvn-bench export"
        )
    datasets = require("datasets", extra="hub", purpose="loading the dataset with Hugging Face datasets")
    return datasets.load_dataset(str(d), **kwargs)
