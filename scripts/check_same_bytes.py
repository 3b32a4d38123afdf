"""The demo's bytes do not depend on the CPU: build it twice, with and without SIMD, and compare.

Build A runs as the machine would: every SIMD level numpy, OpenCV, IPP and the C library find, the
default thread and worker counts. Build B turns off every run-time dispatch an environment variable
reaches: numpy's dispatched CPU features, OpenCV's dispatched features and its IPP kernels, torch's
ATen kernels (``ATEN_CPU_CAPABILITY=default``), libjpeg-turbo's SIMD where the library honours it
(Pillow's copy; OpenCV's copy is built without the switch and is covered by
``tests/test_same_bytes.py``), glibc's AVX/FMA variants of libm; one thread and one worker process.
Equal means: the digest of every raw file the demo world writes, and the manifest digest of every
split (the private test manifest included). A difference is named: split, trajectory and field,
or the raw file.

    .venv/bin/python scripts/check_same_bytes.py [--work DIR]

Exit 0: the same bytes; 1: a difference (listed); 2: a build or a manifest failed. CI runs it
(``.ci/run``); a run takes two demo builds (~2-8 min on 2 cores).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = ROOT / ".venv" / "bin" / "lcvn-bench"
#: numpy's dispatch names -> OpenCV's (OPENCV_CPU_DISABLE); numpy's detection says which exist here.
_CV_NAMES = {
    "SSSE3": "SSSE3",
    "SSE41": "SSE4.1",
    "SSE42": "SSE4.2",
    "POPCNT": "POPCNT",
    "F16C": "FP16",
    "FMA3": "FMA3",
    "AVX": "AVX",
    "AVX2": "AVX2",
    "AVX512F": "AVX512F",
    "AVX512CD": "AVX512CD",
    "AVX512_SKX": "AVX512-SKX",
    "AVX512_CLX": "AVX512-CLX",
    "AVX512_CNL": "AVX512-CNL",
    "AVX512_ICL": "AVX512-ICL",
}


def no_simd_env() -> dict[str, str]:
    """The environment of build B (see the module docstring)."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    present = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
    env = dict(os.environ)
    env.update(
        NPY_DISABLE_CPU_FEATURES=" ".join(present),
        OPENCV_CPU_DISABLE=",".join(_CV_NAMES[f] for f in present if f in _CV_NAMES),
        OPENCV_IPP="disabled",
        ATEN_CPU_CAPABILITY="default",
        JSIMD_FORCENONE="1",
        GLIBC_TUNABLES="glibc.cpu.hwcaps=-AVX512F,-AVX2,-FMA,-FMA4,-AVX,-SSE4_2,-SSE4_1,-SSSE3",
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        OPENCV_FOR_THREADS_NUM="1",
    )
    return env


def build(out: Path, env: dict[str, str], workers: int) -> None:
    shutil.rmtree(out, ignore_errors=True)  # a build resumes what it finds: start from nothing
    cmd = [str(CLI), "build-dataset", "--demo", "--out", str(out), "-j", str(workers), "-q"]
    res = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if res.returncode not in (0, 4):  # 4: the demo's two deliberately broken recordings
        sys.stderr.write(res.stdout + res.stderr)
        raise SystemExit(f"check-same-bytes: the build in {out} failed (exit {res.returncode})")


def file_digests(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def manifests(work: Path) -> dict[str, dict]:
    """Every split's manifest: the public splits built by ``lcvn-bench manifest``, the private test one
    as the build wrote it."""
    dataset = work / "06_dataset"
    splits = sorted({p.name.split("-")[0] for p in (dataset / "data").glob("*.parquet")})
    out: dict[str, dict] = {}
    for split in splits:
        target = work / "manifests" / f"{split}.json"
        target.parent.mkdir(exist_ok=True)
        cmd = [str(CLI), "manifest", "--dataset", str(dataset), "--split", split, "--out", str(target), "-q"]
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if res.returncode == 0:
            out[split] = json.loads(target.read_text(encoding="utf-8"))
        elif "without answers" not in res.stdout + res.stderr:  # the blind split: private manifest below
            sys.stderr.write(res.stdout + res.stderr)
            raise SystemExit(f"check-same-bytes: no manifest of {split} in {work} (exit {res.returncode})")
    for private in sorted((work / "06_private").glob("*_manifest.json")):
        out[private.name.removesuffix("_manifest.json") + " (private)"] = json.loads(
            private.read_text("utf-8")
        )
    return out


def first_difference(a: dict, b: dict) -> str:
    for tid in sorted(set(a.get("trajectories", {})) | set(b.get("trajectories", {}))):
        ta, tb = a["trajectories"].get(tid), b["trajectories"].get(tid)
        if ta != tb:
            keys = sorted(k for k in set(ta or {}) | set(tb or {}) if (ta or {}).get(k) != (tb or {}).get(k))
            return f"trajectory {tid}: {', '.join(keys)}"
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and not k.startswith("_"))
    return f"fields {', '.join(keys)}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="folder for the two builds (default: a temporary one, removed)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="lcvn-same-bytes-") as tmp:
        work = args.work or Path(tmp)
        a, b = work / "default", work / "no-simd"
        build(a, dict(os.environ), workers=2)
        build(b, no_simd_env(), workers=1)
        problems = []
        raw_a, raw_b = file_digests(a / "00_raw"), file_digests(b / "00_raw")
        for name in sorted(set(raw_a) | set(raw_b)):
            if raw_a.get(name) != raw_b.get(name):
                problems.append(f"raw file {name}: {raw_a.get(name)} vs {raw_b.get(name)}")
        man_a, man_b = manifests(a), manifests(b)
        if set(man_a) != set(man_b):
            problems.append(f"splits {sorted(man_a)} vs {sorted(man_b)}")
        for split in sorted(set(man_a) & set(man_b)):
            sa, sb = man_a[split]["sha256"], man_b[split]["sha256"]
            print(f"{split}: {sa} {'==' if sa == sb else '!='} {sb}")
            if sa != sb:
                problems.append(f"{split} manifest: {first_difference(man_a[split], man_b[split])}")
        print(f"raw files: {len(raw_a)} compared")
        for p in problems:
            print(f"DIFFERENT {p}", file=sys.stderr)
        if problems:
            print(f"check-same-bytes: {len(problems)} difference(s) between {a} and {b}", file=sys.stderr)
            return 1
        print("check-same-bytes: the same bytes with and without SIMD")
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
