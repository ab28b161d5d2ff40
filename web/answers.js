// @ts-check
// What a participant's choices on a rating or ranking page come to, as the server stores them.
// Pure, so node's unit tests check them.

/** @import { Answer, BehaviourEventBody, Completion } from './types.js' */

/**
 * The items left unanswered on a page of rating scales (their values NaN), from 0.
 * @param {number[]} values
 */
export const unanswered = (values) => values.map((v, i) => (Number.isNaN(v) ? i : -1)).filter((i) => i >= 0);

/**
 * A ranking as the server stores it: the rank (1 = best) given to each model, in model order,
 * from the order the rows are in (a model's index per row, best first).
 * @param {number[]} order
 */
export const ranksOf = (order) => order.map((_, m) => order.indexOf(m) + 1);

/**
 * The completion of a behaviour comparison: the behaviour chosen (`state1`: Behaviour 1,
 * `state2`: Behaviour 2, `equal`: both equally) and the rating of each, in the order shown; with
 * the time it took and what the participant did, when the page logged them.
 * @param {Answer} answer
 * @param {[number, number] | number[]} ratings
 * @param {{ clientMs: number, events: BehaviourEventBody[] }} [log]
 * @returns {Completion}
 */
export const behaviourCompletion = (answer, ratings, log) => ({
  kind: 'behaviour', answer, values: [ratings[0], ratings[1]],
  ...(log ? { client_ms: Math.max(0, Math.round(log.clientMs)), events: log.events } : {}),
});
