"""Episode plots are oriented like the trajectory cards (x right, y up) at one scale on both axes."""

from __future__ import annotations

import numpy as np

from lcvn_bench.scoring.plots import _trajectory_plot, nice_step


def _pixels(img, colour) -> np.ndarray:
    a = np.asarray(img).astype(int)
    rows, cols = np.nonzero(np.all(np.abs(a - np.asarray(colour)) < 10, axis=2))
    return np.column_stack([cols, rows])


def test_x_right_y_up_and_equal_scale() -> None:
    line = np.linspace(0, 4, 9)
    pred = np.column_stack([line, np.zeros_like(line)])  # straight ahead: +x
    gt = np.column_stack([np.zeros_like(line), line])  # to the left: +y
    img = _trajectory_plot(pred, gt, "t")
    red, green = _pixels(img, (200, 40, 40)), _pixels(img, (30, 120, 30))
    start = np.asarray([red[:, 0].min(), red[:, 1].mean()])
    assert red[:, 0].max() - start[0] > 100, "forward (+x) is drawn to the right"
    assert abs(red[:, 1].max() - red[:, 1].min()) < 10
    assert green[:, 1].min() < start[1] - 100, "left (+y) is drawn upwards"
    # one scale on both axes: 4 m of x and 4 m of y are equally long on screen
    x_len = red[:, 0].max() - red[:, 0].min()
    y_len = green[:, 1].max() - green[:, 1].min()
    assert abs(x_len - y_len) <= 12  # the dots at the shared start overlap


def test_nice_step() -> None:
    assert nice_step(10) == 2 and nice_step(0.7) == 0.2 and nice_step(480) == 100


def test_frame_strip_keeps_the_ground_truths_aspect_and_labels_every_frame(tmp_path) -> None:
    import io

    from PIL import Image
    from test_scoring_support import png

    from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
    from lcvn_bench.scoring.imagination import psnr, ssim
    from lcvn_bench.scoring.plots import frame_strip

    rng = np.random.default_rng(0)
    jpegs = []
    for _ in range(4):  # 2:1 frames: the scorer squashes them to 256 x 256, the strip must not
        buf = io.BytesIO()
        Image.fromarray(rng.integers(0, 256, (40, 80, 3), dtype=np.uint8)).save(buf, format="JPEG")
        jpegs.append(buf.getvalue())
    cols = [(t, t, png(tmp_path / f"{t}.png", seed=t)) for t in (1, 2, 3)]
    strip = frame_strip("ep#concise", "one-step", cols, jpegs)
    w, h = strip.tile
    assert abs(w / h - 2.0) < 0.02
    assert strip.image.width >= 3 * w and strip.image.height >= 2 * h
    assert strip.steps == [1, 2, 3] and strip.gt_index == [1, 2, 3]
    for t, s, p in zip((1, 2, 3), strip.ssim, strip.psnr, strict=True):
        pred, gt = load_png_rgb(tmp_path / f"{t}.png"), gt_frame_rgb(jpegs[t])
        assert s == ssim(pred, gt) and p == psnr(pred, gt)  # the scorer's numbers
        assert f"t = {t}" in strip.labels and f"SSIM {s:.3f}  PSNR {p:.1f} dB" in strip.labels
    assert "ep#concise" in strip.labels[0] and {"imagined", "ground truth"} <= set(strip.labels)


def test_score_plots_name_the_episode_and_give_its_instruction(tmp_path) -> None:
    from test_scoring_imagination import _imag_world

    from lcvn_bench.scoring.perceptual import PerceptualWeights
    from lcvn_bench.scoring.plots import episode_pictures, write_plots
    from lcvn_bench.scoring.score import score_with_details

    man, _, p = _imag_world(tmp_path)
    det = score_with_details(p, man, weights=PerceptualWeights())
    pics = episode_pictures(det, man)
    assert [x.label for x in pics] == ["best", "median", "worst"]
    by_id = {e["id"]: e for e in man["episodes"]}
    rows = {r["id"]: r for r in det.rows}
    for pic in pics:
        text = " ".join(pic.trajectory.lines)
        assert pic.episode_id in text and by_id[pic.episode_id]["instruction"] in text
        assert f"ATE {rows[pic.episode_id]['ate_m']:.3f} m" in text
        strip = pic.strip
        assert strip is not None and strip.episode_id == pic.episode_id
        gt_w, gt_h = 40, 30  # the synthetic JPEGs (test_scoring_support.jpeg)
        assert abs(strip.tile[0] / strip.tile[1] - gt_w / gt_h) < 0.02
        n_one = len(det.predictions.episodes[pic.episode_id].one_step or {})
        assert len(strip.ssim) == n_one  # at most 8 frames: the whole episode is shown
        # ... so their mean is the episode's SSIM in the scores
        assert np.mean(strip.ssim) == rows[pic.episode_id]["ssim"]
    files = write_plots(det, man, tmp_path / "pl")
    assert sorted(f.name for f in files) == sorted(
        f"{x.label}_{k}.png" for x in pics for k in ("trajectory", "frames")
    )
