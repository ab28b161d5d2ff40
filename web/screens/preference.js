// @ts-check
// The written preference, before a round's queries.

import { h } from '../page.js';
import { complete, drafts, screen, slug } from '../participant.js';
/** @import { PreferenceStep } from '../types.js' */

/** @param {PreferenceStep} step */
export function preference(step) {
  // The draft survives a reload or an error in this tab (sessionStorage: not left on the computer).
  const draftKey = `attune.draft.${slug}.${step.at ?? step.round.id}`;
  const area = h('textarea', { id: 'preference-text', rows: 6, maxlength: 5000, 'aria-describedby': 'preference-help preference-count' });
  area.value = drafts.get(draftKey) ?? '';
  const count = h('span', { id: 'preference-count', class: 'hint' });
  const go = h('button', { class: 'primary' }, 'Continue');
  const changed = () => {
    go.disabled = !area.value.trim();
    count.textContent = `${area.value.length} / 5000 characters`;
  };
  area.addEventListener('input', () => { drafts.set(draftKey, area.value); changed(); });
  changed();
  go.addEventListener('click', () => complete(go, step, { kind: 'preference', text: area.value }, () => drafts.remove(draftKey)));
  screen(`Round ${step.round.number} of ${step.round.of}: your preference`,
    h('p', { class: 'lead', id: 'preference-help' }, `In this round you teach the robot about the ${step.round.feature_name}. Before the queries, describe in a few sentences what you prefer. There are no wrong answers.`),
    h('label', { for: 'preference-text', class: 'big-label' }, step.prompt),
    area, count,
    h('div', { class: 'actions' }, go));
}
