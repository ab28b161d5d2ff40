// @ts-check
// The consent page: the study's information, and a start button that waits for the agreement.

import { h } from '../page.js';
import { api, complete, guard, render, screen, studyTitle } from '../participant.js';
/** @import { CompletionAck, ConsentStep } from '../types.js' */

/** @param {ConsentStep} step */
export function consent(step) {
  studyTitle.textContent = step.title;
  const box = h('input', { type: 'checkbox', id: 'agree' });
  const go = h('button', { class: 'primary', disabled: true }, 'Start the study');
  box.addEventListener('change', () => { go.disabled = !box.checked; });
  go.addEventListener('click', () => complete(go, step, { kind: 'consent' }));
  // Declining ends the study here: the server keeps nothing but that they declined.
  const no = h('button', { id: 'decline' }, 'I do not agree');
  no.addEventListener('click', () => guard(async () => {
    no.disabled = true;
    /** @type {CompletionAck} */
    const r = await api('POST', '/api/session/decline');
    render(r.step);
  }));
  screen(step.title,
    h('p', { class: 'lead' }, 'Welcome, and thank you for taking part. You will teach a robot arm what you prefer by comparing pairs of robot positions.'),
    h('div', { class: 'card', 'aria-label': 'Consent information', role: 'region' }, h('h2', {}, 'Before you start'), h('p', {}, step.text)),
    h('p', { class: 'check' }, box, h('label', { for: 'agree' }, 'I have read the information above and agree to take part.')),
    h('div', { class: 'actions' }, go, no));
}
