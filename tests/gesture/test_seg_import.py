"""Importing SeG: names matched by letters and digits, bad rows and files reported, robot-ready
clips, marks the retrieval respects, a resumable import and the command's summary and exit codes.

The SeG data itself may never be used here (licence): tests/seg_fixtures.py writes a fake one.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from seg_fixtures import NAMING_ROWS, OPEN, RAISE, ROWS, STILL, bvh_text, naming_files, write_seg

from control.robot import joint_limits
from gesture.library import (
    METADATA_FILE,
    ClipCheck,
    GestureLibrary,
    LibraryError,
    ValidationOptions,
    import_seg,
    match_clips,
    match_key,
    plan_seg_import,
    read_seg_list,
    safe_stem,
    soft_limit,
)
from gesture.library.seg_import import WORK_DIR

LABELS = ["EYE 'TELESCOPE'", "THUMB, FOREFINGER AND LITTLE-FINGER RAISE", "PALMS UP-HIGH",
          "ARMS WELCOME", "FINGERS 'FIVE'", "HAND WAVE"]  # fmt: skip


# ----------------------------------------------------------------------------- names


def test_keys_and_safe_stems():
    assert match_key("PALMS_UP_HIGH") == match_key("PALMS UP-HIGH") == "palmsuphigh"
    assert match_key("EYE_'TELESCOPE'") == match_key("EYE 'TELESCOPE'")
    assert safe_stem("EYE 'TELESCOPE'") == "EYE_TELESCOPE"
    assert safe_stem("THUMB, FOREFINGER AND LITTLE-FINGER RAISE") == (
        "THUMB_FOREFINGER_AND_LITTLE_FINGER_RAISE")  # fmt: skip
    assert safe_stem("''") == "GESTURE"


def test_files_match_labels_in_every_spelling():
    files = [Path(name) for name in naming_files()]
    m = match_clips([*LABELS, "ARMS CROSS"], files)
    named = {label: [(k, p.name) for k, p in clips] for label, clips in m.clips.items()}
    assert named["THUMB, FOREFINGER AND LITTLE-FINGER RAISE"] == [
        (1, "THUMB,_FOREFINGER_AND_LITTLE-FINGER_RAISE-1.bvh"),
        (2, "THUMB_FOREFINGER_AND_LITTLE_FINGER_RAISE-2.bvh")]  # fmt: skip
    assert named["PALMS UP-HIGH"] == [(1, "PALMS_UP_HIGH-1.bvh"), (2, "PALMS_UP_HIGH-2.bvh")]
    assert named["ARMS WELCOME"] == [(1, "ARMS_WELCOME.bvh")]  # no -<k>: numbered 1
    assert named["FINGERS 'FIVE'"] == [(1, "FINGERS_FIVE-1.bvh")]  # quotes dropped in the file
    assert named["EYE 'TELESCOPE'"] == [(1, "EYE_'TELESCOPE'-1.bvh")]
    assert [p.name for p in m.unmatched_files] == ["MYSTERY_MOVE-1.bvh"]
    assert m.labels_without_files == ["ARMS CROSS"]


def test_a_repeated_or_missing_number_takes_the_next_free_one():
    files = [Path("HAND_WAVE-1.bvh"), Path("HAND-WAVE-1.bvh"), Path("HAND_WAVE.bvh")]
    m = match_clips(["HAND WAVE"], files)
    assert [k for k, _ in m.clips["HAND WAVE"]] == [1, 2, 3]


def test_bad_rows_are_reported_not_raised(tmp_path):
    seg = write_seg(tmp_path, [*NAMING_ROWS, ["SA-110", "MOCCA", "NO MEANING", "x", "", "y"]], {})
    rows, issues = read_seg_list(seg / "SeG_list.xlsx")
    assert [r.label for r in rows][:3] == LABELS[:3]  # as written, minus the [n] mark
    assert [(i.where, i.reason) for i in issues] == [
        ("SeG_list.xlsx row 12", "the Label cell is empty"),
        ("SeG_list.xlsx row 13 (NO MEANING)", "the Contextual Meaning cell is empty")]  # fmt: skip


def test_a_folder_that_is_not_seg_is_one_clear_error(tmp_path):
    with pytest.raises(LibraryError, match="is not a SeG dataset directory"):
        plan_seg_import(tmp_path)
    seg = write_seg(tmp_path / "x", NAMING_ROWS, {"UNRELATED-1.bvh": ""})
    with pytest.raises(LibraryError, match="no BVH file .* matches a label"):
        plan_seg_import(seg)


# ----------------------------------------------------------------------------- robot-ready


def test_soft_limit_stays_inside_and_adds_no_kink():
    lo, hi, knee = np.array([-1.0]), np.array([1.0]), np.array([0.3])
    t = np.linspace(0, 1, 501)[:, None]
    q = 2.0 * np.sin(2 * np.pi * t)  # twice past both bounds
    out = soft_limit(q, lo, hi, knee)
    assert out.max() < 1.0 and out.min() > -1.0
    middle = np.abs(q) < 0.7
    assert np.array_equal(out[middle], q[middle])
    # The slope stays continuous: a hard clip turns the crossing into a velocity step, the
    # soft limit into a bend whose largest second difference is a small fraction of that step.
    hard = np.clip(q, -1.0, 1.0)
    bend, step = (np.abs(np.diff(x, 2, axis=0)).max() for x in (out, hard))
    assert bend < step / 5


# ----------------------------------------------------------------------------- the import


@pytest.fixture(scope="module")
def naming_import(tmp_path_factory):
    root = tmp_path_factory.mktemp("seg")
    seg = write_seg(root, NAMING_ROWS, naming_files())
    return import_seg(seg, root / "library", workers=2, check=ClipCheck("policy")), root / "library"


@pytest.mark.slow
def test_every_parsing_clip_is_imported_with_its_exact_label(naming_import):
    result, out = naming_import
    lib = GestureLibrary.load(out)
    assert sorted(e.name for e in lib) == sorted([
        "EYE_TELESCOPE-1", "THUMB_FOREFINGER_AND_LITTLE_FINGER_RAISE-1",
        "THUMB_FOREFINGER_AND_LITTLE_FINGER_RAISE-2", "PALMS_UP_HIGH-1", "PALMS_UP_HIGH-2",
        "ARMS_WELCOME-1", "FINGERS_FIVE-1", "HAND_WAVE-1"])  # fmt: skip
    assert sorted(lib.labels) == sorted(LABELS)
    wave = lib.get("HAND WAVE")
    assert wave.meaning == "greeting / farewell" and wave.source == "MOCCA / Other"
    assert [Path(f.where).name for f in result.failed] == ["HAND_WAVE-2.bvh"]
    assert [i.where for i in result.plan.issues] == ["SeG_list.xlsx row 12"]
    assert not (out / WORK_DIR).exists()
    assert all(e.executable is not None for e in lib)  # every clip was executed


@pytest.mark.slow
def test_imported_clips_are_robot_ready(naming_import):
    lib = GestureLibrary.load(naming_import[1])
    report = lib.validate(ValidationOptions(simulate=False))
    m = report.metrics()
    assert m["limit_violations"] == 0 and m["self_collision_frames"] == 0, [
        r.summary() for r in report.entries if not r.ok]  # fmt: skip
    # The far reach really was limited: it sits in the margin band, not at the raw IK bound.
    reach = lib.get("PALMS_UP_HIGH-1").motion.joint_pos
    lim = joint_limits()
    span = lim[:, 1] - lim[:, 0]
    assert (reach >= lim[:, 0] + 0.05 * span).all() and (reach <= lim[:, 1] - 0.05 * span).all()


@pytest.mark.slow
def test_an_interrupted_import_resumes(tmp_path):
    files = {"ARM_RAISE_FORWARD-1.bvh": bvh_text(RAISE, STILL),
             "ARM_OPEN_SIDE-1.bvh": bvh_text(STILL, OPEN),
             "ARM_OPEN_SIDE-2.bvh": bvh_text(STILL, OPEN * 0.5)}  # fmt: skip
    seg = write_seg(tmp_path, ROWS, files)
    out = tmp_path / "library"

    def stop_after_two(done, total, name):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        import_seg(seg, out, workers=1, check=ClipCheck(None), progress=stop_after_two)
    assert (out / WORK_DIR).is_dir() and not (out / METADATA_FILE).exists()
    result = import_seg(seg, out, workers=1, check=ClipCheck(None))
    assert result.resumed == 2 and len(result.library) == 3
    with pytest.raises(LibraryError, match="already holds a gesture library"):
        import_seg(seg, out, workers=1, check=ClipCheck(None))


@pytest.mark.slow
def test_cli_summarizes_and_exits_0_or_2(tmp_path):
    seg = write_seg(tmp_path / "a", NAMING_ROWS[5:8], {
        "HAND_WAVE-1.bvh": bvh_text(RAISE, STILL), "HAND_WAVE-2.bvh": "HIERARCHY\n"})  # fmt: skip
    cmd = [sys.executable, "-m", "agent.cli", "library", "import-seg"]
    run = subprocess.run([*cmd, str(seg), "-o", str(tmp_path / "out"), "--no-check", "--workers",
                          "1"], capture_output=True, text=True, timeout=300,
                         check=False)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "HAND_WAVE-2.bvh" in run.stderr and "no file:" in run.stderr  # ARMS CROSS
    assert "clips imported" in run.stderr
    broken = write_seg(tmp_path / "b", NAMING_ROWS[5:6], {"HAND_WAVE-1.bvh": "HIERARCHY\n"})
    run = subprocess.run([*cmd, str(broken), "-o", str(tmp_path / "out_b"), "--no-check"],
                         capture_output=True, text=True, timeout=300, check=False)  # fmt: skip
    assert run.returncode == 2
    assert "nothing of" in run.stderr.splitlines()[-1]


@pytest.mark.slow
def test_retrieval_never_picks_a_marked_clip():
    from dataclasses import replace

    from gesture.library import load_library
    from gesture.retrieval import GestureRetriever

    builtin = load_library()
    lib = GestureLibrary([replace(e, executable=False) if e.label == "HAND WAVE" else e
                          for e in builtin])  # fmt: skip
    retriever = GestureRetriever(lib)
    assert "HAND WAVE" not in retriever.labels and len(retriever.labels) == len(builtin.labels) - 1
    assert all(label != "HAND WAVE" for label, _ in retriever.rank("Hi! Let me wave to you."))
    with pytest.raises(Exception, match="is executable"):
        GestureRetriever(GestureLibrary([replace(e, executable=False) for e in builtin]))
