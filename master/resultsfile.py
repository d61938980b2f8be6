"""Reading a results.csv back: its columns by name, and a variable's column whatever its instance."""
from __future__ import annotations

import csv

import numpy as np


def read_results(path):
    """Columns of a results.csv as a dict name -> numpy array (SI units); String columns are left out."""
    with open(path, newline="") as fh:
        header = next(csv.reader(fh))
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError:  # a String column: read the cells, keep the numeric columns
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))[1:]
        return {name: np.array(column, dtype=float) for name, *column in zip(header, *rows)
                if all(_is_float(x) for x in column)}
    return {name: data[:, i] for i, name in enumerate(header)}


def _is_float(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def column(names, variable):
    """The first of `names` (results.csv's column names) that is '<instance>.<variable>', or None."""
    for name in names:
        if name.split(".", 1)[-1] == variable and name != "time":
            return name
    return None
