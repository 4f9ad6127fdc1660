"""Two-column numeric CSV files (measured points, load histories): one reader, one-line errors."""

from pathlib import Path

import numpy as np

from demfat.errors import InputError


def read_pairs(path, names="N, a", what="data file"):
    """(n, 2) array of the rows of a CSV file of two numbers ``names`` (SI units); blank lines,
    lines starting with # and a header (the first other line, if not numbers) are skipped. InputError naming the file and
    the line otherwise, or when there is no data row."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: cannot read the {what} (not UTF-8 text: {exc.reason})") \
            from None
    rows, first = [], True
    for number, line in enumerate(lines, 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        parts = [p.strip() for p in line.split(",")]
        header, first = first, False
        try:
            values = [float(p) for p in parts]
        except ValueError:
            if header:
                continue  # the first line that is not a comment may name the columns
            raise InputError(f"{path}: line {number}: expected two numbers {names}, got "
                             f"{line.strip()!r}") from None
        if len(values) != 2:
            raise InputError(f"{path}: line {number}: expected two columns {names}, got "
                             f"{line.strip()!r}")
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}: line {number}: expected two finite numbers {names}, "
                             f"got {line.strip()!r}")
        rows.append((number, values))
    if not rows:
        raise InputError(f"{path}: no data rows (expected lines {names})")
    return np.array([v for _, v in rows]), np.array([n for n, _ in rows])
