// The reachsynth web console: plain JavaScript over the JSON API (api/service.md) and the
// SVG plots (api/plot.md). Everything it needs is served by `reachsynth serve`; nothing is
// loaded from elsewhere. Pages are chosen by the URL's hash:
//   #/jobs, #/jobs/{id}, #/primitives, #/primitives/{id}, #/libraries, #/libraries/{id},
//   #/plans/{id}[?t=seconds]
// The token (for `auth = "tokens"`) is kept in the browser's localStorage and sent as
// `Authorization: Bearer …`.
"use strict";

const consoleErrors = [];
window.__consoleErrors = consoleErrors;
function reportError(message) {
  consoleErrors.push(String(message));
  const box = document.getElementById("errors");
  if (box) {
    box.hidden = false;
    box.textContent = consoleErrors.join("\n");
  }
}
window.addEventListener("error", (e) => reportError(e.message || e));
window.addEventListener("unhandledrejection", (e) => reportError(e.reason && e.reason.message || e.reason));

const TOKEN_KEY = "reachsynth-token";
let pollTimer = null;
let pageSerial = 0;

function esc(v) {
  return String(v === undefined || v === null ? "" : v)
    .replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;").replace(/"/g, "&quot;");
}

function num(v, digits = 4) {
  if (v === undefined || v === null) return "";
  if (typeof v !== "number") return esc(v);
  if (v !== 0 && (Math.abs(v) < 1e-3 || Math.abs(v) >= 1e5)) return v.toExponential(3);
  return String(Number(v.toFixed(digits)));
}

function notice(text) {
  const n = document.getElementById("notice");
  n.hidden = !text;
  n.textContent = text || "";
}

class HttpError extends Error {
  constructor(status, body) {
    super((body && body.error && body.error.message) || ("HTTP " + status));
    this.status = status;
  }
}

async function api(path, as = "json") {
  const headers = {};
  const token = localStorage.getItem(TOKEN_KEY);
  if (token) headers.Authorization = "Bearer " + token;
  const r = await fetch(path, { headers });
  if (!r.ok) {
    let body = null;
    try { body = await r.json(); } catch (_) { /* not JSON */ }
    if (r.status === 401) notice("This server needs an API token: paste one above (reachsynth token create --role read).");
    throw new HttpError(r.status, body);
  }
  notice("");
  return as === "text" ? r.text() : r.json();
}

function statusCell(s) {
  return `<span class="status-${esc(s)}">${esc(s)}</span>`;
}

function progressCell(p) {
  if (!p) return "";
  const frac = p.steps ? Math.min(1, (p.step + (p.phase === "done" ? 0 : 0.5)) / p.steps) : 0;
  const bits = [esc(p.phase)];
  if (p.steps) bits.push(`step ${p.step}/${p.steps}`);
  if (p.iteration !== undefined) bits.push(`it ${p.iteration}`);
  if (p.cost !== undefined) bits.push(`J ${num(p.cost)}`);
  if (p.elapsed_seconds !== undefined) bits.push(`${num(p.elapsed_seconds, 1)} s`);
  return `<span class="bar"><span style="width:${(100 * frac).toFixed(0)}%"></span></span> <span class="progress-text">${bits.join(" · ")}</span>`;
}

function props(pairs) {
  return "<dl class=\"props\">" + pairs.filter((p) => p[1] !== undefined && p[1] !== null && p[1] !== "")
    .map(([k, v]) => `<dt>${esc(k)}</dt><dd>${v}</dd>`).join("") + "</dl>";
}

function setView(html) {
  document.getElementById("view").innerHTML = html;
}

function poll(fn, ms) {
  clearTimeout(pollTimer);
  const serial = pageSerial;
  const tick = async () => {
    if (serial !== pageSerial) return;
    let again = false;
    try { again = await fn(); } catch (e) { reportError(e.message); }
    if (again && serial === pageSerial) pollTimer = setTimeout(tick, ms);
  };
  return tick();
}

// ---- jobs -----------------------------------------------------------------------------

async function jobsPage() {
  setView("<h1>Jobs</h1><div id=\"jobs\">Loading…</div>");
  await poll(async () => {
    const list = await api("/v1/jobs?limit=100");
    const rows = list.jobs.map((j) => `<tr data-job="${esc(j.id)}">
      <td><a href="#/jobs/${esc(j.id)}">${esc(j.id)}</a></td><td>${esc(j.name)}</td><td>${esc(j.kind)}</td>
      <td class="status">${statusCell(j.status)}</td><td class="progress">${progressCell(j.progress)}</td>
      <td>${esc(j.owner)}</td><td class="muted">${esc(j.created_at)}</td></tr>`).join("");
    document.getElementById("jobs").innerHTML = list.jobs.length
      ? `<table><thead><tr><th>id</th><th>name</th><th>kind</th><th>status</th><th>progress</th><th>owner</th><th>created</th></tr></thead><tbody>${rows}</tbody></table>`
      : "<p class=\"muted\">No jobs yet: POST a problem to /v1/jobs.</p>";
    return true;
  }, 1500);
}

async function jobPage(id) {
  setView(`<h1>Job ${esc(id)}</h1><div id="job">Loading…</div><div id="job-extra"></div>`);
  let extraShown = false;
  await poll(async () => {
    const j = await api("/v1/jobs/" + encodeURIComponent(id));
    document.getElementById("job").innerHTML = props([
      ["status", statusCell(j.status)],
      ["progress", `<span id="job-progress">${progressCell(j.progress)}</span>`],
      ["kind", esc(j.kind)], ["name", esc(j.name)], ["owner", esc(j.owner)],
      ["created", esc(j.created_at)], ["started", esc(j.started_at)], ["finished", esc(j.finished_at)],
      ["attempts", esc(j.attempts)], ["worker", esc(j.worker)],
      ["error", j.error ? `<span class="bad">${esc(j.error)}</span>` : ""],
      ["primitive", j.primitive_id ? `<a href="#/primitives/${esc(j.primitive_id)}">${esc(j.primitive_id)}</a>` : ""],
      ["result", j.links && j.links.result ? `<a href="${esc(j.links.result)}">${esc(j.links.result)}</a>` : ""],
    ]) + (j.checks ? "<h2>Checks</h2>" + checksTable(j.checks) : "");
    const live = ["queued", "running", "cancelling"].includes(j.status);
    const history = j.progress && j.progress.trust_region_history;
    if (live || (!j.primitive_id && history)) {
      // While it runs (and after it failed): the iterations reported so far.
      const box = document.getElementById("job-extra");
      const html = historySection(history, live);
      if (box.dataset.drawn !== html) { box.innerHTML = html; box.dataset.drawn = html; }
    } else if (!extraShown && j.primitive_id) {
      extraShown = true;
      const p = await api("/v1/primitives/" + encodeURIComponent(j.primitive_id));
      document.getElementById("job-extra").innerHTML = trustRegionSection(p.document);
    } else if (!extraShown && j.kind === "reach" && j.status === "succeeded") {
      extraShown = true;
      await reachSection(j);
    }
    return live;
  }, 1000);
}

/// A succeeded reachability job: its statistics and its sets drawn in any view and window.
async function reachSection(j) {
  const box = document.getElementById("job-extra");
  // An empty window (to < from): the statistics without the sets.
  const first = await api(`/v1/jobs/${encodeURIComponent(j.id)}/result?from=1&to=0`);
  const st = first.stats || {};
  const problem = j.problem || {};
  const c = problem.initial_set && (problem.initial_set.center || problem.initial_set.lower);
  const n = c ? c.length : 2;
  const names = (problem.model && problem.model.states) || Array.from({ length: n }, (_, i) => "x" + i);
  const options = names.map((s, i) => `<option value="${i}">${esc(s)}</option>`).join("");
  box.innerHTML = "<h2>Reachable sets</h2>" + props([
    ["algorithm", esc(st.algorithm)], ["steps", esc(st.steps)], ["time step", num(st.time_step)],
    ["seconds", num(st.seconds)], ["max generators", esc(st.max_generators)],
  ]) + `<div class="controls">
      <label>view <select id="reach-view"><option value="plane">state plane</option><option value="over_time">over time</option></select></label>
      <label>x <select id="reach-x">${options}</select></label>
      <label>y <select id="reach-y">${options}</select></label>
      <label>from <input id="reach-from" type="number" step="any" size="6"></label>
      <label>to <input id="reach-to" type="number" step="any" size="6"></label>
      <button id="reach-draw">Draw</button></div>
      <div class="figure" id="reach-plot"></div>`;
  if (n > 1) document.getElementById("reach-y").value = "1";
  const draw = async () => {
    const view = document.getElementById("reach-view").value;
    const x = document.getElementById("reach-x").value;
    const y = document.getElementById("reach-y").value;
    let q = view === "plane" ? `dims=${x},${y}` : `over_time=${x}`;
    for (const k of ["from", "to"]) {
      const v = document.getElementById("reach-" + k).value;
      if (v !== "") q += `&${k}=${encodeURIComponent(v)}`;
    }
    const fig = document.getElementById("reach-plot");
    try {
      fig.innerHTML = await api(`/v1/jobs/${encodeURIComponent(j.id)}/result/plot?${q}`, "text");
    } catch (e) {
      fig.innerHTML = `<p class="bad">${esc(e.message)}</p>`;
    }
  };
  document.getElementById("reach-draw").addEventListener("click", draw);
  await draw();
}

// ---- primitives -------------------------------------------------------------------------

async function primitivesPage() {
  setView("<h1>Primitives</h1><div id=\"primitives\">Loading…</div>");
  const list = await api("/v1/primitives?limit=200");
  const rows = list.primitives.map((p) => `<tr><td><a href="#/primitives/${esc(p.id)}">${esc(p.id)}</a></td>
    <td>${esc(p.name)}</td><td>${esc(p.model)}</td><td>${esc(p.algorithm)}</td><td class="num">${num(p.csize)}</td>
    <td class="${p.valid ? "ok" : "bad"}">${p.valid ? "valid" : "invalid"}</td><td class="muted">${esc(p.created_at)}</td></tr>`).join("");
  document.getElementById("primitives").innerHTML = list.primitives.length
    ? `<table><thead><tr><th>id</th><th>name</th><th>model</th><th>algorithm</th><th>csize</th><th>checks</th><th>created</th></tr></thead><tbody>${rows}</tbody></table>`
    : "<p class=\"muted\">No primitives yet.</p>";
}

function checksTable(c) {
  const row = (name, k) => k ? `<tr><td>${name}</td><td class="${k.satisfied ? "ok" : "bad"}">${k.satisfied ? "satisfied" : "violated"}</td><td class="num">${num(k.margin, 6)}</td></tr>` : "";
  return `<table class="checks"><thead><tr><th>check</th><th></th><th>margin</th></tr></thead><tbody>
    ${row("input set U", c.input)}${row("state constraints X", c.state)}${row("final set X_f", c.final_set)}
    <tr><td>controller</td><td class="${c.valid ? "ok" : "bad"}" colspan="2">${c.valid ? "valid" : "invalid: never served"}</td></tr></tbody></table>`;
}

function modelNames(doc) {
  const m = doc.problem.model;
  const n = doc.problem.initial_set.center ? doc.problem.initial_set.center.length
    : (doc.problem.initial_set.lower || []).length;
  const states = (m && m.states) || Array.from({ length: n }, (_, i) => "x" + i);
  return states;
}

async function primitivePage(id) {
  setView(`<h1>Primitive ${esc(id)}</h1><div id="primitive">Loading…</div>`);
  const p = await api("/v1/primitives/" + encodeURIComponent(id));
  const d = p.document;
  const states = modelNames(d);
  const options = states.map((s, i) => `<option value="${i}">${esc(s)}</option>`).join("");
  document.getElementById("primitive").innerHTML = props([
    ["name", esc(p.name)], ["model", esc(p.model)], ["algorithm", esc(p.algorithm)],
    ["csize", num(p.csize)], ["horizon", num(p.time_horizon)], ["owner", esc(p.owner)],
    ["job", `<a href="#/jobs/${esc(p.job_id)}">${esc(p.job_id)}</a>`],
  ]) + "<h2>Checks</h2>" + checksTable(d.checks) +
    `<h2>Reachable sets</h2><div class="controls">
      <label>view <select id="plot-view"><option value="plane">state plane</option><option value="over_time">over time</option><option value="input">input</option></select></label>
      <label>x <select id="plot-x">${options}</select></label>
      <label>y <select id="plot-y">${options}</select></label>
      <label>samples <input id="plot-samples" type="number" min="0" max="50" value="10" size="3"></label>
      <button id="plot-draw">Draw</button></div>
      <div class="figure" id="primitive-plot"></div>` + trustRegionSection(d);
  if (states.length > 1) document.getElementById("plot-y").value = "1";
  const draw = async () => {
    const view = document.getElementById("plot-view").value;
    const x = document.getElementById("plot-x").value;
    const y = document.getElementById("plot-y").value;
    const samples = document.getElementById("plot-samples").value || "0";
    let q = "samples=" + encodeURIComponent(samples);
    if (view === "plane") q += `&dims=${x},${y}`;
    if (view === "over_time") q += `&over_time=${x}`;
    if (view === "input") q += "&input=0";
    const box = document.getElementById("primitive-plot");
    try {
      box.innerHTML = await api(`/v1/primitives/${encodeURIComponent(id)}/plot?${q}`, "text");
    } catch (e) {
      box.innerHTML = `<p class="bad">${esc(e.message)}</p>`;
    }
  };
  document.getElementById("plot-draw").addEventListener("click", draw);
  await draw();
}

// ---- trust-region history (thesis Figs. 5.11, 6.8) ---------------------------------------

/// One chart of a trust-region history: J per iteration (the line through J before each
/// iteration), the candidates' verified J (green accepted, red rejected), and the radii on a
/// log scale below.
function trustRegionChart(title, its, radii) {
  if (!its.length) return "";
  const W = 640, H = 220, L = 60, R = 10, T = 20, B = 28, H2 = 90;
  const xs = its.map((_, k) => k);
  const costs = its.flatMap((i) => [i.cost_before, i.cost_after]).filter((v) => typeof v === "number" && isFinite(v));
  let lo = Math.min(...costs), hi = Math.max(...costs);
  if (!(hi > lo)) { lo -= 1; hi += 1; }
  // Costs spanning more than two decades (a poor initial guess) on a log scale.
  const logScale = lo > 0 && hi / lo > 100;
  const f = logScale ? Math.log10 : (v) => v;
  const sx = (k) => L + (xs.length > 1 ? k / (xs.length - 1) : 0.5) * (W - L - R);
  const sy = (v) => T + (f(hi) - f(v)) / (f(hi) - f(lo)) * (H - T - B);
  let s = `<svg class="chart trust-region" width="${W}" height="${H + H2}" viewBox="0 0 ${W} ${H + H2}" xmlns="http://www.w3.org/2000/svg">`;
  s += `<rect x="${L}" y="${T}" width="${W - L - R}" height="${H - T - B}" fill="#fff" stroke="#ccc"/>`;
  s += `<text x="${L}" y="14">${esc(title)}: cost J per iteration${logScale ? " (log scale)" : ""}</text>`;
  s += `<text x="4" y="${sy(hi) + 4}">${num(hi)}</text><text x="4" y="${sy(lo) + 4}">${num(lo)}</text>`;
  const line = its.map((i, k) => `${sx(k).toFixed(1)},${sy(i.cost_before).toFixed(1)}`).join(" ");
  s += `<polyline class="cost" points="${line}" fill="none" stroke="#1f77b4" stroke-width="1.5"/>`;
  its.forEach((i, k) => {
    if (typeof i.cost_after === "number" && isFinite(i.cost_after)) {
      s += `<circle class="${i.accepted ? "accepted" : "rejected"}" cx="${sx(k).toFixed(1)}" cy="${sy(i.cost_after).toFixed(1)}" r="3.5" fill="${i.accepted ? "#2ca02c" : "#d62728"}"><title>iteration ${i.iteration}: J = ${num(i.cost_after)} (${i.accepted ? "accepted" : "rejected"})</title></circle>`;
    } else {
      s += `<text class="rejected" x="${sx(k) - 3}" y="${H - B - 4}" fill="#d62728">×</text>`;
    }
  });
  // Radii, log10.
  const rv = radii.flatMap((r) => its.map(r.get)).filter((v) => v > 0);
  if (rv.length) {
    let rlo = Math.log10(Math.min(...rv)), rhi = Math.log10(Math.max(...rv));
    if (!(rhi > rlo)) { rlo -= 1; rhi += 1; }
    const ry = (v) => H + 8 + (rhi - Math.log10(v)) / (rhi - rlo) * (H2 - 30);
    s += `<rect x="${L}" y="${H + 8}" width="${W - L - R}" height="${H2 - 30}" fill="#fff" stroke="#ccc"/>`;
    s += `<text x="4" y="${H + 12}">1e${rhi.toFixed(1)}</text><text x="4" y="${H + H2 - 20}">1e${rlo.toFixed(1)}</text>`;
    radii.forEach((r, n) => {
      const pts = its.map((i, k) => [sx(k), r.get(i)]).filter((p) => p[1] > 0).map((p) => `${p[0].toFixed(1)},${ry(p[1]).toFixed(1)}`).join(" ");
      s += `<polyline class="radius" points="${pts}" fill="none" stroke="${n ? "#9467bd" : "#ff7f0e"}" stroke-width="1.2"/>`;
      s += `<text x="${L + 8 + 90 * n}" y="${H + H2 - 6}" fill="${n ? "#9467bd" : "#ff7f0e"}">radius ${esc(r.name)}</text>`;
    });
  }
  s += `<text x="${W - R - 150}" y="${H - 8}"><tspan fill="#2ca02c">●</tspan> accepted <tspan fill="#d62728">●</tspan> rejected</text></svg>`;
  return `<div class="figure">${s}</div>`;
}

/// The trust-region iterations a job has reported so far (`progress.trust_region_history`).
function historySection(h, live) {
  if (!h) return "";
  const when = live ? " (running)" : "";
  let out = "";
  (h.steps || []).forEach((s) => {
    out += trustRegionChart(`iPGSC, feedback step ${s.step + 1}${when}`, s.iterations,
      [{ name: "γ", get: (i) => i.radius }]);
  });
  if (h.feedback && h.feedback.length) {
    out += trustRegionChart(`iPROC${when}`, h.feedback,
      [{ name: "γ", get: (i) => i.gamma }, { name: "η", get: (i) => i.eta }]);
  }
  if (h.dropped) out += `<p class="muted">${esc(h.dropped)} earlier iterations are not shown.</p>`;
  return out ? `<h2>Trust-region history${live ? " so far" : ""}</h2>` + out : "";
}

function trustRegionSection(doc) {
  const m = doc && doc.metrics;
  if (!m) return "";
  let out = "";
  (m.trust_region || []).forEach((step, k) => {
    out += trustRegionChart(`iPGSC, feedback step ${k + 1} (${step.status})`, step.iterations,
      [{ name: "γ", get: (i) => i.radius }]);
  });
  const f = m.feedback_trust_region;
  if (f && f.iterations) {
    out += trustRegionChart(`iPROC (${f.status})`, f.iterations,
      [{ name: "γ", get: (i) => i.gamma }, { name: "η", get: (i) => i.eta }]);
  }
  return out ? "<h2>Trust-region history</h2>" + out : "";
}

// ---- libraries ------------------------------------------------------------------------

async function librariesPage() {
  setView("<h1>Libraries</h1><div id=\"libraries\">Loading…</div>");
  const list = await api("/v1/libraries?limit=100");
  const rows = list.libraries.map((l) => `<tr><td><a href="#/libraries/${esc(l.id)}">${esc(l.id)}</a></td>
    <td>${esc(l.name)}</td><td>${esc(l.model)}</td><td class="num">${esc(l.members)}</td><td class="num">${esc(l.primitives)}</td>
    <td>${progressCell({ phase: l.progress >= 1 ? "done" : "building", step: Math.round(l.progress * l.members), steps: l.members })}</td></tr>`).join("");
  document.getElementById("libraries").innerHTML = list.libraries.length
    ? `<table><thead><tr><th>id</th><th>name</th><th>model</th><th>members</th><th>primitives</th><th>progress</th></tr></thead><tbody>${rows}</tbody></table>`
    : "<p class=\"muted\">No libraries yet.</p>";
}

function graphSvg(g) {
  const n = g.nodes.length;
  if (!n) return "<p class=\"muted\">No valid primitives.</p>";
  const W = 560, C = W / 2, Rr = W / 2 - 60;
  const at = {};
  g.nodes.forEach((id, k) => {
    const a = 2 * Math.PI * k / n - Math.PI / 2;
    at[id] = [C + Rr * Math.cos(a), C + Rr * Math.sin(a)];
  });
  let s = `<svg class="graph" width="${W}" height="${W}" viewBox="0 0 ${W} ${W}" xmlns="http://www.w3.org/2000/svg">`;
  s += "<defs><marker id=\"arrow\" viewBox=\"0 0 10 10\" refX=\"10\" refY=\"5\" markerWidth=\"6\" markerHeight=\"6\" orient=\"auto\"><path d=\"M0 0 L10 5 L0 10 z\" fill=\"#888\"/></marker></defs>";
  for (const e of g.edges) {
    const a = at[e.from], b = at[e.to];
    if (!a || !b) continue;
    s += `<line class="edge" x1="${a[0].toFixed(1)}" y1="${a[1].toFixed(1)}" x2="${b[0].toFixed(1)}" y2="${b[1].toFixed(1)}" stroke="#999" stroke-width="0.8" marker-end="url(#arrow)"><title>${esc(e.from)} → ${esc(e.to)}, margin ${num(e.margin)}</title></line>`;
  }
  g.nodes.forEach((id) => {
    const [x, y] = at[id];
    s += `<a href="#/primitives/${esc(id)}"><circle class="node" cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="7" fill="#1f77b4"><title>${esc(id)}</title></circle></a>`;
  });
  return `<div class="figure">${s}</svg></div>`;
}

async function libraryPage(id) {
  setView(`<h1>Library ${esc(id)}</h1><div id="library">Loading…</div>`);
  await poll(async () => {
    const [l, g] = await Promise.all([
      api("/v1/libraries/" + encodeURIComponent(id) + "?members_limit=200"),
      api("/v1/libraries/" + encodeURIComponent(id) + "/graph"),
    ]);
    const members = (l.member_list || []).map((m) => `<tr><td class="num">${esc(m.index)}</td><td>${esc(m.name)}</td>
      <td><a href="#/jobs/${esc(m.job_id)}">${esc(m.job_id)}</a></td><td>${statusCell(m.status)}</td>
      <td>${(m.primitives || []).map((p) => `<a href="#/primitives/${esc(p)}">${esc(p)}</a>`).join(" ")}</td></tr>`).join("");
    document.getElementById("library").innerHTML = props([
      ["name", esc(l.name)], ["model", esc(l.model)], ["source", esc(l.source)], ["owner", esc(l.owner)],
      ["progress", progressCell({ phase: l.progress >= 1 ? "done" : "building", step: Math.round(l.progress * l.members), steps: l.members })],
      ["primitives", esc(l.primitives)], ["edges", esc(g.edges.length)],
    ]) + "<h2>Graph</h2><p class=\"muted\">An arrow A → B: B may follow A (its moved initial set contains A's final set).</p>" +
      graphSvg(g) + `<h2>Members</h2><table><thead><tr><th>#</th><th>name</th><th>job</th><th>status</th><th>primitives</th></tr></thead><tbody>${members}</tbody></table>`;
    return l.progress < 1;
  }, 2000);
}

// ---- plans ----------------------------------------------------------------------------

function covers(el, t) {
  const v = (el.getAttribute("data-t") || "").split(" ").map(Number);
  return v.length === 2 && v[0] <= t && t <= v[1];
}

/// Moves the plan's picture to time t: the dynamic obstacles covering t are shown, the
/// others hidden; the occupancies covering t are emphasised (class `now`).
function showPlanAt(t) {
  const fig = document.getElementById("plan-plot");
  fig.querySelectorAll("[data-layer=\"dynamic-obstacles\"] path").forEach((el) => {
    el.style.display = covers(el, t) ? "" : "none";
  });
  fig.querySelectorAll("[data-layer=\"occupancy\"] path").forEach((el) => {
    const now = covers(el, t);
    el.classList.toggle("now", now);
    // Hundreds of overlapping occupancies: the others faint in fill and outline.
    el.setAttribute("fill-opacity", now ? "0.9" : "0.05");
    el.setAttribute("stroke-opacity", now ? "1" : "0.08");
    el.setAttribute("fill", now ? "#ff7f0e" : el.dataset.fill);
    el.setAttribute("stroke", now ? "#c25400" : el.dataset.stroke);
  });
  document.getElementById("plan-time").textContent = num(t, 3);
}

async function planPage(id, params) {
  setView(`<h1>Plan ${esc(id)}</h1><div id="plan">Loading…</div>`);
  const p = await api("/v1/plans/" + encodeURIComponent(id));
  const a = p.answer;
  const start = (a.steps[0] && a.steps[0].start_time) || 0;
  const end = a.end_time === undefined || a.end_time === null ? start : a.end_time;
  document.getElementById("plan").innerHTML = props([
    ["status", statusCell(a.status)], ["library", `<a href="#/libraries/${esc(p.library)}">${esc(p.library)}</a>`],
    ["steps", esc(a.steps.length)], ["time", `${num(start)} … ${num(end)}`],
    ["verified", a.verification ? (a.verification.verified ? "<span class=\"ok\">yes</span>" : "<span class=\"bad\">no</span>") : ""],
    ["stop", esc(a.stop)], ["reason", esc(a.reason)],
  ]) + `<h2>World</h2><div class="controls"><label>time <input id="plan-slider" type="range" min="${start}" max="${end}" step="${(end - start) / 200 || 1}" value="${start}"></label> t = <span id="plan-time"></span> s</div>
    <div class="figure" id="plan-plot"></div>`;
  document.getElementById("plan-plot").innerHTML = await api(`/v1/plans/${encodeURIComponent(id)}/plot`, "text");
  document.querySelectorAll("#plan-plot [data-layer=\"occupancy\"] path").forEach((el) => {
    el.dataset.fill = el.getAttribute("fill") || "";
    el.dataset.stroke = el.getAttribute("stroke") || "";
  });
  const slider = document.getElementById("plan-slider");
  slider.addEventListener("input", () => showPlanAt(Number(slider.value)));
  const t0 = params.get("t");
  if (t0 !== null && isFinite(Number(t0))) slider.value = t0;
  showPlanAt(Number(slider.value));
}

// ---- routing --------------------------------------------------------------------------

async function route() {
  pageSerial += 1;
  clearTimeout(pollTimer);
  const hash = location.hash.replace(/^#/, "") || "/jobs";
  const [path, query] = hash.split("?");
  const params = new URLSearchParams(query || "");
  const parts = path.split("/").filter(Boolean).map(decodeURIComponent);
  document.querySelectorAll("nav a").forEach((a) => a.classList.toggle("active", a.getAttribute("href") === "#/" + parts[0]));
  document.body.dataset.page = parts[0] + (parts.length > 1 ? "-item" : "");
  try {
    if (parts[0] === "jobs" && parts[1]) await jobPage(parts[1]);
    else if (parts[0] === "primitives" && parts[1]) await primitivePage(parts[1]);
    else if (parts[0] === "primitives") await primitivesPage();
    else if (parts[0] === "libraries" && parts[1]) await libraryPage(parts[1]);
    else if (parts[0] === "libraries") await librariesPage();
    else if (parts[0] === "plans" && parts[1]) await planPage(parts[1], params);
    else await jobsPage();
    document.body.dataset.ready = String(pageSerial);
  } catch (e) {
    setView(`<p class="bad">${esc(e.message)}</p>`);
    document.body.dataset.ready = String(pageSerial);
    if (!(e instanceof HttpError)) reportError(e.message);
  }
}

function start() {
  const tokenInput = document.getElementById("token");
  tokenInput.value = localStorage.getItem(TOKEN_KEY) || "";
  document.getElementById("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const t = tokenInput.value.trim();
    if (t) localStorage.setItem(TOKEN_KEY, t); else localStorage.removeItem(TOKEN_KEY);
    route();
  });
  document.getElementById("plan-go").addEventListener("submit", (e) => {
    e.preventDefault();
    const id = document.getElementById("plan-id").value.trim();
    if (id) location.hash = "#/plans/" + encodeURIComponent(id);
  });
  window.addEventListener("hashchange", route);
  route();
}

start();
