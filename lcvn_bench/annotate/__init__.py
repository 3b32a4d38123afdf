"""The coarse annotation stage: trajectory metadata, landmarks, sub-scene segmentation, three-style
drafting through a VLM backend (or the offline template drafter) and automatic QA.

Import the submodules directly (``lcvn_bench.annotate.drafting`` ...); nothing heavy is imported here.
"""
