"""Reading SeG_list.xlsx, the SeG dataset's gesture sheet, row by row.

Sheet `sg_list` holds a few note rows, then a header row with the SeG columns and one gesture
per row. `read_seg_list` returns the usable rows and, for every row it cannot use (no label, no
contextual meaning), a `SegIssue` naming the row: one bad row never stops an import. Labels keep
their spelling (quotes, commas, hyphens) minus the ` [n]` source mark; rows that differ only in
that mark are merged by `merge_rows` and share their clips.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import openpyxl

from gesture.library.entry import normalize_label
from gesture.library.errors import LibraryError


@dataclass(frozen=True)
class SegIssue:
    """Something an import left out: where (a file or a sheet row) and why."""

    where: str
    reason: str


SEG_SHEET = "sg_list"
SEG_LIST_FILE = "SeG_list.xlsx"
SEG_COLUMNS = ("Semantics-Aware Index", "Copyright Source", "Label", "Description",
               "Contextual Meaning", "Example")  # fmt: skip


@dataclass(frozen=True)
class SegRow:
    """One data row of SeG_list.xlsx (row = the spreadsheet's row number)."""

    row: int
    index: str
    source: str
    label: str  # normalized
    description: str
    meaning: str
    example: str


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return " ".join(str(value).split())


def read_seg_list(xlsx: str | Path) -> tuple[list[SegRow], list[SegIssue]]:
    """The usable rows of sheet `sg_list` and the issues of the others; a missing sheet or
    header is a LibraryError (nothing could be imported)."""
    xlsx = Path(xlsx)
    if not xlsx.is_file():
        raise LibraryError(f"SeG list not found: {xlsx}")
    try:
        book = openpyxl.load_workbook(xlsx, read_only=True, data_only=True)
    except Exception as exc:
        raise LibraryError(f"{xlsx} is not a readable .xlsx workbook ({exc})") from None
    try:
        if SEG_SHEET not in book.sheetnames:
            raise LibraryError(f"{xlsx} has no sheet {SEG_SHEET!r} (sheets: "
                               f"{', '.join(book.sheetnames)})")  # fmt: skip
        rows = list(book[SEG_SHEET].iter_rows(values_only=True))
    finally:
        book.close()
    wanted = [c.lower() for c in SEG_COLUMNS]
    header_at, columns = None, {}
    for r, values in enumerate(rows[:20]):
        cells = [_cell(v).lower() for v in values]
        if all(c in cells for c in wanted):
            header_at, columns = r, {c: cells.index(c) for c in wanted}
            break
    if header_at is None:
        raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}: no header row with the columns "
                           f"{' | '.join(SEG_COLUMNS)} in its first 20 rows")  # fmt: skip
    out, issues = [], []
    for r in range(header_at + 1, len(rows)):
        values = rows[r]
        cells = {c: _cell(values[i]) if i < len(values) else "" for c, i in columns.items()}
        if not any(cells.values()):
            continue
        number = r + 1  # spreadsheet rows count from 1
        where = f"{xlsx.name} row {number}"
        label = normalize_label(cells["label"])
        if not label:
            issues.append(SegIssue(where, "the Label cell is empty"))
            continue
        if not cells["contextual meaning"]:
            issues.append(SegIssue(f"{where} ({label})", "the Contextual Meaning cell is empty"))
            continue
        out.append(SegRow(number, cells["semantics-aware index"], cells["copyright source"],
                          label, cells["description"], cells["contextual meaning"],
                          cells["example"]))  # fmt: skip
    if not out:
        raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}: no usable gesture row below the header")
    return out, issues


def merge_rows(rows: list[SegRow]) -> dict[str, SegRow]:
    """One row per label; rows that differ only in the ` [n]` source mark share their clips."""
    merged: dict[str, SegRow] = {}
    for row in rows:
        first = merged.get(row.label)
        if first is None:
            merged[row.label] = row
            continue

        def join(a: str, b: str) -> str:
            return a if not b or b == a or b in a.split(" / ") else (f"{a} / {b}" if a else b)

        merged[row.label] = replace(first, source=join(first.source, row.source),
                                    meaning=join(first.meaning, row.meaning),
                                    description=first.description or row.description,
                                    example=first.example or row.example)  # fmt: skip
    return merged
