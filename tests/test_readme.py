"""The README and docs/ document every case key, the commands CI uses, and the results contract."""

import re

from conftest import ROOT
from demfat.case import parse_case
from demfat.fatigue import HISTORY
from demfat.reference import case_reference

README = (ROOT / "README.md").read_text()
DOCS = ROOT / "docs"


def test_case_reference_is_current():
    """docs/case-reference.md equals a fresh `demfat reference`: a key added, removed or
    re-documented in the schema without regenerating the file fails here."""
    committed = (DOCS / "case-reference.md").read_text()
    assert committed == case_reference(), (
        "docs/case-reference.md is stale: run `demfat reference -o docs/case-reference.md`")


def test_readme_example_case_parses():
    """The case printed in the README is a valid case file."""
    block = re.search(r"```toml\n(.*?)```", README, re.S).group(1)
    case = parse_case(block, "README.md")
    assert case.case.name == "plate_d2"


def test_readme_is_short_and_links_resolve():
    """The README stays an entry page (at most 200 lines); every docs/ link it gives exists."""
    assert len(README.splitlines()) <= 200
    for link in re.findall(r"\]\((docs/[^)#]+)\)", README):
        assert (ROOT / link).is_file(), link


def test_every_history_dataset_is_documented():
    results = (DOCS / "results.md").read_text()
    for name in HISTORY:
        assert f"`/history/{name}`" in results, name


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install ".[test]" && python -m pytest' in README
    assert 'pip install --quiet ".[test]"' in ci and "python -m pytest" in ci
