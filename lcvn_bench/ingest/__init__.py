"""Ingestion: raw recordings of the five sources (and user bags) -> filtered trajectories in the store.

Entry points: ``ingest_tree`` (a whole raw tree, resumable, parallel) and ``ingest_recording`` (one
file). Each processing step is a small function in its own module: ``sampling`` (fixed-rate grid,
latest-before association), ``images`` (reduced JPEG decode, crop, resize), ``filters`` (cuts,
backward-motion filter, minimum length). See docs/ingestion.md.
"""

from lcvn_bench.ingest.config import IngestConfig

__all__ = ["IngestConfig"]
