"""Does a world model (and an agent inside it) use its action and its instruction?

    .venv/bin/python benchmarks/conditioning_probe.py --dataset work/demo/06_dataset \
        [--wm demo] [--ac demo] [--split val_seen] [--every 2] [--ddim 0] [--json OUT]

Inputs are changed one at a time against a fixed reference, with the same noise in every row
unless the row changes the noise seed.

World model (one-step windows of the split: k GT context latents, the next latent; the query's
form: the target's action given, the context's unknown; ``--every`` frames apart):

- next-frame MSE (against the GT next latent) with the GT action, zero action (a stop), the actions
  of other windows (a fixed shuffle), and copy-last (the newest context latent); the target is
  GT < 0.8 x zero and GT < shuffled;
- response (MSE against the GT-action sample) to a 0.6 rad turn added to the action, a 1 m longer
  step, the noise seed, a blank instruction and another trajectory's instruction. A model that uses
  its action moves more for the turn than for the seed.

Agent (``--ac``, navigating from each trajectory's start frame with its instruction, deterministic
actions): the mean endpoint shift when the instruction is swapped for another trajectory's and when
the seed (plan draw, WM noise) changes; the protocol's ATE (hold) against the GT path with its own,
another trajectory's and a blank instruction (the language ablation at inference); how many steps
its stop is from the GT's, against stopping at the cap; its stop rate, mean steps and mean action;
and the WM-phase reward (max-cos of the imagined next latent against the GT one) with the GT
action against a zero and a turned action, which is what the WM phase can teach.
"""

from __future__ import annotations

import argparse
import json

import torch

from lcvn_bench.models.probe import probe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", required=True, help="an exported dataset (06_dataset of a build)")
    ap.add_argument("--split", default="val_seen")
    ap.add_argument("--wm", default="demo", help="WM run / model folder, Hub id or demo ('' skips)")
    ap.add_argument("--ac", default="demo", help="AC run / model folder, Hub id or demo ('' skips)")
    ap.add_argument("--every", type=int, default=2, help="one WM window every N frames")
    ap.add_argument("--ddim", type=int, default=0, help="DDIM steps (0: the checkpoint's)")
    ap.add_argument("--rollout", type=int, default=8, help="WM rollout horizon (0 skips the rollout)")
    ap.add_argument("--json", default="", help="also write the numbers to this file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = probe(
        args.dataset,
        args.split,
        wm=args.wm,
        ac=args.ac,
        every=args.every,
        ddim=args.ddim,
        rollout=args.rollout,
    )
    if "wm" in out:
        wm = out["wm"]
        print(f"WM {wm['checkpoint']} (DDIM {wm['ddim_steps']}) on {args.split}:")
        for key, v in wm.items():
            if isinstance(v, float):
                print(f"  {key:<30} {v:.6f}")
    if "ac" in out:
        print(f"WM+AC {out['ac']['checkpoint']} on {args.split}:")
        for key, v in out["ac"].items():
            if isinstance(v, float):
                print(f"  {key:<36} {v:.4f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
