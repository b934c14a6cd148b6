// filmcd operator HMI: one page, five screens, fed by the runtime's live stream (SSE).
'use strict';

// Script errors are collected for the browser tests (and shown to nobody else).
window.__errors = [];
window.addEventListener('error', (e) => window.__errors.push(String(e.message || e)));
window.addEventListener('unhandledrejection', (e) => window.__errors.push(String(e.reason)));

const $ = (id) => document.getElementById(id);
const STATE_COLOURS = {
  auto: '#2e7d32', manual: '#1565c0', edge: '#9e9e9e', unavailable: '#c62828',
  disabled: '#616161', excluded: '#ef6c00',
};

const hmi = {
  csrf: null, role: null, user: null, frame: null, lastSeq: 0, dropped: 0,
  contour: [], trend: [], contourLen: 120, selected: new Set(), anchor: null,
  profilePlot: null, trendPlot: null, partitionPlot: null, source: null,
};
// What the browser tests read back.
window.filmcd = {
  profilePoints: () => (hmi.profilePlot ? hmi.profilePlot.data[0].length : 0),
  selected: () => [...hmi.selected].sort((a, b) => a - b),
  lastSeq: () => hmi.lastSeq,
  role: () => hmi.role,
  zoneState: (z) => (hmi.frame && hmi.frame.zones && hmi.frame.zones.zones[z - 1] ? hmi.frame.zones.zones[z - 1].state : null),
  traverses: () => hmi.contour.length,
  // Each trend series' label and how many finite points it draws.
  trendSeries: () => (hmi.trendPlot ? hmi.trendPlot.series.slice(1).map((s, i) => ({
    label: s.label, points: hmi.trendPlot.data[i + 1].filter((v) => Number.isFinite(v)).length })) : []),
  zones: () => (hmi.frame && hmi.frame.zones && hmi.frame.zones.zones ? hmi.frame.zones.zones.length : 0),
};

async function api(path, body) {
  const opts = { credentials: 'same-origin', headers: {} };
  if (body !== undefined) {
    opts.method = 'POST';
    opts.headers['Content-Type'] = 'application/json';
    if (hmi.csrf) opts.headers['X-CSRF-Token'] = hmi.csrf;
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let j = null;
  try { j = await r.json(); } catch (_) { j = { ok: false, error: { code: 'bad-response', message: 'HTTP ' + r.status } }; }
  return { status: r.status, body: j };
}

function showResult(text, ok) {
  const el = $('result');
  el.textContent = text;
  el.className = ok ? 'ok' : 'bad';
}

// ---- login ----
async function login(ev) {
  ev.preventDefault();
  const r = await api('/api/login', { user: $('login-user').value, password: $('login-password').value });
  if (r.body && r.body.ok) {
    $('login-error').textContent = '';
    $('login').close();
    signedIn(r.body);
  } else {
    $('login-error').textContent = (r.body && r.body.error && r.body.error.message) || 'refused';
  }
}

function signedIn(me) {
  hmi.csrf = me.csrf; hmi.role = me.role; hmi.user = me.user;
  $('who').textContent = me.user + ' (' + me.role + ')';
  $('logout').hidden = false;
  start();
}

async function logout() {
  await api('/api/logout', {});
  location.reload();
}

// ---- screens ----
function selectScreen(name) {
  document.querySelectorAll('#tabs button').forEach((b) => b.classList.toggle('active', b.dataset.screen === name));
  document.querySelectorAll('.screen').forEach((s) => s.classList.toggle('active', s.id === 'screen-' + name));
  draw();
}

function width(el) { return Math.max(400, Math.min(1200, el.clientWidth || 1100)); }

function makeProfilePlot(lanes) {
  const el = $('profile-chart');
  el.textContent = '';
  const opts = {
    width: width(el), height: 360,
    scales: { x: { time: false } },
    axes: [{ label: 'lane' }, { label: '% deviation' }],
    series: [
      { label: 'lane' },
      { label: 'profile %', stroke: '#1565c0', width: 1.5 },
      { label: 'invalid lanes', stroke: '#b0b0b0', width: 1, dash: [4, 4] },
      { label: 'target %', stroke: '#2e7d32', width: 1 },
    ],
    hooks: { draw: [drawEdges] },
  };
  const empty = [Array.from({ length: lanes }, (_, i) => i + 1), [], [], []];
  hmi.profilePlot = new uPlot(opts, empty, el);
}

// Sheet edges: the first and last valid lane, as vertical lines.
function drawEdges(u) {
  const p = hmi.frame && hmi.frame.profile;
  if (!p || !p.lane_valid) return;
  const first = p.lane_valid.indexOf(true), last = p.lane_valid.lastIndexOf(true);
  if (first < 0) return;
  const ctx = u.ctx;
  ctx.save();
  ctx.strokeStyle = '#ef6c00';
  ctx.setLineDash([6, 4]);
  for (const lane of [first + 1, last + 1]) {
    const x = u.valToPos(lane, 'x', true);
    ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
  }
  ctx.restore();
}

function drawProfile() {
  const f = hmi.frame, p = f && f.profile;
  if (!p || !p.lane_pct) return;
  if (!hmi.profilePlot || hmi.profilePlot.data[0].length !== p.lane_pct.length) makeProfilePlot(p.lane_pct.length);
  const around = document.querySelector('input[name=around]:checked').value;
  let offset = 0;
  if (around === 'average') {
    const v = p.lane_pct.filter((_, i) => p.lane_valid[i]);
    offset = v.length ? v.reduce((a, b) => a + b, 0) / v.length : 0;
  }
  const x = p.lane_pct.map((_, i) => i + 1);
  const valid = p.lane_pct.map((v, i) => (p.lane_valid[i] ? v - offset : null));
  const invalid = p.lane_pct.map((v, i) => (p.lane_valid[i] ? null : v - offset));
  // The runtime's target is flat (zero deviation) until recipes bring target profiles.
  const target = p.lane_pct.map(() => -offset);
  hmi.profilePlot.setData([x, valid, invalid, target]);
  $('profile-info').textContent = 'traverse ' + p.traverse + ' · ' + (p.valid ? 'valid' : 'invalid') +
    ' · raw 2σ ' + p.stats.raw_2sigma_pct.toFixed(3) + ' % · filtered 2σ ' + p.stats.filtered_2sigma_pct.toFixed(3) + ' %';
}

function drawActuators() {
  const f = hmi.frame, z = f && f.zones;
  const c = $('actuator-canvas'), ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  if (!z || !z.zones) return;
  const n = z.zones.length, lo = f.line.setpoint_min_pct, hi = f.line.setpoint_max_pct;
  const pad = { l: 50, r: 10, t: 14, b: 30 };
  const w = (c.width - pad.l - pad.r) / n, h = c.height - pad.t - pad.b;
  const y = (v) => pad.t + h * (1 - (v - lo) / (hi - lo || 1));
  ctx.font = '11px sans-serif';
  ctx.fillStyle = '#6b7280';
  for (let v = lo; v <= hi + 1e-9; v += (hi - lo) / 4) ctx.fillText(v.toFixed(0) + '%', 4, y(v) + 4);
  z.zones.forEach((zone, i) => {
    const x0 = pad.l + i * w;
    const colour = STATE_COLOURS[zone.state] || '#9e9e9e';
    ctx.fillStyle = colour;
    ctx.globalAlpha = hmi.selected.has(zone.zone) ? 1 : 0.75;
    ctx.fillRect(x0 + 1, y(zone.sent_pct), Math.max(1, w - 2), y(lo) - y(zone.sent_pct));
    ctx.globalAlpha = 1;
    ctx.fillStyle = '#000';
    ctx.fillRect(x0 + 1, y(zone.applied_pct) - 1, Math.max(1, w - 2), 2);
    if (hmi.selected.has(zone.zone)) {
      ctx.strokeStyle = '#000'; ctx.lineWidth = 2;
      ctx.strokeRect(x0 + 1, pad.t, Math.max(1, w - 2), h);
    }
    if (n <= 60 || zone.zone % 5 === 0) { ctx.fillStyle = '#374151'; ctx.fillText(String(zone.zone), x0 + w / 2 - 6, c.height - 12); }
  });
  ctx.setLineDash([6, 4]); ctx.strokeStyle = '#c62828'; ctx.lineWidth = 1;
  for (const v of [z.limits.min_pct, z.limits.max_pct]) {
    ctx.beginPath(); ctx.moveTo(pad.l, y(v)); ctx.lineTo(c.width - pad.r, y(v)); ctx.stroke();
  }
  ctx.setLineDash([]);
  const legend = Object.entries(STATE_COLOURS).map(([k, col]) => '<span><i style="background:' + col + '"></i>' + k + '</span>').join('') +
    '<span><i style="background:#000;height:.2em"></i>applied</span><span>dashed red: operator limits ' + z.limits.min_pct + '–' + z.limits.max_pct + ' %</span>' +
    (f.line.bending_limit_pct != null ? '<span>bending limit ' + f.line.bending_limit_pct + ' % (second difference)</span>' : '');
  $('legend').innerHTML = legend;
}

function zoneAt(ev) {
  const f = hmi.frame, z = f && f.zones;
  if (!z) return null;
  const c = $('actuator-canvas'), r = c.getBoundingClientRect();
  const x = (ev.clientX - r.left) * (c.width / r.width);
  const w = (c.width - 60) / z.zones.length;
  const i = Math.floor((x - 50) / w);
  return i >= 0 && i < z.zones.length ? z.zones[i].zone : null;
}

function clickZone(ev) {
  const zone = zoneAt(ev);
  if (zone == null) return;
  if (ev.shiftKey && hmi.anchor != null) {
    const [a, b] = [Math.min(hmi.anchor, zone), Math.max(hmi.anchor, zone)];
    for (let k = a; k <= b; k++) hmi.selected.add(k);
  } else if (hmi.selected.has(zone) && hmi.selected.size === 1) {
    hmi.selected.clear();
  } else {
    hmi.selected.clear(); hmi.selected.add(zone); hmi.anchor = zone;
  }
  $('selection').textContent = hmi.selected.size ? 'zones ' + zoneText() : 'no zone selected';
  drawActuators();
}

function zoneText() {
  const z = [...hmi.selected].sort((a, b) => a - b), parts = [];
  for (let i = 0; i < z.length;) {
    let j = i;
    while (j + 1 < z.length && z[j + 1] === z[j] + 1) j++;
    parts.push(i === j ? String(z[i]) : z[i] + '-' + z[j]);
    i = j + 1;
  }
  return parts.join(',');
}

function colour(v, range) {
  const t = Math.max(-1, Math.min(1, v / range));
  const a = Math.round(255 * (1 - Math.abs(t)));
  return t >= 0 ? 'rgb(255,' + a + ',' + a + ')' : 'rgb(' + a + ',' + a + ',255)';
}

function drawContour() {
  const c = $('contour-canvas'), ctx = c.getContext('2d');
  ctx.clearRect(0, 0, c.width, c.height);
  const rows = hmi.contour;
  if (!rows.length) return;
  let range = 0;
  for (const r of rows) for (const v of r.lane_pct || []) if (Math.abs(v) > range) range = Math.abs(v);
  range = range || 1;
  const lanes = (rows[rows.length - 1].lane_pct || []).length, rh = c.height / hmi.contourLen, lw = c.width / Math.max(1, lanes);
  rows.slice().reverse().forEach((r, k) => {
    (r.lane_pct || []).forEach((v, i) => { ctx.fillStyle = colour(v, range); ctx.fillRect(i * lw, k * rh, Math.ceil(lw), Math.ceil(rh)); });
  });
  $('contour-scale').textContent = 'blue −' + range.toFixed(2) + ' % · white 0 · red +' + range.toFixed(2) + ' % · ' + rows.length + ' traverses';
}

// A window of the in-memory trend (a traverse count), or of the historian's (`-8h`: fetched
// from /api/trend, refreshed every 30 s while shown), whose x is minutes before now.
function historyWindow() {
  const v = $('trend-window').value;
  return v.startsWith('-') ? v : null;
}

async function fetchTrend() {
  const from = historyWindow();
  if (!from) return;
  const r = await api('/api/trend?from=' + encodeURIComponent(from));
  const src = $('trend-source');
  if (!r.body || !r.body.columns) {
    hmi.histTrend = null;
    src.textContent = 'history unavailable: ' + ((r.body && r.body.error && r.body.error.message) || r.status);
    drawTrends();
    return;
  }
  const col = {};
  r.body.columns.forEach((c, i) => { col[c] = i; });
  const now = Date.now() * 1e6;
  hmi.histTrend = r.body.rows.map((row) => ({
    x: (row[col.utc_ns] - now) / 60e9, raw_2sigma_pct: row[col.raw_2sigma_pct], filtered_2sigma_pct: row[col.filtered_2sigma_pct],
    predicted_2sigma_pct: null, mean_um: row[col.mean_um], md_2sigma_pct: row[col.md_2sigma_pct],
    cd_2sigma_pct: row[col.cd_2sigma_pct], residual_2sigma_pct: row[col.residual_2sigma_pct] }));
  src.textContent = 'from the historian: ' + hmi.histTrend.length + ' traverses' + (r.body.truncated ? ' (the oldest left out)' : '');
  drawTrends();
}

function trendWindow() {
  if (historyWindow()) return hmi.histTrend || [];
  const n = Number($('trend-window').value);
  return n > 0 ? hmi.trend.slice(-n) : hmi.trend;
}

function drawTrends() {
  const pts = trendWindow();
  const el = $('trend-chart'), el2 = $('partition-chart');
  const xLabel = historyWindow() ? 'minutes before now' : 'traverse';
  const x = pts.map((p) => (historyWindow() ? p.x : p.traverse));
  if (hmi.trendPlot && hmi.trendXLabel !== xLabel) {
    hmi.trendPlot.destroy(); hmi.partitionPlot.destroy();
    hmi.trendPlot = null; hmi.partitionPlot = null;
  }
  if (historyWindow() === null) $('trend-source').textContent = 'kept in memory since the page opened';
  if (!hmi.trendPlot) {
    hmi.trendXLabel = xLabel;
    hmi.trendPlot = new uPlot({
      width: width(el), height: 260, scales: { x: { time: false }, um: {} },
      axes: [{ label: xLabel }, { label: '2σ %' }, { side: 1, scale: 'um', label: 'mean µm', grid: { show: false } }],
      series: [{ label: 'traverse' },
        { label: 'raw 2σ %', stroke: '#9e9e9e' },
        { label: 'filtered 2σ %', stroke: '#1565c0', width: 2 },
        // The controller's model, not the plant: drawn dashed so it does not read as a measurement.
        { label: 'predicted optimum (controller model) 2σ %', stroke: '#c62828', dash: [6, 4] },
        { label: 'mean µm', stroke: '#2e7d32', scale: 'um' }],
    }, [[], [], [], [], []], el);
    hmi.partitionPlot = new uPlot({
      width: width(el2), height: 220, scales: { x: { time: false } },
      axes: [{ label: xLabel }, { label: '2σ %' }],
      series: [{ label: xLabel },
        { label: 'MD 2σ %', stroke: '#6a1b9a' }, { label: 'CD 2σ %', stroke: '#ef6c00' }, { label: 'residual 2σ %', stroke: '#00838f' }],
    }, [[], [], [], []], el2);
  }
  hmi.trendPlot.setData([x, pts.map((p) => p.raw_2sigma_pct), pts.map((p) => p.filtered_2sigma_pct),
    pts.map((p) => p.predicted_2sigma_pct), pts.map((p) => p.mean_um)]);
  hmi.partitionPlot.setData([x, pts.map((p) => p.md_2sigma_pct), pts.map((p) => p.cd_2sigma_pct), pts.map((p) => p.residual_2sigma_pct)]);
}

function drawAlarms() {
  const list = (hmi.frame && hmi.frame.alarms) || [];
  const body = $('alarm-table').querySelector('tbody');
  body.textContent = '';
  for (const a of list) {
    const tr = document.createElement('tr');
    const unack = a.state === 'unacknowledged' || a.state === 'returned-unacknowledged';
    tr.className = (unack ? 'unack ' : '') + 'p-' + a.priority;
    tr.dataset.alarm = a.alarm;
    const raised = a.first_raised_unix_ms ? new Date(a.first_raised_unix_ms).toLocaleString() : '';
    for (const t of [a.alarm, a.zone == null ? '–' : a.zone, a.priority, a.state + (a.active ? ' (active)' : ''), raised]) {
      const td = document.createElement('td'); td.textContent = String(t); tr.appendChild(td);
    }
    const td = document.createElement('td');
    if (unack) {
      const b = document.createElement('button');
      b.type = 'button'; b.textContent = 'Acknowledge'; b.className = 'ack';
      b.addEventListener('click', () => act('acknowledge ' + a.alarm + (a.zone == null ? '' : ' zone ' + a.zone),
        a.zone == null ? { cmd: 'ack-alarm', alarm: a.alarm } : { cmd: 'ack-alarm', alarm: a.alarm, zone: a.zone }));
      td.appendChild(b);
    }
    tr.appendChild(td);
    body.appendChild(tr);
  }
}

function drawHeader() {
  const f = hmi.frame, s = f && f.status;
  $('line-id').textContent = f ? f.line.line_id : '–';
  if (!s) return;
  const st = $('line-state');
  st.textContent = s.state;
  st.className = 'pill ' + (s.state === 'running' ? 'ok' : s.state === 'holding' || s.state === 'starting' ? 'warn' : 'bad');
  const ln = $('line-signals'), l = s.line;
  ln.hidden = !l;
  if (l) {
    const speed = l.speed_m_min == null ? '' : ' · ' + l.speed_m_min.toFixed(1) + ' m/min';
    const counting = l.state === 'starting' ? ' (' + l.engage_traverses_counted + ' traverses)' : '';
    ln.textContent = 'line ' + l.state + counting + speed;
    ln.className = 'pill ' + (l.state === 'running' ? 'ok' : l.state === 'line-signal-lost' ? 'bad' : 'warn');
  }
  $('controller').textContent = 'controller ' + (s.controller || '–') + (s.controller_held ? ' (held)' : '');
  const p = f.profile;
  const stale = (s.alarms || []).includes('gauge-stale');
  const age = $('age');
  if (p && p.completed_utc_ms) {
    const secs = Math.max(0, (Date.now() - p.completed_utc_ms) / 1000);
    age.textContent = 'traverse ' + p.traverse + ' · ' + secs.toFixed(1) + ' s ago';
  } else {
    age.textContent = 'no traverse';
  }
  age.className = 'pill ' + (stale ? 'bad' : 'ok');
  if (p && p.stats) $('two-sigma').textContent = '2σ ' + p.stats.filtered_2sigma_pct.toFixed(3) + ' %';
  const list = f.alarms || [];
  const active = list.filter((a) => a.active).length;
  const unack = list.filter((a) => a.state === 'unacknowledged' || a.state === 'returned-unacknowledged').length;
  const ac = $('alarm-count');
  ac.textContent = 'alarms ' + active + ' active · ' + unack + ' unack';
  ac.className = 'pill ' + (unack ? 'bad' : active ? 'warn' : 'ok');
  const sel = $('act-controller');
  if (!sel.options.length) for (const c of f.line.controllers) sel.add(new Option(c, c));
  const recipes = f.line.recipes || [];
  $('recipe-set').hidden = !recipes.length;
  const rs = $('act-recipe');
  if (!rs.options.length) for (const r of recipes) rs.add(new Option(r, r));
  $('recipe-loaded').textContent = 'loaded: ' + ((f.status && f.status.recipe) || 'none');
}

function draw() {
  drawHeader();
  const active = document.querySelector('.screen.active');
  const name = active ? active.id.replace('screen-', '') : 'profile';
  if (name === 'profile') drawProfile();
  if (name === 'actuators') drawActuators();
  if (name === 'contour') drawContour();
  if (name === 'trends') drawTrends();
  if (name === 'alarms') drawAlarms();
}

function onFrame(f) {
  if (hmi.lastSeq && f.seq > hmi.lastSeq + 1) hmi.dropped += f.seq - hmi.lastSeq - 1;
  hmi.lastSeq = f.seq;
  hmi.frame = f;
  hmi.contourLen = 120;
  const p = f.profile;
  const last = hmi.contour.length ? hmi.contour[hmi.contour.length - 1].traverse : -1;
  if (p && p.lane_pct && p.traverse !== last && p.profiles > 0) {
    hmi.contour.push({ traverse: p.traverse, lane_pct: p.lane_pct });
    if (hmi.contour.length > hmi.contourLen) hmi.contour.shift();
    hmi.trend.push({ traverse: p.traverse, raw_2sigma_pct: p.stats.raw_2sigma_pct, filtered_2sigma_pct: p.stats.filtered_2sigma_pct,
      predicted_2sigma_pct: f.status ? f.status.predicted_2sigma_pct : null,
      mean_um: p.stats.mean_um, md_2sigma_pct: p.stats.md_2sigma_pct, cd_2sigma_pct: p.stats.cd_2sigma_pct, residual_2sigma_pct: p.stats.residual_2sigma_pct });
    if (hmi.trend.length > 100000) hmi.trend.shift();
  }
  draw();
}

async function start() {
  const h = await api('/api/history');
  if (h.body && h.body.contour) { hmi.contour = h.body.contour; hmi.trend = h.body.trend; }
  const f = await api('/api/frame');
  if (f.body && f.body.seq !== undefined) onFrame(f.body);
  hmi.source = new EventSource('/api/events');
  hmi.source.addEventListener('frame', (e) => onFrame(JSON.parse(e.data)));
}

// ---- operator actions: confirmed, then sent; the socket's answer is shown as it came ----
function confirmThen(text) {
  return new Promise((resolve) => {
    const d = $('confirm');
    $('confirm-text').textContent = text + '?';
    const done = (v) => { d.close(); $('confirm-yes').onclick = null; $('confirm-no').onclick = null; resolve(v); };
    $('confirm-yes').onclick = () => done(true);
    $('confirm-no').onclick = () => done(false);
    d.showModal();
  });
}

async function act(what, request) {
  if (!(await confirmThen(what))) { showResult('cancelled: ' + what, false); return; }
  const r = await api('/api/command', request);
  if (r.body && r.body.ok) showResult('applied: ' + what + ' ' + JSON.stringify(r.body.result), true);
  else showResult('refused (' + (r.body.error ? r.body.error.code : r.status) + '): ' + (r.body.error ? r.body.error.message : ''), false);
}

function needZones() {
  if (!hmi.selected.size) { showResult('select zones on the bar chart first', false); return false; }
  return true;
}

function wire() {
  $('login-form').addEventListener('submit', login);
  $('logout').addEventListener('click', logout);
  document.querySelectorAll('#tabs button').forEach((b) => b.addEventListener('click', () => selectScreen(b.dataset.screen)));
  document.querySelectorAll('input[name=around]').forEach((r) => r.addEventListener('change', drawProfile));
  $('trend-window').addEventListener('change', () => { drawTrends(); fetchTrend(); });
  setInterval(fetchTrend, 30000);
  $('actuator-canvas').addEventListener('click', clickZone);
  $('act-manual').addEventListener('click', () => needZones() && act('zones ' + zoneText() + ' to manual', { cmd: 'set-zone-mode', zones: zoneText(), mode: 'manual' }));
  $('act-auto').addEventListener('click', () => needZones() && act('zones ' + zoneText() + ' to auto', { cmd: 'set-zone-mode', zones: zoneText(), mode: 'auto' }));
  $('act-set').addEventListener('click', () => {
    const v = Number($('act-setpoint').value);
    if (needZones()) act('zones ' + zoneText() + ' manual setpoint ' + v + ' %', { cmd: 'set-zone-setpoint', zones: zoneText(), setpoint_pct: v });
  });
  $('act-switch').addEventListener('click', () => act('switch to the ' + $('act-controller').value + ' controller', { cmd: 'set-controller', controller: $('act-controller').value }));
  $('act-load-recipe').addEventListener('click', () => act('load the recipe ' + $('act-recipe').value, { cmd: 'load-recipe', name: $('act-recipe').value }));
  $('act-hold').addEventListener('click', () => act('hold all setpoints', { cmd: 'hold' }));
  $('act-resume').addEventListener('click', () => act('resume control', { cmd: 'resume' }));
  $('ack-all').addEventListener('click', () => act('acknowledge all alarms', { cmd: 'ack-alarm', alarm: 'all' }));
  setInterval(drawHeader, 1000);
}

async function boot() {
  wire();
  const me = await api('/api/me');
  if (me.body && me.body.ok) signedIn(me.body);
  else $('login').showModal();
}

boot();
