// @ts-check
// The behaviour view: a participant's two learned rewards' behaviours in one inspection context
// of a reward round, in the player the participant's comparison uses (player.js), over a
// streamed view opened with the researcher token, as the model view (models.js) opens its views.

import { h, cameraPresets } from '../page.js';
import { contextNumbers, contextWords } from '../format.js';
import { BehaviourPlayer } from '../player.js';
import { RenderView } from '../viewer.js';
import { els, state } from './state.js';
import { REWARDS, rewardLabels } from './rewards.js';
/** @import { RewardBehaviourShow, RewardRoundView } from '../types.js' */

/** @type {{ view: RenderView<RewardBehaviourShow>, player: BehaviourPlayer<RewardBehaviourShow> } | null} */
let open = null;

export function closeBehaviours() {
  open?.player.destroy();
  open?.view.destroy();
  open = null;
}

/**
 * Opens the behaviours of participant `participant` in context `context` of reward round `round`.
 * @param {number} participant
 * @param {RewardRoundView} round
 * @param {number} context from 0
 */
export function openBehaviours(participant, round, context) {
  closeBehaviours();
  const slug = state.selected;
  if (slug === null) return;
  const labels = rewardLabels(round);
  const c = round.contexts[context];
  const words = c ? contextWords(c.context_values) : '';
  /** @param {number} which @param {number} frame */
  const describe = (which, frame) => `${labels[which]} of participant ${participant}, ${round.round}, context ${context + 1}, frame ${frame + 1} of ${round.frames}: the robot arm in the ${round.environment} scene. ${words}`;
  /** @type {BehaviourPlayer<RewardBehaviourShow> | null} */
  let player = null;
  /** @type {RenderView<RewardBehaviourShow>} */
  const view = new RenderView({
    token: state.token, label: `Behaviours of participant ${participant}, ${round.round}, context ${context + 1}`,
    describe: (show) => describe(REWARDS.indexOf(show.reward), show.frame),
    onFrame: (_, key) => player?.viewFrame(key),
    onMove: () => player?.viewMoved(),
  });
  player = new BehaviourPlayer({
    view, labels, frames: round.frames, fps: round.frames_per_second, id: 'console-behaviour',
    showOf: (which, frame) => ({ kind: 'behaviour', study: slug, participant, round: round.round, context, reward: REWARDS[which], frame }),
    describe,
  });
  open = { view, player };
  const shown = c?.choice ? `The participant saw the ${c.choice.shown_first} reward's behaviour as Behaviour 1.` : 'The participant has not compared them yet.';
  els.behaviours.hidden = false;
  els.behaviours.replaceChildren(
    h('h2', { id: 'behaviour-title', tabindex: '-1' }, `Participant ${participant}: ${round.round}, context ${context + 1}`),
    h('p', {}, words, ' ', h('span', { class: 'hint' }, c ? `(${contextNumbers(c.context_values)})` : '')),
    h('div', { class: 'behaviour-stage' }, player.picture, player.controls,
      cameraPresets((p) => player?.preset(p), { label: 'Camera', className: 'toolbar' })),
    h('p', { class: 'hint' }, shown),
    h('button', { class: 'small', onclick: () => { closeBehaviours(); els.behaviours.hidden = true; } }, 'Close the behaviour view'));
  els.behaviours.querySelector('h2')?.focus();
}
