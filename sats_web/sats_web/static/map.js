// The track map: the path the leader follows, to scale, with every car on it, live.
// Self-contained (like verdict.js): it reads the status frames app.js passes on as a
// 'sats-status' event (their "map": sats_car_ros/track_map.py) and the outline from
// GET /api/track, and shares nothing else with app.js, which wires the e-stop first.
// The SVG's units are metres: x east, y south (minus north), so what is drawn is to scale and
// each marker's data-x / data-y are the map's metres east and north.
'use strict';

(() => {
  const svg = document.getElementById('map');
  if (!svg) return;
  const $ = (id) => document.getElementById(id);
  const NS = 'http://www.w3.org/2000/svg';
  const MARKER_PX = 16;  // a car's marker on screen, whatever the zoom
  const FOLLOW_MARGIN_M = 4;
  const FOLLOW_MIN_SPAN_M = 10;

  const state = {
    trackId: null,
    track: null,          // {points, closed, file, ...} from /api/track
    fetching: false,
    mode: 'follow',       // 'follow' the cars, or the 'whole' track
    truth: false,
    markers: new Map(),   // car -> {g, body, halo, label}
    ghosts: new Map(),    // car -> {g, body, link}
    last: null,
  };

  const mk = (tag, attrs = {}, parent = null) => {
    const node = document.createElementNS(NS, tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    if (parent) parent.append(node);
    return node;
  };
  const layers = {
    track: mk('g', { class: 'm-track' }, svg),
    truth: mk('g', { class: 'm-truth' }, svg),
    cars: mk('g', { class: 'm-cars' }, svg),
    scale: mk('g', { class: 'm-scale' }, svg),
  };
  const fmt = (x, d = 2) => (Number.isFinite(x) ? x.toFixed(d) : '—');
  const setText = (node, text) => { if (node.textContent !== text) node.textContent = text; };

  // A marker pointing north at size k metres: rotated by the heading (clockwise from north,
  // which is clockwise on screen too, y pointing down).
  const arrow = (k) => `0,${-k} ${0.62 * k},${0.7 * k} 0,${0.32 * k} ${-0.62 * k},${0.7 * k}`;

  // SVG elements have no "hidden" property: the display attribute instead.
  const shown = (node, on) => node.setAttribute('display', on ? 'inline' : 'none');

  async function fetchTrack() {
    if (state.fetching) return;
    state.fetching = true;
    try {
      const reply = await fetch('/api/track', { cache: 'no-store' });
      const track = await reply.json();
      state.track = track;
      state.trackId = track ? track.id : '';
      drawTrack();
    } catch (err) {
      setText($('map-note'), '(track not loaded: ' + err + ')');
    } finally {
      state.fetching = false;
    }
  }

  function drawTrack() {
    layers.track.replaceChildren();
    const t = state.track;
    if (!t || !t.points || !t.points.length) return;
    const pts = t.points.map(([e, n]) => `${e},${-n}`).join(' ');
    mk(t.closed ? 'polygon' : 'polyline', { points: pts, class: 'm-path', 'vector-effect': 'non-scaling-stroke' }, layers.track);
    const [e0, n0] = t.points[0];
    mk('circle', { cx: e0, cy: -n0, r: 0.6, class: 'm-start' }, layers.track);
  }

  function bounds(points) {
    let x0 = Infinity; let x1 = -Infinity; let y0 = Infinity; let y1 = -Infinity;
    for (const [x, y] of points) {
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    }
    return Number.isFinite(x0) ? { x0, x1, y0, y1 } : null;
  }

  // The view box (SVG units: x east, y = -north), with the SVG's own aspect.
  function viewBox(cars) {
    const w = svg.clientWidth || 600;
    const h = svg.clientHeight || 360;
    const placed = cars.filter((c) => c.x !== null).map((c) => [c.x, -c.y]);
    if (state.truth) for (const c of cars) if (c.truth) placed.push([c.truth.x, -c.truth.y]);
    const outline = state.track ? state.track.points.map(([e, n]) => [e, -n]) : [];
    let box;
    let margin;
    if (state.mode === 'follow' && placed.length) {
      box = bounds(placed);
      margin = FOLLOW_MARGIN_M;
    } else {
      box = bounds(outline.length ? outline : placed);
      margin = 5;
    }
    if (!box) box = { x0: -25, x1: 25, y0: -25, y1: 25 };
    let bw = box.x1 - box.x0 + 2 * margin;
    let bh = box.y1 - box.y0 + 2 * margin;
    const min = state.mode === 'follow' && placed.length ? FOLLOW_MIN_SPAN_M : 10;
    bw = Math.max(bw, min);
    bh = Math.max(bh, min);
    // Grow the short side to the SVG's aspect: metres stay square and nothing is cut.
    if (bw / bh < w / h) bw = bh * (w / h); else bh = bw / (w / h);
    const cx = (box.x0 + box.x1) / 2;
    const cy = (box.y0 + box.y1) / 2;
    return { x: cx - bw / 2, y: cy - bh / 2, w: bw, h: bh, pxPerM: w / bw };
  }

  function drawScale(vb) {
    layers.scale.replaceChildren();
    const target = vb.w / 5;
    const nice = [1, 2, 5, 10, 20, 50, 100, 200].find((m) => m >= target * 0.6) || 200;
    const x = vb.x + vb.w * 0.04;
    const y = vb.y + vb.h * 0.95;
    mk('line', { x1: x, y1: y, x2: x + nice, y2: y, class: 'm-scalebar', 'vector-effect': 'non-scaling-stroke' }, layers.scale);
    const label = mk('text', { x, y: y - 6 / vb.pxPerM, class: 'm-label', 'font-size': 12 / vb.pxPerM }, layers.scale);
    label.textContent = nice + ' m';
    svg.dataset.metresPerPx = (1 / vb.pxPerM).toFixed(4);
  }

  function marker(name) {
    let m = state.markers.get(name);
    if (!m) {
      const g = mk('g', { 'data-car': name, class: 'm-car' }, layers.cars);
      const halo = mk('circle', { r: 1, class: 'm-halo' }, g);
      const body = mk('polygon', { class: 'm-body', 'vector-effect': 'non-scaling-stroke' }, g);
      const label = mk('text', { class: 'm-label' }, layers.cars);
      m = { g, halo, body, label };
      state.markers.set(name, m);
    }
    return m;
  }

  function ghost(name) {
    let m = state.ghosts.get(name);
    if (!m) {
      const link = mk('line', { class: 'm-link', 'vector-effect': 'non-scaling-stroke' }, layers.truth);
      const g = mk('g', { 'data-truth-car': name, class: 'm-ghost' }, layers.truth);
      const body = mk('polygon', { class: 'm-ghost-body', 'vector-effect': 'non-scaling-stroke' }, g);
      m = { g, body, link };
      state.ghosts.set(name, m);
    }
    return m;
  }

  function update(msg) {
    const view = msg.map;
    if (!view) return;
    state.last = msg;
    const trackId = view.track ? view.track.id : '';
    if (trackId !== state.trackId && !state.fetching) fetchTrack();
    const cars = view.cars || [];
    const status = new Map((msg.cars || []).map((c) => [c.name, c]));
    const hasTruth = cars.some((c) => c.truth);
    $('map-truth-label').hidden = !hasTruth;
    const showTruth = state.truth && hasTruth;

    const vb = viewBox(cars);
    svg.setAttribute('viewBox', `${vb.x} ${vb.y} ${vb.w} ${vb.h}`);
    drawScale(vb);
    const k = Math.max(MARKER_PX / vb.pxPerM / 2, (view.car_length_m || 0.55) / 2);

    const seen = new Set();
    cars.forEach((c, index) => {
      seen.add(c.name);
      const m = marker(c.name);
      const s = status.get(c.name) || {};
      const placed = c.x !== null && c.y !== null;
      shown(m.g, placed);
      shown(m.label, placed);
      m.g.dataset.source = c.source;
      m.g.dataset.x = placed ? String(c.x) : '';
      m.g.dataset.y = placed ? String(c.y) : '';
      m.g.dataset.stamp = c.stamp_s === null ? '' : String(c.stamp_s);
      m.g.dataset.why = c.why || '';
      const stopped = !s.armed;
      const cls = `m-car src-${c.source}${stopped ? ' stopped' : ' armed'}${s.alarms ? ' alarm' : ''}${c.stale ? ' stale' : ''}`;
      if (m.g.getAttribute('class') !== cls) m.g.setAttribute('class', cls);
      if (placed) {
        m.g.setAttribute('transform', `translate(${c.x} ${-c.y}) rotate(${c.heading || 0})`);
        m.body.setAttribute('points', arrow(k));
        m.halo.setAttribute('r', String(1.25 * k));
        // Labels above and below by turns: cars a car length apart would write over each other.
        const below = index % 2 === 1;
        m.label.setAttribute('x', String(c.x + 1.1 * k));
        m.label.setAttribute('y', String(-c.y + (below ? 2.4 * k : -0.9 * k)));
        m.label.setAttribute('font-size', String(13 / vb.pxPerM));
        const why = stopped ? ' STOP' + (s.reason && s.reason !== 'none' ? ': ' + s.reason : '') : '';
        const silent = c.stale ? ` (silent ${Math.round(c.silent_s)} s)` : '';
        setText(m.label, c.name + (c.source === 'range' ? ' (by range)' : '') + why + silent);
      }
      // The simulator's truth, beside: a hollow grey marker and a line to what the car believes.
      const t = c.truth;
      if (showTruth && t) {
        const gm = ghost(c.name);
        shown(gm.g, true);
        shown(gm.link, placed);
        gm.g.dataset.x = String(t.x);
        gm.g.dataset.y = String(t.y);
        gm.g.dataset.stamp = String(t.stamp_s);
        gm.g.setAttribute('transform', `translate(${t.x} ${-t.y}) rotate(${t.heading || 0})`);
        gm.body.setAttribute('points', arrow(k));
        if (placed) {
          gm.link.setAttribute('x1', c.x); gm.link.setAttribute('y1', -c.y);
          gm.link.setAttribute('x2', t.x); gm.link.setAttribute('y2', -t.y);
        }
      } else if (state.ghosts.has(c.name)) {
        const gm = state.ghosts.get(c.name);
        shown(gm.g, false);
        shown(gm.link, false);
      }
    });
    for (const [name, m] of state.markers) {
      if (!seen.has(name)) {
        m.g.remove(); m.label.remove(); state.markers.delete(name);
        const gm = state.ghosts.get(name);
        if (gm) { gm.g.remove(); gm.link.remove(); state.ghosts.delete(name); }
      }
    }
    renderList(cars, showTruth);
    const note = view.track ? `${view.track.file} · ${fmt(view.track.length_m, 1)} m`
      : view.track_error ? 'no track: ' + view.track_error : 'no track (no car steers on a path_file; or the master\'s track_file)';
    setText($('map-note'), '(' + note + ')');
  }

  function renderList(cars, showTruth) {
    const list = $('map-cars');
    const text = (c) => {
      let t;
      if (c.source === 'gps') t = `GPS, ${c.fixes} fixes over ${c.window_s} s`;
      else if (c.source === 'range') {
        const from = c.anchor && c.anchor !== c.behind ? `, ${fmt(c.back_m)} m behind ${c.anchor}'s fix` : '';
        t = `by range: ${fmt(c.range_m)} m behind ${c.behind}${from}, ${c.along === 'trail' ? `on ${c.anchor || c.behind}'s trail` : 'on the path'} (not a fix)`;
      }
      else t = 'not placed: ' + c.why;
      if (c.stale) t += ` · silent for ${Math.round(c.silent_s)} s: where it was last`;
      if (showTruth && c.truth && c.x !== null) {
        t += ` · truth ${fmt(Math.hypot(c.x - c.truth.x, c.y - c.truth.y))} m away`;
      }
      return `${c.name}: ${t}`;
    };
    const lines = cars.map(text);
    const key = lines.join('\n');
    if (list.dataset.key === key) return;
    list.dataset.key = key;
    list.replaceChildren(...cars.map((c, i) => {
      const li = document.createElement('li');
      li.dataset.car = c.name;
      li.dataset.source = c.source;
      li.textContent = lines[i];
      return li;
    }));
  }

  function setMode(mode) {
    state.mode = mode;
    $('map-follow').setAttribute('aria-pressed', String(mode === 'follow'));
    $('map-whole').setAttribute('aria-pressed', String(mode === 'whole'));
    if (state.last) update(state.last);
  }
  $('map-follow').addEventListener('click', () => setMode('follow'));
  $('map-whole').addEventListener('click', () => setMode('whole'));
  $('map-truth').addEventListener('change', (e) => {
    state.truth = e.target.checked;
    if (state.last) update(state.last);
  });
  window.addEventListener('sats-status', (e) => {
    try {
      update(e.detail);
    } catch (err) {
      setText($('map-note'), '(map: ' + err + ')');
    }
  });
  window.satsMap = { state };
})();
