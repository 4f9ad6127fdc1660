"""Property-based fuzz of the case parser: mutations of the real cases (wrong types, non-finite,
huge and tiny numbers, unicode, missing and extra keys, nested tables, broken TOML) given to
`demfat validate` in-process. Every one must end with exit 0 or 2 and at most one line,
never a traceback."""

import contextlib
import io
import math
import tempfile
import tomllib
from pathlib import Path

import pytest
import tomli_w
import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import CASES
from demfat.case import SECTIONS
from demfat.cli import validate

BASES = [tomllib.loads(p.read_text()) for p in sorted(CASES.glob("*.toml"))]
KEYS = sorted({(s, k) for s, cls in SECTIONS.items() for k in cls.__dataclass_fields__})

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300, math.inf, -math.inf,
                     math.nan, 1e-7, 2.5e-4, 1e15, 1e16]),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.integers(min_value=2**63, max_value=2**200))
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=300),
                    st.sampled_from(["", "plate", "beam", "square", "paper", "explicit",
                                     "n" * 300, "héllo wörld", "名前", "a/b", "..", "\x00"]))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(st.text(max_size=12), inner, max_size=4)), max_leaves=8)


BASE = st.sampled_from(BASES)
KEY = st.sampled_from(KEYS)
ACTION = st.sampled_from(["set"] * 5 + ["scale"] * 2 + ["drop", "extra", "table", "drop_table",
                                                     "version"])
FACTOR = st.sampled_from([1e-300, 1e-9, 0.37, 3.0, 1e9, 1e300, -1.0])
NAME = st.text(min_size=1, max_size=20)
TABLE = st.one_of(st.sampled_from(list(SECTIONS)), st.text(min_size=1, max_size=10))
COUNT = st.integers(1, 4)
RAW = st.integers(0, 9)
CUT = st.integers(0, 40)
SNIPPET = st.text(max_size=20)


@st.composite
def mutated_case(draw):
    """A real case with a few mutations; TOML text (sometimes made syntactically broken)."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in draw(BASE).items()}
    for _ in range(draw(COUNT)):
        action = draw(ACTION)
        section, key = draw(KEY)
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            continue
        value = table.get(key)
        if action == "set":
            table[key] = draw(values)
        elif action == "scale" and isinstance(value, (int, float)) and not isinstance(value,
                                                                                      bool):
            table[key] = value * draw(FACTOR)
        elif action == "drop":
            table.pop(key, None)
        elif action == "extra":
            table[draw(NAME)] = draw(values)
        elif action == "table":
            data[draw(TABLE)] = draw(values)
        elif action == "drop_table":
            data.pop(section, None)
        elif action == "version":
            data["schema_version"] = draw(values)
    text = tomli_w.dumps(data)
    if draw(RAW) == 0:  # raw edits: syntax errors, stray unicode, truncation
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(SNIPPET) + text[at + draw(CUT):]
    return text


def check(folder: Path, text: str):
    """`demfat validate` (the command function itself, for speed) on ``text``."""
    path = folder / "case.toml"
    path.write_text(text, encoding="utf-8")
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            validate(path)
        except typer.Exit as exc:
            code = exc.exit_code
    printed = out.getvalue() + err.getvalue()
    assert code in (0, 2), (text, printed)
    assert "Traceback" not in printed
    assert len(printed.strip().splitlines()) == 1, (text, printed)


def fuzz(examples):
    folder = Path(tempfile.mkdtemp(prefix="demfat-fuzz-"))

    @settings(max_examples=examples, derandomize=True, database=None, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(mutated_case())
    def run(text):
        check(folder, text)

    run()


def test_validate_survives_2000_mutated_cases():
    """2,000 mutated cases (seeded): validate exits 0 or 2 with one line, never a traceback."""
    fuzz(2000)


@pytest.mark.slow
def test_validate_survives_20000_mutated_cases():
    """The same fuzz with 20,000 cases."""
    fuzz(20_000)
