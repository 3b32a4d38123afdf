"""Which GT frames are imagination targets, and which episodes each ``metric@m`` averages over.

One definition for the scorer, the validator and the baselines' query builder, per protocol:

- **lcvn-v1**: one-step targets t = k..T-1; the rollout has n entries (entry i is GT index k-1+i) and
  exists when T >= k+n; ``metric@m`` averages over the episodes that have a rollout. Both sets depend
  on the *declared* k and n.
- **lcvn-v2**: targets start at k_max (the protocol's largest context, 4) for every submission, so
  every k predicts the same frames. One-step: t = k_max..T-1. Rollout: min(n, T-k_max) entries, entry
  i is GT index k_max-1+i, produced from GT frames k_max-k..k_max-1. ``metric@m`` averages over the
  episodes with T >= k_max + m. Stale GT frames (a repeat of the previous frame, from a camera slower
  than the sampling) are never targets: a submission still gives a frame for them, the scorer leaves
  them out. Every set depends on the ground truth alone.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from lcvn_bench.scoring.protocol import Protocol


@dataclass(frozen=True)
class TargetRules:
    """The target rules of one protocol (``rules_of(protocol)``)."""

    protocol: str
    fixed_start: int | None  # v2: k_max, the first target index for every k; v1: None (start at k)
    skip_stale: bool  # v2: stale GT frames are not targets

    def start(self, k: int) -> int:
        """GT index of the first imagination target for context size ``k``."""
        return self.fixed_start if self.fixed_start is not None else k

    def one_step_required(self, k: int, n_frames: int) -> range:
        """The t a submission must give a one-step frame for."""
        return range(self.start(k), n_frames)

    def rollout_length(self, k: int, n: int, n_frames: int) -> int:
        """How many rollout entries an episode must have (0: the rollout is absent / null)."""
        s = self.start(k)
        if self.fixed_start is None:
            return n if n_frames >= k + n else 0
        return max(0, min(n, n_frames - s))

    def rollout_gt_index(self, k: int, entry: int) -> int:
        """GT index of rollout entry ``entry`` (0-based)."""
        return self.start(k) + entry

    def scored(self, t: int, stale: Collection[int]) -> bool:
        """Whether GT frame ``t`` counts as a target."""
        return not (self.skip_stale and t in stale)

    def in_at_m(self, k: int, n: int, m: int, n_frames: int, stale: Collection[int]) -> bool:
        """Whether an episode of ``n_frames`` frames belongs to the ``metric@m`` set (m is 1-based)."""
        if self.fixed_start is None:
            return n_frames >= k + n and m <= n
        s = self.fixed_start
        return m <= n and n_frames >= s + m and self.scored(s - 1 + m, stale)


def rules_of(protocol: Protocol) -> TargetRules:
    im = protocol.data["imagination"]
    if "target_start" in im:  # lcvn-v2 and later
        k_max = int(protocol.limits["context_frames_range"][1])
        return TargetRules(protocol.name, k_max, "stale_frames" in im)
    return TargetRules(protocol.name, None, False)


__all__ = ["TargetRules", "rules_of"]
