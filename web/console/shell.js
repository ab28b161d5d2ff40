// @ts-check
// What the console's panels build with: requests with the researcher token, the handling of a
// refused token, tables, redraws that keep the focus, and the refresh of the whole console. The
// panels import this and state.js, never researcher.js, which imports them: the two things only
// researcher.js can do (draw the sign-in form, refresh every part of the page) it hands in with
// `connect` when it starts, so that no module of the console imports one that imports it back.

import { request, ApiError } from '../api.js';
import { h, byId } from '../page.js';
import { state } from './state.js';
/**
 * @import { Role } from '../types.js'
 * @import { Child } from '../page.js'
 */

/** What researcher.js does for the panels; nothing until it connects. */
const page = {
  /** Reads the studies and the open study again and redraws them. @type {() => Promise<void>} */
  refresh: async () => {},
  /** Forgets the token and asks for one again, saying why. @type {(problem: string) => void} */
  signIn: () => {},
};

/**
 * Hands in what only researcher.js can do: its refresh and its sign-in form.
 * @param {{ refresh: () => Promise<void>, signIn: (problem: string) => void }} hooks
 */
export function connect(hooks) {
  page.refresh = hooks.refresh;
  page.signIn = hooks.signIn;
}

/** Reads the studies and the open study again and redraws the console. */
export const refresh = () => page.refresh();

const RANK = { viewer: 0, analyst: 1, owner: 2 };
/** Whether the token's role is `role` or above. @param {Role} role */
export const may = (role) => state.me !== null && RANK[state.me.role] >= RANK[role];

/** A study's path prefix, its slug escaped. @param {string} slug */
export const studyPath = (slug) => `/api/researcher/studies/${encodeURIComponent(slug)}`;

/**
 * A request with the researcher's token; retried a few times while the server does not answer
 * (the banner says so).
 * @param {string} path
 * @param {{ method?: string, retries?: number, raw?: boolean }} [opts]
 * @returns {Promise<any>} the reply's JSON (the caller names its type), or the Response when `raw`
 */
export const api = (path, opts = {}) => request(opts.method ?? 'GET', path, {
  token: state.token, retries: opts.retries ?? 3, raw: opts.raw,
  onRetry: (_, delay) => { const banner = byId('connection'); banner.hidden = false; banner.textContent = `The server is not answering; trying again in ${Math.ceil(delay / 1000)} s…`; },
  onRecovered: () => { byId('connection').hidden = true; },
});

/**
 * Runs `fn`; a refused token (401) signs out, and then the result is undefined.
 * @template T
 * @param {() => Promise<T>} fn
 * @returns {Promise<T | undefined>}
 */
export async function guarded(fn) {
  try {
    return await fn();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) { page.signIn('The token was refused; sign in again.'); return undefined; }
    throw e;
  }
}

/**
 * @param {string} id
 * @param {[string, string?][]} head the columns' titles, and classes
 * @param {HTMLTableRowElement[]} rows
 * @param {string} [caption]
 */
export function table(id, head, rows, caption) {
  return h('table', { id },
    caption ? h('caption', { class: 'visually-hidden' }, caption) : '',
    h('thead', {}, h('tr', {}, ...head.map(([t, cls]) => h('th', { scope: 'col', class: cls ?? '' }, t)))),
    h('tbody', {}, ...rows));
}

/**
 * Replaces a container's content only when it changed, keeping the focus on the same control.
 * @param {HTMLElement} container
 * @param {string} key what the content is drawn from
 * @param {() => Node} build
 */
export function update(container, key, build) {
  if (container.dataset.key === key) return;
  container.dataset.key = key;
  const focusKey = /** @type {HTMLElement | null | undefined} */ (document.activeElement?.closest?.('[data-focus-key]'))?.dataset.focusKey;
  container.replaceChildren(build());
  if (focusKey) /** @type {HTMLElement | null} */ (container.querySelector(`[data-focus-key="${CSS.escape(focusKey)}"]`))?.focus();
}

/** A box that scrolls when its table is long and that holds no button: focusable (tab stop), so
 *  that a keyboard user can scroll it with the arrow keys, and named by `label`, so that the focus
 *  says what it is. (The studies and participants boxes need neither: each row has a button.)
 * @param {string} cls @param {string} label @param {...Child} children */
export const scrollBox = (cls, label, ...children) => h('div', { class: cls, tabindex: '0', role: 'region', 'aria-label': label }, ...children);
