"""HuRoN (SACSoN): ``<session>/<8-digit>.bag``, a ~3 Hz fisheye CompressedImage and ``/odometry``.

The camera is slower than the 4 Hz grid, so about one sample in four repeats the previous frame:
counted in ``Trajectory.duplicate_frames`` (or dropped with ``IngestConfig(duplicates="drop")``).
The reference keeps HuRoN frames at native size; here they are cropped/resized like every source.
Ids: ``<session>_<stem>_<i>``.
"""

from __future__ import annotations

from lcvn_bench.sources._bagsource import BagSourceReader
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.specs import SPECS

SPEC = SPECS["huron"]

PRESET = BagPreset(
    name=SPEC.name,
    image_topics=SPEC.image_topics,
    pose_topics=SPEC.pose_topics,
    yaw_offset_rad=SPEC.yaw_offset_rad,
    mean_step_m=SPEC.mean_step_m,
    id_prefix=None,  # the session folder
)

READER = BagSourceReader(PRESET)
