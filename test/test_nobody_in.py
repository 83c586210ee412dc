"""Nobody in (docs/faults.md): the graph's loopback-only DDS keeps a node on the same domain id out.

Two network namespaces made by the test ("graph" and "intruder"), joined by a veth pair with
addresses of the test's own in 10.213.x.0/30 (traffic stays between the two namespaces;
nothing is routed anywhere else).  In the graph namespace: pneubot_sim (realtime) and
pneubot_admittance, with the project's DDS profile (config/fastdds_loopback.xml: UDP on
127.0.0.1 only), as the runner sets it.  In
the intruder namespace, on the same ROS_DOMAIN_ID, with discovery range SUBNET (it tries its
best): a node that for a few seconds lists the graph's topics, listens to /joint_states and
calls /pneubot_admittance/set_parameters (stiffness.y = 499).  A topic counts as seen when an
endpoint of another node is on it (the intruder's own subscription makes /joint_states show up
in its own list).

- The project's profile: the intruder sees none of the graph's topics, receives nothing, cannot
  set the parameter (the service never appears), and the admittance's stiffness.y is unchanged.
- The control, showing that the test can fail: the same graph without the profile, range
  SUBNET: the same intruder sees the topics, receives /joint_states and sets the parameter.

Skipped, with the reason, where network namespaces cannot be made (not root, no `ip`).
The namespaces and the veth pair are removed in a finally block.

Also here: DDS-Security.  The Fast DDS of the PyPI wheels has no security plugins
(fastrtps/config.h: HAVE_SECURITY 0); with ROS_SECURITY_ENABLE=true and the Enforce strategy
a node must then refuse to start, never run unsecured.
"""
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time

import pytest

from pneubot_session.launcher import ROOT, runner_command

INTRUDER = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState
    rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
    node = rclpy.create_node('intruder')
    got = []
    node.create_subscription(JointState, 'joint_states', lambda m: got.append(1), 10)
    client = node.create_client(SetParameters, '/pneubot_admittance/set_parameters')
    seen, set_ok, set_reason = set(), False, 'service never appeared'
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
        for t, _ in node.get_topic_names_and_types():      # topics with endpoints of other nodes
            others = [i for i in node.get_publishers_info_by_topic(t) + node.get_subscriptions_info_by_topic(t)
                      if i.node_name != 'intruder']
            if others:
                seen.add(t)
        if not set_ok and client.service_is_ready():
            req = SetParameters.Request()
            req.parameters = [Parameter(name='stiffness.y', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=499.0))]
            fut = client.call_async(req)
            rclpy.spin_until_future_complete(node, fut, timeout_sec=3.0)
            if fut.done():
                res = fut.result().results[0]
                set_ok, set_reason = bool(res.successful), res.reason or 'set'
        if set_ok and got and '/valve_state' in seen:
            break
    print('RESULT ' + json.dumps({'topics': sorted(seen), 'joint_states': len(got), 'set': set_ok,
                                  'reason': set_reason}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
''')

CHECK_PARAM = textwrap.dedent('''
    import sys, time, rclpy
    from rcl_interfaces.srv import GetParameters
    rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
    node = rclpy.create_node('param_check')
    c = node.create_client(GetParameters, '/pneubot_admittance/get_parameters')
    ok = c.wait_for_service(timeout_sec=15.0)
    value = None
    if ok:
        f = c.call_async(GetParameters.Request(names=['stiffness.y']))
        rclpy.spin_until_future_complete(node, f, timeout_sec=5.0)
        value = f.result().values[0].double_value if f.done() else None
    print('VALUE', value, flush=True)
''')
GRAPH_NODES = {'pneubot_sim', 'pneubot_admittance'}


def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


@pytest.fixture
def namespaces():
    """Two network namespaces joined by a veth pair; removed afterwards, whatever happens."""
    if shutil.which('ip') is None:
        pytest.skip('no `ip` command: cannot make network namespaces')
    tag = f'{os.getpid() % 100000}'
    ns_g, ns_x = f'pb9g{tag}', f'pb9x{tag}'
    veth_g, veth_x = f'pb9vg{tag}', f'pb9vx{tag}'
    subnet = (os.getpid() % 250) + 1
    addr_g, addr_x = f'10.213.{subnet}.1', f'10.213.{subnet}.2'
    made = []
    try:
        r = _ip('netns', 'add', ns_g, check=False)
        if r.returncode != 0:
            pytest.skip(f'`ip netns add` is not permitted here: {r.stderr.strip()}')
        made.append(ns_g)
        _ip('netns', 'add', ns_x)
        made.append(ns_x)
        _ip('link', 'add', veth_g, 'type', 'veth', 'peer', 'name', veth_x)
        _ip('link', 'set', veth_g, 'netns', ns_g)
        _ip('link', 'set', veth_x, 'netns', ns_x)
        for ns, dev, addr in ((ns_g, veth_g, addr_g), (ns_x, veth_x, addr_x)):
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'addr', 'add', f'{addr}/30', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)   # DDS discovery multicast
        yield ns_g, ns_x, addr_g, addr_x
    finally:
        for ns in made:                       # deleting a namespace deletes its end of the veth
            _ip('netns', 'del', ns, check=False)
        leftover = [n for n in _ip('netns', 'list', check=False).stdout.split() if n in (ns_g, ns_x)]
        assert not leftover, leftover


def _merged(base, env):
    """``base`` with ``env`` over it; a value of None removes the variable."""
    out = dict(base)
    for key, value in env.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def _in_ns(ns, argv):
    return ['ip', 'netns', 'exec', ns, *argv]


def _run_case(launcher, namespaces, graph_env):
    ns_g, ns_x, _, _ = namespaces
    env = dict(graph_env)
    launcher.start('sim', _in_ns(ns_g, runner_command('run_sim.py', '--ros-args', '-p', 'clock_mode:=realtime')),
                   env=env)
    launcher.start('admittance', _in_ns(ns_g, runner_command('run_admittance.py')), env=env)
    # The graph's own check, inside its namespace: its nodes are up and see each other.
    check = subprocess.run(_in_ns(ns_g, [sys.executable, '-c', CHECK_PARAM]), capture_output=True, text=True,
                           env=_merged(launcher.env, env), cwd=ROOT, timeout=60)
    assert 'VALUE 50.0' in check.stdout, check.stdout + check.stderr
    launcher.start('intruder', _in_ns(ns_x, [sys.executable, '-c', INTRUDER, '12']),
                   env={'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'FASTRTPS_DEFAULT_PROFILES_FILE': None})
    child = launcher.children['intruder']
    child.proc.wait(timeout=60)
    lines = [ln for ln in launcher.output('intruder') if ln.startswith('RESULT ')]
    assert lines, launcher.output('intruder')[-20:]
    result = json.loads(lines[-1][len('RESULT '):])
    after = subprocess.run(_in_ns(ns_g, [sys.executable, '-c', CHECK_PARAM]), capture_output=True, text=True,
                           env=_merged(launcher.env, env), cwd=ROOT, timeout=60)
    result['stiffness.y after'] = after.stdout.split('VALUE')[-1].strip()
    for name in ('intruder', 'admittance', 'sim'):
        launcher.stop(name, grace_s=3.0)
    return result


def test_a_node_in_another_network_namespace_cannot_get_in(launcher, namespaces):
    t0 = time.monotonic()
    # The graph as the project runs it (its loopback-only DDS profile), then the control: the same
    # graph with plain SUBNET discovery and no profile, which a node next door does reach.
    shut = _run_case(launcher, namespaces, {})
    launcher.children.clear()
    opened = _run_case(launcher, namespaces, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                                              'FASTRTPS_DEFAULT_PROFILES_FILE': None})
    graph_topics = {'/joint_states', '/valve_state', '/joint_demand', '/admittance/state', '/safety/status'}
    print(f'graph with the project\'s DDS profile: the intruder saw '
          f'{sorted(set(shut["topics"]) & graph_topics)} of the graph\'s '
          f'topics, {shut["joint_states"]} /joint_states, set_parameters: {shut["set"]} ({shut["reason"]}), '
          f'stiffness.y afterwards {shut["stiffness.y after"]}')
    print(f'graph SUBNET, no profile (control): the intruder saw {sorted(set(opened["topics"]) & graph_topics)}, '
          f'{opened["joint_states"]} /joint_states, set_parameters: {opened["set"]} ({opened["reason"]}), '
          f'stiffness.y afterwards {opened["stiffness.y after"]}; {time.monotonic() - t0:.0f} s')
    assert not set(shut['topics']) & graph_topics
    assert shut['joint_states'] == 0 and not shut['set'] and shut['stiffness.y after'] == '50.0'
    assert graph_topics <= set(opened['topics'])
    assert opened['joint_states'] > 0 and opened['set'] and opened['stiffness.y after'] == '499.0'


def test_dds_security_is_absent_and_enforce_refuses_to_run_unsecured(tmp_path, ros_env):
    """ROS_SECURITY_ENABLE=true, Enforce, a keystore whose enclave has (placeholder) files: rcl finds
    the enclave, then the node must not come up without security."""
    enclave = tmp_path / 'keystore' / 'enclaves' / 'pneubot_probe'
    enclave.mkdir(parents=True)
    for name in ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'permissions_ca.cert.pem',
                 'governance.p7s', 'permissions.p7s'):
        (enclave / name).write_text('placeholder\n')
    code = ('import rclpy\n'
            'rclpy.init(args=["--ros-args", "--enclave", "/pneubot_probe"])\n'
            'n = rclpy.create_node("pneubot_probe")\n'
            'print("NODE UP", flush=True)\n')
    env = dict(ros_env, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
               ROS_SECURITY_KEYSTORE=str(tmp_path / 'keystore'))
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env, timeout=60)
    out = r.stdout + r.stderr
    config_h = os.path.join(sys.prefix, 'include', 'fastrtps', 'config.h')
    have = None
    if os.path.isfile(config_h):
        text = open(config_h, encoding='utf-8').read()
        have = '#define HAVE_SECURITY 1' in text
    said = [ln.strip() for ln in out.splitlines() if 'security' in ln.lower()][-2:]
    print(f'DDS-Security: fastrtps/config.h HAVE_SECURITY {int(bool(have))}; with Enforce the node '
          f'{"came up" if "NODE UP" in out else "refused to start"}: {said}')
    assert 'NODE UP' not in out, 'a node came up under Enforce with placeholder security files'
    if have is False:
        assert "doesn't have the security libraries" in out, out[-2000:]


def _policy():
    """{node: {'publish': [...], 'subscribe': [...], 'reply': [...], 'request': [...]}} of
    config/sros2_policy.xml, names made absolute ('~/x' -> '/node/x', 'x' -> '/x')."""
    import xml.etree.ElementTree as ET
    root = ET.parse(os.path.join(ROOT, 'config', 'sros2_policy.xml')).getroot()
    assert root.tag == 'policy' and root.get('version') == '0.2.0'
    out = {}
    for enclave in root.find('enclaves'):
        assert enclave.tag == 'enclave' and enclave.get('path', '').startswith('/pneubot/')
        for profile in enclave.find('profiles'):
            node = profile.get('node')
            assert profile.get('ns') == '/' and node
            rules = out.setdefault(node, {k: [] for k in ('publish', 'subscribe', 'reply', 'request')})
            for group in profile:
                for kind in ('publish', 'subscribe', 'reply', 'request'):
                    if group.get(kind) == 'ALLOW':
                        for e in group:
                            name = e.text.strip()
                            rules[kind].append(f'/{node}/{name[2:]}' if name.startswith('~/') else
                                               name if name.startswith('/') or name == '*' else f'/{name}')
    return out


def test_the_sros2_policy_allows_every_endpoint_the_nodes_create(tmp_path):
    """Parse config/sros2_policy.xml and compare it with the topics and services the real node
    objects create (built in this process): each one is allowed to its node, so the policy is
    not stale.  (The policy's enforcement itself cannot be tested here: no DDS-Security.)"""
    import fnmatch
    from faults_helpers import inprocess_rclpy
    policy = _policy()
    with inprocess_rclpy(tmp_path, sim_params={'clock_mode': 'lockstep'}):
        import rclpy
        from pneubot_admittance.admittance_node import AdmittanceNode
        from pneubot_admittance.trajectory_node import TrajectoryNode
        from pneubot_control.servo_node import ServoNode
        from pneubot_sim.sim_node import SimNode
        nodes = [SimNode(), ServoNode(), AdmittanceNode(), TrajectoryNode()]
        probe = rclpy.create_node('policy_probe')
        try:
            missing = {}
            for node in nodes:
                name = node.get_name()
                assert name in policy, f'{name} has no profile in config/sros2_policy.xml'
                rules = policy[name]
                live = {
                    'publish': [t for t, _ in probe.get_publisher_names_and_types_by_node(name, '/')],
                    'subscribe': [t for t, _ in probe.get_subscriber_names_and_types_by_node(name, '/')],
                    'reply': [s for s, _ in probe.get_service_names_and_types_by_node(name, '/')]}
                for kind, names in live.items():
                    bad = [n for n in names if not any(fnmatch.fnmatchcase(n, p) for p in rules[kind])]
                    if bad:
                        missing[(name, kind)] = bad
                print(f'{name}: {sum(len(v) for v in live.values())} endpoints, all in the policy: '
                      f'{not any(k[0] == name for k in missing)}')
            assert not missing, f'endpoints the policy does not allow: {missing}'
            assert {'pneubot_recorder', 'pneubot_driver', 'pneubot_up'} <= set(policy)
        finally:
            probe.destroy_node()
            for node in nodes:
                node.destroy_node()
