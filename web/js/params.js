// A job's parameters: the fields of its spec that differ from its type's defaults, as flat paths
// ("rknn.hidden.f", "data[1].name"), and what differs between several jobs' specs.
import { getSpecDefaults } from './api.js';

/** Flattens a spec into a Map of path -> value. Objects and arrays of objects are walked
 * ("a.b", "a[0].b"); numbers, strings, arrays of numbers are leaves. */
export function flatten(v, prefix = '', out = new Map()) {
  if (Array.isArray(v) && v.some((x) => x && typeof x === 'object')) {
    if (!v.length) out.set(prefix, v);
    v.forEach((x, i) => flatten(x, `${prefix}[${i}]`, out));
  } else if (v && typeof v === 'object' && !Array.isArray(v)) {
    const keys = Object.keys(v);
    if (!keys.length && prefix) out.set(prefix, v);
    for (const k of keys) flatten(v[k], prefix ? `${prefix}.${k}` : k, out);
  } else {
    out.set(prefix, v);
  }
  return out;
}

/** True when two leaf values are the same (arrays element by element). */
export function sameValue(a, b) {
  if (Array.isArray(a) && Array.isArray(b)) return a.length === b.length && a.every((x, i) => x === b[i]);
  return a === b || JSON.stringify(a) === JSON.stringify(b);
}

/** A leaf value as a short text: long arrays as their length and ends. */
export function showValue(v) {
  if (v === undefined) return '–';
  if (Array.isArray(v)) {
    if (v.length > 6) return `${v.length} values (${v.slice(0, 2).map(short).join(', ')}, …, ${short(v[v.length - 1])})`;
    return '[' + v.map(short).join(', ') + ']';
  }
  return short(v);
}

function short(x) {
  if (typeof x === 'number') return Number.isInteger(x) ? String(x) : String(Number(x.toPrecision(6)));
  if (typeof x === 'string') return x.length > 80 ? JSON.stringify(x.slice(0, 77) + '...') : JSON.stringify(x);
  return JSON.stringify(x);
}

/** A seed field ("rknn.seed", "controller.seed"): runs that differ only there differ by noise. */
export const isSeedPath = (p) => /(^|\.)seed$/.test(p);

/** Paths that say which run it is rather than how it ran. */
const IDENTITY = new Set(['name', 'type']);

/** The fields of `spec` that differ from its type's defaults: [{path, value, def}], in the
 * spec's order. Resolves to null when the defaults cannot be fetched. */
export async function changedParameters(spec) {
  let defaults;
  try {
    defaults = await getSpecDefaults();
  } catch {
    return null;
  }
  const def = flatten(defaults[spec.type] || {});
  const out = [];
  for (const [path, value] of flatten(spec)) {
    if (IDENTITY.has(path)) continue;
    const d = def.get(path);
    if (!def.has(path) || !sameValue(value, d)) out.push({ path, value, def: d });
  }
  return out;
}

/** The paths whose values differ between the specs (the type first when it differs), each
 * with one value per spec (undefined where a spec has no such field). */
export function differingParameters(specs) {
  const flats = specs.map((s) => flatten(s || {}));
  const paths = [];
  const seen = new Set();
  for (const f of flats) for (const p of f.keys()) if (!seen.has(p) && p !== 'name') { seen.add(p); paths.push(p); }
  const rows = [];
  for (const p of paths) {
    const values = flats.map((f) => f.get(p));
    if (values.every((v) => sameValue(v, values[0]))) continue;
    rows.push({ path: p, values });
  }
  rows.sort((a, b) => (a.path === 'type' ? -1 : b.path === 'type' ? 1 : 0));
  return rows;
}

/** The spec without its seeds and name: runs with the same key differ only by seed. */
export function seedlessKey(spec) {
  const parts = [];
  for (const [p, v] of flatten(spec || {})) if (!isSeedPath(p) && p !== 'name') parts.push(p + '=' + JSON.stringify(v));
  return parts.join('\n');
}
