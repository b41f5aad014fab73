"""Reading back the CSV files the trainer appends to (`metrics.csv`, `stage_history.csv`).

The trainer writes each chunk's rows in one write, so a run killed while writing (or a file read while
its run is still training) ends in at most one row cut short. Every reader (the trainer's resume, the
plots, `experiments/compare_runs.py`) leaves such rows out the same way.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import NamedTuple


class CsvRows(NamedTuple):
    columns: list[str]  # the header ([] for an empty file)
    rows: list[dict[str, str]]  # the rows written whole, values as text
    cut_short: int  # rows left out: cut short by a kill, or still being written


def is_whole(row: dict, columns: list[str]) -> bool:
    """Whether a row read back holds every column (no more, no fewer) and, where the file has an `update`
    column, an integer update."""
    if None in row or any(row.get(c) is None for c in columns):
        return False
    return "update" not in columns or row["update"].isdigit()


def read_whole_rows(path: Path) -> CsvRows:
    """The header and the whole rows of a CSV file the trainer appends to. A last line without its line
    break is a row cut short even when it holds every column (its last number may be cut)."""
    with Path(path).open(newline="") as f:
        text = f.read()
    cut_tail = bool(text) and not text.endswith("\n")
    if cut_tail:
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text, newline=""))
    rows = list(reader)
    columns = list(reader.fieldnames or [])
    whole = [r for r in rows if is_whole(r, columns)]
    cut_short = len(rows) - len(whole) + (1 if cut_tail and columns else 0)
    return CsvRows(columns, whole, cut_short)
