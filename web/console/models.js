// @ts-check
// The model view: a participant's learned model beside the round's base feature, two streamed
// renders with linked cameras and one context slider.

import { h, cameraPresets } from '../page.js';
import { contextLabel, contextPosition } from '../format.js';
import { RenderView } from '../viewer.js';
import { els, state } from './state.js';
/** @import { LearnedShow, BaseShow } from '../types.js' */

/** @type {(RenderView<LearnedShow> | RenderView<BaseShow>)[]} */
let modelViews = [];

export function closeModels() {
  for (const v of modelViews) v.destroy();
  modelViews = [];
}

/**
 * The model view: a participant's learned model beside the round's base feature, in one context
 * and from one camera.
 * @param {number} participant
 * @param {string} round
 * @param {number} nAnswers
 */
export function openModel(participant, round, nAnswers) {
  closeModels();
  const slug = state.selected;
  if (slug === null) return;
  const study = state.studies.find((s) => s.slug === slug);
  const r = study?.rounds.find((x) => x.id === round);
  const values = r?.context_values?.length ? r.context_values : [0];
  const contextName = contextLabel(r);
  let context = 0;
  /** @param {{ context: number }} show */
  const at = (show) => `${contextName.toLowerCase()} ${values[show.context]?.toFixed(2) ?? show.context}`;
  const colours = 'yellow (1) where the relationship is respected well, purple (0) where poorly';
  /** @type {RenderView<LearnedShow>} */
  const learned = new RenderView({
    token: state.token, label: `Learned model, participant ${participant}, ${round}, ${nAnswers} answers`,
    describe: (show) => `Learned calibrated feature of participant ${participant}, ${round} after ${show.n_answers} answers, at ${at(show)}: point cloud coloured ${colours}.`,
  });
  /** @type {RenderView<BaseShow>} */
  const base = new RenderView({
    token: state.token, label: `Base feature, ${round}`,
    describe: (show) => `Base feature of ${round}, at ${at(show)}: point cloud coloured ${colours}.`,
  });
  modelViews = [learned, base];
  // Linked cameras: moving either view moves the other.
  learned.onMove = (c) => base.setCamera(c);
  base.onMove = (c) => learned.setCamera(c);
  const slider = h('input', { type: 'range', id: 'model-context', min: 0, max: values.length - 1, step: 1, value: 0 });
  const out = h('output', { for: 'model-context' });
  const show = () => {
    out.textContent = contextPosition(values, context);
    slider.setAttribute('aria-valuetext', `${contextName} ${out.textContent}`);
    learned.setShow({ kind: 'model', study: slug, participant, round, n_answers: nAnswers, context });
    base.setShow({ kind: 'base', study: slug, round, context });
  };
  slider.addEventListener('input', () => { context = Number(slider.value); show(); });
  const presets = cameraPresets((p) => { learned.setPreset(p); base.setPreset(p); }, { label: 'Camera of both views', className: 'toolbar' });
  els.models.hidden = false;
  els.models.replaceChildren(
    h('h2', { id: 'model-title', tabindex: '-1' }, `Participant ${participant}: ${round} after ${nAnswers} answers`),
    h('div', { class: 'pair' },
      h('div', {}, h('h3', {}, 'Learned calibrated feature'), h('div', { class: 'view-frame' }, learned.element)),
      h('div', {}, h('h3', {}, 'Base feature'), h('div', { class: 'view-frame' }, base.element))),
    h('div', { class: 'slider-row' }, h('label', { for: 'model-context' }, contextName), slider, out),
    h('p', { class: 'hint' }, `${r?.feature_name ? `Feature: ${r.feature_name}` : ''}${r?.environment ? ` (${r.environment} environment)` : ''}. Colours: yellow (1, high) where the relationship is respected well, purple (0, low) where poorly.`),
    presets,
    h('button', { class: 'small', onclick: () => { closeModels(); els.models.hidden = true; } }, 'Close the model view'));
  show();
  els.models.querySelector('h2')?.focus();
}
