"""Splits, export (Parquet shards + dataset card, LCVN folders, private test ground truth), push, show."""
