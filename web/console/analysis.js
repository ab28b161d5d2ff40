// @ts-check
// The analysis panel: SUS, raw NASA-TLX, Likert items by model with repeated-measures ANOVA,
// mean ranks, the paper's feature x query count test and each reward round's choices, with or
// without flagged participants.

import { h, messageOf } from '../page.js';
import { ApiError } from '../api.js';
import { anovaText, fmtMeanSd, modelLabel } from '../format.js';
import { els, state } from './state.js';
import { api, guarded, scrollBox, studyPath } from './shell.js';
/**
 * @import { Analysis, RewardRoundAnalysis, RoundAnalysis, RmAnova } from '../types.js'
 * @import { Child } from '../page.js'
 */

/**
 * A table with a visible caption, column headers and row headers (the first cell of a row); a
 * cell given as `[content, class]` has that class.
 * @param {string} id
 * @param {string} caption
 * @param {[string, string?][]} head
 * @param {[Child, ...(Child | [Child, string])[]][]} rows
 */
function statTable(id, caption, head, rows) {
  return h('table', { id, class: 'stat-table' },
    h('caption', {}, caption),
    h('thead', {}, h('tr', {}, ...head.map(([t, cls]) => h('th', { scope: 'col', class: cls ?? '' }, t)))),
    h('tbody', {}, ...rows.map(([header, ...cells]) => h('tr', {}, h('th', { scope: 'row' }, header),
      ...cells.map((c) => (Array.isArray(c) ? h('td', { class: c[1] }, c[0]) : h('td', {}, c)))))));
}

/** @param {RmAnova | null | undefined} a */
function anovaCell(a) {
  const text = anovaText(a);
  if (!a || text === null) return h('td', { class: 'hint nowrap' }, 'not enough data');
  return h('td', { class: 'nowrap', title: `${a.subjects} participants who rated all ${a.conditions} models` }, text);
}

/** @param {RoundAnalysis} r @param {number} i */
function analysisRound(r, i) {
  const key = `r${i}`;
  const scores = statTable(`analysis-${key}-questionnaires`, `Round ${r.round}: questionnaires`,
    [['Scale'], ['n', 'num'], ['Mean ± SD', 'num']],
    [['SUS (0–100)', [r.sus.summary.n, 'num'], [fmtMeanSd(r.sus.summary, 1), 'num']],
      ['NASA-TLX raw (0–100)', [r.nasa_tlx_raw.summary.n, 'num'], [fmtMeanSd(r.nasa_tlx_raw.summary, 1), 'num']],
      // the paper reports NASA-TLX per subscale (0-20)
      ...Object.entries(r.nasa_tlx_subscales ?? {}).map(([name, s]) => /** @type {[string, [number, string], [string, string]]} */ (
        [`NASA-TLX ${name.toLowerCase()} (0–20)`, [s.n, 'num'], [fmtMeanSd(s, 1), 'num']]))]);
  const likert = h('table', { id: `analysis-${key}-likert`, class: 'stat-table' },
    h('caption', {}, `Round ${r.round}: Likert items (1–7) by model, mean ± SD (n), and a repeated-measures ANOVA across the models`),
    h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Item'),
      ...r.models.map((m) => h('th', { scope: 'col', class: 'num', dataset: { model: m } }, modelLabel(m))),
      h('th', { scope: 'col' }, 'ANOVA'))),
    h('tbody', {}, ...r.likert.map((it) => h('tr', { dataset: { item: it.item } },
      h('th', { scope: 'row' }, h('span', { class: 'item-id' }, it.item), ' ', h('span', { class: 'item-text' }, String(it.text).replace(/^S\d+:\s*/, ''))),
      ...r.models.map((m) => {
        const s = it.by_model?.[m];
        return h('td', { class: 'num nowrap', dataset: { model: m, n: String(s?.n ?? 0) } }, s?.n ? `${fmtMeanSd(s)} (${s.n})` : '— (0)');
      }),
      anovaCell(it.anova)))));
  const ranking = statTable(`analysis-${key}-ranking`, `Round ${r.round}: mean rank (1 = best) and composite Likert score (1–7, S2 reversed) by model`,
    [['Model'], ['n', 'num'], ['Mean rank ± SD', 'num'], ['Composite ± SD', 'num']],
    r.models.map((m) => [modelLabel(m), [r.ranking?.[m]?.n ?? 0, 'num'], [fmtMeanSd(r.ranking?.[m]), 'num'], [fmtMeanSd(r.composite?.[m]), 'num']]));
  /** @type {NodeListOf<HTMLElement>} */ (ranking.querySelectorAll('tbody tr')).forEach((tr, j) => { tr.dataset.model = r.models[j]; });
  return h('div', { class: 'analysis-round', dataset: { round: r.round } },
    h('h3', {}, `Round ${r.round}`),
    h('div', { class: 'analysis-pair' }, scores, ranking),
    scrollBox('scroll-x', `Round ${r.round}: Likert ratings by model, scrollable sideways`, likert));
}

/**
 * The paper's test: feature x query count on the composite score, and the post-hoc tests.
 * @param {Analysis} a
 */
function twoWay(a) {
  const p = (/** @type {number} */ x) => (x < 0.001 ? '< 0.001' : x.toFixed(3));
  if (!a.two_way_anova) {
    return h('p', { class: 'hint', id: 'analysis-two-way' }, 'Feature × query count (composite score): not enough data yet (every model of every experimental round rated by two or more participants).');
  }
  const effects = statTable('analysis-two-way', `Feature × query count on the composite score (${a.two_way_anova.subjects} participants)`,
    [['Effect'], ['F', 'num'], ['p', 'num'], ['p (Greenhouse-Geisser)', 'num'], ['partial η²', 'num'], ['generalised η²', 'num'], ['Mauchly p', 'num']],
    a.two_way_anova.effects.map((e) => [e.effect, [`F(${e.df1}, ${e.df2}) = ${e.f.toFixed(2)}`, 'num'], [p(e.p), 'num'], [p(e.p_gg), 'num'],
      [e.partial_eta_squared.toFixed(3), 'num'], [e.generalized_eta_squared.toFixed(3), 'num'], [e.mauchly ? p(e.mauchly.p) : '—', 'num']]));
  const post = statTable('analysis-posthoc', 'Query counts compared (paired t-tests, Bonferroni-corrected)',
    [['Pair'], ['t', 'num'], ['p (Bonferroni)', 'num']],
    a.posthoc.map((x) => [`${modelLabel(x.a)} – ${modelLabel(x.b)}`, [x.t.toFixed(2), 'num'], [p(x.p_bonferroni), 'num']]));
  const fr = a.ranking_friedman;
  const tlx = a.nasa_tlx_mean;
  const summary = h('ul', { class: 'hint', id: 'analysis-summaries' },
    fr ? h('li', {}, `Ranks over the experimental rounds (Friedman): χ²(${fr.df}) = ${fr.chi2.toFixed(2)}, p ${p(fr.p).startsWith('<') ? p(fr.p) : `= ${p(fr.p)}`}`) : '',
    tlx.raw.n ? h('li', {}, `NASA-TLX averaged over the rounds: ${fmtMeanSd(tlx.raw)} (n = ${tlx.raw.n})`) : '',
    ...a.time_per_round.filter((t) => t.n).map((t) => h('li', {}, `Round ${t.round}: ${(t.mean_minutes ?? 0).toFixed(1)} ± ${(t.sd_minutes ?? 0).toFixed(1)} minutes over its queries (n = ${t.n})`)));
  return h('div', {}, h('div', { class: 'analysis-pair' }, effects, post), summary);
}

/** @type {boolean} */
/**
 * A reward round's choices: per context, who chose the calibrated reward's behaviour, the
 * comparison's or neither, with the sign test; then over participants.
 * @param {RewardRoundAnalysis} r @param {number} i
 */
function rewardRound(r, i) {
  const p = (/** @type {number} */ v) => v.toFixed(4);
  /** @type {[Child, ...(Child | [Child, string])[]][]} */
  const rows = r.contexts.map((c, k) => [`context ${k + 1} (${c.context.map((v) => v.toFixed(2)).join(', ')})`,
    String(c.compared), String(c.calibrated), String(c.comparison), String(c.equal), p(c.sign_test_p),
    fmtMeanSd(c.calibrated_rating), fmtMeanSd(c.comparison_rating)]);
  const o = r.overall;
  rows.push(['participants (more contexts)', String(o.participants), String(o.more_calibrated), String(o.more_comparison), String(o.even), p(o.sign_test_p), '', '']);
  return statTable(`analysis-reward-${i}`,
    `Reward round ${r.round}: which behaviour participants chose, calibrated against ${r.comparison === 'base' ? 'base features' : r.comparison.replaceAll('_', ' ')} (exact two-sided sign test, ties left out)`,
    [['where'], ['compared'], ['calibrated'], ['comparison'], ['equal'], ['sign test p'], ['rating, calibrated'], ['rating, comparison']],
    rows);
}

let withoutFlagged = false;

/** @param {string} slug */
export async function loadAnalysis(slug) {
  els.analysis.setAttribute('aria-busy', 'true');
  if (!els.analysis.childElementCount) els.analysis.replaceChildren(h('p', { class: 'hint' }, 'Loading…'));
  try {
    const query = withoutFlagged ? '?without_flagged=true' : '';
    /** @type {Analysis | undefined} */
    const a = await guarded(() => api(`${studyPath(slug)}/analysis${query}`, { retries: 1 }));
    if (!a || slug !== state.selected || !els.analysis.isConnected) return;
    const toggle = h('label', { class: 'hint' },
      h('input', { type: 'checkbox', id: 'analysis-without-flagged', checked: withoutFlagged, onchange: (/** @type {Event} */ e) => {
        withoutFlagged = /** @type {HTMLInputElement} */ (e.target).checked;
        loadAnalysis(slug);
      } }),
      ` leave out the ${a.flagged.length} participant${a.flagged.length === 1 ? '' : 's'} whose answers are flagged`);
    els.analysis.replaceChildren(
      h('p', { class: 'hint' }, `${a.participants} participant${a.participants === 1 ? '' : 's'}${a.left_out.length ? ` (${a.left_out.length} flagged left out)` : ''}; only completed questionnaires, ratings and rankings count.`),
      toggle,
      ...a.rounds.map(analysisRound),
      twoWay(a),
      ...(a.reward_rounds ?? []).map(rewardRound),
      h('p', { class: 'hint', id: 'analysis-notes' }, h('b', {}, 'Notes: '), a.notes ?? ''));
  } catch (e) {
    if (slug !== state.selected || !els.analysis.isConnected) return;
    const msg = e instanceof ApiError && e.status === 404
      ? 'Not available: this server has no analysis yet (it answered 404).' : `Could not load the analysis: ${messageOf(e)}`;
    els.analysis.replaceChildren(h('p', { class: 'hint' }, msg));
  } finally {
    els.analysis.setAttribute('aria-busy', 'false');
  }
}
