"""Importing a user's own copy of the SeG dataset into a gesture library directory.

SeG_dataset/ holds SeG_list.xlsx (sheet `sg_list`: a few note rows, then a header row with the
SeG columns and one gesture per row) and bvh/ with the clips, named `<LABEL_STEM>-<k>.bvh`.
`plan_seg_import` reads the sheet and maps every label to its BVH files (rows that differ only
in their ` [n]` source mark share their clips); `import_seg` retargets every clip onto the G1
(gesture.library.user_clips, in worker processes), detects its phases and writes the library.
SeG may not be redistributed, so the output directory is never inside the source tree.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import openpyxl

from control.errors import UserError
from control.motion import G1Motion
from gesture.library.entry import GestureEntry, label_stem, normalize_label
from gesture.library.errors import LibraryError
from gesture.library.model import METADATA_FILE, GestureLibrary
from gesture.library.phases import HandKinematics, detect_phases
from gesture.library.source_guard import refuse_inside_source_tree
from gesture.library.user_clips import motion_from_bvh

SEG_SHEET = "sg_list"
SEG_LIST_FILE = "SeG_list.xlsx"
SEG_COLUMNS = ("Semantics-Aware Index", "Copyright Source", "Label", "Description",
               "Contextual Meaning", "Example")  # fmt: skip
_SEG_CLIP_NAME = re.compile(r"^(?P<label>.+)-(?P<k>\d+)$")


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


def read_seg_list(xlsx: str | Path) -> list[SegRow]:
    """The rows of sheet `sg_list`: notes above a header row, then one gesture per row."""
    xlsx = Path(xlsx)
    if not xlsx.is_file():
        raise LibraryError(f"SeG list not found: {xlsx}")
    try:
        book = openpyxl.load_workbook(xlsx, read_only=True, data_only=True)
    except Exception as exc:  # noqa: BLE001 - openpyxl raises zipfile/KeyError/... variants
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
    out = []
    for r in range(header_at + 1, len(rows)):
        values = rows[r]
        cells = {c: _cell(values[i]) if i < len(values) else "" for c, i in columns.items()}
        if not any(cells.values()):
            continue
        number = r + 1  # spreadsheet rows count from 1
        label = normalize_label(cells["label"])
        if not label:
            raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}, row {number}: the Label cell is "
                               "empty")  # fmt: skip
        if not cells["contextual meaning"]:
            raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}, row {number} ({label}): the "
                               "Contextual Meaning cell is empty")  # fmt: skip
        out.append(SegRow(number, cells["semantics-aware index"], cells["copyright source"],
                          label, cells["description"], cells["contextual meaning"],
                          cells["example"]))  # fmt: skip
    if not out:
        raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}: no gesture rows below the header")
    return out


def _merge_rows(rows: list[SegRow]) -> dict[str, SegRow]:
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


@dataclass
class SegPlan:
    """Which BVH files belong to which SeG row, and what does not fit."""

    rows: dict[str, SegRow]  # label -> row
    clips: dict[str, list[Path]]  # label -> BVH files, by clip number
    warnings: list[str]

    @property
    def num_clips(self) -> int:
        return sum(len(v) for v in self.clips.values())


def _seg_root(seg_dir: Path) -> Path:
    for candidate in (seg_dir, seg_dir / "SeG_dataset"):
        if (candidate / SEG_LIST_FILE).is_file():
            return candidate
    raise LibraryError(f"{seg_dir} is not a SeG dataset directory: it has no {SEG_LIST_FILE} "
                       "(expected SeG_dataset/SeG_list.xlsx and SeG_dataset/bvh/)")  # fmt: skip


def plan_seg_import(seg_dir: str | Path) -> SegPlan:
    """Read SeG_list.xlsx and map every label to its `LABEL-k.bvh` files in bvh/."""
    root = _seg_root(Path(seg_dir))
    rows = _merge_rows(read_seg_list(root / SEG_LIST_FILE))
    bvh_dir = root / "bvh"
    if not bvh_dir.is_dir():
        raise LibraryError(f"{root} has no bvh/ directory next to {SEG_LIST_FILE}")
    by_stem = {label_stem(label): label for label in rows}
    clips: dict[str, list[tuple[int, Path]]] = {label: [] for label in rows}
    warnings = []
    for path in sorted(bvh_dir.iterdir()):
        if path.suffix.lower() != ".bvh" or not path.is_file():
            continue
        match = _SEG_CLIP_NAME.match(path.stem)
        if not match:
            warnings.append(f"{path}: not named <LABEL>-<k>.bvh, skipped")
            continue
        label = by_stem.get(normalize_label(match["label"].replace("_", " ")).replace(" ", "_"))
        if label is None:
            warnings.append(f"{path}: no row of {SEG_LIST_FILE} has the label "
                            f"{match['label'].replace('_', ' ')}, skipped")  # fmt: skip
            continue
        clips[label].append((int(match["k"]), path))
    for label, found in clips.items():
        if not found:
            warnings.append(f"{SEG_LIST_FILE} row {rows[label].row} ({label}): no "
                            f"bvh/{label_stem(label)}-<k>.bvh file")  # fmt: skip
    ordered = {label: [p for _, p in sorted(found)] for label, found in clips.items() if found}
    if not ordered:
        raise LibraryError(f"no BVH file in {bvh_dir} matches a label of {SEG_LIST_FILE}")
    return SegPlan(rows, ordered, warnings)


def _retarget_job(path: str) -> tuple[str, G1Motion | None, str]:
    """Worker: (path, motion, error message) for one BVH; errors come back as text."""
    try:
        motion, _ = motion_from_bvh(Path(path))
        return path, motion, ""
    except UserError as exc:
        return path, None, str(exc)
    except Exception as exc:  # noqa: BLE001 - a bug on one file must not lose the other 543
        return path, None, f"{type(exc).__name__}: {exc}"


@dataclass
class SegImport:
    """What an import wrote, which files did not fit the sheet, and which failed to retarget."""

    library: GestureLibrary
    warnings: list[str]
    failed: list[tuple[Path, str]]


def check_import_target(out: str | Path) -> None:
    """An import writes a new directory, outside the source tree (SeG must never be committed)."""
    out = Path(out)
    refuse_inside_source_tree(out, "an imported SeG library")
    if (out / METADATA_FILE).exists():
        raise LibraryError(f"{out} already holds a gesture library; choose a new directory")


def import_seg(seg_dir: str | Path, out: str | Path, workers: int | None = None,
               skip_bad: bool = False,
               progress: Callable[[int, int, str], None] | None = None,
               plan: SegPlan | None = None) -> SegImport:  # fmt: skip
    """Retarget a user's SeG dataset into a library directory at `out` (never in the repo).

    Every row's clips become entries with the row's metadata and detected phases. A BVH that
    fails to retarget is an error naming the file, unless skip_bad (then it is listed).
    """
    out = Path(out)
    check_import_target(out)
    plan = plan or plan_seg_import(seg_dir)
    jobs = [(label, path) for label, paths in plan.clips.items() for path in paths]
    label_of = {str(path): label for label, path in jobs}
    workers = workers or min(2, os.cpu_count() or 1)
    results: dict[str, G1Motion] = {}
    failed: list[tuple[Path, str]] = []
    done = 0

    def collect(path: str, motion: G1Motion | None, error: str) -> None:
        nonlocal done
        done += 1
        if motion is None:
            failed.append((Path(path), error))
        else:
            results[path] = motion
        if progress is not None:
            progress(done, len(jobs), Path(path).name)

    if workers <= 1:
        for _, path in jobs:
            collect(*_retarget_job(str(path)))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for item in pool.map(_retarget_job, [str(p) for _, p in jobs], chunksize=4):
                collect(*item)
    if failed and not skip_bad:
        first, why = failed[0]
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise LibraryError(f"{first}: cannot be retargeted: {why}{more}; fix or remove the "
                           "file, or pass --skip-bad")  # fmt: skip
    kin = HandKinematics()
    library = GestureLibrary()
    for label, path in jobs:
        motion = results.get(str(path))
        if motion is None:
            continue
        row = plan.rows[label_of[str(path)]]
        library.add(GestureEntry(
            name=path.stem, label=row.label, motion=motion, phases=detect_phases(motion, kin),
            meaning=row.meaning, description=row.description, example=row.example,
            index=row.index, source=row.source, tags=("seg",), phases_from="auto",
        ))  # fmt: skip
    if not library.entries:
        raise LibraryError(f"no clip of {seg_dir} could be retargeted")
    library.save(out)
    return SegImport(library, plan.warnings, failed)
