// The live mission page: plain JavaScript, no libraries (everything is compiled into the
// companion). Local NED: x north is drawn up, y east to the right.
"use strict";
const $ = (id) => document.getElementById(id);
let mission = null, live = null;
const est = [], truth = [];

function css(name) { return getComputedStyle(document.body).getPropertyValue(name).trim(); }

function draw() {
  const c = $("canvas"), r = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  c.width = r.width * dpr; c.height = r.height * dpr;
  const g = c.getContext("2d");
  g.scale(dpr, dpr);
  g.clearRect(0, 0, r.width, r.height);
  if (!mission) return;
  let minx = Infinity, maxx = -Infinity, miny = Infinity, maxy = -Infinity;
  for (const p of mission.rings[0].concat(mission.path)) {
    minx = Math.min(minx, p[0]); maxx = Math.max(maxx, p[0]);
    miny = Math.min(miny, p[1]); maxy = Math.max(maxy, p[1]);
  }
  const pad = 24, s = Math.min((r.width - 2 * pad) / (maxy - miny || 1), (r.height - 2 * pad) / (maxx - minx || 1));
  const ox = (r.width - s * (maxy - miny)) / 2, oy = (r.height - s * (maxx - minx)) / 2;
  const X = (p) => ox + s * (p[1] - miny), Y = (p) => oy + s * (maxx - p[0]);
  const poly = (pts) => { g.beginPath(); pts.forEach((p, i) => i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p))); };
  // Free water, obstacles cut out.
  g.fillStyle = css("--water");
  g.beginPath();
  for (const ring of mission.rings) ring.forEach((p, i) => i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p)));
  g.fill("evenodd");
  g.strokeStyle = css("--dim"); g.lineWidth = 2;
  for (const ring of mission.rings) { poly(ring); g.closePath(); g.stroke(); }
  // Swept width of the estimated track.
  g.lineCap = "round"; g.lineJoin = "round";
  if (est.length > 1) {
    g.globalAlpha = 0.18; g.strokeStyle = css("--est"); g.lineWidth = Math.max(2, s * mission.footprint_m);
    poly(est); g.stroke(); g.globalAlpha = 1;
  }
  g.setLineDash([6, 6]); g.strokeStyle = css("--plan"); g.lineWidth = 2; poly(mission.path); g.stroke(); g.setLineDash([]);
  if (truth.length > 1) { g.strokeStyle = css("--truth"); g.lineWidth = 2; poly(truth); g.stroke(); }
  if (est.length > 1) { g.strokeStyle = css("--est"); g.lineWidth = 3.5; poly(est); g.stroke(); }
  if (live && live.waypoint < mission.path.length) {
    const w = mission.path[live.waypoint];
    g.strokeStyle = css("--fg"); g.lineWidth = 2; g.beginPath(); g.arc(X(w), Y(w), 9, 0, 2 * Math.PI); g.stroke();
  }
  if (live && live.pose) {
    const [x, y, , yaw] = live.pose, px = X([x, y]), py = Y([x, y]);
    g.save(); g.translate(px, py); g.rotate(yaw);
    g.fillStyle = css("--est"); g.strokeStyle = css("--bg"); g.lineWidth = 2;
    g.beginPath(); g.moveTo(0, -16); g.lineTo(10, 12); g.lineTo(0, 6); g.lineTo(-10, 12); g.closePath(); g.fill(); g.stroke();
    g.restore();
  }
}

function bar(id, v, good) {
  const el = $(id), w = Math.max(0, Math.min(1, v));
  el.style.width = (100 * w).toFixed(0) + "%";
  if (good !== undefined) el.className = v < 0 ? "bad" : v < 0.2 ? "warn" : "";
  $(id + "v").textContent = v.toFixed(2);
}

function show(u) {
  live = u;
  if (u.track_from === 0) est.length = 0;
  if (u.true_track_from === 0) truth.length = 0;
  if (u.track_from === est.length) est.push(...u.track);
  if (u.true_track_from === truth.length) truth.push(...u.true_track);
  const ph = $("phase");
  ph.textContent = u.phase + (u.takeovers ? "  · takeovers " + u.takeovers : "");
  ph.className = "badge " + (u.phase === "fly" ? "fly" : u.phase === "paused" ? "paused" : u.phase === "done" ? "done" : "");
  $("coverage").textContent = u.coverage == null ? "–" : (100 * u.coverage).toFixed(1) + " %";
  $("time").textContent = u.t_s.toFixed(0) + " s";
  $("wp").textContent = u.waypoints ? (u.waypoint + "/" + u.waypoints) : "–";
  bar("fm0", u.funnel_margin[0], true); bar("fm1", u.funnel_margin[1], true);
  bar("sat0", u.saturation[0]); bar("sat1", u.saturation[1]);
  $("pose").textContent = u.pose
    ? `N ${u.pose[0].toFixed(1)} m  E ${u.pose[1].toFixed(1)} m  depth ${u.pose[2].toFixed(1)} m  yaw ${(u.pose[3] * 180 / Math.PI).toFixed(0)}°`
    : "–";
  const l = u.link;
  if (mission && mission.finished) $("link").textContent = "– (finished run)";
  else $("link").textContent = `${l.armed ? "ARMED" : "disarmed"} · ${l.frames_in} frames` +
    (l.odometry_age_s == null ? "" : ` · odometry ${l.odometry_age_s.toFixed(1)} s ago`) +
    (l.rtt_ms == null ? "" : ` · rtt ${l.rtt_ms.toFixed(0)} ms`);
  const v = $("verdict");
  if (u.verdict) {
    v.hidden = false; v.textContent = u.verdict;
    v.className = "verdict" + (/ABORTED|BROKEN|NOT STARTED|interrupted/.test(u.verdict) ? " bad" : "");
  }
  draw();
}

async function act(what) {
  if (!confirm(what.toUpperCase() + " the mission?")) return;
  const token = $("token").value.trim();
  try {
    const r = await fetch("api/" + what, { method: "POST", headers: { Authorization: "Bearer " + token } });
    const a = await r.json();
    $("answer").textContent = `${what}: ${a.result} — ${a.text}`;
  } catch (e) {
    $("answer").textContent = `${what}: no answer (${e})`;
  }
}

for (const what of ["pause", "resume", "abort"]) $(what).onclick = () => act(what);
$("theme").onclick = () => {
  document.body.className = document.body.className === "night" ? "day" : "night";
  localStorage.setItem("subsweep-theme", document.body.className);
  draw();
};
document.body.className = localStorage.getItem("subsweep-theme") || "night";
window.onresize = draw;

fetch("api/mission").then((r) => r.json()).then((m) => {
  mission = m;
  $("name").textContent = m.name + " — subsweep";
  if (m.finished) {
    // A finished run (companion report RUN_DIR --serve): nothing to act on.
    $("controls").style.display = "none";
    $("finished").hidden = false;
    $("finished").textContent = m.finished;
  }
  draw();
  const es = new EventSource("api/events");
  es.onmessage = (e) => show(JSON.parse(e.data));
  es.onerror = () => { if (!live || !live.verdict) $("phase").textContent = "no connection"; };
});
