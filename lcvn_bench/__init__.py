"""lcvn-bench: build, annotate, verify and score the LCVN benchmark."""

__version__ = "0.1.0"
