// The teacher's page. State comes from the GUI node over a WebSocket; every command is a POST that
// returns only when the LCI has acknowledged it (its record is on disk) or has refused.
"use strict";

let S = null;            // the last snapshot
let selected = null;     // the robot the keyboard acts on
const answered = {};     // robot -> request id this page answered (until the next state shows it gone)
const panels = {};       // robot id -> {root, parts}
const KINDS = [["private", "private"], ["shared", "passive-shared"], ["calculated", "calculated"]];
const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined) ? "—" : (typeof v === "number" ? v.toFixed(d) : String(v));

function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v; else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v); else e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k);
  return e;
}

// ---------------------------------------------------------------- errors: shown until dismissed
function showError(msg) {
  const box = $("errors");
  const row = el("div", {class: "err"}, el("span", {text: `${new Date().toLocaleTimeString()} ${msg}`}),
                 el("button", {text: "✕", title: "dismiss", onclick: () => row.remove()}));
  box.prepend(row);
  while (box.children.length > 8) box.lastChild.remove();
}

// ---------------------------------------------------------------- commands
// the page token the GUI wrote into this page: it takes commands only with it (another site cannot read it)
const PAGE_TOKEN = (document.querySelector('meta[name="flexmlfd-token"]') || {}).content || "";
async function send(robot, body) {
  const p = panels[robot];
  const what = body.op === "mode" ? `mode ${body.mode}` : `${body.op}${body.action ? " " + body.action : ""}`;
  if (p) { p.ack.textContent = `sending ${what}…`; p.ack.className = "ack busy"; }
  let reply;
  try {
    const r = await fetch("/api/command", {method: "POST", headers: {"Content-Type": "application/json",
                                                                     "X-Flexmlfd-Token": PAGE_TOKEN},
      body: JSON.stringify({...body, robot, teacher: $("teacher-name").value})});
    reply = await r.json();
  } catch (e) {
    reply = {ok: false, error: `${robot}: the GUI did not answer (${e}); the ${body.op} is not recorded`};
  }
  if (p) {
    p.ack.className = "ack";
    p.ack.textContent = reply.ok ? `✓ ${what}${reply.seq ? " recorded (#" + reply.seq + ")" : " done"}` : `✗ ${what} not done`;
  }
  if (!reply.ok) showError(reply.error || `${robot}: ${what} failed`);
  return reply;
}

function demonstrate(robot, action) {
  const r = S && S.robots.find((x) => x.id === robot);
  const req = r && r.request;
  return send(robot, {op: "demonstration", action, request_id: req ? req.id : null}).then((reply) => {
    if (reply.ok && req) { answered[robot] = req.id; hideAnswered(); render(); advance(robot); }
    return reply;
  });
}

function correct(robot, action) {
  const r = S && S.robots.find((x) => x.id === robot);
  const last = r && r.last_autonomous;
  return send(robot, {op: "correction", action, tick: last ? last.tick : null});
}

// ---------------------------------------------------------------- robot panels
// a feature's value as a person reads it: its unit, "not seen" for the sensing model's out-of-view value
function featText(v, m) {
  if (v === null || v === undefined) return "—";
  if (m && m.unseen !== null && m.unseen !== undefined && Math.abs(v - m.unseen) < 1e-9) return "not seen";
  if (m && m.type === "bool") return v >= 0.5 ? "yes" : "no";
  if (m && m.type === "discrete") return String(Math.round(v));
  const d = (m && m.unit === "mm") || Math.abs(v) >= 100 ? 0 : 2;
  return fmt(v, d) + (m && m.unit ? ` ${m.unit}` : "");
}

function makePanel(r) {
  const parts = {};
  parts.bar = el("div", {class: "bar"}, parts.name = el("span", {class: "name", text: r.id}),
                 parts.barText = el("span", {class: "bartext"}), parts.counts = el("span", {class: "counts"}));
  parts.mode = el("select", {title: "mode", onchange: (e) => send(r.id, {op: "mode", mode: e.target.value})});
  for (const m of ["off", "manual", "non_interactive", "cba", "autonomous"]) parts.mode.append(el("option", {value: m, text: m}));
  parts.doing = el("div", {class: "doing"});
  parts.rec = el("span", {class: "rec"});
  parts.demo = el("div", {class: "row acts"}, el("span", {class: "lbl", text: "demo"}));
  parts.corr = el("div", {class: "row acts"}, parts.corrLbl = el("span", {class: "lbl", text: "correct", title: "correct the last autonomous step"}));
  (r.actions || S.actions).forEach((a, i) => {
    parts.demo.append(el("button", {class: "demo", "data-action": a, "data-op": "demonstration",
      title: `demonstrate ${a} (key ${i + 1})`, text: `${i + 1} ${a}`, onclick: () => demonstrate(r.id, a)}));
    parts.corr.append(el("button", {class: "corr", "data-action": a, "data-op": "correction",
      title: `correct the last autonomous step to ${a} (Shift+${i + 1})`, text: a, onclick: () => correct(r.id, a)}));
  });
  parts.undo = el("button", {class: "undo", text: "undo", title: "undo the last demonstration or correction (u)",
                             onclick: () => send(r.id, {op: "undo"})});
  parts.ack = el("div", {class: "ack"});
  parts.state = el("div", {class: "feats"});
  parts.cells = {};
  const meta = r.meta || {};
  for (const [kind, label] of KINDS) {
    const names = Object.entries(r.features || S.features).filter(([, k]) => k === kind).map(([n]) => n);
    if (!names.length) continue;
    const grp = el("div", {class: "grp"}, el("span", {class: "k", text: label}));
    parts.state.append(grp);
    for (const n of names) {
      const v = el("b");
      const cell = el("span", {class: "f", "data-feature": n, "data-kind": kind,
                               title: `${n} (${label}${meta[n] && meta[n].unit ? ", " + meta[n].unit : ""})`},
                      el("i", {text: n}), v);
      parts.cells[n] = {cell, v};
      grp.append(cell);
    }
  }
  const root = el("div", {class: "panel", "data-robot": r.id, onclick: () => select(r.id)},
    parts.bar,
    el("div", {class: "body"},
      el("div", {class: "row"}, parts.mode, parts.undo, parts.rec),
      parts.doing,
      parts.rec, parts.demo, parts.corr, parts.ack, parts.state));
  $("robots").append(root);
  return {root, ...parts};
}

function updatePanel(r) {
  const p = panels[r.id] || (panels[r.id] = makePanel(r));
  const labels = {disconnected: "not connected", waiting: "waiting", executing: "executing", replay: "replay"};
  p.bar.className = `bar bar-${r.bar}`;
  p.root.dataset.bar = r.bar;
  p.root.dataset.mode = r.mode || "";
  p.root.dataset.pending = r.request ? String(r.request.id) : "";
  p.root.dataset.kind = r.kind || "";
  p.root.dataset.tick = r.tick === null ? "" : String(r.tick);
  p.root.dataset.action = r.action || "";
  p.root.dataset.confidence = r.confidence === null || r.confidence === undefined ? "" : String(r.confidence);
  p.root.dataset.lastManual = r.last_manual ? `${r.last_manual.tick}:${r.last_manual.action}` : "";
  p.bar.title = {disconnected: "not connected", waiting: "waiting for a demonstration", executing: "executing",
                 replay: "a recorded session, replayed"}[r.bar] || "";
  p.barText.textContent = S.replay ? (r.bar === "waiting" ? "replay · waiting" : "replay")
    : labels[r.bar] + (r.lci_alive ? "" : " (LCI)") + (r.robot_alive ? "" : " (robot)");
  if (document.activeElement !== p.mode && r.mode) p.mode.value = r.mode;
  const req = r.request;
  if (r.bar === "disconnected") p.doing.textContent = "—";
  else if (req) p.doing.textContent = `request #${req.id} · ${fmt(S.clock ? S.clock.time - req.since : 0, 1)} s`;
  else p.doing.textContent = `${r.kind || "—"}: ${r.action || "(holding still)"}` +
    // how sure the policy is of the action the robot executes (Confident Execution's confidence)
    (r.confidence !== null && r.confidence !== undefined && r.action ? ` (conf. ${fmt(r.confidence)})` : "") +
    // an autonomous robot acting on an answer its policy is unsure of (in CBA mode it would have asked)
    (r.kind === "autonomous" && r.mode === "autonomous" && r.confident === false ? " · unsure" : "") +
    (r.mode === "manual" && r.last_manual ? ` · last driven: ${r.last_manual.action} (tick ${r.last_manual.tick})` : "") +
    // the clock's episode verdict and the learned test leave robots that are off or in manual out
    (r.mode === "off" || r.mode === "manual" ? " · not counted for the episode's end or for learned" : "");
  p.rec.textContent = req && req.recommendation ? `suggests ${req.recommendation} (conf. ${fmt(req.confidence)})`
    : (req ? "no suggestion yet" : "");
  p.demo.querySelectorAll("button").forEach((b) => b.classList.toggle("rec-btn", !!(req && b.dataset.action === req.recommendation)));
  const last = r.last_autonomous;
  p.corrLbl.textContent = last ? `correct t${last.tick} ${last.action}` : "correct";
  p.counts.textContent = `d ${r.demonstrations} · c ${r.corrections} · u ${r.undos}`;
  p.counts.title = `demonstrations ${r.demonstrations}, corrections ${r.corrections}, undos ${r.undos}`;
  // controls enabled only when they can act (the GUI says when, by the LCI's rules)
  const can = r.can || {};
  p.demo.querySelectorAll("button").forEach((b) => { b.disabled = !can.demonstrate; });
  p.corr.querySelectorAll("button").forEach((b) => { b.disabled = !can.correct; });
  p.undo.disabled = !can.undo;
  p.mode.disabled = !can.mode;
  const state = req ? req.state : r.state;  // while waiting: the state the request is about
  const meta = r.meta || {};
  for (const [kind] of KINDS) {
    for (const [n, v] of Object.entries((state && state[kind]) || {})) {
      const c = p.cells[n];
      if (!c) continue;
      const text = featText(v, meta[n]);
      c.v.textContent = text;
      c.cell.dataset.value = String(v);
      c.cell.classList.toggle("unseen", text === "not seen");
    }
  }
  p.root.classList.toggle("sel", selected === r.id);
}

// the order holds still while the pointer is over the panels, so that a click never lands on a panel
// that has just moved under it; it catches up when the pointer leaves
let pointerOnPanels = false;
$("robots").addEventListener("pointerenter", () => { pointerOnPanels = true; });
$("robots").addEventListener("pointerleave", () => { pointerOnPanels = false; if (S) orderPanels(); });

function orderPanels() {  // waiting robots first, in the order the selection function takes them
  if (pointerOnPanels) return;
  const box = $("robots");
  // the GUI's order (view.panel_order), less a request this page has just had answered (hideAnswered)
  const bar = Object.fromEntries(S.robots.map((r) => [r.id, r.bar]));
  const first = (S.order || []).filter((id) => bar[id] === "waiting");
  [...first, ...S.robots.map((r) => r.id).filter((id) => !first.includes(id))].forEach((id, i) => {
    const p = panels[id];
    if (p && box.children[i] !== p.root) box.insertBefore(p.root, box.children[i] || null);
  });
}

// ---------------------------------------------------------------- queue, map, figures
function select(rid) {
  selected = rid;
  for (const [id, p] of Object.entries(panels)) p.root.classList.toggle("sel", id === rid);
  $("queue-sel").textContent = rid ? `— selected: ${rid}` : "";
  document.body.dataset.selected = rid || "";
  renderQueue();
}

function advance(done) {  // after answering, move to the next request in the queue
  const next = S.queue.find((q) => q.robot !== done);
  select(next ? next.robot : done);
}

function renderQueue() {
  if (!S) return;
  const ol = $("queue");
  ol.replaceChildren(...S.queue.map((q) => el("li", {class: q.robot === selected ? "sel" : "", "data-robot": q.robot,
    onclick: () => select(q.robot),
    text: `${q.robot} · #${q.request_id} · ${fmt(q.wait_s, 1)} s` + (q.recommendation ? ` · ${q.recommendation} ${fmt(q.confidence)}` : "")})));
  if (!S.queue.length) ol.append(el("li", {class: "empty", text: "no pending requests"}));
}

function drawMap() {
  const c = $("map"), g = c.getContext("2d"), a = S.arena, W = c.width, m = 10;
  const k = (W - 2 * m) / (2 * a.half_size);
  const X = (x) => m + (x + a.half_size) * k, Y = (y) => m + (a.half_size - y) * k;
  g.clearRect(0, 0, W, W);
  g.strokeStyle = "#333"; g.lineWidth = 2; g.strokeRect(m, m, W - 2 * m, W - 2 * m);
  for (const b of a.marks || []) {
    g.fillStyle = b.colour; g.beginPath(); g.arc(X(b.x), Y(b.y), 7, 0, 7); g.fill();
    g.fillStyle = "#000"; g.fillText(b.label, X(b.x) + 9, Y(b.y) + 4);
  }
  const col = {disconnected: "#6b7280", executing: "#16a34a", waiting: "#dc2626", replay: "#2563eb"};
  for (const r of S.robots) {
    if (!r.pose) continue;
    const x = X(r.pose.x), y = Y(r.pose.y), rad = Math.max(4, r.pose.r * k);
    g.fillStyle = col[r.bar]; g.beginPath(); g.arc(x, y, rad, 0, 7); g.fill();
    g.strokeStyle = r.id === selected ? "#f59e0b" : "#000"; g.lineWidth = r.id === selected ? 3 : 1; g.stroke();
    g.beginPath(); g.moveTo(x, y); g.lineTo(x + 1.8 * rad * Math.cos(r.pose.yaw), y - 1.8 * rad * Math.sin(r.pose.yaw)); g.stroke();
    g.fillStyle = "#000"; g.fillText(r.id.replace(/^robot/, "r"), x + rad + 2, y - rad);
  }
}

function bars(title, values, cls, max, digits) {
  const rows = [el("div", {class: "fbar"}, el("b", {text: title}))];
  for (const [k, v] of Object.entries(values)) {
    rows.push(el("div", {class: "fbar"}, el("span", {class: "lbl", text: k}),
      el("span", {class: "track"}, el("span", {class: `fill ${cls}`, style: `width:${Math.min(100, 100 * v / (max || 1))}%`})),
      el("span", {class: "num", text: fmt(v, digits)})));
  }
  return rows;
}

function drawFigures() {
  const f = S.figures;
  $("f-demos").textContent = f.demonstrations_total;
  $("f-corr").textContent = f.corrections_total;
  $("f-lrp").textContent = `${fmt(f.longest_request_period_s, 1)} s`;
  $("f-wait").textContent = `${fmt(f.mean_wait_s, 2)} s`;
  const maxd = Math.max(1, ...Object.values(f.demonstrations));
  $("f-bars").replaceChildren(...bars("demonstrations", f.demonstrations, "", maxd, 0),
                              ...bars("autonomy", f.autonomy, "auto", 1, 2));
  const c = $("autonomy"), g = c.getContext("2d"), s = f.autonomy_series, W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  g.fillStyle = "#000"; g.fillText("fleet autonomy over time", 4, 10);
  if (s.length < 2) return;
  const t0 = s[0][0], t1 = s[s.length - 1][0];
  g.strokeStyle = "#16a34a"; g.lineWidth = 2; g.beginPath();
  s.forEach(([t, v], i) => { const x = 4 + (W - 8) * (t - t0) / Math.max(1e-9, t1 - t0), y = H - 4 - (H - 18) * v;
    i ? g.lineTo(x, y) : g.moveTo(x, y); });
  g.stroke();
}

function hideAnswered() {
  // a request this page has had acknowledged is answered, even if the next state has not come yet
  for (const r of S.robots) {
    if (r.request && answered[r.id] !== undefined && r.request.id <= answered[r.id]) {
      r.request = null;
      if (r.bar === "waiting") r.bar = "executing";
      if (r.can) r.can.demonstrate = r.mode === "manual";
    }
  }
  S.queue = S.queue.filter((q) => !(answered[q.robot] !== undefined && q.request_id <= answered[q.robot]));
}

function render() {
  $("fleet").textContent = `${S.fleet} · teacher: ${S.teacher} · f(D): ${S.selection}`;
  $("clock").textContent = S.clock ? `t ${S.clock.tick} · ${fmt(S.clock.time, 1)} s · episode ${S.clock.episode} (${S.clock_mode})` : "clock: waiting";
  $("policy").textContent = S.replay ? "policy service: not needed (replay)" : `policy service: ${S.policy_alive ? "up" : "down"}`;
  $("policy").className = `chip ${S.replay ? "" : (S.policy_alive ? "good" : "bad")}`;
  $("replay").classList.toggle("hidden", !S.replay);
  document.body.classList.toggle("replay", !!S.replay);
  $("finished").classList.toggle("hidden", !S.finished);
  const sel = S.robots.find((x) => x.id === selected);
  $("help-actions").textContent = ((sel && sel.actions) || S.actions).map((a, i) => `${i + 1} ${a}`).join(", ") +
    (sel ? ` (${sel.id})` : "");
  for (const r of S.robots) updatePanel(r);
  orderPanels();
  renderQueue();
  drawMap();
  drawFigures();
  const act = $("activity");
  act.replaceChildren(...S.activity.slice(0, 30).map((a) => el("li", {text: `${fmt(a.time, 1)} s ${a.robot} ${a.kind}${a.action ? " " + a.action : ""}${a.kind === "mode" ? " → " + a.mode : ""}`})));
  document.body.dataset.version = String(S.version);
}

// ---------------------------------------------------------------- keyboard
document.addEventListener("keydown", (e) => {
  if (!S || e.target.tagName === "INPUT" || e.target.tagName === "SELECT" || e.ctrlKey || e.metaKey || e.altKey) return;
  const ids = S.robots.map((r) => r.id);
  const digit = /^Digit([1-9])$/.exec(e.code);
  if (e.key === "n" || e.key === " ") {
    e.preventDefault();
    if (S.queue.length) select(S.queue[0].robot); else showError("no pending request to take");
  } else if (digit) {
    e.preventDefault();
    if (!selected) { showError("select a robot first (n takes the next request)"); return; }
    const sel = S.robots.find((x) => x.id === selected);
    const a = ((sel && sel.actions) || S.actions)[Number(digit[1]) - 1];
    if (!a) return;
    (e.shiftKey ? correct : demonstrate)(selected, a);
  } else if (e.key === "u" && selected) {
    send(selected, {op: "undo"});
  } else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
    const i = ids.indexOf(selected), d = e.key === "ArrowRight" ? 1 : -1;
    select(ids[((i < 0 ? 0 : i + d) + ids.length) % ids.length]);
  } else if (e.key === "Escape") {
    select(null);
  } else if (e.key === "?") {
    $("help").classList.toggle("hidden");
  }
});
$("help-btn").onclick = () => $("help").classList.toggle("hidden");

// ---------------------------------------------------------------- live state
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { $("link").textContent = "page: live"; $("link").className = "chip good"; };
  ws.onmessage = (m) => { S = JSON.parse(m.data); hideAnswered(); render(); };
  ws.onclose = () => {
    $("link").textContent = "page: GUI not reachable, retrying"; $("link").className = "chip bad";
    for (const p of Object.values(panels)) { p.bar.className = "bar bar-disconnected"; p.root.dataset.bar = "disconnected"; p.barText.textContent = "not connected (GUI)"; }
    setTimeout(connect, 1000);
  };
}
connect();
