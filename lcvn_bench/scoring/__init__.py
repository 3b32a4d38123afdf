"""Scoring of LCVN predictions under a frozen protocol (lcvn-v1): manifests, validation, metrics.

Only numpy/pyarrow/PIL are needed for navigation scoring; torch, lpips and dreamsim are imported
lazily by ``perceptual`` when imagination is scored with LPIPS / DreamSim.
"""
