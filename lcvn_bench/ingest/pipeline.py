"""``ingest_tree`` and ``ingest_recording``: raw recordings -> trajectories in the store.

One raw recording is one work item: read (sample + frames), apply the source's heading offset,
cut and filter, name, and write ``STORE/<source>/<key>.parquet`` atomically with its provenance
(resolved config, the raw input's fingerprint, the recording's report). A re-run skips recordings
whose part file has the same config digest and fingerprint, and a killed run leaves no half file.
Results come back in input order through ``map_ordered``, so 1 or N workers write the same store.
"""

from __future__ import annotations

import itertools
import os
import traceback
from collections import Counter
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import LcvnError, StoreError, UsageError
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.geometry import path_length
from lcvn_bench.hashing import sha256_file, sha256_json
from lcvn_bench.ingest.filters import apply_yaw_offset, motion_step_reasons, segment
from lcvn_bench.ingest.isolate import Crashed, DecodeLimits, run_isolated
from lcvn_bench.ingest.report import IngestReport, RecordingReport
from lcvn_bench.pathnames import hashable_text, id_problem, shown
from lcvn_bench.progress import track
from lcvn_bench.records import SOURCES, Trajectory
from lcvn_bench.sources.base import Samples, SourceReader
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.registry import get_reader, scan_tree
from lcvn_bench.sources.specs import SPECS
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.streams.frames import single_threaded
from lcvn_bench.tables import provenance, read_meta, trajectories_to_table, write_table

REPORT_NAME = "_report.json"


def fingerprint(path: Path, method: str = "stat") -> str:
    """Identity of a raw input: size + mtime (fast) or sha256 of the content; folders over their files."""
    path = Path(path)
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    parts = []
    for f in files:
        rel = hashable_text(f.relative_to(path).as_posix() if path.is_dir() else f.name)
        if method == "sha256":
            parts.append(f"{rel}:{sha256_file(f)}")
        else:
            st = f.stat()
            parts.append(f"{rel}:{st.st_size}:{st.st_mtime_ns}")
    return f"{method}:" + sha256_json(parts)


def _unrepeated(s: Samples) -> list[int]:
    """Indices of the samples whose frame does not repeat the previous sample's."""
    keep = [0] if len(s.t_ns) else []
    for k in range(1, len(s.t_ns)):
        if not (s.image_ordinal[k] >= 0 and s.image_ordinal[k] == s.image_ordinal[k - 1]):
            keep.append(k)
    return keep


def _drop_duplicates(s: Samples) -> tuple[Samples, int]:
    """Remove samples whose frame repeats the previous sample's (duplicates="drop")."""
    keep = _unrepeated(s)
    removed = len(s.t_ns) - len(keep)
    steps: list[str] = []
    for i0, i1 in itertools.pairwise(keep):
        steps.append(next((r for r in s.step_reasons[i0:i1] if r), ""))
    idx = np.asarray(keep, dtype=np.int64)
    out = Samples(
        t_ns=s.t_ns[idx],
        xy_m=s.xy_m[idx],
        yaw_rad=s.yaw_rad[idx],
        frames=[s.frames[i] for i in keep],
        frame_reasons=[s.frame_reasons[i] for i in keep],
        image_ordinal=s.image_ordinal[idx],
        step_reasons=steps,
        width=s.width,
        height=s.height,
        info=dict(s.info),
        findings=list(s.findings),
        trimmed_rows=s.trimmed_rows,
    )
    return out, removed


def traj_id(reader: SourceReader, id_base: str, index: int) -> str:
    """Reference naming: ``<base>_<i>`` for bags; ReCon / GO Stanford keep the bare stem / folder
    name for their first segment (the reference id) and add ``_<i>`` from the second on."""
    if index == 0 and getattr(reader, "plain_first_id", False):
        return id_base
    return f"{id_base}_{index}"


def build_trajectories(
    samples: Samples,
    reader: SourceReader,
    config: IngestConfig,
    *,
    recording_id: str,
    id_base: str,
    key: str = "",
) -> tuple[list[Trajectory], RecordingReport]:
    """Offset, cut, filter and name the trajectories of one sampled recording."""
    rep = RecordingReport(source=reader.name, recording_id=recording_id, key=key or id_base, status="written")
    rep.samples = len(samples.t_ns)
    rep.info = dict(samples.info)
    rep.notes.extend(samples.findings)
    dropped: Counter[str] = Counter()
    if samples.trimmed_rows:  # on the summary line, not only in the report's info
        rep.samples += samples.trimmed_rows  # rows read: kept + dropped still add up to them
        dropped["length_mismatch"] += samples.trimmed_rows
        rep.notes.append(f"array lengths disagree ({samples.info.get('length_mismatch', '')})")
    if config.duplicates == "drop":
        samples, removed = _drop_duplicates(samples)
        if removed:
            dropped["duplicate"] += removed
    yaw = apply_yaw_offset(samples.yaw_rad, reader.yaw_offset_rad)
    steps, fast, fastest = _step_reasons(samples, yaw, reader, config)
    limit = max_speed_mps(reader, config)
    if fast:
        rep.notes.append(
            f"{len(fast)} step(s) faster than {limit:g} m/s ({reader.name}'s max_speed_mps), up to "
            f"{fastest:.1f} m/s: a pose jump, cut there (speed_jump)"
        )
    seg = segment(
        samples.frame_reasons, steps, min_steps=config.min_steps, keep_last_frame=config.keep_last_frame
    )
    dropped.update(seg.dropped_frames)
    trajs: list[Trajectory] = []
    for i, (a, b) in enumerate(seg.segments):
        ords = samples.image_ordinal[a:b]
        dup = int(np.sum((ords[1:] == ords[:-1]) & (ords[1:] >= 0)))
        frames = samples.frames[a:b]
        assert all(f is not None for f in frames)
        trajs.append(
            Trajectory(
                traj_id=traj_id(reader, id_base, i),
                source=reader.name,
                recording_id=recording_id,
                segment_index=i,
                t_ns=samples.t_ns[a:b],
                xy_m=samples.xy_m[a:b],
                yaw_rad=yaw[a:b],
                frames_jpeg=[bytes(f) for f in frames if f is not None],
                width=samples.width,
                height=samples.height,
                step_scale_m=reader.mean_step_m,
                duplicate_frames=dup,
                extra={k: str(v) for k, v in samples.info.items()},
            )
        )
    rep.trajectories = len(trajs)
    rep.frames = sum(len(t) for t in trajs)
    rep.metres = round(float(sum(path_length(t.xy_m) for t in trajs)), 4)
    rep.duplicates = sum(t.duplicate_frames for t in trajs)
    rep.dropped_frames = dict(sorted(dropped.items()))
    rep.cut_steps = dict(sorted(seg.cut_steps.items()))
    if not trajs:
        usable = [
            r
            for k, r in enumerate(steps)
            if not samples.frame_reasons[k] and not samples.frame_reasons[k + 1]
        ]
        if rep.samples == 0:
            rep.notes.append("no samples: the image and pose streams never overlap")
        elif usable and all(r == "stationary" for r in usable):
            rep.notes.append("zero motion: the robot never moved, no trajectory")
        else:
            top = max(dropped.items(), key=lambda kv: kv[1])[0] if dropped else "none"
            rep.notes.append(f"no trajectory survived filtering (mostly {top})")
    return trajs, rep


def _step_reasons(
    samples: Samples, yaw: np.ndarray, reader: SourceReader, config: IngestConfig
) -> tuple[list[str], set[int], float]:
    """(per step: why it cuts, "" if it does not; the speed-jump steps; the top speed of those)."""
    if reader.backward_filter(config) and len(yaw) > 1:
        motion = motion_step_reasons(
            samples.xy_m, yaw, min_forward_m=config.min_forward_m, stationary_m=config.stationary_m
        )
    else:
        motion = [""] * max(len(yaw) - 1, 0)
    steps = [a or b for a, b in zip(samples.step_reasons, motion, strict=True)]
    fast, fastest = speed_jumps(
        samples.t_ns, samples.xy_m, samples.frame_reasons, max_speed_mps(reader, config)
    )
    if fast:
        steps = ["speed_jump" if k in fast else r for k, r in enumerate(steps)]
    return steps, fast, fastest


def frames_in_runs(samples: Samples, reader: SourceReader, config: IngestConfig) -> list[int]:
    """The samples whose frames can matter: those at either end of a usable step, computed as
    ``build_trajectories`` does, on samples whose frames are not decoded yet (treated as good).

    A frame that then fails to decode only removes steps (runs split, none appear), so every frame
    of the final trajectories is among these, and so is every frame whose own failure changes
    them (a run's last frame included, which the reference's rule drops but still ends the run
    with). A damaged frame outside every run is not decoded: it is counted under its step's reason
    (``backwards``, ...) instead of corrupt_jpeg; no stored frame or pose changes.
    """
    keep = _unrepeated(samples) if config.duplicates == "drop" else list(range(len(samples.t_ns)))
    s = _drop_duplicates(samples)[0] if config.duplicates == "drop" else samples
    steps, _, _ = _step_reasons(s, apply_yaw_offset(s.yaw_rad, reader.yaw_offset_rad), reader, config)
    bad = s.frame_reasons
    out: set[int] = set()
    for k, r in enumerate(steps):
        if not r and not bad[k] and not bad[k + 1]:
            out.update((keep[k], keep[k + 1]))
    return sorted(out)


#: A custom bag source without its own max_speed_mps: this many times its mean speed at 4 Hz.
SPEED_MARGIN = 10.0


def max_speed_mps(reader: SourceReader, config: IngestConfig) -> float:
    """The fastest step a source may store: the config's override, the preset's, the spec's, or
    ``SPEED_MARGIN`` times the mean speed."""
    if config.max_speed_mps:
        return config.max_speed_mps
    preset = getattr(reader, "preset", None)
    own = float(getattr(preset, "max_speed_mps", 0.0) or 0.0) if preset is not None else 0.0
    if own:
        return own
    spec = SPECS.get(reader.name)
    if spec is not None and spec.max_speed_mps:
        return spec.max_speed_mps
    return SPEED_MARGIN * reader.mean_step_m * 4.0


def speed_jumps(
    t_ns: np.ndarray, xy_m: np.ndarray, frame_reasons: list[str], limit_mps: float
) -> tuple[set[int], float]:
    """(steps k -> k+1 between two valid samples implying more than ``limit_mps``, the top speed)."""
    if len(t_ns) < 2 or limit_mps <= 0:
        return set(), 0.0
    valid = np.array([not r for r in frame_reasons], dtype=bool)
    both = valid[:-1] & valid[1:]
    dist = np.hypot(*np.diff(np.where(valid[:, None], xy_m, 0.0), axis=0).T)
    dt = np.diff(t_ns).astype(np.float64) / 1e9
    speed = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), np.where(dist > 0, np.inf, 0.0))
    fast = both & (speed > limit_mps)
    return {int(k) for k in np.flatnonzero(fast)}, float(speed[fast].max()) if fast.any() else 0.0


def _abs(path: Path) -> Path:
    """Absolute path *as given*: symlinks are not followed, so ids come from the names the user sees."""
    return Path(os.path.abspath(path))


def _recording_id(path: Path, raw_root: Path | None) -> str:
    """The split unit: the recording's path relative to RAW_ROOT (as given, links not followed)."""
    path = _abs(path)
    if raw_root is not None:
        try:
            return path.relative_to(_abs(raw_root)).as_posix()
        except ValueError:
            pass
    return f"{path.parent.name}/{path.name}"


def ingest_recording(
    path: Path,
    source: str,
    config: IngestConfig = IngestConfig(),
    *,
    raw_root: Path | None = None,
    custom: BagPreset | None = None,
) -> tuple[list[Trajectory], RecordingReport]:
    """Trajectories of one recording and its report. Raises ``SourceError`` if it cannot be read."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such file or folder")
    reader = get_reader(source, custom)
    with single_threaded():
        samples = reader.read(path, config, partial(frames_in_runs, reader=reader, config=config))
    return build_trajectories(
        samples, reader, config, recording_id=_recording_id(path, raw_root), id_base=reader.id_base(path)
    )


@dataclass(frozen=True)
class _Item:
    source: str
    path: str
    recording_id: str
    key: str
    out_path: str
    config: IngestConfig
    custom: BagPreset | None
    fingerprint: str
    limits: DecodeLimits | None = None  # None: in this process (no isolation)


def _meta(item: _Item, rep: RecordingReport) -> dict[str, Any]:
    prov = provenance("ingest", item.config, {item.recording_id: item.fingerprint})
    prov["ingest"] = {
        "config_digest": item.config.digest(),
        "source": item.source,
        "recording_id": item.recording_id,
        "report": rep.to_dict(),
    }
    return prov


def _cached(item: _Item) -> RecordingReport | None:
    out = Path(item.out_path)
    if not out.is_file():
        return None
    try:
        meta = read_meta(out)
    except StoreError:
        return None
    ing = meta.get("ingest", {})
    if ing.get("config_digest") != item.config.digest() or meta.get("inputs") != {
        item.recording_id: item.fingerprint
    }:
        return None
    rep = RecordingReport.from_dict(ing.get("report", {}))
    rep.status = "cached"
    return rep


def _run_guarded(item: _Item) -> RecordingReport:
    """One work item, in a limited child process unless ``item.limits`` is None (module level:
    runs in a worker process). A child that crashes or runs out of budget fails its recording."""
    if item.limits is None:
        return _run_item(item)
    out = run_isolated(_run_item_dict, item, item.limits)
    if isinstance(out, Crashed):
        return RecordingReport(
            item.source, item.recording_id, item.key, "failed", error=f"{shown(item.path)}: {out.reason}"
        )
    return RecordingReport.from_dict(out)


def _run_item_dict(item: _Item) -> dict[str, Any]:
    return _run_item(item).to_dict()


def _run_item(item: _Item) -> RecordingReport:
    """One work item: read, build and write one recording."""
    cached = _cached(item)
    if cached is not None:
        return cached
    try:
        trajs, rep = ingest_recording(
            Path(item.path), item.source, item.config, custom=item.custom, raw_root=None
        )
    except LcvnError as exc:
        return RecordingReport(item.source, item.recording_id, item.key, "failed", error=str(exc))
    except Exception as exc:  # a bug or an unforeseen damage: keep the run going, say what happened
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(tb.filename).name}:{tb.lineno}"
        return RecordingReport(
            item.source,
            item.recording_id,
            item.key,
            "failed",
            error=f"{shown(item.path)}: {type(exc).__name__}: {exc} ({where})",
        )
    for t in trajs:
        t.recording_id = item.recording_id
    rep.recording_id = item.recording_id
    rep.key = item.key
    write_table(trajectories_to_table(trajs), item.out_path, "trajectories", _meta(item, rep))
    return rep


def ingest_tree(
    raw_root: Path,
    store_dir: Path,
    *,
    sources: list[str] | None = None,
    config: IngestConfig = IngestConfig(),
    executor: ExecutorConfig = ExecutorConfig(),
    custom: BagPreset | None = None,
    report_path: Path | None = None,
    limits: DecodeLimits | None = DecodeLimits(),
) -> IngestReport:
    """Ingest every recording found under ``raw_root`` into ``store_dir`` (resumable, parallel).

    Each recording is decoded in a child process under ``limits`` (None: in the worker itself);
    a recording whose name cannot become an id (not UTF-8, a control character, too long) is
    reported as failed by name and not read.
    """
    raw_root, store_dir = _abs(raw_root), Path(store_dir)
    scan = scan_tree(raw_root, custom)
    found = scan.found
    single = raw_root in scan.paths  # one recording given directly: ids relative to its folder
    if single:
        raw_root = raw_root.parent
    known = [*SOURCES, *([custom.name] if custom else [])]
    if sources:
        bad = sorted(set(sources) - set(known))
        if bad:
            raise UsageError(f"unknown source(s) {', '.join(bad)}", hint=f"known: {', '.join(known)}")
        found = {k: v for k, v in found.items() if k in sources}
    # a recording given on its own that no source claims is a failure, with the reason
    failures = list(scan.unreadable) + (list(scan.unmatched) if single else [])
    if not any(found.values()) and not failures:
        first = f"; e.g. {scan.unmatched[0][0]}: {scan.unmatched[0][1]}" if scan.unmatched else ""
        raise UsageError(
            f"{raw_root}: no recordings of {', '.join(sources or known)} found{first}",
            hint="expected layouts: "
            + "; ".join(f"{name}: {spec.layout}" for name, spec in SPECS.items())
            + " (see `lcvn-bench inspect`)",
        )
    items: list[_Item] = []
    reports: list[RecordingReport | None] = []
    seen: dict[tuple[str, str], str] = {}
    for source in sorted(found):
        reader = get_reader(source, custom)
        for path in found[source]:
            rid = _recording_id(path, raw_root)
            key = reader.id_base(path)
            bad_name = id_problem(rid, key=key)
            if bad_name is not None:
                reports.append(
                    RecordingReport(source, shown(rid), "", "failed", error=f"{shown(path)}: {bad_name}")
                )
                continue
            if (source, key) in seen:
                reports.append(
                    RecordingReport(
                        source, rid, key, "skipped", error=f"same recording key as {seen[(source, key)]}"
                    )
                )
                continue
            seen[(source, key)] = rid
            items.append(
                _Item(
                    source=source,
                    path=str(path),
                    recording_id=rid,
                    key=key,
                    out_path=str(store_dir / source / f"{key}.parquet"),
                    config=config,
                    custom=custom,
                    fingerprint=fingerprint(path, config.fingerprint),
                    limits=limits,
                )
            )
            reports.append(None)
    done = iter(
        track(map_ordered(_run_guarded, items, executor, fork=True), total=len(items), label="ingest")
    )
    recs = [r if r is not None else next(done) for r in reports]
    for path, why in failures:
        error = why if why.startswith(str(path)) else f"{path}: {why}"
        recs.append(
            RecordingReport("", shown(_recording_id(path, raw_root)), "", "failed", error=shown(error))
        )
    for path, why in scan.unmatched if not single else []:
        recs.append(
            RecordingReport("", shown(_recording_id(path, raw_root)), "", "unmatched", error=shown(why))
        )
    report = IngestReport(recordings=recs, config=config.to_dict(), store=str(store_dir))
    report.write(report_path or store_dir / REPORT_NAME)
    return report
