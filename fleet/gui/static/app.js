// The teacher's page. State comes from the GUI node over a WebSocket; every command is a POST that
// returns only when the LCI has acknowledged it (its record is on disk) or has refused.
//
// What a command means is fixed by what the person saw, not by what is current when it arrives:
// a demonstration carries the request id its panel showed, a correction the tick of the step chosen in
// the panel's strip of recent autonomous steps (or held when the person began: Shift pressed, the
// pointer into the correction row), and a click on a panel that has just moved or changed under the
// pointer is not sent at all.
"use strict";

let S = null;            // the last snapshot
let selected = null;     // the robot the keyboard acts on
let selReq = null;       // the request id the selected robot's panel showed when it was selected
const answered = {};     // robot -> {id, action}: the request this page answered (until the state shows it gone)
const panels = {};       // robot id -> {root, parts}
const target = {};       // robot -> {tick, chosen}: the autonomous step a correction relabels
const withdrawnSeen = {};  // robot -> {id, at}: when this page first showed a withdrawal
const KINDS = [["private", "private"], ["shared", "passive-shared"], ["calculated", "calculated"]];
const GUARD_MS = 1000;   // a click within this long of its panel moving or changing under the pointer is not sent
const WITHDRAWN_MS = 5000;  // how long a panel says its request was withdrawn
const $ = (id) => document.getElementById(id);
const fmt = (v, d = 2) => (v === null || v === undefined) ? "—" : (typeof v === "number" ? v.toFixed(d) : String(v));
const robotOf = (id) => S && S.robots.find((x) => x.id === id);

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

function note(robot, text, bad = true) {  // a panel's own line about its last command
  const p = panels[robot];
  if (p) { p.ack.textContent = text; p.ack.className = bad ? "ack bad" : "ack"; }
}

// ---------------------------------------------------------------- commands
// the page token the GUI wrote into this page: it takes commands only with it (another site cannot read it)
const PAGE_TOKEN = (document.querySelector('meta[name="flexmlfd-token"]') || {}).content || "";
async function send(robot, body) {
  const p = panels[robot];
  const what = body.op === "mode" ? `mode ${body.mode}` :
    `${body.op}${body.tick !== undefined && body.tick !== null ? " t" + body.tick : ""}${body.action ? " " + body.action : ""}`;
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
    p.ack.className = reply.ok ? "ack" : "ack bad";
    p.ack.textContent = reply.ok ? `✓ ${what}${reply.seq ? " recorded (#" + reply.seq + ")" : " done"}`
      : `✗ ${what} not done: ${(reply.error || "").replace(/^[^:]*: /, "")}`;
  }
  if (!reply.ok) showError(reply.error || `${robot}: ${what} failed`);
  return reply;
}

// a click on a panel that moved or changed under the pointer less than GUARD_MS ago: what the person aimed
// at is not what is there now, so nothing is sent
function jumped(robot, what) {
  const p = panels[robot];
  const since = p ? performance.now() - Math.max(p.arrivedAt || 0, what === "demonstration" ? p.reqAt || 0 : 0) : 1e9;
  if (since >= GUARD_MS) return false;
  const msg = `${robot}: not sent: its panel ${what === "demonstration" && p.reqAt > (p.arrivedAt || 0) ?
    "showed a new request" : "moved under the pointer"} ${fmt(since / 1000, 1)} s before the click; look again`;
  note(robot, "✗ " + msg.replace(/^[^:]*: /, ""));
  showError(msg);
  return true;
}

function demonstrate(robot, action, reqId) {
  const r = robotOf(robot);
  const req = r && r.request;
  if (reqId !== undefined && reqId !== null && req && req.id !== reqId) {
    const msg = `${robot}: not sent: request #${reqId} is gone (the panel shows #${req.id} now); look again`;
    note(robot, "✗ " + msg.replace(/^[^:]*: /, "")); showError(msg);
    return Promise.resolve({ok: false});
  }
  const id = reqId !== undefined && reqId !== null ? reqId : (req ? req.id : null);
  return send(robot, {op: "demonstration", action, request_id: id}).then((reply) => {
    if (reply.ok && id !== null) {
      answered[robot] = {id, action}; hideAnswered(); render();
      if (selected === robot) advance(robot);  // not if the person has turned to another robot meanwhile
    }
    return reply;
  });
}

function stepsShown(r) {  // the autonomous steps r's strip shows, newest first (held still under the pointer)
  const p = panels[r.id];
  return (p && p.shownSteps) || (r.recent || []).slice().reverse();
}

function corrTarget(r) {  // the step a correction of r relabels now: chosen or held, else the newest shown
  const shown = stepsShown(r);
  const t = target[r.id];
  if (t) {
    const s = shown.find((x) => x.tick === t.tick);
    if (s) return {...s, chosen: !!t.chosen, held: !t.chosen};
    delete target[r.id];  // it left the strip
  }
  return shown.length ? {...shown[0], chosen: false, held: false} : null;
}

function correct(robot, action) {
  const r = robotOf(robot);
  const step = r && corrTarget(r);
  if (!step) { showError(`${robot}: no autonomous step to correct`); return Promise.resolve({ok: false}); }
  return send(robot, {op: "correction", action, tick: step.tick}).then((reply) => {
    if (reply.ok) {
      for (const s of [...(r.recent || []), ...stepsShown(r)]) if (s.tick === step.tick) s.corrected = action;
      delete target[robot];
      render();
    }
    return reply;
  });
}

function hold(robot) {  // the person begins a correction: the step on screen now is the one it names, and
  const r = robotOf(robot);  // the strip holds still while the pointer is on it (or Shift is down)
  if (!r || !panels[robot]) return;
  const shown = stepsShown(r);
  if (shown.length && !(target[robot] && target[robot].chosen)) target[robot] = {tick: shown[0].tick, chosen: false};
  render();
}

function release(robot) {
  if (target[robot] && !target[robot].chosen) delete target[robot];
  if (S) render();
}

function holding(p, rid) {  // from the pointer's actual place (enter/leave events can be missed when panels move)
  return p.judge.matches(":hover") || shiftHeld === rid;
}

function toggleHold(robot) {  // hold the robot still to judge its steps, or let it go on (its mode unchanged)
  const r = robotOf(robot);
  if (!r || !r.mode) return Promise.resolve({ok: false});
  return send(robot, {op: "hold", hold: !r.held, mode: r.mode});
}

function choose(robot, tick) {
  target[robot] = {tick, chosen: true};
  select(robot);
  render();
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

function short(actions) {  // each action's shortest unique prefix: the strip's compact labels (F, L, R, Se, St)
  const out = {};
  for (const a of actions) {
    let n = 1;
    while (actions.some((b) => b !== a && b.slice(0, n) === a.slice(0, n)) && n < a.length) n += 1;
    out[a] = a.slice(0, n);
  }
  return out;
}

function guarded(robot, what, fn) {  // a panel's button: not sent if the panel just moved or changed under it
  return () => { if (!jumped(robot, what)) fn(); };
}

function makePanel(r) {
  const parts = {};
  parts.bar = el("div", {class: "bar"}, parts.rank = el("span", {class: "rank"}),
                 parts.name = el("span", {class: "name", text: r.id}),
                 parts.barText = el("span", {class: "bartext"}), parts.counts = el("span", {class: "counts"}));
  parts.mode = el("select", {title: "mode", onchange: (e) => send(r.id, {op: "mode", mode: e.target.value})});
  for (const m of ["off", "manual", "non_interactive", "cba", "autonomous"]) parts.mode.append(el("option", {value: m, text: m}));
  parts.doing = el("div", {class: "doing"});
  parts.rec = el("span", {class: "rec"});
  parts.demo = el("div", {class: "row acts", title: "demonstrate: answer the request (keys 1-9)"});
  parts.strip = el("div", {class: "strip", title: "its last autonomous steps, newest first: click one to correct it " +
                                                 "(the strip holds still while the pointer is on it)"});
  parts.corr = el("div", {class: "row acts corr-row"}, parts.corrLbl = el("span", {class: "lbl", text: "correct"}));
  // the strip and the correction buttons: where a correction is judged and given
  parts.judge = el("div", {class: "judge", onpointerenter: () => hold(r.id), onpointerleave: () => release(r.id)},
                   parts.strip, parts.corr);
  (r.actions || S.actions).forEach((a, i) => {
    parts.demo.append(el("button", {class: "demo", "data-action": a, "data-op": "demonstration",
      title: `demonstrate ${a} (key ${i + 1})`, text: `${i + 1} ${a}`,
      onclick: guarded(r.id, "demonstration", () => {
        const x = robotOf(r.id);
        demonstrate(r.id, a, x && x.request ? x.request.id : null);
      })}));
    parts.corr.append(el("button", {class: "corr", "data-action": a, "data-op": "correction",
      title: `relabel the marked step to ${a} (Shift+${i + 1})`, text: a,
      onclick: guarded(r.id, "correction", () => correct(r.id, a))}));
  });
  parts.undo = el("button", {class: "undo", text: "undo", title: "undo the last demonstration or correction (u)",
                             onclick: guarded(r.id, "undo", () => send(r.id, {op: "undo"}))});
  parts.hold = el("button", {class: "hold", "data-op": "hold", text: "hold",
                             title: "hold the robot still while you judge its steps; again to let it go on (h)",
                             onclick: guarded(r.id, "hold", () => toggleHold(r.id))});
  parts.eps = el("div", {class: "eps"});
  parts.hint = el("div", {class: "hint"});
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
      el("div", {class: "row"}, parts.mode, parts.undo, parts.hold, parts.eps),
      parts.doing, parts.rec, parts.demo, parts.judge, parts.hint, parts.ack, parts.state));
  $("robots").append(root);
  return {root, ...parts, arrivedAt: 0, reqAt: 0, reqId: null, shownSteps: null, short: short(r.actions || S.actions)};
}

const WHY = {confident: "another label made the policy sure of it", episode: "a new episode began",
             mode: "its mode was switched", answered: "answered"};

function doingText(r) {
  const req = r.request, a = answered[r.id];
  if (r.bar === "disconnected") return "—";
  if (r.bar === "finished") return "the session has ended";
  if (r.bar === "held") return `t${r.tick} held still by the teacher: it acts again on "go on" (h)`;
  if (req) return `t${req.tick} asks: request #${req.id} · waiting ${fmt(S.clock ? S.clock.time - req.since : 0, 1)} s`;
  if (a && r.kind === "waiting") return `answered #${a.id} with ${a.action}: it runs that next`;
  if (r.bar === "waiting") return `t${r.tick} request #${r.pending_id}: its state is on the way`;
  const w = r.withdrawn, seen = w && withdrawnSeen[r.id];
  if (w && seen && seen.id === w.id && performance.now() - seen.at < WITHDRAWN_MS && (r.kind !== "request"))
    return `request #${w.id} withdrawn: ${w.reason === "mode" ? "switched to " + r.mode : (WHY[w.reason] || w.reason)}`;
  return `t${r.tick === null ? "—" : r.tick} ${r.kind || "—"}: ${r.action || "(holding still)"}` +
    // how sure the policy is of the action the robot executes (Confident Execution's confidence)
    (r.confidence !== null && r.confidence !== undefined && r.action ? ` (conf. ${fmt(r.confidence)})` : "") +
    // an autonomous robot acting on an answer its policy is unsure of (in CBA mode it would have asked)
    (r.kind === "autonomous" && r.mode === "autonomous" && r.confident === false ? " · unsure" : "") +
    (r.mode === "manual" && r.last_manual ? ` · last driven: ${r.last_manual.action} (tick ${r.last_manual.tick})` : "") +
    // the clock's episode verdict and the learned test leave robots that are off or in manual out
    (r.mode === "off" || r.mode === "manual" ? " · not counted for the episode's end or for learned" : "");
}

function suggestion(req) {  // the policy's suggestion: highlighted only when it reached its own tau_conf
  if (!req) return ["", false];
  if (!req.recommendation) return ["no suggestion yet", false];
  const c = `conf. ${fmt(req.confidence)}`;
  if (req.tau_conf === null || req.tau_conf === undefined) return [`suggests ${req.recommendation}? (${c}; its τ unknown)`, false];
  if (req.sure) return [`suggests ${req.recommendation} (${c} ≥ τ ${fmt(req.tau_conf)}; asked: the state is new to it)`, true];
  return [`unsure: ${req.recommendation}? (${c} < τ ${fmt(req.tau_conf)})`, false];
}

function updatePanel(r, rank) {
  const p = panels[r.id] || (panels[r.id] = makePanel(r));
  const labels = {disconnected: "not connected", waiting: "waiting", executing: "executing", replay: "replay",
                  finished: "finished", held: "held"};
  const req = r.request;
  const reqId = req ? req.id : null;
  if (reqId !== p.reqId) { p.reqId = reqId; if (reqId !== null) p.reqAt = performance.now(); }  // a new request to read
  if (r.withdrawn && (!withdrawnSeen[r.id] || withdrawnSeen[r.id].id !== r.withdrawn.id))
    withdrawnSeen[r.id] = {id: r.withdrawn.id, at: performance.now()};
  p.bar.className = `bar bar-${r.bar}`;
  p.root.dataset.bar = r.bar;
  p.root.dataset.mode = r.mode || "";
  p.root.dataset.pending = req ? String(req.id) : "";
  p.root.dataset.reqTick = req ? String(req.tick) : "";
  p.root.dataset.kind = r.kind || "";
  p.root.dataset.tick = r.tick === null ? "" : String(r.tick);
  p.root.dataset.action = r.action || "";
  p.root.dataset.confidence = r.confidence === null || r.confidence === undefined ? "" : String(r.confidence);
  p.root.dataset.lastManual = r.last_manual ? `${r.last_manual.tick}:${r.last_manual.action}` : "";
  p.root.dataset.rank = rank ? String(rank) : "";
  p.root.dataset.hint = r.hint ? r.hint.to : "";
  p.root.dataset.held = r.held ? "1" : "";
  const owner = S.team ? S.team.owner[r.id] : null, heldBy = S.team ? S.team.held[r.id] : null;
  p.root.dataset.owner = owner || "";  // a team's page: whose robot this is (none: anyone's)
  p.root.classList.toggle("others", !!S.team && ((owner && owner !== S.team.me) || (heldBy && heldBy !== S.team.me)));
  p.root.classList.toggle("head", rank === 1);
  p.rank.textContent = rank === 1 ? "next ▶" : (rank ? `#${rank}` : "");
  p.rank.title = rank === 1 ? "the next request the selection function takes (n)" : (rank ? `place ${rank} in the queue` : "");
  p.bar.title = {disconnected: "not connected", waiting: "waiting for a demonstration", executing: "executing",
                 replay: "a recorded session, replayed", finished: "the session has ended"}[r.bar] || "";
  p.barText.textContent = S.replay ? (r.bar === "waiting" ? "replay · waiting" : "replay")
    : labels[r.bar] + (r.bar === "finished" || r.lci_alive ? "" : " (LCI)") + (r.bar === "finished" || r.robot_alive ? "" : " (robot)");
  if (document.activeElement !== p.mode && r.mode) p.mode.value = r.mode;
  p.doing.textContent = doingText(r);
  const [recText, sure] = suggestion(req);
  p.rec.textContent = recText;
  p.rec.classList.toggle("unsure", !!req && !sure);
  p.root.dataset.sure = req ? String(sure) : "";
  p.root.dataset.rec = req && req.recommendation ? req.recommendation : "";  // the suggestion the text shows
  p.demo.querySelectorAll("button").forEach((b) => b.classList.toggle("rec-btn", !!(req && sure && b.dataset.action === req.recommendation)));
  // the strip of its last autonomous steps (newest first; held still while the person judges them); the
  // marked one is what a correction relabels
  const fresh = (r.recent || []).slice().reverse();
  const held = holding(p, r.id);
  if (!held && target[r.id] && !target[r.id].chosen) delete target[r.id];
  if (!held || !p.shownSteps) p.shownSteps = fresh;
  else for (const s of p.shownSteps) { const f = fresh.find((x) => x.tick === s.tick); if (f && f.corrected) s.corrected = f.corrected; }
  p.root.dataset.holding = held ? "1" : "";
  const step = corrTarget(r);
  const recent = p.shownSteps;
  // rebuilt only when what it shows changes (a chip replaced between press and release loses its click)
  const sig = recent.map((s) => `${s.tick}:${s.corrected || ""}`).join(",") + "|" + (step ? step.tick : "");
  if (sig !== p.stripSig) { p.stripSig = sig; p.strip.replaceChildren(...recent.map((s) => el("span", {
    class: "step" + (step && s.tick === step.tick ? " target" : "") + (s.corrected ? " corrected" : "") +
      (s.confident === false ? " unsure" : ""),
    "data-tick": String(s.tick), "data-action": s.action, "data-corrected": s.corrected || "",
    title: `tick ${s.tick} (episode ${s.episode}): ${s.action}, confidence ${fmt(s.confidence)}` +
      (s.corrected ? `; corrected to ${s.corrected}` : "; click to mark it for a correction"),
    text: `t${s.tick} ${p.short[s.action] || s.action} ${fmt(s.confidence).replace(/^0\./, ".")}` +
      (s.corrected ? `→${p.short[s.corrected] || s.corrected}` : ""),
    onclick: (e) => { e.stopPropagation(); choose(r.id, s.tick); }})));
  if (!recent.length) p.strip.append(el("span", {class: "empty", text: "no autonomous step yet"}));
  if (!held) p.strip.scrollTop = 0; }  // the newest rows in view, unless the person is judging (scrolled)
  p.root.dataset.target = step ? String(step.tick) : "";
  p.corrLbl.textContent = step ? `t${step.tick} →` : "correct";
  p.corrLbl.title = step ? `a correction relabels tick ${step.tick}` + (step.chosen ? " (chosen)" : step.held ? " (held)" : " (the newest step: click one in the strip to choose another)") : "";
  p.counts.textContent = `d ${r.demonstrations} · c ${r.corrections} · u ${r.undos}`;
  p.counts.title = `demonstrations ${r.demonstrations}, corrections ${r.corrections}, undos ${r.undos}`;
  // requests / corrections of its last episodes, and the docs' rule for a mode switch when it holds
  const eps = r.episodes || [];
  p.eps.textContent = eps.length ? "asks/corr.: " + eps.map((e) => `${e.done ? "e" + e.episode : "now"} ${e.requests}/${e.corrections}`).join(" · ") : "";
  p.eps.title = "requests / corrections in each of its last episodes (the current one last)";
  const hintSig = r.hint && r.can && r.can.mode ? `${r.hint.to}|${r.hint.why}` : "";
  if (hintSig !== p.hintSig) {
    p.hintSig = hintSig;
    p.hint.replaceChildren();
  }
  if (hintSig && !p.hint.children.length) {
    p.hint.title = `the docs' rule for a mode switch holds: ${r.hint.why}`;
    p.hint.append(el("button", {class: "hint-btn", text: `→ ${r.hint.to}`, "data-mode": r.hint.to,
        onclick: guarded(r.id, "mode", () => send(r.id, {op: "mode", mode: r.hint.to}))}),
      el("span", {text: ` ${r.hint.why}`}));
  }
  // controls enabled only when they can act (the GUI says when, by the LCI's rules)
  const can = r.can || {};
  p.demo.querySelectorAll("button").forEach((b) => { b.disabled = !can.demonstrate; });
  p.corr.querySelectorAll("button").forEach((b) => { b.disabled = !(can.correct && step && !step.corrected); });
  p.undo.disabled = !can.undo;
  p.hold.disabled = !(can.mode && ["cba", "autonomous", "non_interactive"].includes(r.mode));
  p.hold.textContent = r.held ? "go on" : "hold";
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

// ---------------------------------------------------------------- the order: f(D)'s, at all times
// Waiting robots first, in the order the selection function takes them, the head marked "next" (the key
// n takes it). The order changes only between clicks (never while a button is held down), and a click on
// a panel that has just moved under the pointer is not sent (``jumped``).
let pressing = false;
const pointer = {x: -1, y: -1, robot: null};
$("robots").addEventListener("pointerdown", () => { pressing = true; });
document.addEventListener("pointerup", () => { if (pressing) { pressing = false; setTimeout(() => { if (S) render(); }, 0); } });
document.addEventListener("pointermove", (e) => { pointer.x = e.clientX; pointer.y = e.clientY; pointer.robot = panelAt(); });

function panelAt() {
  if (pointer.x < 0) return null;
  const e = document.elementFromPoint(pointer.x, pointer.y);
  const p = e && e.closest(".panel");
  return p ? p.dataset.robot : null;
}

function orderPanels() {
  if (pressing) return;
  const box = $("robots");
  const bar = Object.fromEntries(S.robots.map((r) => [r.id, r.bar]));
  let first = (S.order || []).filter((id) => bar[id] === "waiting");
  if (S.team) {  // a team's page: this person's own waiting robots first
    const mine = new Set(myQueue().map((q) => q.robot));
    first = [...first.filter((id) => mine.has(id)), ...first.filter((id) => !mine.has(id))];
  }
  const now = performance.now();
  [...first, ...S.robots.map((r) => r.id).filter((id) => !first.includes(id))].forEach((id, i) => {
    const p = panels[id];
    if (p && box.children[i] !== p.root) { box.insertBefore(p.root, box.children[i] || null); p.arrivedAt = now; }
  });
  const under = panelAt();  // a panel that came under a still pointer: a click on it now was aimed at another
  if (under && under !== pointer.robot && panels[under]) panels[under].arrivedAt = now;
  pointer.robot = under;
}

// ---------------------------------------------------------------- queue, map, figures
function select(rid) {
  selected = rid;
  const r = rid && robotOf(rid);
  selReq = r && r.request ? r.request.id : null;
  for (const [id, p] of Object.entries(panels)) p.root.classList.toggle("sel", id === rid);
  $("queue-sel").textContent = rid ? `— selected: ${rid}` : "";
  document.body.dataset.selected = rid || "";
  document.body.dataset.selectedRequest = selReq === null ? "" : String(selReq);
  renderQueue();
}

const myQueue = () => S.team ? S.queue.filter((q) => q.mine) : S.queue;  // a team's page: this person's own

function advance(done) {  // after answering, move to the next request in the queue (this person's own)
  const next = myQueue().find((q) => q.robot !== done);
  select(next ? next.robot : done);
}

function renderQueue() {
  if (!S) return;
  const ol = $("queue"), mine = myQueue();
  const text = (q) => `${q.robot} · #${q.request_id} · ${fmt(q.wait_s, 1)} s` + (q.recommendation ? ` · ${q.recommendation} ${fmt(q.confidence)}` : "");
  ol.replaceChildren(...mine.map((q) => el("li", {class: q.robot === selected ? "sel" : "", "data-robot": q.robot,
    onclick: () => select(q.robot), text: text(q)})));
  if (!mine.length) ol.append(el("li", {class: "empty", text: S.team && S.queue.length ? "none of yours pending" : "no pending requests"}));
  $("others-box").classList.toggle("hidden", !S.team);
  if (!S.team) return;
  // everyone else's requests: whose each is, and a take that moves the robot to this person's queue
  const rest = S.queue.filter((q) => !q.mine);
  $("queue-others").replaceChildren(...rest.map((q) => el("li", {"data-robot": q.robot, "data-owner": q.held_by || q.owner || "",
    onclick: () => select(q.robot)}, el("span", {text: `${text(q)} · ${q.held_by ? "on it: " + q.held_by : q.owner}`}),
    el("button", {class: "take", "data-robot": q.robot, text: "take", title: `take ${q.robot} into your queue`,
                  onclick: (e) => { e.stopPropagation(); take(q.robot); }}))));
  if (!rest.length) $("queue-others").append(el("li", {class: "empty", text: "nothing pending in the others' queues"}));
}

async function take(robot, op = "take") {  // a team's page: this robot is this person's from now on (or given back)
  const reply = await send(robot, {op});
  if (reply.ok && op === "take") select(robot);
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
  const col = {disconnected: "#6b7280", executing: "#16a34a", waiting: "#dc2626", replay: "#2563eb", finished: "#475569",
               held: "#d97706"};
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
    const a = answered[r.id];
    if (a === undefined) continue;
    if (r.request && r.request.id <= a.id) {
      r.request = null;
      r.pending_id = null;
      if (r.bar === "waiting") r.bar = "executing";
      if (r.can) r.can.demonstrate = r.mode === "manual";
    } else if (!r.request && r.kind !== "waiting") {
      delete answered[r.id];  // the robot has moved on: its events say so themselves
    }
  }
  S.queue = S.queue.filter((q) => !(answered[q.robot] !== undefined && q.request_id <= answered[q.robot].id));
}

function renderEnd() {  // the session has ended: say so, with its verdict, summary and files
  const e = S.end, box = $("end");
  box.classList.toggle("hidden", !S.finished);
  if (!S.finished) return;
  box.className = e ? (e.learned ? "learned" : (e.learned === false ? "not-learned" : "")) : "";
  const title = !e ? "Training is over: the session has stopped; its summary is being made…"
    : e.learned ? "Training is done: the policies have learned"
    : e.learned === false ? "Training is over: the policies have not learned" : "Training is over";
  box.replaceChildren(el("h2", {text: title}));
  if (!e) return;
  box.append(el("p", {class: "why", text: e.why}));
  if (e.rows.length) box.append(el("table", {}, ...e.rows.map(([k, v]) => el("tr", {}, el("td", {text: k}), el("td", {text: String(v)})))));
  const files = Object.entries(e.files || {});
  if (files.length) box.append(el("p", {text: "Files:"}), el("ul", {class: "files"}, ...files.map(([k, v]) => el("li", {}, el("span", {text: k + ": "}), el("code", {text: v})))));
  if (e.evaluate) box.append(el("p", {}, el("span", {text: "Try the policies on fresh episodes: "}), el("code", {text: e.evaluate})));
  box.append(el("p", {class: "muted", text: "summary.json is written when every process of the run has exited; this page no longer updates once the GUI has gone."}));
}

function render() {
  $("fleet").textContent = `${S.fleet} · teacher: ${S.teacher} · f(D): ${S.selection}`;
  $("clock").textContent = S.clock ? `t ${S.clock.tick} · ${fmt(S.clock.time, 1)} s · episode ${S.clock.episode} (${S.clock_mode})` : "clock: waiting";
  $("policy").textContent = S.replay ? "policy service: not needed (replay)" : S.finished ? "policy service: done"
    : `policy service: ${S.policy_alive ? "up" : "down"}`;
  $("policy").className = `chip ${S.replay || S.finished ? "" : (S.policy_alive ? "good" : "bad")}`;
  $("replay").classList.toggle("hidden", !S.replay);
  document.body.classList.toggle("replay", !!S.replay);
  $("finished").classList.toggle("hidden", !S.finished);
  $("finished").textContent = S.end ? (S.end.learned ? "training done: learned" : "training over: not learned") : "run finished";
  $("finished").className = `chip ${S.end && S.end.learned ? "good" : ""}` + (S.finished ? "" : " hidden");
  document.body.dataset.finished = S.finished ? (S.end ? (S.end.learned ? "learned" : "not-learned") : "stopped") : "";
  const sel = robotOf(selected);
  $("help-actions").textContent = ((sel && sel.actions) || S.actions).map((a, i) => `${i + 1} ${a}`).join(", ") +
    (sel ? ` (${sel.id})` : "");
  const rank = Object.fromEntries(myQueue().map((q, i) => [q.robot, i + 1]));
  for (const r of S.robots) updatePanel(r, rank[r.id]);
  orderPanels();
  renderQueue();
  renderEnd();
  drawMap();
  drawFigures();
  const act = $("activity");
  act.replaceChildren(...S.activity.slice(0, 30).map((a) => el("li", {text: `${fmt(a.time, 1)} s ${a.robot} ${a.kind}${a.action ? " " + a.action : ""}${a.kind === "mode" ? " → " + a.mode : ""}`})));
  document.body.dataset.version = String(S.version);
  renderTeam();
}

function renderTeam() {  // a team's page: who this person is, who else is here and whose robots are whose
  const chip = $("team");
  chip.classList.toggle("hidden", !S.team);
  if (!S.team) return;
  const t = S.team, name = $("teacher-name");
  name.value = t.me; name.disabled = true;
  document.body.dataset.me = t.me;
  chip.textContent = `you: ${t.me} · ${t.allocation} · ` + t.teachers.filter((x) => x.id !== t.me)
    .map((x) => `${x.id} ${x.here ? "here" : "away"}${x.robots.length && x.here ? " (" + x.robots.join(", ") + ")" : ""}`).join(" · ");
}

// ---------------------------------------------------------------- keyboard
document.addEventListener("keydown", (e) => {
  if (!S || e.target.tagName === "INPUT" || e.target.tagName === "SELECT" || e.ctrlKey || e.metaKey || e.altKey) return;
  const ids = S.robots.map((r) => r.id);
  const digit = /^Digit([1-9])$/.exec(e.code);
  if (e.key === "Shift") {
    if (selected && !e.repeat && !shiftHeld) { shiftHeld = selected; hold(selected); }  // a correction begins
  } else if (e.key === "n" || e.key === " ") {
    e.preventDefault();
    const mine = myQueue();
    if (mine.length) select(mine[0].robot); else showError(S.team && S.queue.length ? "none of your robots is waiting (take one from the others' queues)" : "no pending request to take");
  } else if (digit) {
    e.preventDefault();
    if (!selected) { showError("select a robot first (n takes the next request)"); return; }
    const sel = robotOf(selected);
    const a = ((sel && sel.actions) || S.actions)[Number(digit[1]) - 1];
    if (!a) return;
    if (e.shiftKey) { correct(selected, a); return; }
    // the request the panel showed when it was selected (if it showed one), else the one it shows now
    const p = panels[selected];
    if (selReq === null && p && sel && sel.request && performance.now() - p.reqAt < GUARD_MS) {
      jumped(selected, "demonstration");
      return;
    }
    demonstrate(selected, a, selReq !== null ? selReq : (sel && sel.request ? sel.request.id : null));
  } else if (e.key === "u" && selected) {
    send(selected, {op: "undo"});
  } else if (e.key === "h" && selected) {
    toggleHold(selected);
  } else if ((e.key === "ArrowUp" || e.key === "ArrowDown") && selected) {
    e.preventDefault();  // move the marked step along the strip: up older, down newer
    const r = robotOf(selected), recent = (r && r.recent) || [];
    const cur = r && corrTarget(r);
    if (!cur) return;
    const i = recent.findIndex((s) => s.tick === cur.tick) + (e.key === "ArrowUp" ? -1 : 1);
    if (i >= 0 && i < recent.length) choose(selected, recent[i].tick);
  } else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
    const i = ids.indexOf(selected), d = e.key === "ArrowRight" ? 1 : -1;
    select(ids[((i < 0 ? 0 : i + d) + ids.length) % ids.length]);
  } else if (e.key === "Escape") {
    if (selected) delete target[selected];
    select(null);
    render();
  } else if (e.key === "?") {
    $("help").classList.toggle("hidden");
  }
});
let shiftHeld = null;  // the robot whose strip Shift holds
document.addEventListener("keyup", (e) => { if (e.key === "Shift" && shiftHeld) { release(shiftHeld); shiftHeld = null; } });
$("help-btn").onclick = () => $("help").classList.toggle("hidden");
// the teacher ends the episode (a task with no rules ends only so, or when a robot's world says it is done)
$("episode-end").onclick = async () => {
  const btn = $("episode-end");
  btn.disabled = true;
  let reply;
  try {
    const r = await fetch("/api/command", {method: "POST", headers: {"Content-Type": "application/json",
                                                                     "X-Flexmlfd-Token": PAGE_TOKEN},
      body: JSON.stringify({op: "episode_end", teacher: $("teacher-name").value})});
    reply = await r.json();
  } catch (e) {
    reply = {ok: false, error: `the GUI did not answer (${e}); the episode goes on`};
  }
  btn.disabled = false;
  btn.textContent = reply.ok ? `episode ${reply.episode} ended at t${reply.tick}` : "episode done";
  if (!reply.ok) showError(reply.error || "the episode was not ended");
  setTimeout(() => { btn.textContent = "episode done"; }, 3000);
};

// ---------------------------------------------------------------- live state
let retries = 0;
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { retries = 0; $("link").textContent = "page: live"; $("link").className = "chip good"; };
  ws.onmessage = (m) => { S = JSON.parse(m.data); hideAnswered(); render(); };
  ws.onclose = () => {
    if (S && S.finished) {  // the session is over and the GUI has gone: the page keeps its last state, no retries
      $("link").textContent = "page: session ended (no longer live)"; $("link").className = "chip";
      return;
    }
    const wait = Math.min(15, 2 ** Math.min(retries, 4));  // 1, 2, 4, 8, 15 s: fewer failed connections
    retries += 1;
    $("link").textContent = `page: GUI not reachable, retrying in ${wait} s`; $("link").className = "chip bad";
    for (const p of Object.values(panels)) { p.bar.className = "bar bar-disconnected"; p.root.dataset.bar = "disconnected"; p.barText.textContent = "not connected (GUI)"; }
    setTimeout(connect, wait * 1000);
  };
}
connect();
