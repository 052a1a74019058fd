// The web UI: jobs, sweeps and evaluations of the service it is served by, on its own
// HTTP API. Pages by the URL's hash (#/jobs/ID, ...). The API key is entered once, kept
// in sessionStorage and sent as a Bearer header on every request, never put in a URL
// (so the event stream is read with fetch, which can send headers, not EventSource).

import { lineChart } from "/ui/chart.js";
import { jsonForm } from "/ui/form.js";
import { html } from "/ui/html.js";
import { replay } from "/ui/replay.js";

const page = document.getElementById("page");
const KEY = "gage-api-key";

function headers(extra = {}) {
  const key = sessionStorage.getItem(KEY);
  return key ? { ...extra, Authorization: `Bearer ${key}` } : extra;
}

/** A problem+json answer as one readable line per field. */
async function problem(response) {
  try {
    const p = await response.json();
    const fields = (p.errors ?? []).map((e) => `${e.field || "body"}: ${e.message}`);
    return [p.detail, ...fields].filter(Boolean).join("\n");
  } catch {
    return `${response.status} ${response.statusText}`;
  }
}

async function call(path, options = {}) {
  const r = await fetch(path, { ...options, headers: headers(options.headers) });
  if (!r.ok) throw new Error(await problem(r));
  return r;
}

const json = async (path, options) => (await call(path, options)).json();

const fmt = (v, digits = 3) => (v === null || v === undefined || !Number.isFinite(v) ? "" : v.toFixed(digits));

function eta(seconds) {
  if (!Number.isFinite(seconds)) return "";
  if (seconds < 90) return `${seconds.toFixed(0)} s`;
  if (seconds < 5400) return `${(seconds / 60).toFixed(0)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

function progressBar(p) {
  if (!p || !p.total_steps) return "";
  const f = Math.min(1, p.env_steps / p.total_steps);
  return `<span class="bar"><span style="width:${(100 * f).toFixed(0)}%"></span></span> ${(100 * f).toFixed(0)} %`;
}

/** Reruns `render` every `ms` until the page changes. */
function every(ms, render) {
  const route = location.hash;
  const tick = async () => {
    if (location.hash !== route) return;
    try { await render(); } catch (e) { showError(e); }
    setTimeout(tick, ms);
  };
  tick();
}

function showError(e) {
  let box = page.querySelector("#page-error");
  if (!box) {
    box = document.createElement("p");
    box.id = "page-error";
    box.className = "error";
    page.prepend(box);
  }
  box.textContent = e.message;
}

// ---------------------------------------------------------------- jobs

async function jobsPage() {
  const tasks = (await json("/v1/tasks")).tasks.map((t) => t.name);
  page.innerHTML = html`<h1>Jobs <a class="new" href="#/jobs/new">New job</a></h1>
    <div class="filters">
      <label>Status <select id="status"><option value="">any</option></select></label>
      <label>Task <select id="task"><option value="">any</option></select></label>
    </div>
    <table id="jobs"><thead><tr><th>Job</th><th>Task</th><th>Status</th><th>Progress</th>
      <th>Return</th><th>Goal achievement</th><th>g</th><th>sigma</th><th>ETA</th></tr></thead>
      <tbody></tbody></table>`;
  const status = page.querySelector("#status");
  for (const s of ["queued", "running", "cancelling", "succeeded", "failed", "cancelled"]) {
    status.append(new Option(s, s));
  }
  const task = page.querySelector("#task");
  for (const t of tasks) task.append(new Option(t, t));
  const params = new URLSearchParams(location.hash.split("?")[1] ?? "");
  status.value = params.get("status") ?? "";
  task.value = params.get("task") ?? "";
  const refilter = () => {
    const q = new URLSearchParams();
    if (status.value) q.set("status", status.value);
    if (task.value) q.set("task", task.value);
    location.hash = `#/?${q}`;
  };
  status.onchange = refilter;
  task.onchange = refilter;
  every(2000, async () => {
    const q = new URLSearchParams({ limit: "100" });
    if (status.value) q.set("status", status.value);
    if (task.value) q.set("task", task.value);
    const { jobs } = await json(`/v1/jobs?${q}`);
    page.querySelector("#jobs tbody").innerHTML = jobs.map((j) => {
      const p = j.progress ?? {};
      return html`<tr data-job="${j.id}"><td><a href="#/jobs/${j.id}">${j.id.slice(0, 8)}</a></td>
        <td>${j.task}</td><td class="status-${j.status}">${j.status}</td><td>` + progressBar(p) +
        html`</td><td class="num">${fmt(p.episode_return, 2)}</td>
        <td class="num">${fmt(p.goal_achievement)}</td><td class="num">${fmt(p.g)}</td>
        <td class="num">${fmt(p.sigma)}</td>
        <td class="num">${j.status === "running" ? eta(p.eta_seconds) : ""}</td></tr>`;
    }).join("");
  });
}

/** Metric rows, column by name, against env steps. */
function curve(rows, column) {
  return rows.filter((r) => r[column] !== undefined && r[column] !== null)
    .map((r) => [r.env_steps, r[column]]);
}

function drawCurves(box, rows) {
  // A fetch that answers after the page has moved on has nowhere to draw.
  if (!box) return;
  const charts = [
    { title: "episode return", series: [{ name: "return", color: "#0b57d0", points: curve(rows, "episode_return") }] },
    { title: "goal achievement", series: [
      { name: "g_e", color: "#137333", points: curve(rows, "goal_achievement") },
      { name: "g", color: "#e37400", points: curve(rows, "g") }] },
    { title: "sigma against its floor", series: [
      { name: "sigma", color: "#0b57d0", points: curve(rows, "sigma_mean") },
      { name: "sigma_LB", color: "#b3261e", points: curve(rows, "sigma_lb"), dashed: true }] },
    { title: "updates the floor clamped", series: [
      { name: "clamp fraction", color: "#a142f4", points: curve(rows, "sigma_clamp_fraction") }] },
  ];
  box.replaceChildren(...charts
    .filter((c, i) => i < 2 || c.series[0].points.length)
    .map((c) => {
      const svg = lineChart(c);
      svg.id = `chart-${c.series[0].name.replace(/[^a-z]/gi, "")}`;
      return svg;
    }));
}

/** Reads the job's event stream (server-sent events over fetch) until it ends. */
async function followEvents(id, onEvent) {
  const r = await call(`/v1/jobs/${id}/events/stream`, { headers: { Accept: "text/event-stream" } });
  const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      const kind = block.match(/^event: ?(.*)$/m)?.[1] ?? "message";
      if (location.hash !== `#/jobs/${id}`) { reader.cancel(); return; }
      await onEvent(kind);
      if (kind === "done") { reader.cancel(); return; }
    }
  }
}

async function download(path, name) {
  const blob = await (await call(path)).blob();
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  URL.revokeObjectURL(a.href);
}

async function jobPage(id) {
  page.innerHTML = html`<h1>Job ${id}</h1>
    <p id="summary"></p>
    <div class="actions">
      <button id="download">Download policy.wasm</button>
      <label>Episodes <input id="episodes" type="number" min="1" value="5" style="width:4em"></label>
      <label>Mode <select id="mode"><option value="deterministic">deterministic</option>
        <option value="stochastic">GAGE sampling</option></select></label>
      <label>at g <input id="g" type="number" min="0" max="1" step="0.05" placeholder="export's" style="width:5em"></label>
      <button id="evaluate">Evaluate and record</button>
      <span id="action-error" class="error"></span>
    </div>
    <div class="charts" id="curves"></div>`;
  const rows = [];
  const summary = async () => {
    const j = await json(`/v1/jobs/${id}`);
    const p = j.progress ?? {};
    const line = page.querySelector("#summary");
    if (!line) return j;
    line.innerHTML = html`${j.task}, <span class="status-${j.status}" id="job-status">${j.status}</span>,
      ${p.env_steps ?? 0} of ${p.total_steps ?? ""} steps` + (j.error ? html` — ${j.error.message}` : "");
    return j;
  };
  // Events come faster than a fetch may answer: one fetch at a time, each for the rows
  // after the last one held.
  let fetching = Promise.resolve();
  const more = () => {
    fetching = fetching.then(async () => {
      const after = rows.length ? rows[rows.length - 1].env_steps : -1;
      const fresh = (await json(`/v1/jobs/${id}/metrics?after_step=${after}`)).metrics;
      rows.push(...fresh.filter((r) => r.env_steps > after));
      drawCurves(page.querySelector("#curves"), rows);
    }).catch(showError);
    return fetching;
  };
  const actionError = page.querySelector("#action-error");
  page.querySelector("#download").onclick = () =>
    download(`/v1/jobs/${id}/policy.wasm`, `policy-${id}.wasm`).catch((e) => { actionError.textContent = e.message; });
  page.querySelector("#evaluate").onclick = async () => {
    try {
      const asked = {
        job_id: id, record: 1,
        episodes: Number(page.querySelector("#episodes").value),
        mode: page.querySelector("#mode").value,
      };
      const g = page.querySelector("#g").value;
      if (g !== "") asked.goal_achievement = Number(g);
      const e = await json("/v1/evaluations", {
        method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(asked),
      });
      location.hash = `#/evaluations/${e.id}`;
    } catch (e) { actionError.textContent = e.message; }
  };
  await summary();
  await more();
  // Every event (progress, a state change) means new rows or a new status.
  await followEvents(id, async () => { await summary(); await more(); });
}

// ---------------------------------------------------------------- new work

/**
 * POSTs `body` as JSON; on success goes to the page of what was made, on a problem shows
 * its field errors in `form`.
 */
async function submitTo(path, body, form, pageOf) {
  const r = await fetch(path, {
    method: "POST", headers: headers({ "Content-Type": "application/json" }), body: JSON.stringify(body),
  });
  if (r.ok) {
    location.hash = pageOf((await r.json()).id);
    return;
  }
  let p;
  try { p = await r.json(); } catch { p = { detail: `${r.status} ${r.statusText}` }; }
  form.showErrors(p);
}

/**
 * The task and algorithm choosers: the catalog's tasks, then each template over each of
 * the tenant's models (value `template@model`). Calls `changed({task, algorithm, model})`
 * with the choice now and on every change.
 */
async function taskChooser(box, changed) {
  const [{ tasks }, models] = await Promise.all([
    json("/v1/tasks"),
    json("/v1/models?limit=100").then((m) => m.models).catch(() => []),
  ]);
  box.innerHTML = `<label>Task <select id="new-task"></select></label>
    <label>Algorithm <select id="new-algorithm"><option>ppo</option><option>sac</option></select></label>`;
  const task = box.querySelector("#new-task");
  for (const t of tasks) task.append(new Option(t.name, t.name));
  if (models.length) {
    const group = document.createElement("optgroup");
    group.label = "Your models";
    for (const m of models) {
      for (const template of ["forward", "velocity_tracking"]) {
        group.append(new Option(`${template} over ${m.name ?? m.id.slice(0, 8)}`, `${template}@${m.id}`));
      }
    }
    task.append(group);
  }
  const algorithm = box.querySelector("#new-algorithm");
  const choice = () => {
    const [name, model] = task.value.split("@");
    return { task: name, algorithm: algorithm.value, model };
  };
  task.onchange = algorithm.onchange = () => changed(choice()).catch(showError);
  await changed(choice());
}

/** The fields a user sets first, shown first (the server's JSON sorts its keys). */
const FIRST = ["task", "model", "algorithm", "total_steps", "num_envs", "seed"];

/** The spec a new job of `choice` starts from, every field at its default. */
async function defaults({ task, algorithm, model }) {
  const q = new URLSearchParams({ task, algorithm });
  if (model) q.set("model", model);
  const spec = await json(`/v1/jobs/defaults?${q}`);
  const first = FIRST.filter((k) => k in spec);
  return Object.fromEntries([...first, ...Object.keys(spec).filter((k) => !FIRST.includes(k))]
    .map((k) => [k, spec[k]]));
}

/**
 * A page that makes something from a form: `title` and `intro` above the choosers, the
 * document `documentOf(choice)` as the form, POSTed to `path`, then the page `pageOf(id)`.
 */
async function newWorkPage({ title, intro, documentOf, path, pageOf }) {
  page.innerHTML = `<h1>${title}</h1>${intro}<div class="filters" id="choice"></div>
    <form id="new-work"><div id="document"></div><button type="submit">Submit</button></form>`;
  let form;
  await taskChooser(page.querySelector("#choice"), async (choice) => {
    form = jsonForm(page.querySelector("#document"), await documentOf(choice));
  });
  page.querySelector("#new-work").onsubmit = (ev) => {
    ev.preventDefault();
    let body;
    try { body = form.value(); } catch { return; }
    submitTo(path, body, form, pageOf).catch(showError);
  };
}

const newJobPage = () => newWorkPage({
  title: "New job", intro: "", documentOf: defaults, path: "/v1/jobs", pageOf: (id) => `#/jobs/${id}`,
});

const newSweepPage = () => newWorkPage({
  title: "New sweep",
  intro: `<p>Every combination of the grid's values, each trained on <code>seeds</code> seeds,
    over the base spec.</p>`,
  // The template's exploration is GAGE, the default: its sigma0 is the first thing to vary.
  documentOf: async (choice) => ({
    name: `${choice.task} sweep`, seeds: 3, grid: { "exploration.sigma0": [0.5, 1.0] },
    base: await defaults(choice),
  }),
  path: "/v1/sweeps",
  pageOf: (id) => `#/sweeps/${id}`,
});

// ---------------------------------------------------------------- sweeps

async function sweepsPage() {
  page.innerHTML = `<h1>Sweeps <a class="new" href="#/sweeps/new">New sweep</a></h1><table id="sweeps"><thead><tr><th>Sweep</th><th>Name</th>
    <th>Status</th><th>Children</th></tr></thead><tbody></tbody></table>`;
  every(3000, async () => {
    const { sweeps } = await json("/v1/sweeps?limit=100");
    page.querySelector("#sweeps tbody").innerHTML = sweeps.map((s) => html`<tr>
      <td><a href="#/sweeps/${s.id}">${s.id.slice(0, 8)}</a></td><td>${s.name}</td>
      <td class="status-${s.status}">${s.status}</td>
      <td>${s.children.succeeded} of ${s.children.total} succeeded</td></tr>`).join("");
  });
}

async function sweepPage(id) {
  page.innerHTML = html`<h1>Sweep ${id}</h1><p id="summary"></p>
    <label>Curve <select id="metric"></select></label><div class="sweep-svg" id="curves"></div>
    <h2>Configurations</h2><div id="table"></div>`;
  const sweep = await json(`/v1/sweeps/${id}`);
  page.querySelector("#summary").textContent =
    `${sweep.name}: ${sweep.status}, ${sweep.children.succeeded} of ${sweep.children.total} children succeeded`;
  const metrics = sweep.configurations[0]?.metrics.map((m) => m.metric) ?? [];
  const select = page.querySelector("#metric");
  for (const m of ["episode_return", "goal_achievement", "g", ...metrics]) {
    if (![...select.options].some((o) => o.value === m)) select.append(new Option(m, m));
  }
  const curves = async () => {
    const svg = await (await call(`/v1/sweeps/${id}/curves.svg?metric=${encodeURIComponent(select.value)}`)).text();
    page.querySelector("#curves").innerHTML = svg;
  };
  select.onchange = () => curves().catch(showError);
  await curves();
  const head = ["c", "grid values", "finished", "success", ...metrics.flatMap((m) => [`${m} mean ± sd`, "95 % CI", "p vs c0"])];
  const body = sweep.configurations.map((c) => [
    c.configuration,
    c.values.map((v) => `${v.path} = ${JSON.stringify(v.value)}`).join(", "),
    c.finished,
    c.success_fraction === null || c.success_fraction === undefined ? "" : fmt(c.success_fraction, 2),
    ...c.metrics.flatMap((m) => [`${fmt(m.mean)} ± ${fmt(m.sd)}`, `[${fmt(m.ci_low)}, ${fmt(m.ci_high)}]`, fmt(m.p_vs_c0)]),
  ]);
  page.querySelector("#table").innerHTML = "<table><thead><tr>" + head.map((h) => html`<th>${h}</th>`).join("") +
    "</tr></thead><tbody>" + body.map((r) => "<tr>" + r.map((v) => html`<td>${v}</td>`).join("") + "</tr>").join("") +
    "</tbody></table>";
}

// ---------------------------------------------------------------- evaluations

async function evaluationsPage() {
  page.innerHTML = `<h1>Evaluations</h1>
    <form id="upload"><h2>Evaluate a module</h2>
      <label>policy.wasm <input id="module" type="file" accept=".wasm,application/wasm"></label>
      <label>Task <input id="upload-task" placeholder="from the module"></label>
      <label>Episodes <input id="upload-episodes" type="number" min="1" value="5" style="width:4em"></label>
      <label>Record <input id="upload-record" type="number" min="0" value="1" style="width:4em"></label>
      <button type="submit">Upload and evaluate</button>
      <p id="upload-error" class="error"></p>
    </form>
    <h2>Recent</h2>
    <table id="evaluations"><thead><tr><th>Evaluation</th><th>Task</th><th>Source</th>
      <th>Status</th><th>Episodes</th><th>Mean return</th><th>Mean goal achievement</th></tr></thead>
      <tbody></tbody></table>`;
  page.querySelector("#upload").onsubmit = async (ev) => {
    ev.preventDefault();
    const error = page.querySelector("#upload-error");
    error.textContent = "";
    const file = page.querySelector("#module").files[0];
    if (!file) { error.textContent = "choose a module first"; return; }
    const q = new URLSearchParams({
      episodes: page.querySelector("#upload-episodes").value,
      record: page.querySelector("#upload-record").value,
    });
    const task = page.querySelector("#upload-task").value.trim();
    if (task) q.set("task", task);
    try {
      const e = await json(`/v1/evaluations?${q}`, {
        method: "POST", headers: { "Content-Type": "application/wasm" }, body: await file.arrayBuffer(),
      });
      location.hash = `#/evaluations/${e.id}`;
    } catch (e) { error.textContent = `Refused: ${e.message}`; }
  };
  every(3000, async () => {
    const { evaluations } = await json("/v1/evaluations?limit=50");
    page.querySelector("#evaluations tbody").innerHTML = evaluations.map((e) => html`<tr>
      <td><a href="#/evaluations/${e.id}">${e.id.slice(0, 8)}</a></td><td>${e.task}</td>
      <td>${e.source}${e.job_id ? ` ${e.job_id.slice(0, 8)}` : ""}</td>
      <td class="status-${e.status}">${e.status}</td><td class="num">${e.episodes}</td>
      <td class="num">${fmt(e.result?.mean_return, 2)}</td>
      <td class="num">${fmt(e.result?.mean_goal_achievement)}</td></tr>`).join("");
  });
}

async function evaluationPage(id) {
  page.innerHTML = html`<h1>Evaluation ${id}</h1><p id="summary"></p><div id="episodes"></div>
    <h2>Replay</h2><div id="replay"></div>`;
  let e;
  for (;;) {
    e = await json(`/v1/evaluations/${id}`);
    const at = e.goal_achievement === null ? "" : ` at g = ${e.goal_achievement}`;
    page.querySelector("#summary").innerHTML = html`${e.task}, ${e.mode}${at}, seed ${e.seed}:
      <span id="evaluation-status" class="status-${e.status}">${e.status}</span>` +
      (e.error ? html` — ${e.error.code}: ${e.error.message}` : "");
    if (e.status === "succeeded" || e.status === "failed") break;
    await new Promise((r) => setTimeout(r, 300));
    if (location.hash !== `#/evaluations/${id}`) return;
  }
  if (e.result) {
    page.querySelector("#episodes").innerHTML = "<table><thead><tr><th>Episode</th><th>Return</th>" +
      "<th>Goal achievement</th><th>Length</th><th>Ended by</th></tr></thead><tbody>" +
      e.result.episodes.map((x, i) => html`<tr><td>${i}</td><td class="num">${fmt(x.return, 2)}</td>
        <td class="num">${fmt(x.goal_achievement)}</td><td class="num">${x.length}</td>
        <td>${x.terminated ? "failure" : "time-out"}</td></tr>`).join("") + "</tbody></table>";
  }
  if (!e.recorded) {
    page.querySelector("#replay").textContent = "This evaluation recorded no episodes.";
    return;
  }
  const [scene, recording, bytes] = await Promise.all([
    json(e.model_id ? `/v1/models/${e.model_id}/scene` : `/v1/tasks/${e.task}/scene`),
    json(`/v1/evaluations/${id}/recording`),
    (await call(`/v1/evaluations/${id}/module.wasm`)).arrayBuffer(),
  ]);
  replay(page.querySelector("#replay"), scene, recording, await WebAssembly.compile(bytes));
}

// ---------------------------------------------------------------- routing

const routes = [
  [/^#\/jobs\/new$/, newJobPage],
  [/^#\/sweeps\/new$/, newSweepPage],
  [/^#\/jobs\/([\w-]+)$/, jobPage],
  [/^#\/sweeps$/, sweepsPage],
  [/^#\/sweeps\/([\w-]+)$/, sweepPage],
  [/^#\/evaluations$/, evaluationsPage],
  [/^#\/evaluations\/([\w-]+)$/, evaluationPage],
  [/^(#\/?(\?.*)?)?$/, jobsPage],
];

async function route() {
  const hash = location.hash;
  for (const [pattern, render] of routes) {
    const m = hash.match(pattern);
    if (m) {
      try { await render(m[1]); } catch (e) { showError(e); }
      return;
    }
  }
  page.innerHTML = html`<p class="error">No page at ${hash}</p>`;
}

const keyForm = document.getElementById("key-form");
const keyState = document.getElementById("key-state");
keyState.textContent = sessionStorage.getItem(KEY) ? "key set" : "";
keyForm.onsubmit = (ev) => {
  ev.preventDefault();
  const key = document.getElementById("key").value.trim();
  if (key) sessionStorage.setItem(KEY, key); else sessionStorage.removeItem(KEY);
  document.getElementById("key").value = "";
  keyState.textContent = key ? "key set" : "";
  route();
};
window.addEventListener("hashchange", route);
route();
