// @ts-check
// The comprehension quiz after the instructions: every question on one page, one option each.
// After a wrong try the page says which questions were wrong, keeps what was chosen, and opens
// the instructions to read again; the last wrong try ends the study (the server decides).

import { h } from '../page.js';
import { numbered } from '../format.js';
import { chosenValues, complete, screen } from '../participant.js';
/** @import { ComprehensionStep } from '../types.js' */

/** @param {ComprehensionStep} step */
export function comprehension(step) {
  const last = step.last_try;
  const left = step.tries - step.attempt;
  const questions = step.questions.map((q, i) => {
    const wrong = last?.wrong.includes(i) ?? false;
    const options = q.options.map((text, j) => h('label', { class: 'option' },
      h('input', { type: 'radio', name: `quiz-${i}`, value: j, checked: last?.chosen[i] === j && !wrong }),
      h('span', {}, text)));
    return h('fieldset', { class: `item quiz${wrong ? ' wrong' : ''}`, id: `fs-${i}` },
      h('legend', {}, h('span', { class: 'item-number' }, `${i + 1}.`), ' ', q.question),
      wrong ? h('p', { class: 'error-text' }, 'Your last answer here was not right.') : '',
      h('div', { class: 'options' }, ...options));
  });
  const lead = last
    ? h('p', { class: 'lead', role: 'alert' },
      `Not quite: ${numbered('question', last.wrong)} ${last.wrong.length > 1 ? 'were' : 'was'} not answered right. `
      + 'Read the instructions again below, then try once more. '
      + (left === 1 ? 'This is your last try.' : `You have ${left} tries left.`))
    : h('p', { class: 'lead' }, `A few questions on the instructions before you start. You have ${step.tries} tries.`);
  const reread = h('details', { class: 'card reread', open: Boolean(last) },
    h('summary', {}, 'The instructions'),
    ...step.instructions.map((text) => h('p', {}, text)));
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary' }, 'Check my answers');
  go.addEventListener('click', () => {
    const values = chosenValues('quiz', step.questions.length, error, (missing) => `Please answer ${numbered('question', missing)}.`);
    if (values) complete(go, step, { kind: 'comprehension', values });
  });
  screen('Did the instructions make sense?', lead,
    h('form', { class: 'questionnaire quiz-form', onsubmit: (e) => e.preventDefault() }, ...questions),
    reread, error, h('div', { class: 'actions' }, go));
}
