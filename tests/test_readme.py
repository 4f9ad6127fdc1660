"""The README documents every case key, the commands CI uses, and the results contract."""

import re

from conftest import ROOT
from demfat.case import reference_rows
from demfat.fatigue import HISTORY

README = (ROOT / "README.md").read_text()
#: The README and the topic pages under docs/.
DOCS = README + "".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")))


def test_every_case_key_is_documented():
    for table, key, *_ in reference_rows():
        assert re.search(rf"\| \[{table}\] \| `{re.escape(key)}` \|", DOCS), (table, key)


def test_every_history_dataset_is_documented():
    for name in HISTORY:
        assert f"`/history/{name}`" in README, name


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert 'pip install ".[test]" && python -m pytest' in README
    assert 'pip install --quiet ".[test]"' in ci and "python -m pytest" in ci
