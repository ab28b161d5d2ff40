// @ts-check
// The open participant's panel: their answers, their learned models (each opens the model view)
// and, for the participants table, the brief of their answer quality.

import { h } from '../page.js';
import { fmtMs, fmtTime } from '../format.js';
import { api, els, guarded, refresh, scrollBox, selected, studyPath, table, update } from '../researcher.js';
import { openModel } from './models.js';
/** @import { ParticipantAnswers, ParticipantQuality, Tally } from '../types.js' */

/** @param {number} number */
export async function showParticipant(number) {
  els.detailNumber = number;
  els.models_ = null;
  els.modelsKey = undefined;
  els.detail.hidden = false;
  els.detail.dataset.key = '';
  els.detail.replaceChildren(h('h2', { id: 'detail-title', tabindex: '-1' }, `Participant ${number}`), h('p', { class: 'hint' }, 'Loading…'));
  els.participants.dataset.key = '';
  await guarded(() => refreshParticipant(null)).catch((e) => els.detail.append(h('p', { class: 'error-text' }, e.message)));
  els.detail.querySelector('h2')?.focus();
  refresh();
}

/** Redraws the open participant's answers; `modelsKey` (not undefined) re-reads their models
 *  too. A reply for a participant (or study) no longer shown is dropped.
 * @param {string | null | undefined} modelsKey */
export async function refreshParticipant(modelsKey) {
  const number = els.detailNumber;
  const slug = selected;
  if (number === undefined || slug === null) return;
  /** @type {[ParticipantAnswers, { models: { round: string, n_answers: number }[] } | null]} */
  const [a, m] = await Promise.all([
    api(`${studyPath(slug)}/participants/${number}/answers`),
    modelsKey !== undefined || !els.models_ ? api(`${studyPath(slug)}/participants/${number}/models`) : null,
  ]);
  if (number !== els.detailNumber || slug !== selected) return;
  if (m) {
    els.models_ = m.models.map((x) => ({ round: x.round, n_answers: x.n_answers }));
    if (modelsKey) els.modelsKey = modelsKey;
  }
  const models = els.models_ ?? [];
  update(els.detail, JSON.stringify([number, a.answers, models]), () => h('div', {},
    h('h2', { id: 'detail-title', tabindex: '-1' }, `Participant ${number}${a.external_id ? ` (${a.external_id})` : ''}`),
    h('div', { class: 'columns' },
      h('div', {}, h('h3', {}, `Answers (${a.answers.length})`),
        scrollBox('scroll', `Answers of participant ${number}, scrollable`, table('answers',
          [['Round'], ['Query', 'num'], ['Answer'], ['Browser ms', 'num'], ['Server ms', 'num'], ['Answered at']],
          a.answers.map((x) => h('tr', {}, h('td', {}, x.round), h('td', { class: 'num' }, x.query_index), h('td', {}, x.answer),
            h('td', { class: 'num' }, fmtMs(x.client_ms)), h('td', { class: 'num' }, fmtMs(x.server_ms)),
            h('td', { class: 'nowrap' }, fmtTime(x.answered_ms)))), 'Answers'))),
      h('div', {}, h('h3', {}, 'Learned models'),
        models.length ? h('ul', {}, ...models.map((x) => h('li', {},
          h('button', { class: 'small', dataset: { focusKey: `m-${x.round}-${x.n_answers}` }, onclick: () => openModel(number, x.round, x.n_answers) }, `View model: ${x.round}, ${x.n_answers} answers`))))
          : h('p', { class: 'hint' }, 'No models yet.')))));
}

/**
 * A participant's answer quality: flagged with its reasons, or the signs in brief.
 * @param {ParticipantQuality} q
 */
export function qualityCell(q) {
  const share = (/** @type {Tally} */ t) => `${t.hits}/${t.of}`;
  const sum = (/** @type {(r: ParticipantQuality['rounds'][number]) => Tally} */ f) =>
    q.rounds.map(f).reduce((a, t) => ({ hits: a.hits + t.hits, of: a.of + t.of }), { hits: 0, of: 0 });
  const [rep, fit, fast] = [sum((r) => r.repeats), sum((r) => r.held_out), sum((r) => r.fast)];
  const brief = `repeats ${share(rep)} · fit ${share(fit)} · fast ${share(fast)}`;
  if (!q.flagged) return h('span', { class: 'hint', title: 'repeats agreeing · held-out answers their own model predicts · answers faster than the protocol allows' }, brief);
  return h('div', {}, h('span', { class: 'tag failed' }, 'flagged'), ...q.reasons.map((r) => h('div', { class: 'hint' }, r)));
}
