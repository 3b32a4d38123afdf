"""Writers of the five raw source formats (for the demo world and for tests).

Each writer takes a ``SensorLog`` and writes one recording exactly as the real dataset lays it out,
including the quirks a reader must survive (see docs/sources.md).
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

# Writers resolve lazily: importing ``lcvn_bench.rawformats.log`` must not pull in OpenCV or h5py.
_EXPORTS = {
    "write_scand_bag": "scand",
    "write_huron_bag": "huron",
    "huron_bag_name": "huron",
    "write_tartan_drive_bag": "tartan_drive",
    "write_recon_hdf5": "recon",
    "write_recon_from_log": "recon",
    "write_not_hdf5": "recon",
    "write_go_stanford_folder": "go_stanford",
    "write_go_stanford_from_log": "go_stanford",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
