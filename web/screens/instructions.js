// @ts-check
// The instruction pages; the last has the worked example and how the query screen works.

import { h } from '../page.js';
import { exampleSketch } from '../example.js';
import { complete, screen } from '../participant.js';
/** @import { InstructionsStep, WorkedExample } from '../types.js' */

/** @param {InstructionsStep} step */
export function instructions(step) {
  const last = step.page + 1 === step.pages;
  const go = h('button', { class: 'primary' }, last ? 'I understand, begin' : 'Next page');
  go.addEventListener('click', () => complete(go, step, { kind: 'instructions' }));
  screen(`Instructions${step.pages > 1 ? ` (page ${step.page + 1} of ${step.pages})` : ''}`,
    h('p', { class: 'lead' }, step.text),
    h('div', { class: 'instructions-grid' }, step.example ? workedExample(step.example) : '', last ? controlsHelp() : ''),
    h('div', { class: 'actions' }, go));
}

/** @param {WorkedExample} ex */
function workedExample(ex) {
  const sketch = exampleSketch(ex);
  return h('section', { class: 'card example', 'aria-labelledby': 'example-title' },
    h('h2', { id: 'example-title' }, 'Worked example'),
    sketch ? [h('div', { class: 'example-pair' }, sketchFigure(sketch, 1), sketchFigure(sketch, 2)),
      h('p', { class: 'hint' }, 'A sketch from above. In the study you see the robot in 3-D, one state at a time.')] : '',
    h('p', {}, ex.text));
}

/**
 * @param {(which: 1 | 2) => string} sketch the example's SVG
 * @param {1 | 2} which
 */
function sketchFigure(sketch, which) {
  const fig = h('figure', { class: `example-state state-${which}` });
  fig.innerHTML = sketch(which);
  fig.append(h('figcaption', {}, `State ${which}`));
  return fig;
}

function controlsHelp() {
  return h('section', { class: 'card', 'aria-labelledby': 'controls-title' },
    h('h2', { id: 'controls-title' }, 'How the query screen works'),
    h('ul', {},
      h('li', {}, 'You see one state at a time. Switch with the buttons, or press ', h('kbd', {}, '1'), ' / ', h('kbd', {}, '2'), ' to show State 1 or State 2 and ', h('kbd', {}, 'Space'), ' to toggle.'),
      h('li', {}, 'Drag the picture to turn the scene (with a finger on a touch screen), scroll or pinch to zoom, or use the Front / Side / Top buttons.'),
      h('li', {}, 'Look at both states, then answer with the buttons or the keys ', h('kbd', {}, 'A'), ' State 1, ', h('kbd', {}, 'S'), ' equal, ', h('kbd', {}, 'D'), ' State 2.')));
}
