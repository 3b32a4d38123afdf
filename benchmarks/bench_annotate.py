"""Measure the coarse annotation stage on the demo world, in one run:

1. segmentation: sub-scenes per processed trajectory, lengths (heuristic);
2. landmark colour pass: precision / recall per (frame, name) against a rendered oracle (the demo
   world re-rendered with landmark-id colours: which landmarks really cover >= min_area pixels);
3. automatic QA: catch rate per deliberate corruption of drafts, and the flag rate on clean drafts;
4. drafting throughput per backend: template, test-stub, tiny random Qwen2.5-VL on CPU, and the
   openai client against a loopback HTTP server started here (50 ms latency per request).

Usage: .venv/bin/python benchmarks/bench_annotate.py [--workdir DIR] [--skip-qwen]
(builds the demo tree and ingests it into DIR on first use; later runs reuse it).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import sys
import tempfile
import threading
import time
from collections import Counter
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # tiny_qwen
os.environ.setdefault("LCVN_BENCH_TEST_BACKENDS", "1")  # the test-stub backend is measured too
os.environ.setdefault("LCVN_BENCH_PROGRESS", "0")

from lcvn_bench.annotate import qa  # noqa: E402
from lcvn_bench.annotate.drafting import DraftConfig, annotate_segments  # noqa: E402
from lcvn_bench.annotate.landmarks import ColorConfig, landmarks_store  # noqa: E402
from lcvn_bench.annotate.metadata import compute_metadata  # noqa: E402
from lcvn_bench.annotate.segment import SegmentConfig, segment_store  # noqa: E402
from lcvn_bench.tables import read_table, table_files, table_to_trajectories  # noqa: E402


def ensure_demo(workdir: Path) -> Path:
    store = workdir / "01_trajectories"
    if not store.exists():
        from lcvn_bench.demo.tree import write_demo_tree
        from lcvn_bench.ingest.pipeline import ingest_tree

        write_demo_tree(workdir / "00_raw", seed=0)
        ingest_tree(workdir / "00_raw" / "raw", store)
    return store


def trajectories(store: Path) -> list:
    out = []
    for f in table_files(store):
        out += table_to_trajectories(read_table(f, "trajectories"))
    return out


# ---- 2. landmark oracle --------------------------------------------------------------------------


def oracle_visible(workdir: Path, trajs: list, min_area_px: int) -> dict[tuple[str, int], set[str]]:
    """(traj_id, frame) -> landmark names covering >= min_area_px pixels, for sources with real clocks."""
    import cv2

    from lcvn_bench.demo.render import CameraConfig, Renderer
    from lcvn_bench.demo.tree import RecordingSpec, demo_recording
    from lcvn_bench.demo.world import World

    manifest = json.loads((workdir / "00_raw" / "demo.json").read_text())
    seed = manifest["config"]["seed"]
    specs = manifest["config"]["recordings"]
    by_rec = {f"{s['source']}/{s['rel_path']}": (i, s) for i, s in enumerate(specs)}
    truth: dict[tuple[str, int], set[str]] = {}
    cache: dict[str, tuple] = {}
    for t in trajs:
        if t.source not in ("scand", "huron", "tartan_drive") or t.recording_id not in by_rec:
            continue  # ReCon / GO Stanford frames carry synthetic clocks: no exact pose lookup
        if t.recording_id not in cache:
            i, s = by_rec[t.recording_id]
            spec = RecordingSpec(**{**s, "quirks": tuple(s["quirks"])})
            rec = demo_recording(spec, i, seed=seed)
            w = rec.world
            rgb = np.zeros_like(w.rgb)
            # Landmark k+1 -> (255, 8 * (id % 32), 8 * (id // 32)): shading scales all channels alike,
            # so the channel ratios survive; walls black; sky (b > r) and floor (r < 110) never decode.
            for k, lm in enumerate(w.landmarks):
                code = k + 1
                for e in lm.segments():
                    rgb[np.all(np.isclose(w.segments, e), axis=1)] = (255, 8 * (code % 32), 8 * (code // 32))
            idw = World(w.segments, rgb, w.height_m, w.is_wall, w.landmarks, w.bounds_m)
            p = rec.profile
            cam = CameraConfig(
                p.width, p.height, hfov_deg=p.hfov_deg, cam_height_m=p.cam_height_m, fisheye=p.fisheye
            )
            cache[t.recording_id] = (rec, Renderer(idw, cam))
        rec, renderer = cache[t.recording_id]
        poses = rec.route.pose_at((t.t_ns - rec.start_ns) / 1e9)
        for fi, (x, y, yaw) in enumerate(poses):
            img = renderer.render(float(x), float(y), float(yaw)).astype(np.int32)
            r, g, b = img[..., 0], img[..., 1], img[..., 2]
            rr = np.maximum(r, 1) / 255.0
            code = np.rint(b / rr / 8.0) * 32 + np.rint(g / rr / 8.0)
            ids = np.where((r >= 150) & (b < 0.6 * r), code - 1, -1)
            ids = cv2.resize(ids.astype(np.int16), (t.width, t.height), interpolation=cv2.INTER_NEAREST)
            vals, counts = np.unique(ids[ids >= 0], return_counts=True)
            names = {
                rec.world.landmarks[int(v)].kind
                for v, c in zip(vals, counts, strict=True)
                if c >= min_area_px and int(v) < len(rec.world.landmarks)
            }
            truth[(t.traj_id, fi)] = names
    return truth


def bench_landmarks(workdir: Path, store: Path, trajs: list) -> dict:
    cfg = ColorConfig()
    out = workdir / "bench_landmarks.parquet"
    t0 = time.perf_counter()
    rep = landmarks_store(store, out)
    secs = time.perf_counter() - t0
    truth = oracle_visible(workdir, trajs, cfg.min_area_px)
    pred: dict[tuple[str, int], set[str]] = {}
    for r in read_table(out, "landmarks").to_pylist():
        pred.setdefault((r["traj_id"], r["frame"]), set()).add(r["name"])
    per = Counter()
    for key, names in truth.items():
        p = pred.get(key, set())
        for n in p | names:
            per[(n, "tp" if n in p and n in names else "fp" if n in p else "fn")] += 1
    tot = Counter()
    for (_n, k), v in per.items():
        tot[k] += v
    by_name = {}
    for n in sorted({n for n, _ in per}):
        tp, fp, fn = per[(n, "tp")], per[(n, "fp")], per[(n, "fn")]
        by_name[n] = {
            "precision": round(tp / max(1, tp + fp), 3),
            "recall": round(tp / max(1, tp + fn), 3),
            "true_frames": tp + fn,
        }
    return {
        "frames_scored": len(truth),
        "precision": round(tot["tp"] / max(1, tot["tp"] + tot["fp"]), 3),
        "recall": round(tot["tp"] / max(1, tot["tp"] + tot["fn"]), 3),
        "by_name": by_name,
        "frames_per_s": round(rep.frames / secs, 1),
    }


# ---- 3. QA corruptions ----------------------------------------------------------------------------

_SWAP = {"left": "right", "right": "left", "Left": "Right", "Right": "Left"}


def corrupt(kind: str, text: str, style: str, lms: list[dict], rng: random.Random) -> str | None:
    """A corrupted copy of a draft, or None when the corruption does not apply to it."""
    if kind == "swap_left_right":
        if not qa.mentioned_turns(text) or "around" in qa.mentioned_turns(text):
            return None
        return re.sub(r"\b(left|right|Left|Right)\b", lambda m: _SWAP[m.group(1)], text)
    if kind == "swap_one_turn":  # only one of two or more turns flips: the subtle version
        spans = list(qa._TURN_RE.finditer(text.lower()))
        spans = [m for m in spans if not m.group("uturn")]
        if len(spans) < 2:
            return None
        m = spans[rng.randrange(len(spans))]
        seg = text[m.start() : m.end()]
        return text[: m.start()] + re.sub(r"(left|right)", lambda x: _SWAP[x.group(1)], seg) + text[m.end() :]
    if kind == "drop_turn":  # one turn clause left out
        spans = [m for m in qa._TURN_RE.finditer(text) if not m.group("uturn")]
        if not spans:
            return None
        m = spans[rng.randrange(len(spans))]
        return re.sub(r"\s{2,}", " ", (text[: m.start()] + "continue" + text[m.end() :]))
    if kind == "drop_stop":
        out = re.sub(r",? ?(?:and |then )?(?:come to a stop|stop)\b[^.]*", "", text)
        return out if out != text else None
    if kind == "insert_turn":
        d = rng.choice(["left", "right"])
        parts = text.split(", ")
        k = rng.randrange(1, len(parts) + 1) if len(parts) > 1 else 1
        return (
            ", ".join([*parts[:k], f"turn {d}", *parts[k:]])
            if len(parts) > 1
            else text.replace(" and ", f", turn {d} and ", 1)
            if " and " in text
            else None
        )
    if kind == "remove_landmark":
        if style != "landmark":
            return None
        out = text
        for lm in lms:
            words = lm["name"].split()
            out = re.sub(rf"\b(?:an?|the)\s+{re.escape(lm['name'])}\b", "the spot", out)
            out = re.sub(rf"\b{re.escape(words[-1])}s?\b", "spot", out)
        return out if out != text else None
    if kind == "truncate":
        words = text.split()
        return " ".join(words[: max(2, int(len(words) * 0.55))]).rstrip(".,")
    if kind == "overlong":
        return text + " Keep an eye on your surroundings as you go along the way." * 12
    raise ValueError(kind)


EXPECTED = {
    "swap_left_right": {"turn_direction", "turn_order"},
    "swap_one_turn": {"turn_direction", "turn_order"},
    "drop_turn": {"turn_missing"},
    "drop_stop": {"stop_missing"},
    "insert_turn": {"turn_hallucinated", "turn_extra", "turn_direction", "turn_order"},
    "remove_landmark": {"landmark_missing"},
    "truncate": {"truncated", "length_short", "stop_missing"},
    "overlong": {"length_long"},
}


def bench_qa(workdir: Path, store: Path, seg: Path, lm: Path, trajs: list) -> dict:
    ins = workdir / "bench_qa_instructions.parquet"
    ins.unlink(missing_ok=True)
    annotate_segments(store, seg, ins, landmarks_path=lm)
    from lcvn_bench.annotate.landmarks import read_landmark_rows, summarize_landmarks

    by_id = {t.traj_id: t for t in trajs}
    segs = {s["segment_id"]: s for s in read_table(seg, "segments").to_pylist()}
    lm_rows = read_landmark_rows(lm)
    vocab = sorted({r["name"] for rows in lm_rows.values() for r in rows})
    rng = random.Random(0)
    clean_flags: Counter = Counter()
    n_clean = n_flagged = 0
    caught: Counter = Counter()
    applied: Counter = Counter()
    for row in read_table(ins, "instructions").to_pylist():
        s = segs[row["segment_id"]]
        t = by_id[s["traj_id"]]
        a, b = s["start"], s["stop"]
        meta = compute_metadata(t.xy_m[a:b], t.yaw_rad[a:b], step_scale_m=t.step_scale_m, t_ns=t.t_ns[a:b])
        lms = summarize_landmarks(lm_rows.get(t.traj_id, []), a, b, t.width)
        flags = qa.flag_codes(qa.check_draft(row["text"], row["style"], meta, lms, vocabulary=vocab))
        n_clean += 1
        # landmark_missing on a segment where nothing was detected is a true flag, not a false one
        false = [f for f in flags if not (f == "landmark_missing" and not lms)]
        n_flagged += bool(false)
        clean_flags.update(false)
        for kind in EXPECTED:
            bad = corrupt(kind, row["text"], row["style"], lms, rng)
            if bad is None:
                continue
            applied[kind] += 1
            got = set(qa.flag_codes(qa.check_draft(bad, row["style"], meta, lms, vocabulary=vocab)))
            caught[kind] += bool(got & EXPECTED[kind])
    return {
        "drafts": n_clean,
        "clean_false_flag_rate": round(n_flagged / max(1, n_clean), 4),
        "clean_false_flags": dict(clean_flags),
        "catch_rate": {
            k: {"n": applied[k], "caught": round(caught[k] / max(1, applied[k]), 3)} for k in EXPECTED
        },
    }


PAPER = {  # the LCVN paper's appendix examples: human-written, two routes, three styles each
    "straight": [
        ("concise", "Walk straight ahead and stop at the intersection."),
        (
            "intricate",
            "You are on a wide sidewalk lined with trees on both sides. A pedestrian is approaching from "
            "the front. Continue walking until a red stall appears on your right, with three people gathered "
            "around it, and stop in front of the stall.",
        ),
        ("landmark", "Walk along the sidewalk until you reach a red stall ahead, and stop in front of it."),
    ],
    "left": [
        ("concise", "Walk straight ahead, turn left at the first corner, and stop along the wall."),
        (
            "intricate",
            "Proceed straight along the gray corridor, passing a row of white cabinets and a "
            "glass-walled office on your left where people appear to be working. Continue forward until "
            "you reach a gray door, with a small white trash bin positioned to its left. Then turn left "
            "into another gray corridor and stop along the wall on your left.",
        ),
        (
            "landmark",
            "Walk straight down the corridor, passing a glass-walled office on your left. Continue "
            "until you reach a gray door, then turn left and stop along the wall on your left.",
        ),
    ],
}


def bench_qa_paper() -> dict:
    """QA on the paper's human-written examples (clean and corrupted), on matching scripted paths."""
    from lcvn_bench.annotate.synthetic import script_poses

    paths = {"straight": [("fwd", 30)], "left": [("fwd", 20), ("turn", 90, 4), ("fwd", 8)]}
    lms = {
        "straight": [
            {"name": "red stall", "first_frame": 10, "last_frame": 30, "n_frames": 20, "side": "right"}
        ],
        "left": [
            {"name": "glass office", "first_frame": 2, "last_frame": 14, "n_frames": 12, "side": "left"},
            {"name": "gray door", "first_frame": 12, "last_frame": 22, "n_frames": 10, "side": "ahead"},
            {"name": "white cabinet", "first_frame": 0, "last_frame": 8, "n_frames": 8, "side": "left"},
        ],
    }
    vocab = [
        "red stall",
        "gray door",
        "white cabinet",
        "green tree",
        "glass office",
        "yellow sign",
        "blue bench",
    ]
    rng = random.Random(1)
    clean, caught, applied = [], Counter(), Counter()
    for key, drafts in PAPER.items():
        xy, yaw = script_poses(paths[key])
        meta = compute_metadata(xy, yaw, step_scale_m=0.25)
        for style, text in drafts:
            clean.append(qa.flag_codes(qa.check_draft(text, style, meta, lms[key], vocabulary=vocab)))
            for kind in EXPECTED:
                for _ in range(3 if kind == "insert_turn" else 1):
                    bad = corrupt(kind, text, style, lms[key], rng)
                    if bad is None:
                        continue
                    applied[kind] += 1
                    got = set(qa.flag_codes(qa.check_draft(bad, style, meta, lms[key], vocabulary=vocab)))
                    caught[kind] += bool(got & EXPECTED[kind])
    return {
        "drafts": len(clean),
        "clean_flagged": sum(bool(c) for c in clean),
        "clean_flags": [c for c in clean if c],
        "catch_rate": {
            k: {"n": applied[k], "caught": round(caught[k] / max(1, applied[k]), 3)} for k in EXPECTED
        },
    }


# ---- 4. throughput --------------------------------------------------------------------------------


def _loopback_server(latency_s: float) -> tuple[ThreadingHTTPServer, str]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_POST(self):
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            time.sleep(latency_s)
            keys = body["response_format"]["json_schema"]["schema"]["required"]
            content = json.dumps({k: "Walk straight ahead and stop." for k in keys})
            out = json.dumps({"choices": [{"message": {"content": content}}]}).encode()
            self.send_response(200)
            self.send_header("Content-Length", str(len(out)))
            self.end_headers()
            self.wfile.write(out)

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"http://127.0.0.1:{httpd.server_address[1]}/v1"


def bench_throughput(workdir: Path, store: Path, seg: Path, lm: Path, skip_qwen: bool, n_qwen: int) -> dict:
    out = {}

    def run(label: str, segs_path: Path, **kw) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            rep = annotate_segments(store, segs_path, Path(tmp) / "ins.parquet", landmarks_path=lm, **kw)
        out[label] = {
            "items": rep.drafted,
            "items_per_s": rep.items_per_s,
            "failed": len(rep.failed),
            "seconds_total": rep.seconds,
        }

    run("template", seg)
    run("test-stub", seg, backend="test-stub")
    httpd, url = _loopback_server(0.05)
    try:
        for c in (1, 8):
            run(
                f"openai loopback (50 ms/request, concurrency {c})",
                seg,
                backend="openai",
                backend_options={"base_url": url, "concurrency": c, "model": "loopback"},
                batch_size=16,
            )
    finally:
        httpd.shutdown()
    if not skip_qwen:
        import pyarrow as pa
        from tiny_qwen import build_tiny_qwen

        from lcvn_bench.tables import write_table

        small = workdir / "bench_segments_small.parquet"
        write_table(
            pa.Table.from_pylist(
                read_table(seg, "segments").to_pylist()[:n_qwen], schema=read_table(seg, "segments").schema
            ),
            small,
            "segments",
        )
        with tempfile.TemporaryDirectory() as tmp:
            path = str(build_tiny_qwen(Path(tmp) / "tiny"))
            for mode in ("video", "images"):
                run(
                    f"qwen tiny random CPU ({mode}, 8 frames, 32 new tokens, no retries)",
                    small,
                    backend="qwen",
                    backend_options={
                        "model": path,
                        "frames_as": mode,
                        "max_new_tokens": 32,
                        "local_files_only": True,
                        "device": "cpu",
                    },
                    batch_size=4,
                    config=DraftConfig(json_retries=0, max_frames=8),
                )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, default=ROOT / ".bench" / "annotate")
    ap.add_argument("--skip-qwen", action="store_true")
    ap.add_argument("--qwen-segments", type=int, default=8)
    args = ap.parse_args()
    store = ensure_demo(args.workdir)
    trajs = trajectories(store)
    seg = args.workdir / "bench_segments.parquet"
    srep = segment_store(store, seg, config=SegmentConfig())
    results = {
        "segmentation": {
            "trajectories": srep.trajectories,
            "segments": srep.segments,
            "segments_per_trajectory": srep.segments_per_trajectory,
            "mean_len": srep.mean_len,
            "min_len": srep.min_len,
            "max_len": srep.max_len,
            "skipped": len(srep.skipped),
            "seconds": srep.seconds,
        },
        "landmarks": bench_landmarks(args.workdir, store, trajs),
    }
    lm = args.workdir / "bench_landmarks.parquet"
    results["qa"] = bench_qa(args.workdir, store, seg, lm, trajs)
    results["qa_paper_examples"] = bench_qa_paper()
    results["throughput"] = bench_throughput(args.workdir, store, seg, lm, args.skip_qwen, args.qwen_segments)
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
