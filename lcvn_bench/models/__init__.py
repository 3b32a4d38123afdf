"""The reference models of lcvn-bench (LCVN-WM, LCVN-AC, LCVN-Uni) and their shared layer."""
