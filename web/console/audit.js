// @ts-check
// The audit log panel (owners): who exported, made or revoked a token, changed the study or gave a
// participant a new resume code, when, and from where, newest first.

import { h } from '../page.js';
import { fmtTime } from '../format.js';
import { table } from './shell.js';
/** @import { AuditEntry } from '../types.js' */

/** @param {AuditEntry[]} entries oldest first, as the server sends them */
export function auditTable(entries) {
  if (!entries.length) return h('p', { class: 'hint' }, 'Nothing on the log yet.');
  return table('audit-log',
    [['When'], ['Who'], ['Token', 'num'], ['What'], ['Detail'], ['From']],
    [...entries].reverse().map((e) => h('tr', {},
      h('td', { class: 'nowrap' }, fmtTime(e.at_ms)), h('td', {}, e.who), h('td', { class: 'num' }, e.token_id ?? '—'),
      h('td', {}, e.action.replaceAll('_', ' ')), h('td', {}, e.detail), h('td', {}, e.address ?? 'this machine'))),
    'Audit log, newest first');
}
