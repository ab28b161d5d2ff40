// @ts-check
// The query screen: the two states of a query in the streamed view, one at a time, and the
// answer (State 1, equal, State 2). What the participant did before answering is sent with the
// answer. The reward round's queries (screens/reward.js) are this screen with their own question.

import { h } from '../page.js';
import { describeState } from '../format.js';
import {
  announce, api, guard, keyDown, presetButtons, render, screen, sharedView, touchScreen, viewListeners, whenLeaving,
} from '../participant.js';
/**
 * @import { Answer, AnswerAck, AnswerBody, AttentionCheckStep, Camera, CameraPreset, Completion, CompletionAck, InteractionEvent, QueryStep, QueryView, Via } from '../types.js'
 * @import { Child } from '../page.js'
 */

/** The answer each key gives. @type {Record<string, Answer>} */
const ANSWER_KEYS = { a: 'state1', s: 'equal', d: 'state2' };

/**
 * @param {QueryStep} step
 */
export async function queryScreen(step) {
  // The step already says i of N; the query route gives the states and marks the query served.
  /** @type {QueryView | null} */
  const served = await api('GET', '/api/session/query').catch((e) => { guard(() => { throw e; }); return null; });
  if (!served) return undefined;
  const q = served;
  return pairScreen(q, {
    title: `Query ${q.index + 1} of ${q.total}`,
    answered: q.index,
    describe: (which) => describeState(q, step.round, which),
    post: (answer, clientMs, events) => {
      /** @type {AnswerBody} */
      const body = { round: q.round, index: q.index, answer, client_ms: clientMs, events };
      return api('POST', '/api/session/answer', body);
    },
  });
}

/**
 * An attention check: the query screen again, the states of the query just answered, and a
 * question that says which answer to give. It is answered like a query, but completed as a step
 * (it is not a query: nothing is trained on it).
 * @param {AttentionCheckStep} step
 */
export async function attentionCheck(step) {
  const q = { index: step.answered, total: step.total, prompt: step.prompt, environment: step.environment, feature: step.feature, context: step.context, states: step.states };
  return pairScreen(q, {
    title: 'A question in between',
    answered: step.answered,
    describe: (which) => describeState(q, step.round, which),
    post: (answer) => {
      /** @type {Completion} */
      const body = { kind: 'attention_check', answer, at: step.at };
      return api('POST', '/api/session/steps', body);
    },
  });
}

/**
 * How a pair screen is drawn and answered: its title, the queries answered before it (for the
 * progress bar), the text alternative of each state's frame, how the answer is posted, and,
 * where they differ from a feature query's, the question the hint asks and what the question's
 * card says besides the question.
 * @typedef {object} PairScreen
 * @property {string} title
 * @property {number} answered
 * @property {(which: 1 | 2) => string} describe
 * @property {(answer: Answer, clientMs: number, events: InteractionEvent[]) => Promise<AnswerAck | CompletionAck>} post
 * @property {string} [ask] the hint's question ("Which state respects the feature better?")
 * @property {Child[]} [extra] under the question, in its card
 */

/**
 * The screen of a pair of states and the three answers: the feature query's, the attention
 * check's and the reward query's. The stream draws the step's states as `{kind: 'state'}`.
 * @param {Pick<QueryView, 'index' | 'total' | 'prompt'>} q the question, and which query of how many
 * @param {PairScreen} how
 */
export async function pairScreen(q, how) {
  const v = sharedView();
  /** @type {InteractionEvent[]} */
  const events = [];
  let t0 = performance.now();
  const t = () => Math.round(performance.now() - t0);
  /** @param {InteractionEvent} e */
  const log = (e) => { if (events.length < 1000) events.push({ ...e, t_ms: t() }); };
  /** @type {1 | 2} */
  let which = 1;
  const seen = { 1: false, 2: false };
  let busy = false;
  let waitedTooLong = false;

  const badge = h('div', { class: 'state-badge', 'aria-live': 'polite' });
  const viewBox = h('div', { class: 'view-frame' }, v.element, badge);
  const show1 = h('button', { class: 'state-btn state-1', onclick: () => select(1, 'button') }, 'Show State 1 ', h('kbd', {}, '1'));
  const show2 = h('button', { class: 'state-btn state-2', onclick: () => select(2, 'button') }, 'Show State 2 ', h('kbd', {}, '2'));
  const toggle = h('button', { class: 'state-btn', onclick: () => select(which === 1 ? 2 : 1, 'toggle-button') }, 'Switch ', h('kbd', {}, 'Space'));
  /** @type {[Answer, string, string, string][]} */
  const choices = [
    ['state1', 'State 1', 'A', 'state-1'],
    ['equal', 'States are equal', 'S', 'equal'],
    ['state2', 'State 2', 'D', 'state-2'],
  ];
  const answers = choices.map(([value, text, key, cls]) => h('button', { class: `answer ${cls}`, dataset: { answer: value }, onclick: () => submit(value, 'button') }, text, ' ', h('kbd', {}, key)));
  const hint = h('p', { class: 'hint', id: 'answer-hint', 'aria-live': 'polite' });
  const progress = h('progress', { max: q.total, value: how.answered, 'aria-labelledby': 'progress-label' });
  const progressLabel = h('span', { id: 'progress-label', class: 'hint' }, `${how.answered} of ${q.total} answered`);

  const { heading, section } = screen(how.title);
  heading.id = 'query-count';
  heading.classList.add('query-count');
  section.classList.add('query-screen');
  // One grid, its parts in reading order (the question, the picture, which state, the answers);
  // style.css places them: the picture left and the question and answers right on a landscape
  // screen, one column on a phone or a portrait tablet, with the answers right under the picture.
  section.append(h('div', { class: 'query-grid' },
      h('div', { class: 'progress-row' }, progressLabel, progress),
      h('div', { class: 'card prompt' }, h('h2', {}, 'The question'), h('p', { id: 'query-prompt' }, q.prompt), ...(how.extra ?? [])),
      viewBox,
      h('div', { class: 'toolbar states', role: 'group', 'aria-label': 'Which state to show' }, show1, show2, toggle),
      h('div', { class: 'answers', role: 'group', 'aria-label': 'Your answer', 'aria-describedby': 'answer-hint' }, ...answers),
      hint,
      presetButtons((p) => { v.setPreset(p); }),
      h('details', { class: 'keys', open: true }, h('summary', {}, 'Keyboard'),
        h('dl', {},
          h('dt', {}, h('kbd', {}, '1'), ' ', h('kbd', {}, '2')), h('dd', {}, 'show State 1 / State 2'),
          h('dt', {}, h('kbd', {}, 'Space')), h('dd', {}, 'switch state'),
          h('dt', {}, h('kbd', {}, 'A'), ' ', h('kbd', {}, 'S'), ' ', h('kbd', {}, 'D')), h('dd', {}, 'answer State 1 / equal / State 2'),
          h('dt', {}, h('kbd', {}, '←'), h('kbd', {}, '→'), ' ', h('kbd', {}, '+'), h('kbd', {}, '−')), h('dd', {}, 'orbit / zoom (picture focused)')))));

  // While the stream works, a state counts as seen once its frame was on screen; without it
  // there is nothing to look at, so answering is not held back.
  const gating = () => !waitedTooLong && (v.status === 'live' || v.status === 'connecting');
  const canAnswer = () => !gating() || (seen[1] && seen[2]);
  function refresh() {
    viewBox.dataset.state = String(which);
    badge.className = `state-badge state-${which}`;
    badge.textContent = `Showing State ${which}`;
    show1.setAttribute('aria-pressed', String(which === 1));
    show2.setAttribute('aria-pressed', String(which === 2));
    const ok = canAnswer();
    for (const b of answers) b.disabled = busy || !ok;
    const next = seen[1] ? 2 : 1;
    if (busy) hint.textContent = 'Saving your answer…';
    else if (!ok) hint.textContent = touchScreen() ? `Look at both states first: tap Show State ${next}.` : `Look at both states first: press ${next} (or the Show State ${next} button).`;
    else if (!v.available) hint.textContent = 'The picture is not available, but you can still answer.';
    else {
      const ask = how.ask ?? 'Which state respects the feature better?';
      hint.textContent = touchScreen() ? `${ask} Tap your answer.` : `${ask} Answer with A, S or D.`;
    }
  }
  /** @param {1 | 2} n @param {Via} via */
  function select(n, via) {
    if (n !== which) log({ kind: 'show', which: n, via });
    which = n;
    if (!gating()) seen[n] = true;
    v.setShow({ kind: 'state', which: n });
    refresh();
  }
  /** @param {Answer} answer @param {Via} via */
  async function submit(answer, via) {
    if (busy) return;
    if (!canAnswer()) { refresh(); announce(hint.textContent ?? ''); return; }
    busy = true;
    refresh();
    log({ kind: 'answer', answer, via });
    // busy stays set once the answer is stored: this screen is being replaced, and a second
    // click in between must not post again.
    await guard(async () => {
      try {
        const r = await how.post(answer, t(), events);
        const next = r.step.kind === 'query' || r.step.kind === 'reward_query' ? ` Query ${r.step.index + 1} of ${r.step.total}.` : '';
        announce(`Answer saved.${next}`);
        render(r.step);
      } catch (e) {
        busy = false;
        refresh();
        throw e;
      }
    });
  }

  viewListeners.frame = (m, key) => {
    const n = key === JSON.stringify({ kind: 'state', which: 1 }) ? 1 : key === JSON.stringify({ kind: 'state', which: 2 }) ? 2 : 0;
    if (n && !seen[n]) { seen[n] = true; log({ kind: 'seen', which: n }); refresh(); }
  };
  viewListeners.status = (s) => { log({ kind: 'stream', status: s }); refresh(); };
  viewListeners.camera = (c, how) => log(how === 'preset'
    ? { kind: 'preset', preset: /** @type {{ preset: CameraPreset }} */ (c).preset }
    : { kind: 'camera', how, .../** @type {Camera} */ (c) });
  viewListeners.describe = (show) => show.kind === 'state' ? how.describe(show.which === 2 ? 2 : 1) : null;
  const patience = setTimeout(() => { waitedTooLong = true; refresh(); }, 10000);
  const unbind = keyDown((e) => {
    const k = e.key.toLowerCase();
    if (e.key === '1' || e.key === '2') { e.preventDefault(); select(e.key === '1' ? 1 : 2, 'key'); }
    else if (e.key === ' ') { e.preventDefault(); if (!e.repeat) select(which === 1 ? 2 : 1, 'key'); }
    else if (k === 'a' || k === 's' || k === 'd') {
      e.preventDefault();
      // A held key repeats: it must not answer the next query as well.
      if (!e.repeat) submit(ANSWER_KEYS[k], 'key');
    }
  });
  whenLeaving(() => { unbind(); clearTimeout(patience); viewListeners.frame = viewListeners.status = viewListeners.camera = viewListeners.describe = null; });
  t0 = performance.now();
  // Frames (and errors) of the previous query carry the same view key as this one's states:
  // only what is asked for from now on counts as seen.
  v.reset();
  // Every query starts from the front camera, whatever the last one ended at: each participant's
  // first look at a pair is the same view, and in a uniform round one picture for all of them
  // (drawn once, and drawn ahead while the last query is answered).
  v.startAt('front');
  select(1, 'start');
  heading.focus();
  return heading;
}
