"""The therapist's console in a real browser (Debian's chromium, headless, driven by playwright).

One simulated graph (sim, servo, admittance, trajectory; realtime, cross-talk off) and one
console (scripts/run_console.py on a free port) serve every test of this module, in its own
ROS domain. What the page does is checked against the graph itself: the parameter as the
admittance node holds it (parameter client), the safety state on /safety/status, the
trajectory the player plays. Chromium missing is a failure that says what to install.
"""
import asyncio
import json
import os
import re
import time
import urllib.error
import urllib.request

import pytest
from rclpy.parameter import Parameter

from faults_helpers import isolated_sim_graph
from pneubot_console.headless import BrowserMissing, check_chromium, headless_page
from pneubot_msgs.msg import SafetyStatus
from pneubot_session.launcher import ROOT, runner_command
from pneubot_session.sessionmeta import SessionMeta

TOKEN = 'test-token-0123456789'
ADDRESS = re.compile(r'pneubot console: (http://\S+/)')


def _get_parameter(graph, node, name):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = graph.w.node.create_client(GetParameters, f'/{node}/get_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        fut = client.call_async(GetParameters.Request(names=[name]))
        graph.w.executor.spin_until_future_complete(fut, timeout_sec=10.0)
        return parameter_value_to_python(fut.result().values[0])
    finally:
        graph.w.node.destroy_client(client)


def _start_console(launcher, graph, name, *args):
    launcher.start(name, runner_command('run_console.py', '--port', '0', *args))
    found = []

    def address():
        found[:] = [m[1] for m in map(ADDRESS.search, launcher.output(name)) if m]
        return bool(found) or not launcher.alive(name)
    graph.wait(address, 30.0, f'the address line of {name}')
    assert found, launcher.output(name)
    return found[0].replace('0.0.0.0', '127.0.0.1')


def _session(root):
    d = root / 'S1-P017_session'
    d.mkdir()
    SessionMeta(patient_id='S1-P017', preset='test2', trajectory='extend_retract', mode='sim',
                start='2026-12-18T09:00:00.000Z', end='2026-12-18T09:12:30.000Z').write(d)
    (d / 'report').mkdir()
    (d / 'report' / 'report.json').write_text(json.dumps({'rms_error_y_mm': 4.25, 'movements': 6}))
    (d / 'report' / 'path.png').write_bytes(_tiny_png())
    return d


def _tiny_png():
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack('>I', len(data)) + kind + data + struct.pack('>I', zlib.crc32(kind + data))
    raw = b'\x00\xff\x00\x00' * 1
    return (b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', 1, 1, 8, 2, 0, 0, 0))
            + chunk(b'IDAT', zlib.compress(raw)) + chunk(b'IEND', b''))


@pytest.fixture(scope='module')
def console(tmp_path_factory):
    """(graph, launcher, page URL) of a running simulated graph with a console."""
    try:
        check_chromium()
    except BrowserMissing as err:
        pytest.fail(str(err))
    sessions = tmp_path_factory.mktemp('sessions')
    _session(sessions)
    with isolated_sim_graph('console_test_watcher') as (graph, launcher):
        url = _start_console(launcher, graph, 'console', '--sessions', str(sessions))
        graph.wait_joined(['sim', 'servo', 'admittance', 'trajectory'])
        graph.reset_to_ok()
        yield graph, launcher, url


def _number(page, selector):
    text = page.text_content(selector)
    return None if text in (None, '', '–') else float(text)


def _wait_js(page, condition, timeout_s, arg=None):
    """Wait for the page's ``condition``; a timeout says what the page showed."""
    from playwright.sync_api import TimeoutError as PageTimeout
    try:
        page.wait_for_function(condition, arg=arg, timeout=timeout_s * 1000.0)
    except PageTimeout:
        shown = {sel: page.text_content(sel) for sel in ('#connection', '#warnings', '#safety', '#answer',
                                                         '#endpoint-y')}
        shown['live messages'] = page.evaluate('() => window.pneubotLiveCount')
        raise AssertionError(f'page: {condition} ({arg}) not true within {timeout_s} s; it shows {shown}') from None


def _wait_text(page, selector, pattern, timeout_s=10.0):
    _wait_js(page, '([sel, pat]) => new RegExp(pat).test(document.querySelector(sel).textContent)', timeout_s,
             [selector, pattern])
    return page.text_content(selector)


def _wait_live(page, timeout_s=20.0):
    _wait_js(page, "() => document.querySelector('#endpoint-y').textContent !== '–'", timeout_s)


def test_page_shows_the_live_end_point_moving_with_the_patients_push(console):
    graph, _launcher, url = console
    with headless_page(url) as page:
        _wait_live(page)
        # The latched /safety/status reaches the console on its own path: live data can come first.
        assert _wait_text(page, '#safety-label', '^OK$') == 'OK'
        # Once the console's discovery has seen every node: no warning.
        _wait_js(page, "() => document.querySelector('#warnings').classList.contains('hidden')", 15.0)
        y0 = _number(page, '#endpoint-y')
        graph.patient_push(fy=5.0)             # 5 N along the reach at K = 50 N/m: 0.1 m when settled
        try:
            _wait_js(page, f"() => Number(document.querySelector('#endpoint-y').textContent) > {y0 + 0.02}", 15.0)
            y1 = _number(page, '#endpoint-y')
            force = _number(page, '#force-y')
        finally:
            graph.patient_push()
        print(f'page: end-point y {y0:.4f} m -> {y1:.4f} m under a 5 N push (force shown {force:.2f} N)')
        assert y1 > y0 + 0.02 and force > 3.0
        assert _number(page, '#stiffness-y') == 50.0
        # The page keeps receiving at the push rate (20 Hz): more than 20 messages within a few
        # seconds of loading (the push above can be answered within the first second).
        _wait_js(page, '() => window.pneubotLiveCount > 20', 10.0)
        # After a session: the recorded session in the list, its report in the page.
        _wait_text(page, '#sessions-table tbody', 'S1-P017')
        assert '750 s' in page.text_content('#sessions-table tbody')
        page.get_by_role('button', name='Report of S1-P017_session').click()
        _wait_text(page, '#report', 'rms_error_y_mm')
        assert page.locator('#report img').count() == 1


def test_stiffness_typed_in_the_page_is_the_nodes_and_a_refusal_shows_its_reason(console):
    graph, _launcher, url = console
    with headless_page(url) as page:
        box = page.get_by_label('Stiffness y (N/m)')
        _wait_live(page)
        box.fill('150')
        box.press('Enter')
        assert 'stiffness.y = 150 N/m accepted' in _wait_text(page, '#answer', 'accepted|refused')
        assert _get_parameter(graph, 'pneubot_admittance', 'stiffness.y') == 150.0
        _wait_text(page, '#stiffness-y', r'^150\.0$')
        box.fill('-5')
        page.get_by_role('button', name='Apply stiffness y').click()
        text = _wait_text(page, '#answer', 'refused')
        print(f'page after K = -5: {text}')
        assert text.startswith('refused by pneubot_admittance:') and '-5' in text
        assert _get_parameter(graph, 'pneubot_admittance', 'stiffness.y') == 150.0
        # The labels name each control with its unit.
        for label in ('Stiffness x (N/m)', 'Damping y (N·s/m)', 'Damping x (N·s/m)'):
            assert page.get_by_label(label).count() == 1
        # A preset of config/impedance: the paper's test 3 (C = 170 N·s/m), in one atomic request.
        page.select_option('#preset', 'test3')
        page.get_by_role('button', name='Apply preset').click()
        assert 'preset test3 applied' in _wait_text(page, '#answer', 'applied|refused')
        assert _get_parameter(graph, 'pneubot_admittance', 'damping.y') == 170.0
        assert _get_parameter(graph, 'pneubot_admittance', 'stiffness.y') == 50.0
        # Bad input from a page: refused by the console with its reason, never forwarded.
        answers = page.evaluate('''() => new Promise((resolve) => {
            const ws = new WebSocket(`ws://${location.host}/ws`); const got = [];
            ws.onmessage = (ev) => { const m = JSON.parse(ev.data);
                if (m.type === 'answer') { got.push(m.text); if (got.length === 3) { ws.close(); resolve(got); } } };
            ws.onopen = () => { ws.send('{"cmd": "launch", "id": 1}'); ws.send('not json');
                ws.send(JSON.stringify({cmd: 'set', name: 'stiffness.y', value: 'abc', id: 3})); };
        })''')
        assert any("cmd = 'launch': not a known command" in a for a in answers), answers
        assert any('not JSON' in a for a in answers), answers
        assert any("stiffness.y (N/m) = 'abc': not a number" in a for a in answers), answers
        assert _get_parameter(graph, 'pneubot_admittance', 'stiffness.y') == 50.0


CIRCLE_S = 16.0      # s, config/trajectories/circle.yaml: two turns of 8 s


def test_a_trajectory_chosen_in_the_page_plays_and_cannot_change_while_it_plays(console):
    graph, _launcher, url = console
    if graph.state != SafetyStatus.OK:
        graph.reset_to_ok()
    with headless_page(url) as page:
        _wait_live(page)
        page.select_option('#trajectory', 'circle.yaml')
        page.get_by_role('button', name='Start therapy').click()
        text = _wait_text(page, '#answer', 'started|not started|refused')
        assert text.startswith('started:') and 'circle.yaml' in text, text
        t_started = time.monotonic()
        assert _get_parameter(graph, 'pneubot_trajectory', 'trajectory_file') == 'circle.yaml'
        from faults_helpers import set_parameters
        res = set_parameters(graph.w, 'pneubot_trajectory',
                             [Parameter('trajectory_file', Parameter.Type.STRING, 'reach.yaml')])
        assert not res[0].successful and 'refused: the therapy is' in res[0].reason, res[0].reason
        graph.patient_push(fx=2.0, fy=-3.0)
        try:
            page.wait_for_timeout(6000)                    # a few seconds of the circle on the plots
            # A test artefact beside the JUnit file; docs/console.png (the README's) is copied from
            # it by hand, so a test run never changes a tracked file.
            shot = os.path.join(ROOT, 'build', 'pneubot_graph_tests', 'console.png')
            os.makedirs(os.path.dirname(shot), exist_ok=True)
            page.screenshot(path=shot)
            assert os.path.getsize(shot) > 20_000, shot        # a drawn page, not an empty one
        finally:
            graph.patient_push()
        page.get_by_role('button', name='Stop therapy').click()
        text = _wait_text(page, '#answer', 'stopping|nothing')
        if time.monotonic() - t_started < CIRCLE_S - 1.0:
            assert 'stopping over' in text, text
        else:       # a machine so loaded that the page's steps outlasted the two turns: it ended by itself
            assert 'stopping over' in text or text.startswith('nothing to stop: done'), text


def test_stop_button_latches_a_protective_stop_and_reset_needs_the_confirmation(console):
    graph, _launcher, url = console
    if graph.state != SafetyStatus.OK:
        graph.reset_to_ok()
    with headless_page(url) as page:
        _wait_text(page, '#safety-label', '^OK$', 15.0)
        n0 = len(graph.status)
        t_click = time.time()
        page.get_by_role('button', name='Stop', exact=True).click()
        graph.wait(lambda: any(s[1] == SafetyStatus.PROTECTIVE_STOP for s in graph.status[n0:]), 5.0,
                   'PROTECTIVE_STOP after the Stop button')
        latched = next(s for s in graph.status[n0:] if s[1] == SafetyStatus.PROTECTIVE_STOP)
        # From the press as the page saw it (its pointerdown event, epoch ms) to the latch's stamp
        # (the sim's wall clock in realtime): the button's own latency. playwright's click() spends
        # its own time first (actionability checks, the mouse moved over: 0.5 s on a loaded machine),
        # which no user's press has: it is printed, not judged.
        pressed = page.evaluate('window.pneubotStopPressedAt') / 1e3
        print(f'Stop button: PROTECTIVE_STOP latched {(latched[4] - pressed) * 1e3:.0f} ms after the press, '
              f'{(latched[4] - t_click) * 1e3:.0f} ms after click() was called ({latched[2]!r})')
        assert t_click <= pressed <= latched[4]
        assert latched[4] - pressed < 0.2               # docs/design.md, "pneubot_console": 200 ms
        _wait_text(page, '#safety-label', 'protective stop')
        assert latched[2] in page.text_content('#safety-reason')
        # Reset: the dialog names the reason; Cancel sends nothing.
        page.get_by_role('button', name='Reset the protective stop').click()
        assert page.text_content('#reset-reason') == latched[2]
        page.click('#reset-cancel')
        graph.spin_for(1.0)
        assert graph.state == SafetyStatus.PROTECTIVE_STOP
        # A reset naming another reason is refused by the console.
        wrong = page.evaluate('''() => new Promise((resolve) => {
            const ws = new WebSocket(`ws://${location.host}/ws`);
            ws.onmessage = (ev) => { const m = JSON.parse(ev.data);
                if (m.type === 'answer') { ws.close(); resolve(m.text); } };
            ws.onopen = () => ws.send(JSON.stringify({cmd: 'reset', confirm: 'some other reason'}));
        })''')
        assert 'reset not sent' in wrong and 'confirm again' in wrong
        assert graph.state == SafetyStatus.PROTECTIVE_STOP
        for _ in range(5):        # a late cycle on the loaded machine can refuse a reset: as reset_to_ok
            page.get_by_role('button', name='Reset the protective stop').click()
            page.click('#reset-confirm')
            text = _wait_text(page, '#answer', 'reset|refused|not')
            if graph.w.spin_until(lambda: graph.state == SafetyStatus.OK, 3.0):
                break
        assert graph.state == SafetyStatus.OK, text
        _wait_text(page, '#safety-label', '^OK$')
        # From the keyboard: Enter on the focused Stop button latches it too (one stop, no press).
        n1 = len(graph.status)
        page.get_by_role('button', name='Stop', exact=True).focus()
        page.keyboard.press('Enter')
        graph.wait(lambda: any(s[1] == SafetyStatus.PROTECTIVE_STOP for s in graph.status[n1:]), 5.0,
                   'PROTECTIVE_STOP after Enter on the Stop button')
        _wait_text(page, '#safety-label', 'protective stop')
        graph.reset_to_ok()


def test_a_non_local_console_needs_its_token(console):
    graph, launcher, _url = console
    # No token: refused at start, nothing listens.
    launcher.start('open_console', runner_command('run_console.py', '--host', '0.0.0.0', '--port', '0'))
    graph.wait(lambda: not launcher.alive('open_console'), 20.0, 'the console without a token to exit')
    assert launcher.children['open_console'].returncode == 2
    assert any('not a local address: give --token' in ln for ln in launcher.output('open_console'))
    url = _start_console(launcher, graph, 'token_console', '--host', '0.0.0.0', '--token', TOKEN)

    def status(path, headers=None):
        try:
            with urllib.request.urlopen(urllib.request.Request(url.rstrip('/') + path, headers=headers or {}),
                                        timeout=10) as r:
                return r.status
        except urllib.error.HTTPError as err:
            return err.code
    for path in ('/', '/static/console.js', '/api/sessions', '/ws', '/?token=wrong-token-000000'):
        assert status(path) == 401, path
    assert status('/', {'Authorization': f'Bearer {TOKEN}'}) == 200
    assert status(f'/api/sessions?token={TOKEN}') == 200

    async def ws_without_token_in_message():
        import aiohttp
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url + f'ws?token={TOKEN}') as ws:
                await ws.send_str(json.dumps({'cmd': 'stop', 'id': 5}))
                while True:
                    m = json.loads((await ws.receive(timeout=10)).data)
                    if m['type'] == 'answer':
                        return m
    n0 = len(graph.status)
    reply = asyncio.run(ws_without_token_in_message())
    assert reply['ok'] is False and 'missing or wrong token' in reply['text'] and reply['id'] == 5
    graph.spin_for(0.5)
    assert not any(s[1] == SafetyStatus.PROTECTIVE_STOP for s in graph.status[n0:])
    # With the token in the address the page works, and its messages carry it.
    with headless_page(url + f'?token={TOKEN}') as page:
        _wait_live(page)
        page.get_by_label('Damping x (N·s/m)').fill('80')
        page.get_by_label('Damping x (N·s/m)').press('Enter')
        assert 'accepted' in _wait_text(page, '#answer', 'accepted|refused')
    assert _get_parameter(graph, 'pneubot_admittance', 'damping.x') == 80.0
    launcher.stop('token_console', grace_s=2.0)


def test_alternate_page_for_the_benchmark_opens_the_page_in_every_other_segment(console):
    from pneubot_console.headless import alternate_page
    _graph, _launcher, url = console
    segments = alternate_page(url, seconds=6.0, segments=4, settle_s=0.5)
    print('alternate_page: ' + ', '.join(f'{"open" if s["open"] else "closed"} {s["t1"] - s["t0"]:.2f} s '
                                         f'{s["live_messages"]} messages' for s in segments))
    assert [s['open'] for s in segments] == [False, True, False, True]
    for seg, after in zip(segments, segments[1:]):
        assert seg['t0'] < seg['t1'] <= after['t0'] < seg['t1'] + 0.5     # back to back
    for seg in segments:
        assert seg['t1'] - seg['t0'] >= 1.5 - 0.01        # 6 s / 4, navigation included
        if seg['open']:
            assert seg['live_messages'] >= 5              # 30 at 20 Hz; a starved browser gets fewer, never none
        else:
            assert seg['live_messages'] == 0
    with pytest.raises(ValueError, match='segments = 3'):
        alternate_page(url, seconds=6.0, segments=3)
