"""What each raw source looks like: the one table of source facts every list is derived from.

``records.SOURCES`` / ``SEEN_SOURCES`` / ``UNSEEN_SOURCES`` / ``MEAN_STEP_M``, the reader registry
(``sources.registry.READERS``: the ``READER`` of module ``lcvn_bench.sources.<name>``), the ingest
``--source`` choices and ``inspect``'s checks all come from ``SPECS``. Adding a source is one entry
here and one reader module. This module imports nothing of the package (``records`` imports it).

Facts come from the public reference processing (visualnav-transformer) and the datasets' own docs;
see docs/sources.md. Topic lists are in priority order: the first topic with messages wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

IMAGE_COMPRESSED = "sensor_msgs/msg/CompressedImage"
IMAGE_RAW = "sensor_msgs/msg/Image"
ODOMETRY = "nav_msgs/msg/Odometry"


@dataclass(frozen=True)
class SourceSpec:
    name: str  # registry name, records.SOURCES
    title: str  # human name
    container: str  # "bag" (ROS1/ROS2), "hdf5" or "folders"
    layout: str  # how recordings sit under the source's root, for docs and `inspect`
    image_topics: tuple[str, ...] = ()  # bags: candidates, priority order
    image_type: str = ""  # bags: message type of the image topics
    pose_topics: tuple[str, ...] = ()  # bags: candidates, priority order
    pose_type: str = ODOMETRY
    yaw_offset_rad: float = 0.0  # added to the odometry yaw to get the driving direction
    mean_step_m: float = 0.0  # metres per step at 4 Hz (visualnav-transformer metric_waypoint_spacing)
    # Fastest the robot can move (m/s), with margin: a step implying more is a pose jump (a clock
    # that ran back, a relocalisation) and cuts the trajectory as speed_jump. About 2-4x the
    # platform's mean speed (mean_step_m * 4 Hz); IngestConfig.max_speed_mps overrides it.
    max_speed_mps: float = 0.0
    native_rate_hz: float | None = None  # rows per second where the format has no timestamps
    split_role: str = "seen"  # "seen" (train/val_seen/test) or "unseen" (val_unseen/test)
    # How a recording of this source is recognised by name (regexes, fullmatch), for bag and HDF5
    # containers: its parent folder's name, or its own stem; ``*_hint`` is what the reason says.
    parent_pattern: str = ""
    parent_hint: str = ""
    stem_pattern: str = ""
    stem_hint: str = ""


SPECS: dict[str, SourceSpec] = {
    "go_stanford": SourceSpec(
        name="go_stanford",
        title="GO Stanford",
        container="folders",
        layout="<traj>/<i>.jpg + <traj>/traj_data.pkl (already processed, ~4 Hz, no timestamps)",
        mean_step_m=0.12,
        max_speed_mps=2.0,  # mean 0.48 m/s (mean_step_m at 4 Hz)
        native_rate_hz=4.0,
    ),
    "recon": SourceSpec(
        name="recon",
        title="ReCon",
        container="hdf5",
        layout="recon_release/jackal_<date>_<s>_r<k>.hdf5 (one trajectory per file, ~4 Hz rows)",
        mean_step_m=0.25,
        max_speed_mps=4.0,  # mean 1.0 m/s; a Jackal tops out at 2 m/s
        native_rate_hz=4.0,
        parent_pattern="recon_release",
        parent_hint="in recon_release/",
        stem_pattern=r"jackal_.*",
        stem_hint="named jackal_*",
    ),
    "scand": SourceSpec(
        name="scand",
        title="SCAND",
        container="bag",
        layout="random_mdps/<stem>.bag (Spot and Jackal robots)",
        image_topics=("/image_raw/compressed", "/camera/rgb/image_raw/compressed"),
        image_type=IMAGE_COMPRESSED,
        pose_topics=("/odom", "/jackal_velocity_controller/odom"),
        mean_step_m=0.38,
        max_speed_mps=4.0,  # mean 1.5 m/s; Jackal and Spot top out near 2 m/s
        parent_pattern="random_mdps",
        parent_hint="in random_mdps/",
    ),
    "huron": SourceSpec(
        name="huron",
        title="HuRoN (SACSoN)",
        container="bag",
        layout="<session>/<8-digit>.bag (3 Hz fisheye camera)",
        image_topics=("/fisheye_image/compressed",),
        image_type=IMAGE_COMPRESSED,
        pose_topics=("/odometry",),
        mean_step_m=0.255,
        max_speed_mps=3.0,  # mean 1.0 m/s
        stem_pattern=r"\d{8}",
        stem_hint="named with 8 digits, in a session folder",
    ),
    "tartan_drive": SourceSpec(
        name="tartan_drive",
        title="TartanDrive 1.0",
        container="bag",
        layout="<date>_heightmaps_<n>/<date>_<k>.bag (raw bgr8 1024x512 images, 20 Hz)",
        image_topics=("/multisense/left/image_rect_color",),
        image_type=IMAGE_RAW,
        pose_topics=("/odometry/filtered_odom",),
        yaw_offset_rad=math.pi / 2,
        mean_step_m=0.72,
        max_speed_mps=25.0,  # mean 2.9 m/s; an ATV driven off-road
        split_role="unseen",
        parent_pattern=r"\d{8}_heightmaps_\d+",
        parent_hint="in a <date>_heightmaps_<n>/ folder",
    ),
}

#: ReCon HDF5 dataset names.
RECON_IMAGES = "images/rgb_left"
RECON_POSITION = "jackal/position"
RECON_YAW = "jackal/yaw"

#: GO Stanford / LCVN folder pickle name.
TRAJ_PICKLE = "traj_data.pkl"
