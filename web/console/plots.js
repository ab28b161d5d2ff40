// @ts-check
// The study's plots: SVGs fetched with the token and shown from blobs (an <img> cannot send a
// bearer header), reloaded with the analysis.

import { h, messageOf } from '../page.js';
import { ApiError } from '../api.js';
import { els, state } from './state.js';
import { api, studyPath } from './shell.js';
import { loadAnalysis } from './analysis.js';

/** @type {[string, string][]} */
const PLOTS = [
  ['response-times', 'Response times'],
  ['likert', 'Likert ratings by model'],
  ['ranking', 'Rankings by model'],
  ['figure-6', 'Figure 6: composite score and rank by query count'],
];
/** @type {string[]} */
let plotUrls = [];

export function revokePlots() {
  for (const u of plotUrls) URL.revokeObjectURL(u);
  plotUrls = [];
}

/** @param {string} slug */
export async function loadPlots(slug) {
  revokePlots();
  loadAnalysis(slug);
  els.plots.replaceChildren(...PLOTS.map(([name, title]) => {
    const fig = h('figure', { id: `plot-${name}` }, h('figcaption', {}, h('h3', {}, title)), h('p', { class: 'hint' }, 'Loading…'));
    (async () => {
      try {
        const res = await api(`${studyPath(slug)}/plots/${name}.svg`, { raw: true, retries: 1 });
        const blob = await res.blob();
        if (slug !== state.selected || !fig.isConnected) return; // reloaded or another study meanwhile
        const url = URL.createObjectURL(new Blob([blob], { type: 'image/svg+xml' }));
        plotUrls.push(url);
        const img = h('img', { src: url, alt: `${title} of study ${slug}` });
        fig.replaceChildren(h('figcaption', {}, h('h3', {}, title)), img);
      } catch (e) {
        const msg = e instanceof ApiError && e.status === 404
          ? 'Not available: this server has no such plot yet (it answered 404).' : `Could not load the plot: ${messageOf(e)}`;
        if (fig.isConnected) fig.replaceChildren(h('figcaption', {}, h('h3', {}, title)), h('p', { class: 'hint' }, msg));
      }
    })();
    return fig;
  }), h('p', {}, h('button', { class: 'small', onclick: () => loadPlots(slug) }, 'Reload plots and analysis')));
}
