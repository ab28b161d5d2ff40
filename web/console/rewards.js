// @ts-check
// The open participant's reward rounds (analysts): what each of their two learned rewards weighs
// per feature, which trajectory each chose in every inspection context, and what the participant
// said when they compared the two there (which one they were shown first, which moved as they
// wanted, the rating of each). Each context's behaviours open in the behaviour player
// (console/behaviours.js). Like warm-start.js it imports nothing of researcher.js (which draws
// the page when imported), so node's unit tests import it.

import { h } from '../page.js';
import { contextNumbers, contextWords, featureLabel, fmtNum } from '../format.js';
/** @import { ChoiceView, ContextView, ParticipantRewards, RewardRoundView, RewardVariant, RewardView } from '../types.js' */

/** The two rewards, in the order the console shows them. @type {RewardVariant[]} */
export const REWARDS = ['calibrated', 'comparison'];

/**
 * What a round's comparison is, in words.
 * @param {string} kind `base` or `models_after_N`
 */
export function comparisonLabel(kind) {
  if (kind === 'base') return 'Comparison (base features)';
  const n = /^models_after_(\d+)$/.exec(kind);
  return n ? `Comparison (models after ${n[1]} answers)` : `Comparison (${kind})`;
}

/**
 * The console's name of each reward of a round, in REWARDS order.
 * @param {Pick<RewardRoundView, 'comparison_kind'>} round
 */
export const rewardLabels = (round) => ['Calibrated reward', comparisonLabel(round.comparison_kind)];

/**
 * Which features a reward read from which model: "distance to the stove: stove after 25
 * answers; distance to the person: base feature (no model)".
 * @param {RewardView | null} r
 */
export const readsText = (r) => (r?.reads.length
  ? r.reads.map((x) => `${featureLabel(x.feature)}: ${x.n_answers == null ? 'base feature (no model)' : `${x.round} after ${x.n_answers} answers`}`).join('; ')
  : '');

/**
 * What a participant said in one context, in the console's words: which reward's behaviour was
 * Behaviour 1, which they preferred (and as which behaviour they saw it), each reward's rating.
 * @param {ChoiceView | null | undefined} c
 */
export function choiceCells(c) {
  if (!c) return { shownFirst: '—', preferred: '—', calibratedRating: '—', comparisonRating: '—' };
  const as = (/** @type {RewardVariant} */ v) => (v === c.shown_first ? 'Behaviour 1' : 'Behaviour 2');
  return {
    shownFirst: c.shown_first,
    preferred: c.preferred === 'equal' ? 'equal' : `${c.preferred} (${as(c.preferred)})`,
    calibratedRating: String(c.calibrated_rating),
    comparisonRating: String(c.comparison_rating),
  };
}

/**
 * A behaviour in a cell: "12 of 100 (return 0.84)", or a dash before the rewards are learned.
 * @param {ContextView['calibrated']} b
 */
export const behaviourCell = (b) => (b ? `${b.chosen} of ${b.of} (return ${fmtNum(b.learned_return, 2)})` : '—');

/**
 * A round's rows as the panel shows them (pure, for the unit tests).
 * @param {RewardRoundView} r
 */
export function rewardRows(r) {
  const status = [`${r.answered} of ${r.queries} reward queries answered`, r.job ? `job ${r.job}` : 'no job yet'];
  return {
    status: status.join(' · '),
    weights: r.features.map((f, i) => ({
      feature: featureLabel(f),
      calibrated: fmtNum(r.calibrated?.weights[i], 3),
      comparison: fmtNum(r.comparison?.weights[i], 3),
    })),
    contexts: r.contexts.map((c, i) => ({
      index: i,
      words: contextWords(c.context_values),
      numbers: contextNumbers(c.context_values),
      calibrated: behaviourCell(c.calibrated),
      comparison: behaviourCell(c.comparison),
      learned: !!(c.calibrated && c.comparison),
      ...choiceCells(c.choice),
    })),
  };
}

/**
 * Whether a participant's reward rounds can change no more: each of their comparisons is made.
 * Until then the panel reads them again with every refresh.
 * @param {ParticipantRewards} v
 */
export const rewardsSettled = (v) => v.rounds.every((r) => r.contexts.every((c) => c.choice));

/**
 * The weights of a round's two rewards, per feature, and which models they read.
 * @param {RewardRoundView} r
 * @param {ReturnType<typeof rewardRows>} rows
 */
function weightsTable(r, rows) {
  const [cal, comp] = rewardLabels(r);
  const read = (/** @type {string} */ label, /** @type {RewardView | null | undefined} */ w) => (w
    ? `${label} reads ${readsText(w) || 'base features only'}; learned from ${w.pairs} answers (ties left out). ` : '');
  return [
    h('table', { class: 'stat-table' },
      h('caption', {}, `Weights of the two rewards, ${r.round}`),
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Feature'), h('th', { scope: 'col', class: 'num' }, cal), h('th', { scope: 'col', class: 'num' }, comp))),
      h('tbody', {}, ...rows.weights.map((w) => h('tr', {},
        h('th', { scope: 'row' }, w.feature), h('td', { class: 'num' }, w.calibrated), h('td', { class: 'num' }, w.comparison))))),
    h('p', { class: 'hint' }, read(cal, r.calibrated), read(comp, r.comparison)),
  ];
}

/**
 * Per inspection context: the trajectory each reward chose, the participant's choice and
 * ratings, and the button that plays the two behaviours.
 * @param {RewardRoundView} r
 * @param {ReturnType<typeof rewardRows>} rows
 * @param {(round: RewardRoundView, context: number) => void} onWatch
 */
function contextsTable(r, rows, onWatch) {
  const [cal, comp] = rewardLabels(r);
  const head = ['#', 'Context', `${cal}: trajectory`, `${comp}: trajectory`, 'Shown first', 'Preferred', `Rating, ${cal}`, `Rating, ${comp}`, 'Behaviours'];
  const body = rows.contexts.map((c) => h('tr', {},
    h('td', { class: 'num' }, c.index + 1),
    h('td', {}, c.words, h('div', { class: 'hint' }, c.numbers)),
    h('td', {}, c.calibrated),
    h('td', {}, c.comparison),
    h('td', {}, c.shownFirst),
    h('td', {}, c.preferred),
    h('td', { class: 'num' }, c.calibratedRating),
    h('td', { class: 'num' }, c.comparisonRating),
    h('td', {}, c.learned
      ? h('button', { class: 'small', dataset: { focusKey: `watch-${r.round}-${c.index}` }, onclick: () => onWatch(r, c.index) }, `Watch context ${c.index + 1}`)
      : '—')));
  return h('div', { class: 'scroll-x' }, h('table', { class: 'stat-table' },
    h('caption', {}, `Behaviours and comparisons per context, ${r.round}`),
    h('thead', {}, h('tr', {}, ...head.map((t) => h('th', { scope: 'col' }, t)))),
    h('tbody', {}, ...body)));
}

/**
 * The reward rounds of the open participant; nothing for a study without any.
 * @param {ParticipantRewards} v
 * @param {(round: RewardRoundView, context: number) => void} onWatch opens a context's behaviours
 */
export function rewardsPanel(v, onWatch) {
  if (!v.rounds.length) return '';
  return h('div', { class: 'rewards' }, h('h3', {}, 'Reward rounds'), ...v.rounds.map((r) => {
    const rows = rewardRows(r);
    return h('div', { class: 'reward-round' },
      h('h4', {}, `${r.round} (${r.environment})`),
      h('p', { class: 'hint' }, rows.status, r.error ? h('span', { class: 'error-text' }, ` · last error: ${r.error}`) : ''),
      r.calibrated || r.comparison ? weightsTable(r, rows) : '',
      contextsTable(r, rows, onWatch));
  }));
}
