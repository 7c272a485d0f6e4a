"""The gesture library: the built-in G1 library, the on-disk format, phases, and the SeG importer.

The SeG data itself may never be used here (licence): the SeG directory is a fake one written by
the tests, an xlsx in the real column layout and BVH files in SeG naming with known motions.
"""

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from control.clearance import SelfCollisionChecker
from control.joints import JOINT_INDEX, home_pose
from control.motion import Keyframe, animate
from gesture.library import (
    BUILTIN_VALIDATION,
    METADATA_FILE,
    GestureEntry,
    GestureLibrary,
    LibraryError,
    ValidationOptions,
    add_clip,
    authoring,
    detect_phases,
    import_seg,
    load_library,
    normalize_label,
    plan_seg_import,
    read_seg_list,
    source_tree,
    validate_entry,
)

# ----------------------------------------------------------------------------- built-in library


@pytest.fixture(scope="module")
def builtin():
    return load_library()


def test_builtin_library_has_every_required_label(builtin):
    assert len(builtin) >= 40
    assert set(authoring.REQUIRED_LABELS) <= set(builtin.labels)
    home = home_pose()
    for e in builtin:
        assert e.meaning and e.description and e.example and e.tags, e.name
        assert e.phases_from == "authored"
        assert 1.2 <= e.duration <= 4.0, e.name
        assert e.motion.fps == 50.0
        assert np.abs(e.motion.joint_pos[0] - home).max() < 1e-9, e.name
        assert np.abs(e.motion.joint_pos[-1] - home).max() < 1e-9, e.name
        assert not e.phases.problems(e.duration), e.name


@pytest.mark.slow
def test_builtin_clips_respect_limits_and_never_touch_themselves(builtin):
    checker = SelfCollisionChecker()
    options = replace(BUILTIN_VALIDATION, simulate=False)
    assert options.require_home and options.duration_range == (1.2, 4.0)
    reports = [validate_entry(e, options, checker) for e in builtin]
    bad = {r.name: r.summary() for r in reports if not r.ok}
    assert not bad


@pytest.mark.slow
@pytest.mark.parametrize("label", ["ARMS RAISE V-SHAPE", "ARMS EXPLODE"])
def test_brisk_builtin_gestures_stay_up_with_the_baseline(builtin, label):
    report = validate_entry(builtin.get(label), ValidationOptions(simulate=True))
    assert report.fell is False, report.summary()


def test_shipped_clips_match_the_keyframe_data(builtin):
    # Gestures written in joint angles alone (no hand targets to solve) rebuild in milliseconds.
    data = authoring.load_gesture_data()
    joint_space = [g["label"] for g in data["gestures"] if '"ik"' not in json.dumps(g["poses"])]
    assert "HAND WAVE" in joint_space and len(joint_space) >= 10
    for label in joint_space:
        fresh = authoring.spec(label).entry()
        shipped = builtin.get(label)
        # allclose: float round-off differs in the last bits between machines and numpy builds
        assert np.allclose(fresh.motion.joint_pos, shipped.motion.joint_pos, atol=1e-9), label
        assert fresh.phases == shipped.phases, label
        assert fresh.metadata() | {"index": ""} == shipped.metadata() | {"index": ""}, label


def test_keyframe_data_errors_name_the_gesture_and_pose():
    builder = authoring.PoseBuilder()
    with pytest.raises(authoring.GestureDataError, match=r"WAVE, pose 'b': no pose named 'a'"):
        builder.pose(["a"], {}, "WAVE, pose 'b'")
    with pytest.raises(authoring.GestureDataError, match=r"unknown pose kind 'leg'"):
        builder.pose({"leg": {}}, {}, "WAVE")
    assert builder.pose([{"waist": {"pitch": 0.1}}, "home"], {}, "WAVE")["waist_pitch"] == 0.1


def test_lookup_by_label_name_and_source_mark(builtin):
    assert builtin.get("hand wave [1]").name == "HAND_WAVE-1"
    assert builtin.get("HAND_WAVE-1").label == "HAND WAVE"
    assert "PALMS UP-HIGH" in builtin
    with pytest.raises(LibraryError, match="did you mean HAND WAVE"):
        builtin.get("HAND WAV")


def test_self_collision_checker_sees_the_rubber_hand():
    import mujoco

    from control.robot import load_model, robot_contacts

    q = np.zeros(36)
    q[2], q[3] = 0.78, 1.0
    q[7:] = home_pose()
    checker = SelfCollisionChecker()
    assert checker.contacts(q) == []
    # Right fingertips pushed into the chest: the rubber hand itself collides.
    pose = {"right_shoulder_pitch": -0.48, "right_shoulder_roll": -1.46,
            "right_shoulder_yaw": 1.25, "right_elbow": -0.83, "right_wrist_roll": 0.89,
            "right_wrist_pitch": -0.47, "right_wrist_yaw": 0.39}  # fmt: skip
    for name, value in pose.items():
        q[7 + JOINT_INDEX[name]] = value
    assert {"torso_link", "right_wrist_yaw_link"} <= {b for c in checker.contacts(q) for b in c[:2]}
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_collision(model, data)
    assert {"torso_link", "right_wrist_yaw_link"} <= {b for c in robot_contacts(model, data)
                                                       for b in c[:2]}


# ----------------------------------------------------------------------------- format and phases


def _raise_motion(rise=0.3, up=1.0, hold=1.6, down=2.3, end=2.6):
    lifted = {"right_shoulder_pitch": -1.2, "right_elbow": 0.3}
    return animate([Keyframe(0.0), Keyframe(rise), Keyframe(up, lifted), Keyframe(hold, lifted),
                    Keyframe(down), Keyframe(end)])  # fmt: skip


def test_detect_phases_finds_rest_stroke_and_retraction():
    p = detect_phases(_raise_motion())
    assert p.prep_start == pytest.approx(0.3, abs=0.1)
    assert p.stroke_start == pytest.approx(1.0, abs=0.15)
    assert p.stroke_start <= p.stroke_peak <= p.stroke_end
    assert p.stroke_end == pytest.approx(1.6, abs=0.15)
    assert p.retract_end == pytest.approx(2.3, abs=0.1)


def test_save_load_roundtrip_and_phase_override(tmp_path):
    motion = _raise_motion()
    entry = GestureEntry("ARM_UP-1", "ARM UP", motion, detect_phases(motion), meaning="up",
                         description="raise", example="Up we go.", tags=("test",))  # fmt: skip
    GestureLibrary([entry]).save(tmp_path / "lib")
    meta = tmp_path / "lib" / METADATA_FILE
    row = json.loads(meta.read_text())
    assert row["clip"] == "clips/ARM_UP-1.npz" and row["meaning"] == "up"

    row["phases"] = {"prep_start": 0.2, "stroke_start": 0.9, "stroke_peak": 1.1,
                     "stroke_end": 1.5, "retract_end": 2.4}  # fmt: skip
    row["phases_from"] = "manual"
    meta.write_text(json.dumps(row) + "\n")
    loaded = GestureLibrary.load(tmp_path / "lib").get("ARM UP")
    assert loaded.phases.stroke_peak == 1.1 and loaded.phases_from == "manual"
    assert np.allclose(loaded.motion.joint_pos, motion.joint_pos)

    del row["phases"]  # no marks in the metadata: detected on load
    meta.write_text(json.dumps(row) + "\n")
    auto = GestureLibrary.load(tmp_path / "lib").get("ARM UP")
    assert auto.phases_from == "auto" and auto.phases == entry.phases

    row["phases"] = {"prep_start": 1.0, "stroke_start": 0.5, "stroke_peak": 1.1,
                     "stroke_end": 1.5, "retract_end": 2.4}  # fmt: skip
    meta.write_text(json.dumps(row) + "\n")
    with pytest.raises(LibraryError, match=r"gestures.jsonl:1: phase marks must not decrease"):
        GestureLibrary.load(tmp_path / "lib")
    del row["phases"]
    meta.write_text(json.dumps(row) + "\n{not json\n")
    with pytest.raises(LibraryError, match=r"gestures.jsonl:2: not valid JSON"):
        GestureLibrary.load(tmp_path / "lib")


def test_add_npz_clip_creates_a_library(tmp_path):
    clip = _raise_motion().save(tmp_path / "raise.npz")
    entry = add_clip(tmp_path / "mine", clip, "arm up [2]", "look up there", tags=["a", " b"])
    assert entry.name == "ARM_UP-1" and entry.label == "ARM UP"
    second = add_clip(tmp_path / "mine", clip, "ARM UP", "again")
    assert second.name == "ARM_UP-2"
    lib = GestureLibrary.load(tmp_path / "mine")
    assert [e.meaning for e in lib.lookup("ARM UP")] == ["look up there", "again"]
    assert lib.get("ARM_UP-1").tags == ("a", "b")
    with pytest.raises(LibraryError, match="must be a .bvh or a G1Motion .npz"):
        add_clip(tmp_path / "mine", tmp_path / "mine" / METADATA_FILE, "X", "y")


def test_nothing_is_written_into_the_source_tree(tmp_path):
    tree = source_tree()
    if tree is None:
        pytest.skip("installed package, no source tree")
    clip = _raise_motion().save(tmp_path / "raise.npz")
    with pytest.raises(LibraryError, match="inside the g1talk source tree"):
        add_clip(tree / "gesture" / "data" / "my_lib", clip, "ARM UP", "up")
    with pytest.raises(LibraryError, match="inside the g1talk source tree"):
        import_seg(tmp_path, tree / "seg_library")
    assert not (tree / "gesture" / "data" / "my_lib").exists()


def test_normalize_label():
    assert normalize_label("  hand   wave [1] ") == "HAND WAVE"
    assert normalize_label("PALMS UP-HIGH [12]") == "PALMS UP-HIGH"


# ----------------------------------------------------------------------------- fake SeG dataset

SEG_HEADER = ["Semantics-Aware Index", "Copyright Source", "Label", "Description",
              "Contextual Meaning", "Example"]  # fmt: skip


def _bvh_text(right_raise_deg: np.ndarray, left_open_deg: np.ndarray, fps: float = 60.0) -> str:
    """A SeG-named skeleton (no fingers), Y-up, cm; zero pose is the T-pose, palms down.

    Each arm hangs 10 degrees out from the body (rotation about the forward axis z); the right
    arm swings forward by right_raise_deg (about its own y axis, applied first), the left arm
    out sideways by left_open_deg.
    """

    def joint(name, offset, body, indent):
        pad = "  " * indent
        return (f"{pad}JOINT {name}\n{pad}{{\n{pad}  OFFSET {offset}\n"
                f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation\n{body}{pad}}}\n")  # fmt: skip

    def end(offset, indent):
        pad = "  " * indent
        return f"{pad}End Site\n{pad}{{\n{pad}  OFFSET {offset}\n{pad}}}\n"

    def arm(side, s):
        wrist = joint(f"{side}Wrist", f"{25 * s} 0 0", end(f"{9 * s} 0 0", 6), 5)
        elbow = joint(f"{side}Elbow", f"{28 * s} 0 0", wrist, 4)
        shoulder = joint(f"{side}Shoulder", f"{15 * s} 0 0", elbow, 3)
        return joint(f"{side}Collar", f"{3 * s} 17 0", shoulder, 2)

    def leg(side, s):
        toe = joint(f"{side}Toe", "0 -7 12", end("0 0 5", 4), 3)
        ankle = joint(f"{side}Ankle", "0 -40 0", toe, 2)
        knee = joint(f"{side}Knee", "0 -42 0", ankle, 1)
        return joint(f"{side}Hip", f"{9 * s} -5 0", knee, 0)

    head = joint("Head", "0 10 0", end("0 15 0", 4), 3)
    neck = joint("Neck", "0 20 0", head, 2)
    chest2 = joint("Chest2", "0 15 0", neck + arm("Left", 1) + arm("Right", -1), 1)
    chest = joint("Chest", "0 10 0", chest2, 0)
    text = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n"
            "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
            + chest + leg("Left", 1) + leg("Right", -1) + "}\n")  # fmt: skip
    rows = []
    for up, out in zip(right_raise_deg, left_open_deg):
        values = [0, 90, 0, 0, 0, 0] + [0] * 12  # root, Chest, Chest2, Neck, Head
        values += [0, 0, 0, -80 + out, 0, 0, 0, 0, 0, 0, 0, 0]  # left collar..wrist
        values += [0, 0, 0, 80, 0, up, 0, 0, 0, 0, 0, 0]  # right collar..wrist
        values += [0] * 24  # legs
        rows.append(" ".join(f"{v:.3f}" for v in values))
    return (text + f"MOTION\nFrames: {len(rows)}\nFrame Time: {1 / fps:.6f}\n"
            + "\n".join(rows) + "\n")  # fmt: skip


def _profile(seconds, moves, fps=60.0):
    """Minimum-jerk angle profile: moves = [(start s, end s, degrees added)]."""
    t = np.arange(round(seconds * fps) + 1) / fps
    out = np.zeros_like(t)
    for a, b, deg in moves:
        s = np.clip((t - a) / (b - a), 0, 1)
        out += deg * s**3 * (10 - 15 * s + 6 * s * s)
    return out


def _write_seg(root, rows, files):
    """SeG_dataset/ with SeG_list.xlsx (two note rows, the header, rows) and bvh/ files."""
    import openpyxl

    seg = root / "SeG_dataset"
    (seg / "bvh").mkdir(parents=True)
    book = openpyxl.Workbook()
    sheet = book.active
    sheet.title = "sg_list"
    sheet.append(["Semantic Gesture list (fake, written by the g1talk tests)"])
    sheet.append(["Labels carry a [n] source mark."])
    sheet.append(SEG_HEADER)
    for row in rows:
        sheet.append(row)
    book.save(seg / "SeG_list.xlsx")
    for name, text in files.items():
        (seg / "bvh" / name).write_text(text)
    return seg


RAISE = _profile(3.0, [(0.5, 1.0, 80.0), (2.0, 2.5, -80.0)])  # raise, hold 1 s, lower
STILL = np.zeros_like(RAISE)
OPEN = _profile(3.0, [(0.6, 1.2, 60.0), (1.8, 2.4, -60.0)])
ROWS = [
    ["SA-001", "MOCCA", "ARM RAISE FORWARD [1]", "The right arm rises to the front.",
     "attention, look", "Look at this."],
    ["SA-002", "Other", "ARM OPEN SIDE [2]", "The left arm opens sideways.", "wide, open",
     "It is wide open."],
]  # fmt: skip


@pytest.fixture(scope="module")
def seg_import(tmp_path_factory):
    root = tmp_path_factory.mktemp("seg")
    seg = _write_seg(root, ROWS, {
        "ARM_RAISE_FORWARD-1.bvh": _bvh_text(RAISE, STILL),
        "ARM_OPEN_SIDE-1.bvh": _bvh_text(STILL, OPEN),
        "README.txt.bvh.bak": "not a clip",
    })  # fmt: skip
    return import_seg(seg, root / "library", workers=2), root / "library"


@pytest.mark.slow
def test_fake_seg_imports_with_labels_meanings_and_phases(seg_import):
    result, out = seg_import
    lib = GestureLibrary.load(out)
    assert lib.labels == ["ARM RAISE FORWARD", "ARM OPEN SIDE"]
    raise_ = lib.get("ARM RAISE FORWARD")
    assert raise_.name == "ARM_RAISE_FORWARD-1"
    assert (raise_.meaning, raise_.index, raise_.source) == ("attention, look", "SA-001", "MOCCA")
    assert raise_.example == "Look at this." and raise_.phases_from == "auto"
    assert lib.get("ARM OPEN SIDE").meaning == "wide, open"
    p = raise_.phases
    assert p.prep_start == pytest.approx(0.5, abs=0.15)
    assert p.stroke_start == pytest.approx(1.0, abs=0.15)
    assert p.stroke_start <= p.stroke_peak <= p.stroke_end
    assert p.stroke_end == pytest.approx(2.0, abs=0.15)
    assert p.retract_end == pytest.approx(2.5, abs=0.15)
    q = lib.get("ARM OPEN SIDE").phases
    assert q.stroke_start == pytest.approx(1.2, abs=0.15) and q.stroke_end == pytest.approx(
        1.8, abs=0.15)  # fmt: skip
    assert not result.failed and not result.warnings


def test_imported_library_validates(seg_import):
    lib = GestureLibrary.load(seg_import[1])
    report = lib.validate(ValidationOptions(simulate=False))
    assert report.ok, [r.summary() for r in report.entries]
    assert report.metrics()["entries"] == 2


@pytest.mark.slow
def test_seg_rows_and_files_give_clear_errors(tmp_path):
    bad_row = [*ROWS, ["SA-003", "MOCCA", "", "no label", "meaning", "x"]]
    seg = _write_seg(tmp_path / "a", bad_row, {})
    with pytest.raises(LibraryError, match=r"sheet sg_list, row 6: the Label cell is empty"):
        read_seg_list(seg / "SeG_list.xlsx")

    no_meaning = [["SA-009", "MOCCA", "HAND WAVE [1]", "wave", "", "Hi."]]
    seg = _write_seg(tmp_path / "b", no_meaning, {})
    with pytest.raises(LibraryError, match=r"row 4 \(HAND WAVE\): the Contextual Meaning"):
        import_seg(seg, tmp_path / "out_b")

    seg = _write_seg(tmp_path / "c", ROWS[:1], {"ARM_RAISE_FORWARD-1.bvh": "HIERARCHY\nROOT"})
    with pytest.raises(LibraryError, match=r"ARM_RAISE_FORWARD-1.bvh: cannot be retargeted"):
        import_seg(seg, tmp_path / "out_c", workers=1)
    assert not (tmp_path / "out_c" / METADATA_FILE).exists()

    seg = _write_seg(
        tmp_path / "d",
        ROWS[:1],
        {"ARM_RAISE_FORWARD-1.bvh": _bvh_text(RAISE, STILL), "WAVE-1.bvh": _bvh_text(RAISE, STILL)},
    )
    (seg / "bvh" / "WAVE-1.bvh").write_text("")  # a clip nobody listed: skipped with a warning
    result = import_seg(seg, tmp_path / "out_d", workers=1)
    assert any("WAVE-1.bvh: no row of SeG_list.xlsx" in w for w in result.warnings)

    with pytest.raises(LibraryError, match="is not a SeG dataset directory"):
        import_seg(tmp_path / "nowhere", tmp_path / "out_e")


@pytest.mark.slow
def test_cli_reports_a_bad_row_in_one_line(tmp_path):
    bad_row = [["SA-001", "MOCCA", None, "no label", "meaning", "x"]]
    seg = _write_seg(tmp_path, bad_row, {})
    run = subprocess.run([sys.executable, "-m", "agent.cli", "library", "import-seg", str(seg),
                          "-o", str(tmp_path / "out")], capture_output=True, text=True, check=False,
                         timeout=120)  # fmt: skip
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0
    assert "row 4: the Label cell is empty" in run.stderr


def test_rows_differing_only_in_source_mark_share_their_clips(tmp_path):
    rows = [["SA-010", "MOCCA", "HAND WAVE [1]", "wave", "greeting", "Hi."],
            ["SA-011", "Other", "hand wave [2]", "", "farewell", "Bye."]]  # fmt: skip
    seg = _write_seg(tmp_path, rows, {"HAND_WAVE-1.bvh": "", "HAND_WAVE-2.bvh": ""})
    plan = plan_seg_import(seg)
    assert list(plan.rows) == ["HAND WAVE"]
    row = plan.rows["HAND WAVE"]
    assert (row.meaning, row.source, row.index) == (
        "greeting / farewell",
        "MOCCA / Other",
        "SA-010",
    )
    assert [p.name for p in plan.clips["HAND WAVE"]] == ["HAND_WAVE-1.bvh", "HAND_WAVE-2.bvh"]
