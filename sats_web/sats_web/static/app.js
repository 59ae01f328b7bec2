// sats ground station page: plain JavaScript, no build step, no outside resources.
// Talks to sats-station over one WebSocket (/ws); e-stop also goes over plain HTTP
// (POST /api/estop), which needs nothing, so it works even when the WebSocket is down.
// The e-stop is wired up first, before anything that reads the URL, the token or the
// station's answers: nothing after it can keep the button and the keys from sending.
'use strict';

(() => {
  const $ = (id) => document.getElementById(id);
  const HISTORY_KEEP_S = 600;  // what the station keeps (sats_web/history.py), and so the page
  // A history row: [time_s (station wall clock), speed, distance, path_error, command_velocity,
  // armed, stopped, stop_reason, alarms], as GET /api/history sends them.
  const H = { t: 0, speed: 1, distance: 2, path_error: 3, command_velocity: 4, armed: 5, stopped: 6, stop_reason: 7, alarms: 8 };
  const STALE_S = 1.0;
  const TOKEN_KEY = 'sats-station-token';

  const state = {
    schema: null,
    ws: null,
    trusted: false,
    nextId: 1,
    pending: new Map(),      // request id -> resolve(reply)
    pushWaiters: new Map(),  // request id -> handler(push_result)
    rows: new Map(),         // car -> {tr, cells, diag: Map}
    plots: new Map(),        // car -> {canvas, label}
    history: new Map(),      // car -> [row, ...] (H above), oldest first
    historyLoaded: null,     // what GET /api/history gave on the last connect
    serverNow: 0,            // the station's clock in the latest status frame
    plotWindowS: 30,
    paused: false,
    pausedAt: 0,
    alarmSince: new Map(),   // car -> Map(bit -> {t, seen}): when each alarm on now was raised
    alarmLast: new Map(),    // car -> Map(bit -> [from, to]): its last episode that ended
    values: null,            // the selected cars' parameters and commands, as last read
    readSeq: 0,
    selectionKey: '',
    lastStatusAt: 0,
    statusCount: 0,
    estopsInFlight: 0,       // HTTP e-stops sent and not answered yet
    lastEstop: null,         // the latest e-stop's report: what each path did
    auditKey: '',
    armChallenge: null,
    armTimer: null,
  };

  // Helpers ------------------------------------------------------------------------------
  const el = (tag, attrs = {}, ...children) => {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (k === 'class') node.className = v;
      else if (k === 'text') node.textContent = v;
      else node.setAttribute(k, v);
    }
    for (const c of children) node.append(c);
    return node;
  };
  const fmt = (x, digits = 2) => (x === null || x === undefined || !Number.isFinite(x) ? '—' : x.toFixed(digits));
  const clock = (t_s) => new Date(t_s === undefined ? Date.now() : t_s * 1000).toLocaleTimeString();
  const token = () => $('token').value.trim();
  // Status arrives at 10 Hz: write to the DOM only what changed (less layout work).
  const setText = (node, text) => { if (node.textContent !== text) node.textContent = text; };
  const setClass = (node, name) => { if (node.className !== name) node.className = name; };

  function showBanner(text, kind = '') {
    const b = $('banner');
    b.textContent = text;
    b.className = kind;
    b.hidden = false;
  }

  function setConn(kind, text) {
    const c = $('conn');
    if (c.className !== 'badge ' + kind) c.className = 'badge ' + kind;
    if (c.textContent !== text) c.textContent = text;
  }

  // E-stop: at all times, both paths at once ------------------------------------------------
  // The token only changes what the station logs (it stops for anyone), so it is sent in
  // JSON, which can carry any text, never in a header (a header must be ISO-8859-1: a
  // typographic quote makes fetch refuse it, and é reaches the station as a byte that is not
  // UTF-8); and cut to this length, so that the request stays small.
  const ESTOP_TOKEN_CHARS = 256;
  const ESTOP_REPLY_TIMEOUT_MS = 3000;
  const KEEPALIVE_ESTOPS = 4;  // keepalive requests share a 64 KiB quota: the rest go plainly

  function estopToken() {
    try {
      const t = String($('token').value).trim();
      return t.length > ESTOP_TOKEN_CHARS ? t.slice(0, ESTOP_TOKEN_CHARS) : t;
    } catch (err) {
      return '';
    }
  }

  function wsReply(id, timeoutMs) {
    return new Promise((resolve) => {
      const timer = setTimeout(() => {
        state.pending.delete(id);
        resolve({ ok: false, error: `no answer in ${timeoutMs / 1000} s` });
      }, timeoutMs);
      state.pending.set(id, (msg) => { clearTimeout(timer); resolve(msg); });
    });
  }

  // Sends first, on both paths, then shows what each did (nothing before the sends can throw).
  function estop(source) {
    const t = estopToken();
    const body = { source, ...(t ? { token: t } : {}) };
    const report = { source, at: Date.now(), sent: false, ws: 'unsent', wsText: 'not connected', http: 'unsent', httpText: '' };
    state.lastEstop = report;
    const ws = state.ws;
    try {
      if (ws && ws.readyState === WebSocket.OPEN) {
        const id = state.nextId++;
        ws.send(JSON.stringify({ op: 'estop', id, ...body }));
        report.ws = 'sending';
        report.wsText = '';
        report.sent = true;
        wsReply(id, ESTOP_REPLY_TIMEOUT_MS).then((msg) => {
          report.ws = msg.ok ? 'ok' : 'failed';
          report.wsText = msg.ok ? '' : String(msg.error || 'refused');
          showEstop(report);
        });
      }
    } catch (err) {
      report.ws = 'failed';
      report.wsText = String(err);
    }
    try {
      const keepalive = state.estopsInFlight < KEEPALIVE_ESTOPS;
      const sent = fetch('/api/estop', { method: 'POST', keepalive, body: JSON.stringify(body) });
      state.estopsInFlight += 1;
      report.http = 'sending';
      report.sent = true;
      sent
        .then((r) => {
          if (!r.ok) throw new Error('HTTP ' + r.status);
          report.http = 'ok';
          report.httpText = '';
        })
        .catch((err) => {
          report.http = 'failed';
          report.httpText = String(err);
        })
        .finally(() => {
          state.estopsInFlight -= 1;
          showEstop(report);
        });
    } catch (err) {
      report.http = 'failed';
      report.httpText = String(err);
    }
    // Only now the page itself.
    showEstop(report);
    const btn = $('estop');
    btn.classList.add('flash');
    setTimeout(() => btn.classList.remove('flash'), 300);
    if ($('arm-dialog').open) closeArm();
  }

  const PATH_TEXT = { ok: 'got through', sending: 'sending…', failed: 'FAILED', unsent: 'not sent' };
  function showEstop(report) {
    if (report !== state.lastEstop) return;  // a later e-stop is on show
    try {
      renderEstop(report);
    } catch (err) {
      showBanner('E-stop sent; its report could not be shown: ' + err, 'bad');
    }
  }

  function renderEstop(report) {
    const box = $('estop-report');
    const paths = [['ws', 'WebSocket'], ['http', 'HTTP']];
    for (const [key, name] of paths) {
      const node = $('estop-' + key);
      const why = report[key + 'Text'];
      node.dataset.state = report[key];
      node.textContent = `${name}: ${PATH_TEXT[report[key]]}${why ? ' (' + why + ')' : ''}`;
    }
    const states = [report.ws, report.http];
    const when = clock(report.at / 1000) + ' (' + report.source + ')';
    let title;
    if (states.includes('ok')) title = 'E-stop sent at ' + when + ': the station has it';
    else if (states.includes('sending')) title = 'E-stop sent at ' + when + ': waiting for the station';
    else if (report.sent) title = 'E-STOP NOT CONFIRMED at ' + when + ': the station did not answer, stop the cars by hand';
    else title = 'E-STOP NOT SENT at ' + when + ': the station is unreachable, stop the cars by hand';
    $('estop-title').textContent = title;
    box.dataset.state = states.includes('ok') ? 'ok' : states.includes('sending') ? 'sending' : 'failed';
    box.hidden = false;
  }

  // On press, as a physical e-stop: a mouse click's release comes ~100 ms after the press.
  // The click that follows the press is not sent again; a keyboard "click" (Enter) still is.
  let pressedAt = -Infinity;
  $('estop').addEventListener('pointerdown', (e) => {
    if (e.button !== 0) return;
    pressedAt = performance.now();
    estop('button');
  });
  $('estop').addEventListener('click', () => {
    if (performance.now() - pressedAt > 1000) estop('button');
  });

  function isTextEntry(node) {
    if (!node || node.isContentEditable) return Boolean(node && node.isContentEditable);
    if (node.tagName === 'TEXTAREA' || node.tagName === 'SELECT') return true;
    if (node.tagName === 'INPUT') return !['checkbox', 'radio', 'button', 'submit', 'reset'].includes(node.type);
    return false;
  }
  const isSpace = (e) => e.code === 'Space' || e.key === ' ';
  // Escape stops everywhere, Space everywhere but while typing in a text field. Captured
  // before anything else on the page sees the key.
  document.addEventListener('keydown', (e) => {
    if (e.key === 'Escape' || (isSpace(e) && !isTextEntry(e.target))) {
      e.preventDefault();
      e.stopPropagation();
      if (!e.repeat) estop(e.key === 'Escape' ? 'key Escape' : 'key Space');
    }
  }, true);
  document.addEventListener('keyup', (e) => {
    if (isSpace(e) && !isTextEntry(e.target)) e.preventDefault(); // no button "click" on Space
  }, true);
  window.satsStation = { state, estop }; // for the browser tests and the console

  // Token: typed in, or passed once in the URL fragment (#token=...), kept for this tab only.
  // A link can hold anything (a planted one too): whatever it holds is only ever text in the
  // field, it is never needed to stop, and a fragment that is not valid percent-encoding is
  // taken as it is.
  (function initToken() {
    try {
      const m = location.hash.match(/(?:^#|&)token=([^&]*)/);
      if (m) {
        let given = m[1];
        try { given = decodeURIComponent(given); } catch (err) { /* as it is */ }
        history.replaceState(null, '', location.pathname + location.search);
        sessionStorage.setItem(TOKEN_KEY, given);
      }
      $('token').value = sessionStorage.getItem(TOKEN_KEY) || '';
    } catch (err) {
      $('token-state').textContent = 'token not restored: ' + err;
    }
  })();
  $('token').addEventListener('change', () => {
    try { sessionStorage.setItem(TOKEN_KEY, token()); } catch (err) { /* this tab only, then */ }
    checkToken();
  });

  // WebSocket -------------------------------------------------------------------------------
  function connect() {
    const ws = new WebSocket((location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws');
    state.ws = ws;
    setConn('warn', 'connecting…');
    ws.onopen = () => {
      setConn('ok', 'connected');
      if (token()) checkToken();
      loadHistory();
    };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (err) { return; }
      handle(msg);
    };
    ws.onclose = () => {
      setConn('bad', 'disconnected: retrying');
      for (const resolve of state.pending.values()) resolve({ ok: false, error: 'connection lost' });
      state.pending.clear();
      setTimeout(connect, 1000);
    };
  }

  function request(op, fields = {}) {
    return new Promise((resolve) => {
      const ws = state.ws;
      if (!ws || ws.readyState !== WebSocket.OPEN) {
        resolve({ ok: false, error: 'not connected to the station' });
        return;
      }
      const id = state.nextId++;
      state.pending.set(id, resolve);
      ws.send(JSON.stringify({ op, id, token: token(), ...fields }));
    });
  }

  function handle(msg) {
    if (msg.type === 'hello') {
      state.trusted = Boolean(msg.trusted);
      if (!state.trusted) showBanner('This page is not served by the station it talks to: e-stop only.', 'bad');
    } else if (msg.type === 'status') {
      renderStatus(msg);
    } else if (msg.type === 'reply') {
      const resolve = state.pending.get(msg.id);
      if (resolve) {
        state.pending.delete(msg.id);
        resolve(msg);
      }
    } else if (msg.type === 'push_result') {
      const handler = state.pushWaiters.get(msg.id);
      if (handler) {
        state.pushWaiters.delete(msg.id);
        handler(msg);
      }
    } else if (msg.type === 'audit') {
      // A batch (the master publishes at most 5 a second); the latest e-stop or arm shows.
      for (const e of msg.entries || []) {
        if (e.operation === 'estop') showBanner('E-stop by ' + e.who + ' at ' + clock(e.time_s), 'bad');
        else if (e.operation === 'arm' && e.ok) showBanner('Armed by ' + e.who + ' at ' + clock(e.time_s));
        // Another client's push (or ours) changed what the cars run: read them again.
        if (e.operation === 'push' || e.operation === 'update-param') scheduleRead(300);
      }
    }
  }

  async function checkToken() {
    if (!token()) {
      $('token-state').textContent = '';
      return;
    }
    const r = await request('auth');
    $('token-state').textContent = r.ok ? 'token accepted' : 'token refused: ' + (r.error || '');
  }

  // Status ----------------------------------------------------------------------------------
  function renderStatus(msg) {
    state.lastStatusAt = performance.now();
    state.statusCount += 1;
    const m = $('master');
    setText(m, msg.master_on ? 'master: ARMED' : 'master: E-STOPPED');
    setClass(m, 'badge ' + (msg.master_on ? 'ok' : 'bad'));
    const now = Number.isFinite(msg.time_s) ? msg.time_s : Date.now() / 1000;
    state.serverNow = now;
    const placed = new Map(((msg.map && msg.map.cars) || []).map((p) => [p.name, p]));
    const seen = new Set();
    for (const car of msg.cars) {
      seen.add(car.name);
      addLive(car, now);
      renderRow(car, placed.get(car.name));
      if (!state.paused) drawPlot(car.name, now);
    }
    // A newly discovered car: put the rows (and plots) back in the server's order (bb2 < bb10).
    if (msg.cars.some((car) => state.rows.get(car.name).isNew)) {
      for (const car of msg.cars) {
        const row = state.rows.get(car.name);
        row.isNew = false;
        $('cars').tBodies[0].append(row.tr);
        $('plots').append(state.plots.get(car.name).canvas.parentNode);
      }
    }
    for (const [name, row] of state.rows) {
      if (!seen.has(name)) {
        row.tr.remove();
        state.rows.delete(name);
        const plot = state.plots.get(name);
        if (plot) plot.canvas.parentNode.remove();
        state.plots.delete(name);
      }
    }
    $('no-cars').hidden = msg.cars.length > 0;
    setText($('car-count'), msg.cars.length ? `(${msg.cars.length})` : '');
    renderAudit(msg.audit || [], msg.audit_counts);
    renderMonitor(msg.monitor);
    updateTargets();
    // The map (map.js) draws from the same frame; it shares nothing else with this file.
    try {
      window.dispatchEvent(new CustomEvent('sats-status', { detail: msg }));
    } catch (err) { /* the map's own problem */ }
  }

  // History: the station's last 10 minutes on connect, then every status frame --------------
  const num = (x) => (x === null || x === undefined ? NaN : Number(x));
  function reasonCode(name) {
    const reasons = (state.schema && state.schema.reasons) || {};
    for (const [code, text] of Object.entries(reasons)) if (text === name) return Number(code);
    return NaN;
  }

  function addLive(car, now) {
    if (car.last_heard_s === null || car.last_heard_s === undefined) return;  // never heard
    const t = now - car.last_heard_s;  // when the station got this status
    const rows = state.history.get(car.name) || [];
    const last = rows[rows.length - 1];
    if (last && t <= last[H.t] + 0.05) return;  // the same status again
    const row = [t, num(car.speed), num(car.distance), num(car.path_error), NaN,
      car.armed ? 1 : 0, car.stopped ? 1 : 0, reasonCode(car.reason), car.alarms || 0];
    trackAlarms(car.name, row, last);
    rows.push(row);
    if (rows[0][H.t] < now - HISTORY_KEEP_S - 30) {
      const cut = rows.findIndex((r) => r[H.t] >= now - HISTORY_KEEP_S);
      rows.splice(0, cut < 0 ? rows.length : cut);
    }
    state.history.set(car.name, rows);
  }

  // When each alarm that is on now was raised (bit by bit), from the rows as they come.
  function trackAlarms(name, row, prev) {
    if (!state.alarmSince.has(name)) state.alarmSince.set(name, new Map());
    if (!state.alarmLast.has(name)) state.alarmLast.set(name, new Map());
    const since = state.alarmSince.get(name);
    const ended = state.alarmLast.get(name);
    const bits = row[H.alarms] | 0;
    const before = prev ? prev[H.alarms] | 0 : 0;
    for (let i = 0; i < 32; i++) {
      const on = (bits >>> i) & 1;
      const was = (before >>> i) & 1;
      if (on && !was) since.set(i, { t: row[H.t], seen: Boolean(prev) });
      else if (!on && was && since.has(i)) {
        ended.set(i, [since.get(i).t, row[H.t]]);
        since.delete(i);
      }
    }
  }

  async function loadHistory() {
    try {
      const reply = await fetch('/api/history', { cache: 'no-store' });
      if (!reply.ok) throw new Error('HTTP ' + reply.status);
      const buf = await reply.arrayBuffer();
      const size = new DataView(buf).getUint32(0, true);
      const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, size)));
      const base = Math.ceil((4 + size) / 8) * 8;
      const width = header.fields.length;
      const column = header.fields.map((f) => H[f]);
      let samples = 0;
      const counts = {};
      for (const car of header.cars) {
        const t = new Float64Array(buf, base + car.t_offset, car.count);
        const v = new Float32Array(buf, base + car.v_offset, car.count * width);
        const rows = new Array(car.count);
        for (let i = 0; i < car.count; i++) {
          const row = [t[i], NaN, NaN, NaN, NaN, NaN, NaN, NaN, NaN];
          for (let j = 0; j < width; j++) if (column[j] !== undefined) row[column[j]] = v[i * width + j];
          rows[i] = row;
        }
        const lastT = car.count ? t[car.count - 1] : -Infinity;
        const live = (state.history.get(car.name) || []).filter((r) => r[H.t] > lastT + 0.05);
        const all = rows.concat(live);
        state.history.set(car.name, all);
        state.alarmSince.delete(car.name);
        state.alarmLast.delete(car.name);
        all.forEach((row, i) => trackAlarms(car.name, row, i ? all[i - 1] : null));
        samples += car.count;
        counts[car.name] = car.count;
      }
      state.historyLoaded = { at: Date.now(), cars: header.cars.length, samples, counts };
      setText($('plots-note'), `(${samples} samples of ${header.cars.length} car${header.cars.length === 1 ? '' : 's'} from the station's last 10 min)`);
      redrawPlots();
    } catch (err) {
      setText($('plots-note'), '(history not loaded: ' + err + ')');
    }
  }

  // The station's string-stability monitor (sats_car_ros.station.StringMonitor) -------------
  function renderMonitor(mon) {
    if (!mon) return;
    const badge = $('monitor-state');
    const text = mon.alarm ? 'ALARM: string unstable' : mon.state;
    setText(badge, text);
    setClass(badge, 'badge ' + (mon.alarm ? 'bad' : mon.state === 'unstable' ? 'warn' : mon.state === 'stable' ? 'ok' : ''));
    setText($('monitor-detail'), mon.detail || '');
    setText($('monitor-amplification'), mon.amplification === null ? '—' : '×' + fmt(mon.amplification));
    setText($('monitor-spread'), fmt(mon.velocity_spread_mps));
    setText($('monitor-utilisation'), fmt(mon.utilisation));
    setText($('monitor-window'), mon.window_s === undefined ? '' : String(mon.window_s));
    const key = JSON.stringify([mon.cars, mon.speed_peaks_mps, mon.gains, mon.spacing_error_peak_m, mon.suspect]);
    const body = $('monitor').tBodies[0];
    if (body.dataset.key === key) return;
    body.dataset.key = key;
    body.replaceChildren();
    const first = mon.cars.indexOf(mon.judged_from);
    const tolerance = mon.tolerance === undefined ? 0.1 : mon.tolerance;
    mon.cars.forEach((car, i) => {
      const gain = first >= 0 && i > first ? mon.gains[i - first - 1] : null;
      const spacing = i > 0 ? mon.spacing_error_peak_m[i - 1] : null;
      const gainCell = el('td', { class: 'num' + (gain !== null && gain > 1 + tolerance ? ' amplifies' : ''), text: gain === null ? '—' : '×' + fmt(gain) });
      const tr = el('tr', { 'data-car': car, class: car === mon.suspect ? 'suspect' : '' },
        el('td', { text: car }),
        el('td', { class: 'num', text: fmt(mon.speed_peaks_mps[i]) }),
        gainCell,
        el('td', { class: 'num', text: spacing === null || spacing === undefined ? '—' : fmt(spacing) }));
      body.append(tr);
    });
  }

  const CELL_LABELS = { name: 'car', state: 'state', why: 'why', speed: 'speed m/s', distance: 'distance m', path_error: 'path error m', alarms: 'alarms', diag: 'diagnostics', heard: 'last heard' };

  function renderRow(car, placement) {
    let row = state.rows.get(car.name);
    if (!row) {
      const pick = el('input', { type: 'checkbox', class: 'pick', 'data-car': car.name, title: 'include ' + car.name });
      pick.addEventListener('change', updateTargets);
      const cells = {};
      const tr = el('tr', { 'data-car': car.name });
      tr.append(el('td', {}, pick));
      for (const key of ['name', 'state', 'why', 'speed', 'distance', 'path_error', 'alarms', 'diag', 'heard']) {
        const numeric = ['speed', 'distance', 'path_error'].includes(key);
        cells[key] = el('td', { class: (numeric ? 'num ' : '') + 'c-' + key, 'data-label': CELL_LABELS[key] });
        tr.append(cells[key]);
      }
      cells.name.textContent = car.name;
      // Path error: the car's own estimate, and in the simulator the truth beside it.
      const peCar = el('span', { class: 'pe-car' });
      const peTruth = el('span', { class: 'pe-truth' });
      cells.path_error.append(peCar, peTruth);
      row = { tr, cells, pick, diag: new Map(), peCar, peTruth };
      state.rows.set(car.name, row);
      $('cars').tBodies[0].append(tr);
      row.isNew = true;
    }
    const c = row.cells;
    setText(c.state, car.armed ? 'ARMED' : 'STOPPED');
    setClass(c.state, 'c-state state ' + (car.armed ? 'armed' : 'stopped') + (car.latched ? ' latched' : ''));
    // The controller's detail often starts with the reason already ("e-stop: ...").
    const why = !car.detail ? car.reason : car.detail.startsWith(car.reason) ? car.detail : car.reason + ': ' + car.detail;
    setText(c.why, car.armed ? '' : why);
    setText(c.speed, fmt(car.speed));
    setText(c.distance, fmt(car.distance));
    renderPathError(row, car, placement);
    renderAlarms(c.alarms, car.alarms, car.name);
    renderDiagnostics(row, car.diagnostics || {});
    const heard = car.last_heard_s;
    setText(c.heard, heard === null ? 'never' : heard < 10 ? heard.toFixed(1) + ' s ago' : Math.round(heard) + ' s ago');
    row.tr.classList.toggle('stale', heard === null || heard > STALE_S);
  }

  function renderPathError(row, car, placement) {
    const own = Number.isFinite(car.path_error);
    setText(row.peCar, own ? fmt(car.path_error) : '—');
    row.peCar.title = own ? "the car's own estimate: its GPS fix against the path it follows"
      : 'this car follows the car ahead, not a path';
    const truth = placement && placement.truth && placement.truth.path_error_m;
    const text = truth === undefined || truth === null ? '' : 'truth ' + fmt(truth);
    setText(row.peTruth, text);
    row.peTruth.title = text ? "the simulator's truth: the car's real distance from the path" : '';
    row.peCar.dataset.source = own ? 'car' : 'none';
  }

  function renderAlarms(cell, bits, car) {
    const since = state.alarmSince.get(car) || new Map();
    const ended = state.alarmLast.get(car) || new Map();
    const key = String(bits) + JSON.stringify([...since]) + JSON.stringify([...ended]);
    if (cell.dataset.key === key) return;
    cell.dataset.key = key;
    cell.replaceChildren();
    const names = (state.schema && state.schema.alarms) || {};
    const label = (i) => {
      for (const [name, bit] of Object.entries(names)) if (bit === 2 ** i) return name.replaceAll('_', ' ');
      return '0x' + (2 ** i).toString(16);
    };
    for (let i = 0; i < 32; i++) {
      if (!((bits >>> i) & 1)) continue;
      const s = since.get(i);
      const when = s ? (s.seen ? '' : '≤ ') + clock(s.t) : '';
      const chip = el('span', { class: 'alarm', 'data-bit': String(i), title: s ? (s.seen ? 'raised at ' : 'on since before ') + clock(s.t) : '' },
        label(i), ...(when ? [el('small', { text: ' since ' + when })] : []));
      cell.append(chip);
    }
    if (!bits) cell.append('none');
    // The last episode of each alarm that has ended, small, so a 2 s alarm is not missed.
    const past = [...ended].filter(([i]) => !((bits >>> i) & 1));
    if (past.length) {
      const [i, [from, to]] = past.reduce((a, b) => (b[1][1] > a[1][1] ? b : a));
      cell.append(el('div', { class: 'alarm-past', text: `last: ${label(i)} ${clock(from)}–${clock(to)}` }));
    }
  }

  function renderDiagnostics(row, diagnostics) {
    const cell = row.cells.diag;
    cell.classList.add('diag');
    for (const component of Object.keys(diagnostics).sort()) {
      const values = diagnostics[component];
      let part = row.diag.get(component);
      if (!part) {
        const dot = el('span', { text: '● ' });
        const summary = el('summary', {}, dot, el('span'));
        const dl = el('dl');
        const details = el('details', {}, summary, dl);
        cell.append(el('div', {}, details));
        part = { dot, text: summary.lastChild, dl, key: '' };
        row.diag.set(component, part);
      }
      const key = JSON.stringify(Object.entries(values).filter(([k]) => k !== '_time_s'));
      if (key === part.key) continue;
      part.key = key;
      part.dot.className = 'lvl-' + (values._level || '0');
      part.text.textContent = component + ': ' + (values._message || '');
      part.dl.replaceChildren();
      for (const [k, v] of Object.entries(values)) {
        if (k.startsWith('_')) continue;
        part.dl.append(el('dt', { text: k }), el('dd', { text: v }));
      }
    }
    if (!row.diag.size) cell.textContent = '—';
    else if (cell.firstChild && cell.firstChild.nodeType === Node.TEXT_NODE) cell.firstChild.remove();
  }

  function renderAudit(entries, counts) {
    if (counts) {
      setText($('audit-counts'), `since the start: ${counts.estop} e-stops, ${counts.refused} refused, ` +
        `${counts.other} other; ${counts.not_listed} only counted (over 20 a second)`);
    }
    const last = entries[entries.length - 1];
    const key = entries.length + ':' + (last ? last.time_s : '');
    if (key === state.auditKey) return;
    state.auditKey = key;
    const list = $('audit');
    list.replaceChildren();
    for (const e of [...entries].reverse()) {
      const summary = e.operation === 'summary';
      const outcome = summary ? '' : e.ok ? '  ok' : '  REFUSED';
      const text = `${clock(e.time_s)}  ${e.operation}${outcome}  by ${e.who}${e.detail ? '  — ' + e.detail : ''}`;
      list.append(el('li', { class: summary ? 'summary' : e.ok ? 'ok' : 'refused', text }));
    }
  }

  // Plots (canvas, drawn by hand), paused and exported as PNG or CSV ---------------------------
  function download(blob, name) {
    const url = URL.createObjectURL(blob);
    const a = el('a', { href: url, download: name });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 5000);
  }
  const stampName = () => new Date().toISOString().replace(/[:.]/g, '-').slice(0, 19);

  const CSV_HEADER = 'car,time_utc,time_s,speed_mps,distance_m,path_error_m,command_velocity_mps,armed,stopped,stop_reason,alarms';
  function csvRows(name) {
    const cell = (x) => (Number.isFinite(x) ? String(Math.round(x * 1e4) / 1e4) : '');
    return (state.history.get(name) || []).map((r) => [name, new Date(r[H.t] * 1000).toISOString(), r[H.t].toFixed(3),
      cell(r[H.speed]), cell(r[H.distance]), cell(r[H.path_error]), cell(r[H.command_velocity]),
      cell(r[H.armed]), cell(r[H.stopped]), cell(r[H.stop_reason]), cell(r[H.alarms])].join(','));
  }
  function exportCsv(names) {
    const lines = [CSV_HEADER];
    for (const name of names) lines.push(...csvRows(name));
    const what = names.length === 1 ? names[0] : 'all';
    download(new Blob([lines.join('\n') + '\n'], { type: 'text/csv' }), `sats-${what}-${stampName()}.csv`);
  }
  function exportPng(name) {
    const canvas = state.plots.get(name).canvas;
    canvas.toBlob((blob) => { if (blob) download(blob, `sats-${name}-${stampName()}.png`); }, 'image/png');
  }

  function redrawPlots() {
    const now = state.paused ? state.pausedAt : state.serverNow;
    for (const name of state.plots.keys()) drawPlot(name, now);
  }

  $('plot-window').addEventListener('change', (e) => {
    state.plotWindowS = Number(e.target.value) || 30;
    redrawPlots();
  });
  $('plot-pause').addEventListener('click', () => {
    state.paused = !state.paused;
    state.pausedAt = state.serverNow;
    const b = $('plot-pause');
    b.textContent = state.paused ? 'Resume' : 'Pause';
    b.setAttribute('aria-pressed', String(state.paused));
    redrawPlots();
  });
  $('plot-csv-all').addEventListener('click', () => exportCsv([...state.history.keys()]));

  // The first row at or after t (rows are in time order).
  function firstAt(rows, t) {
    let lo = 0;
    let hi = rows.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (rows[mid][H.t] < t) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  function drawPlot(name, now) {
    let plot = state.plots.get(name);
    if (!plot) {
      const canvas = el('canvas', { 'data-car': name });
      const png = el('button', { type: 'button', class: 'small', 'data-export': 'png', title: 'this plot as a PNG', text: 'PNG' });
      const csv = el('button', { type: 'button', class: 'small', 'data-export': 'csv', title: "this car's last 10 minutes as CSV", text: 'CSV' });
      png.addEventListener('click', () => exportPng(name));
      csv.addEventListener('click', () => exportCsv([name]));
      const box = el('div', { class: 'plot', 'data-car': name }, canvas, el('div', { class: 'plot-buttons' }, png, csv));
      $('plots').append(box);
      plot = { canvas };
      state.plots.set(name, plot);
    }
    const canvas = plot.canvas;
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth || 380;
    const h = canvas.clientHeight || 160;
    if (canvas.width !== Math.round(w * ratio)) canvas.width = Math.round(w * ratio);
    if (canvas.height !== Math.round(h * ratio)) canvas.height = Math.round(h * ratio);
    const g = canvas.getContext('2d');
    g.setTransform(ratio, 0, 0, ratio, 0, 0);
    // An opaque background: the PNG export then looks as the page does.
    g.fillStyle = getComputedStyle(canvas).getPropertyValue('--plot-bg').trim() || '#fff';
    g.fillRect(0, 0, w, h);
    const span = state.plotWindowS;
    const all = state.history.get(name) || [];
    const pad = { l: 40, r: 40, t: 22, b: 18 };
    const pw = w - pad.l - pad.r;
    const ph = h - pad.t - pad.b;
    // At most about two points per pixel: 10 minutes are 6000 rows.
    const from = firstAt(all, now - span);
    const to = firstAt(all, now + 1e-6);
    const step = Math.max(1, Math.floor((to - from) / (2 * Math.max(pw, 1))));
    const data = [];
    for (let i = from; i < to; i += step) data.push(all[i]);
    if (to > from && data[data.length - 1] !== all[to - 1]) data.push(all[to - 1]);
    const speeds = data.map((d) => d[H.speed]).filter(Number.isFinite);
    const dists = data.map((d) => d[H.distance]).filter(Number.isFinite);
    const sRange = [Math.min(0, ...speeds), Math.max(0.5, ...speeds) * 1.1];
    const dRange = [0, Math.max(1, ...dists) * 1.1];
    const x = (t) => pad.l + pw * (1 - (now - t) / span);
    const y = (v, [lo, hi]) => pad.t + ph * (1 - (v - lo) / (hi - lo || 1));
    const ink = getComputedStyle(canvas).getPropertyValue('--plot-ink').trim() || '#6b7280';

    g.font = '11px system-ui, sans-serif';
    g.strokeStyle = '#e3e6ec';
    g.fillStyle = ink;
    g.lineWidth = 1;
    for (let i = 0; i <= 4; i++) {
      const yy = pad.t + (ph * i) / 4;
      g.beginPath(); g.moveTo(pad.l, yy); g.lineTo(pad.l + pw, yy); g.stroke();
      g.textAlign = 'right';
      g.fillText((sRange[1] - ((sRange[1] - sRange[0]) * i) / 4).toFixed(1), pad.l - 4, yy + 4);
      g.textAlign = 'left';
      g.fillText((dRange[1] - ((dRange[1] - dRange[0]) * i) / 4).toFixed(1), pad.l + pw + 4, yy + 4);
    }
    g.textAlign = 'center';
    const tick = span <= 30 ? 10 : span <= 120 ? 30 : 120;
    const label = (sec) => (sec >= 60 ? `-${sec / 60} min` : `-${sec} s`);
    for (let sec = 0; sec <= span; sec += tick) g.fillText(sec ? label(sec) : 'now', x(now - sec), h - 4);

    // Stopped stretches, shaded: where a car stood still on a stop is visible at a glance.
    g.fillStyle = 'rgba(197, 34, 31, 0.10)';
    for (let i = 0; i < data.length; i++) {
      if (data[i][H.armed] === 0 && data[i][H.stopped] === 1) {
        const x0 = x(data[i][H.t]);
        const x1 = i + 1 < data.length ? x(data[i + 1][H.t]) : x(now);
        g.fillRect(Math.max(pad.l, x0), pad.t, Math.max(1, Math.min(pad.l + pw, x1) - Math.max(pad.l, x0)), ph);
      }
    }

    const line = (index, range, color) => {
      g.strokeStyle = color;
      g.lineWidth = 2;
      g.beginPath();
      let drawing = false;
      for (const d of data) {
        const v = d[index];
        if (!Number.isFinite(v)) { drawing = false; continue; }
        const px = x(d[H.t]);
        const py = y(v, range);
        if (drawing) g.lineTo(px, py); else g.moveTo(px, py);
        drawing = true;
      }
      g.stroke();
    };
    line(H.speed, sRange, '#1a56db');
    line(H.distance, dRange, '#d97706');

    const last = data[data.length - 1] || [0, null, null];
    g.textAlign = 'left';
    g.font = 'bold 12px system-ui, sans-serif';
    g.fillStyle = getComputedStyle(canvas).getPropertyValue('--plot-title').trim() || '#1d2330';
    g.fillText(name + (state.paused ? ' (paused)' : ''), pad.l, 14);
    g.font = '12px system-ui, sans-serif';
    g.fillStyle = '#1a56db';
    g.fillText(`speed ${fmt(last[H.speed])} m/s`, pad.l + 80, 14);
    g.fillStyle = '#d97706';
    g.fillText(`distance ${fmt(last[H.distance])} m`, pad.l + 190, 14);
    canvas.dataset.points = String(data.length);
    canvas.dataset.from = data.length ? data[0][H.t].toFixed(3) : '';
  }

  // Configuration form (generated from /api/schema) -------------------------------------------
  function buildForm(schema) {
    addFields($('fs-command'), schema.command_fields);
    addFields($('fs-params'), schema.parameters);
  }

  function addFields(fieldset, fields) {
    const grid = el('div', { class: 'fields' });
    for (const f of fields) {
      const id = 'f-' + f.name;
      const include = el('input', { type: 'checkbox', class: 'include', 'data-name': f.name, title: 'send ' + f.name });
      const label = el('label', { for: id, text: f.name, title: f.description || f.name });
      let input;
      if (f.kind === 'bool') {
        input = el('input', { type: 'checkbox', id, 'data-kind': f.kind });
        input.checked = Boolean(f.default);
      } else if (f.kind === 'str') {
        input = el('input', { type: 'text', id, 'data-kind': f.kind });
        input.value = f.default;
      } else {
        input = el('input', { type: 'number', id, 'data-kind': f.kind, step: f.kind === 'int' ? '1' : 'any' });
        if (f.low !== null) input.min = f.low;
        if (f.high !== null) input.max = f.high;
        input.value = f.default;
      }
      input.dataset.name = f.name;
      const range = f.low !== null || f.high !== null ? `${f.low ?? '−∞'} … ${f.high ?? '∞'}` : f.kind;
      const hint = el('div', { class: 'range', text: `${range} · default ${f.default === '' ? "''" : f.default}`, title: f.description || '' });
      const now = el('div', { class: 'now', 'aria-live': 'polite' });
      const row = el('div', { class: 'field', 'data-name': f.name, 'data-group': fieldset.id === 'fs-command' ? 'command' : 'parameters' }, include, label, input, hint, now);
      const mark = () => { row.classList.toggle('included', include.checked); renderFieldNow(row); };
      include.addEventListener('change', mark);
      input.addEventListener('input', () => { include.checked = true; mark(); });
      input.addEventListener('change', () => { include.checked = true; mark(); });
      grid.append(row);
    }
    fieldset.append(grid);
  }

  function collectConfig() {
    const config = {};
    const errors = [];
    for (const include of document.querySelectorAll('#config input.include:checked')) {
      const name = include.dataset.name;
      const input = $('f-' + name);
      const kind = input.dataset.kind;
      if (kind === 'bool') config[name] = input.checked;
      else if (kind === 'str') config[name] = input.value;
      else {
        const text = input.value.trim();
        const value = kind === 'int' ? Number.parseInt(text, 10) : Number(text);
        if (text === '' || !Number.isFinite(value)) errors.push(`${name}: not a number`);
        else config[name] = value;
      }
    }
    return { config, errors };
  }

  const selectedCars = () => [...document.querySelectorAll('#cars input.pick:checked')].map((p) => p.dataset.car);

  // What the selected cars run now: read from the cars (GET /api/cars), shown per field --------
  const READ_EVERY_MS = 10000;  // also catches a change made with another tool (ros2 param set)
  let readTimer = null;
  function scheduleRead(delayMs = 150) {
    clearTimeout(readTimer);
    readTimer = setTimeout(readValues, delayMs);
  }
  setInterval(() => { if (selectedCars().length) readValues(); }, READ_EVERY_MS);

  async function readValues() {
    const cars = selectedCars();
    const seq = ++state.readSeq;
    if (!cars.length) {
      state.values = null;
      setText($('values-state'), '');
      renderValues();
      return;
    }
    setText($('values-state'), `reading ${cars.join(', ')}…`);
    let values;
    try {
      const reply = await fetch('/api/cars?cars=' + encodeURIComponent(cars.join(',')), { cache: 'no-store' });
      const body = await reply.json();
      if (!reply.ok) throw new Error(body.error || 'HTTP ' + reply.status);
      values = { cars, time_s: body.time_s, results: body.cars || {} };
    } catch (err) {
      values = { cars, error: String(err), results: {} };
    }
    if (seq !== state.readSeq) return;  // the selection changed meanwhile: a newer read runs
    state.values = values;
    const failed = cars.filter((c) => !values.results[c] || values.results[c].error);
    const why = failed.map((c) => `${c}: ${(values.results[c] && values.results[c].error) || values.error || 'no answer'}`);
    setText($('values-state'), values.error ? 'could not read the cars: ' + values.error
      : `read from ${cars.length - failed.length} of ${cars.length} car${cars.length === 1 ? '' : 's'} at ${clock(values.time_s)}` + (why.length ? ' · ' + why.join(' · ') : ''));
    renderValues();
  }

  const show = (v) => (typeof v === 'number' ? String(Math.round(v * 1e6) / 1e6) : typeof v === 'string' ? JSON.stringify(v) : String(v));
  // {car: value} of one field over the selected cars that have it.
  function fieldValues(row) {
    const out = {};
    const v = state.values;
    if (!v) return out;
    for (const car of v.cars) {
      const r = v.results[car];
      if (!r || r.error) continue;
      const source = row.dataset.group === 'command' ? r.command : r.parameters;
      if (source && Object.prototype.hasOwnProperty.call(source, row.dataset.name)) out[car] = source[row.dataset.name];
    }
    return out;
  }

  function inputValue(input) {
    if (input.dataset.kind === 'bool') return input.checked;
    if (input.dataset.kind === 'str') return input.value;
    const text = input.value.trim();
    return text === '' ? NaN : Number(text);
  }
  const same = (a, b) => (typeof a === 'number' && typeof b === 'number' ? Math.abs(a - b) <= 1e-9 * Math.max(1, Math.abs(a)) : a === b);

  function renderFieldNow(row) {
    const nowCell = row.querySelector('.now');
    const input = row.querySelector('input:not(.include)');
    const included = row.querySelector('input.include').checked;
    const values = fieldValues(row);
    const cars = Object.keys(values);
    const distinct = [];
    for (const v of Object.values(values)) if (!distinct.some((d) => same(d, v))) distinct.push(v);
    row.classList.toggle('differs', distinct.length > 1);
    row.dataset.values = JSON.stringify(values);
    let text = '';
    if (!state.values) text = '';
    else if (!cars.length) text = row.dataset.group === 'command' ? 'now: not sent by this station' : 'now: not read';
    else if (distinct.length > 1) text = 'differs: ' + cars.map((c) => `${c} ${show(values[c])}`).join(' · ');
    else text = 'now ' + show(distinct[0]);
    // A command this station never sent to some of the ticked cars: say so, not only the others'.
    const unsent = row.dataset.group === 'command' && cars.length && state.values
      ? state.values.cars.filter((c) => !(c in values) && state.values.results[c] && !state.values.results[c].error) : [];
    if (unsent.length) text += ` · ${unsent.join(', ')}: not sent by this station`;
    const next = inputValue(input);
    const changes = included && cars.length > 0 && distinct.some((d) => !same(d, next));
    row.classList.toggle('changes', changes);
    if (changes) text += ' → ' + show(next);
    setText(nowCell, text);
  }

  function renderValues() {
    for (const row of document.querySelectorAll('#config .field')) {
      const include = row.querySelector('input.include');
      const input = row.querySelector('input:not(.include)');
      const values = Object.values(fieldValues(row));
      // A field the operator has ticked (or is typing in) keeps the new value; the others show
      // what the first selected car runs.
      if (values.length && !include.checked && document.activeElement !== input) {
        if (input.dataset.kind === 'bool') input.checked = Boolean(values[0]);
        else input.value = String(values[0]);
      }
      renderFieldNow(row);
    }
  }

  function updateTargets() {
    const cars = selectedCars();
    const key = cars.join(',');
    if (key !== state.selectionKey) {
      state.selectionKey = key;
      scheduleRead();
    }
    setText($('targets'), cars.length ? `to ${cars.length}: ${cars.join(', ')}` : 'no car ticked');
    const all = document.querySelectorAll('#cars input.pick');
    $('select-all').checked = all.length > 0 && cars.length === all.length;
  }
  $('select-all').addEventListener('change', (e) => {
    for (const p of document.querySelectorAll('#cars input.pick')) p.checked = e.target.checked;
    updateTargets();
  });
  $('clear').addEventListener('click', () => {
    for (const i of document.querySelectorAll('#config input.include')) {
      i.checked = false;
      i.closest('.field').classList.remove('included');
    }
  });

  function pushMessage(text, bad = false) {
    const m = $('push-message');
    m.textContent = text;
    m.className = bad ? 'bad' : '';
  }

  $('config').addEventListener('submit', async (e) => {
    e.preventDefault();
    const cars = selectedCars();
    const { config, errors } = collectConfig();
    $('results').hidden = true;
    if (!cars.length) return pushMessage('Tick at least one car in the list.', true);
    if (errors.length) return pushMessage(errors.join('; '), true);
    if (!Object.keys(config).length) return pushMessage('Tick at least one field.', true);
    pushMessage('sending…');
    const reply = await request('push', { config, cars });
    if (!reply.ok) return pushMessage('Not sent: ' + reply.error, true);
    pushMessage(`sent to ${cars.join(', ')}: waiting for the cars…`);
    state.pushWaiters.set(reply.id, (msg) => {
      if (msg.error) return pushMessage('Push failed: ' + msg.error, true);
      const body = $('results').tBodies[0];
      body.replaceChildren();
      let applied = 0;
      for (const [car, r] of Object.entries(msg.results)) {
        if (r.result === 'applied') applied++;
        body.append(el('tr', { 'data-car': car },
          el('td', { text: car }),
          el('td', { class: 'result-' + r.result, text: r.result }),
          el('td', { text: r.reason || '' })));
      }
      $('results').hidden = false;
      readValues();  // what the cars run now, after the push
      const total = Object.keys(msg.results).length;
      pushMessage(`applied on ${applied} of ${total} car${total === 1 ? '' : 's'}`, applied !== total);
    });
  });

  // Arming (two steps: request a challenge, then confirm it) ----------------------------------
  function closeArm() {
    clearInterval(state.armTimer);
    state.armTimer = null;
    state.armChallenge = null;
    if ($('arm-dialog').open) $('arm-dialog').close();
  }

  $('arm').addEventListener('click', async () => {
    const r = await request('arm_request');
    if (!r.ok) return showBanner('Arm refused: ' + r.error, 'bad');
    state.armChallenge = r.challenge;
    let left = Math.floor((state.schema && state.schema.arm_confirm_window_s) || 10);
    $('arm-countdown').textContent = left;
    $('arm-dialog').showModal();
    $('arm-cancel').focus();
    state.armTimer = setInterval(() => {
      left -= 1;
      $('arm-countdown').textContent = left;
      if (left <= 0) {
        closeArm();
        showBanner('Arm request lapsed: nothing armed.');
      }
    }, 1000);
  });
  $('arm-cancel').addEventListener('click', closeArm);
  $('arm-dialog').addEventListener('close', () => {
    clearInterval(state.armTimer);
    state.armTimer = null;
  });
  $('arm-confirm').addEventListener('click', async () => {
    const challenge = state.armChallenge;
    closeArm();
    if (!challenge) return;
    const r = await request('arm_confirm', { challenge });
    showBanner(r.ok ? 'Armed at ' + clock() : 'Arm failed: ' + r.error, r.ok ? '' : 'bad');
  });

  $('update-param').addEventListener('click', async () => {
    const r = await request('update_param');
    showBanner(r.ok ? 'Every car asked to re-read its parameter file' : 'Refused: ' + r.error, r.ok ? '' : 'bad');
  });

  // Staleness of the status stream ------------------------------------------------------------
  setInterval(() => {
    const ws = state.ws;
    if (!ws || ws.readyState !== WebSocket.OPEN) return;
    if (!state.trusted) return setConn('bad', 'e-stop only (foreign origin)');
    const age = (performance.now() - state.lastStatusAt) / 1000;
    if (age > STALE_S) setConn('warn', `no status for ${age.toFixed(0)} s`);
    else setConn('ok', 'live');
  }, 250);

  // High contrast (a laptop in the sun): black on white, heavier type; kept for this browser.
  const CONTRAST_KEY = 'sats-station-contrast';
  function setContrast(on) {
    document.documentElement.classList.toggle('contrast', on);
    $('contrast').setAttribute('aria-pressed', String(on));
    try { localStorage.setItem(CONTRAST_KEY, on ? 'high' : 'normal'); } catch (err) { /* not kept */ }
    redrawPlots();
  }
  $('contrast').addEventListener('click', () => setContrast(!document.documentElement.classList.contains('contrast')));
  try {
    const kept = localStorage.getItem(CONTRAST_KEY);
    const wanted = kept ? kept === 'high' : window.matchMedia('(prefers-contrast: more)').matches;
    if (wanted) setContrast(true);
  } catch (err) { /* the default look */ }

  // Start -------------------------------------------------------------------------------------
  fetch('/api/schema')
    .then((r) => r.json())
    .then((schema) => {
      state.schema = schema;
      buildForm(schema);
    })
    .catch((err) => pushMessage('Could not load the form: ' + err, true));
  connect();
})();
