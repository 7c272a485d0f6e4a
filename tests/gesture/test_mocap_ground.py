"""Foot contacts and the per-contact-phase ground correction, on generated takes."""

from __future__ import annotations

import numpy as np
import pytest
from bvh_fixtures import (
    gesture_clip,
    lafan_spec,
    one_sided_crouch_clip,
    seg_spec,
    standing_root,
    walk_clip,
    write_motion,
)

from gesture.mocap import RetargetConfig, retarget_bvh
from gesture.mocap.contacts import detect_stance, ground_offsets
from gesture.mocap.ik_model import joint_limits
from gesture.mocap.metrics import clip_metrics, measure_kinematics
from gesture.mocap.postprocess import ground_offset

pytestmark = pytest.mark.slow  # every test solves the IK over whole takes

SOURCE_RATE = RetargetConfig(output_fps=None)


def _per_clip_baseline(result):
    """Metrics and root height of the same solve under the clip-wide lift (the old correction)."""
    kin = measure_kinematics(result.motion)
    offset = result.ground.offset
    raw_sole = kin.sole_z + offset[:, None]
    lift = ground_offset(raw_sole)
    kin.sole_z = raw_sole - lift
    kin.hands[..., 2] += (offset - lift)[:, None]
    targets = result.hand_targets.copy()
    targets[..., 2] += (offset - lift)[:, None]
    root_z = result.motion.root_pos[:, 2] + offset - lift
    standing = result.ground.stance.any(axis=1)
    metrics = clip_metrics(result.motion, kin, targets, joint_limits(), standing)
    return metrics, root_z


@pytest.fixture(scope="module")
def crouch_takes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crouch")
    seg, lafan = seg_spec(), lafan_spec()
    paths = [
        write_motion(folder / "crouch_l.bvh", seg, *one_sided_crouch_clip(seg)),
        write_motion(
            folder / "crouch_r.bvh", lafan, *one_sided_crouch_clip(lafan, side="r", knee_deg=175.0)
        ),
    ]
    return [retarget_bvh(p, SOURCE_RATE) for p in paths]


def test_knee_at_its_limit_leaves_no_floating_feet(crouch_takes):
    limits = joint_limits()
    for result in crouch_takes:
        knees = [i for i, n in enumerate(_joint_names()) if n.endswith("knee")]
        q = result.motion.joint_pos[:, knees]
        assert np.any(q >= limits[knees, 1] - 0.05)  # the take drives a knee to its range's end
        old, _ = _per_clip_baseline(result)
        m = result.metrics
        assert old.float_frames_pct > 30.0  # the clip-wide lift floats both feet
        assert m.float_frames_pct < 1.0
        assert m.penetration_mm <= max(old.penetration_mm, 1.0) + 0.5
        assert m.foot_slide_mm <= old.foot_slide_mm + 0.5


def test_unreachable_stance_foot_is_reported(crouch_takes):
    result = crouch_takes[0]  # the IK lifts the bent-leg foot off its stance
    assert sum(result.ground.floating_frames) > 0
    assert any("cannot bring it down" in w for w in result.warnings)


def test_correction_adds_no_jerk(crouch_takes, tmp_path):
    spec = seg_spec()
    path = write_motion(tmp_path / "gesture.bvh", spec, *gesture_clip(spec, seconds=2.0, seed=2))
    calm = retarget_bvh(path, SOURCE_RATE)
    for result, slack in ((calm, 0.5e-3), *((r, 6e-3) for r in crouch_takes)):
        _, old_z = _per_clip_baseline(result)
        new_z = result.motion.root_pos[:, 2]
        step_new, step_old = np.abs(np.diff(new_z)).max(), np.abs(np.diff(old_z)).max()
        assert step_new <= step_old + slack
    # between two phases whose floors differ by 30 mm the offset ramps, never jumps
    fps = 60.0
    sole = np.full((120, 2), 0.5)
    sole[:60, 0] = 0.10
    sole[60:, 1] = 0.13
    stance = np.zeros((120, 2), dtype=bool)
    stance[:60, 0] = stance[60:, 1] = True
    offset = ground_offsets(sole, stance, fps, blend_s=0.1)
    assert np.abs(np.diff(offset)).max() < 0.4 * 0.03
    assert offset[:50] == pytest.approx(0.10, abs=1e-6) and offset[-50:] == pytest.approx(0.13)
    assert np.all(sole.min(axis=1) - offset >= -1e-3)  # not through the floor


def test_contacts_on_a_walk_and_a_standing_take(tmp_path):
    spec = seg_spec()
    walk = retarget_bvh(write_motion(tmp_path / "walk.bvh", spec, *walk_clip(spec)), SOURCE_RATE)
    stance = walk.ground.stance
    assert 0.4 < stance.mean() < 0.9  # 60 % stance per foot
    assert stance.any(axis=1).all()  # a walk always has a foot down
    assert (~stance[:, 0]).any() and (~stance[:, 1]).any()  # and each foot swings
    assert walk.metrics.float_frames_pct < 1.0
    stand = retarget_bvh(write_motion(tmp_path / "stand.bvh", spec, standing_root(40), {}),
                         SOURCE_RATE)  # fmt: skip
    assert stand.ground.stance.all()
    assert not stand.warnings
    np.testing.assert_allclose(stand.motion.root_pos[:, 2], 0.793, atol=0.01)
    # the robot's own detection, without the performer's contacts, sees the walk's swings too
    kin = measure_kinematics(walk.motion)
    alone = detect_stance(kin.sole_z, kin.foot_xy, walk.motion.fps)
    assert (alone == stance).mean() > 0.85


def _joint_names():
    from control.joints import G1_JOINTS

    return G1_JOINTS
