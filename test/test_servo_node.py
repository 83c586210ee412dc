"""Node test of pneubot_servo: sim + servo in lockstep, a scripted demand, both controllers.

The test process plays the admittance node: it answers each /joint_states with
a /joint_demand stamped like it (the stamp rule), holding the start pose and
then stepping joint3 by +0.1 rad. The servo waits for that exact stamp in
lockstep. The response is read from /sim/ground_truth.
"""
import numpy as np
import pytest
from sensor_msgs.msg import JointState

from pneubot_description.model import JOINT_NAMES
from pneubot_msgs.msg import SafetyStatus, ServoState, ValveCommand
from pneubot_session.graph import LATCHED, GraphWatcher
from pneubot_session.launcher import runner_command

STEP_RAD = 0.1
DT = 0.01


class ScriptedDemand:
    def __init__(self, watcher):
        node = watcher.node
        self.pub = node.create_publisher(JointState, 'joint_demand', 10)
        node.create_subscription(JointState, 'joint_states', self._on_joints, 10)
        node.create_subscription(JointState, 'sim/ground_truth', self._on_truth, 100)
        node.create_subscription(ServoState, 'servo/state', self._on_servo, 100)
        node.create_subscription(SafetyStatus, 'safety/status', self._on_status, LATCHED)
        self.q0 = None
        self.step_at = None      # sample time (s) from which joint3 is stepped
        self.truth, self.servo, self.status = [], [], []

    def _on_joints(self, msg):
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        q = np.array(msg.position)
        if self.q0 is None:
            self.q0 = q.copy()
        demand = self.q0.copy()
        if self.step_at is not None and t >= self.step_at:
            demand[2] += STEP_RAD
        out = JointState()
        out.header.stamp = msg.header.stamp
        out.name = list(JOINT_NAMES)
        out.position = demand.tolist()
        out.effort = [0.0, 0.0, 0.0]
        self.pub.publish(out)

    def _on_truth(self, msg):
        self.truth.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, msg.position[2]))

    def _on_servo(self, msg):
        self.servo.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, list(msg.output),
                           list(msg.demand_age)))

    def _on_status(self, msg):
        self.status.append(msg)


@pytest.mark.parametrize('controller', ['pid', 'pole_placement'])
def test_lockstep_joint3_step_settles(launcher, ros_context, controller):
    launcher.start('sim', runner_command('run_sim.py', '--ros-args', '-p', 'clock_mode:=lockstep'))
    # lockstep_wait_s 5 s: the demands come from this test's process, which a full clean-clone run
    # once held up past the default 0.5 s (one command answered with a demand 20 ms old); the
    # fallback itself is another test's.
    launcher.start('servo', runner_command('run_servo.py', '--ros-args', '-p', 'use_sim_time:=true',
                                           '-p', f'controller:={controller}', '-p', 'lockstep_wait_s:=5.0'))
    w = GraphWatcher('test_servo_node', context=ros_context)
    try:
        script = ScriptedDemand(w)
        assert w.wait_for_nodes({'pneubot_sim', 'pneubot_servo'}, 20.0) == set()
        assert w.wait_for_message(ValveCommand, 'valve_command', 10.0) is not None
        ok, msg = w.trigger('safety/reset')
        assert ok, msg
        assert w.spin_until(lambda: len(script.truth) > 50, 20.0)
        t_reset = script.truth[-1][0]
        script.step_at = t_reset + 0.5
        assert w.spin_until(lambda: script.truth[-1][0] > script.step_at + 2.0, 60.0)
    finally:
        w.close()
    t = np.array([s[0] for s in script.truth])
    y = np.array([s[1] for s in script.truth])
    after = t >= script.step_at
    target = script.q0[2] + STEP_RAD
    err = np.abs(y[after] - target)
    t_after = t[after] - script.step_at
    settled = err < 0.01 * 1.0 + 0.002     # within 12 mrad (noise, gravity)
    # settling time: the last time the error was outside the band
    outside = np.where(~settled)[0]
    t_settle = t_after[outside[-1]] + DT if outside.size else 0.0
    overshoot = max(0.0, (np.max((y[after] - script.q0[2]) / STEP_RAD) - 1.0) * 100)
    print(f'{controller}: joint3 +{STEP_RAD} rad in lockstep settles (±12 mrad) in {t_settle:.2f} s, '
          f'overshoot {overshoot:.1f} %, final error {1e3 * (target - y[-1]):.2f} mrad')
    assert t_settle < 1.0
    assert abs(target - y[-1]) < 0.006
    # The stamp rule: every command answered an exact-stamp demand (age 0 in lockstep).
    ages = [a for s in script.servo if s[0] >= script.step_at for a in s[2]]
    assert ages and max(ages) == 0.0
    assert script.status[-1].state == SafetyStatus.OK
