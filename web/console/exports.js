// @ts-check
// The exports panel: every table as CSV or JSON lines and the whole bundle, fetched with the
// token and saved as downloads. Each export is written to the study's audit log.

import { h, messageOf } from '../page.js';
import { state } from './state.js';
import { api, guarded, studyPath } from './shell.js';

const TABLES = ['participants', 'answers', 'steps', 'jobs', 'models', 'pairs', 'quality', 'choices'];

/** @param {string} slug @param {boolean} owner the audit log is an owner's to export */
export function exportsPanel(slug, owner) {
  const status = h('p', { class: 'hint', 'aria-live': 'polite' });
  /** @param {string} file */
  const button = (file) => h('button', { class: 'small', onclick: (e) => download(slug, file, /** @type {HTMLButtonElement} */ (e.currentTarget), status) }, file);
  return h('section', { class: 'panel', 'aria-labelledby': 'exports-title' },
    h('h2', { id: 'exports-title' }, 'Exports'),
    h('p', {}, 'Every participant of the study. The bundle holds every table, the protocol and a manifest with a data dictionary. Each export is written to the audit log.'),
    state.me?.external_ids === 'pseudonymised' ? h('p', { class: 'hint' }, 'Your token exports external ids as pseudonyms: the same in every table and every export of this study.') : '',
    h('div', { class: 'exports' }, button('bundle.zip'), ...[...TABLES, ...(owner ? ['audit'] : [])].flatMap((t) => [button(`${t}.csv`), button(`${t}.jsonl`)])),
    status);
}

/**
 * Fetches an export with the token and saves it as a download.
 * @param {string} slug
 * @param {string} file
 * @param {HTMLButtonElement} btn
 * @param {HTMLElement} status
 */
async function download(slug, file, btn, status) {
  btn.disabled = true;
  status.textContent = `Preparing ${file}…`;
  try {
    /** @type {Response | undefined} */
    const res = await guarded(() => api(`${studyPath(slug)}/export/${file}`, { raw: true }));
    if (!res) return;
    const blob = await res.blob();
    const url = URL.createObjectURL(blob);
    const a = h('a', { href: url, download: `${slug}-${file}`, hidden: true });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
    status.textContent = `Downloaded ${slug}-${file} (${(blob.size / 1024).toFixed(1)} KB).`;
  } catch (e) {
    status.textContent = `Could not export ${file}: ${messageOf(e)}`;
  } finally {
    btn.disabled = false;
  }
}
