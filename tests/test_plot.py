"""`demfat plot`: every figure is written, with real content, and bad inputs are refused."""

import numpy as np
import pytest
from matplotlib.image import imread

from conftest import CASES, run_cli


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    path = tmp_path_factory.mktemp("plot") / "smoke.h5"
    assert run_cli("run", CASES / "smoke.toml", "-o", path, "-q").returncode == 0
    return path


def _ink(png):
    """Fraction of pixels that are not (nearly) white."""
    img = imread(png)[..., :3]
    return np.mean(img.min(axis=2) < 0.9)


def test_all_figures(tmp_path, smoke):
    proc = run_cli("plot", smoke, "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["smoke_crack.png", "smoke_damage.png", "smoke_ratio.png", "smoke_tip.png"]
    for p in tmp_path.glob("*.png"):
        assert p.stat().st_size > 10_000
        assert 0.02 < _ink(p) < 0.9, p.name  # drawn, not blank, not a solid block


def test_one_figure_other_format_and_data(tmp_path, smoke):
    data = tmp_path / "points.csv"
    data.write_text("N,a\n0,0.004\n500,0.006\n1000,0.008\n")
    proc = run_cli("plot", "crack", smoke, "-o", tmp_path, "--format", "svg", "--data", data)
    assert proc.returncode == 0, proc.stderr
    svg = (tmp_path / "smoke_crack.svg").read_text()
    assert svg.count("<path") > 20 and "measured" in svg


def test_bad_plot_inputs(tmp_path, smoke):
    bad = tmp_path / "bad.csv"
    bad.write_text("N,a\n1,x\n")
    for args in (("crack", smoke, "--data", bad), (smoke, "--format", "gif"), ("crack",)):
        proc = run_cli("plot", *args, "-o", tmp_path)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
