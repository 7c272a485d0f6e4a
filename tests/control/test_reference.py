"""The one reference stream: its derivatives, streaming, and the stepping loop over it."""

from __future__ import annotations

import numpy as np

from control.baseline import BaselineController
from control.motion import G1Motion
from control.reference import FUTURE_OFFSETS, ReferenceStream, joint_derivatives
from control.rollout import rollout
from control.sim import G1Sim
from control.stepper import Stepper
from control.tracker.clips import random_gesture


def test_stream_of_a_whole_motion_gives_the_training_banks_derivatives():
    m = random_gesture(7, seconds=2.0)
    vel, acc = joint_derivatives(m.joint_pos, m.dt)
    ref = ReferenceStream.of(m)
    assert len(ref) == m.num_frames
    for k in (0, 1, 2, 37, m.num_frames - 2, m.num_frames - 1):
        f = ref.frame(k)
        assert np.array_equal(f.joint_vel, vel[k]), k
        assert np.array_equal(f.joint_acc, acc[k]), k
        ahead = np.minimum(k + np.array(FUTURE_OFFSETS), m.num_frames - 1)
        assert np.array_equal(f.future_joint_pos, m.joint_pos[ahead])


def test_streamed_pieces_match_the_whole_away_from_the_ends():
    m = random_gesture(8, seconds=3.0)
    whole = ReferenceStream.of(m)
    streamed = ReferenceStream()
    streamed.append(m.slice(0, 40))
    streamed.append(m.slice(40, m.num_frames))
    for k in range(1, m.num_frames - 2):
        assert np.allclose(streamed.frame(k).joint_acc, whole.frame(k).joint_acc)
    # Trimming keeps what the differences of later frames need.
    streamed.trim(60)
    for k in range(60, m.num_frames - 2):
        assert np.array_equal(streamed.frame(k).joint_acc, whole.frame(k).joint_acc)


def test_root_offset_moves_the_reference_root():
    m = G1Motion.standing(1.0)
    ref = ReferenceStream.of(m)
    offset = np.array([0.0, 0.0, -0.01])
    assert np.allclose(ref.frame(5, offset).root_pos, m.root_pos[5] + offset)
    assert np.allclose(ref.qpos(5, offset)[:3], m.root_pos[5] + offset)


def test_stepper_runs_to_the_frame_asked_and_stops_when_told():
    sim = G1Sim()
    m = random_gesture(9, seconds=1.0)
    ref = ReferenceStream.of(m)
    sim.reset(m.joint_pos[0])
    stepper = Stepper(sim, BaselineController(sim), ref)
    stepper.anchor()
    seen = []
    assert stepper.run(20, after=lambda step: seen.append(step.k) is None) == 20
    assert seen == list(range(1, 21))
    assert stepper.run(40, before=lambda k: k < 30) == 29


def test_rollout_records_every_frame_of_a_clip():
    sim = G1Sim()
    m = random_gesture(10, seconds=1.0)
    r = rollout(m, sim, BaselineController(sim))
    assert not r.fell
    assert len(r.times) == m.num_frames - 1
    assert np.allclose(r.ref_joint_pos, m.joint_pos[1:])
    assert float(r.joint_rmse.mean()) < 0.05


def test_hold_repeats_the_last_frame_at_rest():
    m = random_gesture(9, seconds=1.0)
    ref = ReferenceStream.of(m)
    end = ref.end
    ref.hold(5)
    assert ref.end == end + 5
    for k in range(end - 1, end + 5):
        assert np.array_equal(ref.row(k), ref.row(end - 1))
    assert np.allclose(ref.frame(end + 2).joint_vel, 0.0)
    empty = ReferenceStream()
    empty.hold(3)
    assert empty.end == 0
