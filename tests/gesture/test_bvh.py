"""BVH reader, forward kinematics and writer, on files the tests write themselves."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from bvh_fixtures import arm_rotations, build, lafan_spec, seg_spec, standing_root, write_motion

from control.motion.rotations import (
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quat,
    quat_to_matrix,
)
from gesture.mocap import (
    BVHError,
    format_bvh,
    load_bvh,
    parse_bvh,
)

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


@pytest.fixture(scope="module")
def seg_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("bvh") / "seg.bvh"
    spec = seg_spec()
    rot = arm_rotations(spec, "l", elbow_deg=90.0, frames=4)
    return write_motion(path, spec, standing_root(4), rot, fps=60.0)


def test_euler_round_trip_every_order():
    rng = np.random.default_rng(1)
    for order in ORDERS:
        angles = rng.uniform(-1.4, 1.4, (200, 3))
        back = matrix_to_euler(euler_to_matrix(angles, order), order)
        np.testing.assert_allclose(back, angles, atol=1e-9)
    r = euler_to_matrix(rng.uniform(-3, 3, (100, 3)), "ZXY")
    np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-12)


def test_channel_order_is_intrinsic_in_file_order():
    text = ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Zrotation Yrotation\n"
            "End Site\n{\nOFFSET 1 0 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n"
            "30 40 50\n")  # fmt: skip
    bvh = parse_bvh(text)
    rot, _ = bvh.local_transforms()
    expected = euler_to_matrix(np.deg2rad([30.0, 40.0, 50.0]), "XZY")
    np.testing.assert_allclose(rot[0, 0], expected, atol=1e-12)


def test_seg_fixture_fk_in_world_frame(seg_file):
    bvh = load_bvh(seg_file)
    assert bvh.fps == pytest.approx(60.0)
    pose = bvh.fk()
    assert pose.up == "y" and pose.scale == pytest.approx(0.01)
    names = pose.names
    p = pose.positions[0]
    np.testing.assert_allclose(p[names.index("Head_End")], [0, 0, 1.70], atol=1e-6)
    np.testing.assert_allclose(p[names.index("RightWrist")], [0, -0.71, 1.41], atol=1e-6)
    # left arm hangs, elbow at 90 degrees: forearm points forward (+x)
    np.testing.assert_allclose(p[names.index("LeftElbow")], [0, 0.17, 1.12], atol=1e-6)
    np.testing.assert_allclose(p[names.index("LeftWrist")], [0.25, 0.17, 1.12], atol=1e-6)
    q = pose.quaternions()
    assert q.shape == (4, len(names), 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)


def test_lafan_fixture_six_channels_and_bone_frames(tmp_path):
    spec = lafan_spec()
    path = write_motion(tmp_path / "lafan.bvh", spec, standing_root(3), {})
    bvh = load_bvh(path)
    assert all(len(c) == 6 for c, end in zip(bvh.skeleton.channels, bvh.skeleton.is_end) if not end)
    # the zero pose is not a T-pose: the leg bone runs along the hips' local x
    leg = bvh.skeleton.offsets[bvh.skeleton.index("LeftLeg")]
    assert abs(leg[0]) > 40 and np.allclose(leg[1:], 0, atol=1e-6)
    pose = bvh.fk()
    names = pose.names
    tpose = build(spec).tpose
    # the file faces +X with y up: world = (file z, file x, file y), so canonical (x, y, z)
    # lands at world (-y, x, z); heights and distances are those of the T-pose
    for joint in ("Head_End", "LeftHand", "RightToe", "LeftForeArm"):
        c = tpose[names.index(joint)]
        np.testing.assert_allclose(pose.positions[1, names.index(joint)], [-c[1], c[0], c[2]],
                                   atol=1e-6)  # fmt: skip


def test_writer_round_trip(seg_file, tmp_path):
    bvh = load_bvh(seg_file)
    text = format_bvh(bvh.skeleton, bvh.values, bvh.frame_time)
    again = parse_bvh(text, "again")
    assert again.skeleton.names == bvh.skeleton.names
    assert again.skeleton.channels == bvh.skeleton.channels
    np.testing.assert_allclose(again.skeleton.offsets, bvh.skeleton.offsets, atol=1e-6)
    np.testing.assert_allclose(again.values, bvh.values, atol=1e-6)


def test_any_whitespace_and_line_endings(seg_file, tmp_path):
    text = seg_file.read_text()
    head, motion = text.split("MOTION\n")
    lines = motion.splitlines()
    padded = [lines[0], lines[1]] + ["  " + "   \t ".join(l.split()) + "   " for l in lines[2:]]
    weird = head.replace("\t", "  ").replace("\n", "\r\n") + "MOTION\r\n" + "\r\n".join(padded)
    weird += "\r\n\r\n"
    path = tmp_path / "weird.bvh"
    path.write_bytes(weird.encode())
    a, b = load_bvh(seg_file), load_bvh(path)
    np.testing.assert_allclose(a.values, b.values)
    assert a.skeleton.names == b.skeleton.names


def test_z_up_and_metre_files(tmp_path):
    spec = seg_spec()
    canonical = dict(spec.__dict__)
    canonical.update(file_from_canonical=np.eye(3), units=1.0)  # z up, x forward, metres
    from bvh_fixtures import SkeletonSpec

    zspec = SkeletonSpec(**canonical)
    rot = arm_rotations(zspec, "l", elbow_deg=90.0, frames=2)
    bvh = load_bvh(write_motion(tmp_path / "z.bvh", zspec, standing_root(2), rot))
    pose = bvh.fk()
    assert pose.up == "z" and pose.scale == 1.0
    np.testing.assert_allclose(pose.positions[0, pose.names.index("LeftWrist")],
                               [0.25, 0.17, 1.12], atol=1e-6)  # fmt: skip
    assert bvh.fk(units="cm").scale == 0.01


def _motion_lines(path):
    text = path.read_text()
    lines = text.splitlines()
    return lines, lines.index("MOTION")


def _malformed(seg_file, tmp_path):
    """(name, file text, expected message fragment, expected line) for each bad input."""
    lines, m = _motion_lines(seg_file)
    first_frame = m + 4  # 1-based line number of the first frame line
    out = []
    out.append(("truncated", "\n".join(lines[:-2]) + "\n", "truncated", None))
    short = list(lines)
    short[first_frame] = " ".join(short[first_frame].split()[:-1])
    out.append(("short line", "\n".join(short) + "\n", "values but the hierarchy declares",
                first_frame + 1))  # fmt: skip
    long = list(lines)
    long[first_frame] += " 1.0"
    out.append(("long line", "\n".join(long) + "\n", "values but the hierarchy declares",
                first_frame + 1))  # fmt: skip
    word = list(lines)
    parts = word[first_frame].split()
    parts[5] = "1.2.3"
    word[first_frame] = " ".join(parts)
    out.append(("non-number", "\n".join(word) + "\n", "'1.2.3' is not a number",
                first_frame + 1))  # fmt: skip
    for bad in ("nan", "inf"):
        v = list(lines)
        parts = v[first_frame].split()
        parts[7] = bad
        v[first_frame] = " ".join(parts)
        out.append((bad, "\n".join(v) + "\n", "not finite", first_frame + 1))
    out.append(("no motion", "\n".join(lines[:m]) + "\n", "no MOTION", None))
    frames = list(lines)
    frames[m + 1] = "Frames: many"
    out.append(("frames", "\n".join(frames) + "\n", "Frames: N", m + 2))
    ftime = list(lines)
    ftime[m + 2] = "Frame Time: 0"
    out.append(("frame time", "\n".join(ftime) + "\n", "Frame Time", m + 3))
    chan = list(lines)
    k = next(i for i, l in enumerate(chan) if "CHANNELS 3" in l)
    chan[k] = chan[k].replace("CHANNELS 3", "CHANNELS 4")
    out.append(("channel count", "\n".join(chan) + "\n", "declares 4 channels", None))
    off = list(lines)
    k = next(i for i, l in enumerate(off) if "OFFSET" in l and i > 3)
    off[k] = off[k].replace("OFFSET", "OFFSET x")
    out.append(("offset", "\n".join(off) + "\n", "must be a number", k + 1))
    out.append(("hierarchy cut", "\n".join(lines[:20]) + "\nMOTION\nFrames: 1\n"
                "Frame Time: 0.1\n0\n", "expected", None))  # fmt: skip
    return out


def test_malformed_inputs_name_file_and_line(seg_file, tmp_path):
    for name, text, fragment, line in _malformed(seg_file, tmp_path):
        path = tmp_path / f"{name.replace(' ', '_')}.bvh"
        path.write_text(text)
        with pytest.raises(BVHError) as info:
            load_bvh(path)
        message = str(info.value)
        assert fragment in message, (name, message)
        assert message.startswith(f"{path}:"), (name, message)
        if line is not None:
            assert message.startswith(f"{path}:{line}:"), (name, message)
    with pytest.raises(BVHError, match="not found"):
        load_bvh(tmp_path / "missing.bvh")


def _cli(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    """Run the g1talk CLI in-process, the way the console script does; (exit code, stderr)."""
    from agent.cli.main import main

    monkeypatch.setattr(sys, "argv", ["g1talk", *args])
    with pytest.raises(SystemExit) as info:
        main()
    return info.value.code, capsys.readouterr().err


@pytest.mark.slow
def test_cli_malformed_input_exit_code_2(seg_file, tmp_path, monkeypatch, capsys):
    for name, text, fragment, _ in _malformed(seg_file, tmp_path):
        path = tmp_path / f"cli_{name.replace(' ', '_')}.bvh"
        path.write_text(text)
        code, err = _cli(monkeypatch, capsys, "retarget", str(path), "-o", str(tmp_path / "o.npz"))
        assert code == 2, (name, err)
        lines = [l for l in err.splitlines() if l.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], err
        assert "Traceback" not in err


@pytest.mark.slow
def test_cli_subprocess_exit_code(seg_file, tmp_path):
    import subprocess

    bad = tmp_path / "bad.bvh"
    bad.write_text(seg_file.read_text().replace("Frame Time:", "Frame Tim:"))
    proc = subprocess.run(
        [sys.executable, "-m", "agent.cli", "retarget", str(bad), "-o", str(tmp_path / "o.npz")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error: ") and "bad.bvh:" in proc.stderr
