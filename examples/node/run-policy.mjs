// Runs a GAGE policy module with Node's WebAssembly API: no imports, no packages.
//
//   node run-policy.mjs policy.wasm '[[0.0, 0.1, 0.0, -0.2]]' [deterministic|stochastic] [seed]
//
// prints {"task": ..., "actions": [[...]]}. Observations are raw (the module normalizes);
// actions come back in the task's units.
import { readFileSync } from "node:fs";

const [file, obsJson, mode = "deterministic", seed = "0"] = process.argv.slice(2);
const module = await WebAssembly.compile(readFileSync(file));
const [section] = WebAssembly.Module.customSections(module, "gage.policy");
const metadata = JSON.parse(new TextDecoder().decode(section));
const policy = (await WebAssembly.instantiate(module, {})).exports;

if (policy.abi_version() !== 1) throw new Error(`ABI ${policy.abi_version()}, expected 1`);
const obsDim = policy.obs_dim();
const actionDim = policy.action_dim();
policy.seed(BigInt(seed));
const actions = JSON.parse(obsJson).map((obs) => {
  new Float32Array(policy.memory.buffer, policy.obs_ptr(), obsDim).set(obs);
  const code = policy.act(mode === "stochastic" ? 1 : 0);
  if (code !== 0) throw new Error(`act returned ${code}`);
  return Array.from(new Float32Array(policy.memory.buffer, policy.action_ptr(), actionDim));
});
console.log(JSON.stringify({ task: metadata.task, actions }));
