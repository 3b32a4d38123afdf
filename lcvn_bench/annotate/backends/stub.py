"""Deterministic backend for tests only (registered as ``test-stub``, selectable only with
LCVN_BENCH_TEST_BACKENDS=1). ``mode``: "valid" answers valid JSON, "invalid" never does, "flaky"
answers garbage on the first try and valid JSON on a retry."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult, parse_output


@dataclass
class StubBackend:
    mode: str = "valid"
    name: str = "test-stub"
    model_id: str = "test-stub-v1"
    calls: list[int] = field(default_factory=list)  # batch sizes seen (tests inspect it)

    def _answer(self, req: BackendRequest) -> dict[str, Any]:
        if req.task == "draft":
            return {
                s: f"Walk straight ahead and stop ({s} draft for {req.item_id})."
                for s in req.context["styles"]
            }
        if req.task == "segment":
            n = max(req.frame_indices, default=0) + 1
            return {"boundaries": [{"frame": n // 2, "reason": "stub midpoint"}]}
        return {"frames": [{"frame": i, "landmarks": ["stub marker"]} for i in req.frame_indices]}

    def generate_json(self, requests: Sequence[BackendRequest]) -> list[BackendResult]:
        self.calls.append(len(requests))
        out = []
        for req in requests:
            bad = self.mode == "invalid" or (self.mode == "flaky" and req.attempt == 0)
            text = f"not json for {req.item_id} {{" if bad else json.dumps(self._answer(req))
            out.append(parse_output(text, req.schema))
        return out
