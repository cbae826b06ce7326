// Small DOM helpers. Text always goes in as text (never as HTML), so values from the API
// cannot inject markup.

/**
 * Creates an element: h('a', {href: '#/jobs', class: 'x', onclick: fn}, 'text', child, ...).
 * Attributes: `class`, `text`, `dataset` (object), `style` (object), on* (listeners), boolean
 * values set or omit the attribute, everything else goes through setAttribute.
 */
export function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  if (attrs) {
    for (const [k, v] of Object.entries(attrs)) {
      if (v === undefined || v === null || v === false) continue;
      if (k === 'class') el.className = v;
      else if (k === 'text') el.textContent = v;
      else if (k === 'dataset') Object.assign(el.dataset, v);
      else if (k === 'style') Object.assign(el.style, v);
      else if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2), v);
      else if (k === 'value' && 'value' in el) el.value = v;
      else if (k === 'checked' || k === 'selected' || k === 'disabled') el[k] = Boolean(v);
      else el.setAttribute(k, v === true ? '' : String(v));
    }
  }
  append(el, children);
  return el;
}

/** Appends children (strings, nodes, arrays of them; null/false skipped). */
export function append(el, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** Replaces every child of `el`. */
export function replace(el, ...children) {
  el.replaceChildren();
  return append(el, children);
}

/** The element with this id (throws when missing: a bug in the page). */
export function byId(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`no element #${id}`);
  return el;
}

/** A labelled definition list from [label, value] pairs (values may be nodes). */
export function dl(pairs, cls = 'facts') {
  return h('dl', { class: cls }, pairs.filter(Boolean).map(([k, v]) => [h('dt', null, k), h('dd', null, v)]));
}

/** A section with a heading. */
export function section(title, ...children) {
  return h('section', { class: 'card' }, h('h2', null, title), children);
}

/**
 * On a phone every table of `root` with column headings becomes stacked cards (CSS
 * table.cards): each body cell gets its column's heading as a data-label (cells that have one
 * keep it; a row heading is the card's title). The jobs list has cards of its own.
 */
export function labelTables(root) {
  for (const table of root.querySelectorAll('table')) {
    if (table.classList.contains('jobs') || !table.tHead || !table.tHead.rows.length) continue;
    const heads = [...table.tHead.rows[0].cells].map((th) => th.textContent.trim());
    if (heads.length < 2) continue;
    table.classList.add('cards');
    for (const body of table.tBodies)
      for (const tr of body.rows)
        [...tr.cells].forEach((cell, i) => {
          if (cell.tagName === 'TD' && !cell.dataset.label && heads[i]) cell.dataset.label = heads[i];
        });
  }
}
