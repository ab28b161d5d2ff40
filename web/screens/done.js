// @ts-check
// The end of a participant's part, however it ended (completed, declined, timed out, withdrawn,
// turned away before joining): what happened, the code to take back to the recruiting platform,
// and the way back there, followed on its own after a few seconds when the protocol says so.

import { h } from '../page.js';
import { dropView, endSession, nextParticipant, screen, whenLeaving } from '../participant.js';
/** @import { DoneStep, EndPage, Outcome } from '../types.js' */

/** @type {Record<Outcome, string>} */
const TITLES = {
  completed: 'Thank you!',
  declined: 'You have chosen not to take part',
  screened_out: 'This study cannot include you',
  timed_out: 'The time for this study is up',
  failed_checks: 'The study has ended',
  withdrawn: 'You have withdrawn from the study',
};

/** @param {DoneStep} step */
export function done(step) {
  dropView();
  endSession();
  endPage(step, { after: [nextOnThisComputer()] });
}

/** For a study run in the lab: the researcher starts the next participant here in one step. */
function nextOnThisComputer() {
  const input = h('input', { id: 'next-id', name: 'next-id', autocomplete: 'off', maxlength: 200 });
  return h('details', { class: 'next-participant' },
    h('summary', {}, 'For the researcher: the next participant on this computer'),
    h('form', { class: 'inline-form', onsubmit: (/** @type {Event} */ e) => { e.preventDefault(); nextParticipant(input.value.trim()); } },
      h('label', { for: 'next-id' }, 'Their id (optional, e.g. P07)'), input,
      h('button', { class: 'primary', type: 'submit', id: 'next-participant' }, 'Start the next participant')));
}

/**
 * Draws an end page. `keepHere` leaves out the automatic redirect (a participant on the wrong
 * device may want to copy the link first).
 * @param {EndPage} page
 * @param {{ title?: string, before?: HTMLElement[], after?: HTMLElement[], keepHere?: boolean }} [options]
 */
export function endPage(page, options = {}) {
  document.body.dataset.outcome = page.outcome;
  const parts = [...(options.before ?? [h('p', { class: 'lead' }, page.message)])];
  if (page.completion_code) parts.push(codeCard(page.completion_code));
  if (page.redirect) parts.push(...backToRecruiter(page.redirect, options.keepHere ? 0 : page.auto_redirect_seconds));
  else if (page.completion_code) parts.push(h('p', {}, 'Enter this code where the study asks for it (for example on Prolific). You can close this page now.'));
  else parts.push(h('p', {}, 'You can close this page now.'));
  parts.push(...(options.after ?? []));
  const { heading } = screen(options.title ?? TITLES[page.outcome], ...parts);
  heading.focus();
}

/** @param {string} completionCode */
function codeCard(completionCode) {
  const code = h('output', { class: 'completion-code', id: 'completion-code', 'aria-label': 'Completion code' }, completionCode);
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { class: 'primary' }, 'Copy code');
  copy.addEventListener('click', async () => {
    try {
      await navigator.clipboard.writeText(completionCode);
      copied.textContent = 'Copied to the clipboard.';
    } catch {
      const range = document.createRange();
      range.selectNodeContents(code);
      getSelection()?.removeAllRanges();
      getSelection()?.addRange(range);
      copied.textContent = 'Selected: press Ctrl+C (or ⌘C) to copy.';
    }
  });
  return h('div', { class: 'card code-card' }, h('h2', {}, 'Your completion code'), code, h('div', { class: 'actions' }, copy, copied));
}

/**
 * The link back to the recruiter and, with `seconds`, a countdown that follows it, which the
 * participant can stop (no one is moved on before they can read the page).
 * @param {string} redirect
 * @param {number} seconds
 */
function backToRecruiter(redirect, seconds) {
  let host = 'the study site';
  try { host = new URL(redirect).host; } catch { /* the server checked it; keep the words */ }
  const go = h('a', { class: 'button primary', id: 'back-to-recruiter', href: redirect }, `Continue to ${host}`);
  if (!seconds) return [h('div', { class: 'actions' }, go)];
  let left = seconds;
  const note = h('p', { class: 'hint', id: 'redirect-note', 'aria-live': 'polite' }, `Taking you there in ${left} s.`);
  const stay = h('button', { type: 'button', id: 'stay-here' }, 'Stay on this page');
  const timer = setInterval(() => {
    left -= 1;
    if (left > 0) { note.textContent = `Taking you there in ${left} s.`; return; }
    clearInterval(timer);
    note.textContent = `Taking you to ${host}…`;
    location.assign(redirect);
  }, 1000);
  stay.addEventListener('click', () => {
    clearInterval(timer);
    note.textContent = 'You stay here. Use the button when you are ready.';
    stay.remove();
  });
  whenLeaving(() => clearInterval(timer));
  return [h('div', { class: 'actions' }, go, stay), note];
}
