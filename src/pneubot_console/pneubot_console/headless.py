"""Open the console's page in a headless browser: for the browser tests and for the benchmark.

Debian's chromium (``/usr/bin/chromium``, ``apt-get install chromium``; ``./pneubot setup``
installs it) driven by the ``playwright`` package; playwright's own browser download is not
used. Headless, ``--no-sandbox`` (root in a container), no background networking or component
updates, and a fresh user-data folder each time.

For the benchmark (loop figures with and without a page open)::

    from pneubot_console.headless import alternate_page
    # One browser for 30 s: about:blank and the page in turn, 2.5 s each (wall-clock bounds).
    segments = alternate_page('http://127.0.0.1:8080/', seconds=30.0, segments=12)

Example
-------
>>> with headless_page('http://127.0.0.1:8080/') as page:          # doctest: +SKIP
...     page.get_by_role('button', name='Stop', exact=True).click()
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time

__all__ = ['CHROMIUM', 'CHROMIUM_ARGS', 'BrowserMissing', 'check_chromium', 'headless_page', 'alternate_page']

CHROMIUM = '/usr/bin/chromium'
CHROMIUM_ARGS = ('--no-sandbox', '--disable-background-networking', '--disable-component-update')
VIEWPORT = {'width': 1024, 'height': 768}      # the smallest screen the page is made for


class BrowserMissing(RuntimeError):
    """Chromium or playwright is not installed: says what to install."""


def check_chromium(path=CHROMIUM):
    """Raise BrowserMissing unless ``path`` is an executable and playwright imports."""
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise BrowserMissing(f'{path} is missing: install Debian\'s chromium (apt-get install -y chromium, '
                             'or ./pneubot setup, which does it when apt-get is usable)')
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        raise BrowserMissing('the playwright package is missing: ./pneubot setup installs requirements.txt') from None


@contextlib.contextmanager
def headless_page(url, path=CHROMIUM, viewport=None):
    """A playwright Page at ``url`` in a fresh headless chromium; closed (and its folder removed) after."""
    check_chromium(path)
    from playwright.sync_api import sync_playwright
    profile = tempfile.mkdtemp(prefix='pneubot_console_chromium_')
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(profile, executable_path=path, headless=True,
                                                        args=list(CHROMIUM_ARGS), viewport=viewport or VIEWPORT)
            try:
                page = ctx.pages[0] if ctx.pages else ctx.new_page()
                page.goto(url)
                yield page
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def alternate_page(url, seconds, segments, settle_s=0.0, path=CHROMIUM):
    """One headless chromium for ``settle_s`` + ``seconds``: about:blank and the page at ``url`` in turn.

    After ``settle_s`` on about:blank (the browser's start-up), ``seconds`` are cut into
    ``segments`` equal parts (an even number >= 2), the first on about:blank, the next with the
    page open, and so on: a loop timed in the same run with the page and without it, in
    interleaved wall-clock windows, so the machine's speed moving during the run counts on both
    sides. Leaving the page closes its WebSocket, as closing the tab does.

    Returns one dict per segment: ``open`` (bool), ``t0`` and ``t1`` (``time.time()``, s: when it
    began, its navigation included, and ended) and ``live_messages`` (what the page received
    over its WebSocket in that segment; 0 on about:blank).
    """
    if segments < 2 or segments % 2:
        raise ValueError(f'segments = {segments}: allowed an even number >= 2 (closed and open in turn)')
    if not seconds > 0.0:
        raise ValueError(f'seconds = {seconds}: allowed > 0 s')
    each_s = seconds / segments
    out = []
    with headless_page('about:blank', path) as page:
        page.wait_for_timeout(1000.0 * settle_s)
        for i in range(segments):
            opened = i % 2 == 1
            t0 = time.time()
            page.goto(url if opened else 'about:blank')
            page.wait_for_timeout(1000.0 * max(0.0, t0 + each_s - time.time()))
            n = page.evaluate('() => window.pneubotLiveCount || 0') if opened else 0
            out.append({'open': opened, 't0': t0, 't1': time.time(), 'live_messages': int(n)})
    return out
