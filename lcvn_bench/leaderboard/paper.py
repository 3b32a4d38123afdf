"""The numbers the LCVN paper reports (Table 1: navigation, Table 2: imagination), with provenance.

They are transcribed from the paper's LaTeX source ("Language-Conditioned World Modeling for Visual
Navigation", Dong, Wu, Dai et al., dated March 16, 2026): Table 1 is ``tab:planning_sota``, Table 2
``tab:frame_generation``. They were not computed by this toolkit and are never mixed with scored
entries: the paper's evaluation code differs from protocol lcvn-v1 (it truncates to the common
prefix when lengths differ, computes ATE/RPE only in the Uni branch, never implements SR, and
computes SSIM at several resolutions), and the paper does not state the units of ATE and RPE.

The board renders them in their own section, and ``leaderboard/paper/lcvn_paper.json`` is written
from this module by ``lcvn-bench leaderboard build`` (so the data lives in one place).
"""

from __future__ import annotations

from typing import Any

PAPER = {
    "title": "Language-Conditioned World Modeling for Visual Navigation",
    "authors": "Yifei Dong, Fengyi Wu, Yilong Dai, et al.",
    "date": "2026-03-16",
    "code": "github.com/F1y1113/LCVN",
}

NOTE = (
    "Reported in the paper, not reproduced here: numbers transcribed from the LCVN paper's Table 1 and "
    "Table 2. They were not computed with lcvn-bench, the paper's evaluation differs from protocol "
    "lcvn-v1 (common-prefix truncation, no SR implementation in the released code, SSIM resolution), "
    "and the paper does not state ATE/RPE units. Compare with scored entries only with that in mind."
)

#: Table 1 (tab:planning_sota): method label as printed, context size k, and per split (ATE, RPE, SR).
#: Column order in the paper: Validation Seen, Validation Unseen, Test; each ATE↓ RPE↓ SR↑.
TABLE1_SPLITS = ("val_seen", "val_unseen", "test")
TABLE1_SPLIT_HEADINGS = {"val_seen": "Validation Seen", "val_unseen": "Validation Unseen", "test": "Test"}
TABLE1_METRICS = ("ATE", "RPE", "SR")
TABLE1: tuple[tuple[str, int, tuple[float, ...]], ...] = (
    ("Diamond + LCVN-AC", 4, (1.35, 0.42, 0.18, 2.84, 0.95, 0.09, 2.05, 0.58, 0.14)),
    ("NWM + LCVN-AC", 4, (0.75, 0.24, 0.28, 2.17, 0.73, 0.12, 1.33, 0.42, 0.21)),
    ("NWM (lang) + LCVN-AC", 4, (0.72, 0.26, 0.29, 2.21, 0.70, 0.13, 1.31, 0.44, 0.22)),
    ("LCVN-Uni", 1, (0.43, 0.13, 0.37, 1.36, 0.52, 0.21, 0.74, 0.25, 0.32)),
    ("LCVN-Uni (w/o ins)", 2, (0.47, 0.15, 0.34, 1.49, 0.58, 0.19, 0.81, 0.28, 0.29)),
    ("LCVN-Uni", 2, (0.36, 0.11, 0.42, 1.21, 0.47, 0.27, 0.65, 0.22, 0.36)),
    ("LCVN-Uni", 4, (0.37, 0.12, 0.41, 1.24, 0.43, 0.25, 0.65, 0.21, 0.35)),
    ("LCVN-WM + LCVN-AC", 1, (0.39, 0.15, 0.39, 1.62, 0.61, 0.18, 0.81, 0.29, 0.31)),
    ("LCVN-WM + LCVN-AC", 2, (0.36, 0.13, 0.42, 1.55, 0.59, 0.19, 0.78, 0.27, 0.33)),
    ("LCVN-WM (w/o ins) + LCVN-AC", 4, (0.46, 0.16, 0.35, 1.82, 0.67, 0.15, 0.89, 0.31, 0.29)),
    ("LCVN-WM + LCVN-AC", 4, (0.34, 0.12, 0.43, 1.51, 0.56, 0.19, 0.76, 0.26, 0.34)),
)
#: The rows the paper sets in bold as its chosen configuration (method label, k).
TABLE1_HEADLINE = {("LCVN-Uni", 2), ("LCVN-WM + LCVN-AC", 4)}

#: Table 2 (tab:frame_generation), val seen only: single-frame SSIM↑ PSNR↑ LPIPS↓ DreamSIM↓, then @8.
TABLE2_SPLIT = "val_seen"
TABLE2_METRICS = ("SSIM", "PSNR", "LPIPS", "DreamSim", "SSIM@8", "PSNR@8", "LPIPS@8", "DreamSim@8")
TABLE2: tuple[tuple[str, int, tuple[float, ...]], ...] = (
    ("Diamond", 4, (0.315, 9.850, 0.427, 0.135, 0.114, 4.526, 0.679, 0.283)),
    ("NWM", 4, (0.370, 11.425, 0.314, 0.096, 0.181, 6.057, 0.629, 0.196)),
    ("NWM (lang)", 4, (0.382, 11.612, 0.309, 0.094, 0.176, 6.041, 0.605, 0.191)),
    ("LCVN-Uni", 1, (0.398, 12.881, 0.306, 0.076, 0.201, 7.057, 0.466, 0.128)),
    ("LCVN-Uni (w/o ins)", 2, (0.387, 12.642, 0.319, 0.082, 0.192, 6.874, 0.508, 0.135)),
    ("LCVN-Uni", 2, (0.423, 13.325, 0.298, 0.072, 0.218, 7.412, 0.451, 0.119)),
    ("LCVN-Uni", 4, (0.421, 13.301, 0.293, 0.073, 0.216, 7.395, 0.445, 0.121)),
    ("LCVN-WM", 1, (0.419, 18.895, 0.210, 0.087, 0.267, 10.530, 0.336, 0.134)),
    ("LCVN-WM", 2, (0.427, 19.742, 0.198, 0.081, 0.281, 11.084, 0.322, 0.131)),
    ("LCVN-WM (w/o ins)", 4, (0.395, 17.247, 0.236, 0.118, 0.241, 9.580, 0.371, 0.161)),
    ("LCVN-WM", 4, (0.435, 20.316, 0.189, 0.078, 0.293, 11.527, 0.315, 0.127)),
)
TABLE2_HEADLINE = {("LCVN-Uni", 2), ("LCVN-WM", 4)}
TABLE2_COLUMN_LABELS = {
    "SSIM": "Single-frame Generation / SSIM↑",
    "PSNR": "Single-frame Generation / PSNR↑",
    "LPIPS": "Single-frame Generation / LPIPS↓",
    "DreamSim": "Single-frame Generation / DreamSIM↓",
    "SSIM@8": "Long-horizon Generation @8 / SSIM@8↑",
    "PSNR@8": "Long-horizon Generation @8 / PSNR@8↑",
    "LPIPS@8": "Long-horizon Generation @8 / LPIPS@8↓",
    "DreamSim@8": "Long-horizon Generation @8 / DreamSIM@8↓",
}


def paper_rows() -> dict[str, Any]:
    """The published rows as one JSON object: per table, per row, per split, with column provenance."""
    t1 = []
    for i, (method, k, vals) in enumerate(TABLE1, start=1):
        per_split = {}
        for j, split in enumerate(TABLE1_SPLITS):
            per_split[split] = {
                m: {
                    "value": vals[3 * j + n],
                    "column": f"{TABLE1_SPLIT_HEADINGS[split]} / {m}{'↑' if m == 'SR' else '↓'}",
                }
                for n, m in enumerate(TABLE1_METRICS)
            }
        t1.append(
            {
                "row": i,
                "method": method,
                "context_frames": k,
                "headline": (method, k) in TABLE1_HEADLINE,
                "splits": per_split,
            }
        )
    t2 = []
    for i, (method, k, vals) in enumerate(TABLE2, start=1):
        t2.append(
            {
                "row": i,
                "method": method,
                "context_frames": k,
                "headline": (method, k) in TABLE2_HEADLINE,
                "splits": {
                    TABLE2_SPLIT: {
                        m: {"value": vals[n], "column": TABLE2_COLUMN_LABELS[m]}
                        for n, m in enumerate(TABLE2_METRICS)
                    }
                },
            }
        )
    return {
        "format": "lcvn-bench/paper-rows",
        "format_version": 1,
        "reproduced": False,
        "note": NOTE,
        "paper": PAPER,
        "tables": [
            {
                "table": "Table 1",
                "label": "tab:planning_sota",
                "kind": "navigation",
                "caption": "Comparison with SOTA methods on language-conditioned visual navigation, "
                "val seen, val unseen and test splits, with SR, ATE and RPE; context sizes k = 1, 2, 4.",
                "splits": list(TABLE1_SPLITS),
                "metrics": list(TABLE1_METRICS),
                "rows": t1,
            },
            {
                "table": "Table 2",
                "label": "tab:frame_generation",
                "kind": "imagination",
                "caption": "Comparison with SOTA methods on imagination (single-frame / long-horizon @8), "
                "val seen split; context sizes k = 1, 2, 4.",
                "splits": [TABLE2_SPLIT],
                "metrics": list(TABLE2_METRICS),
                "rows": t2,
            },
        ],
    }
