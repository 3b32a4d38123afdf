"""SCAND: ROS1 bags of a Spot and a Jackal robot under ``random_mdps/``.

Spot: ``/image_raw/compressed`` + ``/odom``; Jackal: ``/camera/rgb/image_raw/compressed`` +
``/jackal_velocity_controller/odom`` (a Jackal bag may declare an empty ``/odom``: the first topic
*with messages* wins). 16:9 JPEG frames are centre-cropped to 4:3. Ids: ``random_mdps_<stem>_<i>``
whatever folder the bag is in, so the official loaders keep recognising the source.
"""

from __future__ import annotations

from lcvn_bench.sources._bagsource import BagSourceReader
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.specs import SPECS

SPEC = SPECS["scand"]
ID_PREFIX = "random_mdps"

PRESET = BagPreset(
    name=SPEC.name,
    image_topics=SPEC.image_topics,
    pose_topics=SPEC.pose_topics,
    yaw_offset_rad=SPEC.yaw_offset_rad,
    mean_step_m=SPEC.mean_step_m,
    id_prefix=ID_PREFIX,
)

READER = BagSourceReader(PRESET)
