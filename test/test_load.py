"""The graph under ordinary load (docs/faults.md, "Load"): `./pneubot bench` experiment 9, its behaviour asserted.

The realtime graph at 100 Hz with the recorder, beside two busy loops (one per core) and ten
new rclpy processes that each join the graph, list the admittance's parameters and set K:
no protective stop, every tool's change accepted, and the bag complete (no sample missing on
any per-sample topic). The bench's timing figures (period p99, round trip) are printed, not
asserted: they measure this shared machine.
"""
import json
import subprocess
import sys

from pneubot_session.launcher import ROOT


def test_the_recorded_graph_holds_under_cpu_hogs_and_tool_processes(ros_env, tmp_path):
    out = tmp_path / 'bench'
    cmd = [sys.executable, '-m', 'pneubot_bench.cli', '--only', '9', '--load-s', '40',
           '--out', str(out), '--domain-id', ros_env['ROS_DOMAIN_ID']]
    proc = subprocess.run(cmd, env=ros_env, cwd=ROOT, capture_output=True, text=True, timeout=600)
    tail = (proc.stdout + proc.stderr)[-3000:]
    assert (out / 'results.json').is_file(), tail
    exp = json.loads((out / 'results.json').read_text())['experiments'][0]
    assert exp['number'] == 9 and not exp['skipped'], tail
    for row in exp['rows']:
        print(f'{row["label"]}: {row["ours"]}', file=sys.stderr)
    checks = {r['check']['name']: r['check'] for r in exp['rows'] if r['check']}
    behaviour = {n: c for n, c in checks.items() if not c['timing']}
    assert set(behaviour) == {'protective stops under load', 'samples missing from the bag under load',
                              'tool invocations that succeeded under load'}, sorted(checks)
    failed = {n: c['value'] for n, c in behaviour.items() if not c['passed']}
    assert not failed, (failed, exp['data'].get('stops'), exp['data'].get('missing_samples'), tail)
