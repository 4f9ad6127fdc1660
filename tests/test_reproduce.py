"""`demfat reproduce plate` from scratch, and the paper's cases kept in one place."""

import pytest

from conftest import CASES, run_cli
from demfat.case import load_case, parse_case
from demfat.paper import PLATE_DIAMETERS_MM, plate_case_text


@pytest.mark.parametrize("d", PLATE_DIAMETERS_MM)
def test_case_files_are_the_paper_cases(d):
    assert load_case(CASES / f"plate_d{d}.toml").resolved() == parse_case(
        plate_case_text(d)).resolved()


def test_reproduce_plate(tmp_path):
    proc = run_cli("reproduce", "plate", "-o", tmp_path, "--jobs", "2", timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = (tmp_path / "REPORT.md").read_text()
    for name in ("plate_d1", "plate_d2", "plate_d4"):
        assert f"| {name} | 0.50 |" in report and (tmp_path / f"{name}.h5").exists()
    figures = sorted(p.name for p in (tmp_path / "figures").glob("*.png"))
    assert len(figures) == 8
    for f in figures:
        assert f"figures/{f}" in report
    assert "## Where the gap comes from" in report and "Total wall time" in report
