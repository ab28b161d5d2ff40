// @ts-check
// The open participant's panel: their answers, their learned models (each opens the model view),
// their reward rounds (each context's behaviours open in the behaviour view), for owners a new
// resume code, and, for the participants table, the brief of their answer quality.

import { ApiError } from '../api.js';
import { h, messageOf } from '../page.js';
import { fmtMs, fmtTime } from '../format.js';
import { els, state } from './state.js';
import { api, guarded, may, refresh, scrollBox, studyPath, table, update } from './shell.js';
import { openModel } from './models.js';
import { openBehaviours } from './behaviours.js';
import { rewardsPanel, rewardsSettled } from './rewards.js';
/** @import { Models, NewResumeCode, ParticipantAnswers, ParticipantQuality, ParticipantRewards, Tally } from '../types.js' */

/** @param {number} number */
export async function showParticipant(number) {
  els.detailNumber = number;
  els.models_ = null;
  els.modelsKey = undefined;
  els.rewards_ = null;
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
  const slug = state.selected;
  if (number === undefined || slug === null) return;
  /** @type {[ParticipantAnswers, Models | null, ParticipantRewards | null]} */
  const [a, m, r] = await Promise.all([
    api(`${studyPath(slug)}/participants/${number}/answers`),
    modelsKey !== undefined || !els.models_ ? api(`${studyPath(slug)}/participants/${number}/models`) : null,
    !els.rewards_ || !rewardsSettled(els.rewards_) ? readRewards(slug, number) : null,
  ]);
  if (number !== els.detailNumber || slug !== state.selected) return;
  if (m) {
    els.models_ = m.models.map((x) => ({ round: x.round, n_answers: x.n_answers }));
    if (modelsKey) els.modelsKey = modelsKey;
  }
  if (r) els.rewards_ = r;
  const models = els.models_ ?? [];
  const rewards = els.rewards_;
  update(els.detail, JSON.stringify([number, a.answers, models, rewards]), () => h('div', {},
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
          : h('p', { class: 'hint' }, 'No models yet.'))),
    rewards ? rewardsPanel(rewards, (round, context) => openBehaviours(number, round, context)) : '',
    may('owner') ? resumeCodeHelp(slug, number) : ''));
}

/**
 * A participant's reward rounds: read when their panel opens and again with each refresh until
 * every comparison is made (a study without reward rounds answers none, and settles at once). A
 * server without the route (an older one) counts as none.
 * @param {string} slug @param {number} number
 * @returns {Promise<ParticipantRewards>}
 */
async function readRewards(slug, number) {
  try {
    return await api(`${studyPath(slug)}/participants/${number}/rewards`);
  } catch (e) {
    if (e instanceof ApiError && e.status === 404 && !/participant/i.test(e.message)) return { study: slug, participant: number, rounds: [] };
    throw e;
  }
}

/** The last resume code given in this tab, and to whom. @type {{ number: number, code: string } | null} */
let lastCode = null;

/** For an owner: a new resume code for a participant who lost theirs or locked it with wrong
 *  tries (their old code stops working; the reset is on the audit log).
 * @param {string} slug @param {number} number */
function resumeCodeHelp(slug, number) {
  const out = h('p', { role: 'status' });
  /** @param {string} code */
  const show = (code) => out.replaceChildren('New resume code for participant ', String(number), ': ', h('code', {}, code));
  // The panel is redrawn as answers come in: the code given stays shown for its participant.
  if (lastCode?.number === number) show(lastCode.code);
  return h('div', { class: 'resume-help' },
    h('h3', {}, 'Resume code'),
    h('p', { class: 'hint' }, 'A participant who moved to another device and lost their resume code, or locked it with wrong tries, can be given a new one. Send it to them through the recruiter; their old code stops working.'),
    h('button', { class: 'small', onclick: async (e) => {
      const btn = /** @type {HTMLButtonElement} */ (e.currentTarget);
      btn.disabled = true;
      try {
        /** @type {NewResumeCode | undefined} */
        const v = await guarded(() => api(`${studyPath(slug)}/participants/${number}/resume-code`, { method: 'POST', retries: 0 }));
        if (v) {
          lastCode = { number: v.participant, code: v.resume_code };
          show(v.resume_code);
        }
      } catch (err) {
        out.textContent = `Could not make a new code: ${messageOf(err)}`;
      } finally {
        btn.disabled = false;
      }
    } }, 'Give a new resume code'),
    out);
}

/**
 * A participant's answer quality: flagged or ok, with the reasons and the signs in brief folded
 * under it.
 * @param {ParticipantQuality} q
 */
export function qualityCell(q) {
  const share = (/** @type {Tally} */ t) => `${t.hits}/${t.of}`;
  const sum = (/** @type {(r: ParticipantQuality['rounds'][number]) => Tally} */ f) =>
    q.rounds.map(f).reduce((a, t) => ({ hits: a.hits + t.hits, of: a.of + t.of }), { hits: 0, of: 0 });
  const [rep, fit, fast] = [sum((r) => r.repeats), sum((r) => r.held_out), sum((r) => r.fast)];
  const brief = `repeats ${share(rep)} · fit ${share(fit)} · fast ${share(fast)}`;
  // One line per row, the signs and reasons one click away: a table of hundreds stays scannable.
  const legend = 'repeats agreeing · held-out answers their own model predicts · answers faster than the protocol allows';
  if (!q.flagged) {
    return h('details', { class: 'quality-detail' }, h('summary', { class: 'hint' }, 'ok'), h('div', { class: 'hint', title: legend }, brief));
  }
  return h('details', { class: 'quality-detail' }, h('summary', {}, h('span', { class: 'tag failed' }, 'flagged')),
    ...q.reasons.map((r) => h('div', { class: 'hint' }, r)), h('div', { class: 'hint', title: legend }, brief));
}
