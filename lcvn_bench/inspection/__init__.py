"""The parts of ``lcvn_bench.inspect``: records, bag and file readers, text rendering."""
