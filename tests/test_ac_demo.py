"""LCVN-AC on the demo that ``make demo`` builds: the bundled WM+AC pair reproduces the lcvn-wm-ac
entries committed in ``leaderboard/entries``, and a short AC run trained here on the demo's train
split, inside the bundled WM, navigates its held-out val_seen episodes better than standing still."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

pytest.importorskip("torch")

from typer.testing import CliRunner

from lcvn_bench.cli.main import app
from lcvn_bench.models.checkpoint import bundled_checkpoint

ROOT = Path(__file__).resolve().parents[1]
ENTRIES = ROOT / "leaderboard" / "entries"
runner = CliRunner()


def _committed(split: str) -> dict:
    found = sorted(ENTRIES.glob(f"{split}--lcvn-wm-ac-*.json"))
    assert len(found) == 1, f"expected one committed lcvn-wm-ac entry for {split}, found {found}"
    return json.loads(found[0].read_text(encoding="utf-8"))


def _run(*args: str) -> None:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, res.output


def _score(predictions: Path) -> dict:
    _run("score", str(predictions))
    return json.loads(predictions.with_suffix(".scores.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("demo") / "demo"
    res = runner.invoke(app, ["build-dataset", "--demo", "--out", str(work)])
    assert res.exit_code in (0, 4), res.output  # 4: the demo's two broken recordings (as make demo)
    return work / "06_dataset"


def test_the_bundled_agent_names_the_bundled_world_model() -> None:
    """The agent's config says which WM it was trained in: the bundled one, with the same config."""
    ac = json.loads((bundled_checkpoint("lcvn-wm-ac-tiny") / "config.json").read_text(encoding="utf-8"))
    wm = json.loads((bundled_checkpoint("lcvn-wm-tiny") / "config.json").read_text(encoding="utf-8"))
    assert ac["wm"]["checkpoint"] == "demo"
    assert ac["wm"]["config"] == wm
    for name in ("lcvn-wm-tiny", "lcvn-wm-ac-tiny"):
        size = (bundled_checkpoint(name) / "model.safetensors").stat().st_size
        assert size < 8 * 2**20, f"{name}: {size} bytes"


def test_the_bundled_agent_card_states_its_parameter_count_and_stop_head() -> None:
    """What the card of lcvn-wm-ac-tiny says of the weights is what the weights are."""
    import re

    from lcvn_bench.models.ac.model import LCVNAC

    folder = bundled_checkpoint("lcvn-wm-ac-tiny")
    card = (folder / "README.md").read_text(encoding="utf-8")
    stated = int(re.search(r"([\d,]+) trained parameters", card).group(1).replace(",", ""))  # type: ignore[union-attr]
    model = LCVNAC.from_pretrained(folder)
    assert stated == sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert ("stop head" in card) == (model.agent.stop_head is not None)


@pytest.mark.models
@pytest.mark.slow
def test_bundled_checkpoints_reproduce_the_committed_board(demo: Path, tmp_path: Path) -> None:
    split = "val_seen"
    entry = _committed(split)
    out = tmp_path / "P.jsonl"
    _run("predict", "--model", "lcvn-wm-ac", "--checkpoint", "demo", "--dataset", str(demo),
         "--split", split, "--out", str(out))  # fmt: skip
    scores = _score(out)
    assert scores["manifest_sha256"] == entry["manifest_sha256"], "the demo build is not the board's"
    got, want = scores["navigation"], entry["metrics"]["navigation"]
    for key in ("n_episodes", "sr", "stop_rate"):
        assert got[key] == want[key], key
    for key in ("ate_m", "rpe_m", "fde_m"):
        assert got[key] == pytest.approx(want[key], abs=1e-4), key


@pytest.mark.models
@pytest.mark.slow
def test_a_short_ac_run_on_the_demo_beats_standing_still_on_held_out_episodes(
    demo: Path, tmp_path: Path
) -> None:
    """60 steps (12 GT phase, 48 inside the bundled WM) on the demo's train split; val_seen held out."""
    run = tmp_path / "ac"
    _run("train", "ac", "--preset", "tiny", "--wm", "demo", "--dataset", str(demo), "--out", str(run),
         "--max-steps", "60")  # fmt: skip
    rows = list(csv.DictReader((run / "log.csv").read_text(encoding="utf-8").splitlines()))
    bc = [float(r["bc"]) for r in rows]
    assert bc[-1] < 0.5 * bc[0], bc  # behaviour cloning is learned
    assert all(abs(float(r["actor"])) < 5 for r in rows)  # the advantage objective stays bounded
    # the same command again resumes the finished run; another agent option is refused, naming it
    again = runner.invoke(app, ["train", "ac", "--preset", "tiny", "--wm", "demo", "--dataset", str(demo),
                                "--out", str(run), "--max-steps", "60"])  # fmt: skip
    assert again.exit_code == 0 and "resumed at 60" in again.output, again.output
    other = runner.invoke(app, ["train", "ac", "--preset", "tiny", "--wm", "demo", "--dataset", str(demo),
                                "--out", str(run), "--max-steps", "60", "--option", "horizon=5"])  # fmt: skip
    refusal = other.output + str(other.exception)  # CliRunner leaves the usage error unprinted
    assert other.exit_code != 0 and "holds a run of another agent config" in refusal, refusal
    agent, still = tmp_path / "ac.jsonl", tmp_path / "still.jsonl"
    _run("predict", "--model", "lcvn-wm-ac", "--checkpoint", str(run), "--dataset", str(demo),
         "--split", "val_seen", "--out", str(agent))  # fmt: skip
    _run("baseline", "stand-still", "--dataset", str(demo), "--split", "val_seen", "--out", str(still))
    ate, ate_still = _score(agent)["navigation"]["ate_m"], _score(still)["navigation"]["ate_m"]
    print(f"val_seen ATE: agent {ate:.3f} m, standing still {ate_still:.3f} m")
    assert ate < 0.8 * ate_still, (ate, ate_still)


def test_a_checkpoint_without_a_step_cap_is_refused_naming_it_unless_a_cap_is_given(tmp_path: Path) -> None:
    from lcvn_bench.errors import ConfigError
    from lcvn_bench.models.ac.model import LCVNAC, load_agent

    model = LCVNAC.from_pretrained(bundled_checkpoint("lcvn-wm-ac-tiny"))
    model.step_cap.fill_(0)  # as a checkpoint written before the trainer recorded it
    model.save_pretrained(tmp_path / "ac")
    with pytest.raises(ConfigError) as err:
        load_agent(str(tmp_path / "ac"))
    assert str(tmp_path / "ac") in err.value.message and "max_steps" in str(err.value.hint)
    _, info = load_agent(str(tmp_path / "ac"), max_steps=5)
    assert info["max_steps"] == 5
