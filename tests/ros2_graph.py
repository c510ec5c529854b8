"""Helpers of the ROS 2 tests (tests/test_ros2*.py): a DDS domain per test process, the node as a
subprocess, and an inbox of topics."""

import os
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu


def _domain():
    """A DDS domain of this test process's own, so that parallel runs never hear each other."""
    return str(1 + (os.getpid() % 200))


@pytest.fixture(scope="module")
def ros():
    os.environ["ROS_DOMAIN_ID"] = _domain()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init()
    node = rclpy.create_node("pcckit_test", namespace="/pcckit")
    yield node
    node.destroy_node()
    rclpy.shutdown()


def _start(*args, wait_for="configuration/estimated"):
    env = {**os.environ, "ROS_DOMAIN_ID": _domain(), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "pcckit.cli", "ros2", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


class Inbox:
    """The messages of some topics, as they arrive."""

    def __init__(self, node, topics):
        self.node, self.got = node, {t: [] for t in topics}
        for topic, kind in topics.items():
            qos = qos_profile_sensor_data if kind is Imu else 10
            node.create_subscription(kind, topic, lambda m, t=topic: self.got[t].append(m), qos)

    def spin_until(self, done, timeout=20.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if done():
                return True
        return False
