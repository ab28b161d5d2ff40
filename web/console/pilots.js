// @ts-check
// Pilot sessions (owners): a researcher tries the study as a participant would, marked `pilot`
// and left out of every count, the analysis and the exports; and erases every pilot in one action.

import { h } from '../page.js';
import { api, studyPath } from './shell.js';
/** @import { ErasedPilots, PilotSession } from '../types.js' */

/** @param {string} slug */
export function pilotsPanel(slug) {
  const said = h('p', { class: 'hint', 'aria-live': 'polite', id: 'pilot-said' });
  const open = h('button', { id: 'open-pilot' }, 'Open a pilot session');
  open.addEventListener('click', async () => {
    open.disabled = true;
    try {
      /** @type {PilotSession} */
      const pilot = await api(`${studyPath(slug)}/pilots`, { method: 'POST', retries: 0 });
      const link = h('a', { href: pilot.url, target: '_blank', rel: 'noopener', id: 'pilot-link' }, `pilot ${pilot.participant}`);
      said.replaceChildren('Opened ', link, ' in a new tab: it walks the real study and counts towards nothing.');
      window.open(pilot.url, '_blank', 'noopener');
    } catch (e) {
      said.textContent = `No pilot session was opened: ${e instanceof Error ? e.message : String(e)}`;
    } finally {
      open.disabled = false;
    }
  });
  const erase = h('button', { id: 'erase-pilots' }, 'Erase every pilot session');
  erase.addEventListener('click', async () => {
    if (!window.confirm('Erase every pilot session of this study? Their answers, steps and models are deleted.')) return;
    erase.disabled = true;
    try {
      /** @type {ErasedPilots} */
      const r = await api(`${studyPath(slug)}/pilots`, { method: 'DELETE', retries: 0 });
      said.textContent = `${r.erased} pilot session${r.erased === 1 ? '' : 's'} erased.`;
    } catch (e) {
      said.textContent = `Nothing was erased: ${e instanceof Error ? e.message : String(e)}`;
    } finally {
      erase.disabled = false;
    }
  });
  return h('section', { class: 'panel', id: 'pilots', 'aria-labelledby': 'pilots-title' },
    h('h2', { id: 'pilots-title' }, 'Pilot sessions'),
    h('p', { class: 'hint' }, 'Try the study as a participant: a pilot takes no condition number or place, and is left out of the balance, the analysis, the plots and the exports (unless an export includes pilots).'),
    h('div', { class: 'actions' }, open, erase), said);
}
