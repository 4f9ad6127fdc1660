"""Bad input: one line naming the file and the key, exit code 2, no traceback, nothing written."""

import re

import pytest

from conftest import CASES, one_line_error, run_cli

SMOKE = (CASES / "smoke.toml").read_text()


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD = {
    "toml syntax": (lambda t: _edit(t, "E = 10e9", "E = = 10e9"), r"TOML syntax error: .* \(at line 19, column 5\)"),
    "unknown key": (lambda t: _edit(t, "diameter = 0.002", "diamter = 0.002"),
                    r"unknown key 'diamter' in \[packing\]; did you mean 'diameter'\?"),
    "unknown table": (lambda t: _edit(t, "[paris]", "[pariss]"),
                      r"unknown table or key 'pariss'; did you mean 'paris'\?"),
    "wrong case of key": (lambda t: _edit(t, "E = 10e9", "e = 10e9"),
                          r"unknown key 'e' in \[material\]; did you mean 'E'\?"),
    "wrong type": (lambda t: _edit(t, "E = 10e9", 'E = "ten GPa"'),
                   r"\[material\] E: expected a number, got 'ten GPa' \(str\)"),
    "bool for number": (lambda t: _edit(t, "sigma = 1e6", "sigma = true"),
                        r"\[loading\] sigma: expected a number"),
    "integer key as float": (lambda t: t + "max_steps = 1e6\n",
                             r"\[fatigue\] max_steps: expected an integer"),
    "E <= 0": (lambda t: _edit(t, "E = 10e9", "E = -1.0"),
               r"\[material\] E: expected a value >= 1000 Pa, got -1.0"),
    "d <= 0": (lambda t: _edit(t, "diameter = 0.002", "diameter = 0.0"),
               r"\[packing\] diameter: expected a value >= 1e-06 m"),
    "a0 >= b": (lambda t: _edit(t, "crack_length = 0.004", "crack_length = 0.012"),
                r"\[specimen\] crack_length = 0.012 m leaves no intact ligament; expected a0 < b"),
    "D1 out of range": (lambda t: t + "D1 = 1.5\n", r"\[fatigue\] D1: expected a value < 1"),
    "unknown choice": (lambda t: _edit(t, 'kind = "plate"', 'kind = "disc"'),
                       r"\[specimen\] kind: expected one of 'plate', 'beam', 'mt', 'ct', 'polygon', got 'disc'"),
    "missing key": (lambda t: _edit(t, "sigma = 1e6", ""),
                    r"\[loading\] sigma: missing; expected a number \(Pa\)"),
    "missing table": (lambda t: _edit(t, "[paris]\nC = 1e-12\nM = 1.25\n", ""),
                      r"\[paris\]: missing table"),
    "schema version": (lambda t: _edit(t, "schema_version = 1", "schema_version = 7"),
                       r"schema_version: expected 1, got 7"),
    "width not whole": (lambda t: _edit(t, "width = 0.024", "width = 0.025"),
                        r"\[specimen\] width = 0.025 m is 12.5 particle diameters of 0.002 m; "
                        r"it must be a whole number: nearest valid value 0.024 m"),
    "crack not whole": (lambda t: _edit(t, "crack_length = 0.004", "crack_length = 0.0051"),
                        r"\[specimen\] crack_length = .* nearest valid value 0.006 m"),
    "a_rel_max below a0/b": (lambda t: _edit(t, "a_rel_max = 0.8", "a_rel_max = 0.2"),
                             r"\[fatigue\] a_rel_max = 0.2 must exceed the initial a0/b"),
    "too many particles": (lambda t: _edit(t, "diameter = 0.002", "diameter = 0.000002"),
                           r"\[packing\] diameter = 2e-06 m gives 192,000,000 particles"),
    "bool key wrong type": (lambda t: t + '\n[solver]\ndensity_scaling = "yes"\n',
                            r"\[solver\] density_scaling: expected true or false, got 'yes'"),
    "bad case name": (lambda t: _edit(t, 'name = "smoke"', 'name = "my case/1"'),
                      r"\[case\] name = 'my case/1': expected letters"),
}


_check_one_line = one_line_error


@pytest.mark.parametrize("name", list(BAD))
def test_bad_case_is_refused(tmp_path, name):
    edit, pattern = BAD[name]
    case = tmp_path / "case.toml"
    case.write_text(edit(SMOKE))
    out = tmp_path / "out.h5"
    proc = run_cli("run", case, "-o", out)
    _check_one_line(proc, re.escape(str(case)), pattern)
    assert not list(tmp_path.glob("out.h5*"))
    assert not (tmp_path / "outputs").exists()


def test_missing_case_file(tmp_path):
    proc = run_cli("run", tmp_path / "nope.toml", cwd=tmp_path)
    _check_one_line(proc, r"nope.toml: no such case file")


def test_case_is_a_directory(tmp_path):
    proc = run_cli("run", tmp_path, cwd=tmp_path)
    _check_one_line(proc, r"is a directory, expected a case file")


def test_existing_result_is_not_overwritten(tmp_path):
    out = tmp_path / "old.h5"
    out.write_bytes(b"an older result")
    proc = run_cli("run", CASES / "smoke.toml", "-o", out)
    _check_one_line(proc, r"old.h5: result exists; use --force")
    assert out.read_bytes() == b"an older result"


def test_usage_error_exit_code(tmp_path):
    proc = run_cli("run")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_version():
    from demfat import __version__

    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"demfat {__version__}"
