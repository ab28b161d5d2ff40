// @ts-check
// The pages' words for what the server sends: contexts, states, models, steps and statistics.
// Pure functions (no page needed), so node's unit tests check them.

/** @import { ContextValue, QueryView, RewardQueryView, RewardRoundInfo, RoundInfo, StepSummary, Sample, RmAnova } from './types.js' */

/** The human names of the protocol's contexts. @type {Record<string, string>} */
export const CONTEXT_LABELS = { heat: 'Stove heat', weight: 'Block weight', fullness: 'Cup fullness', sharpness: 'Utensil sharpness' };

/**
 * The human name of a round's context ("Stove heat"), never the protocol's key: a context
 * without a name of its own is its key in words, and no context at all is "Context".
 * @param {{ context?: string } | null | undefined} round
 * @returns {string}
 */
export const contextLabel = (round) => CONTEXT_LABELS[round?.context ?? ''] ?? (round?.context ? String(round.context).replace(/_/g, ' ') : 'Context');

/**
 * A context element's value in everyday words, from the lowest to the highest: what a
 * participant who never saw the numbers understands. Five bands: exactly 0, low, middle, high
 * and exactly 1 (the protocol's contexts are evenly spaced values with both ends included).
 * @type {Record<string, [string, string, string, string, string]>}
 */
const CONTEXT_WORDS = {
  heat: ['the stove is off', 'the stove is on low heat', 'the stove is on medium heat', 'the stove is hot', 'the stove is at full heat'],
  sharpness: ['the utensil is blunt', 'the utensil is slightly sharp', 'the utensil is fairly sharp', 'the utensil is sharp', 'the utensil is very sharp'],
  weight: ['the block is very light', 'the block is light', 'the block is of medium weight', 'the block is heavy', 'the block is very heavy'],
  fullness: ['the cup is empty', 'the cup is a little full', 'the cup is half full', 'the cup is mostly full', 'the cup is full to the brim'],
};

/**
 * Which of the five bands of CONTEXT_WORDS a value is in.
 * @param {number} v in [0, 1]
 */
export const contextBand = (v) => (v <= 1e-6 ? 0 : v >= 1 - 1e-6 ? 4 : v < 0.35 ? 1 : v < 0.65 ? 2 : 3);

/**
 * A context in words, as the reward round's screens name it: "The stove is off; the utensil is
 * very sharp." An element without words of its own is its name and value ("Room light 0.50").
 * @param {ContextValue[]} values
 */
export function contextWords(values) {
  const parts = values.map(({ element, value }) => CONTEXT_WORDS[element]?.[contextBand(value)]
    ?? `${contextLabel({ context: element }).toLowerCase()} ${value.toFixed(2)}`);
  if (!parts.length) return '';
  const text = parts.join('; ');
  return `${text[0].toUpperCase()}${text.slice(1)}.`;
}

/**
 * A context by its numbers, for beside its words and for the console: "stove heat 0.00 ·
 * utensil sharpness 1.00".
 * @param {ContextValue[]} values
 */
export const contextNumbers = (values) => values.map(({ element, value }) => `${contextLabel({ context: element }).toLowerCase()} ${value.toFixed(2)}`).join(' · ');

/**
 * What a round is about, for the top bar: a feature round's feature, a reward round's "what you
 * want overall".
 * @param {RoundInfo | RewardRoundInfo} round
 */
export const roundTopic = (round) => ('feature_name' in round ? round.feature_name : 'what you want overall');

/**
 * The text alternative of a frame of one of a reward query's states: which state of which query,
 * the scene and the context both states are in.
 * @param {Pick<RewardQueryView, 'index' | 'total'> & Partial<RewardQueryView>} q
 * @param {1 | 2} which
 */
export function describeRewardState(q, which) {
  const context = q.context_values?.length ? ` ${contextWords(q.context_values)}` : '';
  return `State ${which} of overall preference ${q.index + 1} of ${q.total}: the robot${q.environment ? ` in the ${q.environment} scene` : ''}.${context}`;
}

/**
 * What the first reward query says is new: the participant has answered feature queries so far,
 * and this round's question is another one.
 * @param {string[]} taught the features they taught, in their words
 */
export function rewardNews(taught) {
  const before = taught.length ? ` It builds on what you taught it in the earlier rounds (${taught.join(', ')}).` : '';
  return `Now the robot learns what you want overall: pick the state you prefer, all things considered.${before}`;
}

/**
 * What the hint under the comparison says, and whether answering is open: the behaviours must
 * each have been watched to the end first, unless their pictures cannot be had.
 * @param {{ watched: boolean[], ready: boolean[], labels: string[], gating: boolean, touch: boolean, busy?: boolean }} s
 * @returns {{ open: boolean, hint: string }}
 */
export function behaviourHint({ watched, ready, labels, gating, touch, busy = false }) {
  if (busy) return { open: false, hint: 'Saving your answer…' };
  if (!gating) return { open: true, hint: 'The pictures of the robot\'s motion are not available, but you can still answer.' };
  const next = watched.findIndex((w) => !w);
  if (next < 0) return { open: true, hint: 'Which behaviour moved the way you wanted? Choose, rate both, then save.' };
  if (!ready[next]) return { open: false, hint: `Loading ${labels[next]}… Watch both behaviours to the end, then answer.` };
  const how = touch ? `tap Show ${labels[next]}, then Play` : `press ${next + 1} to show ${labels[next]}, then Space to play`;
  return { open: false, hint: `Watch both behaviours to the end first: ${how}.` };
}

/** The base features in words, as the console names a reward's weights. @type {Record<string, string>} */
export const FEATURE_LABELS = {
  table: 'height above the table', laptop: 'distance to the laptop', human: 'distance to the person',
  point: 'pointing at the person', cup_angle: 'cup upright', stove: 'distance to the stove',
};

/** A base feature in words, or its key. @param {string} f */
export const featureLabel = (f) => FEATURE_LABELS[f] ?? f.replace(/_/g, ' ');

/**
 * Where a context slider is, in words: "0.50 (lowest, 1 of 5)".
 * @param {number[]} values the contexts the slider offers (a round's `context_values`)
 * @param {number} j the one shown (an index)
 */
export const contextPosition = (values, j) => `${values[j].toFixed(2)} (${j === 0 ? 'lowest, ' : j === values.length - 1 ? 'highest, ' : ''}${j + 1} of ${values.length})`;

/**
 * The text alternative of a frame of one of a query's states: which state of which query, the
 * scene, and the state's value of each context that varies in the round. A state's two context
 * values come last and the first is always stove heat.
 * @param {Pick<QueryView, 'index' | 'total'> & Partial<QueryView>} q
 * @param {Partial<RoundInfo> | undefined} round
 * @param {1 | 2} which
 */
export function describeState(q, round, which) {
  const state = q.states?.[which - 1];
  const varying = round?.varying?.length ? round.varying : [q.context ?? round?.context ?? ''];
  const values = Array.isArray(state) && state.length >= 2
    ? varying.map((c) => {
      const value = state[state.length - (c === 'heat' ? 2 : 1)];
      return typeof value === 'number' ? `${contextLabel({ context: c }).toLowerCase()} ${value.toFixed(2)}` : '';
    }).filter(Boolean)
    : [];
  const scene = q.environment ?? round?.environment;
  return `State ${which} of query ${q.index + 1} of ${q.total}: the robot${scene ? ` in the ${scene} scene` : ''}`
    + `${values.length ? `, ${values.join(', ')}` : ''}.`;
}

/**
 * Items by number for a message: `numbered('item', [0, 2])` is "items 1, 3".
 * @param {string} noun
 * @param {number[]} indices from 0
 */
export const numbered = (noun, indices) => `${noun}${indices.length > 1 ? 's' : ''} ${indices.map((i) => i + 1).join(', ')}`;

// ---- the researcher console's words ---------------------------------------------------------

/**
 * A model's name as the analysis gives it (`base`, `trained_5`), in the console's words.
 * @param {string} m
 */
export const modelLabel = (m) => {
  if (m === 'base') return 'Base feature';
  const n = /^trained_(\d+)$/.exec(m);
  return n ? `Learned, ${n[1]} answers` : m;
};

/**
 * The console's words for a participant's current step.
 * @param {StepSummary} s
 * @returns {string}
 */
export const fmtStep = (s) => {
  const n = typeof s.index === 'number' ? s.index + 1 : '';
  /** @type {Record<string, string>} */
  const what = {
    consent: 'Consent', instructions: `Instructions, page ${n}`, comprehension: `Comprehension quiz, try ${n}`,
    attention_check: `Attention check ${n}`, preference: 'Written preference', query: `Query ${n}`,
    questionnaire: `Questionnaire ${s.questionnaire ?? ''}`, break: 'Break (models training)', likert: `Likert, model ${n}`,
    ranking: 'Ranking', reward_query: `Reward query ${n}`, reward_break: 'Break (reward learning)',
    behaviour: `Behaviour comparison, context ${n}`, done: 'Done',
  };
  const words = what[s.kind] ?? s.kind;
  return s.round ? `${words} (${s.round})` : words;
};

/**
 * ISO-like local time (2026-05-01 14:03:22): sortable and short enough for a table cell.
 * @param {number | null | undefined} ms
 */
export const fmtTime = (ms) => (ms ? new Date(ms).toLocaleString('sv-SE') : '—');

/**
 * Milliseconds, whole.
 * @param {number | null | undefined} x
 */
export const fmtMs = (x) => (x === null || x === undefined ? '—' : `${Math.round(x)}`);

/**
 * @param {unknown} x
 * @param {number} digits
 */
export const fmtNum = (x, digits) => (typeof x === 'number' && Number.isFinite(x) ? x.toFixed(digits) : '—');

/**
 * `{n, mean, sd}` as "mean ± sd"; "—" without values.
 * @param {Sample | null | undefined} s
 */
export const fmtMeanSd = (s, digits = 2) => (s?.n ? `${fmtNum(s.mean, digits)} ± ${fmtNum(s.sd, digits)}` : '—');

/** @param {number} p */
export const fmtP = (p) => (p < 0.001 ? 'p < .001' : `p = ${p.toFixed(3)}`);

/** Degrees of freedom: whole, or to one decimal. @param {number} x */
export const fmtDf = (x) => (Number.isInteger(x) ? String(x) : x.toFixed(1));

/**
 * A repeated-measures ANOVA in APA style, or null when there is none to report (fewer than 2
 * participants rated every model, or no residual variance).
 * @param {RmAnova | null | undefined} a
 */
export function anovaText(a) {
  if (!a || typeof a.p !== 'number') return null;
  return `F(${fmtDf(a.df_conditions)}, ${fmtDf(a.df_error)}) = ${fmtNum(a.f, 2)}, ${fmtP(a.p)}, partial η² = ${fmtNum(a.partial_eta_squared, 2)}`;
}
