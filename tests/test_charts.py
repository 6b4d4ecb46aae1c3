"""zoo.charts: every chart is a PNG drawn by matplotlib (Agg); the benchmark's bar chart and the
classifier's confusion matrix go through it."""
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from zoo.charts import bars, curves, matrix, scatter

ROOT = Path(__file__).resolve().parent.parent


def _img(path: Path) -> np.ndarray:
    img = cv2.imread(str(path))
    assert img is not None, path
    return img


def test_bars_draw_one_panel_per_entry_and_skip_missing_values(tmp_path):
    one = bars(tmp_path / "one.png", "t", "ms", [("a", ["x", "y"], {"s1": [1.0, 2.0], "s2": [math.nan, None]}, [(1.5, "cap", "--")])])
    two = bars(tmp_path / "two.png", "t", ["ms", "GFLOP/s"], [("a", ["x", "y"], {"s1": [1.0, 2.0]}, []),
                                                             ("b", ["x", "y"], {"s1": [3.0, 4.0]}, [(5.0, "cap", "-")])])
    h1, h2 = _img(one).shape[0], _img(two).shape[0]
    assert h2 == 2 * h1                          # stacked panels, the same height each
    # the bar colour of the first series (matplotlib's C0) is on the chart
    c0 = np.array([180, 119, 31])                # BGR of #1f77b4
    assert (np.abs(_img(one).astype(int) - c0).sum(-1) < 10).sum() > 200


def test_matrix_shades_cells_by_their_share_of_the_row(tmp_path):
    path = matrix(tmp_path / "m.png", np.array([[9, 1], [0, 10]]), ["a", "b"], ["a", "b"], title="conf")
    img = _img(path)
    dark = (img.sum(-1) < 200).sum()             # the full cells (share 0.9, 1.0) are dark blue
    empty = matrix(tmp_path / "e.png", np.array([[1, 1], [1, 1]]), ["a", "b"], ["a", "b"])
    assert dark > 2 * (_img(empty).sum(-1) < 200).sum()


def test_scatter_and_curves_write_pngs(tmp_path):
    assert _img(scatter(tmp_path / "s.png", "t", "x", "y", [0, 1, 2], [0.1, math.nan, 0.3], line=[0.1, 0.1, 0.3])).size
    p = curves(tmp_path / "c.png", "t", "x", "y", {"p": {"a": ([0, 1], [0.2, 0.4], [0.1, 0.3], [0.3, 0.5])}}, ylim=(0, 1))
    assert _img(p).size


def test_latency_benchmark_chart_from_a_record(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from planar_latency import draw_chart
    finally:
        sys.path.pop(0)
    cell = {"forward_ms_per_image": 2.0, "pipeline_ms_per_image": 3.0, "gflops_per_s": 20.0}
    res = {n: {b: {"train": dict(cell), "fast": {k: v / 2 for k, v in cell.items()}} for b in ("batch1", "batch16")}
           for n in ("ggcnn", "gaussian_gcnn:full")}
    draw_chart({"results": {"cpu": res}, "ceiling_gflops": {"cpu": 100.0}}, tmp_path / "lat.png")
    assert _img(tmp_path / "lat.png").shape[0] > 600          # two panels: times and rates
