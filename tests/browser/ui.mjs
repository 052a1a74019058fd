// The web UI in headless Chromium (Debian's, at /usr/bin/chromium), driven by
// playwright-core: run by tests/ui.rs against a service it started, with an API key, a
// trained job, a job still training, a sweep of two configurations, a hostile module and a
// job trained on an uploaded model; it also makes a job and a sweep from the UI's forms.
//
//   node ui.mjs BASE_URL API_KEY TRAINED_JOB RUNNING_JOB SWEEP HOSTILE_MODULE SCREENSHOT_DIR MODEL_JOB
//
// Exits non-zero, with the reason, when the UI does not do what it must.

import { chromium } from "playwright-core";
import { readFileSync, mkdirSync } from "node:fs";
import { join } from "node:path";

const [base, key, trained, running, sweep, hostile, shots, onModel] = process.argv.slice(2);
mkdirSync(shots, { recursive: true });

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    // WebGL on the CPU: headless Chromium has no GPU here.
    "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
  ],
});
const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
const problems = [];
let keyed = false;
page.on("pageerror", (e) => problems.push(`page error: ${e.message}`));
page.on("request", (r) => {
  if (r.url().includes(key)) problems.push(`the API key is in a URL: ${r.url()}`);
  const api = r.url().startsWith(`${base}/v1/`);
  if (keyed && api && r.headers().authorization !== `Bearer ${key}`) {
    problems.push(`no Bearer key on ${r.url()}`);
  }
});

function check(condition, message) {
  if (!condition) throw new Error(message);
}

try {
  // The key, entered once, is kept for the session.
  await page.goto(`${base}/`);
  await page.fill("#key", key);
  keyed = true;
  await page.click("#key-form button");
  await page.waitForSelector(`tr[data-job="${trained}"]`);
  await page.waitForSelector(`tr[data-job="${running}"]`);
  await page.screenshot({ path: join(shots, "jobs.png") });
  check(await page.evaluate(() => sessionStorage.getItem("gage-api-key")) === key, "the key is not in sessionStorage");

  // The running job's return curve grows while it trains.
  await page.goto(`${base}/#/jobs/${running}`);
  const points = () => page.$eval("#chart-return", (svg) => Number(svg.dataset.points)).catch(() => 0);
  await page.waitForFunction(() => Number(document.querySelector("#chart-return")?.dataset.points) > 0);
  const first = await points();
  await page.waitForFunction((n) => Number(document.querySelector("#chart-return")?.dataset.points) > n + 2,
    first, { timeout: 90_000 });
  check(await page.$("#chart-sigma"), "no sigma chart");
  const xs = await page.$eval("#chart-return polyline",
    (line) => line.getAttribute("points").split(" ").map((p) => Number(p.split(",")[0])));
  check(xs.every((x, i) => i === 0 || x > xs[i - 1]), `the return curve goes back: ${xs}`);
  await page.screenshot({ path: join(shots, "job.png") });

  // "Evaluate" on the trained job, sampling with GAGE at g = 0.3, records an episode; the
  // replay reruns the module here, its sampler seeded as the worker's was.
  await page.goto(`${base}/#/jobs/${trained}`);
  await page.selectOption("#mode", "stochastic");
  await page.fill("#g", "0.3");
  await page.click("#evaluate");
  await page.waitForURL(/#\/evaluations\//);
  await page.waitForSelector("#bitcheck[data-steps]", { timeout: 60_000 });
  const [matching, steps] = await page.$eval("#bitcheck", (p) => [Number(p.dataset.matching), Number(p.dataset.steps)]);
  check(steps === 200, `the pendulum episode has ${steps} steps, not 200`);
  check(matching === steps, `only ${matching} of ${steps} actions are bit-identical`);
  check((await page.textContent("#summary")).includes("stochastic"), "the evaluation did not sample");
  check((await page.textContent("#webgl")) === "", "no WebGL: the bodies were not drawn");
  await page.click("#play");
  await page.waitForFunction(() => Number(document.querySelector("#scene").dataset.step) >= 30);
  await page.click("#play");
  await page.screenshot({ path: join(shots, "replay.png") });

  // A job on an uploaded model replays too: its bodies (the floor, the sled's box, the
  // pole's mesh) from the model's scene, drawn z-up, and its actions rerun bit for bit.
  await page.goto(`${base}/#/jobs/${onModel}`);
  await page.click("#evaluate");
  await page.waitForURL(/#\/evaluations\//);
  await page.waitForSelector("#bitcheck[data-steps]", { timeout: 60_000 });
  const [same, length] = await page.$eval("#bitcheck", (p) => [Number(p.dataset.matching), Number(p.dataset.steps)]);
  check(length === 60, `the model's episode has ${length} steps, not 60`);
  check(same === length, `only ${same} of ${length} actions on the model are bit-identical`);
  check((await page.textContent("#webgl")) === "", "no WebGL: the model's bodies were not drawn");
  await page.click("#play");
  await page.waitForFunction(() => Number(document.querySelector("#scene").dataset.step) >= 20);
  await page.click("#play");
  await page.screenshot({ path: join(shots, "model-replay.png") });

  // The sweep: a row per configuration, and its curves.
  await page.goto(`${base}/#/sweeps/${sweep}`);
  await page.waitForSelector("#table tbody tr");
  const configurations = await page.$$eval("#table tbody tr", (rows) => rows.length);
  check(configurations === 2, `the sweep table has ${configurations} rows, not 2`);
  await page.waitForSelector("#curves svg");
  await page.screenshot({ path: join(shots, "sweep.png") });

  // An uploaded hostile module is refused, and the page says why.
  await page.goto(`${base}/#/evaluations`);
  await page.setInputFiles("#module", {
    name: "hostile.wasm", mimeType: "application/wasm", buffer: readFileSync(hostile),
  });
  await page.fill("#upload-task", "pendulum");
  await page.click("#upload button[type=submit]");
  await page.waitForFunction(() => document.querySelector("#upload-error").textContent.includes("imports"));
  const refusal = await page.textContent("#upload-error");
  check(refusal.includes("module: the module imports `env::spy`"), `the refusal says: ${refusal}`);
  await page.screenshot({ path: join(shots, "upload.png") });

  // A new job from the form, prefilled with the template's defaults: a bad field is
  // refused with the server's reason beside it; corrected, the job is made.
  const field = (path) => `[data-field="${path}"]`;
  const submit = () => page.click("#new-work button[type=submit]");
  // Submits the form; the error then shown beside the field at `path`.
  const refusedBeside = async (path) => {
    await submit();
    await page.waitForFunction((f) => document.querySelector(`${f} .field-error`).textContent !== "",
      field(path));
    return page.textContent(`${field(path)} .field-error`);
  };
  await page.goto(`${base}/#/jobs/new`);
  await page.waitForSelector(`${field("ppo.learning_rate")} input`);
  const models = await page.$$eval("#new-task option", (os) => os.map((o) => o.value));
  check(models.some((v) => v.startsWith("forward@")), `no template over the uploaded model: ${models}`);
  await page.selectOption("#new-task", "pendulum");
  await page.selectOption("#new-algorithm", "sac");
  await page.waitForSelector(`${field("sac.gamma")} input`);
  check(!(await page.$(field("ppo"))), "the SAC form still shows the PPO section");
  check(await page.inputValue(`${field("sac.gamma")} input`) === "0.99", "sac.gamma is not prefilled");
  await page.fill(`${field("sac.gamma")} input`, "2");
  await page.fill(`${field("num_envs")} input`, "2");
  await page.fill(`${field("total_steps")} input`, "600");
  const beside = await refusedBeside("sac.gamma");
  check(beside.includes("must be in [0, 1]"), `beside sac.gamma: ${beside}`);
  await page.screenshot({ path: join(shots, "new-job-refused.png") });
  await page.fill(`${field("sac.gamma")} input`, "0.98");
  await submit();
  await page.waitForURL(/#\/jobs\/[0-9a-f-]{36}$/);
  await page.waitForSelector("#job-status");
  check((await page.textContent("#summary")).includes("pendulum"), "the new job's page is not the pendulum's");

  // A new sweep: an error in the base spec lands beside the base's field, one in the
  // grid beside the grid; corrected, the sweep is made.
  await page.goto(`${base}/#/sweeps/new`);
  await page.waitForSelector(`${field("grid.exploration.sigma0")} input`);
  await page.fill(`${field("grid.exploration.sigma0")} input`, "[0.5, -1]");
  await page.fill(`${field("base.ppo.lam")} input`, "3");
  const lam = await refusedBeside("base.ppo.lam");
  check(lam.includes("[0, 1]"), `beside base.ppo.lam: ${lam}`);
  await page.screenshot({ path: join(shots, "new-sweep-refused.png") });
  await page.fill(`${field("base.ppo.lam")} input`, "0.95");
  const sigma = await refusedBeside("grid.exploration.sigma0");
  check(sigma.includes("sigma0"), `beside the grid's sigma0: ${sigma}`);
  await page.fill(`${field("grid.exploration.sigma0")} input`, "[0.5, 1]");
  await page.fill(`${field("seeds")} input`, "1");
  await page.fill(`${field("base.num_envs")} input`, "2");
  await page.fill(`${field("base.total_steps")} input`, "256");
  await page.fill(`${field("base.ppo.num_steps_per_env")} input`, "64");
  await submit();
  await page.waitForURL(/#\/sweeps\/[0-9a-f-]{36}$/);
  await page.waitForSelector("#table tbody tr");
  const made = await page.$$eval("#table tbody tr", (rows) => rows.length);
  check(made === 2, `the new sweep has ${made} configurations, not 2`);

  check(problems.length === 0, problems.join("\n"));
  console.log(JSON.stringify({ ok: true, first_points: first, matching, steps }));
} catch (e) {
  await page.screenshot({ path: join(shots, "failure.png") }).catch(() => {});
  console.error(e.stack ?? String(e));
  if (problems.length) console.error(problems.join("\n"));
  process.exitCode = 1;
} finally {
  await browser.close();
}
