"""The released LCVN folder format (``{split}/{trajectory_id}/0..n.jpg + traj_data.pkl``).

The stable import path for other stages; the code lives in ``lcvn_bench.lcvnfmt``. See
docs/lcvn-format.md.
"""

from __future__ import annotations

from lcvn_bench.lcvnfmt.common import infer_recording_id, infer_source
from lcvn_bench.lcvnfmt.importer import ImportConfig, ImportReport, import_lcvn
from lcvn_bench.lcvnfmt.read import LcvnFolderReport, read_split, scan_split, validate_split
from lcvn_bench.lcvnfmt.write import WriteReport, traj_pickle, write_split

__all__ = [
    "ImportConfig",
    "ImportReport",
    "LcvnFolderReport",
    "WriteReport",
    "import_lcvn",
    "infer_recording_id",
    "infer_source",
    "read_split",
    "scan_split",
    "traj_pickle",
    "validate_split",
    "write_split",
]
