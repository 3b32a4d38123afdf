"""The dataset card (README.md) of an export: YAML front matter that ``datasets.load_dataset(dir)``
reads (configs with the four custom split names, features so frames decode as ``List(Image())``),
then what a user needs: features with units and frames, provenance, source licences, how the data
was built and verified.

YAML is written here by a small emitter (strings as JSON, which is valid YAML) so the export needs
neither PyYAML nor ``datasets``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import pyarrow as pa

from lcvn_bench import __version__
from lcvn_bench.records import SPLITS, STATUSES, STYLES
from lcvn_bench.tables import DATASET

#: Where each source is published and what is known about its licence. This project does not
#: relicense anything: users must check each source's own terms.
SOURCE_INFO: dict[str, dict[str, str]] = {
    "go_stanford": {
        "name": "GO Stanford",
        "where": "Stanford (Hirose et al., 'Deep Visual MPC-Policy Learning for Navigation'); processed "
        "copies are distributed with the visualnav-transformer data instructions",
        "licence": "not stated in the material this project checked; check the authors' release",
    },
    "recon": {
        "name": "ReCon",
        "where": "UC Berkeley RAIL (Shah et al., 'Rapid Exploration for Open-World Navigation with "
        "Latent Goal Models'), recon_release HDF5 archive from the project page",
        "licence": "not stated in the material this project checked; check the project page",
    },
    "scand": {
        "name": "SCAND",
        "where": "UT Austin (Karnan et al., 'Socially CompliAnt Navigation Dataset'), Texas Data Repository",
        "licence": "the Texas Data Repository entry states the licence; check it before use",
    },
    "huron": {
        "name": "HuRoN / SACSoN",
        "where": "UC Berkeley / Toyota (Hirose et al., 'SACSoN: Scalable Autonomous Control for Social "
        "Navigation'), project page download",
        "licence": "not stated in the material this project checked; check the project page",
    },
    "tartan_drive": {
        "name": "TartanDrive 1.0",
        "where": "CMU AirLab (Triest et al., 'TartanDrive: A Large-Scale Dataset for Learning Off-Road "
        "Dynamics Models'), project GitHub / download links",
        "licence": "check the TartanDrive repository and download page",
    },
}

FEATURE_DOCS: dict[str, str] = {
    "id": "benchmark trajectory id, `<parent_traj_id>_s<k>` (keeps the reference source prefix); in a "
    "test split published without answers an opaque `<source>_test_<16 hex>`",
    "source": "source dataset (go_stanford, recon, scand, huron, tartan_drive)",
    "recording_id": "raw recording the trajectory was cut from, relative to the raw root; the split unit",
    "split": "train, val_seen, val_unseen or test",
    "parent_traj_id": "processed trajectory (reference naming) this sub-scene was cut from",
    "segment_start": "index of the first frame in the parent trajectory; null in a test split published "
    "without answers",
    "frames": "T RGB JPEG frames at 4 Hz (`Image` structs: bytes + `<id>/<i>.jpg`); in a test split "
    "published without answers: the start frame only (navigation part) or the context frames 0-3 "
    "(imagination part, see `test_tracks.json`)",
    "position_m": "(T, 2) positions x, y in the recording's odometry (world) frame, metres; x forward, "
    "y left (REP-103); in a test split without answers: null (navigation part) or published "
    "(imagination part)",
    "yaw_rad": "(T,) heading in the world frame, radians, counter-clockwise, wrapped to (-pi, pi]",
    "delta": "(T-1, 3) world-frame steps [x[t+1]-x[t], y[t+1]-y[t] (m), wrap(yaw[t+1]-yaw[t]) (rad)], "
    "the LCVN release's `delta`",
    "step_scale_m": "the source's mean step at 4 Hz in metres; position_m / step_scale_m gives the "
    "normalised step units the LCVN paper trains on",
    "instructions": "instruction text per style (concise, intricate, landmark); null where none is published",
    "instruction_status": "per style: draft (machine, unreviewed), failed, accepted, edited "
    "(human-verified), rejected",
    "instruction_producer": "per style: drafting backend (template, qwen, openai) or human",
    "qa_flags": "per style: automatic QA checks the instruction tripped (empty list = none)",
}


def _type_yaml(t: pa.DataType, name: str) -> Any:
    """One feature in the ``datasets`` YAML feature-list form."""
    if name == "frames":
        return {"list": "image"}
    if pa.types.is_list(t):
        inner = _type_yaml(t.value_type, "")
        return {"list": inner.get("dtype", inner)}
    if pa.types.is_struct(t):
        return {"struct": [{"name": f.name, **_type_yaml(f.type, f.name)} for f in t]}
    dtype = {pa.string(): "string", pa.int32(): "int32", pa.int64(): "int64", pa.float64(): "float64"}
    return {"dtype": dtype[t]}


def features_yaml() -> list[dict[str, Any]]:
    return [{"name": f.name, **_type_yaml(f.type, f.name)} for f in DATASET]


def _emit(obj: Any, indent: int = 0) -> list[str]:
    pad = " " * indent
    out: list[str] = []
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            if isinstance(v, (Mapping, list)) and v:
                out.append(f"{pad}{k}:")
                out += _emit(v, indent + 2)
            else:
                out.append(f"{pad}{k}: {_scalar(v)}")
    elif isinstance(obj, list):
        for v in obj:
            if isinstance(v, (Mapping, list)) and v:
                sub = _emit(v, indent + 2)
                out.append(f"{pad}- {sub[0].lstrip()}")
                out += sub[1:]
            else:
                out.append(f"{pad}- {_scalar(v)}")
    return out


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return json.dumps(v)
    if isinstance(v, (list, dict)):
        return "[]" if isinstance(v, list) else "{}"
    if v is None:
        return "null"
    s = str(v)
    return (
        s
        if s.replace("_", "").replace("-", "").replace("/", "").replace("*", "").replace(".", "").isalnum()
        else json.dumps(s)
    )


#: What a card built from the procedural demo world says, in its title and front matter.
SYNTHETIC_MARK = "synthetic demo data"
#: The Hub's size buckets (``size_categories``), by number of rows.
_SIZE_BUCKETS = (
    (1_000, "n<1K"),
    (10_000, "1K<n<10K"),
    (100_000, "10K<n<100K"),
    (1_000_000, "100K<n<1M"),
    (10_000_000, "1M<n<10M"),
    (100_000_000, "10M<n<100M"),
    (1_000_000_000, "100M<n<1B"),
)


def size_category(rows: int) -> str:
    """The Hub ``size_categories`` bucket of a dataset with ``rows`` rows."""
    for limit, name in _SIZE_BUCKETS:
        if rows < limit:
            return name
    return "1B<n<10B"


def display_name(pretty_name: str, synthetic: bool) -> str:
    """The dataset's name as the card title, ``pretty_name`` and manifests show it."""
    return (
        f"{pretty_name} ({SYNTHETIC_MARK})"
        if synthetic and SYNTHETIC_MARK not in pretty_name
        else pretty_name
    )


def front_matter(
    splits_present: list[str],
    shard_glob: Mapping[str, str | list[str]],
    pretty_name: str,
    *,
    rows: int = 0,
    synthetic: bool = False,
) -> str:
    tags = ["navigation", "vision-language", "lcvn", "trajectories"] + (["synthetic"] if synthetic else [])
    licence = (
        # the demo world is generated by lcvn-bench: its data carries the project's licence
        {"license": "apache-2.0"}
        if synthetic
        else {
            # derived from five datasets with their own terms: summarised as "other", table in the body
            "license": "other",
            "license_name": "per-source-terms",
            "license_details": "Derived from GO Stanford, ReCon, SCAND, HuRoN and TartanDrive; each "
            "source's own terms apply (see 'Sources and licences' in this card).",
        }
    )
    meta = {
        "pretty_name": pretty_name,
        **({"synthetic": True, "synthetic_source": "lcvn-bench procedural demo world"} if synthetic else {}),
        **licence,
        "language": ["en"],
        "size_categories": [size_category(rows)],
        "task_categories": ["robotics"],
        "tags": tags,
        "configs": [
            {
                "config_name": "default",
                "default": True,
                "data_files": [{"split": s, "path": shard_glob[s]} for s in splits_present],
            }
        ],
        "dataset_info": {"features": features_yaml()},
    }
    return "---\n" + "\n".join(_emit(meta)) + "\n---\n"


def synthetic_folder_note(name: str) -> str:
    """README.md at the root of an LCVN folder tree built from the demo world."""
    meta = {"pretty_name": name, "synthetic": True, "synthetic_source": "lcvn-bench procedural demo world"}
    return (
        "---\n" + "\n".join(_emit(meta)) + "\n---\n"
        f"# {name}\n\n"
        "**Synthetic demo data**: these LCVN folders were written from lcvn-bench's procedural demo\n"
        "world, not from robot recordings. Use them to try loaders and tools, never to report results.\n"
    )


def render_card(info: Mapping[str, Any]) -> str:
    """README.md for an export. ``info`` is the export report (see ``export.export_dataset``)."""
    splits_present = [s for s in SPLITS if info["splits"].get(s, {}).get("rows", 0) > 0]
    # The exact shard files, not a glob: their names carry their content digest, and ``datasets``
    # keys its cache on these patterns, so two different exports never share a cache entry.
    glob = {s: info["splits"][s].get("files") or f"data/{s}-*.parquet" for s in splits_present}
    synthetic = bool(info.get("synthetic"))
    name = display_name(info.get("pretty_name") or "LCVN (lcvn-bench build)", synthetic)
    rows = sum(int(info["splits"][s].get("rows", 0)) for s in splits_present)
    L = [front_matter(splits_present, glob, name, rows=rows, synthetic=synthetic), f"# {name}", ""]
    if synthetic:
        L += [
            "**Synthetic demo data.** Every trajectory, frame and instruction here comes from lcvn-bench's",
            "procedural demo world (`lcvn-bench demo`), not from a robot. The source names below only say",
            "which dataset's recording layout each demo recording imitates. Use it to try the tools; never",
            "report its numbers as results on LCVN.",
            "",
        ]
    L += [
        "Language-conditioned visual navigation trajectories: 4 Hz camera frames, world-frame poses and",
        "three instruction styles per trajectory (concise, intricate, landmark), built with",
        f"lcvn-bench {info.get('package_version', __version__)}.",
        "",
        "```python",
        "from datasets import load_dataset",
        'ds = load_dataset("<this folder or repo id>")   # DatasetDict: ' + ", ".join(splits_present),
        'ds["train"][0]["frames"][0]                    # a PIL image',
        "```",
        "",
        "Without `datasets`: `lcvn_bench.dataset.rows.read_split(dir, split)` (pyarrow only).",
        "",
        "## Splits",
        "",
        "| split | trajectories | frames | test answers |",
        "|---|---:|---:|---|",
    ]
    for s in splits_present:
        v = info["splits"][s]
        ans = "n/a" if s != "test" else ("published" if v.get("with_answers") else "withheld (see below)")
        L.append(f"| {s} | {v['rows']} | {v['frames']} | {ans} |")
    L += [
        "",
        "Splits are assigned per raw recording (nothing cut from one recording is in two splits), with a",
        f"seeded hash (seed {info.get('split_seed', '?')}): the four seen sources fill "
        "train / val_seen / test "
        "80/10/10 and TartanDrive fills val_unseen / test 50/50, in trajectories.",
    ]
    if not info.get("test_with_answers", False) and "test" in splits_present:
        L += [
            "",
            "The test split is for a leaderboard, in two parts named in `test_tracks.json` (whole",
            "recordings each): the navigation part is published with the start frame and the",
            "instructions only (poses null); the imagination part with the context frames 0-3, the",
            "poses and the actions, its later frames withheld. The ground truth is held privately by",
            "the benchmark maintainers; submit predictions to be scored.",
        ]
    L += ["", "## Features", "", "| column | meaning |", "|---|---|"]
    L += [f"| `{k}` | {v} |" for k, v in FEATURE_DOCS.items()]
    L += [
        "",
        "Frames: the recording's odometry frame. To evaluate, poses are re-expressed in the start pose's",
        "frame: p' = R(-yaw0)(p - p0), yaw' = wrap(yaw - yaw0).",
        "",
        "## Instructions and verification",
        "",
    ]
    counts = info.get("instruction_status", {})
    L += ["| style | " + " | ".join(STATUSES) + " |", "|---|" + "---:|" * len(STATUSES)]
    for st in STYLES:
        c = counts.get(st, {})
        L.append(f"| {st} | " + " | ".join(str(c.get(k, 0)) for k in STATUSES) + " |")
    published = info.get("published_status", counts)
    verified = sum(c.get(k, 0) for c in published.values() for k in ("accepted", "edited"))
    drafts = sum(c.get("draft", 0) for c in published.values())
    shown = sum(sum(c.values()) for c in published.values())
    L += [
        "",
        "The table counts every instruction of the exported splits, published or not (rejected and",
        f"failed texts are never published); {shown} of them are published.",
        "",
    ]
    if drafts:
        L.append(
            f"**{drafts} published instruction(s) are machine drafts that no person has reviewed** (status "
            "`draft`); filter on `instruction_status` for the human-verified ones (`accepted`, `edited`)."
        )
    L.append(
        f"{verified} instruction(s) are human-verified. Only verified instructions were exported."
        if info.get("require_verified")
        else f"{verified} instruction(s) are human-verified."
    )
    dropped = info.get("dropped", [])
    if dropped:
        L.append(
            f"{len(dropped)} trajectory(ies) were left out (no publishable instruction); "
            "see the export report."
        )
    L += ["", "## Sources and licences", ""]
    if synthetic:
        L += [
            "None: the data is generated by lcvn-bench (Apache-2.0). The `source` column names the real",
            "dataset whose layout a demo recording imitates; nothing of that dataset is in it.",
            "",
        ]
    else:
        L += ["| source | where it is published | licence |", "|---|---|---|"]
        for src in sorted(info.get("sources", [])):
            si = SOURCE_INFO.get(
                src, {"name": src, "where": "custom source", "licence": "check with its owner"}
            )
            L.append(f"| {si['name']} (`{src}`) | {si['where']} | {si['licence']} |")
        L += [
            "",
            "This dataset is derived from the sources above and inherits their terms (front matter:",
            "`license: other`). lcvn-bench does not relicense them: check each source's licence before",
            "using or redistributing this data.",
        ]
    L += [
        "",
        "## How it was built",
        "",
        "ingest (4 Hz sampling, backward-motion filter) -> segment (sub-scenes) -> landmarks -> instruction",
        "drafts -> review -> split -> export. Provenance of this export:",
        "",
        "```json",
        json.dumps(info.get("provenance", {}), indent=2, sort_keys=True),
        "```",
        "",
    ]
    return "\n".join(L)
