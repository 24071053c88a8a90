// The lab page: one websocket to sem_dashboard; frames, statuses and curves in, commands out.
'use strict';

const canvas = document.getElementById('image');
const ctx = canvas.getContext('2d');
const state = { meta: null, pending: null, frames: 0, times: [], nextId: 1, sent: {} };
let ws = null;

function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'blob';
  ws.onopen = () => setConnection('connected', 'ok');
  ws.onclose = () => { setConnection('disconnected: reconnecting…', 'error'); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    if (typeof ev.data !== 'string') { showFrame(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === 'frame') state.pending = msg;
    else if (msg.type === 'status') showStatus(msg);
    else if (msg.type === 'curve') drawCurve(msg);
    else if (msg.type === 'reply') showReply(msg);
  };
}

function setConnection(text, level) {
  const el = document.getElementById('connection');
  el.textContent = text;
  el.className = `level-${level}`;
}

// -- the image and what the loops see on it ---------------------------------------------

async function showFrame(blob) {
  const meta = state.pending;
  state.pending = null;
  if (!meta) return;
  const bitmap = await createImageBitmap(blob);
  if (canvas.width !== bitmap.width || canvas.height !== bitmap.height) {
    canvas.width = bitmap.width;
    canvas.height = bitmap.height;
  }
  ctx.drawImage(bitmap, 0, 0);
  state.meta = meta;
  drawOverlays(meta);
  state.frames += 1;
  const now = performance.now();
  state.times.push(now);
  while (state.times.length && now - state.times[0] > 2000) state.times.shift();
  document.getElementById('frame-count').textContent =
    `frame ${meta.number} (${meta.width}×${meta.height} px, t ${meta.time.toFixed(2)} s)`;
  document.getElementById('fps').textContent =
    state.times.length > 1 ? ((state.times.length - 1) / ((now - state.times[0]) / 1000)).toFixed(1) : '–';
  const s = meta.state || {};
  const parts = [];
  if (s.working_distance != null) parts.push(`WD ${(s.working_distance * 1e3).toFixed(4)} mm`);
  if (s.magnification != null) parts.push(`×${Math.round(s.magnification)}`);
  if (s.stigmator_x != null) parts.push(`stig ${(s.stigmator_x * 1e6).toFixed(2)}, ${(s.stigmator_y * 1e6).toFixed(2)} µm`);
  document.getElementById('column-state').textContent = parts.join(' · ');
  canvas.dataset.frames = String(state.frames);
}

function drawOverlays(meta) {
  const f = meta.factor;
  ctx.lineWidth = 2;
  if (meta.roi) {                       // the autofocus ROI
    const [x, y, w, h] = meta.roi;
    ctx.strokeStyle = '#4af';
    ctx.strokeRect(x * f, y * f, w * f, h * f);
    label('autofocus ROI', x * f + 3, y * f + 14, '#4af');
  }
  if (meta.target) {                    // the servo's target
    const [u, v] = meta.target;
    ctx.strokeStyle = '#fc3';
    ctx.beginPath();
    ctx.arc(u * f, v * f, 9, 0, 2 * Math.PI);
    ctx.moveTo(u * f - 14, v * f); ctx.lineTo(u * f + 14, v * f);
    ctx.moveTo(u * f, v * f - 14); ctx.lineTo(u * f, v * f + 14);
    ctx.stroke();
  }
  if (meta.object) {                    // the tracked object
    const [u, v] = meta.object;
    ctx.strokeStyle = '#3f6';
    ctx.strokeRect(u * f - 7, v * f - 7, 14, 14);
    label('tracked', u * f + 10, v * f - 10, '#3f6');
  }
  if (meta.scale_bar) {                 // the scale bar, from the state's pixel size
    const len = meta.scale_bar.pixels * f;
    const x0 = 12, y0 = canvas.height - 16;
    ctx.fillStyle = 'rgba(0,0,0,0.55)';
    ctx.fillRect(x0 - 6, y0 - 22, len + 12, 32);
    ctx.fillStyle = '#fff';
    ctx.fillRect(x0, y0, len, 4);
    label(meta.scale_bar.label, x0, y0 - 6, '#fff');
  }
}

function label(text, x, y, color) {
  ctx.font = '13px system-ui, sans-serif';
  ctx.fillStyle = color;
  ctx.fillText(text, x, y);
}

canvas.addEventListener('click', (ev) => {
  const meta = state.meta;
  if (!meta) return;
  const r = canvas.getBoundingClientRect();
  const x = (ev.clientX - r.left) * (canvas.width / r.width);
  const y = (ev.clientY - r.top) * (canvas.height / r.height);
  send('servo_target', { u: x / meta.factor, v: y / meta.factor });
});

// -- statuses -----------------------------------------------------------------------------

const KEYS = ['job', 'method', 'frames', 'result', 'working_distance', 'sharpness', 'mode',
  'error_px', 'inliers', 'configurations_done', 'configurations_total', 'residual_px',
  'stigmator_x', 'stigmator_y', 'pairs', 'enabled'];

function showStatus(msg) {
  const id = `status-${msg.topic.replace(/[^a-z0-9]/gi, '_')}`;
  let row = document.getElementById(id);
  if (!row) {
    row = document.createElement('tr');
    row.id = id;
    row.innerHTML = '<td class="topic"></td><td class="message"></td><td class="values"></td>';
    document.getElementById('status-rows').appendChild(row);
  }
  row.querySelector('.topic').textContent = msg.topic;
  const m = row.querySelector('.message');
  m.textContent = msg.message;
  m.className = `message level-${msg.level}`;
  const shown = KEYS.filter((k) => k in msg.values).map((k) => `${k} ${msg.values[k]}`);
  row.querySelector('.values').textContent = shown.join(' · ');
  row.dataset.message = msg.message;
}

// -- curves -------------------------------------------------------------------------------

function drawCurve(msg) {
  const c = document.getElementById(`plot-${msg.name}`);
  if (!c) return;
  const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  let pts = msg.points;
  let xLabel = msg.x_label;
  if (msg.name === 'autofocus' && pts.length) {  // around the last WD, in µm: the run's scale
    const w0 = pts[pts.length - 1][0];
    pts = pts.map(([x, y]) => [(x - w0) * 1e3, y]);
    xLabel = `WD − ${w0.toFixed(4)} mm [µm]`;
  }
  const pad = { l: 48, r: 10, t: 10, b: 30 };
  g.strokeStyle = '#555';
  g.strokeRect(pad.l, pad.t, c.width - pad.l - pad.r, c.height - pad.t - pad.b);
  g.fillStyle = '#aaa';
  g.font = '11px system-ui, sans-serif';
  g.fillText(xLabel, pad.l, c.height - 6);
  g.save(); g.translate(10, c.height - pad.b); g.rotate(-Math.PI / 2); g.fillText(msg.y_label, 0, 0); g.restore();
  if (!pts.length) return;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  let [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  if (x1 === x0) { x0 -= 1; x1 += 1; }
  if (y1 === y0) { y0 -= Math.abs(y0) * 0.1 + 1e-9; y1 += Math.abs(y1) * 0.1 + 1e-9; }
  const W = c.width - pad.l - pad.r, H = c.height - pad.t - pad.b;
  const px = (x) => pad.l + (x - x0) / (x1 - x0) * W;
  const py = (y) => pad.t + H - (y - y0) / (y1 - y0) * H;
  g.fillText(fmt(x0), pad.l, c.height - pad.b + 12);
  g.fillText(fmt(x1), c.width - pad.r - 40, c.height - pad.b + 12);
  g.fillText(fmt(y1), 2, pad.t + 10);
  g.fillText(fmt(y0), 2, pad.t + H);
  g.strokeStyle = '#4af';
  g.beginPath();
  pts.forEach(([x, y], i) => (i ? g.lineTo(px(x), py(y)) : g.moveTo(px(x), py(y))));
  g.stroke();
  g.fillStyle = '#fc3';
  pts.forEach(([x, y]) => g.fillRect(px(x) - 2, py(y) - 2, 4, 4));
  c.dataset.points = String(pts.length);
}

function fmt(v) {
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(2) : v.toPrecision(4);
}

// -- commands -------------------------------------------------------------------------------

function send(cmd, args = {}) {
  if (!ws || ws.readyState !== WebSocket.OPEN) { addReply(cmd, false, 'not connected'); return; }
  const id = state.nextId++;
  state.sent[id] = cmd;
  ws.send(JSON.stringify({ id, cmd, args }));
}

function showReply(msg) { addReply(msg.cmd || state.sent[msg.id] || '?', msg.ok, msg.message); }

function addReply(cmd, ok, message) {
  const li = document.createElement('li');
  li.className = ok ? 'ok' : 'refused';
  li.textContent = `${cmd}: ${message}`;
  li.dataset.cmd = cmd;
  const list = document.getElementById('replies');
  list.prepend(li);
  while (list.children.length > 50) list.removeChild(list.lastChild);
}

document.querySelectorAll('button[data-cmd]').forEach((b) => b.addEventListener('click', () => {
  const args = {};
  if (b.dataset.on) args.on = b.dataset.on === 'true';
  if (b.dataset.cmd === 'autofocus_run') args.method = document.getElementById('method').value;
  send(b.dataset.cmd, args);
}));

connect();
