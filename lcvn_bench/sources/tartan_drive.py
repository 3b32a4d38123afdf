"""TartanDrive 1.0: ``<date>_heightmaps_<n>/<date>_<k>.bag``, raw ``bgr8`` 1024x512 images at 20 Hz.

The odometry orientation is rotated -90 degrees from the driving direction, so +pi/2 is added to
its yaw (without it nearly every step looks backwards). The 2:1 frames are centre-cropped to the
output aspect by default (``IngestConfig.tartan_geometry="crop"``); ``"squeeze"`` resizes the whole
frame as the reference does. Ids: ``<archive>_<stem>_<i>``.
"""

from __future__ import annotations

from dataclasses import dataclass

from lcvn_bench.sources._bagsource import BagSourceReader
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.specs import SPECS
from lcvn_bench.streams.config import IngestConfig

SPEC = SPECS["tartan_drive"]

PRESET = BagPreset(
    name=SPEC.name,
    image_topics=SPEC.image_topics,
    pose_topics=SPEC.pose_topics,
    yaw_offset_rad=SPEC.yaw_offset_rad,
    mean_step_m=SPEC.mean_step_m,
    id_prefix=None,  # the archive folder
)


@dataclass(frozen=True)
class TartanDriveReader(BagSourceReader):
    def geometry(self, config: IngestConfig) -> str:
        return config.tartan_geometry


READER = TartanDriveReader(PRESET)
