// @ts-check
// Model inspection after a round: each learned relationship (model) shown as a point cloud in a
// chosen context, rated on Likert statements one model per page, then all of them ranked.

import { h } from '../page.js';
import { contextLabel, contextPosition, numbered } from '../format.js';
import { ranksOf } from '../answers.js';
import { chosenValues, complete, keyDown, presetButtons, screen, sharedView, viewListeners, whenLeaving } from '../participant.js';
/** @import { LikertStep, RankingStep } from '../types.js' */

/** What the inspection view shows; kept across Likert pages so switching keeps the context. */
/** @type {{ position: number, context: number, round: string | null }} */
const inspect = { position: 0, context: 0, round: null };

/**
 * The view of the round's models with its controls: which model, which context, the camera.
 * @param {LikertStep | RankingStep} step
 * @param {{ rating?: number }} page the model this page rates (a Likert page), if any
 */
function inspector(step, { rating }) {
  const v = sharedView();
  const values = step.round.context_values;
  if (inspect.round !== step.round.id) {
    inspect.round = step.round.id;
    inspect.context = Math.floor((values.length - 1) / 2);
    // A new round's models share their view keys with the last round's: drop its frames.
    v.reset();
  }
  if (rating !== undefined) inspect.position = rating;
  // likert steps give the number of models, the ranking step their labels
  const k = Array.isArray(step.models) ? step.models.length : step.models;
  const badge = h('div', { class: 'state-badge model' });
  const frame = h('div', { class: 'view-frame' }, v.element, badge);
  const tabs = Array.from({ length: k }, (_, i) => h('button', { class: 'model-btn', onclick: () => pick(i) }, `Relationship ${i + 1}`));
  const contextName = contextLabel(step.round);
  const slider = h('input', { type: 'range', id: 'context-slider', min: 0, max: values.length - 1, step: 1, value: inspect.context });
  const shown = h('output', { for: 'context-slider', id: 'context-value' });
  const note = h('p', { class: 'hint', 'aria-live': 'polite' });
  /** @param {number} j */
  const describe = (j) => contextPosition(values, j);
  function refresh() {
    badge.textContent = `Relationship ${inspect.position + 1} · ${contextName.toLowerCase()} ${values[inspect.context].toFixed(2)}`;
    tabs.forEach((b, i) => b.setAttribute('aria-pressed', String(i === inspect.position)));
    slider.value = String(inspect.context);
    shown.textContent = describe(inspect.context);
    slider.setAttribute('aria-valuetext', `${contextName} ${describe(inspect.context)}`);
    note.textContent = rating !== undefined && inspect.position !== rating
      ? `You are looking at Relationship ${inspect.position + 1}; this page rates Relationship ${rating + 1}.` : '';
    v.setShow({ kind: 'model', position: inspect.position, context: inspect.context });
  }
  /** @param {number} i */
  function pick(i) { inspect.position = i; refresh(); }
  slider.addEventListener('input', () => { inspect.context = Number(slider.value); refresh(); });
  const unbind = keyDown((e) => {
    const i = Number(e.key);
    if (i >= 1 && i <= k) { e.preventDefault(); pick(i - 1); }
  });
  whenLeaving(() => unbind());
  viewListeners.describe = (show) => show.kind !== 'model' ? null
    : `Relationship ${show.position + 1}${rating !== undefined && show.position !== rating ? ` (this page rates Relationship ${rating + 1})` : ''}: `
      + `how well the ${step.round.feature_name ?? 'relationship'} is respected across the ${step.round.environment ? `${step.round.environment} ` : ''}scene at ${contextName.toLowerCase()} ${describe(show.context)}; `
      + 'each dot is a place the object could be, yellow where the relationship is respected well, purple where poorly.';
  refresh();
  return h('div', { class: 'view-column' },
    colourKey(),
    frame,
    h('div', { class: 'toolbar models', role: 'group', 'aria-label': 'Which relationship to show' }, ...tabs),
    h('div', { class: 'slider-row' }, h('label', { for: 'context-slider' }, contextName), slider, shown),
    presetButtons((p) => v.setPreset(p)),
    note,
    h('p', { class: 'hint' }, `Each dot is a place the ${step.round.environment ?? 'object'} could be, coloured by how well the relationship is respected there according to what the robot learned. `,
      'Tip: move the slider to see one relationship across contexts, then switch relationships (keys ', h('kbd', {}, '1'), '–', h('kbd', {}, String(k)), ') to compare them in one context.'));
}

/** What the point cloud's colours mean: one line above the view, so it is in sight with the
 *  picture (the sentence under the view says what a dot is). */
function colourKey() {
  return h('p', { class: 'colour-key', id: 'colour-key' },
    h('span', { class: 'colour-key-title' }, 'Dot colours:'),
    h('span', {}, h('b', {}, 'purple'), ' 0, low: respected poorly'), h('span', { class: 'colour-ramp', 'aria-hidden': 'true' }), h('span', {}, h('b', {}, 'yellow'), ' 1, high: respected well'));
}

/** @param {string} text */
function emphasiseNot(text) {
  // S2 is worded negatively; make the negation hard to miss.
  return text.split(/\b(not)\b/).map((part) => (part === 'not' ? h('strong', {}, 'not') : part));
}

/** @param {LikertStep} step */
export function likert(step) {
  const column = inspector(step, { rating: step.position });
  const items = step.items.map((text, i) => {
    const tiles = [];
    for (let v = step.min; v <= step.max; v++) {
      const end = v === step.min ? 'Strongly disagree' : v === step.max ? 'Strongly agree' : '';
      tiles.push(h('label', { class: 'tile' }, h('input', { type: 'radio', name: `likert-${i}`, value: v, 'aria-label': `${v}${end ? ` (${end})` : ''}` }), h('span', {}, String(v))));
    }
    return h('fieldset', { class: 'item', id: `fs-${i}` }, h('legend', {}, ...emphasiseNot(text.replace(/^S\d: /, ''))),
      h('div', { class: 'tiles' }, ...tiles),
      h('div', { class: 'ends', 'aria-hidden': 'true' }, h('span', {}, 'Strongly disagree'), h('span', {}, 'Strongly agree')));
  });
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary' }, 'Save rating');
  go.addEventListener('click', () => {
    const values = chosenValues('likert', step.items.length, error, (missing) => `Please rate ${numbered('statement', missing)}.`);
    if (values) complete(go, step, { kind: 'likert', values });
  });
  const { section } = screen(`Rate ${step.model_label} (${step.position + 1} of ${step.models})`);
  section.classList.add('inspect-screen');
  section.append(h('div', { class: 'query-layout' }, column,
    h('div', { class: 'side-panel' },
      h('p', {}, `The robot learned a relationship between the ${contextLabel(step.round).toLowerCase()} and the ${step.round.feature_name}. How much do you agree with each statement about `, h('strong', {}, step.model_label), '?'),
      h('form', { class: 'questionnaire compact', onsubmit: (e) => e.preventDefault() }, ...items), error, h('div', { class: 'actions' }, go))));
}

/** @param {RankingStep} step */
export function ranking(step) {
  const column = inspector(step, {});
  const list = h('ol', { class: 'ranking', 'aria-label': 'Your ranking, best first' });
  const moved = h('p', { class: 'hint', 'aria-live': 'polite' });
  // the models' indices as the rows show them, best first
  const order = step.models.map((_, i) => i);
  /** Draws the rows; the focus goes to row `focusIndex`'s button in direction `focusDir`. */
  function draw(focusIndex = -1, focusDir = 0) {
    list.replaceChildren(...order.map((m, pos) => {
      const up = h('button', { class: 'small', 'aria-label': `Move ${step.models[m]} up`, disabled: pos === 0, title: 'Move up', onclick: () => move(pos, -1) }, '▲');
      const down = h('button', { class: 'small', 'aria-label': `Move ${step.models[m]} down`, disabled: pos === order.length - 1, title: 'Move down', onclick: () => move(pos, 1) }, '▼');
      const handle = h('span', { class: 'handle', 'aria-hidden': 'true', title: 'Drag to reorder' }, '⠿');
      const li = h('li', { class: 'rank-item', dataset: { model: m } }, handle, h('span', { class: 'rank-pos' }, `${pos + 1}.`), h('span', { class: 'rank-name' }, step.models[m]), up, down);
      bindDrag(li);
      // Keep the focus on the moved row's button in the direction it went, while it can go on.
      if (pos === focusIndex) queueMicrotask(() => ((focusDir < 0 ? !up.disabled : down.disabled) ? up : down).focus());
      return li;
    }));
  }
  /** @param {number} pos @param {number} dir */
  function move(pos, dir) {
    const to = pos + dir;
    if (to < 0 || to >= order.length) return;
    [order[pos], order[to]] = [order[to], order[pos]];
    touched();
    moved.textContent = `${step.models[order[to]]} is now ranked ${to + 1}.`;
    draw(to, dir);
  }
  /** @param {HTMLLIElement} li */
  function bindDrag(li) {
    // Pointer events (not HTML drag and drop) so a finger on a tablet can drag too. The row is
    // moved in place while dragging and the order read back from the rows when it is let go;
    // moving a row drops its pointer capture, so the drag listens on the document.
    li.addEventListener('pointerdown', (e) => {
      if (/** @type {Element} */ (e.target).closest('button')) return;
      e.preventDefault();
      li.classList.add('dragging');
      /** @param {PointerEvent} ev */
      const onMove = (ev) => {
        const rows = [...list.children];
        const target = rows.findIndex((r) => { const b = r.getBoundingClientRect(); return ev.clientY >= b.top && ev.clientY <= b.bottom; });
        const at = rows.indexOf(li);
        if (target >= 0 && target !== at) list.insertBefore(li, target > at ? rows[target].nextSibling : rows[target]);
      };
      const onUp = () => {
        document.removeEventListener('pointermove', onMove);
        document.removeEventListener('pointerup', onUp);
        document.removeEventListener('pointercancel', onUp);
        const now = [...list.children].map((r) => Number(/** @type {HTMLElement} */ (r).dataset.model));
        order.splice(0, order.length, ...now);
        const at = now.indexOf(Number(li.dataset.model));
        moved.textContent = `${step.models[order[at]]} is now ranked ${at + 1}.`;
        touched();
        // keep the focus on the row that moved (its ▲, or ▼ at the top)
        draw(at, -1);
      };
      document.addEventListener('pointermove', onMove);
      document.addEventListener('pointerup', onUp);
      document.addEventListener('pointercancel', onUp);
    });
  }
  draw();
  const go = h('button', { class: 'primary' }, 'Save ranking');
  // Saving the order as it was shown (Relationship 1 best) is a choice only if it was made:
  // ask once.
  let changed = false;
  let asked = false;
  const confirmNote = h('p', { class: 'notice', id: 'ranking-confirm', role: 'alert', hidden: true });
  function touched() {
    changed = true;
    confirmNote.hidden = true;
    go.textContent = 'Save ranking';
  }
  go.addEventListener('click', () => {
    if (!changed && !asked) {
      asked = true;
      confirmNote.hidden = false;
      confirmNote.textContent = 'You have not changed the order. Keep this order? Press the button again to save it as it is, or move the rows first.';
      go.textContent = 'Keep this order';
      return;
    }
    // values are ranks in model order: values[m] = the rank given to Relationship m+1
    complete(go, step, { kind: 'ranking', values: ranksOf(order) });
  });
  const { section } = screen('Rank the relationships');
  section.classList.add('inspect-screen');
  section.append(h('div', { class: 'query-layout' }, column,
    h('div', { class: 'side-panel' },
      h('p', {}, 'Order the relationships by how well each captures your preference: best at the top. Drag a row, or use its ▲ and ▼ buttons.'),
      list, moved, confirmNote, h('div', { class: 'actions' }, go))));
}
