// The operator's page: the map, every robot, the job's points, detections and heat maps, live over a
// websocket (/ws) that sends each part of the view ({fleet, jobs, rf, heatmaps}) when it changes.
// Commands go to POST /api/command; the base checks the session and the role of every one.
"use strict";
const $ = (id) => document.getElementById(id);
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"})[c]);
const COLORS = ["#e07000", "#8a2be2", "#008b8b", "#c71585", "#556b2f", "#b8860b", "#4169e1", "#a0522d"];
const STALE_S = 3;
const state = {me: null, fleet: null, jobs: null, rf: null, heatmaps: [], fleetAt: 0};
let mapSegs = [], view = null, zoomed = false, tool = null, firstClick = null, hover = null, socket = null, drag = null;
const PATH_POINTS = 40;  // the planned path is drawn this many points ahead
const heatImages = new Map();

// -- login, session, websocket -----------------------------------------------------------------

function showLogin(why) {
  $("login").hidden = false; $("app").hidden = true; $("login-error").textContent = why || "";
  if (socket) { socket.onclose = null; socket.close(); socket = null; }
}

$("login").addEventListener("submit", async (e) => {
  e.preventDefault();
  const body = "user=" + encodeURIComponent($("user").value) + "&password=" + encodeURIComponent($("password").value);
  const r = await fetch("/login", {method: "POST", body: body, headers: {"Content-Type": "application/x-www-form-urlencoded"}});
  $("password").value = "";
  if (!r.ok) { $("login-error").textContent = (await r.json()).error; return; }
  await enter(await r.json());
});

$("logout").onclick = async () => {
  await fetch("/logout", {method: "POST", headers: {"Content-Type": "application/json"}, body: "{}"});
  showLogin("logged out");
};

async function enter(me) {
  state.me = me;
  $("login").hidden = true; $("app").hidden = false;
  $("who").textContent = `${me.user} (${me.role})`;
  $("hint").textContent = "wheel: zoom · drag: pan · double-click: fit";
  for (const b of document.querySelectorAll("button.op")) b.disabled = me.role !== "operator";
  const r = await fetch("/api/map");
  if (r.status === 401) { showLogin("session expired"); return; }
  mapSegs = await r.json(); view = null;
  connect();
}

function connect() {
  const ws = socket = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  socket.onopen = () => {
    $("live").textContent = "live";
    const alive = setInterval(() => { if (ws.readyState === 1) ws.send("alive"); else clearInterval(alive); }, 20000);
  };
  socket.onmessage = (e) => receive(JSON.parse(e.data));
  socket.onclose = async (e) => {
    $("live").textContent = "connection lost, reconnecting…";
    if (e.code === 4401) { showLogin("session expired: log in again"); return; }
    try {
      const r = await fetch("/api/me");
      if (r.status === 401) { showLogin("session expired: log in again"); return; }
    } catch (err) { /* the base is away: try again */ }
    setTimeout(connect, 2000);
  };
}

function receive(msg) {
  if (msg.me) state.me = msg.me;
  if (msg.fleet) { state.fleet = msg.fleet; state.fleetAt = performance.now(); }
  if (msg.jobs) { state.jobs = msg.jobs; if (!zoomed) view = null; }
  if (msg.rf) state.rf = msg.rf;
  if (msg.heatmaps) { state.heatmaps = msg.heatmaps; heatImages.clear(); }
  render();
}

fetch("/api/me").then(async (r) => { if (r.ok) await enter(await r.json()); else showLogin(""); });

// -- commands ----------------------------------------------------------------------------------

async function send(action, extra) {
  const body = Object.assign({robot: $("robot").value, job: $("job").value, action: action}, extra || {});
  const r = await fetch("/api/command", {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(body)});
  if (r.status === 401) { showLogin("session expired: log in again"); return; }
  const reply = await r.json();
  $("hint").textContent = reply.message || reply.error;
}
for (const a of ["start", "pause", "resume", "stop"]) $(a).onclick = () => send(a);
$("setpose").onclick = () => { tool = "pose"; firstClick = null; $("hint").textContent = "click where the robot is, then where it faces"; };
$("deselect").onclick = () => { tool = "box"; firstClick = null; $("hint").textContent = "click two corners of the area to leave out"; };
$("findrobot").onclick = () => { tool = null; firstClick = null; send("find_robot", {region_m: null}); };
$("findarea").onclick = () => { tool = "region"; firstClick = null; $("hint").textContent = "click two corners of the area to search"; };
$("localisation").onclick = () => {
  const r = robotRow($("robot").value);
  send("localisation", {broken: !(r && r.localisation_broken)});
};
$("robot").onchange = $("job").onchange = $("heatmap").onchange = () => render();

// -- the map -----------------------------------------------------------------------------------

function fitView(canvas) {
  const xs = [], ys = [];
  for (const s of mapSegs) { xs.push(s[0], s[2]); ys.push(s[1], s[3]); }
  if (state.jobs) for (const pts of Object.values(state.jobs.points)) for (const p of pts) { xs.push(p.x); ys.push(p.y); }
  if (!xs.length && state.fleet) for (const r of Object.values(state.fleet.robots)) if (r.pose) { xs.push(r.pose.x_m); ys.push(r.pose.y_m); }
  if (!xs.length) { xs.push(0, 10); ys.push(0, 10); }
  const x0 = Math.min(...xs) - 2, x1 = Math.max(...xs) + 2, y0 = Math.min(...ys) - 2, y1 = Math.max(...ys) + 2;
  return {k: Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0)), x0: x0, y1: y1, w: canvas.width, h: canvas.height};
}
const toPx = (x, y) => [(x - view.x0) * view.k, (view.y1 - y) * view.k];
const toM = (px, py) => [px / view.k + view.x0, view.y1 - py / view.k];

function eventM(e) { const r = e.target.getBoundingClientRect(); return toM(e.clientX - r.left, e.clientY - r.top); }

$("map").addEventListener("click", (e) => {
  if (!view) return;
  const m = eventM(e);
  const h = !firstClick && tool !== "box" && tool !== "region" ? nearHypothesis(m) : null;
  if (h) { acceptHypothesis(h); tool = null; render(); return; }
  if (!tool) return;
  if (!firstClick) { firstClick = m; render(); return; }
  if (tool === "pose") {
    send("initial_pose", {x_m: firstClick[0], y_m: firstClick[1], yaw_rad: Math.atan2(m[1] - firstClick[1], m[0] - firstClick[0])});
  } else if (tool === "region") {
    send("find_robot", {region_m: [Math.min(firstClick[0], m[0]), Math.min(firstClick[1], m[1]), Math.max(firstClick[0], m[0]), Math.max(firstClick[1], m[1])]});
  } else {
    send("deselect", {boxes: [[Math.min(firstClick[0], m[0]), Math.min(firstClick[1], m[1]), Math.max(firstClick[0], m[0]), Math.max(firstClick[1], m[1])]]});
  }
  tool = null; firstClick = null; render();
});
$("map").addEventListener("mousemove", (e) => {
  if (!view) return;
  if (drag && e.buttons === 1) {  // drag to pan
    view.x0 -= (e.clientX - drag[0]) / view.k; view.y1 += (e.clientY - drag[1]) / view.k;
    drag = [e.clientX, e.clientY]; zoomed = true;
  }
  hover = eventM(e); draw();
});
$("map").addEventListener("mousedown", (e) => { drag = tool ? null : [e.clientX, e.clientY]; });
$("map").addEventListener("mouseup", () => { drag = null; });
$("map").addEventListener("wheel", (e) => {  // zoom about the mouse; a double click fits the map again
  if (!view) return;
  e.preventDefault();
  const m = eventM(e), f = e.deltaY < 0 ? 1.25 : 0.8;
  view.k *= f; view.x0 = m[0] - (m[0] - view.x0) / f; view.y1 = m[1] + (view.y1 - m[1]) / f; zoomed = true; draw();
}, {passive: false});
$("map").addEventListener("dblclick", () => { if (!tool) { zoomed = false; view = null; draw(); } });

function robotNames() { return state.fleet ? state.fleet.robot_names : []; }
function robotColor(name) { const i = robotNames().indexOf(name); return COLORS[(i < 0 ? 0 : i) % COLORS.length]; }
function robotRow(name) { return state.fleet && state.fleet.robots[name]; }
function poseAge(r) { return r.pose_age_s == null ? null : r.pose_age_s + (performance.now() - state.fleetAt) / 1000; }
function jobPoints(job) { return (state.jobs && state.jobs.points[job]) || []; }

function ellipse(g, x, y, e, color) {
  if (!e) return;
  const q = toPx(x, y);
  g.save(); g.strokeStyle = color; g.lineWidth = 1.5; g.beginPath();
  g.ellipse(q[0], q[1], Math.max(e.a_m * view.k, 3), Math.max(e.b_m * view.k, 3), -e.angle_rad, 0, 2 * Math.PI);
  g.stroke(); g.restore();
}

function heatImage(h) {
  const key = h.artifact_id + "/" + h.floor;
  if (heatImages.has(key)) return heatImages.get(key);
  const cells = Uint8Array.from(atob(h.cells_b64), (c) => c.charCodeAt(0));
  const c = document.createElement("canvas"); c.width = h.width; c.height = h.height;
  const g = c.getContext("2d"), img = g.createImageData(h.width, h.height);
  for (let j = 0; j < h.height; j++) for (let i = 0; i < h.width; i++) {
    const v = cells[j * h.width + i], o = 4 * ((h.height - 1 - j) * h.width + i);  // row 0 is at origin_y, the bottom
    img.data[o] = 255; img.data[o + 1] = Math.round(220 * (1 - v / 255)); img.data[o + 2] = 0; img.data[o + 3] = Math.round(0.75 * v);
  }
  g.putImageData(img, 0, 0);
  heatImages.set(key, c);
  return c;
}

function drawHeatmap(g) {
  const h = state.heatmaps.find((m) => m.artifact_id + "/" + m.floor === $("heatmap").value);
  if (!h) return;
  const q = toPx(h.origin_x, h.origin_y + h.height * h.resolution_m);
  g.imageSmoothingEnabled = false;
  g.drawImage(heatImage(h), q[0], q[1], h.width * h.resolution_m * view.k, h.height * h.resolution_m * view.k);
}

function drawPoints(g, pts) {
  for (const p of pts) {
    const q = toPx(p.x, p.y);
    g.fillStyle = p.marked ? "rgba(0,120,0,0.25)" : p.failure ? "#d00" : p.visible ? "#2050d0" : "#bbb";
    g.beginPath(); g.arc(q[0], q[1], p.failure && !p.marked ? 4 : 3, 0, 2 * Math.PI); g.fill();
  }
}

function drawPlannedPath(g, name, r) {
  const m = r.mission || {};
  if (!r.pose || !m.job || ["IDLE", "DONE", "FAILED"].includes(m.state)) return;
  const left = jobPoints(m.job).filter((p) => p.coord && p.visible && !p.marked && !p.failure);
  const from = Math.max(0, left.findIndex((p) => String(p.id) === String(m.current)));
  g.save(); g.strokeStyle = robotColor(name); g.globalAlpha = 0.6; g.setLineDash([6, 4]); g.beginPath();
  let q = toPx(r.pose.x_m, r.pose.y_m); g.moveTo(q[0], q[1]);
  for (const p of left.slice(from, from + PATH_POINTS)) { q = toPx(p.x, p.y); g.lineTo(q[0], q[1]); }
  g.stroke(); g.restore();
}

function drawRobot(g, name, r) {
  if (!r.pose) return;
  const age = poseAge(r), color = age != null && age > STALE_S ? "#999" : robotColor(name);
  const q = toPx(r.pose.x_m, r.pose.y_m), yaw = r.pose.yaw_rad;
  ellipse(g, r.pose.x_m, r.pose.y_m, r.pose.ellipse, color);
  g.fillStyle = color; g.beginPath();
  g.moveTo(q[0] + 14 * Math.cos(-yaw), q[1] + 14 * Math.sin(-yaw));
  g.lineTo(q[0] + 7 * Math.cos(-yaw + 2.5), q[1] + 7 * Math.sin(-yaw + 2.5));
  g.lineTo(q[0] + 7 * Math.cos(-yaw - 2.5), q[1] + 7 * Math.sin(-yaw - 2.5)); g.fill();
  g.font = "bold 12px sans-serif"; g.fillText(name, q[0] + 10, q[1] - 10);
}

// -- global initialisation ("Find robot"): the estimator's hypotheses, best first ---------------

function globalInit() { const r = robotRow($("robot").value); return r && r.global_init; }

function acceptHypothesis(h) {  // a normal initial pose at the hypothesis
  if (state.me && state.me.role === "operator") send("initial_pose", {x_m: h.x_m, y_m: h.y_m, yaw_rad: h.yaw_rad});
}

let seenGlobalInit = null;
function armOnAmbiguous() {  // a new ambiguous answer: the next two clicks set the pose (or one accepts an arrow)
  const gi = globalInit(), key = gi ? $("robot").value + "/" + gi.stamp_ns : null;
  if (key === seenGlobalInit) return;
  seenGlobalInit = key;
  if (gi && gi.ambiguous && state.me && state.me.role === "operator" && !tool) {
    tool = "pose"; firstClick = null; $("hint").textContent = "ambiguous: click the robot's pose (or a numbered arrow)";
  }
}

function nearHypothesis(m) {
  const gi = globalInit();
  if (!gi || !view) return null;
  let best = null, bestPx = 10;
  for (const h of gi.hypotheses) {
    const d = Math.hypot(h.x_m - m[0], h.y_m - m[1]) * view.k;
    if (d < bestPx) { best = h; bestPx = d; }
  }
  return best;
}

function drawHypotheses(g) {
  const gi = globalInit();
  if (!gi) return;
  const color = robotColor($("robot").value);
  gi.hypotheses.forEach((h, i) => {
    const q = toPx(h.x_m, h.y_m), yaw = h.yaw_rad, chosen = i === gi.chosen;
    g.save(); g.strokeStyle = chosen ? color : "#666"; g.fillStyle = chosen ? color : "rgba(255,255,255,0.8)";
    g.lineWidth = chosen ? 2.5 : 1.5; g.beginPath();
    g.moveTo(q[0] + 11 * Math.cos(-yaw), q[1] + 11 * Math.sin(-yaw));
    g.lineTo(q[0] + 6 * Math.cos(-yaw + 2.5), q[1] + 6 * Math.sin(-yaw + 2.5));
    g.lineTo(q[0] + 6 * Math.cos(-yaw - 2.5), q[1] + 6 * Math.sin(-yaw - 2.5)); g.closePath();
    g.fill(); g.stroke();
    g.fillStyle = chosen ? color : "#333"; g.font = (chosen ? "bold " : "") + "11px sans-serif";
    g.fillText(String(i + 1), q[0] + 8, q[1] + 12); g.restore();
  });
}

function panelGlobalInit() {
  const gi = globalInit();
  if (!gi) { $("globalinit").innerHTML = ""; return; }
  const head = gi.ambiguous ? `<div class="ambiguous">ambiguous: click the robot's pose</div>`
    : gi.chosen >= 0 ? `<div>found: started from ${gi.chosen + 1}</div>` : "";
  const why = gi.reason ? `<small>${esc(gi.reason)}</small>` : "";
  const rows = gi.hypotheses.map((h, i) => `<div class="hyp${i === gi.chosen ? " chosen" : ""}" data-i="${i}" ` +
    `title="click to set the pose here">${i + 1}: (${h.x_m.toFixed(2)}, ${h.y_m.toFixed(2)}) m, ` +
    `${(h.yaw_rad * 180 / Math.PI).toFixed(0)}°, score ${h.score.toFixed(2)}</div>`).join("");
  $("globalinit").innerHTML = `<h3>Find robot</h3>${head}${why}${rows || "no pose found"}`;
  for (const el of document.querySelectorAll("#globalinit .hyp")) {
    el.onclick = () => { acceptHypothesis(gi.hypotheses[Number(el.dataset.i)]); tool = null; firstClick = null; };
  }
  armOnAmbiguous();
}

function drawDetection(g, d) {
  const q = toPx(d.x_m, d.y_m), joint = d.source === "joint";
  const color = joint ? "#000" : robotColor(d.source);
  ellipse(g, d.x_m, d.y_m, d.ellipse, color);
  g.save(); g.strokeStyle = color; g.setLineDash([3, 3]);
  for (const a of d.alternatives) {
    const p = toPx(a[0], a[1]);
    g.beginPath(); g.moveTo(q[0], q[1]); g.lineTo(p[0], p[1]); g.stroke();
    g.beginPath(); g.arc(p[0], p[1], 5, 0, 2 * Math.PI); g.stroke(); g.fillText("?", p[0] + 6, p[1] - 6);
  }
  g.restore();
  g.fillStyle = color; g.beginPath();
  const s = joint ? 6 : 4;
  g.moveTo(q[0], q[1] - s); g.lineTo(q[0] + s, q[1]); g.lineTo(q[0], q[1] + s); g.lineTo(q[0] - s, q[1]); g.fill();
  if (joint) g.fillText(d.id, q[0] + 8, q[1] + 4);
}

function drawTool(g) {
  if (!tool || !firstClick || !hover) return;
  const a = toPx(firstClick[0], firstClick[1]), b = toPx(hover[0], hover[1]);
  g.save(); g.strokeStyle = "#000"; g.setLineDash([4, 4]); g.beginPath();
  if (tool === "pose") { g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); } else g.rect(a[0], a[1], b[0] - a[0], b[1] - a[1]);
  g.stroke(); g.restore();
}

function draw() {
  const c = $("map");
  if (c.width !== c.clientWidth || c.height !== c.clientHeight) { c.width = c.clientWidth; c.height = c.clientHeight; view = null; zoomed = false; }
  if (!view) view = fitView(c);
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  drawHeatmap(g);
  g.strokeStyle = "#555"; g.lineWidth = 1; g.beginPath();
  for (const s of mapSegs) { const a = toPx(s[0], s[1]), b = toPx(s[2], s[3]); g.moveTo(a[0], a[1]); g.lineTo(b[0], b[1]); }
  g.stroke();
  const job = $("job").value;
  g.fillStyle = "rgba(120,120,120,0.2)";
  for (const b of (state.jobs && state.jobs.deselected[job]) || []) {
    const a = toPx(b[0], b[3]); g.fillRect(a[0], a[1], (b[2] - b[0]) * view.k, (b[3] - b[1]) * view.k);
  }
  const robots = state.fleet ? Object.entries(state.fleet.robots) : [];
  for (const [name, r] of robots) drawPlannedPath(g, name, r);
  drawPoints(g, jobPoints(job).filter((p) => p.coord));
  if (state.rf) for (const d of [...state.rf.report.filter((d) => d.source === "joint"), ...state.rf.per_robot]) drawDetection(g, d);
  for (const [name, r] of robots) drawRobot(g, name, r);
  drawHypotheses(g);
  drawTool(g);
  $("map").title = hoverText();
}

function hoverText() {
  if (!hover || !view) return "";
  const near = jobPoints($("job").value).filter((p) => p.coord && Math.hypot(p.x - hover[0], p.y - hover[1]) * view.k < 6);
  return near.map((p) => `point ${p.id} (${p.fairid}): ${p.marked ? "marked" : p.failure ? "failed: " + p.failure : "to mark"}`).join("\n");
}

// -- the side panel ----------------------------------------------------------------------------

function options(select, values, labels) {
  const want = values.join("\n");
  if (select.dataset.values === want) return;
  const keep = select.value;
  select.innerHTML = values.map((v, i) => `<option value="${esc(v)}">${esc(labels ? labels[i] : v)}</option>`).join("");
  select.dataset.values = want;
  if (values.includes(keep)) select.value = keep;
}

function robotLine(name, r) {
  const m = r.mission || {}, age = poseAge(r);
  const where = r.pose ? `${r.pose.status.replace("POSE_STATUS_", "")} at (${r.pose.x_m.toFixed(2)}, ${r.pose.y_m.toFixed(2)}) m` : "no pose";
  const stale = age != null && age > STALE_S ? ` (no pose for ${age.toFixed(0)} s)` : "";
  const battery = r.battery != null ? ` · battery ${(100 * r.battery).toFixed(0)} %` : "";
  const mission = m.state ? ` · ${m.state}${m.job ? " " + m.job : ""}${m.current ? " point " + m.current : ""} · ${m.done}/${m.total} done, ${m.failed} failed` : "";
  const eta = m.time_left_s != null ? ` · about ${Math.round(m.time_left_s / 60)} min left` : "";
  const broken = r.localisation_broken ? " · localisation marked broken" : "";
  return {text: `${name}: ${where}${stale}${battery}${mission}${eta}${broken}`, stale: !!stale};
}

function panelRobots() {
  if (!state.fleet) return;
  options($("robot"), state.fleet.commandable);
  const rows = robotNames().map((name) => {
    const r = robotRow(name);
    if (!r) return `<div class="robot stale" data-robot="${esc(name)}">${esc(name)}: not seen</div>`;
    const line = robotLine(name, r), sel = name === $("robot").value ? " selected" : "";
    return `<div class="robot${sel}${line.stale ? " stale" : ""}" id="robot-${esc(name)}" data-robot="${esc(name)}">` +
      `<span class="swatch" style="background:${robotColor(name)}"></span>${esc(line.text)}</div>`;
  });
  $("robots").innerHTML = rows.join("");
  for (const el of document.querySelectorAll(".robot[data-robot]")) {
    el.onclick = () => { if (state.fleet.commandable.includes(el.dataset.robot)) { $("robot").value = el.dataset.robot; render(); } };
  }
  const r = robotRow($("robot").value);
  $("localisation").textContent = r && r.localisation_broken ? "Localisation ok" : "Localisation broken";
  $("messages").innerHTML = state.fleet.messages.map((m) =>
    `<div class="msg ${esc(m.severity || "")}">${esc(m.robot)}: ${esc(m.text)}</div>`).join("");
}

function panelJob() {
  if (!state.jobs) return;
  options($("job"), Object.keys(state.jobs.points));
  const pts = jobPoints($("job").value).filter((p) => p.coord && p.visible);
  const done = pts.filter((p) => p.marked).length, failed = pts.filter((p) => p.failure && !p.marked);
  $("progress").max = Math.max(pts.length, 1); $("progress").value = done;
  $("progress-text").textContent = `${done} of ${pts.length} marked, ${failed.length} failed`;
  $("failed").innerHTML = failed.map((p) => `<div class="failed">${esc(p.id)}: ${esc(p.failure)}</div>`).join("");
}

function panelRf() {
  options($("heatmap"), ["", ...state.heatmaps.map((h) => h.artifact_id + "/" + h.floor)],
          ["none", ...state.heatmaps.map((h) => `${h.artifact_id} (floor ${h.floor})`)]);
  if (!state.rf) return;
  $("detections").innerHTML = state.rf.report.map((d, i) => {
    const precision = d.precision_m != null ? `±${d.precision_m.toFixed(2)} m (95 %)` : "precision unknown";
    const who = d.source === "joint" ? `joint of ${d.robots.join(", ") || "?"}` : `by ${d.source}`;
    const alt = d.alternatives.length ? ` · ambiguous: ${d.alternatives.length} alternative(s) ` +
      d.alternatives.map((a) => `(${a[0].toFixed(1)}, ${a[1].toFixed(1)})`).join(" ") : "";
    const guess = d.guess_limit == null ? "" : d.guess ? `guess ${d.rank} of ${d.guess_limit} · ` : `beyond the ${d.guess_limit} guesses · `;
    return `<div class="det${d.guess ? "" : " stale"}" id="det-${i}">${esc(d.kind)} ${esc(d.id)} at (${d.x_m.toFixed(2)}, ${d.y_m.toFixed(2)}) m, floor ${d.floor}: ` +
      `${precision}<br><small>${esc(guess)}${esc(who)} · confidence ${(100 * d.confidence).toFixed(0)} %${esc(alt)}${d.note ? " · " + esc(d.note) : ""}</small></div>`;
  }).join("") || "none yet";
}

function render() {
  panelRobots(); panelGlobalInit(); panelJob(); panelRf();
  if (!$("app").hidden) draw();
}
setInterval(() => { if (state.fleet && !$("app").hidden) render(); }, 1000);  // ages of poses move on

window.addEventListener("error", (e) => { $("hint").textContent = "page error: " + e.message; });
window.sextant = {state: state, toPx: (x, y) => toPx(x, y)};  // for tests and the curious
