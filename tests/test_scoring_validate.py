"""Bad-prediction corpus: every rejection class of the protocol exits 2 with its code, no traceback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from test_scoring_support import header, make_manifest, oracle_episodes, png, write_lines

from lcvn_bench.cli.main import main

IMAG = {"context_frames": 1, "one_step": True, "rollout_steps": 2}


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    d = tmp_path_factory.mktemp("manifest")
    return make_manifest(d, n=8, t_range=(3, 6), protocol="lcvn-v1")  # the v1 rules stay scorable


def _ok(m: dict[str, Any]) -> list[Any]:
    return [header(), *oracle_episodes(m)]


def _imag_episodes(d: Path, m: dict[str, Any]) -> list[Any]:
    """Valid imagination episodes with frame files written under d/frames/."""
    out = []
    for e in oracle_episodes(m):
        T = m["trajectories"][e["id"].split("#")[0]]["n_frames"]
        safe = e["id"].replace("#", "_")
        one = [{"t": t, "frame": f"frames/{safe}_o{t}.png"} for t in range(1, T)]
        ro = [f"frames/{safe}_r{i}.png" for i in range(2)] if T >= 3 else None
        for f in [o["frame"] for o in one] + (ro or []):
            png(d / f, size=(256, 256), seed=len(f))
        out.append({**e, "imagination": {"one_step": one, "rollout": ro}})
    return out


def _edit_first(
    m: dict[str, Any], fn: Callable[[dict[str, Any]], None], hdr: dict[str, Any] | None = None
) -> list[Any]:
    lines = _ok(m)
    if hdr is not None:
        lines[0] = hdr
    fn(lines[1])
    return lines


def _raw(text: str | bytes) -> Callable[[Path, dict[str, Any]], Path]:
    def build(d: Path, m: dict[str, Any]) -> Path:
        p = d / "p.jsonl"
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
        return p

    return build


def _lines(fn: Callable[[dict[str, Any]], list[Any]]) -> Callable[[Path, dict[str, Any]], Path]:
    return lambda d, m: write_lines(d / "p.jsonl", fn(m))


def _text(fn: Callable[[dict[str, Any]], str]) -> Callable[[Path, dict[str, Any]], Path]:
    def build(d: Path, m: dict[str, Any]) -> Path:
        p = d / "p.jsonl"
        p.write_text(fn(m), encoding="utf-8")
        return p

    return build


def _ep_line(m: dict[str, Any], i: int = 0) -> str:
    return json.dumps(oracle_episodes(m)[i])


def _imag(mutate: Callable[[Path, list[Any]], None]) -> Callable[[Path, dict[str, Any]], Path]:
    def build(d: Path, m: dict[str, Any]) -> Path:
        eps = _imag_episodes(d, m)
        mutate(d, eps)
        return write_lines(d / "p.jsonl", [header(imagination=IMAG), *eps])

    return build


def _set_frame(
    kind: str, value: Any = None, writer: Callable[[Path], None] | None = None
) -> Callable[[Path, list[Any]], None]:
    def mutate(d: Path, eps: list[Any]) -> None:
        target = eps[0]["imagination"]["one_step"][0]
        if writer is not None:
            writer(d / target["frame"])
        else:
            target["frame"] = value

    return mutate


def _big_png(path: Path) -> None:
    Image.new("RGB", (4000, 4000)).save(path, format="PNG")


def _apng(path: Path) -> None:
    frames = [Image.new("RGB", (256, 256), c) for c in ("red", "blue")]
    frames[0].save(path, format="PNG", save_all=True, append_images=frames[1:])


def _symlink_out(path: Path) -> None:
    outside = path.parent.parent.parent / "outside.png"
    png(outside)
    path.unlink()
    os.symlink(outside, path)


CASES: list[tuple[str, Callable[[Path, dict[str, Any]], Path], str]] = [
    ("missing", lambda d, m: d / "nope.jsonl", "E_FILE_MISSING"),
    ("directory", lambda d, m: d, "E_FILE_UNREADABLE"),
    ("empty", _raw(b""), "E_FILE_EMPTY"),
    ("bom", _text(lambda m: "\ufeff" + json.dumps(header()) + "\n"), "E_FILE_BOM"),
    ("not_utf8", _raw(b'{"format": "\xff"}\n'), "E_FILE_NOT_UTF8"),
    ("blank_line", _text(lambda m: json.dumps(header()) + "\n\n" + _ep_line(m) + "\n"), "E_BLANK_LINE"),
    (
        "two_final_newlines",
        _text(lambda m: "\n".join([json.dumps(header()), *map(json.dumps, oracle_episodes(m))]) + "\n\n"),
        "E_BLANK_LINE",
    ),
    ("invalid_json", _text(lambda m: json.dumps(header()) + '\n{"id": \n'), "E_JSON_INVALID"),
    ("not_object", _text(lambda m: json.dumps(header()) + "\n[1, 2]\n"), "E_NOT_OBJECT"),
    (
        "nan",
        _text(lambda m: json.dumps(header()) + '\n{"id": "x", "actions": [[NaN, 0, 0]], "stop": true}\n'),
        "E_JSON_NONFINITE",
    ),
    (
        "infinity",
        _text(
            lambda m: json.dumps(header()) + '\n{"id": "x", "actions": [[-Infinity, 0, 0]], "stop": true}\n'
        ),
        "E_JSON_NONFINITE",
    ),
    (
        "overflow",
        _text(lambda m: json.dumps(header()) + '\n{"id": "x", "actions": [[1e400, 0, 0]], "stop": true}\n'),
        "E_JSON_OVERFLOW",
    ),
    (
        "overflow_in_extra",
        _text(
            lambda m: (
                json.dumps(header()) + '\n{"id": "x", "actions": [], "stop": true, "extra": {"x": [1e400]}}\n'
            )
        ),
        "E_JSON_OVERFLOW",
    ),
    (
        "duplicate_key",
        _text(lambda m: json.dumps(header()) + '\n{"id": "x", "id": "y", "actions": [], "stop": true}\n'),
        "E_JSON_DUPLICATE_KEY",
    ),
    (
        "duplicate_key_nested",
        _text(lambda m: json.dumps(header())[:-1] + ', "extra": {"a": 1, "a": 2}}\n'),
        "E_JSON_DUPLICATE_KEY",
    ),
    ("header_missing", _lines(lambda m: oracle_episodes(m)), "E_HEADER_MISSING"),
    ("header_repeated", _lines(lambda m: [header(), header(), *oracle_episodes(m)]), "E_HEADER_REPEATED"),
    (
        "header_wrong_format",
        _lines(lambda m: [{**header(), "format": "other"}, *oracle_episodes(m)]),
        "E_HEADER_FORMAT",
    ),
    (
        "format_version",
        _lines(lambda m: [{**header(), "format_version": 2}, *oracle_episodes(m)]),
        "E_FORMAT_VERSION",
    ),
    ("split_unknown", _lines(lambda m: [header(split="dev"), *oracle_episodes(m)]), "E_SPLIT_UNKNOWN"),
    ("split_mismatch", _lines(lambda m: [header(split="test"), *oracle_episodes(m)]), "E_SPLIT_MISMATCH"),
    (
        "header_unknown_key",
        _lines(lambda m: [{**header(), "score": 1}, *oracle_episodes(m)]),
        "E_HEADER_UNKNOWN_KEY",
    ),
    (
        "method_unknown_key",
        _lines(lambda m: [header(team="t", year=2024), *oracle_episodes(m)]),
        "E_HEADER_UNKNOWN_KEY",
    ),
    (
        "header_missing_key",
        _lines(lambda m: [{k: v for k, v in header().items() if k != "method"}, *oracle_episodes(m)]),
        "E_HEADER_MISSING_KEY",
    ),
    (
        "header_wrong_type",
        _lines(lambda m: [header(uses_external_data="no"), *oracle_episodes(m)]),
        "E_HEADER_TYPE",
    ),
    (
        "k_out_of_range",
        _lines(lambda m: [header(imagination={**IMAG, "context_frames": 5}), *oracle_episodes(m)]),
        "E_IMAG_CONTEXT_RANGE",
    ),
    (
        "rollout_steps_zero",
        _lines(lambda m: [header(imagination={**IMAG, "rollout_steps": 0}), *oracle_episodes(m)]),
        "E_IMAG_ROLLOUT_RANGE",
    ),
    (
        "episode_unknown_key",
        _lines(lambda m: _edit_first(m, lambda e: e.update(score=1))),
        "E_EPISODE_UNKNOWN_KEY",
    ),
    (
        "episode_missing_key",
        _lines(lambda m: _edit_first(m, lambda e: e.pop("stop"))),
        "E_EPISODE_MISSING_KEY",
    ),
    ("id_not_string", _lines(lambda m: _edit_first(m, lambda e: e.update(id=7))), "E_ID_INVALID"),
    ("id_empty", _lines(lambda m: _edit_first(m, lambda e: e.update(id=""))), "E_ID_INVALID"),
    ("id_spaces", _lines(lambda m: _edit_first(m, lambda e: e.update(id=" " + e["id"]))), "E_ID_INVALID"),
    (
        "id_duplicate",
        _lines(lambda m: [header(), *oracle_episodes(m), oracle_episodes(m)[0]]),
        "E_ID_DUPLICATE",
    ),
    (
        "id_unknown",
        _lines(lambda m: [*_ok(m), {"id": "nowhere#concise", "actions": [], "stop": True}]),
        "E_ID_UNKNOWN",
    ),
    (
        "id_other_split",
        _lines(lambda m: [*_ok(m), {"id": "recon_traj_test_9999#concise", "actions": [], "stop": True}]),
        "E_ID_OTHER_SPLIT",
    ),
    ("ids_missing", _lines(lambda m: _ok(m)[:-2]), "E_ID_MISSING"),
    (
        "actions_not_list",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions={"dx": 1}))),
        "E_ACTIONS_TYPE",
    ),
    (
        "action_not_triple",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[0.1, 0.0]]))),
        "E_ACTION_SHAPE",
    ),
    (
        "action_bool",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[True, 0.0, 0.0]]))),
        "E_NUMBER_BOOL",
    ),
    (
        "action_string",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[["0.1", 0.0, 0.0]]))),
        "E_NUMBER_TYPE",
    ),
    (
        "action_null",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[None, 0.0, 0.0]]))),
        "E_NUMBER_TYPE",
    ),
    (
        "int_overflow",
        _text(
            lambda m: (
                json.dumps(header())
                + '\n{"id": "x", "actions": [[1'
                + "0" * 400
                + ', 0, 0]], "stop": true}\n'
            )
        ),
        "E_NUMBER_NONFINITE",
    ),
    (
        "dyaw_over_pi",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[0.1, 0.0, 3.2]]))),
        "E_DYAW_RANGE",
    ),
    (
        "step_over_10m",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[8.0, 7.0, 0.0]]))),
        "E_STEP_TOO_LONG",
    ),
    (
        "too_many_actions",
        _lines(lambda m: _edit_first(m, lambda e: e.update(actions=[[0.1, 0, 0]] * 257))),
        "E_ACTIONS_TOO_LONG",
    ),
    ("stop_not_bool", _lines(lambda m: _edit_first(m, lambda e: e.update(stop=1))), "E_STOP_TYPE"),
    (
        "line_too_large",
        _text(
            lambda m: (
                json.dumps(header())
                + "\n"
                + json.dumps({"id": "x", "actions": [], "stop": True, "extra": {"p": "x" * 1_100_000}})
                + "\n"
            )
        ),
        "E_LINE_TOO_LARGE",
    ),
    (
        "imagination_undeclared",
        _lines(lambda m: _edit_first(m, lambda e: e.update(imagination={"one_step": []}))),
        "E_IMAG_UNDECLARED",
    ),
    ("imagination_missing", _imag(lambda d, eps: eps[0].pop("imagination")), "E_IMAG_MISSING"),
    (
        "one_step_missing_t",
        _imag(lambda d, eps: eps[0]["imagination"]["one_step"].pop()),
        "E_ONESTEP_MISSING_T",
    ),
    (
        "one_step_duplicate_t",
        _imag(
            lambda d, eps: eps[0]["imagination"]["one_step"].append(
                dict(eps[0]["imagination"]["one_step"][0])
            )
        ),
        "E_ONESTEP_DUPLICATE_T",
    ),
    (
        "one_step_t_range",
        _imag(lambda d, eps: eps[0]["imagination"]["one_step"][0].update(t=0)),
        "E_ONESTEP_T_RANGE",
    ),
    (
        "rollout_wrong_length",
        _imag(
            lambda d, eps: next(e for e in eps if e["imagination"]["rollout"])["imagination"]["rollout"].pop()
        ),
        "E_ROLLOUT_LENGTH",
    ),
    (
        "rollout_missing",
        _imag(
            lambda d, eps: next(e for e in eps if e["imagination"]["rollout"])["imagination"].update(
                rollout=None
            )
        ),
        "E_ROLLOUT_MISSING",
    ),
    ("path_absolute", _imag(_set_frame("abs", "/etc/passwd")), "E_PATH_ABSOLUTE"),
    ("path_dotdot", _imag(_set_frame("dotdot", "frames/../../x.png")), "E_PATH_DOTDOT"),
    ("path_backslash", _imag(_set_frame("bs", "frames\\a.png")), "E_PATH_BACKSLASH"),
    ("path_missing", _imag(_set_frame("missing", "frames/none.png")), "E_PATH_MISSING"),
    ("path_symlink_escape", _imag(_set_frame("link", writer=_symlink_out)), "E_PATH_ESCAPE"),
    (
        "path_reused",
        _imag(
            lambda d, eps: eps[1]["imagination"]["one_step"][0].update(
                frame=eps[0]["imagination"]["one_step"][0]["frame"]
            )
        ),
        "E_PATH_REUSED",
    ),
    (
        "image_not_png",
        _imag(_set_frame("jpg", writer=lambda p: Image.new("RGB", (256, 256)).save(p, format="JPEG"))),
        "E_IMAGE_NOT_PNG",
    ),
    (
        "image_mode_rgba",
        _imag(_set_frame("rgba", writer=lambda p: Image.new("RGBA", (256, 256)).save(p, format="PNG"))),
        "E_IMAGE_MODE",
    ),
    (
        "image_mode_gray",
        _imag(_set_frame("gray", writer=lambda p: Image.new("L", (256, 256)).save(p, format="PNG"))),
        "E_IMAGE_MODE",
    ),
    ("image_size", _imag(_set_frame("size", writer=lambda p: png(p, size=(128, 256)))), "E_IMAGE_SIZE"),
    ("image_animated", _imag(_set_frame("apng", writer=_apng)), "E_IMAGE_ANIMATED"),
    ("image_bomb", _imag(_set_frame("bomb", writer=_big_png)), "E_IMAGE_BOMB"),
]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0), capsys.readouterr().err


@pytest.mark.parametrize("name,build,code", CASES, ids=[c[0] for c in CASES])
def test_bad_predictions_rejected_with_exit_2(
    name: str,
    build: Callable[[Path, dict[str, Any]], Path],
    code: str,
    world: tuple[dict[str, Any], Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, mpath = world
    work = tmp_path / "sub" / "dir"
    work.mkdir(parents=True)
    m = json.loads(mpath.read_text())
    pred = build(work, m)
    rc, err = _run(["score", str(pred), "--manifest", str(mpath), "--out", str(tmp_path / "s.json")], capsys)
    assert rc == 2, err
    assert f"[{code}]" in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "s.json").exists()


def test_problem_lines_name_line_id_and_path(
    world: tuple[dict[str, Any], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m, mpath = world
    eps = oracle_episodes(m)
    eps[2]["actions"] = [[0.1, "x", 0.0]]
    p = write_lines(tmp_path / "p.jsonl", [header(), *eps])
    rc, err = _run(["score", str(p), "--manifest", str(mpath)], capsys)
    assert rc == 2
    assert f"p.jsonl:4 id={eps[2]['id']} $.actions[0][1]: [E_NUMBER_TYPE]" in err


def test_problems_are_capped_but_counted(
    world: tuple[dict[str, Any], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m, mpath = world
    eps = oracle_episodes(m)
    eps[0]["actions"] = [[None, None, None]] * 40
    p = write_lines(tmp_path / "p.jsonl", [header(), *eps])
    rc, err = _run(["score", str(p), "--manifest", str(mpath)], capsys)
    assert rc == 2 and "120 problem(s)" in err and "... and 70 more" in err


def test_not_errors_are_accepted(
    world: tuple[dict[str, Any], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m, mpath = world
    eps = oracle_episodes(m)[::-1]  # any order
    eps[0]["actions"] = []  # L = 0
    eps[1]["actions"] = [[0, 0, 0], [-0.0, 0, -0.0], [1, 0, 0]]  # ints, -0.0, zero actions mid-sequence
    eps[1]["extra"] = {"anything": {"goes": [1, 2]}}
    text = json.dumps(header()) + "\n" + "\n".join(json.dumps(e) for e in eps)  # no final newline
    p = tmp_path / "p.jsonl"
    p.write_text(text.replace("-0.0", "-0.0"), encoding="utf-8")
    rc, err = _run(["score", str(p), "--manifest", str(mpath), "--out", str(tmp_path / "s.json")], capsys)
    assert rc == 0, err
    assert json.loads((tmp_path / "s.json").read_text())["n_episodes"] == len(eps)


def test_valid_imagination_file_is_accepted(world: tuple[dict[str, Any], Path], tmp_path: Path) -> None:
    from lcvn_bench.scoring.manifest import load_manifest
    from lcvn_bench.scoring.validate import read_predictions

    m, mpath = world
    eps = _imag_episodes(tmp_path, m)
    p = write_lines(tmp_path / "p.jsonl", [header(imagination=IMAG), *eps])
    preds = read_predictions(p, load_manifest(mpath))
    assert preds.imagination is not None and len(preds.episodes) == m["n_episodes"]


def test_cli_subprocess_rejection_has_no_traceback(
    world: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    _, mpath = world
    p = tmp_path / "p.jsonl"
    p.write_text(json.dumps(header()) + '\n{"id": NaN}\n')
    exe = Path(sys.executable).parent / "lcvn-bench"
    r = subprocess.run(
        [str(exe), "score", str(p), "--manifest", str(mpath)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2 and "E_JSON_NONFINITE" in r.stderr and "Traceback" not in r.stderr
    assert np.isfinite(1.0)
