"""The action bin tokenizer of LCVN-Uni: (dx, dy, dyaw) <-> three bin tokens.

The released vocabulary (``lcvn-uni/scripts/action_utils.py::generate_bin_tokens`` with the
``interleaved.yaml`` ranges): for each of ``dx``, ``dy`` (range +-2.46 m) and ``dyaw`` (+-2.82 rad), step
0.01, the tokens ``<{dim}_pos_bin_{i:02d}>`` for i = 0..floor(vmax/step) followed by
``<{dim}_neg_bin_{i:02d}>`` for i = 0..floor(|vmin|/step): 494 + 494 + 566 = 1,554 tokens. Both bin 00
tokens mean 0.

Encoding (``action_to_text``): the sign picks pos (v >= 0) or neg, and the index is
``floor(|v| / step)``; decoding gives ``+-index * step`` (truncation toward zero, bias < one step).
Two things differ from the release here, each said plainly:

- ``exact_multiples``: the released ``floor(|v| / 0.01)`` puts some exact multiples one bin low
  (0.29 / 0.01 = 28.999...). With ``exact_multiples=True`` the index is ``floor(|v| / step + 1e-9)``,
  which keeps every exact multiple in its own bin. Off by default, so tokens match the release bit
  for bit.
- out-of-range values: the release maps |v| > vmax to a token that does not exist. Here they are
  clipped to the range's last bin and counted (``clip_counts``), and a non-finite value is an error.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from lcvn_bench.errors import ConfigError, UsageError

DIMS = ("dx", "dy", "dyaw")
_TOKEN_RE = re.compile(r"<(dx|dy|dyaw)_(pos|neg)_bin_(\d+)>")
#: The guard of the exact-multiple fix: far below one step, far above the float error of |v| / step.
EXACT_EPS = 1e-9


@dataclass(frozen=True)
class BinSpec:
    """Ranges and steps of the bins. The defaults are the release's (``interleaved.yaml``)."""

    dxy_range: tuple[float, float] = (-2.46, 2.46)
    dyaw_range: tuple[float, float] = (-2.82, 2.82)
    dxy_step: float = 0.01
    dyaw_step: float = 0.01
    exact_multiples: bool = False  # True: floor(|v|/step + 1e-9) (not bit-compatible with the release)

    def __post_init__(self) -> None:
        for name, (lo, hi), step in (
            ("dxy_range", self.dxy_range, self.dxy_step),
            ("dyaw_range", self.dyaw_range, self.dyaw_step),
        ):
            if not (step > 0 and math.isfinite(step)):
                raise ConfigError(f"bin step for {name} must be a positive number (got {step})")
            if not (lo < 0 <= hi):
                raise ConfigError(f"{name} must contain 0 with min < 0 (got [{lo}, {hi}])")

    def range_of(self, dim: str) -> tuple[float, float]:
        return self.dyaw_range if dim == "dyaw" else self.dxy_range

    def step_of(self, dim: str) -> float:
        return self.dyaw_step if dim == "dyaw" else self.dxy_step


def _release_bins(vmax: float, step: float) -> int:
    """The largest bin index of one sign, exactly as the release computes it (floor(vmax / step))."""
    return math.floor(vmax / step)


class ActionBinTokenizer:
    """(dx, dy, dyaw) <-> bin token strings, with the released vocabulary and clipping counted."""

    def __init__(self, spec: BinSpec | None = None) -> None:
        self.spec = spec or BinSpec()
        self.max_index: dict[tuple[str, str], int] = {}
        for dim in DIMS:
            lo, hi = self.spec.range_of(dim)
            step = self.spec.step_of(dim)
            self.max_index[(dim, "pos")] = _release_bins(hi, step)
            self.max_index[(dim, "neg")] = _release_bins(abs(lo), step)
        #: How many values were clipped into range, per dimension, since construction (or ``reset``).
        self.clip_counts: Counter[str] = Counter()
        self.encoded = 0

    # --- vocabulary ---------------------------------------------------------------------------

    def dim_tokens(self, dim: str) -> list[str]:
        """The tokens of one dimension in the release's order: pos 00..N, then neg 00..M."""
        pos = [f"<{dim}_pos_bin_{i:02d}>" for i in range(self.max_index[(dim, "pos")] + 1)]
        neg = [f"<{dim}_neg_bin_{i:02d}>" for i in range(self.max_index[(dim, "neg")] + 1)]
        return pos + neg

    @property
    def vocabulary(self) -> list[str]:
        """Every bin token: dx, then dy, then dyaw (1,554 with the release's ranges)."""
        return [t for dim in DIMS for t in self.dim_tokens(dim)]

    # --- encoding -----------------------------------------------------------------------------

    def index_of(self, value: float, dim: str) -> tuple[str, int, bool]:
        """(sign, bin index, clipped) of one value."""
        v = float(value)
        if not math.isfinite(v):
            raise UsageError(f"action {dim}={value!r} is not a finite number")
        lo, hi = self.spec.range_of(dim)
        sign = "pos" if v >= 0 else "neg"
        clipped = v > hi or v < lo
        v = min(max(v, lo), hi)
        q = abs(v) / self.spec.step_of(dim)
        idx = math.floor(q + EXACT_EPS if self.spec.exact_multiples else q)
        idx = min(idx, self.max_index[(dim, sign)])
        return sign, idx, clipped

    def token(self, value: float, dim: str) -> str:
        """The bin token of one value (clipped into range and counted when outside)."""
        sign, idx, clipped = self.index_of(value, dim)
        self.encoded += 1
        if clipped:
            self.clip_counts[dim] += 1
        return f"<{dim}_{sign}_bin_{idx:02d}>"

    def encode(self, action: Sequence[float]) -> list[str]:
        """[dx, dy, dyaw] -> its three bin tokens."""
        if len(action) < 3:
            raise UsageError(f"an action needs dx, dy, dyaw (got {len(action)} values)")
        return [self.token(action[i], dim) for i, dim in enumerate(DIMS)]

    def action_text(self, action: Sequence[float] | None) -> str:
        """The released target text of one step: ``Move by dx: <..>, dy: <..>, dyaw: <..>`` or ``Stop``."""
        if action is None:
            return "Stop"
        dx, dy, dyaw = self.encode(action)
        return f"Move by dx: {dx}, dy: {dy}, dyaw: {dyaw}"

    def reset_counts(self) -> None:
        self.clip_counts.clear()
        self.encoded = 0

    # --- decoding -----------------------------------------------------------------------------

    def value(self, token: str) -> tuple[str, float]:
        """(dimension, value) of one bin token; an unknown token is an error."""
        m = _TOKEN_RE.fullmatch(token)
        if m is None:
            raise UsageError(f"{token!r} is not an action bin token")
        dim, sign, idx = m.group(1), m.group(2), int(m.group(3))
        if idx > self.max_index[(dim, sign)]:
            raise UsageError(f"{token!r} is outside the vocabulary (max bin {self.max_index[(dim, sign)]})")
        v = idx * self.spec.step_of(dim)
        # round() as the release's extract_bin_values, so decoded values print cleanly
        return dim, (round(-v, 4) if sign == "neg" else round(v, 4)) + 0.0

    def decode(self, tokens: Sequence[str]) -> list[float]:
        """Three bin tokens (any order, one per dimension) -> [dx, dy, dyaw]."""
        out: dict[str, float] = {}
        for t in tokens:
            dim, v = self.value(t)
            if dim in out:
                raise UsageError(f"two {dim} tokens in {list(tokens)}")
            out[dim] = v
        missing = [d for d in DIMS if d not in out]
        if missing:
            raise UsageError(f"no {', '.join(missing)} token in {list(tokens)}")
        return [out[d] for d in DIMS]

    def parse_text(self, text: str) -> list[float] | None:
        """An action text -> [dx, dy, dyaw], or None for ``Stop``; a text with neither is an error."""
        if text.strip().lower().startswith("stop"):
            return None
        found = _TOKEN_RE.findall(text)
        return self.decode([f"<{d}_{s}_bin_{i}>" for d, s, i in found])
