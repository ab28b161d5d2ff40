// @ts-check
// The end of the study: the completion code to copy to the recruiting platform.

import { h } from '../page.js';
import { dropView, screen } from '../participant.js';
/** @import { DoneStep } from '../types.js' */

/** @param {DoneStep} step */
export function done(step) {
  dropView();
  const code = h('output', { class: 'completion-code', id: 'completion-code', 'aria-label': 'Completion code' }, step.completion_code);
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { class: 'primary' }, 'Copy code');
  copy.addEventListener('click', async () => {
    try {
      await navigator.clipboard.writeText(step.completion_code);
      copied.textContent = 'Copied to the clipboard.';
    } catch {
      const range = document.createRange();
      range.selectNodeContents(code);
      getSelection()?.removeAllRanges();
      getSelection()?.addRange(range);
      copied.textContent = 'Selected: press Ctrl+C (or ⌘C) to copy.';
    }
  });
  screen('Thank you!',
    h('p', { class: 'lead' }, step.message),
    h('div', { class: 'card code-card' }, h('h2', {}, 'Your completion code'), code, h('div', { class: 'actions' }, copy, copied)),
    h('p', {}, 'Enter this code where the study asks for it (for example on Prolific). You can close this page now.'));
}
