// @ts-check
// The reward round, after the feature rounds: the robot learns what the participant wants
// overall from the features they taught. Its reward queries are the query screen with the
// question "which state do you prefer overall?"; then a break while the server learns the
// reward and works out how the robot would move; then, per inspection context, a comparison of
// the robot's motion under two learned rewards, played as animations and shown unlabelled as
// Behaviour 1 and Behaviour 2 (the server counterbalances which is which): the participant
// watches both to the end, says which moved the way they wanted and rates each.

import { h } from '../page.js';
import { behaviourHint, contextNumbers, contextWords, describeRewardState, rewardNews } from '../format.js';
import { behaviourCompletion } from '../answers.js';
import { BehaviourPlayer } from '../player.js';
import {
  announce, api, chosenValues, complete, guard, keyDown, presetButtons, render, screen, sharedView, touchScreen, viewListeners, whenLeaving,
} from '../participant.js';
import { pairScreen } from './query.js';
import { followSteps } from './break.js';
/**
 * @import { Answer, AnswerBody, BehaviourEventBody, BehaviourStep, ParticipantShow, RewardBreakStep, RewardQueryStep, RewardQueryView } from '../types.js'
 * @import { PlayerEvent } from '../player.js'
 */

/** @param {RewardQueryStep} step */
export async function rewardQuery(step) {
  /** @type {RewardQueryView | null} */
  const served = await api('GET', '/api/session/reward-query').catch((e) => { guard(() => { throw e; }); return null; });
  if (!served) return undefined;
  const q = served;
  return pairScreen(q, {
    title: `Overall preference ${q.index + 1} of ${q.total}`,
    answered: q.index,
    ask: q.prompt,
    describe: (which) => describeRewardState(q, which),
    extra: [
      q.context_values.length
        ? h('p', { class: 'context-line', id: 'reward-context' }, `In both states: ${contextWords(q.context_values)}`, ' ', h('span', { class: 'hint' }, `(${contextNumbers(q.context_values)})`))
        : null,
      q.index === 0 ? h('p', { class: 'notice new-round', id: 'reward-news' }, h('strong', {}, 'New: '), rewardNews(step.round.taught)) : null,
    ],
    post: (answer, clientMs, events) => {
      /** @type {AnswerBody} */
      const body = { round: q.round, index: q.index, answer, client_ms: clientMs, events };
      return api('POST', '/api/session/answer', body);
    },
  });
}

/** @param {RewardBreakStep} step */
export function rewardBreak(step) {
  const slow = h('p', { class: 'notice', role: 'alert', hidden: true });
  screen('Take a short break',
    h('p', { class: 'lead' }, 'The robot is now learning from your answers what you want overall, and working out how it would move. This usually takes a minute or two. Then it will show you how it moves, and you say whether that is what you wanted. The study continues by itself as soon as it is ready.'),
    h('div', { class: 'card break-card' }, h('div', { class: 'spinner', 'aria-hidden': 'true' }), h('p', { class: 'big-count' }, 'Learning what you want…')),
    slow);
  const stop = new AbortController();
  const patience = setTimeout(() => {
    slow.hidden = false;
    slow.textContent = 'Learning from your answers is taking much longer than expected. Please contact the researcher and tell them this page has been waiting; you can keep this page open, it will continue by itself when the robot is ready.';
  }, 5 * 60_000);
  whenLeaving(() => { stop.abort(); clearTimeout(patience); });
  followSteps((s) => { if (s.kind !== 'reward_break') render(s); }, stop.signal);
}

/** The answer each key gives. @type {Record<string, Answer>} */
const CHOICE_KEYS = { a: 'state1', s: 'equal', d: 'state2' };

/** Without a single frame loaded after this long, answering is not held back any more. */
const FRAME_PATIENCE_MS = 20_000;

/**
 * The comparison's choice: which behaviour moved the way the participant wanted, as three radio
 * buttons (choosing is not yet answering: the ratings come with it).
 * @param {BehaviourStep} step
 * @param {boolean} keys whether to show the keys
 */
function choiceField(step, keys) {
  /** @type {[Answer, string, string, string][]} */
  const options = [
    ['state1', step.labels[0], 'A', 'state-1'],
    ['equal', 'Both equally', 'S', 'equal'],
    ['state2', step.labels[1], 'D', 'state-2'],
  ];
  const inputs = options.map(([value]) => h('input', { type: 'radio', name: 'behaviour-choice', value, id: `choice-${value}` }));
  const field = h('fieldset', { class: 'choice', id: 'behaviour-choice' },
    h('legend', {}, step.question),
    h('div', { class: 'choice-options' }, ...options.map(([value, text, key, cls], i) => h('label', { class: `choice-option ${cls}`, for: `choice-${value}` },
      inputs[i], h('span', {}, text, keys ? [' ', h('kbd', {}, key)] : [])))));
  return { field, inputs };
}

/**
 * A Likert item per behaviour (radio groups `behaviour-i` in fieldsets `fs-i`, as chosenValues
 * reads them).
 * @param {BehaviourStep} step
 */
function ratingFields(step) {
  return step.items.map((text, i) => {
    const tiles = [];
    for (let v = step.min; v <= step.max; v++) {
      const end = v === step.min ? 'Strongly disagree' : v === step.max ? 'Strongly agree' : '';
      tiles.push(h('label', { class: 'tile' }, h('input', { type: 'radio', name: `behaviour-${i}`, value: v, 'aria-label': `${v}${end ? ` (${end})` : ''}` }), h('span', {}, String(v))));
    }
    return h('fieldset', { class: `item rating state-${i + 1}`, id: `fs-${i}` }, h('legend', {}, text),
      h('div', { class: 'tiles' }, ...tiles),
      h('div', { class: 'ends', 'aria-hidden': 'true' }, h('span', {}, 'Strongly disagree'), h('span', {}, 'Strongly agree')));
  });
}

/** @param {BehaviourStep} step */
export function behaviour(step) {
  const v = sharedView();
  // The last comparison's frames have this one's view keys: forget them.
  v.reset();
  let drawn = false; // the player reports from its constructor, before the screen's parts exist
  let busy = false;
  let waitedTooLong = false;
  let unavailable = false; // sticky: once the pictures could not be had, answering stays open
  const context = contextWords(step.context_values);
  /** @param {number} which @param {number} frame */
  const describe = (which, frame) => `${step.labels[which]}, frame ${frame + 1} of ${step.frames}: the robot arm moving in the ${step.round.environment} scene. ${context}`;
  // What the participant does here, sent with the comparison (as a query's events are).
  const t0 = performance.now();
  /** @type {BehaviourEventBody[]} */
  const events = [];
  /** @type {BehaviourPlayer<ParticipantShow>} */
  const player = new BehaviourPlayer({
    view: v, labels: step.labels, frames: step.frames, fps: step.frames_per_second, id: 'behaviour', keyHints: !touchScreen(),
    showOf: (which, frame) => ({ kind: 'behaviour', which: which === 0 ? 1 : 2, frame }),
    describe,
    onEvent: (e) => onPlayer(e),
    onAction: (a) => { if (events.length < 1000) events.push({ kind: a.kind, which: a.which + 1, frame: a.frame, t_ms: Math.round(performance.now() - t0) }); },
  });
  const { field: choice, inputs: choiceInputs } = choiceField(step, !touchScreen());
  const ratings = ratingFields(step);
  const hint = h('p', { class: 'hint', id: 'behaviour-hint', 'aria-live': 'polite' });
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary', id: 'behaviour-save' }, 'Save and continue');

  const { section } = screen(`Watch the robot move (${step.context + 1} of ${step.contexts})`);
  section.classList.add('behaviour-screen');
  section.append(h('div', { class: 'behaviour-grid' },
    h('div', { class: 'card situation' },
      h('h2', {}, `Situation ${step.context + 1} of ${step.contexts}`),
      h('p', { id: 'behaviour-context' }, context, ' ', h('span', { class: 'hint' }, `(${contextNumbers(step.context_values)})`)),
      step.context === 0
        ? h('p', { class: 'hint' }, 'From your answers the robot learned what you want. Here it moves two ways, Behaviour 1 and Behaviour 2: watch each to its end, then say which moved the way you wanted and rate both.')
        : h('p', { class: 'hint' }, 'Watch both behaviours to the end, then say which moved the way you wanted and rate both.')),
    h('div', { class: 'stage' },
      player.picture,
      player.controls,
      presetButtons((p) => player.preset(p))),
    h('div', { class: 'side-panel answer-panel' },
      h('form', { class: 'questionnaire compact', onsubmit: (e) => e.preventDefault() }, choice, ...ratings),
      hint, error,
      h('div', { class: 'actions' }, go),
      h('details', { class: 'keys' }, h('summary', {}, 'Keyboard'),
        h('dl', {},
          h('dt', {}, h('kbd', {}, '1'), ' ', h('kbd', {}, '2')), h('dd', {}, 'show Behaviour 1 / Behaviour 2'),
          h('dt', {}, h('kbd', {}, 'Space')), h('dd', {}, 'play / pause'),
          h('dt', {}, h('kbd', {}, ','), ' ', h('kbd', {}, '.')), h('dd', {}, 'one frame back / on (paused)'),
          h('dt', {}, h('kbd', {}, 'A'), ' ', h('kbd', {}, 'S'), ' ', h('kbd', {}, 'D')), h('dd', {}, 'choose Behaviour 1 / both equally / Behaviour 2'),
          h('dt', {}, h('kbd', {}, '←'), h('kbd', {}, '→'), ' ', h('kbd', {}, '+'), h('kbd', {}, '−')), h('dd', {}, 'orbit / zoom (picture focused, paused)'))))));

  const gating = () => !waitedTooLong && !unavailable && v.available;
  function refresh() {
    const { open, hint: text } = behaviourHint({
      watched: player.watched, ready: player.labels.map((_, i) => player.ready(i)), labels: step.labels,
      gating: gating(), touch: touchScreen(), busy,
    });
    if (hint.textContent !== text) hint.textContent = text;
    for (const input of [...choiceInputs, ...section.querySelectorAll('.rating input')]) /** @type {HTMLInputElement} */ (input).disabled = !open;
    go.disabled = !open;
  }
  /** @param {PlayerEvent} e */
  function onPlayer(e) {
    if (e.kind === 'loaded') announce(`${step.labels[e.which]} is ready to play.`);
    else if (e.kind === 'watched') announce(`${step.labels[e.which]} watched to the end.`);
    else if (e.kind === 'problem' && e.unavailable) unavailable = true;
    if (drawn) refresh();
  }
  go.addEventListener('click', async () => {
    if (go.disabled || busy) return;
    error.textContent = '';
    const chosen = /** @type {HTMLInputElement | null} */ (choice.querySelector('input:checked'));
    if (!chosen) {
      error.textContent = 'Please choose which behaviour moved the way you wanted (or both equally).';
      choiceInputs[0].focus();
      return;
    }
    const values = chosenValues('behaviour', step.items.length, error, (missing) => `Please rate ${missing.map((i) => step.labels[i]).join(' and ')}.`);
    if (!values) return;
    busy = true;
    refresh();
    // Stored, the next step replaces this screen; refused, the error says why beside the button
    // and what was chosen stays.
    await complete(go, step, behaviourCompletion(/** @type {Answer} */ (chosen.value), values, { clientMs: performance.now() - t0, events }));
    busy = false;
    if (section.isConnected) refresh();
  });

  viewListeners.frame = (_, key) => player.viewFrame(key);
  viewListeners.move = () => player.viewMoved();
  viewListeners.status = () => refresh();
  viewListeners.camera = null;
  viewListeners.describe = (show) => show.kind === 'behaviour' ? describe(show.which - 1, show.frame) : null;
  const patience = setTimeout(() => { if (player.loadedCount === 0) { waitedTooLong = true; refresh(); } }, FRAME_PATIENCE_MS);
  /** Chooses by key (A, S, D). @param {KeyboardEvent} e */
  const chooseByKey = (e) => {
    const input = choiceInputs.find((i) => i.value === CHOICE_KEYS[e.key.toLowerCase()]);
    if (!input || input.disabled || e.ctrlKey || e.metaKey || e.altKey) return;
    e.preventDefault();
    input.checked = true;
    input.focus();
  };
  // The page's keys leave a focused field alone; the choice's own radio buttons take its keys too.
  choice.addEventListener('keydown', chooseByKey);
  const unbind = keyDown((e) => {
    if (e.key === '1' || e.key === '2') { e.preventDefault(); player.select(e.key === '1' ? 0 : 1); }
    else if (e.key === ' ') { e.preventDefault(); if (!e.repeat) player.toggle(); }
    else if (e.key === ',' || e.key === '.') { e.preventDefault(); player.step(e.key === ',' ? -1 : 1); }
    else chooseByKey(e);
  });
  whenLeaving(() => {
    unbind();
    clearTimeout(patience);
    player.destroy();
    viewListeners.frame = viewListeners.status = viewListeners.camera = viewListeners.describe = viewListeners.move = null;
  });
  drawn = true;
  refresh();
}
