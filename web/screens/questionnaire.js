// @ts-check
// The questionnaires after a round: the System Usability Scale and NASA-TLX, one scale of tiles
// per item.

import { h } from '../page.js';
import { numbered } from '../format.js';
import { chosenValues, complete, screen } from '../participant.js';
/** @import { QuestionnaireStep } from '../types.js' */

/** @type {Record<string, { title: string, intro: string }>} */
const QUESTIONNAIRES = {
  sus: { title: 'System Usability Scale', intro: 'How much do you agree with each statement about the query screen you just used?' },
  nasa_tlx: { title: 'Workload (NASA-TLX)', intro: 'Rate the task you just did on each scale, from 0 (very low) to 20 (very high). One scale runs the other way: for Performance, 0 means perfect and 20 means failure.' },
};
const AGREE_5 = ['Strongly disagree', 'Disagree', 'Neutral', 'Agree', 'Strongly agree'];

/** @param {QuestionnaireStep} step */
export function questionnaire(step) {
  const meta = QUESTIONNAIRES[step.questionnaire] ?? { title: step.questionnaire, intro: '' };
  const n = step.max - step.min + 1;
  const items = step.items.map((text, i) => {
    const name = `item-${i}`;
    const ends = step.questionnaire === 'nasa_tlx'
      ? (text.startsWith('Performance') ? ['perfect', 'failure'] : ['very low', 'very high'])
      : [AGREE_5[0], AGREE_5[4]];
    const tiles = [];
    for (let v = step.min; v <= step.max; v++) {
      const label = n === 5 ? AGREE_5[v - step.min] : String(v);
      tiles.push(h('label', { class: `tile${n > 7 ? ' narrow' : ''}` },
        h('input', { type: 'radio', name, value: v, 'aria-label': n === 5 ? `${v}: ${label}` : `${v}${v === step.min ? ` (${ends[0]})` : v === step.max ? ` (${ends[1]})` : ''}` }),
        // The number above its words: both are the tile's own lines, never run together.
        n === 5 ? h('span', {}, h('b', {}, v), h('small', {}, label)) : h('span', {}, String(v))));
    }
    return h('fieldset', { class: 'item', id: `fs-${i}` },
      h('legend', {}, h('span', { class: 'item-number' }, `${i + 1}.`), ' ', text,
        step.questionnaire === 'nasa_tlx' && text.startsWith('Performance') ? h('span', { class: 'hint' }, ' (0 = perfect, 20 = failure)') : ''),
      h('div', { class: 'scale' }, h('div', { class: n > 7 ? 'tiles many' : 'tiles' }, ...tiles)),
      n > 7 ? h('div', { class: 'ends', 'aria-hidden': 'true' }, h('span', {}, `${step.min} = ${ends[0]}`), h('span', {}, `${step.max} = ${ends[1]}`)) : '');
  });
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary' }, 'Continue');
  go.addEventListener('click', () => {
    const values = chosenValues('item', step.items.length, error, (missing) => `Please answer ${numbered('item', missing)}.`);
    if (values) complete(go, step, { kind: 'questionnaire', values });
  });
  screen(meta.title, h('p', { class: 'lead' }, meta.intro), h('form', { class: 'questionnaire', onsubmit: (e) => e.preventDefault() }, ...items), error, h('div', { class: 'actions' }, go));
}
