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
