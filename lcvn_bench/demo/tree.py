"""The demo tree: a few recordings of every source in its native layout, plus ground truth.

::

    out_dir/raw/<source>/<native layout>        what ``ingest`` reads
    out_dir/ros2/scand/{sqlite3,mcap}/random_mdps/<bag stem>/   ROS2 copies of one SCAND bag
    out_dir/ground_truth/<source>/<recording path without suffix>.json   never read by ingesters
    out_dir/demo.json                           manifest (resolved config + what was written)

The ROS2 copies sit outside ``raw/`` so an ingest of ``raw/`` sees no duplicates; under their
``random_mdps/`` parent they give the same trajectory ids as the ROS1 bag. Same seed and scale, same
bytes: stamps come from fixed dates, rendering and JPEG encoding are deterministic, HDF5 files carry
no modification times, and the manifest holds no wall-clock time.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from lcvn_bench.demo.routes import DemoRecording, make_recording, profile_for
from lcvn_bench.errors import UsageError
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.hashing import sha256_file
from lcvn_bench.progress import track
from lcvn_bench.records import SOURCES


@dataclass(frozen=True)
class RecordingSpec:
    """One recording of the demo tree."""

    source: str
    rel_path: str  # under raw/<source>/
    duration_s: float
    robot: str | None = None
    start_utc: str = "2021-11-09T15:00:00"  # record start (bags); ReCon/GO Stanford have no clocks
    quirks: tuple[str, ...] = ()  # e.g. ("yaw_t1",), ("no_pickle",), ("not_hdf5",), ("ros2_copies",)


#: The default tree (scale 1). Names follow the real datasets so reference ids come out right.
DEFAULT_RECORDINGS: tuple[RecordingSpec, ...] = (
    RecordingSpec(
        "scand", "random_mdps/A_Spot_Library_Fountain_Tue_Nov_9_35.bag", 60.0, "spot", "2021-11-09T15:12:03"
    ),
    RecordingSpec(
        "scand",
        "random_mdps/A_Jackal_Speedway_Fri_Oct_29_12.bag",
        60.0,
        "jackal",
        "2021-10-29T18:40:21",
        ("empty_odom_topic", "early_distractor", "ros2_copies"),
    ),
    RecordingSpec("huron", "Feb-21-2023-demo1/00000001.bag", 60.0, start_utc="2023-02-21T10:00:00"),
    RecordingSpec("huron", "Feb-21-2023-demo1/00000002.bag", 60.0, start_utc="2023-02-21T10:01:00"),
    RecordingSpec("huron", "Mar-03-2023-demo2/00000001.bag", 90.0, start_utc="2023-03-03T14:30:00"),
    RecordingSpec(
        "tartan_drive",
        "20210902_heightmaps_1/20210902_1.bag",
        60.0,
        start_utc="2021-09-02T16:00:00",
        quirks=("yaw_offset", "imu_distractor", "unknown_type", "bgr8_red_mark"),
    ),
    RecordingSpec(
        "tartan_drive",
        "20210902_heightmaps_1/20210902_2.bag",
        60.0,
        start_utc="2021-09-02T16:05:00",
        quirks=("yaw_offset", "imu_distractor", "unknown_type", "bgr8_red_mark"),
    ),
    RecordingSpec(
        "recon", "recon_release/jackal_2019-08-06-14-12-43_0_r00.hdf5", 90.0, quirks=("extra_groups",)
    ),
    RecordingSpec(
        "recon", "recon_release/jackal_2019-08-06-14-12-43_1_r00.hdf5", 60.0, quirks=("extra_groups",)
    ),
    RecordingSpec(
        "recon", "recon_release/jackal_2019-08-07-10-03-11_0_r01.hdf5", 60.0, quirks=("extra_groups",)
    ),
    RecordingSpec("recon", "recon_release/jackal_2019-08-08-09-30-00_0_r00.hdf5", 0.0, quirks=("not_hdf5",)),
    RecordingSpec("go_stanford", "no1vc_0_0", 60.0),
    RecordingSpec("go_stanford", "no1vc_1_0", 45.0, quirks=("yaw_t1",)),
    RecordingSpec("go_stanford", "sim2h_0_1", 40.0, quirks=("no_pickle",)),
)


@dataclass(frozen=True)
class DemoConfig:
    """Resolved configuration of one demo tree (recorded in demo.json)."""

    seed: int = 0
    scale: int = 1  # >= 2: the datasets' full frame sizes, and every recording `scale` times longer
    workers: int = 2
    max_duration_s: float | None = None  # cap every recording (quick smoke runs and tests)
    recordings: tuple[RecordingSpec, ...] = field(default=DEFAULT_RECORDINGS)
    routes: int = 1  # >= 2: the training-scale demo (``training_scale_plan``)

    def duration_s(self, spec: RecordingSpec) -> float:
        d = spec.duration_s * self.scale
        return d if self.max_duration_s is None else min(d, self.max_duration_s)

    @property
    def full_res(self) -> bool:
        return self.scale >= 2


def _route_path(spec: RecordingSpec, r: int) -> str:
    """The path of copy ``r`` of a recording, still in its source's layout (see ``match_layout``)."""
    rel = Path(spec.rel_path)
    if spec.source == "huron":  # the bag stem must stay 8 digits: vary the session folder
        return (rel.parent.parent / f"{rel.parent.name}-route{r}" / rel.name).as_posix()
    if spec.source == "tartan_drive":  # the folder must stay <date>_heightmaps_<n>
        return (rel.parent.parent / f"{rel.parent.name}{r:02d}" / rel.name).as_posix()
    return (rel.parent / f"{rel.stem}_route{r}{rel.suffix}").as_posix()


def training_scale_plan(
    routes: int, base: tuple[RecordingSpec, ...] = DEFAULT_RECORDINGS
) -> list[tuple[int, RecordingSpec]]:
    """(seed index, recording) of the demo tree with ``routes`` routes per regular recording.

    The training-scale demo: same world generator, same sources and layouts, ``routes`` times the
    trajectories. ``routes=1`` is the default tree. For ``routes >= 2`` copy ``r`` (1..routes) of
    recording ``i`` gets seed index ``r * len(base) + i`` and the path ``_route_path(spec, r)``, hence
    its own route, world, sensor noise and trajectory id. No copy uses an index of the default tree
    (``0..len(base) - 1``): the models trained on this tree's train split have never seen a
    trajectory of the default demo, whose splits are the default board's evaluation data.

    The deliberately broken recordings (not HDF5, no pickle) stay single under their default paths,
    so the build's warnings are the default demo's, but they too get a fresh index (``len(base) + i``,
    free since they have no copy 1). The ROS2 copies are made of copy 1 of their recording.
    """
    if routes < 1:
        raise UsageError(f"--routes must be at least 1 (got {routes})")
    if routes == 1:
        return list(enumerate(base))
    if (routes + 1) * len(base) > 1000:  # seed = seed * 1000 + index must not collide across seeds
        raise UsageError(f"--routes {routes} is too many (at most {1000 // len(base) - 1})")
    out: list[tuple[int, RecordingSpec]] = []
    for r in range(1, routes + 1):
        for i, spec in enumerate(base):
            broken = bool({"not_hdf5", "no_pickle"} & set(spec.quirks))
            if broken:
                if r == 1:
                    out.append((len(base) + i, spec))
                continue
            quirks = spec.quirks if r == 1 else tuple(q for q in spec.quirks if q != "ros2_copies")
            out.append((r * len(base) + i, replace(spec, rel_path=_route_path(spec, r), quirks=quirks)))
    return out


@dataclass(frozen=True)
class _Job:
    spec: RecordingSpec
    index: int
    seed: int
    scale: int
    duration_s: float
    out_dir: str


def _epoch_ns(utc: str) -> int:
    dt = datetime.fromisoformat(utc).replace(tzinfo=timezone.utc)
    return int(dt.timestamp()) * 1_000_000_000


def _ros2_dirs(out_dir: Path, spec: RecordingSpec) -> list[tuple[Path, str]]:
    rel = Path(spec.rel_path)
    stem_dir = rel.parent / rel.stem
    return [(out_dir / "ros2" / spec.source / fmt / stem_dir, fmt) for fmt in ("sqlite3", "mcap")]


def demo_recording(
    spec: RecordingSpec, index: int, seed: int = 0, scale: int = 1, duration_s: float | None = None
) -> DemoRecording:
    """The recording the demo tree writes for ``spec`` (its ``index`` in the tree), without writing it."""
    profile = profile_for(spec.source, spec.robot)
    width, height = (
        (profile.full_width, profile.full_height) if scale >= 2 else (profile.width, profile.height)
    )
    return make_recording(
        spec.source,
        seed * 1000 + index,
        spec.duration_s * scale if duration_s is None else duration_s,
        robot=spec.robot,
        width=width,
        height=height,
        start_ns=_epoch_ns(spec.start_utc),
    )


def _write_one(job: _Job) -> dict[str, Any]:
    """Write one recording (a pool task: module-level, returns a JSON-able summary)."""
    from lcvn_bench.rawformats.go_stanford import write_go_stanford_from_log
    from lcvn_bench.rawformats.huron import write_huron_bag
    from lcvn_bench.rawformats.recon import write_not_hdf5, write_recon_from_log
    from lcvn_bench.rawformats.scand import write_scand_bag
    from lcvn_bench.rawformats.tartan_drive import write_tartan_drive_bag

    t0 = time.perf_counter()
    spec, out_dir = job.spec, Path(job.out_dir)
    target = out_dir / "raw" / spec.source / spec.rel_path
    entry: dict[str, Any] = {
        "source": spec.source,
        "recording": spec.rel_path,
        "path": target.relative_to(out_dir).as_posix(),
        "quirks": list(spec.quirks),
    }
    if "not_hdf5" in spec.quirks:
        write_not_hdf5(target)
        entry.update(
            frames=0, odom=0, bytes=target.stat().st_size, ground_truth=None, seconds=time.perf_counter() - t0
        )
        return entry
    rec = demo_recording(spec, job.index, job.seed, job.scale, job.duration_s)
    profile = rec.profile
    width, height = (
        (profile.full_width, profile.full_height) if job.scale >= 2 else (profile.width, profile.height)
    )
    log = rec.log
    copies: list[tuple[Path, str]] = _ros2_dirs(out_dir, spec) if "ros2_copies" in spec.quirks else []
    if spec.source == "scand":
        write_scand_bag(target, log, robot=spec.robot or "spot", copies=copies)
    elif spec.source == "huron":
        write_huron_bag(target, log, copies=copies)
    elif spec.source == "tartan_drive":
        write_tartan_drive_bag(target, log, copies=copies, compression="lz4")  # raw frames: 16x smaller
    elif spec.source == "recon":
        write_recon_from_log(target, log, seed=job.seed * 1000 + job.index)
    elif spec.source == "go_stanford":
        write_go_stanford_from_log(
            target, log, yaw_shape_t1="yaw_t1" in spec.quirks, omit_pickle="no_pickle" in spec.quirks
        )
    else:
        raise UsageError(f"demo has no writer for source {spec.source!r}")
    rel = Path(spec.rel_path)
    gt_path = out_dir / "ground_truth" / spec.source / (rel.parent / rel.stem).with_suffix(".json")
    gt = rec.ground_truth()
    gt.update(
        recording=spec.rel_path, raw_path=entry["path"], width=width, height=height, quirks=list(spec.quirks)
    )
    gt_path.parent.mkdir(parents=True, exist_ok=True)
    gt_path.write_text(json.dumps(gt, sort_keys=True) + "\n")
    size = (
        target.stat().st_size
        if target.is_file()
        else sum(p.stat().st_size for p in target.rglob("*") if p.is_file())
    )
    entry.update(
        robot=profile.key,
        frames=len(log.image_t_ns),
        odom=len(log.odom_t_ns),
        width=width,
        height=height,
        duration_s=rec.route.total_s,
        bytes=size,
        ground_truth=gt_path.relative_to(out_dir).as_posix(),
        stops=[s["landmark_name"] for s in gt["stops"] if s.get("landmark_name")],  # type: ignore[attr-defined]
        seconds=time.perf_counter() - t0,
    )
    if copies:
        entry["ros2_copies"] = [{"path": p.relative_to(out_dir).as_posix(), "format": f} for p, f in copies]
    return entry


def write_demo_tree(
    out_dir: Path | str,
    seed: int = 0,
    scale: int = 1,
    *,
    workers: int = 2,
    max_duration_s: float | None = None,
    routes: int = 1,
) -> dict[str, Any]:
    """Write the demo tree under ``out_dir`` (which must be empty or absent); returns the manifest.

    ``scale`` >= 2 writes the datasets' full frame sizes and makes every recording ``scale`` times
    longer; ``max_duration_s`` caps each recording (smoke tests). ``workers``: processes.
    ``routes`` >= 2 writes the training-scale demo: every regular recording ``routes`` times, each
    copy on its own route (``training_scale_plan``); ``routes=1`` is the default tree, byte for byte.

    The manifest (also written to out_dir/demo.json) lists every recording with its frame and
    odometry counts, size, quirks and ground-truth file, plus the resolved config. ``seconds`` and
    per-recording timings are in the returned dict only, so demo.json stays byte-identical.
    """
    if scale < 1:
        raise UsageError(f"--scale must be at least 1 (got {scale})")
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"{out} is not empty", hint="choose a new or empty output directory")
    out.mkdir(parents=True, exist_ok=True)
    if max_duration_s is not None and max_duration_s < 5.0:
        raise UsageError(f"max_duration_s must be at least 5 s (got {max_duration_s})")
    plan = training_scale_plan(routes)
    config = DemoConfig(
        seed=seed,
        scale=scale,
        workers=workers,
        max_duration_s=max_duration_s,
        recordings=tuple(spec for _, spec in plan),
        routes=routes,
    )
    t0 = time.perf_counter()
    jobs = [_Job(spec, index, seed, scale, config.duration_s(spec), str(out)) for index, spec in plan]
    # Longest first so two workers finish together; results come back in input order.
    order = sorted(range(len(jobs)), key=lambda i: -_cost(jobs[i].spec))
    pending = map_ordered(_write_one, [jobs[i] for i in order], ExecutorConfig("process", workers))
    results = list(track(pending, total=len(jobs), label="demo recordings"))
    entries: list[dict[str, Any]] = [{}] * len(jobs)
    for i, r in zip(order, results, strict=True):
        entries[i] = r
    for e in entries:
        p = out / e["path"]
        e["sha256"] = sha256_file(p) if p.is_file() else None
    manifest: dict[str, Any] = {
        "kind": "lcvn-bench demo tree",
        "config": {
            "seed": seed,
            "scale": scale,
            "full_res": config.full_res,
            "max_duration_s": max_duration_s,
            **({"routes": routes} if routes != 1 else {}),  # absent for the default tree (same bytes)
            "recordings": [asdict(r) for r in config.recordings],
        },
        "sources": {s: [e["path"] for e in entries if e["source"] == s] for s in SOURCES},
        "recordings": [{k: v for k, v in e.items() if k != "seconds"} for e in entries],
    }
    (out / "demo.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    result = dict(manifest)
    result["seconds"] = time.perf_counter() - t0
    result["recording_seconds"] = {e["path"]: round(e["seconds"], 3) for e in entries}
    return result


def _cost(spec: RecordingSpec) -> float:
    """Rough relative write cost of a recording (pixels per second of robot time) for scheduling."""
    if spec.duration_s <= 0:
        return 0.0
    p = profile_for(spec.source, spec.robot)
    copies = 3 if "ros2_copies" in spec.quirks else 1
    return spec.duration_s * p.camera_hz * p.width * p.height * (1 + 0.3 * copies)
