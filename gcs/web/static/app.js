// The operator page of the ground station's web view (docs/web.md). Plain JavaScript, no
// library: it must run on a field laptop without internet. One WebSocket (/ws) brings the
// state and the events; the camera is the server's MJPEG stream in an <img>.
"use strict";

const view = {
  ws: null, connected: false, hello: null, vehicles: [], selected: null, camera: null,
  history: {}, tracks: {}, events: [], updates: 0, traceS: 30, pending: {}, seq: 0,
};
window.gcsView = view;  // for tests and the console

const $ = (id) => document.getElementById(id);
const deg = (rad) => (rad === null || rad === undefined ? null : rad * 180 / Math.PI);
const fmt = (v, digits = 1, unit = "") =>
  (v === null || v === undefined ? "-" : `${Number(v).toFixed(digits)}${unit}`);

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${scheme}://${location.host}/ws`);
  view.ws = ws;
  ws.onopen = () => { view.connected = true; badge("live", "ok"); };
  ws.onclose = () => {
    view.connected = false; badge("disconnected", "bad");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (e) => {
    let msg;
    try { msg = JSON.parse(e.data); } catch (err) { return; }
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "state") onState(msg.vehicles);
    else if (msg.type === "event") addEvent(msg.event);
    else if (msg.type === "reply") onReply(msg);
    else if (msg.type === "error") note(`refused: ${msg.reason}`, "bad");
  };
}

function badge(text, cls) { const b = $("link-status"); b.textContent = text; b.className = "badge " + cls; }
function note(text, cls) { const r = $("reply"); r.textContent = text; r.className = "note " + (cls || ""); }

function onHello(msg) {
  view.hello = msg;
  view.traceS = msg.trace_s || 30;
  view.history = {};
  for (const [sid, rows] of Object.entries(msg.history || {})) view.history[sid] = rows.slice();
  view.tracks = {};
  for (const [sid, pts] of Object.entries(msg.tracks || {})) view.tracks[sid] = pts.slice();
  $("events").innerHTML = "";
  view.events = [];
  for (const e of msg.events || []) addEvent(e);
  const sel = $("behaviour-select");
  sel.innerHTML = "";
  for (const name of msg.behaviours || []) sel.add(new Option(name, name));
  for (const id of ["switch", "handback", "hold"]) $(id).disabled = !msg.commands_enabled;
  if (!msg.commands_enabled) note("view-only: the daemon has no web_token", "");
  onState(msg.vehicles || [], true);
}

function onState(vehicles, fromHello) {
  view.vehicles = vehicles;
  view.updates += 1;
  const sel = $("vehicle");
  const ids = vehicles.map((v) => String(v.system_id));
  if ([...sel.options].map((o) => o.value).join() !== ids.join()) {
    sel.innerHTML = "";
    for (const id of ids) sel.add(new Option(`system ${id}`, id));
  }
  if (view.selected === null || !ids.includes(view.selected)) view.selected = ids[0] || null;
  sel.value = view.selected || "";
  for (const v of vehicles) {
    const sid = String(v.system_id);
    if (!fromHello && v.vehicle_time_s !== null) {
      const rows = (view.history[sid] = view.history[sid] || []);
      const sp = v.in_command && v.last_setpoint ? v.last_setpoint : {};
      rows.push({ t: v.vehicle_time_s, roll_rad: v.roll_rad, pitch_rad: v.pitch_rad,
                  sp_roll_rad: sp.roll_rad ?? null, sp_pitch_rad: sp.pitch_rad ?? null });
      while (rows.length && rows[0].t < v.vehicle_time_s - view.traceS) rows.shift();
      if (v.north_m !== null) {
        const pts = (view.tracks[sid] = view.tracks[sid] || []);
        const last = pts[pts.length - 1];
        if (!last || Math.hypot(last[0] - v.north_m, last[1] - v.east_m) > 2) pts.push([v.north_m, v.east_m]);
        if (pts.length > 6000) pts.shift();
      }
    }
  }
  const v = current();
  if (v) { showStatus(v); updateCamera(v); }
  drawMap();
  drawTraces();
  $("clock").textContent = v && v.vehicle_time_s !== null ? `vehicle t ${v.vehicle_time_s.toFixed(1)} s` : "";
}

function current() { return view.vehicles.find((x) => String(x.system_id) === view.selected) || null; }

function showStatus(v) {
  $("mode").textContent = v.mode || "-";
  $("armed").textContent = v.armed === null ? "-" : (v.armed ? "yes" : "no");
  $("behaviour").textContent = v.behaviour + (v.operator_hold ? " (hold)" : "");
  $("in-command").textContent = v.in_command ? "yes" : "no";
  $("reason").textContent = v.reason || "-";
  $("alt").textContent = fmt(v.alt_m, 1, " m");
  $("airspeed").textContent = fmt(v.airspeed_mps, 1, " m/s");
  $("attitude").textContent = `${fmt(deg(v.roll_rad))} / ${fmt(deg(v.pitch_rad))}°`;
  const sp = v.last_setpoint;
  $("setpoint").textContent = sp ? `${fmt(deg(sp.roll_rad))} / ${fmt(deg(sp.pitch_rad))}° @ ${fmt(sp.time_s, 1)} s` : "-";
  const near = (v.estimates || []).filter((e) => e.range_m !== null).sort((a, b) => a.range_m - b.range_m)[0];
  $("nearest").textContent = near
    ? `${near.source}${near.id}: ${fmt(near.range_m, 0, " m")} ± ${fmt(near.range_std_m, 0)}, bearing ${fmt(deg(near.bearing_rad))}°, ttc ${fmt(near.ttc_s, 1, " s")}`
    : "-";
  const l = v.link || {};
  $("link").textContent = l.connected
    ? `${l.alive ? "alive" : "LOST"}, heard ${fmt(l.last_heard_s, 2, " s")} ago, ${l.messages} msgs, ${l.sequence_gaps} gaps`
    : "not heard yet";
  // Link health: what the links refused, by reason (signing, peer, clock, parse, system).
  const r = l.refusals || {};
  $("refusals").textContent = Object.keys(r).length
    ? Object.entries(r).map(([k, n]) => `${k} ${n}`).join(", ")
    : "-";
  const s = v.safety || {};
  const trips = Object.entries(s.trips || {}).map(([k, n]) => `${k} ${n}`).join(", ");
  const last = s.last_trip;
  $("safety").textContent = [
    s.waiting ? `waiting: ${s.waiting}` : "",
    trips ? `floor trips: ${trips}` : "no floor trips",
    last ? `last: ${last.action} at ${fmt(last.vehicle_time_s, 1, " s")} (${last.detail})` : "",
  ].filter(Boolean).join("; ");
}

function updateCamera(v) {
  const sel = $("camera-select");
  const cams = (v.cameras || []).map(String);
  if ([...sel.options].map((o) => o.value).join() !== cams.join()) {
    sel.innerHTML = "";
    for (const c of cams) sel.add(new Option(`camera ${c}`, c));
  }
  if (!cams.length) { $("camera-note").textContent = "no camera frames received"; return; }
  const want = cams.includes(sel.value) ? sel.value : cams[0];
  sel.value = want;
  const src = `/video/${v.system_id}/${want}.mjpg`;
  if (view.camera !== src) { view.camera = src; $("camera").src = src; }
  $("camera-note").textContent = `${v.frames_received} frames received, ${v.frames_dropped} dropped`;
}

// -- map -------------------------------------------------------------------------------------
function mapBounds(v, scene) {
  const pts = [];
  for (const w of scene.waypoints || []) pts.push([w.north_m, w.east_m]);
  for (const w of (v && v.waypoints) || []) pts.push([w.north_m, w.east_m]);
  for (const o of scene.obstacles || []) pts.push([o.north_m, o.east_m]);
  for (const p of view.tracks[view.selected] || []) pts.push(p);
  if (v && v.north_m !== null) pts.push([v.north_m, v.east_m]);
  for (const e of (v && v.estimates) || []) if (e.north_m !== null) pts.push([e.north_m, e.east_m]);
  if (!pts.length) pts.push([0, 0]);
  let n0 = Infinity, n1 = -Infinity, e0 = Infinity, e1 = -Infinity;
  for (const [n, e] of pts) { n0 = Math.min(n0, n); n1 = Math.max(n1, n); e0 = Math.min(e0, e); e1 = Math.max(e1, e); }
  const pad = Math.max(30, 0.08 * Math.max(n1 - n0, e1 - e0));
  return { n0: n0 - pad, n1: n1 + pad, e0: e0 - pad, e1: e1 + pad };
}

function drawMap() {
  const c = $("map");
  const ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  ctx.clearRect(0, 0, W, H);
  const v = current();
  const scene = (view.hello && view.hello.scene) || { waypoints: [], obstacles: [] };
  const b = mapBounds(v, scene);
  const s = Math.min(W / (b.e1 - b.e0), H / (b.n1 - b.n0));
  const cx = W / 2 - s * (b.e0 + b.e1) / 2, cy = H / 2 + s * (b.n0 + b.n1) / 2;
  const X = (east) => cx + s * east, Y = (north) => cy - s * north;
  // grid
  const step = niceStep(60 / s);
  ctx.strokeStyle = "#222b34"; ctx.lineWidth = 1; ctx.fillStyle = "#55677a"; ctx.font = "10px sans-serif";
  for (let e = Math.ceil(b.e0 / step) * step; e <= b.e1; e += step) { line(ctx, X(e), 0, X(e), H); ctx.fillText(`${e}`, X(e) + 2, H - 3); }
  for (let n = Math.ceil(b.n0 / step) * step; n <= b.n1; n += step) { line(ctx, 0, Y(n), W, Y(n)); ctx.fillText(`${n}`, 2, Y(n) - 2); }
  // waypoints
  const wps = (scene.waypoints && scene.waypoints.length) ? scene.waypoints : ((v && v.waypoints) || []);
  ctx.strokeStyle = "#8c8c8c"; ctx.setLineDash([5, 4]); ctx.beginPath();
  wps.forEach((w, i) => (i ? ctx.lineTo(X(w.east_m), Y(w.north_m)) : ctx.moveTo(X(w.east_m), Y(w.north_m))));
  if (wps.length > 2) ctx.closePath();
  ctx.stroke(); ctx.setLineDash([]);
  wps.forEach((w, i) => { ctx.fillStyle = "#c6c6c6"; dot(ctx, X(w.east_m), Y(w.north_m), 4); ctx.fillText(`${i + 1}`, X(w.east_m) + 6, Y(w.north_m) - 6); });
  // true obstacles
  for (const o of scene.obstacles || []) {
    ctx.fillStyle = "rgba(217,75,75,0.35)"; ctx.strokeStyle = "#d94b4b";
    if (o.shape === "box") {
      ctx.save(); ctx.translate(X(o.east_m), Y(o.north_m)); ctx.rotate(o.yaw_rad);
      ctx.fillRect(-s * o.width_m / 2, -s * o.length_m / 2, s * o.width_m, s * o.length_m);
      ctx.strokeRect(-s * o.width_m / 2, -s * o.length_m / 2, s * o.width_m, s * o.length_m);
      ctx.restore();
    } else {
      ctx.beginPath(); ctx.arc(X(o.east_m), Y(o.north_m), Math.max(2, s * o.radius_m), 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    }
  }
  // track
  const pts = view.tracks[view.selected] || [];
  ctx.strokeStyle = "#4fa3ff"; ctx.lineWidth = 1.5; ctx.beginPath();
  pts.forEach(([n, e], i) => (i ? ctx.lineTo(X(e), Y(n)) : ctx.moveTo(X(e), Y(n))));
  ctx.stroke(); ctx.lineWidth = 1;
  // estimates with their 2-sigma ellipses
  for (const e of (v && v.estimates) || []) {
    if (e.north_m === null) continue;
    ctx.strokeStyle = "#ffb000"; ctx.fillStyle = "rgba(255,176,0,0.15)";
    if (e.ellipse) {
      ctx.beginPath();
      ctx.ellipse(X(e.east_m), Y(e.north_m), Math.max(2, s * e.ellipse.major_m), Math.max(2, s * e.ellipse.minor_m),
                  e.ellipse.azimuth_rad - Math.PI / 2, 0, 2 * Math.PI);
      ctx.fill(); ctx.stroke();
    }
    ctx.fillStyle = "#ffb000"; dot(ctx, X(e.east_m), Y(e.north_m), 3);
    ctx.fillText(`${e.source}${e.id}`, X(e.east_m) + 5, Y(e.north_m) + 12);
  }
  // aircraft
  if (v && v.north_m !== null && v.yaw_rad !== null) {
    ctx.save(); ctx.translate(X(v.east_m), Y(v.north_m)); ctx.rotate(v.yaw_rad);
    ctx.fillStyle = v.in_command ? "#ffdd55" : "#ffffff"; ctx.beginPath();
    ctx.moveTo(0, -10); ctx.lineTo(6, 7); ctx.lineTo(0, 3); ctx.lineTo(-6, 7); ctx.closePath(); ctx.fill();
    ctx.restore();
  }
  c.dataset.draws = String(Number(c.dataset.draws) + 1);
  c.dataset.trackPoints = String(pts.length);
}

function niceStep(raw) {
  const p = Math.pow(10, Math.floor(Math.log10(Math.max(raw, 1e-6))));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}
function line(ctx, x0, y0, x1, y1) { ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke(); }
function dot(ctx, x, y, r) { ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.fill(); }

// -- traces ----------------------------------------------------------------------------------
function drawTraces() {
  const c = $("traces");
  const ctx = c.getContext("2d");
  const W = c.width, H = c.height;
  ctx.clearRect(0, 0, W, H);
  const rows = view.history[view.selected] || [];
  if (!rows.length) return;
  const t1 = rows[rows.length - 1].t, t0 = t1 - view.traceS;
  let lim = 20;
  for (const r of rows) for (const k of ["roll_rad", "pitch_rad", "sp_roll_rad", "sp_pitch_rad"]) {
    if (r[k] !== null && r[k] !== undefined) lim = Math.max(lim, Math.abs(deg(r[k])) * 1.1);
  }
  const X = (t) => 30 + (W - 36) * (t - t0) / view.traceS, Y = (d) => H / 2 - (H / 2 - 8) * d / lim;
  ctx.strokeStyle = "#2a3440"; ctx.fillStyle = "#6c7f92"; ctx.font = "10px sans-serif";
  for (const d of [-lim, -lim / 2, 0, lim / 2, lim]) { line(ctx, 30, Y(d), W, Y(d)); ctx.fillText(d.toFixed(0), 2, Y(d) + 3); }
  for (let t = Math.ceil(t0 / 5) * 5; t <= t1; t += 5) ctx.fillText(`${t}`, X(t) - 6, H - 2);
  const series = [["roll_rad", "#4fa3ff", []], ["sp_roll_rad", "#9fd0ff", [4, 3]],
                  ["pitch_rad", "#6fdc7a", []], ["sp_pitch_rad", "#c3f2c8", [4, 3]]];
  for (const [key, color, dash] of series) {
    ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.lineWidth = 1.5; ctx.beginPath();
    let pen = false;
    for (const r of rows) {
      const val = r[key];
      if (val === null || val === undefined) { pen = false; continue; }
      if (pen) ctx.lineTo(X(r.t), Y(deg(val))); else ctx.moveTo(X(r.t), Y(deg(val)));
      pen = true;
    }
    ctx.stroke();
  }
  ctx.setLineDash([]); ctx.lineWidth = 1;
}

// -- events ----------------------------------------------------------------------------------
function addEvent(e) {
  view.events.push(e);
  const li = document.createElement("li");
  li.className = e.level || "info";
  const t = e.vehicle_time_s === null || e.vehicle_time_s === undefined ? "" : `${e.vehicle_time_s.toFixed(1)} s `;
  li.textContent = `${t}[${e.system_id ?? "-"}] ${e.kind}: ${e.detail}`;
  const list = $("events");
  list.insertBefore(li, list.firstChild);
  while (list.children.length > 300) list.removeChild(list.lastChild);
}

// -- operator commands -----------------------------------------------------------------------
function send(command, args) {
  const v = current();
  if (!v || !view.ws || !view.connected) { note("not connected", "bad"); return; }
  const token = $("token").value;
  sessionStorage.setItem("gcs-web-token", token);
  view.seq += 1;
  const id = `web-${Date.now() % 100000000}-${view.seq}`;
  view.pending[id] = command;
  view.ws.send(JSON.stringify({ type: "command", token, system_id: v.system_id,
                                command: { id, command, args } }));
  note(`${command} sent…`, "");
}

function onReply(msg) {
  delete view.pending[msg.id];
  if (msg.accepted) note(`${msg.command} accepted ${JSON.stringify(msg.result)}`, "ok");
  else note(`${msg.command} refused: ${msg.reason}`, "bad");
}

$("switch").addEventListener("click", () => {
  let args = {};
  const text = $("behaviour-args").value.trim();
  if (text) {
    try { args = JSON.parse(text); } catch (err) { note(`args are not JSON: ${err.message}`, "bad"); return; }
    if (typeof args !== "object" || Array.isArray(args) || args === null) { note("args must be a JSON object", "bad"); return; }
  }
  send("start_behaviour", Object.assign({ behaviour: $("behaviour-select").value }, args));
});
$("handback").addEventListener("click", () => send("stop_behaviour", {}));
$("hold").addEventListener("click", () => send("stop_behaviour", { fallback_mode: "LOITER" }));
$("vehicle").addEventListener("change", (e) => { view.selected = e.target.value; onState(view.vehicles, true); });
$("camera-select").addEventListener("change", () => { const v = current(); if (v) updateCamera(v); });
$("token").value = sessionStorage.getItem("gcs-web-token") || "";

connect();
