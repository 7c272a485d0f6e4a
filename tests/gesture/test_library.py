"""The gesture library: the built-in G1 library, the on-disk format, phases, user clips, marks.

The SeG importer has its own tests (test_seg_import.py).
"""

import json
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
