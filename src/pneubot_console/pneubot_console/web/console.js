// pneubot console page. It holds no state of its own: every value shown comes from the console's
// WebSocket (the graph as it is); a reload shows the same. Commands go out as JSON messages
// (pneubot_console/protocol.py); the answer, or the refusal with its reason, is shown in #answer.
'use strict';

(function () {
  const TOKEN = new URLSearchParams(window.location.search).get('token') || '';
  const $ = (id) => document.getElementById(id);
  const state = { ws: null, nextId: 1, trace: [], windowS: 10, last: null, limits: {}, units: {} };

  // ---------------------------------------------------------------- connection
  function wsUrl() {
    const proto = window.location.protocol === 'https:' ? 'wss:' : 'ws:';
    return `${proto}//${window.location.host}/ws${TOKEN ? '?token=' + encodeURIComponent(TOKEN) : ''}`;
  }

  function connect() {
    const ws = new WebSocket(wsUrl());
    state.ws = ws;
    ws.onopen = () => { setConnection(''); };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === 'hello') onHello(msg);
      else if (msg.type === 'live') onLive(msg);
      else if (msg.type === 'answer') onAnswer(msg);
    };
    ws.onclose = () => {
      state.ws = null;
      setConnection('not connected to the console: the graph or the console is not running; reconnecting…');
      setSafety({ label: 'unknown', level: 'unknown', reason: '(no connection)' });
      window.setTimeout(connect, 1000);
    };
  }

  function setConnection(text) {
    const el = $('connection');
    el.textContent = text;
    el.classList.toggle('hidden', !text);
  }

  function send(cmd, fields) {
    if (!state.ws || state.ws.readyState !== WebSocket.OPEN) {
      showAnswer(false, 'not sent: no connection to the console');
      return;
    }
    const msg = Object.assign({ cmd: cmd, id: state.nextId++ }, fields || {});
    if (TOKEN) msg.token = TOKEN;
    showAnswer(null, `${cmd}: sent…`);
    state.ws.send(JSON.stringify(msg));
  }

  // ---------------------------------------------------------------- incoming
  function onHello(msg) {
    state.windowS = msg.window_s || 10;
    state.trace = msg.trace || [];
    state.units = msg.units || {};
    fillSelect($('preset'), Object.keys(msg.library.presets));
    fillSelect($('trajectory'), msg.library.trajectories, 'extend_retract.yaml');
    if (msg.snapshot) onLive(msg.snapshot);
  }

  function fillSelect(sel, names, preferred) {
    const keep = sel.value;
    sel.textContent = '';
    for (const n of names) {
      const o = document.createElement('option');
      o.value = n; o.textContent = n.replace(/\.yaml$/, '');
      sel.appendChild(o);
    }
    if (names.includes(keep)) sel.value = keep;
    else if (preferred && names.includes(preferred)) sel.value = preferred;
  }

  function fmt(v, digits) { return (v === null || v === undefined) ? '–' : Number(v).toFixed(digits); }

  function onLive(s) {
    state.last = s;
    window.pneubotLiveCount = (window.pneubotLiveCount || 0) + 1;     // read by headless.alternate_page
    if (s.point) {
      const tr = state.trace;
      if (tr.length && s.point[0] < tr[tr.length - 1][0]) tr.length = 0;     // the graph restarted
      if (!tr.length || s.point[0] > tr[tr.length - 1][0]) tr.push(s.point);
      const t0 = s.point[0] - state.windowS;
      while (tr.length && tr[0][0] < t0) tr.shift();
    }
    for (const [key, digits] of [['endpoint', 4], ['reference', 4], ['force', 2], ['stiffness', 1], ['damping', 1]]) {
      for (const ax of ['x', 'y']) $(`${key}-${ax}`).textContent = s[key] ? fmt(s[key][ax], digits) : '–';
    }
    setSafety(s.safety);
    const w = $('warnings');
    w.textContent = (s.warnings || []).join(' · ');
    w.classList.toggle('hidden', !(s.warnings || []).length);
    if (s.limits && JSON.stringify(s.limits) !== JSON.stringify(state.limits)) setLimits(s.limits);
    showRecorder(s.recorder);
    draw();
  }

  function setSafety(sf) {
    const el = $('safety');
    el.className = `safety ${sf.level}`;
    $('safety-label').textContent = sf.label;
    $('safety-reason').textContent = sf.reason ? `— ${sf.reason}` : '';
    el.dataset.state = sf.state || 'UNKNOWN';
    $('reset').disabled = !(sf.state === 'PROTECTIVE_STOP' || sf.state === 'NOT_STARTED');
  }

  function setLimits(limits) {
    state.limits = limits;
    for (const [name, lim] of Object.entries(limits)) {
      const input = $(`set-${name}`);
      if (!input) continue;
      const unit = state.units[name] || '';
      input.title = `allowed ${lim[0]} to ${lim[1]} ${unit} (the node's range)`;
      input.placeholder = `${lim[0]}–${lim[1]}`;
    }
  }

  function showRecorder(r) {
    const el = $('recorder');
    if (!r) { el.textContent = 'recorder: not running (no /recorder/status)'; return; }
    if (!r.recording) { el.textContent = `not recording${r.note ? ' — ' + r.note : ''}`; return; }
    const mb = (r.bytes_on_disk / 1e6).toFixed(1);
    const t = Math.round(r.elapsed_s);
    const mmss = `${Math.floor(t / 60)}:${String(t % 60).padStart(2, '0')}`;
    el.textContent = `● recording${r.patient_id ? ' patient ' + r.patient_id : ''}, ${mmss}, ${mb} MB on disk`;
  }

  function onAnswer(a) {
    showAnswer(a.ok, a.text);
  }

  function showAnswer(ok, text) {
    const el = $('answer');
    el.textContent = text;
    el.classList.toggle('refused', ok === false);
    el.classList.toggle('done', ok === true);
  }

  // ---------------------------------------------------------------- drawing
  function draw() {
    const tr = state.trace;
    drawPath($('path'), tr);
    drawTrace($('trace-y'), tr, 2, 4);
    drawTrace($('trace-x'), tr, 1, 3);
  }

  function extent(values, minSpan) {
    let lo = Math.min(...values), hi = Math.max(...values);
    if (!isFinite(lo) || !isFinite(hi)) { lo = 0; hi = 1; }
    if (hi - lo < minSpan) { const c = (hi + lo) / 2; lo = c - minSpan / 2; hi = c + minSpan / 2; }
    const pad = 0.08 * (hi - lo);
    return [lo - pad, hi + pad];
  }

  function line(ctx, pts, colour, width) {
    if (!pts.length) return;
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.beginPath();
    pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.stroke();
  }

  function drawPath(cv, tr) {
    const ctx = cv.getContext('2d');
    ctx.clearRect(0, 0, cv.width, cv.height);
    if (!tr.length) return;
    // Task frame: y (reach) to the right, x (vertical) up; one scale for both axes.
    const ys = tr.flatMap((r) => [r[2], r[4]]), xs = tr.flatMap((r) => [r[1], r[3]]);
    let [y0, y1] = extent(ys, 0.1), [x0, x1] = extent(xs, 0.1);
    const span = Math.max(y1 - y0, x1 - x0);
    const yc = (y0 + y1) / 2, xc = (x0 + x1) / 2;
    [y0, y1, x0, x1] = [yc - span / 2, yc + span / 2, xc - span / 2, xc + span / 2];
    const px = (y) => (y - y0) / span * cv.width, py = (x) => cv.height - (x - x0) / span * cv.height;
    line(ctx, tr.map((r) => [px(r[2]), py(r[1])]), '#9a9a9a', 2);
    line(ctx, tr.map((r) => [px(r[4]), py(r[3])]), '#1f5fa8', 2);
    const last = tr[tr.length - 1];
    ctx.fillStyle = '#1f5fa8'; ctx.beginPath(); ctx.arc(px(last[4]), py(last[3]), 5, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = '#555'; ctx.font = '11px sans-serif';
    ctx.fillText(`${(span * 100).toFixed(0)} cm across`, 4, 12);
  }

  function drawTrace(cv, tr, iRef, iMeas) {
    const ctx = cv.getContext('2d');
    ctx.clearRect(0, 0, cv.width, cv.height);
    if (!tr.length) return;
    const tEnd = tr[tr.length - 1][0], tStart = tEnd - state.windowS;
    const [v0, v1] = extent(tr.flatMap((r) => [r[iRef], r[iMeas]]), 0.02);
    const px = (t) => (t - tStart) / state.windowS * cv.width;
    const py = (v) => cv.height - (v - v0) / (v1 - v0) * cv.height;
    line(ctx, tr.map((r) => [px(r[0]), py(r[iRef])]), '#9a9a9a', 2);
    line(ctx, tr.map((r) => [px(r[0]), py(r[iMeas])]), '#1f5fa8', 2);
    ctx.fillStyle = '#555'; ctx.font = '11px sans-serif';
    ctx.fillText(v1.toFixed(3), 2, 11);
    ctx.fillText(v0.toFixed(3), 2, cv.height - 3);
  }

  // ---------------------------------------------------------------- controls
  function applyParam(name) {
    const input = $(`set-${name}`);
    const text = input.value.trim();
    if (text === '') { showAnswer(false, `${name}: type a value first`); return; }
    const value = Number(text);
    // A value that is not a number goes as typed: the console refuses it and says why.
    send('set', { name: name, value: Number.isFinite(value) ? value : text });
  }

  function bind() {
    document.querySelectorAll('[data-apply]').forEach((b) => b.addEventListener('click', () => applyParam(b.dataset.apply)));
    document.querySelectorAll('[data-param]').forEach((i) => i.addEventListener('keydown', (ev) => {
      if (ev.key === 'Enter') { ev.preventDefault(); applyParam(i.dataset.param); }
    }));
    $('impedance').addEventListener('submit', (ev) => ev.preventDefault());
    $('apply-preset').addEventListener('click', () => send('preset', { name: $('preset').value }));
    $('start').addEventListener('click', () => send('start', { trajectory: $('trajectory').value }));
    $('stop-therapy').addEventListener('click', () => send('stop_therapy'));
    $('tare').addEventListener('click', () => send('tare'));
    // The stop acts on the press (pointerdown: a finger or the mouse going down), not on the release
    // that makes a click; a keyboard or assistive activation (Enter, Space, a screen reader) has no
    // press and sends on its click, whose detail (the pointer's click count) is 0.
    // The press time, epoch ms, is kept for the browser test (docs/design.md, "pneubot_console").
    $('stop').addEventListener('pointerdown', (ev) => {
      if (ev.button !== 0) return;
      window.pneubotStopPressedAt = performance.timeOrigin + ev.timeStamp;
      send('stop');
    });
    $('stop').addEventListener('click', (ev) => {
      if (ev.detail > 0) return;              // a pointer's click: its press was sent on pointerdown
      window.pneubotStopPressedAt = Date.now();
      send('stop');
    });
    $('reset').addEventListener('click', openReset);
    $('reset-dialog').addEventListener('close', () => {
      const dlg = $('reset-dialog');
      if (dlg.returnValue === 'confirm') send('reset', { confirm: dlg.dataset.reason });
      else showAnswer(null, 'reset cancelled');
    });
    $('refresh-sessions').addEventListener('click', loadSessions);
  }

  function openReset() {
    const sf = state.last && state.last.safety;
    if (!sf) return;
    const dlg = $('reset-dialog');
    dlg.dataset.reason = sf.reason;
    $('reset-reason').textContent = sf.reason || '(no reason given)';
    dlg.returnValue = '';
    dlg.showModal();
  }

  // ---------------------------------------------------------------- sessions
  function api(path) {
    return fetch(path + (TOKEN ? (path.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(TOKEN) : ''))
      .then((r) => (r.ok ? r.json() : r.text().then((t) => { throw new Error(t); })));
  }

  function loadSessions() {
    api('/api/sessions').then((data) => {
      const body = document.querySelector('#sessions-table tbody');
      body.textContent = '';
      for (const s of data.sessions) {
        const tr = document.createElement('tr');
        const dur = s.duration_s === null || s.duration_s === undefined ? 'open' : `${Math.round(s.duration_s)} s`;
        for (const v of [s.patient_id || '–', (s.start || '').replace('T', ' ').slice(0, 19), dur]) {
          const td = document.createElement('td'); td.textContent = v; tr.appendChild(td);
        }
        const td = document.createElement('td');
        if (s.report) {
          const b = document.createElement('button');
          b.type = 'button'; b.className = 'small'; b.textContent = 'Report';
          b.setAttribute('aria-label', `Report of ${s.name}`);
          b.addEventListener('click', () => showReport(s.name));
          td.appendChild(b);
        } else td.textContent = 'no report';
        tr.appendChild(td);
        body.appendChild(tr);
      }
      if (!data.sessions.length) body.innerHTML = '<tr><td colspan="4">no recorded sessions</td></tr>';
    }).catch((e) => showAnswer(false, `sessions: ${e.message}`));
  }

  function showReport(name) {
    api(`/api/sessions/${encodeURIComponent(name)}/report`).then((r) => {
      const box = $('report');
      box.textContent = '';
      const h = document.createElement('h2'); h.textContent = `Report: ${name}`; box.appendChild(h);
      const dl = document.createElement('dl');
      for (const [k, v] of Object.entries(r.numbers)) {
        if (typeof v === 'object') continue;
        const dt = document.createElement('dt'); dt.textContent = k;
        const dd = document.createElement('dd'); dd.textContent = typeof v === 'number' ? Number(v.toPrecision(4)) : v;
        dl.append(dt, dd);
      }
      box.appendChild(dl);
      for (const f of r.figures) {
        const img = document.createElement('img');
        img.alt = `${name}: ${f}`;
        img.src = `/api/sessions/${encodeURIComponent(name)}/files/${encodeURIComponent(f)}` +
          (TOKEN ? '?token=' + encodeURIComponent(TOKEN) : '');
        box.appendChild(img);
      }
    }).catch((e) => showAnswer(false, `report: ${e.message}`));
  }

  bind();
  connect();
  loadSessions();
}());
