"""User config files for another robot's bags: ``[source]`` (a ``BagPreset``) and ``[ingest]``.

The format is in docs/ingestion.md. Everything a file gets wrong is found here, when it is loaded
(exit 2, before any bag is read): unknown keys, missing topics or ``mean_step_m``, a ``/tf`` pose
without ``child_frame``, ``/tf_static`` as the pose topic.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from lcvn_bench.errors import ConfigError
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.streams.config import IngestConfig

_CUSTOM_KEYS = {
    "name",
    "image_topic",
    "image_topics",
    "pose_topic",
    "pose_topics",
    "parent_frame",
    "child_frame",
    "yaw_offset_rad",
    "yaw_offset_deg",
    "mean_step_m",
    "max_speed_mps",
    "id_prefix",
    "geometry",
}


def _non_negative(value: Any, key: str, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = -1.0
    if not out >= 0:
        raise ConfigError(f"{where}: [source] {key} must be a number >= 0 (got {value!r})")
    return out


def preset_from_dict(data: dict[str, Any], where: str = "config") -> BagPreset:
    """A ``BagPreset`` from a config file's ``[source]`` table (see docs/ingestion.md)."""
    unknown = sorted(set(data) - _CUSTOM_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(unknown)} in [source]",
            hint=f"known: {', '.join(sorted(_CUSTOM_KEYS))}",
        )

    def topics(one: str, many: str) -> tuple[str, ...]:
        got = data.get(many) or ([data[one]] if one in data else [])
        if not got or not all(isinstance(t, str) and t.strip() for t in got):
            raise ConfigError(f"{where}: [source] needs '{one}' (or a list '{many}')")
        return tuple(got)

    name = str(data.get("name", "custom"))
    if not name.replace("_", "").isalnum():
        raise ConfigError(f"{where}: source name '{name}' must be letters, digits and underscores")
    if "yaw_offset_rad" in data and "yaw_offset_deg" in data:
        raise ConfigError(f"{where}: give yaw_offset_rad or yaw_offset_deg, not both")
    offset = float(data.get("yaw_offset_rad", math.radians(float(data.get("yaw_offset_deg", 0.0)))))
    step = float(data.get("mean_step_m", 0.0))
    if not step > 0:
        raise ConfigError(
            f"{where}: [source] needs mean_step_m > 0 (the robot's mean step at the sampling rate)"
        )
    geometry = str(data.get("geometry", "crop"))
    if geometry not in ("crop", "squeeze"):
        raise ConfigError(f"{where}: geometry must be 'crop' or 'squeeze'")
    pose_topics = topics("pose_topic", "pose_topics")
    tf_topics = [t for t in pose_topics if t.strip().strip("/") in ("tf", "tf_static")]
    if any(t.strip().strip("/") == "tf_static" for t in tf_topics):
        raise ConfigError(
            f"{where}: pose topic /tf_static holds fixed transforms, not a moving pose",
            hint="use /tf (with child_frame) or the odometry topic",
        )
    if tf_topics and not str(data.get("child_frame", "")).strip():
        raise ConfigError(
            f"{where}: pose topic {tf_topics[0]} needs child_frame (the robot frame, e.g. base_link)",
            hint='add child_frame = "..." (and parent_frame, e.g. "odom") to [source]; '
            "`lcvn-bench inspect BAG` lists the bag's topics",
        )
    return BagPreset(
        name=name,
        image_topics=topics("image_topic", "image_topics"),
        pose_topics=pose_topics,
        yaw_offset_rad=offset,
        mean_step_m=step,
        max_speed_mps=_non_negative(data.get("max_speed_mps", 0.0), "max_speed_mps", where),
        id_prefix=str(data.get("id_prefix", name)),
        parent_frame=str(data.get("parent_frame", "")),
        child_frame=str(data.get("child_frame", "")),
        geometry=geometry,
    )


def load_config_file(path: Path) -> dict[str, Any]:
    """Parse a TOML (``.toml``) or JSON (``.json``) config file into a dict."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config file ({exc.strerror})") from None
    try:
        if path.suffix == ".json":
            data = json.loads(text)
        else:
            import tomllib

            data = tomllib.loads(text)
    except (ValueError, ImportError) as exc:
        raise ConfigError(
            f"{path}: not valid {'JSON' if path.suffix == '.json' else 'TOML'} ({exc})"
        ) from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a table/object at the top level")
    return data


def load_custom_config(path: Path, base: IngestConfig | None = None) -> tuple[BagPreset | None, IngestConfig]:
    """A config file: optional ``[source]`` (a custom bag robot) and optional ``[ingest]`` (IngestConfig
    overrides). Returns (preset or None, resolved IngestConfig)."""
    data = load_config_file(path)
    unknown = sorted(set(data) - {"source", "ingest"})
    if unknown:
        raise ConfigError(
            f"{path}: unknown top-level key(s) {', '.join(unknown)}", hint="use [source] and [ingest]"
        )
    preset = preset_from_dict(data["source"], str(path)) if "source" in data else None
    cfg = (
        IngestConfig.from_dict(dict(data.get("ingest", {})), base)
        if "ingest" in data
        else (base or IngestConfig())
    )
    return preset, cfg
