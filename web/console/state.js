// @ts-check
// The researcher console's shared state: who is signed in, which study is open, what was last
// read of the studies, and the parts of the page the panels draw into. researcher.js (which
// draws the page and imports the panels) and the panels under console/ all read and write it
// here, in a module that imports nothing, so that no panel has to import researcher.js back.

/** @import { ModelView, ParticipantRewards, StudyOverview, TokenView } from '../types.js' */

/**
 * @typedef {object} ConsoleState
 * @property {string | null} token the researcher token; null when signed out
 * @property {string | null} selected the open study's slug
 * @property {StudyOverview[]} studies as last read
 * @property {TokenView | null} me the token signed in with, as the server describes it
 */

/** @type {ConsoleState} */
export const state = { token: null, selected: null, studies: [], me: null };

/**
 * The console's parts that refresh redraws: `layout` makes the first three, `selectStudy` the
 * rest of them; `detailNumber` is the participant open, `models_` their models as last read
 * and `modelsKey` the finished training jobs they were read after.
 * @typedef {object} ConsoleParts
 * @property {HTMLElement} studies
 * @property {HTMLElement} updated
 * @property {HTMLElement} who
 * @property {HTMLElement} server the render load and the frame cache
 * @property {HTMLElement} audit
 * @property {HTMLElement} study
 * @property {HTMLElement} participants
 * @property {HTMLElement} summary the participants by outcome, those turned away, the pilots
 * @property {HTMLElement} shownCount how many of them the filter shows
 * @property {HTMLElement} jobs
 * @property {HTMLElement} balance
 * @property {HTMLElement} times
 * @property {HTMLElement} detail
 * @property {HTMLElement} models
 * @property {HTMLElement} behaviours the behaviour view: a participant's two rewards' behaviours in one context
 * @property {HTMLElement} plots
 * @property {HTMLElement} analysis
 * @property {HTMLElement} warm the warm-started rounds' priors and models
 * @property {string | undefined} warmKey the training jobs the warm start was read after
 * @property {number | undefined} detailNumber
 * @property {Pick<ModelView, 'round' | 'n_answers'>[] | null} models_
 * @property {string | undefined} modelsKey
 * @property {ParticipantRewards | null} rewards_ the open participant's reward rounds as last read
 */

// Empty until researcher.js's layout() and selectStudy() fill it, before anything reads it.
export const els = /** @type {ConsoleParts} */ ({});
