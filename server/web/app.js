// The teleop server's live page: one WebSocket (/ws) speaking JSON (PROTOCOL.md, "The web
// view"). It draws what the server sends — each session's Foxglove scene, the same drawing the
// recordings and Foxglove live carry — so nothing here knows the arms' kinematics.
"use strict";

const $ = (id) => document.getElementById(id);
const CHART_SECONDS = 10;
const state = {
  ws: null,
  login: null,          // {id, role}
  sessions: new Map(),  // hex id -> the list's entry
  frames: new Map(),    // hex id -> the latest frame
  bounds: new Map(),    // hex id -> the drawing's window (fixed at its first frame)
  view: "login",        // login | list | classroom | session
  selected: null,       // hex id of the session view
  series: [],           // the selected session's chart samples
  request: 0,
  answers: [],          // the server's answers to this page's reconfigurations
  dirty: false,
  outbox: [],           // messages written before the socket opened
  pending: null,        // this page's change awaiting its answer: {request, session}
};

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws`);
  state.ws = ws;
  ws.onopen = () => {
    status("connected");
    for (const m of state.outbox.splice(0)) ws.send(m);
  };
  ws.onclose = () => { status("disconnected: reload the page to reconnect"); };
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch (e) { return; }
    const handle = handlers[msg.op];
    if (handle) handle(msg);
  };
}

// Sent at once when connected; kept until then while connecting (a login typed before the
// socket opened is not lost).
function send(msg) {
  const text = JSON.stringify(msg);
  if (!state.ws) return;
  if (state.ws.readyState === WebSocket.OPEN) state.ws.send(text);
  else if (state.ws.readyState === WebSocket.CONNECTING) state.outbox.push(text);
}

function status(text) { $("status").textContent = text; }

const handlers = {
  hello(m) { status(`connected to ${m.server} ${m.version} (${m.rate_hz} Hz)`); },
  welcome(m) {
    state.login = { id: m.id, role: m.role };
    $("who").textContent = `${m.id} (${m.role})`;
    $("login").hidden = true;
    $("views").hidden = false;
    show("list");
  },
  refused(m) {
    if (m.of === "login") { $("login-error").textContent = m.reason; return; }
    if (m.of === "reconfigure") {
      state.answers.push({ request: m.request, refused: m.reason });
      if (state.pending && state.pending.request === m.request) answered(`refused: ${m.reason}`, true);
      return;
    }
    // A message the server could not read (e.g. too many settings): the pending change's.
    if (m.of == null && state.pending) { answered(`refused: ${m.reason}`, true); return; }
    status(`refused: ${m.reason}`);
  },
  sessions(m) {
    state.sessions = new Map(m.sessions.map((s) => [s.session, s]));
    if (state.selected) {
      const s = state.sessions.get(state.selected);
      if (s && s.rtt_p50_us != null) {
        $("fig-rtt").textContent = s.rtt_p50_us.toFixed(0);
        const last = state.series[state.series.length - 1];
        if (last) last.rtt = s.rtt_p50_us;
      }
      $("controls").hidden = !(s && s.may_reconfigure && s.law !== "task");
    }
    renderList();
    if (state.view === "classroom") { renderTiles(); watch(); }
  },
  frame(m) {
    state.frames.set(m.session, m);
    if (!state.bounds.has(m.session)) state.bounds.set(m.session, boundsOf(m.scene));
    if (m.session === state.selected && !m.tick.task) {
      const k = m.tick;
      const prev = state.series[state.series.length - 1];
      state.series.push({ t: k.t, e11: k.e11_norm * 1e3, e12: k.e12_norm * 1e3, passivity: k.passivity,
        rtt: prev ? prev.rtt : null });
      while (state.series.length && state.series[0].t < k.t - CHART_SECONDS) state.series.shift();
    }
    state.dirty = true;
  },
  event(m) {
    if (m.session !== state.selected) return;
    const at = state.frames.get(m.session);
    const rate = (at && at.tick.k > 0) ? at.tick.t / at.tick.k : null;
    addEvent(`tick ${m.tick}${rate ? ` (t ${(m.tick * rate).toFixed(2)} s)` : ""}: ${m.what}${m.detail ? ` — ${m.detail}` : ""}`);
  },
  reconfigured(m) {
    state.answers.push({ request: m.request, tick: m.tick, set: m.set });
    if (state.pending && state.pending.request === m.request) {
      answered(`${m.set.join(", ")} from tick ${m.tick} on`, false);
      $("control-answer").dataset.tick = m.tick;
    }
  },
};

// The answer to this page's pending change, shown if its session is still the one on view.
function answered(text, error) {
  const p = state.pending;
  state.pending = null;
  if (!p || p.session !== state.selected) return;
  $("control-answer").textContent = text;
  $("control-answer").className = error ? "error" : "";
}

function addEvent(text) {
  const li = document.createElement("li");
  li.textContent = text;
  $("events").prepend(li);
  while ($("events").children.length > 200) $("events").lastChild.remove();
}

// ---- views -----------------------------------------------------------------------------

function show(view, selected) {
  state.view = view;
  state.selected = view === "session" ? selected : null;
  for (const v of ["list", "classroom", "session"]) $(v).hidden = v !== view;
  if (view === "session") {
    state.series = [];
    $("session-id").textContent = selected;
    const who = state.sessions.get(selected);
    $("session-who").textContent = who ? `${who.credential_id || "(server)"} · ${who.scenario} · ${who.law}` : "";
    $("events").replaceChildren();
    $("control-answer").textContent = "";
    const s = state.sessions.get(selected);
    $("controls").hidden = !(s && s.may_reconfigure && s.law !== "task");
  }
  if (view === "classroom") renderTiles();
  watch();
}

function watch() {
  let sessions = [];
  if (state.view === "session") sessions = [state.selected];
  if (state.view === "classroom") sessions = [...state.sessions.keys()].slice(0, 16);
  send({ op: "watch", sessions });
}

function fmt(v, digits) { return v == null ? "–" : v.toFixed(digits); }

// Rows are kept by session and their cells updated in place: a row rebuilt twice a second
// would lose a click on its button that straddles a rebuild.
function renderList() {
  const have = new Map([...$("sessions").children].map((r) => [r.dataset.session, r]));
  const rows = [...state.sessions.values()].map((s) => {
    let tr = have.get(s.session);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.session = s.session;
      for (let i = 0; i < 8; i++) tr.append(document.createElement("td"));
      const td = document.createElement("td");
      const b = document.createElement("button");
      b.type = "button"; b.textContent = "Watch"; b.className = "watch";
      b.onclick = () => show("session", s.session);
      td.append(b); tr.append(td);
    }
    const cells = [s.session, s.credential_id || "(server)", s.scenario, s.law, s.state,
      fmt(s.e12_m == null ? null : s.e12_m * 1e3, 3), fmt(s.rtt_p50_us, 0), String(s.observers)];
    cells.forEach((c, i) => { if (tr.cells[i].textContent !== c) tr.cells[i].textContent = c; });
    return tr;
  });
  const same = rows.length === $("sessions").children.length && rows.every((r, i) => $("sessions").children[i] === r);
  if (!same) $("sessions").replaceChildren(...rows);
  $("no-sessions").hidden = rows.length > 0;
}

function renderTiles() {
  const want = [...state.sessions.keys()].slice(0, 16);
  const have = new Map([...$("tiles").children].map((t) => [t.dataset.session, t]));
  const tiles = want.map((id) => {
    let t = have.get(id);
    if (!t) {
      t = document.createElement("div");
      t.className = "tile"; t.dataset.session = id;
      const h = document.createElement("h3");
      const c = document.createElement("canvas"); c.width = 260; c.height = 260;
      const p = document.createElement("p"); p.className = "muted";
      t.append(h, c, p);
      t.onclick = () => show("session", id);
    }
    const s = state.sessions.get(id);
    t.querySelector("h3").textContent = `${id.slice(-6)} · ${s.credential_id || "(server)"} · ${s.scenario}`;
    return t;
  });
  $("tiles").replaceChildren(...tiles);
}

// ---- drawing ---------------------------------------------------------------------------

function points(scene, visit) {
  for (const e of scene.entities) {
    for (const l of e.lines) for (const p of l.points) visit(p);
    for (const s of e.spheres) visit(s.pose.position);
  }
}

// A window around the environment, the bases and the arms as they first were, squared and
// kept: the drawing does not rescale as the arms move, so a change in it is motion.
function boundsOf(scene) {
  let [x0, y0, x1, y1] = [0, 0, 0, 0];
  points(scene, (p) => { x0 = Math.min(x0, p.x); y0 = Math.min(y0, p.y); x1 = Math.max(x1, p.x); y1 = Math.max(y1, p.y); });
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const half = Math.max(x1 - x0, y1 - y0) * 0.6 + 0.05;
  return { cx, cy, half };
}

function rgba(c) { return `rgba(${Math.round(c.r * 255)},${Math.round(c.g * 255)},${Math.round(c.b * 255)},${c.a})`; }

// The canvas pixel of task-plane point p (m), and the pixels per metre.
function projection(canvas, bounds) {
  const w = canvas.width, h = canvas.height;
  const scale = Math.min(w, h) / (2 * bounds.half);
  return { scale, X: (p) => w / 2 + (p.x - bounds.cx) * scale, Y: (p) => h / 2 - (p.y - bounds.cy) * scale };
}

function drawScene(canvas, frame, bounds) {
  const g = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  const { scale, X, Y } = projection(canvas, bounds);
  g.clearRect(0, 0, w, h);
  g.lineCap = "round"; g.lineJoin = "round";
  for (const e of frame.scene.entities) {
    for (const l of e.lines) {
      if (!l.points.length) continue;
      g.strokeStyle = rgba(l.color);
      // The master's arm drawn wider than the slave's over it: coordinated, the two coincide.
      g.lineWidth = Math.max(1, l.thickness * scale * (e.id === "master" ? 1.8 : 1));
      g.beginPath();
      g.moveTo(X(l.points[0]), Y(l.points[0]));
      for (const p of l.points.slice(1)) g.lineTo(X(p), Y(p));
      if (l.type === 1) g.closePath();
      g.stroke();
      if (e.id !== "environment") {
        g.fillStyle = rgba(l.color);
        for (const p of l.points) { g.beginPath(); g.arc(X(p), Y(p), Math.max(2, l.thickness * scale * 0.7), 0, 2 * Math.PI); g.fill(); }
      }
    }
  }
  // The target and the forces over the arms: they sit at the tools.
  for (const e of frame.scene.entities) {
    for (const s of e.spheres) {
      g.fillStyle = rgba(s.color);
      g.beginPath();
      g.arc(X(s.pose.position), Y(s.pose.position), Math.max(3, s.size.x * scale / 2), 0, 2 * Math.PI);
      g.fill();
    }
    for (const a of e.arrows) drawArrow(g, a, X, Y, scale);
  }
}

// A Foxglove arrow: from its pose along its x axis (the orientation's rotation about z).
function drawArrow(g, a, X, Y, scale) {
  const q = a.pose.orientation;
  const yaw = Math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z));
  const len = a.shaft_length + a.head_length;
  const p0 = a.pose.position;
  const p1 = { x: p0.x + len * Math.cos(yaw), y: p0.y + len * Math.sin(yaw) };
  g.strokeStyle = g.fillStyle = rgba(a.color);
  g.lineWidth = Math.max(2, a.shaft_diameter * scale);
  g.beginPath(); g.moveTo(X(p0), Y(p0)); g.lineTo(X(p1), Y(p1)); g.stroke();
  const head = Math.max(6, a.head_length * scale);
  const back = Math.atan2(Y(p0) - Y(p1), X(p0) - X(p1));
  g.beginPath();
  g.moveTo(X(p1), Y(p1));
  g.lineTo(X(p1) + head * Math.cos(back + 0.4), Y(p1) + head * Math.sin(back + 0.4));
  g.lineTo(X(p1) + head * Math.cos(back - 0.4), Y(p1) + head * Math.sin(back - 0.4));
  g.closePath(); g.fill();
}

function drawChart(canvas, key, color) {
  const g = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height, pad = 34;
  g.clearRect(0, 0, w, h);
  const pts = state.series.filter((s) => s[key] != null && Number.isFinite(s[key]));
  g.fillStyle = "#444"; g.font = "11px system-ui, sans-serif";
  if (pts.length < 2) { g.fillText("waiting for data", pad, h / 2); return; }
  const t1 = pts[pts.length - 1].t, t0 = t1 - CHART_SECONDS;
  let lo = Math.min(...pts.map((p) => p[key])), hi = Math.max(...pts.map((p) => p[key]));
  if (lo > 0 && key !== "passivity") lo = 0;
  if (hi - lo < 1e-9) hi = lo + 1;
  const X = (t) => pad + (t - t0) / CHART_SECONDS * (w - pad - 6);
  const Y = (v) => h - 14 - (v - lo) / (hi - lo) * (h - 24);
  g.strokeStyle = "#ccc"; g.lineWidth = 1;
  g.beginPath(); g.moveTo(pad, Y(lo)); g.lineTo(w - 6, Y(lo)); g.moveTo(pad, Y(hi)); g.lineTo(w - 6, Y(hi)); g.stroke();
  g.fillText(hi.toPrecision(3), 2, Y(hi) + 4); g.fillText(lo.toPrecision(3), 2, Y(lo) + 4);
  g.strokeStyle = color; g.lineWidth = 1.5;
  g.beginPath();
  pts.forEach((p, i) => (i ? g.lineTo(X(p.t), Y(p[key])) : g.moveTo(X(p.t), Y(p[key]))));
  g.stroke();
}

function render() {
  requestAnimationFrame(render);
  if (!state.dirty) return;
  state.dirty = false;
  if (state.view === "session" && state.selected) {
    const f = state.frames.get(state.selected);
    if (!f) return;
    drawScene($("plane"), f, state.bounds.get(state.selected));
    const k = f.tick;
    $("teleop-figures").hidden = $("charts").hidden = !!k.task;
    $("task-figures").hidden = !k.task;
    if (k.task) { renderTaskFigures(k); return; }
    $("fig-t").textContent = k.t.toFixed(3);
    $("fig-e11").textContent = (k.e11_norm * 1e3).toFixed(3);
    $("fig-e12").textContent = (k.e12_norm * 1e3).toFixed(3);
    $("fig-e12").dataset.k = k.k;
    $("fig-passivity").textContent = k.passivity.toFixed(4);
    $("fig-assist").textContent = k.assist ? "on" : "off";
    $("fig-safe").textContent = k.safe_state ? "yes" : "no";
    drawChart($("chart-e11"), "e11", "#0072b2");
    drawChart($("chart-e12"), "e12", "#e69f00");
    drawChart($("chart-passivity"), "passivity", "#009e73");
    drawChart($("chart-rtt"), "rtt", "#cc79a7");
  }
  if (state.view === "classroom") {
    for (const t of $("tiles").children) {
      const f = state.frames.get(t.dataset.session);
      if (!f) continue;
      drawScene(t.querySelector("canvas"), f, state.bounds.get(t.dataset.session));
      const k = f.tick;
      t.querySelector("p").textContent = k.task
        ? `tick ${k.k} · ${k.figures[0][0]} ${k.figures[0][1].toPrecision(3)}`
        : `t ${k.t.toFixed(1)} s · ‖e₁₂‖ ${(k.e12_norm * 1e3).toFixed(2)} mm · assist ${k.assist ? "on" : "off"}`;
    }
  }
}

// A task's figures, as its samples carry them (PROTOCOL.md, the task sample's metrics).
function renderTaskFigures(k) {
  const rows = [["tick", String(k.k)], ...k.figures.map(([name, v]) => [name, Math.abs(v) >= 1e4 || (v !== 0 && Math.abs(v) < 1e-3) ? v.toExponential(3) : v.toFixed(4)])];
  $("task-figures").replaceChildren(...rows.flatMap(([name, v]) => {
    const dt = document.createElement("dt"); dt.textContent = name;
    const dd = document.createElement("dd"); dd.textContent = v;
    return [dt, dd];
  }));
}

function reconfigure(set) {
  const request = ++state.request;
  state.pending = { request, session: state.selected };
  send({ op: "reconfigure", request, session: state.selected, set });
  $("control-answer").textContent = "…";
  return request;
}

// ---- wiring ----------------------------------------------------------------------------

$("login").onsubmit = (ev) => {
  ev.preventDefault();
  $("login-error").textContent = "";
  send({ op: "login", id: $("login-id").value, secret: $("login-secret").value });
  $("login-secret").value = "";
};
$("show-list").onclick = () => show("list");
$("show-classroom").onclick = () => show("classroom");
$("back").onclick = () => show("list");
$("assist-on").onclick = () => reconfigure(["law.assist=true"]);
$("assist-off").onclick = () => reconfigure(["law.assist=false"]);
$("setting").onsubmit = (ev) => { ev.preventDefault(); reconfigure([$("setting-text").value.trim()]); };

// For scripts and tests driving the page: its state, and its way to the server.
window.teleop = {
  state, send, show,
  // Where the session view draws task-plane point (x, y): [px, py] on its canvas.
  project(id, x, y) {
    const p = projection($("plane"), state.bounds.get(id));
    return [p.X({ x, y }), p.Y({ x, y })];
  },
};
connect();
requestAnimationFrame(render);
