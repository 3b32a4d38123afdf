"""Third-party progress bars and load notes stay out of a command's output (a log, a terminal)."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import sys
from lcvn_bench.cli.main import main
try:
    main(["--version"])  # what every command does first; its libraries are imported later
except SystemExit:
    pass
from transformers import BertConfig, BertModel
d = sys.argv[1]
BertModel(BertConfig(hidden_size=8, num_hidden_layers=1, num_attention_heads=1, intermediate_size=8,
                     vocab_size=20)).save_pretrained(d)
BertModel.from_pretrained(d)  # the bar transformers draws while it loads weights
"""


@pytest.mark.models
@pytest.mark.parametrize("quiet", [True, False])
def test_transformers_loading_bar_is_silenced_by_the_cli(tmp_path, quiet: bool) -> None:
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    if not quiet:
        env["HF_HUB_DISABLE_PROGRESS_BARS"] = "0"  # the user's own setting wins
        env["TRANSFORMERS_VERBOSITY"] = "info"
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "m")], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0, r.stderr
    assert ("Loading weights" in r.stderr) is not quiet
