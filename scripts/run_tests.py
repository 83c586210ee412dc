#!/usr/bin/env python3
"""Run the whole test suite: colcon test for every package, then the graph tests in test/.

The graph tests are not part of a colcon package; pytest writes their JUnit XML
under build/ so that the closing `colcon test-result --verbose` counts every
test. Exits non-zero on any failure. Extra arguments go to the graph pytest run
(e.g. `./pneubot test -k lockstep`).
"""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(cmd, **kw):
    print('+', ' '.join(cmd), flush=True)
    return subprocess.call(cmd, cwd=ROOT, **kw)


def main(argv):
    rc = run(['colcon', 'test', '--event-handlers', 'console_cohesion+',
              '--pytest-args', '-q', '-p', 'no:cacheprovider'])
    graph_dir = os.path.join(ROOT, 'test')
    xml = os.path.join(ROOT, 'build', 'pneubot_graph_tests', 'pytest.xml')
    os.makedirs(os.path.dirname(xml), exist_ok=True)
    if os.path.isfile(xml):
        os.remove(xml)
    has_tests = any(f.startswith('test_') and f.endswith('.py') for f in os.listdir(graph_dir))
    rc_graph = 0
    if has_tests:
        rc_graph = run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                        f'--junit-xml={xml}', graph_dir] + argv[1:])
    rc_result = run(['colcon', 'test-result', '--verbose'])
    failed = [name for name, code in (('colcon test', rc), ('graph tests', rc_graph),
                                      ('colcon test-result', rc_result)) if code != 0]
    if failed:
        print('pneubot test: FAILED (' + ', '.join(failed) + ')', file=sys.stderr)
        return 1
    print('pneubot test: all passed')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
