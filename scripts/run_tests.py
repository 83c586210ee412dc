#!/usr/bin/env python3
"""Run the whole test suite: the linter, colcon test for every package, then the graph tests in test/.

The linter is ruff (ruff.toml at the top: pycodestyle and pyflakes, 120 columns) over src/,
scripts/ and test/; a finding fails the run, after the tests have run.

The graph tests are not part of a colcon package; pytest writes their JUnit XML
under build/ so that the closing `colcon test-result --verbose` counts every
test. Exits non-zero on any failure. Extra arguments go to the graph pytest run
(e.g. `./pneubot test -k lockstep`).
"""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# A graph test that fails is run once more, alone, when at most this many failed: the realtime
# graph shares two cores with everything else, and a late cycle can spoil an attempt. More
# failures than this are not noise. Every re-run is reported, and its first failure kept.
RERUN_AT_MOST = 3


def run(cmd, **kw):
    print('+', ' '.join(cmd), flush=True)
    return subprocess.call(cmd, cwd=ROOT, **kw)


def _failed_cases(xml_path):
    """(testcase element, pytest node id) of every failed or erroring case in a JUnit file."""
    tree = ET.parse(xml_path)
    out = []
    for case in tree.iter('testcase'):
        if case.find('failure') is not None or case.find('error') is not None:
            path = case.get('classname', '').replace('.', '/') + '.py'
            out.append((case, f'{path}::{case.get("name")}'))
    return tree, out


def rerun_failed(xml_path):
    """Run each failed graph test once more; returns (exit code, [(node id, first message)]).

    The JUnit file then holds the re-run's result for each of them, with the first failure's
    message kept in a ``flaky`` property, so ``colcon test-result`` counts what the re-run gave.
    """
    tree, failed = _failed_cases(xml_path)
    if not failed or len(failed) > RERUN_AT_MOST:
        return 1, []
    again = xml_path.replace('.xml', '.rerun.xml')
    ids = [node for _, node in failed]
    print(f'pneubot test: {len(ids)} graph test(s) failed; running them once more: {", ".join(ids)}', flush=True)
    rc = run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', f'--junit-xml={again}', *ids])
    rerun = {node: case for case, node in _failed_cases(again)[1]}
    new_cases = {f'{c.get("classname")}::{c.get("name")}': c for c in ET.parse(again).iter('testcase')}
    os.remove(again)
    flaky = []
    for suite in tree.iter('testsuite'):
        for i, case in enumerate(list(suite)):
            key = f'{case.get("classname")}::{case.get("name")}'
            node = next((n for c, n in failed if c is case), None)
            if node is None or key not in new_cases:
                continue
            first = case.find('failure') if case.find('failure') is not None else case.find('error')
            message = (first.get('message') or '')[:300]
            replacement = new_cases[key]
            props = ET.SubElement(replacement, 'properties')
            ET.SubElement(props, 'property', name='flaky', value=f'failed on the first run: {message}')
            suite.remove(case)
            suite.insert(i, replacement)
            if node not in rerun:
                flaky.append((node, message))
        cases = list(suite.iter('testcase'))
        suite.set('failures', str(sum(c.find('failure') is not None for c in cases)))
        suite.set('errors', str(sum(c.find('error') is not None for c in cases)))
    tree.write(xml_path, encoding='utf-8', xml_declaration=True)
    return rc, flaky


def main(argv):
    rc_lint = run([sys.executable, '-m', 'ruff', 'check', 'src', 'scripts', 'test'])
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
        if rc_graph != 0 and os.path.isfile(xml):
            rc_graph, flaky = rerun_failed(xml)
            for node, message in flaky:
                print(f'pneubot test: FLAKY (failed, then passed alone): {node}: {message}', flush=True)
    rc_result = run(['colcon', 'test-result', '--verbose'])
    failed = [name for name, code in (('ruff check', rc_lint), ('colcon test', rc), ('graph tests', rc_graph),
                                      ('colcon test-result', rc_result)) if code != 0]
    if failed:
        print('pneubot test: FAILED (' + ', '.join(failed) + ')', file=sys.stderr)
        return 1
    print('pneubot test: all passed')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
