"""The reference bag processing, step by step, for the ingest benchmark's faithful baseline.

A re-implementation (not a copy) of visualnav-transformer's ``train/process_bags.py`` with the
functions of ``train/vint_train/process_data/process_data_utils.py`` it calls, for the SCAND entry
of ``train/vint_train/process_data/process_bags_config.yaml``. Each function below is named after
the reference function it follows and does what that one does, in the same order:

- ``main`` (process_bags.py ``main``): walk the input folder for ``*.bag``, open each, name it
  ``"_".join(path.split("/")[-2:])[:-4]``, ``get_images_and_odom``, ``filter_backwards``, then per
  cut trajectory a folder ``<name>_<i>`` with ``traj_data.pkl`` (pickle) and ``<j>.jpg`` frames
  written by ``PIL.Image.save`` (Pillow's default JPEG quality).
- ``get_images_and_odom``: the first topic of each candidate list with messages
  (``bag.get_message_count``); ``currtime = bag.get_start_time()``; for every message of the two
  topics, *deserialised* (``bag.read_messages``), the current image / odometry message is replaced
  and, when ``t - currtime >= 1 / rate`` and both exist, the pair is kept and ``currtime = t``;
  then ``process_images`` and ``process_odom`` over the kept messages.
- ``process_scand_img``: ``PIL.Image.open`` (full-size decode), ``TF.center_crop(img, (h, int(h *
  4 / 3)))`` (torchvision), ``img.resize((160, 120))`` (Pillow's default filter).
- ``nav_to_xy_yaw`` / ``quat_to_yaw``: position x, y and yaw ``atan2(2(wz + xy), 1 - 2(y^2 + z^2))``
  plus the dataset's angle offset (0 for SCAND), not re-wrapped.
- ``filter_backwards`` / ``is_backwards``: a step is backwards when ``dx cos(yaw) + dy sin(yaw) <
  1e-5``; a forward run starts a trajectory with the frame before it, each further forward step
  appends the frame before it, a backwards step closes the trajectory; a forward step at the last
  index closes it without appending (so a trajectory that runs to the end loses its last two frames).

The one substitution: the reference reads bags with ROS1's ``rosbag`` package, which is not
installable here; ``RosbagBag`` gives the same three calls (``get_message_count``,
``get_start_time``, ``read_messages`` with every message deserialised, ``t.to_sec()`` as rospy)
over ``rosbags.rosbag1``. The reference's module imports (numpy, PIL, cv2, torchvision, tqdm, yaml)
are paid at start-up as in the reference.

    python benchmarks/reference_visualnav.py -d scand -i BAG_DIR -o OUT_DIR
"""

from __future__ import annotations

import argparse
import io
import os
import pickle
import time
from typing import Any

# The reference's module-level imports (process_bags.py + process_data_utils.py).
import cv2  # noqa: F401  (imported by the reference's process_data_utils)
import numpy as np
import torchvision.transforms.functional as TF
import tqdm
import yaml  # noqa: F401  (the reference loads its dataset table with yaml)
from PIL import Image

IMAGE_SIZE = (160, 120)
IMAGE_ASPECT_RATIO = 4 / 3

#: process_bags_config.yaml, the datasets whose image function is implemented here.
CONFIG = {
    "scand": {
        "odomtopics": ["/odom", "/jackal_velocity_controller/odom"],
        "imtopics": ["/image_raw/compressed", "/camera/rgb/image_raw/compressed"],
        "ang_offset": 0.0,
    },
}

#: Seconds spent per stage (filled by main; printed as JSON with --stages).
STAGES: dict[str, float] = {}


class _Time:
    """rospy.Time's ``to_sec``: float(secs) + float(nsecs) / 1e9."""

    def __init__(self, ns: int) -> None:
        self.secs, self.nsecs = divmod(int(ns), 1_000_000_000)

    def to_sec(self) -> float:
        return float(self.secs) + float(self.nsecs) / 1e9


class RosbagBag:
    """The three ``rosbag.Bag`` calls the reference makes, over ``rosbags.rosbag1``."""

    def __init__(self, path: str) -> None:
        from rosbags.rosbag1 import Reader
        from rosbags.typesys import Stores, get_typestore

        self.reader = Reader(path)
        self.reader.open()
        self.typestore = get_typestore(Stores.ROS1_NOETIC)

    def get_message_count(self, topic: str) -> int:
        return sum(c.msgcount for c in self.reader.connections if c.topic == topic)

    def get_start_time(self) -> float:
        return _Time(self.reader.start_time).to_sec()

    def read_messages(self, topics: list[str]) -> Any:
        conns = [c for c in self.reader.connections if c.topic in topics]
        for conn, t, raw in self.reader.messages(connections=conns):
            yield conn.topic, self.typestore.deserialize_ros1(raw, conn.msgtype), _Time(t)

    def close(self) -> None:
        self.reader.close()


def process_scand_img(msg: Any) -> Image.Image:
    img = Image.open(io.BytesIO(msg.data))
    _, h = img.size
    img = TF.center_crop(img, (h, int(h * IMAGE_ASPECT_RATIO)))
    return img.resize(IMAGE_SIZE)


def process_images(im_list: list[Any], img_process_func: Any) -> list[Image.Image]:
    return [img_process_func(m) for m in im_list]


def quat_to_yaw(x: float, y: float, z: float, w: float) -> float:
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def nav_to_xy_yaw(odom_msg: Any, ang_offset: float) -> tuple[list[float], float]:
    p, q = odom_msg.pose.pose.position, odom_msg.pose.pose.orientation
    return [p.x, p.y], quat_to_yaw(q.x, q.y, q.z, q.w) + ang_offset


def process_odom(odom_list: list[Any], odom_process_func: Any, ang_offset: float = 0.0) -> dict[str, Any]:
    xys, yaws = [], []
    for m in odom_list:
        xy, yaw = odom_process_func(m, ang_offset)
        xys.append(xy)
        yaws.append(yaw)
    return {"position": np.array(xys), "yaw": np.array(yaws)}


def get_images_and_odom(
    bag: RosbagBag,
    imtopics: list[str],
    odomtopics: list[str],
    img_process_func: Any,
    odom_process_func: Any,
    rate: float = 4.0,
    ang_offset: float = 0.0,
) -> tuple[list[Image.Image] | None, dict[str, Any] | None]:
    imtopic = next((t for t in imtopics if bag.get_message_count(t) > 0), None)
    odomtopic = next((t for t in odomtopics if bag.get_message_count(t) > 0), None)
    if not (imtopic and odomtopic):
        return None, None
    t0 = time.perf_counter()
    synced_im, synced_odom = [], []
    currtime = bag.get_start_time()
    curr_im = curr_odom = None
    for topic, msg, t in bag.read_messages(topics=[imtopic, odomtopic]):
        if topic == imtopic:
            curr_im = msg
        elif topic == odomtopic:
            curr_odom = msg
        if (t.to_sec() - currtime) >= 1.0 / rate and curr_im is not None and curr_odom is not None:
            synced_im.append(curr_im)
            synced_odom.append(curr_odom)
            currtime = t.to_sec()
    t1 = time.perf_counter()
    img_data = process_images(synced_im, img_process_func)
    t2 = time.perf_counter()
    traj_data = process_odom(synced_odom, odom_process_func, ang_offset=ang_offset)
    STAGES["read+deserialise+sample"] = STAGES.get("read+deserialise+sample", 0.0) + t1 - t0
    STAGES["decode+crop+resize"] = STAGES.get("decode+crop+resize", 0.0) + t2 - t1
    STAGES["odometry"] = STAGES.get("odometry", 0.0) + time.perf_counter() - t2
    return img_data, traj_data


def is_backwards(pos1: Any, yaw1: float, pos2: Any, eps: float = 1e-5) -> bool:
    dx, dy = pos2 - pos1
    return bool(dx * np.cos(yaw1) + dy * np.sin(yaw1) < eps)


def filter_backwards(img_list: list[Any], traj_data: dict[str, Any]) -> list[tuple[Any, dict[str, Any]]]:
    pos, yaws = traj_data["position"], traj_data["yaw"]
    cut: list[tuple[Any, dict[str, Any]]] = []
    start = True
    pairs: list[tuple[Any, list[float]]] = []

    def close(p: list[tuple[Any, list[float]]]) -> tuple[Any, dict[str, Any]]:
        imgs, rows = zip(*p, strict=True)
        arr = np.array(rows)
        return imgs, {"position": arr[:, :2], "yaw": arr[:, 2]}

    for i in range(1, len(pos)):
        if not is_backwards(pos[i - 1], yaws[i - 1], pos[i]):
            if start:
                pairs = [(img_list[i - 1], [*pos[i - 1], yaws[i - 1]])]
                start = False
            elif i == len(pos) - 1:
                cut.append(close(pairs))
            else:
                pairs.append((img_list[i - 1], [*pos[i - 1], yaws[i - 1]]))
        elif not start:
            cut.append(close(pairs))
            start = True
    return cut


def main(args: argparse.Namespace) -> None:
    cfg = CONFIG[args.dataset_name]
    os.makedirs(args.output_dir, exist_ok=True)
    bag_files = sorted(
        os.path.join(root, f)
        for root, _, files in os.walk(args.input_dir)
        for f in files
        if f.endswith(".bag")
    )
    for bag_path in tqdm.tqdm(bag_files, desc="Bags processed", disable=True):
        bag = RosbagBag(bag_path)
        traj_name = "_".join(bag_path.split("/")[-2:])[:-4]
        img_data, traj_data = get_images_and_odom(
            bag,
            cfg["imtopics"],
            cfg["odomtopics"],
            process_scand_img,
            nav_to_xy_yaw,
            rate=args.sample_rate,
            ang_offset=cfg["ang_offset"],
        )
        bag.close()
        if img_data is None or traj_data is None:
            print(f"{bag_path} did not have the topics we were looking for. Skipping...")
            continue
        t0 = time.perf_counter()
        cut_trajs = filter_backwards(img_data, traj_data)
        t1 = time.perf_counter()
        for i, (imgs, data) in enumerate(cut_trajs):
            folder = os.path.join(args.output_dir, f"{traj_name}_{i}")
            os.makedirs(folder, exist_ok=True)
            with open(os.path.join(folder, "traj_data.pkl"), "wb") as f:
                pickle.dump(data, f)
            for j, img in enumerate(imgs):
                img.save(os.path.join(folder, f"{j}.jpg"))
        STAGES["filter_backwards"] = STAGES.get("filter_backwards", 0.0) + t1 - t0
        STAGES["write (pickle + PIL JPEG)"] = (
            STAGES.get("write (pickle + PIL JPEG)", 0.0) + time.perf_counter() - t1
        )


if __name__ == "__main__":
    import json
    import sys

    T_START = time.perf_counter()
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset-name", "-d", required=True)
    ap.add_argument("--input-dir", "-i", required=True)
    ap.add_argument("--output-dir", "-o", required=True)
    ap.add_argument("--sample-rate", "-s", type=float, default=4.0)
    ap.add_argument("--stages", action="store_true", help="print per-stage seconds as JSON on stderr")
    main(ap.parse_args())
    if "--stages" in sys.argv:
        print(json.dumps(STAGES), file=sys.stderr)
