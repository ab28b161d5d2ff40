// @ts-check
// The pages' words for what the server sends: contexts, states, models, steps and statistics.
// Pure functions (no page needed), so node's unit tests check them.

/** @import { QueryView, RoundInfo, StepSummary, Sample, RmAnova } from './types.js' */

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
    ranking: 'Ranking', done: 'Done',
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
