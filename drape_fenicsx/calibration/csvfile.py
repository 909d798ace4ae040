"""Reading measured curves: comma-separated text with one header line and optional '#' comments.

One reader for calibration data and diagnosis recordings, so both accept the same files: a
UTF-8 file (a byte-order mark, as spreadsheet programs write it, is dropped), comment lines
starting with '#' anywhere (sources, units), one header line of column names, then rows.
Every problem is a ``CaseError`` naming the file, the column or row and what is allowed.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from drape_fenicsx.case.base import read_text
from drape_fenicsx.errors import CaseError


def read_table(path) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of a CSV file; comment and blank lines skipped."""
    path = Path(path)
    if not path.is_file():
        raise CaseError(str(path), "file", "data file not found", "an existing CSV file")
    text = read_text(path, "file", "a UTF-8 (or ASCII) CSV file")
    try:
        rows = [r for r in csv.reader(io.StringIO(text, newline=""))
                if r and r[0].strip() and not r[0].lstrip().startswith("#")]
    except csv.Error as err:
        raise CaseError(str(path), "file", f"not a CSV file ({err})", "comma-separated rows") from None
    if len(rows) < 2:
        raise CaseError(str(path), "rows", "needs a header line and at least one data row",
                        "a header line of column names, then comma-separated rows")
    return [h.strip() for h in rows[0]], rows[1:]


def column(path, header, rows, name, key, numeric=True):
    """One column by name: floats (CaseError on text, NaN or inf) or strings."""
    if name not in header:
        raise CaseError(str(path), key, f"column {name!r} not in the CSV header", ", ".join(header))
    j = header.index(name)
    short = [i for i, r in enumerate(rows) if len(r) <= j]
    if short:
        raise CaseError(str(path), key, f"data line {short[0] + 2} has {len(rows[short[0]])} values, the header "
                        f"{len(header)}: no value in column {name!r}", "one value per header column on every line")
    vals = [r[j].strip() for r in rows]
    if not numeric:
        return np.array(vals, dtype=object)
    out = np.empty(len(vals))
    for i, v in enumerate(vals):
        try:
            out[i] = float(v)
        except ValueError:
            raise CaseError(str(path), key, f"column {name!r} has a non-numeric value {v!r} (row {i + 2})",
                            "numbers") from None
    if not np.all(np.isfinite(out)):
        raise CaseError(str(path), key, f"column {name!r} has non-finite values", "finite numbers")
    return out
