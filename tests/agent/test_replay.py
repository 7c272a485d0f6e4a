import subprocess
import sys

import numpy as np
import pytest

from agent.media import read_recording, replay_to_recording
from control.joints import G1_JOINTS
from control.motion.keyframes import demo_wave


@pytest.fixture(scope="module")
def two_second_recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "replay.rrd"
    motion = demo_wave().slice(0, 101)  # 2 s at 50 fps
    result = replay_to_recording(motion, out)
    return out, result


@pytest.mark.slow
def test_replay_writes_a_loadable_recording(two_second_recording):
    out, result = two_second_recording
    assert not result.fell
    rec = read_recording(out)
    paths = set(rec.entity_paths)
    for body in ("pelvis", "torso_link", "right_wrist_yaw_link"):
        assert f"/world/robot/{body}" in paths
        assert f"/world/reference/{body}" in paths
    for j in G1_JOINTS:
        assert f"/joints/{j}/reference" in paths and f"/joints/{j}/sim" in paths
    meshes = [p for p in paths if p.startswith("/world/robot/") and "/geom_" in p]
    assert len(meshes) >= 30  # the real G1 visual meshes
    start, end = rec.time_span()
    assert start == pytest.approx(0.0) and end == pytest.approx(2.0)


@pytest.mark.slow  # seconds: the full suite runs it
def test_recorded_meshes_move_with_the_robot(two_second_recording):
    out, _ = two_second_recording
    rec = read_recording(out, entity_filter="world/robot/right_wrist_yaw_link")
    times, pos, _ = rec.transforms("world/robot/right_wrist_yaw_link")
    assert len(times) == 101
    assert np.linalg.norm(pos[-1] - pos[0]) > 0.2  # the waving hand travels


def test_recorded_joints_match_the_rollout(two_second_recording):
    out, result = two_second_recording
    rec = read_recording(out, entity_filter="joints/right_elbow")
    t, q = rec.scalars("joints/right_elbow/sim")
    assert np.allclose(q[1:], result.sim_joint_pos[:, G1_JOINTS.index("right_elbow")], atol=1e-6)


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "agent.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300)


@pytest.mark.slow
def test_malformed_motion_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, fps=50.0, joint_pos=np.zeros((10, 7)))
    run = _cli("replay", str(bad), "-o", str(tmp_path / "x.rrd"))
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.npz" in lines[0]
    assert "Traceback" not in run.stderr


@pytest.mark.slow
def test_unknown_controller_is_exit_2(tmp_path):
    run = _cli("replay", "-o", str(tmp_path / "x.rrd"), "--controller", "magic")
    assert run.returncode == 2
    assert "unknown controller" in run.stderr
