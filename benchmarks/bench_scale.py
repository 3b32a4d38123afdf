"""Every post-ingest stage at dataset size, from the CLI: seconds, peak RSS and growth per stage.

Generates a synthetic trajectory store of N trajectories in the real table format
(``lcvn_bench.dataset.synthetic.write_scale_store``: one part file per recording, ~36 frames of 4 Hz
poses per trajectory, real JPEG frames showing a colour landmark) and runs, each as its own
``lcvn-bench`` process: segment, landmarks, annotate (template drafter), split, export (with the
private test manifest), baseline retrieval on the test split (cold embedding cache: every training
and test instruction embedded), score of it against the private test manifest, and show --index
of val_seen. Peak RSS is the stage process's own VmHWM, polled from /proc (see
``run_stage``), and in brackets the largest RSS of its whole process tree (it and its workers).

    .venv/bin/python benchmarks/bench_scale.py                      # N = 5,000
    .venv/bin/python benchmarks/bench_scale.py --sizes 1000 5000    # growth between sizes
    .venv/bin/python benchmarks/bench_scale.py --sizes 5000 40000 --large   # LCVN size (~39k)
    .venv/bin/python benchmarks/bench_scale.py --frame-size 160x120 --sizes 5000

Goals: the whole offline 40k build under 30 min on 2 cores, peak RSS of every stage under 1.5 GB
and flat in N (the peak at 40k within 20 % of the peak at 10k). The load average is printed
beside the numbers.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LARGE = 20_000  # sizes at or above this need --large
STAGES = ("segment", "landmarks", "annotate", "split", "export", "retrieval", "score", "show-index")


#: The CLI as a Python one-liner (cli/main.py has no ``__main__`` block), for the baseline source tree;
#: ``-P``: without it ``-c`` puts the current folder ahead of PYTHONPATH, and a run from the checkout
#: would time the checkout instead of the baseline.
PY_CLI = [sys.executable, "-P", "-c", "from lcvn_bench.cli.main import main; main()"]


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("lcvn-bench")
    return [str(exe)] if exe.is_file() else PY_CLI


def _commands(
    w: Path, workers: int, out: Path | None = None, store: Path | None = None
) -> dict[str, list[str]]:
    """The CLI line of each stage; inputs under ``w``, each stage's outputs under ``out`` (default ``w``)."""
    o = out or w
    store = store or w / "01_trajectories"
    seg = w / "02_segments" / "segments.parquet"
    lm, ins = w / "03_drafts" / "landmarks.parquet", w / "03_drafts" / "instructions.parquet"
    ds, preds = w / "06_dataset", w / "preds" / "retrieval.jsonl"
    jobs = ["--workers", str(workers)]
    return {
        "segment": ["segment", str(store), "--out", str(o / "02_segments" / "segments.parquet"), *jobs],
        "landmarks": ["landmarks", str(store), "--out", str(o / "03_drafts" / "landmarks.parquet"), *jobs],
        "annotate": [
            "annotate",
            str(store),
            "--segments",
            str(seg),
            "--landmarks",
            str(lm),
            "--out",
            str(o / "03_drafts" / "instructions.parquet"),
            *jobs,
        ],
        "split": ["split", str(seg), "--out", str(o / "05_splits"), "--instructions", str(ins)],
        "export": [
            "export",
            "--store",
            str(store),
            "--segments",
            str(seg),
            "--instructions",
            str(ins),
            "--splits",
            str(w / "05_splits"),
            "--out",
            str(o / "06_dataset"),
            "--private",
            str(o / "06_private"),
        ],
        "retrieval": [
            "baseline",
            "retrieval",
            "--dataset",
            str(ds),
            "--split",
            "test",
            "--out",
            str(o / "preds" / "retrieval.jsonl"),
        ],
        "score": [
            "score",
            str(preds),
            "--dataset",
            str(ds),
            "--split",
            "test",
            "--manifest",
            str(w / "06_private" / "test_manifest.json"),
            "--out",
            str(o / "preds" / "retrieval.scores.json"),
        ],
        "show-index": ["show", str(ds), "--index", "--split", "val_seen", "--out", str(o / "browse"), *jobs],
    }


def _status_kib(pid: int, key: str) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                kids = [int(k) for k in (task / "children").read_text().split()]
                out += kids
                todo += kids
        except (OSError, ValueError):
            continue
    return out


def run_stage(argv: list[str], env: dict[str, str], log: Path) -> tuple[float, float, float, float, int]:
    """(wall s, CPU s, peak RSS MiB of the stage's process, peak RSS MiB of its whole process tree,
    exit code) of one CLI process.

    Peak RSS is the process's own VmHWM (/proc/PID/status, reset at exec), read every 50 ms until it
    exits; ``ru_maxrss`` is not used because Linux carries the parent's RSS into it. The tree figure
    is the largest sum of VmRSS of the process and its workers seen in one reading. CPU seconds
    include the workers (``wait4`` of the process, which waited for them).
    """
    import threading

    peak = {"hwm": 0, "tree": 0}
    with log.open("w") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)
        done = threading.Event()

        def poll() -> None:
            while not done.is_set():
                peak["hwm"] = max(peak["hwm"], _status_kib(proc.pid, "VmHWM"))
                tree = _status_kib(proc.pid, "VmRSS") + sum(
                    _status_kib(k, "VmRSS") for k in _descendants(proc.pid)
                )
                peak["tree"] = max(peak["tree"], tree)
                done.wait(0.05)

        watcher = threading.Thread(target=poll, daemon=True)
        watcher.start()
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
        done.set()
        watcher.join()
    proc.returncode = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    return seconds, cpu, peak["hwm"] / 1024, max(peak["tree"], peak["hwm"]) / 1024, proc.returncode


def _loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()
    except OSError:
        return "?"


def bench_size(n: int, root: Path, args: argparse.Namespace) -> dict:
    from lcvn_bench.dataset.synthetic import write_scale_cuts, write_scale_store

    w = root / f"n{n}"
    shutil.rmtree(w, ignore_errors=True)
    t0 = time.perf_counter()
    info = write_scale_store(w / "01_trajectories", n, size=args.frames, seed=n)
    made = time.perf_counter() - t0
    print(
        f"N={n:,}: store of {info['trajectories']:,} trajectories, {info['frames']:,} frames, "
        f"{info['recordings']:,} part files, written in {made:.1f} s",
        flush=True,
    )
    env = {**os.environ, "LCVN_BENCH_PROGRESS": "0", "LCVN_BENCH_CACHE": str(w / "cache")}
    out: dict[str, dict] = {}

    def run(name: str, argv: list[str], env: dict[str, str]) -> bool:
        load0 = _loadavg()
        sec, cpu, rss, tree, rc = run_stage(argv, env, w / f"{name}.log")
        out[name] = dict(
            seconds=round(sec, 2),
            cpu_s=round(cpu, 2),
            peak_rss_mib=round(rss, 1),
            tree_rss_mib=round(tree, 1),
            rc=rc,
            load=load0,
        )
        flag = "" if rc == 0 else f"  FAILED (exit {rc}, see {w / f'{name}.log'})"
        print(
            f"  {name:<25} {sec:7.1f} s wall {cpu:7.1f} s CPU {rss:5.0f} MiB ({tree:.0f} tree) {load0}{flag}",
            flush=True,
        )
        return rc == 0

    if args.synthetic_cuts:
        t0 = time.perf_counter()
        n_seg = write_scale_cuts(w / "01_trajectories", w / "02_segments" / "segments.parquet",
                                 w / "03_drafts" / "landmarks.parquet")  # fmt: skip
        print(f"  synthetic cuts: {n_seg:,} segments + landmark rows in {time.perf_counter() - t0:.1f} s")
    cmds = _commands(w, args.workers)
    for opt in args.retrieval_option:
        cmds["retrieval"] += ["--option", opt]
    base_cmds = _commands(w, args.workers, out=w / "baseline")
    base_env = {
        **env,
        "PYTHONPATH": str(args.baseline_src),
        "LCVN_BENCH_CACHE": str(w / "baseline" / "cache"),
    }
    base_cli = PY_CLI
    with_base = args.baseline_src is not None and (args.baseline_max_n is None or n <= args.baseline_max_n)
    for stage in args.stages:
        if not run(stage, _cli() + cmds[stage], env):
            break
        if with_base and stage in args.baseline_stages:
            run(f"{stage} (baseline)", base_cli + base_cmds[stage], base_env)
    scores = w / "preds" / "retrieval.scores.json"
    if out.get("score", {}).get("rc") == 0 and scores.is_file():
        scored = json.loads(scores.read_text())
        out["score"]["episodes"] = scored["n_episodes"]
        print(f"  score: {scored['n_episodes']:,} test episodes, ATE {scored['navigation']['ate_m']:.3f} m")
    if args.export_frames and n <= args.export_frames_max_n and "export" in out and out["export"]["rc"] == 0:
        wf, hf = args.export_frames
        big = w / f"store_{wf}x{hf}"
        write_scale_store(
            big, n, size=(wf, hf), seed=n, texture=args.texture
        )  # same ids, poses, frame counts
        tag = f"export {wf}x{hf}"
        run(tag, _cli() + _commands(w, args.workers, out=w / tag.replace(" ", "_"), store=big)["export"], env)
        if with_base and "export" in args.baseline_stages:
            alt = w / "baseline" / tag.replace(" ", "_")
            run(
                f"{tag} (baseline)",
                base_cli + _commands(w, args.workers, out=alt, store=big)["export"],
                base_env,
            )
    return {"n": n, "store": info, "stages": out}


class _HashEncoder:
    """Unit vectors from a text's hash (D = 384, as all-MiniLM-L6-v2): the search without the model."""

    def encode(self, texts):  # the SentenceEncoder.encode interface
        import numpy as np

        out = np.empty((len(texts), 384), dtype=np.float32)
        for i, t in enumerate(texts):
            v = np.random.default_rng(abs(hash(t)) % 2**32).normal(size=384)
            out[i] = v / np.linalg.norm(v)
        return out


def retrieval_search(sizes: list[int], old_queries: int = 100) -> None:
    """The nearest-instruction search alone, at the key and query counts of N trajectories (train:
    80% x 3 styles, val_seen: 10% x 3): the rule as first written (per query, the whole float64
    similarity vector from a float64 copy of the embeddings; timed on ``old_queries`` queries and
    scaled to all) against ``prepare`` (blocks of float32 products, leaders re-scored in float64)."""
    import resource

    import numpy as np

    from lcvn_bench.predictors.interface import EpisodeInput, TrainingSet, TrainingTrajectory
    from lcvn_bench.predictors.registry import create_predictor

    print("\nretrieval search (no model: hash embeddings, D = 384); old rule timed on "
          f"{old_queries} queries and scaled; load average {_loadavg()}")  # fmt: skip
    print("| N | keys | queries | old rule, s (est.) | blocked, s | speed-up | same answers |")
    print("|---|---|---|---|---|---|---|")
    for n in sizes:
        n_train, n_q = int(0.8 * n), int(0.1 * n)
        xy = np.cumsum(np.full((5, 2), 0.25), axis=0)
        acts = np.zeros((4, 3))
        styles = ("concise", "intricate", "landmark")
        trajs = tuple(
            TrainingTrajectory(
                f"t{i:06d}", "recon", xy, np.zeros(5), acts, {s: f"{s} text {i}" for s in styles}
            )
            for i in range(n_train)
        )
        model = create_predictor("retrieval", {"cache_dir": "none"})
        model.encoder = _HashEncoder()
        model.fit(TrainingSet(trajs))
        eps = [EpisodeInput(id=f"q{i}#{s}", trajectory_id=f"q{i}", source="recon", style=s,
                            instruction=f"{s} query {i}", start_frame_jpeg=None)
               for i in range(n_q) for s in styles]  # fmt: skip
        vecs = model.encoder.encode([e.instruction for e in eps[:old_queries]])
        t0 = time.process_time()
        old = []
        for v in vecs:  # the old nearest(): a float64 copy of all embeddings per query
            sims = model.embeddings.astype(np.float64) @ v.astype(np.float64)
            per_key = sims[model.key_text]
            k = int(np.flatnonzero(per_key >= per_key.max() - 1e-6)[0])
            old.append(model.keys[k][:2])
        t_old = (time.process_time() - t0) * len(eps) / len(vecs)
        t0 = time.process_time()
        model.prepare(eps)
        t_new = time.process_time() - t0
        same = all(model.nearest(e.instruction)[:2] == o for e, o in zip(eps, old, strict=False))
        print(f"| {n:,} | {len(model.keys):,} | {len(eps):,} | {t_old:.1f} | {t_new:.1f} | "
              f"{t_old / max(t_new, 1e-9):.1f}x | {same} |", flush=True)  # fmt: skip
    print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


def report(results: list[dict]) -> str:
    sizes = [r["n"] for r in results]
    head = "| stage | " + " | ".join(f"N = {n:,}: wall s / CPU s, peak MiB (tree)" for n in sizes)
    head += "".join(f" | {a:,}->{b:,}: wall, CPU (x linear)" for a, b in itertools.pairwise(sizes))
    lines = [head + " |", "|" + "---|" * (1 + len(sizes) + len(sizes) - 1)]
    stages = list(dict.fromkeys(s for r in results for s in r["stages"]))
    for st in stages:
        cells = []
        for r in results:
            v = r["stages"].get(st)
            ok = v and v["rc"] == 0
            cells.append(
                f"{v['seconds']:.1f} / {v['cpu_s']:.1f}, {v['peak_rss_mib']:.0f} ({v['tree_rss_mib']:.0f})"
                if ok
                else "-"
            )
        for a, b in itertools.pairwise(results):
            va, vb = a["stages"].get(st), b["stages"].get(st)
            if va and vb and va["rc"] == vb["rc"] == 0 and va["seconds"] > 0 and va["cpu_s"] > 0:
                k = b["n"] / a["n"]
                gw, gc = vb["seconds"] / va["seconds"], vb["cpu_s"] / va["cpu_s"]
                cells.append(f"{gw:.2f}x ({gw / k:.2f}), {gc:.2f}x ({gc / k:.2f})")
            else:
                cells.append("-")
        lines.append(f"| {st} | " + " | ".join(cells) + " |")
    totals = [
        (
            sum(v["seconds"] for k, v in r["stages"].items() if k in STAGES),
            sum(v["cpu_s"] for k, v in r["stages"].items() if k in STAGES),
        )
        for r in results
    ]
    cells = [f"{w:.1f} / {c:.1f}" for w, c in totals] + ["" for _ in sizes[1:]]
    lines.append("| **all stages (this code)** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000], help="numbers of trajectories")
    ap.add_argument("--large", action="store_true", help=f"allow sizes >= {LARGE:,} (tens of minutes)")
    ap.add_argument("--frame-size", default="32x24", help="WxH of the JPEG frames (LCVN: 160x120)")
    ap.add_argument("--workers", type=int, default=2, help="workers of the stages that parallelise")
    ap.add_argument("--stages", nargs="+", default=list(STAGES), choices=STAGES)
    ap.add_argument("--root", type=Path, default=Path("/tmp/lcvn-bench-scale"), help="work folder")
    ap.add_argument("--json", type=Path, help="also write the raw results here")
    ap.add_argument(
        "--baseline-src",
        type=Path,
        help="source tree of code to compare with, in the same run (git archive COMMIT | tar -x -C DIR)",
    )
    ap.add_argument("--baseline-stages", nargs="+", default=["annotate", "export"], choices=STAGES)
    ap.add_argument("--baseline-max-n", type=int, default=None, help="run the baseline only up to this N")
    ap.add_argument("--export-frames", help="also export a copy of the store with WxH frames (e.g. 160x120)")
    ap.add_argument(
        "--texture",
        type=float,
        default=6.0,
        help="pixel noise of the --export-frames copy (6: ~4.9 KB/frame)",
    )
    ap.add_argument("--export-frames-max-n", type=int, default=10**9, help="... only up to this N")
    ap.add_argument(
        "--synthetic-cuts",
        action="store_true",
        help="skip segment and landmarks: one segment per trajectory, landmark rows written directly",
    )
    ap.add_argument(
        "--retrieval-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an --option of the retrieval stage (repeatable), e.g. encoder=minilm-static",
    )
    ap.add_argument(
        "--retrieval-search", action="store_true", help="only time the retrieval search (no model) at --sizes"
    )
    args = ap.parse_args()
    if args.synthetic_cuts:
        args.stages = [s for s in args.stages if s not in ("segment", "landmarks")]
    if args.retrieval_search:
        retrieval_search(args.sizes)
        return
    big = [n for n in args.sizes if n >= LARGE]
    if big and not args.large:
        ap.error(f"sizes {big} take tens of minutes: pass --large")

    w, h = (int(v) for v in args.frame_size.lower().split("x"))
    args.frames = (w, h)
    if args.export_frames:
        args.export_frames = tuple(int(v) for v in args.export_frames.lower().split("x"))
    print(f"lcvn-bench scale benchmark: sizes {args.sizes}, frames {w}x{h}, {args.workers} workers, "
          f"{os.cpu_count()} CPUs, load average {_loadavg()}", flush=True)  # fmt: skip
    results = [bench_size(n, args.root, args) for n in args.sizes]
    print()
    print(report(results))
    print(f"\nload average at the end: {_loadavg()}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
