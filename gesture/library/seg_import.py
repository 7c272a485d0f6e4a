"""Importing a user's own copy of the SeG dataset into a robot-ready gesture library directory.

SeG_dataset/ holds SeG_list.xlsx (read by gesture.library.seg_sheet) and bvh/ with the clips.
`plan_seg_import` matches the files to the labels (gesture.library.seg_names: by letters and
digits, never by spelling); `import_seg` then, per clip and in worker processes, retargets it
onto the G1 (upper body), makes it robot-ready (gesture.library.robot_ready: joint limits with
their margin, hands clear of the body), detects its phases and executes it with the
MotionTracker in the sim. A clip the tracker falls on is kept but marked (`executable` false), so
retrieval never picks it. One bad file or row never stops the import: it is reported with its
reason and the rest goes on.

The import is resumable: each finished clip is written at once to `OUT/.import/` (its motion and
a line of progress.jsonl), and a second run on the same OUT continues where the first stopped.
The library itself (gestures.jsonl, clips/) is written at the end, and `.import/` removed.
SeG may not be redistributed, so OUT is never inside the source tree.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from control.errors import UserError
from control.motion import G1Motion
from gesture.library.entry import GestureEntry, PhaseMarks
from gesture.library.errors import LibraryError
from gesture.library.model import METADATA_FILE, GestureLibrary
from gesture.library.seg_names import ClipMatch, match_clips, safe_stem
from gesture.library.seg_sheet import SEG_LIST_FILE, SegIssue, SegRow, merge_rows, read_seg_list
from gesture.library.source_guard import refuse_inside_source_tree

WORK_DIR = ".import"  # inside OUT while an import is under way
PROGRESS_FILE = "progress.jsonl"


@dataclass
class SegPlan:
    """Which BVH file becomes which entry, and what the sheet and the folder left over."""

    rows: dict[str, SegRow]  # label -> row
    clips: dict[str, list[tuple[int, Path]]]  # label -> (clip number, BVH file)
    issues: list[SegIssue]  # sheet rows that cannot be used
    unmatched_files: list[Path]  # BVH files no label claims
    labels_without_files: list[str]

    @property
    def num_clips(self) -> int:
        return sum(len(v) for v in self.clips.values())

    def jobs(self) -> list[tuple[str, str, Path]]:
        """(label, entry name, file) per clip, in sheet order."""
        return [(label, f"{safe_stem(label)}-{k}", path)
                for label, clips in self.clips.items() for k, path in clips]  # fmt: skip


def _seg_root(seg_dir: Path) -> Path:
    for candidate in (seg_dir, seg_dir / "SeG_dataset"):
        if (candidate / SEG_LIST_FILE).is_file():
            return candidate
    raise LibraryError(f"{seg_dir} is not a SeG dataset directory: it has no {SEG_LIST_FILE} "
                       "(expected SeG_dataset/SeG_list.xlsx and SeG_dataset/bvh/)")  # fmt: skip


def plan_seg_import(seg_dir: str | Path) -> SegPlan:
    """Read SeG_list.xlsx and match the files of bvh/ to its labels."""
    root = _seg_root(Path(seg_dir))
    rows_list, issues = read_seg_list(root / SEG_LIST_FILE)
    rows = merge_rows(rows_list)
    bvh_dir = root / "bvh"
    if not bvh_dir.is_dir():
        raise LibraryError(f"{root} has no bvh/ directory next to {SEG_LIST_FILE}")
    files = [p for p in bvh_dir.iterdir() if p.suffix.lower() == ".bvh" and p.is_file()]
    match: ClipMatch = match_clips(list(rows), files)
    issues += [SegIssue(label, "another label has the same letters and digits")
               for label in match.key_clashes]  # fmt: skip
    if not match.clips:
        raise LibraryError(f"no BVH file in {bvh_dir} matches a label of {SEG_LIST_FILE}")
    return SegPlan(rows, match.clips, issues, match.unmatched_files, match.labels_without_files)


# ----------------------------------------------------------------------------- one clip


@dataclass(frozen=True)
class ClipCheck:
    """How an import checks a clip: a rollout with `controller` (None: no rollout)."""

    controller: str | None = "policy"


class _WorkerTools:
    """What every clip of a worker process uses, loaded once per process (MuJoCo models)."""

    def __init__(self) -> None:
        from control.clearance import SelfCollisionChecker
        from gesture.library.phases import HandKinematics
        from gesture.library.robot_ready import RobotReady

        self.ready = RobotReady()
        self.checker = SelfCollisionChecker()
        self.kinematics = HandKinematics()


_TOOLS: _WorkerTools | None = None


def _process_clip(path: Path, out_npz: Path, check: ClipCheck) -> dict:
    """Retarget, make robot-ready, detect phases, execute; the motion goes to `out_npz`."""
    global _TOOLS
    from gesture.library.phases import detect_phases
    from gesture.library.user_clips import motion_from_bvh
    from gesture.library.validation import ValidationOptions, validate_entry

    motion, _ = motion_from_bvh(path)
    _TOOLS = _TOOLS or _WorkerTools()
    motion, ready = _TOOLS.ready(motion)
    phases = detect_phases(motion, _TOOLS.kinematics)
    record = {"phases": phases.to_dict(), "limited_joints": list(ready.limited_joints),
              "clearance_change_rad": ready.max_clearance_change_rad}  # fmt: skip
    if check.controller is not None:
        entry = GestureEntry(out_npz.stem, "CHECK", motion, phases)
        report = validate_entry(entry, ValidationOptions(controller=check.controller),
                                _TOOLS.checker)  # fmt: skip
        record.update(executable=not report.fell, check=report.summary())
    tmp = out_npz.with_name(out_npz.stem + ".tmp.npz")
    motion.save(tmp)
    os.replace(tmp, out_npz)
    return record


def _clip_job(job: tuple[str, str, str, str, ClipCheck]) -> dict:
    """Worker: one clip's progress record; its failure comes back as a reason, never raised."""
    label, name, path, work, check = job
    record = {"label": label, "name": name, "file": path}
    try:
        record.update(_process_clip(Path(path), Path(work) / f"{name}.npz", check), ok=True)
    except UserError as exc:
        record.update(ok=False, reason=str(exc))
    except Exception as exc:
        record.update(ok=False, reason=f"{type(exc).__name__}: {exc}")
    return record


# ----------------------------------------------------------------------------- the import


@dataclass
class SegImport:
    """What an import wrote and what it left out (with reasons)."""

    library: GestureLibrary | None  # None: nothing could be imported
    plan: SegPlan
    failed: list[SegIssue] = field(default_factory=list)  # clips that could not be retargeted
    resumed: int = 0  # clips taken from an interrupted run

    @property
    def marked(self) -> list[str]:
        return [] if self.library is None else [
            e.name for e in self.library if e.executable is False]  # fmt: skip


def check_import_target(out: str | Path) -> None:
    """An import writes a new directory outside the source tree, or resumes an unfinished one."""
    out = Path(out)
    refuse_inside_source_tree(out, "an imported SeG library")
    if (out / METADATA_FILE).exists() and not (out / WORK_DIR).is_dir():
        raise LibraryError(f"{out} already holds a gesture library; choose a new directory")


def _finished(work: Path) -> dict[str, dict]:
    """The records of an interrupted run whose clips were written: file -> record."""
    done: dict[str, dict] = {}
    progress = work / PROGRESS_FILE
    if not progress.is_file():
        return done
    for line in progress.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # a line cut by the interruption
            continue
        if not record.get("ok") or (work / f"{record['name']}.npz").is_file():
            done[record["file"]] = record
    return done


def _entry(record: dict, row: SegRow, work: Path) -> GestureEntry:
    return GestureEntry(
        name=record["name"], label=row.label, motion=G1Motion.load(work / f"{record['name']}.npz"),
        phases=PhaseMarks.from_dict(record["phases"], record["name"]), meaning=row.meaning,
        description=row.description, example=row.example, index=row.index, source=row.source,
        tags=("seg",), phases_from="auto", executable=record.get("executable"),
    )  # fmt: skip


def import_seg(seg_dir: str | Path, out: str | Path, workers: int | None = None,
               check: ClipCheck = ClipCheck(),
               progress: Callable[[int, int, str], None] | None = None,
               plan: SegPlan | None = None) -> SegImport:  # fmt: skip
    """Import a user's SeG dataset into the library directory `out` (never in the repo)."""
    out = Path(out)
    check_import_target(out)
    plan = plan or plan_seg_import(seg_dir)
    work = out / WORK_DIR
    work.mkdir(parents=True, exist_ok=True)
    records = _finished(work)
    resumed = len(records)
    todo = [(label, name, str(path), str(work), check)
            for label, name, path in plan.jobs() if str(path) not in records]  # fmt: skip
    total = plan.num_clips
    with (work / PROGRESS_FILE).open("a", encoding="utf-8") as log:

        def collect(record: dict) -> None:
            records[record["file"]] = record
            log.write(json.dumps(record, ensure_ascii=False) + "\n")
            log.flush()
            if progress is not None:
                progress(len(records), total, Path(record["file"]).name)

        workers = workers or min(2, os.cpu_count() or 1)
        if workers <= 1 or len(todo) <= 1:
            for job in todo:
                collect(_clip_job(job))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for record in pool.map(_clip_job, todo, chunksize=1):
                    collect(record)
    result = SegImport(None, plan, resumed=resumed)
    library = GestureLibrary()
    for label, name, path in plan.jobs():
        record = records[str(path)]
        if record["ok"]:
            library.add(_entry(record, plan.rows[label], work))
        else:
            result.failed.append(SegIssue(str(path), record["reason"]))
    if library.entries:
        library.save(out)
        shutil.rmtree(work)
        result.library = library
    return result
