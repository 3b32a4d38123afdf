"""Mean +- sd over training seeds of the scores and probes that scripts/ac-entries.sh runs wrote.

    .venv/bin/python benchmarks/seeds_table.py work/seeds/s0 work/seeds/s1 work/seeds/s2

Each argument is one seed's RUNS folder: ``eval/<split>--<method>.scores.json`` (``lcvn-bench
score``) and, where present, ``probe-<split>.json`` (``benchmarks/conditioning_probe.py --json``).
Per split and method it prints n (seeds found), and mean +- sd (sample sd, n - 1) of SR, ATE, RPE,
FDE, stop rate and mean steps; then the WM probe's one-step and @8 latent MSE against copy-last.
A method found in one run folder only (a deterministic baseline, one seed) shows its value alone.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

NAV = ("sr", "ate_m", "rpe_m", "fde_m", "stop_rate", "mean_pred_steps")
PROBE = (
    "mse_gt_action",
    "mse_zero_action",
    "mse_shuffled_action",
    "mse_copy_last",
    "response_turn_0.6rad",
    "response_noise_seed",
    "rollout_mse_at_1",
    "copy_last_mse_at_1",
    "rollout_mse_at_8",
    "copy_last_mse_at_8",
)


def fmt(values: list[float], digits: int = 3) -> str:
    """mean +- sample sd; a single run (a deterministic baseline, one seed) is its value alone."""
    a = np.asarray(values, dtype=float)
    if len(a) == 1:
        return f"{a[0]:.{digits}f}"
    return f"{a.mean():.{digits}f} +- {a.std(ddof=1):.{digits}f}"


def main() -> None:
    runs = [Path(p) for p in sys.argv[1:]]
    nav: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    probes: dict[tuple[str, str], dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        for f in sorted((run / "eval").glob("*.scores.json")):
            split, method = f.name.removesuffix(".scores.json").split("--", 1)
            scores = json.loads(f.read_text())["navigation"]
            for key in NAV:
                if key in scores:
                    nav[(split, method)][key].append(float(scores[key]))
        for f in sorted(run.glob("probe-*.json")):
            data = json.loads(f.read_text())
            for part in ("wm", "ac"):
                for key, v in (data.get(part) or {}).items():
                    if isinstance(v, int | float):
                        probes[(data["split"], part)][key].append(float(v))
    print("| split | method | n | SR | ATE m | RPE m | FDE m | stop rate | mean steps |")
    print("|---|---|---:|---|---|---|---|---|---|")
    for (split, method), vals in sorted(nav.items()):
        n = len(vals["ate_m"])
        cells = [
            fmt(vals[k], 2 if k in ("stop_rate", "mean_pred_steps") else 3) if vals[k] else "" for k in NAV
        ]
        print(f"| {split} | {method} | {n} | " + " | ".join(cells) + " |")
    for (split, part), vals in sorted(probes.items()):
        print(f"\nprobe {part} on {split} (n = {len(next(iter(vals.values())))}):")
        for key, v in vals.items():
            if (
                part == "wm"
                and key not in PROBE
                and not key.startswith("ratio")
                and not key.startswith("response")
            ):
                continue
            print(f"  {key:<36} {fmt(v, 6 if part == 'wm' else 4)}")


if __name__ == "__main__":
    main()
