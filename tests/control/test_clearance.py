"""Self-contact of references, and the guard that keeps the hands clear of the body."""

import numpy as np
import pytest

from control.clearance import ClearanceConfig, HandClearance, self_contact
from control.joints import JOINT_INDEX, home_pose
from control.motion import G1Motion
from control.tracker.clips import random_gesture


@pytest.fixture(scope="module")
def hand_in_hip():
    """Held-out random gesture 100039 (4 s of it): the left wrist 33 mm into the hip at 3.2 s."""
    return random_gesture(100039, seconds=4.0, tempo=1.3)


@pytest.fixture(scope="module")
def guard():
    return HandClearance()


def _with_joints(motion: G1Motion, q: np.ndarray) -> G1Motion:
    return G1Motion(motion.fps, motion.root_pos, motion.root_quat, q)


@pytest.mark.slow
def test_self_contact_finds_a_hand_driven_into_the_hip(hand_in_hip):
    hit = self_contact(hand_in_hip)
    assert hit is not None and hit.depth > 0.02 and 3.0 < hit.time < 3.5
    assert set(hit.bodies) == {"left_hip_roll_link", "left_wrist_yaw_link"}
    assert self_contact(G1Motion.standing(1.0)) is None


@pytest.mark.slow
def test_clearance_rolls_the_shoulder_out_only_where_the_arm_is_too_close(hand_in_hip, guard):
    q = hand_in_hip.joint_pos
    cleared = guard.clear(q)
    assert self_contact(_with_joints(hand_in_hip, cleared), min_depth=0.0) is None
    changed = np.abs(cleared - q).max(axis=1) > 0
    assert 0 < changed.sum() < len(q) // 2
    # Only the shoulder rolls move, and outwards (+ on the left arm, - on the right).
    delta = cleared - q
    roll, right_roll = JOINT_INDEX["left_shoulder_roll"], JOINT_INDEX["right_shoulder_roll"]
    assert delta[:, roll].max() > 0.1 and delta[:, roll].min() >= 0
    assert delta[:, right_roll].max() <= 0
    assert np.abs(np.delete(delta, [roll, right_roll], axis=1)).max() == 0
    # Where the arm was clear by the margin, nothing changes.
    clear_frames = [k for k in range(len(q)) if not any(guard.shortfall(q[k]).values())]
    np.testing.assert_array_equal(cleared[clear_frames], q[clear_frames])
    # The correction is a continuous function of the pose: nudging the pose 1 mrad at the
    # deepest frame moves it by little.
    k = int(np.argmax(delta[:, roll]))
    nudged = q[k] + 1e-3 * np.sign(np.arange(29) % 2 - 0.5)
    assert np.abs(guard.clear(nudged[None])[0] - nudged - delta[k]).max() < 0.02


def test_hands_passing_through_each_other_are_parted_symmetrically(guard):
    # Both forearms crossed in front of the chest: a mirror-symmetric pose.
    q = home_pose()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        q[JOINT_INDEX[f"{side}_shoulder_pitch"]] = -0.9
        q[JOINT_INDEX[f"{side}_shoulder_roll"]] = sign * -0.35
        q[JOINT_INDEX[f"{side}_elbow"]] = 0.6
    before = guard.shortfall(q)
    assert before["left"] > 0 and before["left"] == pytest.approx(before["right"], abs=1e-6)
    cleared = guard.clear(q[None])[0]
    assert max(guard.shortfall(cleared).values()) < 0.005
    left, right = JOINT_INDEX["left_shoulder_roll"], JOINT_INDEX["right_shoulder_roll"]
    out_left, out_right = cleared[left] - q[left], -(cleared[right] - q[right])
    assert out_left > 0 and out_left == pytest.approx(out_right, abs=1e-6)


def test_clearance_rejects_bad_rows_and_a_margin_that_reaches_the_rest_pose(guard):
    with pytest.raises(ValueError, match="29"):
        guard.clear(np.zeros((3, 12)))
    with pytest.raises(ValueError, match="rest pose"):
        HandClearance(ClearanceConfig(margin=0.08))


@pytest.mark.slow
def test_a_rollout_with_clearance_follows_the_cleared_arm_and_scores_the_motion_given(hand_in_hip,
                                                                                     guard):
    from control.controllers import make_controller
    from control.rollout import rollout
    from control.sim import G1Sim

    sim = G1Sim()
    result = rollout(hand_in_hip, sim, make_controller("policy", sim, state="estimated"),
                     follow=guard.clear_motion(hand_in_hip))  # fmt: skip
    assert not result.fell
    # Errors are measured against the motion as given, not the cleared one it followed.
    frames = np.round(result.times / sim.control_dt).astype(int)
    q = hand_in_hip.joint_pos[frames]
    np.testing.assert_array_equal(result.ref_joint_pos, q)
    roll = JOINT_INDEX["left_shoulder_roll"]
    k = int(np.argmax(guard.clear(q)[:, roll] - q[:, roll]))
    assert result.sim_joint_pos[k, roll] - q[k, roll] > 0.05
