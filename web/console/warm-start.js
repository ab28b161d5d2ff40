// @ts-check
// The warm start panel (analysts): the population priors the study's warm-started rounds start
// from, and how far each participant's feature moved away from its prior, so that a researcher
// sees whether the crowd or the participant's own answers decided it. It imports nothing of
// researcher.js (which draws the page when imported), so node's unit tests import it.

import { h } from '../page.js';
import { fmtTime } from '../format.js';
import { scrollBox, table } from './shell.js';
/** @import { WarmStartView } from '../types.js' */

/**
 * A prior as the panel shows it.
 * @typedef {object} PriorRow
 * @property {string} round
 * @property {string} kind
 * @property {string} version the version's first 12 hex digits
 * @property {string} full_version
 * @property {number} pooled how many participants' answers it pools
 * @property {string} participants their numbers, comma-separated
 * @property {number} answers
 * @property {string} created
 */

/**
 * A warm-started model as the panel shows it.
 * @typedef {object} ModelRow
 * @property {number} participant
 * @property {string} round
 * @property {number} answers
 * @property {string} prior the prior's version, its first 12 hex digits
 * @property {string} full_prior
 * @property {string} moved to 3 decimals, or "prior erased"
 */

export const NO_WARM_START = 'No round of this study starts from the crowd yet.';

/** Twelve hex digits tell a study's few priors apart and fit a table cell; the full version is
 *  the cell's title. @param {string} version */
export const shortVersion = (version) => version.slice(0, 12);

/**
 * What the panel shows of `GET .../warm-start`, in the server's order (priors newest first).
 * @param {WarmStartView} view
 * @returns {{ priors: PriorRow[], models: ModelRow[] }}
 */
export function warmStartRows(view) {
  return {
    priors: view.priors.map((p) => ({
      round: p.round, kind: p.kind, version: shortVersion(p.version), full_version: p.version,
      pooled: p.participants.length, participants: p.participants.join(', '), answers: p.answers, created: fmtTime(p.created_ms),
    })),
    models: view.models.map((m) => ({
      participant: m.participant, round: m.round, answers: m.n_answers, prior: shortVersion(m.prior), full_prior: m.prior,
      // an erasure deletes the priors that pooled the erased participant's answers: the models
      // trained from one keep its version, with nothing left to measure against
      moved: m.moved == null ? 'prior erased' : m.moved.toFixed(3),
    })),
  };
}

/**
 * A table in a scroll box that holds no button, so the box itself is the keyboard's tab stop.
 * @param {string} id
 * @param {string} caption
 * @param {[string, string?][]} head the columns' titles, and classes
 * @param {HTMLTableRowElement[]} rows
 */
const boxedTable = (id, caption, head, rows) => scrollBox('scroll', `${caption}, scrollable`, table(id, head, rows, caption));

/**
 * The panel's content: the priors and the warm-started models, or one line when there are none.
 * @param {WarmStartView} view
 */
export function warmStartPanel(view) {
  const { priors, models } = warmStartRows(view);
  if (!priors.length && !models.length) return h('p', { class: 'hint', id: 'warm-start-none' }, NO_WARM_START);
  return h('div', {},
    h('p', { class: 'hint' }, 'Moved is the mean absolute difference between the participant\'s feature and the prior\'s over the round\'s reference states (0: the prior itself).'),
    h('h3', {}, 'Priors'),
    priors.length
      ? boxedTable('warm-priors', 'Population priors, newest first',
        [['Round'], ['Kind'], ['Version'], ['Participants', 'num'], ['Pooled'], ['Answers', 'num'], ['Trained']],
        priors.map((p) => h('tr', {}, h('td', {}, p.round), h('td', {}, p.kind), h('td', { title: p.full_version }, h('code', {}, p.version)),
          h('td', { class: 'num' }, p.pooled), h('td', {}, p.participants), h('td', { class: 'num' }, p.answers), h('td', { class: 'nowrap' }, p.created))))
      : h('p', { class: 'hint' }, 'None kept: each was erased with a participant whose answers it pooled.'),
    h('h3', {}, 'Warm-started models'),
    models.length
      ? boxedTable('warm-models', 'Models trained from a prior',
        [['Participant', 'num'], ['Round'], ['Answers', 'num'], ['Prior'], ['Moved', 'num']],
        models.map((m) => h('tr', {}, h('td', { class: 'num' }, m.participant), h('td', {}, m.round), h('td', { class: 'num' }, m.answers),
          h('td', { title: m.full_prior }, h('code', {}, m.prior)), h('td', { class: m.moved === 'prior erased' ? 'num hint' : 'num' }, m.moved))))
      : h('p', { class: 'hint' }, 'No participant has been trained from a prior yet.'));
}
