// @ts-check
// What both pages (the participant app and the researcher console) build their screens with:
// elements, web storage that may be blocked, the live region screen readers hear, the camera
// presets of a streamed view and the words of an error. Nothing here touches the page when
// imported, so node's unit tests import it.

/** @import { CameraPreset } from './types.js' */

/** @typedef {Node | string | number | boolean | null | undefined} Child null, undefined and false are left out */
/** @typedef {{ [E in keyof HTMLElementEventMap as `on${E}`]?: (event: HTMLElementEventMap[E]) => unknown }} Listeners */
/** @typedef {Listeners & { [attribute: string]: unknown }} Attrs */

/**
 * Creates an element: `h('button', {class: 'x', onclick}, 'text', child)`. `class` sets the
 * class name, `dataset` the data attributes, `on…` a listener; any other attribute given as
 * other than a string sets the element's property of that name where it has one (`disabled:
 * true`, `value: 3`); the rest are attributes. Null, undefined and false leave one out.
 * @template {keyof HTMLElementTagNameMap} K
 * @param {K} tag
 * @param {Attrs | null} [attrs]
 * @param {...(Child | Child[])} children
 * @returns {HTMLElementTagNameMap[K]}
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs ?? {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith('on') && typeof v === 'function') el.addEventListener(k.slice(2), /** @type {EventListener} */ (v));
    else if (k === 'class') el.className = /** @type {string} */ (v);
    else if (k === 'dataset') Object.assign(el.dataset, v);
    else if (k in el && typeof v !== 'string') /** @type {Record<string, unknown>} */ (/** @type {unknown} */ (el))[k] = v;
    else el.setAttribute(k, v === true ? '' : String(v));
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/**
 * An element the page's HTML has.
 * @param {string} id
 * @returns {HTMLElement}
 */
export function byId(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`this page has no #${id}`);
  return el;
}

/**
 * Web storage that may be blocked (private modes and strict cookie settings throw on access):
 * falls back to memory for this page's lifetime, so the page still works, only without
 * remembering anything after a reload.
 * @param {'localStorage' | 'sessionStorage'} kind
 */
export function storage(kind) {
  /** @type {Map<string, string>} */
  const memory = new Map();
  const area = () => { try { return window[kind]; } catch { return null; } };
  return {
    /** @param {string} key @returns {string | null} */
    get(key) { try { const v = area()?.getItem(key); if (v !== null && v !== undefined) return v; } catch { /* blocked */ } return memory.get(key) ?? null; },
    /** @param {string} key @param {string} value */
    set(key, value) { memory.set(key, value); try { area()?.setItem(key, value); } catch { /* blocked or full */ } },
    /** @param {string} key */
    remove(key) { memory.delete(key); try { area()?.removeItem(key); } catch { /* blocked */ } },
  };
}

/**
 * A function that says a message through `region` (a live region).
 * @param {HTMLElement} region
 * @returns {(text: string) => void}
 */
export function announcer(region) {
  return (text) => {
    // Clearing first makes screen readers repeat a message that is the same as the last one.
    region.textContent = '';
    setTimeout(() => { region.textContent = text; }, 30);
  };
}

/** The camera presets of the stream, as its buttons name them. @type {CameraPreset[]} */
export const CAMERA_PRESETS = ['front', 'side', 'top'];

/**
 * The Front / Side / Top toolbar of a streamed view.
 * @param {(preset: CameraPreset) => void} onPreset
 * @param {{ label: string, className: string }} group the toolbar's accessible name and classes
 */
export function cameraPresets(onPreset, { label, className }) {
  return h('div', { class: className, role: 'group', 'aria-label': label },
    h('span', { class: 'toolbar-label' }, 'Camera'),
    ...CAMERA_PRESETS.map((p) => h('button', { class: 'small', onclick: () => onPreset(p) }, p[0].toUpperCase() + p.slice(1))));
}

/**
 * What an error says: its message, else the thrown value itself.
 * @param {unknown} e
 * @returns {string}
 */
export const messageOf = (e) => String(/** @type {{ message?: unknown } | null | undefined} */ (e)?.message ?? e);
