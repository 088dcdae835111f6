// dsguide's browser app: draws the scene and the live state the server streams, sends the mouse handle.
// Plain JavaScript, no build step. The server validates every message; this page never names a file.
"use strict";

const GQ_LABELS = ["absolutely no", "no", "neutral", "yes", "absolutely yes"];
const GQ_TEXT = [
  "Q1: Was the guidance useful for the task?",
  "Q2: Did you have to fight the guidance?",
  "Q3: Did you feel in control of the robot?",
];
// NASA-TLX (Hart & Staveland 1988; NASA TLX paper-and-pencil form): each scale's question and end labels
const TLX = {
  mental: ["Mental demand", "How mentally demanding was the task?", "Very low", "Very high"],
  physical: ["Physical demand", "How physically demanding was the task?", "Very low", "Very high"],
  temporal: ["Temporal demand", "How hurried or rushed was the pace of the task?", "Very low", "Very high"],
  performance: ["Performance", "How successful were you in accomplishing what you were asked to do?", "Perfect", "Failure"],
  effort: ["Effort", "How hard did you have to work to accomplish your level of performance?", "Very low", "Very high"],
  frustration: ["Frustration", "How insecure, discouraged, irritated, stressed, and annoyed were you?", "Very low", "Very high"],
};
const PX_PER_N = 14; // force arrow length per newton
const KEY_STEP = 0.005; // a key press moves the handle 5 mm (robot frame); with Shift 1 mm
const PENDING_KEY = "dsguide-pending-answers";

const S = {
  ws: null, hello: null, scene: null, guidance: null, state: null, study: null, role: null,
  handle: null, dragging: false, seq: 0, sent: new Map(), renderedSeq: -1,
  latencies: [], rtts: [], events: [], errors: [], editing: null, selectedBox: -1, lastFrameAt: 0,
  pending: JSON.parse(localStorage.getItem(PENDING_KEY) || "[]"),
};
window.dsguide = S; // for the tests and the latency benchmark
const TOKEN = new URLSearchParams(location.search).get("token");
const CLIENT = sessionStorage.getItem("dsguide-client") || (() => { // this tab's id: kept across its reloads
  const id = Array.from(crypto.getRandomValues(new Uint8Array(12)), (b) => b.toString(16).padStart(2, "0")).join("");
  sessionStorage.setItem("dsguide-client", id); return id;
})();
const KEY_IDLE_MS = 2000; // a keyboard-held handle lets go after this long without a key (hands off, as a mouse released)

const canvas = document.getElementById("canvas");
const ctx = canvas.getContext("2d");
const $ = (id) => document.getElementById(id);
const inStudy = () => !!(S.study && S.study.participant);

// ------------------------------------------------------------------ frames
function view() {
  const [x0, x1, y0, y1] = S.scene.bounds;
  const m = 24;
  const s = Math.min((canvas.width - 2 * m) / (x1 - x0), (canvas.height - 2 * m) / (y1 - y0));
  const ox = (canvas.width - s * (x1 - x0)) / 2, oy = (canvas.height - s * (y1 - y0)) / 2;
  return { s, toPx: (p) => [ox + (p[0] - x0) * s, canvas.height - oy - (p[1] - y0) * s],
           toWorld: (px, py) => [x0 + (px - ox) / s, y0 + (canvas.height - oy - py) / s] };
}
S.toScreen = (p) => { // world [m] -> client pixel coordinates (for scripted mouse input)
  const r = canvas.getBoundingClientRect(), [px, py] = view().toPx(p);
  return [r.left + px * r.width / canvas.width, r.top + py * r.height / canvas.height];
};
function eventWorld(ev) {
  const r = canvas.getBoundingClientRect();
  return view().toWorld((ev.clientX - r.left) * canvas.width / r.width, (ev.clientY - r.top) * canvas.height / r.height);
}

// ------------------------------------------------------------------ drawing
function boxColor(kind) {
  return { target: "rgba(227,119,194,0.55)", obstacle: "rgba(214,39,40,0.45)", ground: "rgba(140,140,140,0.45)" }[kind]
    || "rgba(140,140,140,0.7)";
}
function polyline(points, v, style, width, dash, c = ctx) {
  if (!points || points.length < 2) return;
  c.save(); c.strokeStyle = style; c.lineWidth = width; c.setLineDash(dash || []);
  c.beginPath();
  points.forEach((p, i) => { const [x, y] = v.toPx(p); i ? c.lineTo(x, y) : c.moveTo(x, y); });
  c.stroke(); c.restore();
}
function arrow(from, dx, dy, style, width, c = ctx) {
  const len = Math.hypot(dx, dy); if (len < 1) return;
  const [x, y] = from, ux = dx / len, uy = dy / len, h = Math.min(10, 0.4 * len);
  c.save(); c.strokeStyle = style; c.fillStyle = style; c.lineWidth = width;
  c.beginPath(); c.moveTo(x, y); c.lineTo(x + dx - ux * h, y + dy - uy * h); c.stroke();
  c.beginPath(); c.moveTo(x + dx, y + dy);
  c.lineTo(x + dx - ux * h - uy * h * 0.5, y + dy - uy * h + ux * h * 0.5);
  c.lineTo(x + dx - ux * h + uy * h * 0.5, y + dy - uy * h - ux * h * 0.5); c.fill(); c.restore();
}
function forceColor(f) { // green -> yellow -> red with |F| / max force
  const a = Math.min(1, f / (S.scene.max_force || 12));
  const r = Math.round(255 * Math.min(1, 2 * a)), g = Math.round(180 * Math.min(1, 2 * (1 - a)));
  return `rgb(${r},${g},40)`;
}
function currentStart() { return inStudy() ? "default" : ($("start").value || "default"); }
function drawStatic(c, v) { // what changes only with the model or the scene: drawn once into a layer
  const G = S.guidance, study = inStudy(); // a participant sees the task, not the controller's internals
  if (G && !study) { // the learned field: unit arrows
    c.save(); c.globalAlpha = 0.35;
    const step = 0.45 * v.s * (S.scene.bounds[1] - S.scene.bounds[0]) / 26;
    for (const [x, y, dx, dy] of G.field) arrow(v.toPx([x, y]), dx * step, -dy * step, "#555", 1, c);
    c.restore();
  }
  if (G && G.workspace && G.workspace[currentStart()]) { // what the device reaches: the same in every condition
    const [lo, hi] = G.workspace[currentStart()], [x0, y0] = v.toPx(lo), [x1, y1] = v.toPx(hi);
    c.save(); c.strokeStyle = "rgba(90,90,90,0.7)"; c.setLineDash([8, 5]); c.lineWidth = 1.5;
    c.strokeRect(x0, y1, x1 - x0, y0 - y1); c.setLineDash([]); c.fillStyle = "#666"; c.font = "11px sans-serif";
    c.fillText("reach of the device", x0 + 4, y1 + 13); c.restore();
  }
  S.scene.boxes.forEach((b) => {
    const [x0, y0] = v.toPx(b.min), [x1, y1] = v.toPx(b.max);
    c.fillStyle = boxColor(b.kind); c.fillRect(x0, y1, x1 - x0, y0 - y1);
  });
  if (G && !study) {
    for (const seg of G.tunnel) polyline(seg, v, "#e377c2", 2, [3, 4], c);
    polyline(G.reference, v, "#d62728", 2.5, [2, 4], c);
  }
}
function invalidate() { S.layer = null; }
function draw() {
  requestAnimationFrame(draw);
  if (!S.scene) return;
  const v = view();
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (S.moving) invalidate(); // a box being dragged
  if (!S.layer) {
    S.layer = document.createElement("canvas"); S.layer.width = canvas.width; S.layer.height = canvas.height;
    drawStatic(S.layer.getContext("2d"), v);
  }
  ctx.drawImage(S.layer, 0, 0);
  if (S.selectedBox >= 0 && S.scene.boxes[S.selectedBox]) {
    const b = S.scene.boxes[S.selectedBox], [x0, y0] = v.toPx(b.min), [x1, y1] = v.toPx(b.max);
    ctx.strokeStyle = "#000"; ctx.setLineDash([4, 3]); ctx.strokeRect(x0, y1, x1 - x0, y0 - y1); ctx.setLineDash([]);
  }
  if (S.editing && S.editing.rect) {
    const [a, b] = S.editing.rect, [x0, y0] = v.toPx(a), [x1, y1] = v.toPx(b);
    ctx.strokeStyle = "#000"; ctx.setLineDash([5, 4]); ctx.strokeRect(x0, y0, x1 - x0, y1 - y0); ctx.setLineDash([]);
  }
  const [gx, gy] = v.toPx(S.scene.goal);
  ctx.beginPath(); ctx.arc(gx, gy, Math.max(4, S.scene.tolerance * v.s), 0, 2 * Math.PI);
  ctx.strokeStyle = "rgba(0,0,0,0.35)"; ctx.stroke();
  ctx.save(); ctx.translate(gx, gy); ctx.rotate(Math.PI / 4); ctx.fillStyle = "#fff"; ctx.strokeStyle = "#000";
  ctx.lineWidth = 2; ctx.fillRect(-5, -5, 10, 10); ctx.strokeRect(-5, -5, 10, 10); ctx.restore();
  for (const [name, p] of Object.entries(S.scene.starts)) {
    const [x, y] = v.toPx(p); ctx.fillStyle = "#444"; ctx.fillRect(x - 3, y - 3, 6, 6);
    ctx.font = "11px sans-serif"; ctx.fillText(name, x + 6, y - 6);
  }
  const st = S.state;
  const robot = st && st.robot ? st.robot : (S.scene.starts[currentStart()] || S.scene.starts.default);
  const [rx, ry] = v.toPx(robot);
  if (S.handle && !S.hardware) { // the virtual coupling: handle and spring (none when a device is in the hand)
    const [hx, hy] = v.toPx(S.handle);
    ctx.strokeStyle = "rgba(31,119,180,0.5)"; ctx.setLineDash([2, 2]); ctx.beginPath(); ctx.moveTo(rx, ry); ctx.lineTo(hx, hy); ctx.stroke();
    ctx.setLineDash([]); ctx.beginPath(); ctx.arc(hx, hy, 8, 0, 2 * Math.PI); ctx.strokeStyle = "#1f77b4"; ctx.lineWidth = 2; ctx.stroke();
  }
  ctx.beginPath(); ctx.arc(rx, ry, Math.max(6, S.scene.radius * v.s), 0, 2 * Math.PI);
  ctx.fillStyle = st && st.trial ? "#1f77b4" : "rgba(31,119,180,0.45)"; ctx.fill();
  if (st && st.trial && st.trial.waiting && S.hello) { // where to press to begin
    ctx.beginPath(); ctx.arc(rx, ry, S.hello.grab_radius_m * v.s, 0, 2 * Math.PI);
    ctx.strokeStyle = "rgba(31,119,180,0.8)"; ctx.setLineDash([4, 3]); ctx.stroke(); ctx.setLineDash([]);
  }
  if (st && st.force) { // the force the device renders (master frame; same axes as the robot's)
    const f = st.force_norm || 0;
    arrow([rx, ry], st.force[0] * PX_PER_N, -st.force[1] * PX_PER_N, forceColor(f), 3);
  }
  // latency: the first frame drawn after the server applied a hand message
  if (st && st.hand_seq > S.renderedSeq && S.sent.has(st.hand_seq)) {
    S.latencies.push(performance.now() - S.sent.get(st.hand_seq));
    if (S.latencies.length > 5000) S.latencies.shift();
    for (const k of S.sent.keys()) if (k <= st.hand_seq) S.sent.delete(k);
    S.renderedSeq = st.hand_seq;
  }
}

// ------------------------------------------------------------------ messages
function say(text, cls) {
  const el = document.createElement("div"); el.className = "msg " + (cls || ""); el.textContent = text;
  $("messages").prepend(el);
  while ($("messages").children.length > 30) $("messages").lastChild.remove();
}
function send(obj) {
  if (!S.ws || S.ws.readyState !== 1) return false;
  S.ws.send(typeof obj === "string" ? obj : JSON.stringify(obj)); return true;
}
S.send = send;
function banner(text, good) {
  const b = $("banner"); if (!text) { b.classList.add("hidden"); return; }
  b.textContent = text; b.classList.toggle("good", !!good); b.classList.remove("hidden");
}
function fmt(x, d) { return x === null || x === undefined ? "–" : Number(x).toFixed(d); }
function trialName(t) { return t.label || S.hello.controllers[t.controller]; }

function onState(m) {
  S.state = m; S.lastFrameAt = performance.now();
  const t = m.trial, hide = t && t.kind === "study"; // the study hides what would name the condition
  $("r-t").textContent = t ? fmt(m.t, 2) : "–";
  $("r-f").textContent = t ? fmt(m.force_norm, 2) : "–";
  $("r-k").textContent = t && !hide ? fmt(m.k_perp, 0) : "–";
  $("r-active").textContent = t && !hide ? (m.active ? "on" : "off") : "–";
  $("r-late").textContent = t ? fmt(m.lateness_us, 0) : "–";
  $("r-trial").textContent = t ? `${t.kind}: ${trialName(t)}${t.waiting ? " — press on the robot to begin" : ""}` : "no trial";
  if (t && t.waiting) banner("Press on the robot (blue disc) and hold it to begin");
  else if (t && S.waitingShown) { S.waitingShown = false; banner(""); }
  if (t && t.waiting) S.waitingShown = true;
  if (t && t.controller === "VS" && t.kind !== "study") {
    if (!m.active && S.leftTunnel) banner("Guidance off: you left the tunnel" + (t.refine ? " — draw your path to the goal" : ""));
  }
}
function setRole(role, text) {
  S.role = role;
  const el = $("role");
  el.textContent = role === "control" ? "you have the controls" : role === "watch" ? "watching: " + (text || "another page has the controls") : (text || "");
  el.classList.toggle("off", role !== "control");
  document.querySelectorAll("aside button, aside input, aside select").forEach((e) => {
    if (e.closest("#tabs")) return;
    const answer = e.closest("#questionnaire, #preference"); // answers may be given offline: they are queued
    e.disabled = answer ? role === "watch" : role !== "control";
  });
  if (S.study && S.study.step) $("gq-block").querySelectorAll("input").forEach((e) => { e.disabled = e.disabled || !S.study.step.guided; });
}
const handlers = {
  hello(m) {
    S.hello = m; S.scene = m.scene; S.hardware = m.coupling === null; invalidate();
    $("loopinfo").textContent = `${m.device} · ${m.backend} backend · ${m.rate_hz} Hz loop · v${m.version}`;
    $("rule-hands").textContent = m.hands_off_limit_s;
    const box = $("controllers"); box.querySelectorAll("label").forEach((e) => e.remove());
    Object.entries(m.controllers).forEach(([code, name], i) => {
      const l = document.createElement("label");
      l.innerHTML = `<input type="radio" name="ctrl" value="${code}" ${i === 0 ? "checked" : ""}> ${name} (${code})`;
      box.appendChild(l);
    });
    sceneChanged(); buildQuestionnaire(); setRole(m.role);
  },
  role(m) {
    setRole(m.role, m.message); if (S.roleShown) say(m.message, m.role === "control" ? "good" : ""); S.roleShown = true;
    $("btn-take").classList.toggle("hidden", m.role === "control"); sendPending();
  },
  guidance(m) {
    S.guidance = m; invalidate();
    $("model-info").textContent = `Model: ${m.points} training points; stiffness ${m.k_perp_range.map((k) => k.toFixed(0)).join("–")} N/m` +
      (m.reference_collides ? " — the reference path collides with the scene: leave the tunnel and teach a new path" : "");
  },
  scene(m) { S.scene = m.scene; invalidate(); sceneChanged(); },
  state: onState,
  trial_started(m) {
    S.events.push(m); S.leftTunnel = false; banner(m.waiting ? "Press on the robot (blue disc) and hold it to begin" : "");
    $("loopinfo").textContent = `${S.hello.device} · ${S.hello.backend} backend · ${m.loop} at ${S.hello.rate_hz} Hz · v${S.hello.version}`;
    say(`Trial started: ${m.name} from (${m.start.map((x) => x.toFixed(3))})${m.refine ? ", refining" : ""}` +
        (m.waiting ? " — press on the robot to begin" : ""));
  },
  tunnel_left(m) { S.leftTunnel = true; S.events.push(m); say(`You left the tunnel at t = ${m.t.toFixed(2)} s: guidance is off`); banner("Guidance off: you left the tunnel"); },
  trial_end(m) {
    S.events.push(m); S.waitingShown = false; S.leftTunnel = false;
    if (m.outcome === "void") {
      banner(`Trial void: ${m.void}` + (m.kind === "study" ? " — it will be done again" : ""));
      say(`Trial void (${m.void}); not recorded${m.kind === "study" ? ": the same trial comes again" : ""}`, "error");
    } else if (m.outcome === "cancelled") {
      banner(""); say("Trial cancelled before it began: nothing recorded");
    } else {
      banner(m.outcome === "goal" ? "Goal reached" : `Trial ended: ${m.outcome}`, m.outcome === "goal");
      const t = m.time_s === null ? "" : `, time ${m.time_s.toFixed(2)} s`;
      $("last-trial").textContent = `Last trial: ${m.outcome}${t} (log ${m.log})`;
      say(`Trial ended: ${m.outcome}${t}; saved as ${m.log}`, m.success ? "good" : "");
    }
    setTimeout(() => { if (!(S.state && S.state.trial)) banner(""); }, 2500);
  },
  model_learned(m) { S.events.push(m); say(`Learned your demonstration (${(m.length_m * 100).toFixed(0)} cm): ${m.points} training points`, "good"); },
  model_updated(m) { S.events.push(m); say(`Model refined (Algorithm 1): ${m.removed} points removed, ${m.added} added; now ${m.points}`, "good"); },
  model_reset(m) { say(`Back to the scene's demonstration: ${m.points} training points`); },
  study(m) {
    const entering = m.participant && !inStudy(); S.study = m; S.events.push(m); invalidate(); showStudy(m);
    if (entering) showTab("study"); // a reload or a reconnection lands on the participant's exact step
  },
  questionnaire_saved(m) { S.events.push(m); settle((p) => p.msg.type === "questionnaire" && p.msg.condition === m.condition);
    say(m.duplicate ? "These answers were saved before: the ones on disk are kept" : `Answers saved (TLX ${m.tlx.toFixed(1)})`, "good"); },
  preference_saved(m) { S.events.push(m); settle((p) => p.msg.type === "preference");
    say(m.duplicate ? "The preference was saved before: the one on disk is kept" : "Preference saved", "good"); },
  pong(m) { S.rtts.push(performance.now() - m.t); if (S.rtts.length > 1000) S.rtts.shift(); },
  error(m) {
    S.errors.push(m.message); say(m.message, "error");
    if ((m.for === "questionnaire" || m.for === "preference") && !m.watching && S.pending.some((p) => mine(p) && p.msg.type === m.for)) {
      S.pending = S.pending.filter((p) => !(mine(p) && p.msg.type === m.for)); savePending(); // refused, not lost: not resent
      say("Those answers were not saved (see above); the form is kept: correct it and save again", "error");
    }
  },
};
function connect() {
  const query = `?client=${CLIENT}` + (TOKEN ? `&token=${encodeURIComponent(TOKEN)}` : "");
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${query}`);
  S.ws = ws; ws.opened = false;
  ws.onopen = () => { ws.opened = true; $("conn").textContent = "connected"; $("conn").classList.remove("off"); };
  ws.onclose = () => {
    $("conn").textContent = "disconnected: reconnecting…"; $("conn").classList.add("off");
    if (!ws.opened) { // refused, or down? a refusal (a new token after a restart) says so instead of retrying blind
      fetch("/api/status" + (TOKEN ? `?token=${encodeURIComponent(TOKEN)}` : "")).then((r) => {
        if (r.status === 403) r.text().then((t) => { $("conn").textContent = "refused: " + t.trim(); });
      }).catch(() => {});
    }
    S.dragging = false; S.handle = null; S.state = null; // the server releases the handle of a page that went away
    setRole(null, "the server is not reachable"); // nothing can be sent: the controls say so instead of dropping clicks
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => { const m = JSON.parse(ev.data); (handlers[m.type] || (() => {}))(m); };
}
setInterval(() => send({ type: "ping", t: performance.now() }), 1000);

// ------------------------------------------------------------------ answers: queued until the server confirms them
function savePending() { localStorage.setItem(PENDING_KEY, JSON.stringify(S.pending)); showPending(); }
function showPending() {
  const n = S.pending.length, el = $("pending");
  el.classList.toggle("hidden", n === 0);
  el.textContent = n ? `${n} answer${n > 1 ? "s" : ""} not yet saved: waiting for the server (they are kept in this browser and sent when it answers; do not clear the browser's data)` : "";
}
// an answer names its study (the id in study.json) and participant: it is only ever sent to that study
const mine = (p) => inStudy() && p.participant === S.study.participant && p.msg.study === S.study.study_id;
function queue(msg) {
  S.pending = S.pending.filter((p) => !(mine(p) && p.msg.type === msg.type && p.msg.condition === msg.condition));
  S.pending.push({ participant: S.study.participant, msg }); savePending(); sendPending();
}
function sendPending() {
  if (S.role !== "control" || !inStudy()) return;
  for (const p of S.pending) if (mine(p)) send(p.msg);
}
function settle(match) {
  const before = S.pending.length;
  S.pending = S.pending.filter((p) => !(mine(p) && match(p)));
  if (S.pending.length !== before) savePending();
}
function fillForm(msg) { // a reload with an answer not yet saved: the form shows it again
  const form = $("questionnaire");
  for (const [s, v] of Object.entries(msg.ratings)) {
    const input = form.querySelector(`input[name=tlx-${s}]`); input.value = v; input.dispatchEvent(new Event("input"));
  }
  msg.pairs.forEach((c, k) => { const r = form.querySelector(`input[name=pair-${k}][value=${c}]`); if (r) r.checked = true; });
  (msg.gq || []).forEach((v, q) => { const r = form.querySelector(`input[name=gq-${q}][value="${v}"]`); if (r) r.checked = true; });
}
S.queue = queue; // sent again on every reconnection: the server acknowledges an answer it already has without writing it twice

// ------------------------------------------------------------------ the handle (mouse, touch, pen, keyboard)
function sendHand(p) {
  if (S.role !== "control") return;
  S.seq += 1; S.sent.set(S.seq, performance.now());
  if (S.sent.size > 2000) S.sent.delete(S.sent.keys().next().value);
  send({ type: "hand", x: p, seq: S.seq, t: performance.now() });
}
canvas.addEventListener("pointerdown", (ev) => {
  if (!S.scene || S.role !== "control") return;
  const p = eventWorld(ev);
  if (S.editing) { S.editing.rect = [p, p]; canvas.setPointerCapture(ev.pointerId); return; }
  if (activeTab() === "scene") { // pick a box to move
    const i = S.scene.boxes.findIndex((b) => p[0] >= b.min[0] && p[0] <= b.max[0] && p[1] >= b.min[1] && p[1] <= b.max[1]);
    S.selectedBox = i; renderBoxes();
    if (i >= 0) { S.moving = { i, from: p, box: JSON.parse(JSON.stringify(S.scene.boxes[i])) }; canvas.setPointerCapture(ev.pointerId); }
    return;
  }
  S.dragging = true; S.handle = p; canvas.setPointerCapture(ev.pointerId); sendHand(p);
});
canvas.addEventListener("pointermove", (ev) => {
  if (!S.scene) return;
  const p = eventWorld(ev);
  if (S.editing && S.editing.rect) { S.editing.rect[1] = p; return; }
  if (S.moving) {
    const d = [p[0] - S.moving.from[0], p[1] - S.moving.from[1]], b = S.scene.boxes[S.moving.i];
    b.min = S.moving.box.min.map((x, k) => x + d[k]); b.max = S.moving.box.max.map((x, k) => x + d[k]); return;
  }
  if (S.dragging) { S.handle = p; sendHand(p); }
});
function pointerUp() {
  if (S.editing && S.editing.rect) {
    const [a, b] = S.editing.rect;
    const lo = [Math.min(a[0], b[0]), Math.min(a[1], b[1])], hi = [Math.max(a[0], b[0]), Math.max(a[1], b[1])];
    S.editing = null;
    if (hi[0] - lo[0] > 0.005 && hi[1] - lo[1] > 0.005) send({ type: "box_add", kind: $("box-kind").value, name: $("box-kind").value, min: lo, max: hi });
    return;
  }
  if (S.moving) {
    const b = S.scene.boxes[S.moving.i]; send({ type: "box_update", index: S.moving.i, min: b.min, max: b.max }); S.moving = null; return;
  }
  if (S.dragging) { S.dragging = false; S.handle = null; sendHand(null); }
}
canvas.addEventListener("pointerup", pointerUp);
canvas.addEventListener("pointercancel", pointerUp);
function keyRelease() { if (S.keyHeld && S.handle) { S.handle = null; sendHand(null); } S.keyHeld = false; }
canvas.addEventListener("blur", keyRelease); // focus elsewhere: the hand is off the handle
setInterval(() => { if (S.keyHeld && performance.now() - S.lastKey > KEY_IDLE_MS) keyRelease(); }, 250);
canvas.addEventListener("keydown", (ev) => { // keyboard: Space takes or lets go of the handle, the arrows move it
  if (!S.scene || S.role !== "control") return;
  S.lastKey = performance.now();
  const step = ev.shiftKey ? KEY_STEP / 5 : KEY_STEP;
  const d = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, step], ArrowDown: [0, -step] }[ev.key];
  if (ev.key === " " || ev.key === "Enter") {
    ev.preventDefault();
    if (S.handle) { keyRelease(); } else {
      const st = S.state; S.handle = (st && st.robot ? st.robot : S.scene.starts[currentStart()]).slice(); sendHand(S.handle);
      S.keyHeld = true;
    }
  } else if (d && S.handle) {
    ev.preventDefault(); S.handle = [S.handle[0] + d[0], S.handle[1] + d[1]]; sendHand(S.handle);
  }
});

// ------------------------------------------------------------------ panels
function activeTab() { return document.querySelector("#tabs button.active").dataset.tab; }
function showTab(name) {
  document.querySelectorAll("#tabs button").forEach((x) => { x.classList.toggle("active", x.dataset.tab === name); x.setAttribute("aria-selected", x.dataset.tab === name); });
  document.querySelectorAll(".tab").forEach((t) => t.classList.toggle("hidden", t.id !== "tab-" + name));
}
document.querySelectorAll("#tabs button").forEach((b) => b.addEventListener("click", () => showTab(b.dataset.tab)));
function sceneChanged() {
  for (const id of ["start", "demo-start"]) {
    const sel = $(id), old = sel.value; sel.innerHTML = "";
    Object.keys(S.scene.starts).forEach((k) => { const o = document.createElement("option"); o.value = o.textContent = k; sel.appendChild(o); });
    if (old && S.scene.starts[old]) sel.value = old;
  }
  renderBoxes();
}
function renderBoxes() {
  const ul = $("boxes"); ul.innerHTML = "";
  S.scene.boxes.forEach((b, i) => {
    const li = document.createElement("li");
    li.textContent = `${b.name} (${b.kind}) [${b.min.map((x) => x.toFixed(3))}]–[${b.max.map((x) => x.toFixed(3))}]`;
    if (i === S.selectedBox) li.style.fontWeight = "600";
    const del = document.createElement("button"); del.textContent = "delete"; del.setAttribute("aria-label", `delete box ${b.name} ${i + 1}`);
    del.onclick = () => send({ type: "box_delete", index: i }); del.disabled = S.role !== "control";
    li.appendChild(del); ul.appendChild(li);
  });
}
$("start").onchange = invalidate;
$("btn-start").onclick = () => send({ type: "start_trial", controller: document.querySelector("input[name=ctrl]:checked").value,
  start: $("start").value, refine: $("refine").checked });
$("btn-stop").onclick = () => send({ type: "stop_trial" });
$("btn-demo").onclick = () => send({ type: "demonstrate", start: $("demo-start").value });
$("btn-reset-model").onclick = () => send({ type: "reset_model" });
$("btn-add-box").onclick = () => { S.editing = { rect: null }; say("Drag a rectangle on the scene"); };
$("btn-study").onclick = () => send({ type: "study_start", participant: $("participant").value.trim() });
$("participant").addEventListener("keydown", (ev) => { if (ev.key === "Enter") $("btn-study").click(); });
$("btn-take").onclick = () => send({ type: "take_control" });
$("btn-study-trial").onclick = () => send({ type: "study_trial" });
$("btn-study-stop").onclick = () => send({ type: "stop_trial" });
$("btn-study-void").onclick = () => send({ type: "stop_trial", void: true });
$("btn-study-leave").onclick = () => send({ type: "study_leave" });

// ------------------------------------------------------------------ study mode
function buildQuestionnaire() {
  const h = S.hello, scales = $("tlx-scales"), pairs = $("tlx-pairs"), gq = $("gq");
  scales.innerHTML = ""; pairs.innerHTML = ""; gq.innerHTML = "";
  for (const s of h.tlx_scales) {
    const [title, question, low, high] = TLX[s], row = document.createElement("div"); row.className = "scale unset";
    row.innerHTML = `<div class="q"><b id="tlx-${s}-t">${title}</b> — ${question}</div>` +
      `<div class="slider"><span class="end">${low}</span><input type="range" min="0" max="100" step="5" value="50" ` +
      `name="tlx-${s}" aria-labelledby="tlx-${s}-t" aria-valuetext="not answered" data-set="0"><span class="end">${high}</span>` +
      `<output>not answered</output></div>`;
    const input = row.querySelector("input");
    const set = () => { input.dataset.set = "1"; row.classList.remove("unset"); row.querySelector("output").textContent = input.value;
      input.setAttribute("aria-valuetext", `${input.value} of 100`); };
    input.addEventListener("input", set); input.addEventListener("change", set);
    input.addEventListener("pointerdown", () => setTimeout(set, 0)); // a click on the middle also answers it
    input.addEventListener("keydown", (e) => { if (e.key === " " || e.key === "Enter") { e.preventDefault(); set(); } });
    scales.appendChild(row);
  }
  h.tlx_pairs.forEach(([a, b], k) => {
    const row = document.createElement("fieldset"); row.className = "pair";
    row.innerHTML = `<legend>Pair ${k + 1} of ${h.tlx_pairs.length}</legend>` +
      `<label><input type="radio" name="pair-${k}" value="${a}" required> ${TLX[a][0]}</label>` +
      `<label><input type="radio" name="pair-${k}" value="${b}"> ${TLX[b][0]}</label>`;
    pairs.appendChild(row);
  });
  GQ_TEXT.forEach((text, q) => {
    const row = document.createElement("fieldset"); row.className = "gqrow";
    row.innerHTML = `<legend>${text}</legend>` + h.gq_values.map((v, i) =>
      `<label><input type="radio" name="gq-${q}" value="${v}" ${i === 0 ? "required" : ""}> ${GQ_LABELS[i]}</label>`).join("");
    gq.appendChild(row);
  });
}
function showStudy(m) {
  const info = $("study-step"), inside = !!m.participant;
  document.body.classList.toggle("studying", inside);
  for (const id of ["questionnaire", "preference", "btn-study-trial", "study-trial-buttons", "btn-study-leave"]) $(id).classList.add("hidden");
  if (!inside) { info.textContent = "No study running."; return; }
  $("btn-study-leave").classList.remove("hidden");
  const step = m.step;
  const head = `Participant ${m.participant} (subject ${m.subject}${m.resumed ? ", resumed" : ""}) — step ${step.done + 1} of ${step.total}. `;
  if (step.kind === "trial") {
    info.textContent = head + `${step.familiarisation ? "Familiarisation" : "Trial " + step.trial} in ${step.label} of 4.`;
    $("btn-study-trial").classList.remove("hidden"); $("study-trial-buttons").classList.remove("hidden");
  } else if (step.kind === "questionnaire") {
    info.textContent = head + `Questions about ${step.label}.`;
    $("q-cond").textContent = `— ${step.label}`; $("gq-block").classList.toggle("hidden", !step.guided);
    $("gq-block").querySelectorAll("input").forEach((e) => { e.disabled = !step.guided || S.role !== "control"; }); // unasked: not required
    const form = $("questionnaire");
    if (form.dataset.condition !== step.condition) {
      form.reset(); resetSliders(); form.dataset.condition = step.condition;
      const waiting = S.pending.find((p) => mine(p) && p.msg.type === "questionnaire" && p.msg.condition === step.condition);
      if (waiting) fillForm(waiting.msg);
    }
    form.classList.remove("hidden");
  } else if (step.kind === "preference") {
    info.textContent = head + "The last question.";
    $("pref-options").innerHTML = step.order.map((c, i) =>
      `<label><input type="radio" name="pref" value="${c}" ${i === 0 ? "required" : ""}> condition ${i + 1}</label>`).join("");
    $("preference").classList.remove("hidden");
  } else {
    info.textContent = `Participant ${m.participant} (subject ${m.subject}): the study is complete. Thank you!`;
  }
  showPending(); sendPending();
}
function resetSliders() {
  document.querySelectorAll("#tlx-scales .scale").forEach((row) => {
    const input = row.querySelector("input"); input.value = 50; input.dataset.set = "0"; row.classList.add("unset");
    row.querySelector("output").textContent = "not answered"; input.setAttribute("aria-valuetext", "not answered");
  });
}
$("questionnaire").onsubmit = (ev) => {
  ev.preventDefault();
  const form = ev.target, f = new FormData(form), h = S.hello, step = S.study.step;
  const missing = h.tlx_scales.filter((s) => form.querySelector(`input[name=tlx-${s}]`).dataset.set !== "1").map((s) => TLX[s][0]);
  h.tlx_pairs.forEach((_, k) => { if (f.get("pair-" + k) === null) missing.push(`pair ${k + 1}`); });
  if (step.guided) [0, 1, 2].forEach((q) => { if (f.get("gq-" + q) === null) missing.push(`Q${q + 1}`); });
  if (missing.length) { say(`Please answer every item: ${missing.join(", ")} not answered yet`, "error"); return; } // never 0 for a blank
  const ratings = Object.fromEntries(h.tlx_scales.map((s) => [s, Number(f.get("tlx-" + s))]));
  const pairs = h.tlx_pairs.map((_, k) => f.get("pair-" + k));
  const gq = step.guided ? [0, 1, 2].map((q) => Number(f.get("gq-" + q))) : null;
  queue({ type: "questionnaire", study: S.study.study_id, condition: step.condition, ratings, pairs, gq });
};
$("preference").onsubmit = (ev) => {
  ev.preventDefault();
  const preferred = new FormData(ev.target).get("pref");
  if (preferred === null) { say("Please choose a condition", "error"); return; }
  queue({ type: "preference", study: S.study.study_id, preferred });
};

showPending();
connect();
requestAnimationFrame(draw);
