"""``lcvn-bench build-dataset``: the whole pipeline in a numbered, resumable work directory."""
