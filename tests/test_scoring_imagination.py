"""SSIM/PSNR vs scikit-image, imagination scoring end to end, LPIPS/DreamSim plumbing and guards."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from skimage.metrics import peak_signal_noise_ratio, structural_similarity
from test_scoring_support import header, make_manifest, oracle_episodes, png, write_lines

from lcvn_bench.errors import EnvironmentProblem
from lcvn_bench.scoring.images import gt_frame_rgb
from lcvn_bench.scoring.imagination import psnr, ssim
from lcvn_bench.scoring.manifest import gt_jpeg_frames, load_manifest
from lcvn_bench.scoring.perceptual import (
    DreamSimMetric,
    LpipsMetric,
    PerceptualWeights,
    check_dreamsim_weights,
    check_lpips_weights,
)
from lcvn_bench.scoring.score import score_predictions, score_with_details

IMAG = {"context_frames": 1, "one_step": True, "rollout_steps": 2}


@pytest.mark.parametrize("noise", [0.0, 0.02, 0.2, 1.0])
def test_ssim_psnr_match_scikit_image(noise: float) -> None:
    rng = np.random.default_rng(int(noise * 100))
    a = rng.integers(0, 256, (256, 256, 3)) / 255.0
    b = np.clip(a + rng.normal(0, noise, a.shape), 0, 1) if noise < 1 else rng.random(a.shape)
    ref = structural_similarity(
        a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1, channel_axis=-1
    )
    assert abs(ssim(a, b) - ref) < 1e-6
    if noise > 0:
        assert abs(psnr(a, b) - peak_signal_noise_ratio(a, b, data_range=1)) < 1e-6
    else:
        assert psnr(a, b) == 100.0  # capped


def test_ssim_on_flat_and_odd_sized_images() -> None:
    a = np.full((40, 33, 3), 0.3)
    b = a.copy()
    b[10:20, 5:9] = 0.9
    ref = structural_similarity(
        a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=1, channel_axis=-1
    )
    assert abs(ssim(a, b) - ref) < 1e-6


def _imag_world(tmp: Path) -> tuple[dict[str, Any], Path, Path]:
    _m, mpath = make_manifest(tmp, n=3, t_range=(3, 5), protocol="lcvn-v1")  # v1 rules
    man = load_manifest(mpath)
    eps = []
    for e in oracle_episodes(man):
        tid = e["id"].split("#")[0]
        T = man["trajectories"][tid]["n_frames"]
        safe = e["id"].replace("#", "_")
        gt = [np.round(gt_frame_rgb(j) * 255).astype(np.uint8) for j in gt_jpeg_frames(man, tid)]
        one = []
        for t in range(1, T):
            one.append({"t": t, "frame": f"f/{safe}_{t}.png"})
            png(tmp / one[-1]["frame"], arr=gt[t])  # perfect one-step frames
        ro = None
        if T >= 3:
            ro = [f"f/{safe}_r{i}.png" for i in range(2)]
            png(tmp / ro[0], arr=gt[1])
            png(tmp / ro[1], arr=255 - gt[2])
        eps.append({**e, "imagination": {"one_step": one, "rollout": ro}})
    p = write_lines(tmp / "p.jsonl", [header(imagination=IMAG), *eps])
    return man, mpath, p


def test_imagination_scores_one_step_and_rollout(tmp_path: Path) -> None:
    man, _, p = _imag_world(tmp_path)
    s = score_predictions(p, man, weights=PerceptualWeights())
    im = s["imagination"]
    assert im["summary"]["ssim"] == pytest.approx(1.0) and im["summary"]["psnr"] == 100.0
    assert im["rollout_curve"]["ssim"][0] == pytest.approx(1.0)
    assert im["summary"]["ssim@2"] < 0.5  # inverted final rollout frame
    assert im["n_rollout_episodes"] == sum(
        1 for e in man["episodes"] if man["trajectories"][e["trajectory"]]["n_frames"] >= 3
    )
    assert s["summary" if False else "skipped_metrics"].keys() == {"lpips", "dreamsim"}
    assert s["imagination"]["summary"]["lpips"] is None


def test_missing_weights_with_strict_flag_is_exit_3(tmp_path: Path) -> None:
    _, mpath, p = _imag_world(tmp_path)
    from lcvn_bench.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(
            [
                "score",
                str(p),
                "--manifest",
                str(mpath),
                "--strict-weights",
                "--torch-home",
                str(tmp_path / "none"),
            ]
        )
    assert exc.value.code == 3


def test_weight_checks_refuse_a_fake_file(tmp_path: Path) -> None:
    assert not check_lpips_weights(PerceptualWeights()).ok
    ck = tmp_path / "th" / "hub" / "checkpoints"
    ck.mkdir(parents=True)
    (ck / "alexnet-owt-7be5be79.pth").write_bytes(b"alexnet")  # 7 bytes under the published name
    res = check_lpips_weights(PerceptualWeights(torch_home=tmp_path / "th"))
    assert not res.ok and "is not the published alexnet-owt-7be5be79.pth" in res.reason
    assert "\n" not in res.reason
    ds = check_dreamsim_weights(PerceptualWeights(dreamsim_cache=tmp_path / "ds"))
    assert not ds.ok and "dino_vitb16_pretrain.pth" in ds.reason


def test_pins_live_in_one_place_and_match_what_is_knowable() -> None:
    import hashlib

    import lpips

    from lcvn_bench.scoring import perceptual as pc

    # torchvision names its files after the first 8 hex digits of their SHA-256
    assert pc.PINNED_SHA256[pc.ALEXNET_FILE].startswith(pc.ALEXNET_FILE.rsplit("-", 1)[1][:8])
    # the LPIPS linear layers ship in the installed lpips package: the pin is that file's hash
    shipped = Path(lpips.__file__).parent / "weights" / "v0.1" / "alex.pth"
    assert hashlib.sha256(shipped.read_bytes()).hexdigest() == pc.PINNED_SHA256[pc.LPIPS_LINEAR]
    assert set(pc.DREAMSIM_FILES) | set(pc.DREAMSIM_ADAPTER) | {pc.ALEXNET_FILE, pc.LPIPS_LINEAR} == set(
        pc.PINNED_SHA256
    )


def test_dreamsim_refused_until_pinned_then_checked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hashlib

    from lcvn_bench.scoring import perceptual as pc

    root = tmp_path / "ds"
    for name in (*pc.DREAMSIM_FILES, pc.DREAMSIM_ADAPTER[0]):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(name.encode())
    res = check_dreamsim_weights(PerceptualWeights(dreamsim_cache=root))
    assert not res.ok and "no published SHA-256 is pinned" in res.reason
    pins = {n: hashlib.sha256(n.encode()).hexdigest() for n in (*pc.DREAMSIM_FILES, pc.DREAMSIM_ADAPTER[0])}
    (tmp_path / "pins.json").write_text(json.dumps(pins))
    monkeypatch.setenv(pc.PINS_ENV, str(tmp_path / "pins.json"))
    res = check_dreamsim_weights(PerceptualWeights(dreamsim_cache=root))
    assert res.ok and res.files == pins
    (root / pc.DREAMSIM_FILES[0]).write_bytes(b"changed")
    res = check_dreamsim_weights(PerceptualWeights(dreamsim_cache=root))
    assert not res.ok and "is not the published dino_vitb16_pretrain.pth" in res.reason
    # a user pin can add a hash, never replace a published one
    (tmp_path / "pins.json").write_text(json.dumps({pc.ALEXNET_FILE: "0" * 64}))
    with pytest.raises(EnvironmentProblem, match="cannot be changed"):
        pc.pinned_sha256()


def test_fake_alexnet_through_score_is_one_line(tmp_path: Path) -> None:
    _, mpath, p = _imag_world(tmp_path)
    ck = tmp_path / "th" / "hub" / "checkpoints"
    ck.mkdir(parents=True)
    (ck / "alexnet-owt-7be5be79.pth").write_bytes(b"alexnet")
    base = [str(Path(sys.executable).parent / "lcvn-bench"), "score", str(p), "--manifest", str(mpath)]
    base += ["--torch-home", str(tmp_path / "th")]
    strict = subprocess.run([*base, "--strict-weights"], capture_output=True, text=True)
    assert strict.returncode == 3, strict.stderr
    assert "Traceback" not in strict.stderr and len(strict.stderr.strip().splitlines()) == 1
    assert "is not the published alexnet-owt-7be5be79.pth" in strict.stderr
    out = tmp_path / "scores.json"
    lax = subprocess.run([*base, "--out", str(out)], capture_output=True, text=True)
    assert lax.returncode == 0 and "Traceback" not in lax.stderr, lax.stderr
    scores = json.loads(out.read_text())
    assert "is not the published" in scores["skipped_metrics"]["lpips"]
    assert scores["imagination"]["summary"]["lpips"] is None


@pytest.mark.models
def test_lpips_plumbing_with_random_trunk_never_reaches_scores(tmp_path: Path) -> None:
    lpips = pytest.importorskip("lpips")
    man, _, p = _imag_world(tmp_path)
    model = lpips.LPIPS(pretrained=False, pnet_rand=True, net="alex", verbose=False)
    metric = LpipsMetric(model, verified=False)
    a = np.random.default_rng(0).random((2, 256, 256, 3))
    d = metric.distances(a, a[::-1].copy())
    assert d.shape == (2,) and np.all(np.isfinite(d)) and metric.distances(a, a).max() < 1e-6

    class StandIn:
        def __call__(self, x: Any, y: Any) -> Any:
            return ((x - y) ** 2).mean(dim=(1, 2, 3))

    ds = DreamSimMetric(StandIn(), verified=False)
    assert ds.distances(a, a).max() == 0.0
    det = score_with_details(p, man, frame_metrics={"lpips": metric, "dreamsim": ds})
    assert det.scores["imagination"]["summary"]["lpips"] is None
    assert "not verified" in det.scores["skipped_metrics"]["lpips"]
    assert "not verified" in det.scores["skipped_metrics"]["dreamsim"]
    # a verified metric (a stand-in for real weights) is reported, batched through the same path
    ok = DreamSimMetric(StandIn(), verified=True, files={"x": "0" * 64})
    det = score_with_details(p, man, frame_metrics={"lpips": metric, "dreamsim": ok})
    assert det.scores["imagination"]["summary"]["dreamsim"] == pytest.approx(0.0, abs=1e-6)
    assert det.scores["environment"]["weights"]["dreamsim"] == {"x": "0" * 64}
    with pytest.raises(EnvironmentProblem):
        score_with_details(p, man, frame_metrics={"lpips": metric, "dreamsim": ok}, strict_weights=True)


def test_navigation_only_scoring_does_not_import_torch(tmp_path: Path) -> None:
    m, mpath = make_manifest(tmp_path, n=4)
    p = write_lines(tmp_path / "p.jsonl", [header(), *oracle_episodes(m)])
    code = (
        "import sys\n"
        "from lcvn_bench.cli.main import main\n"
        "try:\n"
        f"    main(['score', {str(p)!r}, '--manifest', {str(mpath)!r}])\n"
        "except SystemExit as e:\n"
        "    assert e.code == 0, e.code\n"
        "bad = [m for m in ('torch', 'lpips', 'dreamsim', 'scipy', 'skimage') if m in sys.modules]\n"
        "print(bad)\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr + r.stdout
    assert json.loads((tmp_path / "p.scores.json").read_text())["imagination"] is None
