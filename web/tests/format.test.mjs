// Unit tests of the pages' words for what the server sends (web/format.js): `node --test web/tests/`.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import {
  anovaText, contextLabel, contextPosition, describeState, fmtDf, fmtMeanSd, fmtMs, fmtNum, fmtP, fmtStep, fmtTime, modelLabel, numbered,
} from '../format.js';

test('a context is named in words, never by its key', () => {
  assert.equal(contextLabel({ context: 'heat' }), 'Stove heat');
  assert.equal(contextLabel({ context: 'sharpness' }), 'Utensil sharpness');
  assert.equal(contextLabel({ context: 'room_light' }), 'room light', 'a context without a name of its own reads as its key in words');
  assert.equal(contextLabel({}), 'Context');
  assert.equal(contextLabel(undefined), 'Context');
});

test('the context slider says where it is among the values', () => {
  const values = [0, 0.25, 1];
  assert.equal(contextPosition(values, 0), '0.00 (lowest, 1 of 3)');
  assert.equal(contextPosition(values, 1), '0.25 (2 of 3)');
  assert.equal(contextPosition(values, 2), '1.00 (highest, 3 of 3)');
  assert.equal(contextPosition([0.5], 0), '0.50 (lowest, 1 of 1)');
});

test("a state's text alternative reads the round's context value", () => {
  // each state ends with its two context values, stove heat first
  const states = [[0.1, 0.2, 0.3, 0.8, 0.4], [0.1, 0.2, 0.3, 0.05, 0.9]];
  const heat = { index: 2, total: 10, context: 'heat', environment: 'utensil', states };
  assert.equal(describeState(heat, undefined, 1), 'State 1 of query 3 of 10: the robot in the utensil scene, stove heat 0.80.');
  assert.equal(describeState(heat, undefined, 2), 'State 2 of query 3 of 10: the robot in the utensil scene, stove heat 0.05.');
  const weight = { ...heat, context: 'weight', environment: 'block' };
  assert.equal(describeState(weight, undefined, 2), 'State 2 of query 3 of 10: the robot in the block scene, block weight 0.90.');
  // a round whose pairs vary both contexts says both, in the state's order
  const both = { context: 'sharpness', environment: 'utensil', varying: ['heat', 'sharpness'] };
  assert.equal(describeState({ ...heat, context: 'sharpness' }, both, 2),
    'State 2 of query 3 of 10: the robot in the utensil scene, stove heat 0.05, utensil sharpness 0.90.');
});

test("a state's text alternative falls back to the round and leaves out what it does not know", () => {
  const round = { context: 'fullness', environment: 'cup' };
  assert.equal(describeState({ index: 0, total: 5 }, round, 1), 'State 1 of query 1 of 5: the robot in the cup scene.');
  assert.equal(describeState({ index: 0, total: 5, states: [[0.7], [0.2]] }, undefined, 1), 'State 1 of query 1 of 5: the robot.',
    'a state without its two context values has none to say');
});

test('missing items are named by number', () => {
  assert.equal(numbered('item', [0]), 'item 1');
  assert.equal(numbered('statement', [0, 2, 3]), 'statements 1, 3, 4');
});

test("a model's name is the console's words for it", () => {
  assert.equal(modelLabel('base'), 'Base feature');
  assert.equal(modelLabel('trained_10'), 'Learned, 10 answers');
  assert.equal(modelLabel('trained_x'), 'trained_x');
  assert.equal(modelLabel('custom'), 'custom');
});

test("a participant's step is said with its page, query or model from 1, and its round", () => {
  assert.equal(fmtStep({ kind: 'consent' }), 'Consent');
  assert.equal(fmtStep({ kind: 'instructions', index: 0 }), 'Instructions, page 1');
  assert.equal(fmtStep({ kind: 'query', round: 'stove', index: 4 }), 'Query 5 (stove)');
  assert.equal(fmtStep({ kind: 'likert', round: 'stove', index: 2 }), 'Likert, model 3 (stove)');
  assert.equal(fmtStep({ kind: 'questionnaire', round: 'cup', questionnaire: 'sus' }), 'Questionnaire sus (cup)');
  assert.equal(fmtStep({ kind: 'break', round: 'cup' }), 'Break (models training) (cup)');
  assert.equal(fmtStep({ kind: 'done' }), 'Done');
  assert.equal(fmtStep({ kind: 'interview', round: 'cup' }), 'interview (cup)', 'a step the console does not know is named by its kind');
});

test('times are local, sortable, and a dash when there is none', () => {
  assert.equal(fmtTime(new Date(2026, 4, 1, 14, 3, 22).getTime()), '2026-05-01 14:03:22');
  assert.equal(fmtTime(null), '—');
  assert.equal(fmtTime(0), '—');
  assert.equal(fmtMs(1234.6), '1235');
  assert.equal(fmtMs(0), '0');
  assert.equal(fmtMs(null), '—');
});

test('statistics: mean ± sd, p values and degrees of freedom', () => {
  assert.equal(fmtNum(Math.PI, 3), '3.142');
  assert.equal(fmtNum(Infinity, 2), '—');
  assert.equal(fmtNum(undefined, 2), '—');
  assert.equal(fmtMeanSd({ n: 1, mean: 5, sd: 0 }), '5.00 ± 0.00');
  assert.equal(fmtMeanSd({ n: 12, mean: 71.25, sd: 8.04 }, 1), '71.3 ± 8.0');
  assert.equal(fmtMeanSd({ n: 0 }), '—');
  assert.equal(fmtMeanSd(undefined), '—');
  assert.equal(fmtP(0.0004), 'p < .001');
  assert.equal(fmtP(0.0123), 'p = 0.012');
  assert.equal(fmtDf(2), '2');
  assert.equal(fmtDf(3.456), '3.5');
});

test('an ANOVA is reported in full, or not at all without one', () => {
  const a = { subjects: 10, conditions: 3, f: 4.5, df_conditions: 2, df_error: 18, p: 0.03, partial_eta_squared: 0.3333 };
  assert.equal(anovaText(a), 'F(2, 18) = 4.50, p = 0.030, partial η² = 0.33');
  assert.equal(anovaText({ ...a, p: 0.00001, df_error: 17.5 }), 'F(2, 17.5) = 4.50, p < .001, partial η² = 0.33');
  assert.equal(anovaText(null), null);
});

test("a reward round's context is said in words, and by its numbers", async () => {
  const { contextWords, contextNumbers, contextBand } = await import('../format.js');
  const stove = [{ element: 'heat', value: 0 }, { element: 'sharpness', value: 1 }];
  assert.equal(contextWords(stove), 'The stove is off; the utensil is very sharp.');
  assert.equal(contextNumbers(stove), 'stove heat 0.00 · utensil sharpness 1.00');
  assert.equal(contextWords([{ element: 'heat', value: 1 }, { element: 'fullness', value: 0 }]), 'The stove is at full heat; the cup is empty.');
  assert.equal(contextWords([{ element: 'heat', value: 3 / 7 }, { element: 'weight', value: 13 / 15 }]), 'The stove is on medium heat; the block is heavy.');
  // the discrete values of an element fall in its bands in order: both ends exactly, the rest between
  assert.deepEqual([0, 1 / 3, 2 / 3, 1].map(contextBand), [0, 1, 3, 4], 'sharpness: blunt, slightly sharp, sharp, very sharp');
  assert.deepEqual([0, 1, 2, 3, 4, 5, 6, 7].map((k) => contextBand(k / 7)), [0, 1, 1, 2, 2, 3, 3, 4]);
  assert.equal(contextWords([{ element: 'room_light', value: 0.5 }]), 'Room light 0.50.', 'an element without words: its name and value');
  assert.equal(contextWords([]), '');
});

test("a reward round's steps are named in the top bar and the console", async () => {
  const { roundTopic, describeRewardState } = await import('../format.js');
  assert.equal(roundTopic({ id: 'stove', number: 1, of: 3, environment: 'utensil', feature: 'stove', feature_name: 'distance to the stove', context: 'heat', context_values: [], varying: [] }), 'distance to the stove');
  assert.equal(roundTopic({ id: 'overall', environment: 'utensil', taught: ['distance to the stove'], features: ['stove'], number: 3, of: 3 }), 'what you want overall');
  assert.equal(fmtStep({ kind: 'reward_query', round: 'overall', index: 0 }), 'Reward query 1 (overall)');
  assert.equal(fmtStep({ kind: 'reward_break', round: 'overall' }), 'Break (reward learning) (overall)');
  assert.equal(fmtStep({ kind: 'behaviour', round: 'overall', index: 1 }), 'Behaviour comparison, context 2 (overall)');
  const q = { index: 0, total: 10, environment: 'utensil', context_values: [{ element: 'heat', value: 0 }, { element: 'sharpness', value: 1 }] };
  assert.equal(describeRewardState(q, 2), 'State 2 of overall preference 1 of 10: the robot in the utensil scene. The stove is off; the utensil is very sharp.');
  assert.equal(describeRewardState({ index: 3, total: 5 }, 1), 'State 1 of overall preference 4 of 5: the robot.');
});

test('the first reward query says what is new, naming what the participant taught', async () => {
  const { rewardNews } = await import('../format.js');
  assert.equal(rewardNews(['distance to the stove', 'distance to the person']),
    'Now the robot learns what you want overall: pick the state you prefer, all things considered. It builds on what you taught it in the earlier rounds (distance to the stove, distance to the person).');
  assert.equal(rewardNews([]), 'Now the robot learns what you want overall: pick the state you prefer, all things considered.');
});

test('a comparison is answered once both behaviours were watched to the end, or when their pictures cannot be had', async () => {
  const { behaviourHint } = await import('../format.js');
  const labels = ['Behaviour 1', 'Behaviour 2'];
  const base = { labels, gating: true, touch: false };
  assert.deepEqual(behaviourHint({ ...base, watched: [false, false], ready: [false, false] }),
    { open: false, hint: 'Loading Behaviour 1… Watch both behaviours to the end, then answer.' });
  assert.deepEqual(behaviourHint({ ...base, watched: [false, false], ready: [true, false] }),
    { open: false, hint: 'Watch both behaviours to the end first: press 1 to show Behaviour 1, then Space to play.' });
  assert.deepEqual(behaviourHint({ ...base, watched: [true, false], ready: [true, true], touch: true }),
    { open: false, hint: 'Watch both behaviours to the end first: tap Show Behaviour 2, then Play.' });
  assert.equal(behaviourHint({ ...base, watched: [true, true], ready: [true, true] }).open, true);
  assert.deepEqual(behaviourHint({ ...base, watched: [false, false], ready: [false, false], gating: false }),
    { open: true, hint: 'The pictures of the robot\'s motion are not available, but you can still answer.' });
  assert.deepEqual(behaviourHint({ ...base, watched: [true, true], ready: [true, true], busy: true }), { open: false, hint: 'Saving your answer…' });
});
