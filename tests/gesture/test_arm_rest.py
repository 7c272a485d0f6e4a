"""Arms at rest between gestures: held at home with a breath, gestures passing unchanged."""

import numpy as np
import pytest

from control.joints import JOINT_INDEX, LEFT_ARM_JOINTS, RIGHT_ARM_JOINTS, home_pose
from gesture.corpus.rest import BREATH_GAINS
from gesture.models.arm_rest import ArmRest, RestConfig

LEFT, RIGHT = list(LEFT_ARM_JOINTS), list(RIGHT_ARM_JOINTS)


def _rows(n: int, left: float, right: float) -> np.ndarray:
    """n rows at home with each arm's 7 joints offset so that its offset norm is given."""
    q = np.repeat(home_pose()[None], n, 0)
    q[:, LEFT] += left / np.sqrt(7)
    q[:, RIGHT] += right / np.sqrt(7)
    return q


def test_an_arm_near_home_rests_and_one_far_from_it_passes():
    rest = ArmRest(home_pose(), RestConfig(inner=0.08, outer=0.2, breathe=False))
    out = rest.apply(_rows(5, 0.05, 0.3))
    np.testing.assert_allclose(out[:, LEFT], np.repeat(home_pose()[None, LEFT], 5, 0))
    np.testing.assert_allclose(out[:, RIGHT], _rows(5, 0.05, 0.3)[:, RIGHT])
    # Everything but the arms passes as decoded.
    others = [j for j in range(29) if j not in LEFT + RIGHT]
    q = _rows(5, 0.05, 0.3)
    q[:, others] += 0.1
    np.testing.assert_array_equal(rest.apply(q)[:, others], q[:, others])


def test_the_rest_map_is_continuous_and_monotone_in_the_offset():
    cfg = RestConfig(breathe=False)
    rest = ArmRest(home_pose(), cfg)
    d = np.linspace(0.0, 0.4, 401)
    q = np.concatenate([_rows(1, x, 0.0) for x in d])
    norm = np.linalg.norm(rest.apply(q)[:, LEFT] - home_pose()[LEFT], axis=1)
    assert np.all(np.diff(norm) >= -1e-12)
    assert np.abs(np.diff(norm)).max() < 0.01  # no jump: a step of 1 mrad moves by < 10 mrad
    assert norm[d <= cfg.inner].max() == 0.0
    assert np.allclose(norm[d >= cfg.outer], d[d >= cfg.outer])


def test_the_breath_joins_across_pieces_and_moves_the_arms_by_a_few_mrad():
    rest = ArmRest(home_pose(), seed=3)
    q = _rows(1000, 0.0, 0.0)
    whole = rest.apply(q)
    pieces = np.concatenate([rest.apply(q[:370], 0), rest.apply(q[370:], 370)])
    np.testing.assert_allclose(pieces, whole, atol=1e-12)
    elbow = whole[:, JOINT_INDEX["left_elbow"]] - home_pose()[JOINT_INDEX["left_elbow"]]
    assert 0.005 < np.abs(elbow).max() < 2 * abs(BREATH_GAINS[JOINT_INDEX["left_elbow"]])
    # About 0.25 breaths a second: 20 s hold 3 to 7 breaths (zero crossings / 2).
    crossings = np.sum(np.diff(np.sign(elbow)) != 0)
    assert 6 <= crossings <= 14
    assert np.abs(whole[:, JOINT_INDEX["waist_pitch"]] - home_pose()[JOINT_INDEX["waist_pitch"]]
                  ).max() == 0.0  # the waist is the generator's  # fmt: skip
    other = ArmRest(home_pose(), seed=4).apply(q)
    assert np.abs(other - whole).max() > 1e-3  # another speaker breathes otherwise


def test_keep_lets_a_gesture_leave_home_on_time():
    rest = ArmRest(home_pose(), RestConfig(inner=0.08, outer=0.2, breathe=False))
    q = _rows(4, 0.1, 0.1)
    out = rest.apply(q, keep=np.array([0.0, 0.5, 1.0, 1.0]))
    off = np.linalg.norm(out[:, LEFT] - home_pose()[LEFT], axis=1)
    assert off[0] < off[1] < off[2] and off[2] == pytest.approx(0.1)


def test_a_bad_config_is_refused():
    with pytest.raises(ValueError, match="inner < outer"):
        RestConfig(inner=0.2, outer=0.1)
