"""Choosing the robot a session drives: the in-process sim, or a G1 over DDS."""

import pytest

from agent.app.session import SessionConfig, SessionError, open_robot
from control.unitree.channel import DdsConfig


def test_a_real_interface_needs_the_real_robot_flag():
    with pytest.raises(SessionError, match="--real-robot"):
        open_robot(SessionConfig(link="dds:eth0"))


def test_an_unknown_robot_link_is_refused():
    with pytest.raises(SessionError, match="use sim, dds or dds:INTERFACE"):
        open_robot(SessionConfig(link="serial"))


def test_dds_spec_defaults():
    assert DdsConfig.parse("dds") == DdsConfig("lo", 1)
    assert DdsConfig.parse("dds:eth0") == DdsConfig("eth0", 0)
    assert DdsConfig.parse("dds:lo", 4) == DdsConfig("lo", 4)
    assert 'multicast="false"' in DdsConfig("lo", 1).xml()
