"""profile_split: a cProfile's own times sorted by where they were spent (./pneubot bench --profile)."""
import cProfile

import numpy as np

from pneubot_bench import profile_split
from pneubot_common.checks import check_range


def test_split_sorts_a_real_profile_and_keeps_its_total(tmp_path):
    def work():
        for _ in range(2000):
            np.sqrt(np.arange(50.0)).sum()               # numpy
            check_range('x', 1.0, 'm', 0.0, 2.0)          # this project's code
    prof = cProfile.Profile()
    prof.enable()
    work()
    prof.disable()
    path = tmp_path / 'node.prof'
    prof.dump_stats(str(path))
    parts, total = profile_split.split(str(path))
    assert tuple(parts) == profile_split.CATEGORIES
    assert abs(sum(parts.values()) - total) < 1e-12 and total > 0.0
    assert parts['numpy'] > 0.0 and parts['ours'] > 0.0
    assert parts['executor'] == parts['publish'] == parts['take'] == parts['messages'] == 0.0


def test_the_rclpy_entry_points_fall_in_their_categories():
    c = profile_split._category
    assert c('~', '<built-in method rclpy._rclpy_pybind11.spin_until_future_complete>') == 'executor'
    assert c('~', '<built-in method rclpy._rclpy_pybind11.publish>') == 'publish'
    assert c('/v/site-packages/rclpy/publisher.py', 'publish') == 'publish'
    assert c('~', "<method 'take_message' of 'rclpy._rclpy_pybind11.Subscription' objects>") == 'take'
    assert c('/v/site-packages/sensor_msgs/msg/_joint_state.py', '__init__') == 'messages'
    assert c('/v/site-packages/rclpy/clock.py', 'now') == 'rclpy'
    assert c('~', "<method 'reduce' of 'numpy.ufunc' objects>") == 'numpy'
    assert c('/w/build/pneubot_sim/pneubot_sim/plant.py', '_physics_step') == 'ours'
    assert c('~', '<built-in method math.sqrt>') == 'other'
