// The replay of a recorded episode: the task's bodies drawn in 3D at their recorded poses,
// played, paused and scrubbed, with the reward terms plotted under it; and the evaluated
// policy module run again here, in the browser's WebAssembly engine, on the recorded
// observations, with a mark per step for whether its action equals the recorded one bit
// for bit.

import * as THREE from "three";
import { lineChart } from "/ui/chart.js";

const COLORS = ["#0b57d0", "#b3261e", "#137333", "#a142f4", "#e37400", "#00838f", "#5f6368",
  "#c5221f", "#1e8e3e", "#9334e6", "#f29900", "#12b5cb"];

/** The bits of each value as f32. */
function bits(values) {
  return new Uint32Array(Float32Array.from(values).buffer);
}

/**
 * Runs `module` on the episode's recorded observations with a fresh instance seeded as the
 * evaluation seeded episode `index` (seed + index); per step, whether the action it gives
 * equals the recorded one bit for bit.
 */
export function rerun(module, sampling, index, steps) {
  const x = new WebAssembly.Instance(module, {}).exports;
  x.seed(BigInt.asIntN(64, BigInt(sampling.seed) + BigInt(index)));
  if (sampling.goal_achievement !== null && sampling.goal_achievement !== undefined) {
    x.set_goal_achievement(sampling.goal_achievement);
  }
  const mode = sampling.mode === "stochastic" ? 1 : 0;
  return steps.map((step) => {
    new Float32Array(x.memory.buffer, x.obs_ptr(), x.obs_dim()).set(step.observation);
    const code = x.act(mode);
    if (code !== 0) return false;
    const ours = new Uint32Array(x.memory.buffer, x.action_ptr(), x.action_dim());
    const theirs = bits(step.action);
    return ours.length === theirs.length && ours.every((b, i) => b === theirs[i]);
  });
}

function geometry(shape) {
  switch (shape.type) {
    case "cuboid": {
      const [x, y, z] = shape.half_extents;
      return new THREE.BoxGeometry(2 * x, 2 * y, 2 * z);
    }
    case "ball":
      return new THREE.SphereGeometry(shape.radius, 24, 16);
    case "capsule": {
      const a = new THREE.Vector3(...shape.a), b = new THREE.Vector3(...shape.b);
      return new THREE.CapsuleGeometry(shape.radius, a.distanceTo(b), 6, 16);
    }
    case "cylinder":
      return new THREE.CylinderGeometry(shape.radius, shape.radius, 2 * shape.half_height, 24);
    case "half_space":
      // A square of ground 40 m across, in the plane: three's plane faces +z.
      return new THREE.PlaneGeometry(40, 40);
    case "mesh": {
      const geo = new THREE.BufferGeometry();
      geo.setAttribute("position", new THREE.BufferAttribute(Float32Array.from(shape.vertices.flat()), 3));
      geo.setIndex(shape.triangles.flat());
      geo.computeVertexNormals();
      return geo;
    }
    default:
      return null;
  }
}

/** A body as a group of meshes in its own frame. */
function bodyObject(body, index) {
  const group = new THREE.Group();
  const color = body.fixed ? "#9aa4b1" : COLORS[index % COLORS.length];
  const material = new THREE.MeshStandardMaterial({ color, roughness: 0.7 });
  for (const part of body.parts) {
    const geo = geometry(part.shape);
    if (!geo) continue;
    const mesh = new THREE.Mesh(geo, material);
    const frame = new THREE.Group();
    frame.position.set(...part.translation);
    frame.quaternion.set(...part.rotation);
    if (part.shape.type === "half_space") {
      mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), new THREE.Vector3(...part.shape.normal));
    }
    if (part.shape.type === "capsule") {
      // Three's capsule runs along y, centred: move and turn it onto the segment a-b.
      const a = new THREE.Vector3(...part.shape.a), b = new THREE.Vector3(...part.shape.b);
      mesh.position.copy(a.clone().add(b).multiplyScalar(0.5));
      const axis = b.clone().sub(a);
      if (axis.lengthSq() > 0) {
        mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), axis.normalize());
      }
    }
    frame.add(mesh);
    group.add(frame);
  }
  return group;
}

function setPose(object, pose) {
  object.position.set(pose[0], pose[1], pose[2]);
  object.quaternion.set(pose[3], pose[4], pose[5], pose[6]);
}

/** The 3D view: null where the browser has no WebGL (the replay then plays without it). */
function view(canvas, scene) {
  let renderer;
  try {
    renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  } catch {
    return null;
  }
  renderer.setSize(canvas.clientWidth, canvas.clientHeight, false);
  const world = new THREE.Scene();
  world.background = new THREE.Color("#dde3ea");
  world.add(new THREE.HemisphereLight("#ffffff", "#8090a0", 2.0));
  const sun = new THREE.DirectionalLight("#ffffff", 1.5);
  sun.position.set(3, 6, 4);
  world.add(sun);
  const bodies = scene.bodies.map((b, i) => {
    const o = bodyObject(b, i);
    setPose(o, b.pose);
    world.add(o);
    return o;
  });
  // Tasks without a floor (the classic ones) get a grid to read motion against.
  if (!scene.bodies.some((b) => b.fixed && b.parts.length)) world.add(new THREE.GridHelper(6, 12));
  const camera = new THREE.PerspectiveCamera(45, canvas.clientWidth / canvas.clientHeight, 0.01, 500);
  // A model's world is z-up (MJCF's), the catalog's y-up.
  const up = new THREE.Vector3(...(scene.up ?? [0, 1, 0]));
  camera.up.copy(up);
  if (up.z > 0.5) world.children.filter((o) => o.isGridHelper).forEach((g) => g.rotateX(Math.PI / 2));
  return { renderer, world, bodies, camera, zUp: up.z > 0.5 };
}

/** The first moving body: the camera follows it. */
function lead(scene) {
  const i = scene.bodies.findIndex((b) => !b.fixed && b.parts.length);
  return i < 0 ? 0 : i;
}

/**
 * Draws the replay of `recording` (episodes of `scene`'s task) into `root`, checking each
 * episode's actions against `module` (a compiled WebAssembly.Module).
 */
export function replay(root, scene, recording, module) {
  root.innerHTML = `
    <div class="controls">
      <label>Episode <select id="episode"></select></label>
      <button id="play">Play</button>
      <input id="scrub" type="range" min="0" value="0">
      <span id="step"></span>
    </div>
    <div class="replay">
      <div><canvas id="scene"></canvas><svg id="marks" width="720" height="10"></svg>
        <p id="bitcheck"></p><p id="webgl"></p></div>
      <div id="terms"></div>
    </div>`;
  const $ = (id) => root.querySelector(`#${id}`);
  const select = $("episode");
  recording.episodes.forEach((e, i) => {
    select.append(new Option(`${i} (return ${e.result.return.toFixed(2)})`, String(i)));
  });
  const canvas = $("scene");
  const v = view(canvas, scene);
  $("webgl").textContent = v ? "" : "This browser has no WebGL: the bodies are not drawn.";
  const follow = lead(scene);
  let episode = 0, t = 0, timer = null, aim = null;

  // Where the camera looks: a robot that travels is followed; a cart or a pendulum that
  // stays within a few metres is watched from one place, so that its motion shows.
  const framing = () => {
    const xs = steps().map((s) => s.poses[follow][0]);
    const ys = steps().map((s) => s.poses[follow][1]);
    const span = Math.max(...xs) - Math.min(...xs);
    const mid = (a) => (Math.max(...a) + Math.min(...a)) / 2;
    return span > 3 ? null : [mid(xs), mid(ys), 0, Math.max(2.5, 1.6 * span)];
  };

  const steps = () => recording.episodes[episode].steps;
  const draw = () => {
    const s = steps()[t];
    $("scrub").value = String(t);
    $("step").textContent = `step ${t + 1} of ${steps().length}, reward ${s.reward.toFixed(3)}`;
    if (v) {
      s.poses.forEach((p, i) => setPose(v.bodies[i], p));
      const c = aim ?? [...s.poses[follow].slice(0, 3), 3];
      // From the side and a little above: y is the side in a z-up world, z in a y-up one.
      if (v.zUp) v.camera.position.set(c[0] + 0.5 * c[3], c[1] - c[3], c[2] + 0.4 * c[3]);
      else v.camera.position.set(c[0] + 0.5 * c[3], c[1] + 0.4 * c[3], c[2] + c[3]);
      v.camera.lookAt(c[0], c[1], c[2]);
      v.renderer.render(v.world, v.camera);
    }
    const terms = recording.term_names.map((name, j) => ({
      name, color: COLORS[j % COLORS.length],
      points: steps().map((st, k) => [k, st.terms[j]]),
    }));
    $("terms").replaceChildren(lineChart({ title: "reward by term", series: terms, width: 420,
      height: 260, cursor: t }));
    canvas.dataset.step = String(t);
  };
  const check = () => {
    const same = rerun(module, recording.sampling, episode, steps());
    const marks = $("marks");
    marks.replaceChildren();
    const w = 720 / same.length;
    same.forEach((ok, k) => {
      const r = document.createElementNS("http://www.w3.org/2000/svg", "rect");
      r.setAttribute("x", String(k * w));
      r.setAttribute("width", String(Math.max(w, 1)));
      r.setAttribute("height", "10");
      r.setAttribute("fill", ok ? "#137333" : "#b3261e");
      marks.append(r);
    });
    const n = same.filter(Boolean).length;
    const p = $("bitcheck");
    p.textContent = `${n} of ${same.length} actions bit-identical to the recording`;
    p.className = n === same.length ? "ok" : "bad";
    p.dataset.matching = String(n);
    p.dataset.steps = String(same.length);
  };
  const stop = () => {
    clearInterval(timer);
    timer = null;
    $("play").textContent = "Play";
  };
  const load = () => {
    stop();
    t = 0;
    $("scrub").max = String(steps().length - 1);
    aim = framing();
    check();
    draw();
  };
  select.onchange = () => { episode = Number(select.value); load(); };
  $("scrub").oninput = () => { t = Number($("scrub").value); draw(); };
  $("play").onclick = () => {
    if (timer) return stop();
    $("play").textContent = "Pause";
    timer = setInterval(() => {
      if (t + 1 >= steps().length) return stop();
      t += 1;
      draw();
    }, 1000 / 30);
  };
  load();
}
