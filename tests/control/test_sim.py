import numpy as np
import pytest

from control.baseline import BaselineController, PDController
from control.motion import G1Motion
from control.motion.keyframes import demo_wave
from control.rollout import rollout
from control.sim import G1Sim, SimulationUnstable


@pytest.fixture(scope="module")
def sim():
    return G1Sim()


def test_reset_puts_soles_on_the_floor(sim):
    sim.reset()
    assert sim.root_pos[2] == pytest.approx(0.7837, abs=0.002)
    assert not sim.fell


@pytest.mark.slow  # seconds: the full suite runs it
def test_baseline_holds_home_pose_for_ten_seconds(sim):
    result = rollout(G1Motion.standing(10.0), sim, BaselineController(sim))
    assert not result.fell
    assert result.times[-1] == pytest.approx(10.0)
    assert result.sim_root_pos[:, 2].min() > 0.7


def test_plain_pd_falls_and_the_fall_is_detected(sim):
    result = rollout(G1Motion.standing(4.0), sim, PDController(sim))
    assert result.fell
    assert 0.5 < result.fall_time < 3.0


def test_baseline_follows_the_bundled_wave(sim):
    result = rollout(demo_wave(), sim, BaselineController(sim))
    assert not result.fell
    assert result.joint_rmse[15:].mean() < 0.02  # arms track within ~1 degree on average


def test_nan_state_stops_cleanly(sim):
    sim.reset()
    sim.data.qvel[10] = np.nan
    step = sim.step(sim.joint_pos)
    assert step.unstable
    with pytest.raises(SimulationUnstable):
        sim.step(sim.joint_pos)
    sim.reset()
    assert not sim.unstable
    sim.step(sim.joint_pos)


def test_step_rejects_bad_targets(sim):
    sim.reset()
    with pytest.raises(ValueError, match="29 finite"):
        sim.step(np.zeros(12))
