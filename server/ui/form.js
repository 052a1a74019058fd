// A JSON document (a job spec, a sweep file) edited as a form: nested objects as fieldsets,
// one input per leaf, each marked with its field path (`ppo.learning_rate`), the path the
// server's problem+json names, so that a 422's field errors go beside their fields. The
// whole document is also editable as JSON, for what a form of the current fields cannot
// express (a field added or removed, `exploration` switched to another type).

import { escape } from "/ui/html.js";

/** A leaf's text in its input: strings bare, everything else as JSON. */
const leafText = (v) => (typeof v === "string" ? v : JSON.stringify(v));

/** How a leaf's text is read back: as typed (a string), as JSON, or as JSON if it is
 * JSON and as typed if not (a null, which may become either). */
const leafKind = (v) => (typeof v === "string" ? "string" : v === null ? "nullable" : "json");

const isObject = (v) => v !== null && typeof v === "object" && !Array.isArray(v);

// A key may hold dots (a sweep's grid paths), so each field keeps its path as a JSON
// array beside the dotted name the server's errors use.
function fieldsHtml(value, path) {
  return Object.entries(value).map(([key, v]) => {
    const keys = [...path, key];
    const attrs = `data-field="${escape(keys.join("."))}" data-path="${escape(JSON.stringify(keys))}"`;
    if (isObject(v) && Object.keys(v).length) {
      return `<fieldset ${attrs}><legend>${escape(key)} <span class="field-error"></span></legend>
        ${fieldsHtml(v, keys)}</fieldset>`;
    }
    return `<label class="field" ${attrs}><span class="name">${escape(key)}</span>
      <input data-kind="${leafKind(v)}" value="${escape(leafText(v))}"><span class="field-error"></span></label>`;
  }).join("");
}

/** Reads the form back into a value; a leaf that should be JSON and is not is an error. */
function readFields(box) {
  const out = {};
  const bad = [];
  for (const input of box.querySelectorAll("input[data-kind]")) {
    const field = input.closest("[data-field]");
    const keys = JSON.parse(field.dataset.path);
    let v = input.value;
    if (input.dataset.kind !== "string") {
      try {
        v = JSON.parse(v);
      } catch {
        if (input.dataset.kind === "json") bad.push({ field: field.dataset.field, message: "is not JSON" });
      }
    }
    let at = out;
    for (const key of keys.slice(0, -1)) at = at[key] ??= {};
    at[keys[keys.length - 1]] = v;
  }
  return { value: out, bad };
}

/**
 * Renders `value` into `box` as a form with a JSON view beside it. Returns the document
 * as edited (`value()`, throwing when a field is not JSON) and `showErrors(problem)`,
 * which puts each field error beside the field it names, or its nearest enclosing
 * fieldset, or at the top when no field of the form matches.
 */
export function jsonForm(box, value) {
  box.innerHTML = `<p class="error form-error"></p><div class="form-fields"></div>
    <details class="as-json"><summary>Edit as JSON</summary><textarea rows="24" cols="80"></textarea></details>`;
  const fields = box.querySelector(".form-fields");
  const text = box.querySelector("textarea");
  const top = box.querySelector(".form-error");
  const render = (v) => { fields.innerHTML = fieldsHtml(v, []); text.value = JSON.stringify(v, null, 2); };
  render(value);
  fields.addEventListener("input", () => {
    const { value: v, bad } = readFields(fields);
    if (!bad.length) text.value = JSON.stringify(v, null, 2);
  });
  text.addEventListener("change", () => {
    try { render(JSON.parse(text.value)); top.textContent = ""; } catch (e) { top.textContent = `JSON: ${e.message}`; }
  });

  const clear = () => {
    top.textContent = "";
    for (const e of box.querySelectorAll(".field-error")) e.textContent = "";
    for (const e of box.querySelectorAll(".has-error")) e.classList.remove("has-error");
  };
  const place = (field, message) => {
    // `ppo.actor_hidden[0]` belongs to `ppo.actor_hidden`; a field the form lacks to its
    // nearest enclosing fieldset.
    let path = field.replace(/\[\d+\]/g, "");
    for (;;) {
      const at = [...fields.querySelectorAll("[data-field]")].find((e) => e.dataset.field === path);
      if (at) {
        at.classList.add("has-error");
        const slot = at.querySelector(":scope > .field-error, :scope > legend > .field-error");
        const said = slot.textContent ? slot.textContent.split("; ") : [];
        const line = field === path ? message : `${field}: ${message}`;
        // A sweep's configurations may each fail on the same base field.
        if (!said.includes(line)) slot.textContent = [...said, line].join("; ");
        return;
      }
      const cut = path.lastIndexOf(".");
      if (cut < 0) break;
      path = path.slice(0, cut);
    }
    top.textContent = [top.textContent, `${field || "body"}: ${message}`].filter(Boolean).join("\n");
  };
  return {
    value() {
      clear();
      const { value: v, bad } = readFields(fields);
      if (bad.length) {
        for (const b of bad) place(b.field, b.message);
        throw new Error("some fields are not JSON");
      }
      return v;
    },
    showErrors(problem) {
      clear();
      const errors = problem.errors ?? [];
      if (!errors.length) top.textContent = problem.detail ?? problem.title ?? "refused";
      for (const e of errors) place(e.field ?? "", e.message);
    },
  };
}
