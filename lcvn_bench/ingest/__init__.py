"""Ingestion: raw recordings of the five sources (and user bags) -> filtered trajectories in the store.

Entry points: ``ingest_tree`` (a whole raw tree, resumable, parallel) and ``ingest_recording`` (one
file). The steps: sampling and frames (``lcvn_bench.streams``, shared with the readers), then
``filters`` (cuts, backward-motion filter, minimum length) and ``pipeline`` (ids, parts, report).
See docs/ingestion.md.
"""

from lcvn_bench.streams.config import IngestConfig

__all__ = ["IngestConfig"]
