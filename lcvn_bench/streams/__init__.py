"""Sampled sensor streams: the parameters, the clock rules, frame processing and header-stamp checks.

The shared layer below both the source readers (``lcvn_bench.sources``) and the ingest pipeline
(``lcvn_bench.ingest``): readers sample and decode with it, the pipeline configures it; neither
package imports the other's internals for it.
"""
