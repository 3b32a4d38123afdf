"""Human verification of the instruction drafts in a real Label Studio server.

``push_for_review`` -> reviewers work in Label Studio -> ``pull_reviews`` merges their decisions
into the INSTRUCTIONS table; ``export_tasks`` / ``import_reviews`` do the same through files for a
server elsewhere; ``review_stats`` summarises a merged table. label-studio-sdk is imported only
inside the server functions.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "LabelStudioConfig",
    "PullReport",
    "PushReport",
    "TaskBuildConfig",
    "export_tasks",
    "import_reviews",
    "pull_reviews",
    "push_for_review",
    "review_stats",
]


def __getattr__(name: str) -> Any:
    if name in ("LabelStudioConfig", "TaskBuildConfig"):
        from lcvn_bench.verify import config

        return getattr(config, name)
    if name in ("PullReport", "PushReport"):
        from lcvn_bench.verify import report

        return getattr(report, name)
    if name in ("push_for_review", "pull_reviews"):
        from lcvn_bench.verify import client

        return getattr(client, name)
    if name in ("export_tasks", "import_reviews"):
        from lcvn_bench.verify import offline

        return getattr(offline, name)
    if name == "review_stats":
        from lcvn_bench.verify.stats import review_stats

        return review_stats
    raise AttributeError(name)
