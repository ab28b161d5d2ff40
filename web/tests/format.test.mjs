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
