// HTML built from strings: every interpolated value escaped, so that a task, a field or
// a server's message cannot become markup.

/** `v` as text safe inside an element or a quoted attribute (null and undefined: ""). */
export const escape = (v) => String(v ?? "").replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);

/** A template tag: the literal parts as written, each value escaped. */
export function html(strings, ...values) {
  return strings.reduce((out, s, i) => out + s + (i < values.length ? escape(values[i]) : ""), "");
}
