// @ts-check
// The participant app as its screens share it. The server decides every step (GET
// /api/session/step); a screen renders the step it is given and posts what the participant did.
// Here: the session (its token kept in localStorage per study, so a reload or a lost connection
// resumes where the participant was), the screen on show and what it must undo when the next
// replaces it, the streamed view the query, inspection and behaviour screens share, and how a
// step is completed. The screens are in screens/; app.js hands them to startPage (they import this
// module, so it cannot import them).

import { request, ApiError } from './api.js';
import { h, byId, storage, announcer, cameraPresets, messageOf } from './page.js';
import { unanswered } from './answers.js';
import { RenderView } from './viewer.js';
import { roundTopic } from './format.js';
/**
 * @import { StepView, CurrentStep, CompletionAck, Completion, ParticipantShow, Camera, CameraPreset, FrameMessage, Withdrawal } from './types.js'
 * @import { ViewStatus, CameraMove } from './viewer.js'
 * @import { Child } from './page.js'
 */

export const main = byId('app');
const live = byId('status');
const banner = byId('connection');
const roundInfo = byId('round-info');
const resumeLine = byId('resume-code');
const timeLine = byId('time-left');
const withdrawButton = byId('withdraw');
const withdrawDialog = /** @type {HTMLDialogElement} */ (byId('withdraw-dialog'));
const withdrawError = byId('withdraw-error');

// Withdrawing: asked once more in a dialog, because the erasure cannot be undone.
withdrawButton.addEventListener('click', () => {
  withdrawError.textContent = '';
  withdrawDialog.showModal();
  byId('withdraw-cancel').focus();
});
byId('withdraw-cancel').addEventListener('click', () => withdrawDialog.close());
byId('withdraw-confirm').addEventListener('click', async () => {
  const confirm = /** @type {HTMLButtonElement} */ (byId('withdraw-confirm'));
  confirm.disabled = true;
  try {
    /** @type {Withdrawal} */
    const body = { confirm: true };
    /** @type {CompletionAck} */
    const r = await api('POST', '/api/session/withdraw', body);
    withdrawDialog.close();
    // The erasure takes the session with it: this tab keeps the end page (with its code) to
    // show it again on a reload, and the computer keeps nothing.
    drafts.set(withdrawnKey, JSON.stringify(r.step));
    local.remove(tokenKey);
    render(r.step);
  } catch (e) {
    if (e instanceof ApiError && e.status === 409) { withdrawDialog.close(); return guard(loadStep); }
    withdrawError.textContent = `This did not go through: ${messageOf(e)}. Please try again, or write to the researcher.`;
  } finally {
    confirm.disabled = false;
  }
  return undefined;
});
export const studyTitle = byId('study-title');

const params = new URLSearchParams(location.search);
/** The study's slug, from /join/SLUG (or ?study=); empty when the link has none. */
export const slug = decodeURIComponent(location.pathname.match(/^\/join\/([^/]+)/)?.[1] ?? params.get('study') ?? '');
// An empty ?PROLIFIC_PID= (a template not filled in) counts as no id, not as an invalid one.
export const externalId = params.get('external_id')?.trim() || params.get('PROLIFIC_PID')?.trim() || null;
/** The recruiter's ids of this submission (Prolific's STUDY_ID and SESSION_ID, or generic names),
 * sent with the join so that the submission can be matched to its record. */
export const recruiterIds = {
  study_id: params.get('study_id')?.trim() || params.get('STUDY_ID')?.trim() || undefined,
  session_id: params.get('session_id')?.trim() || params.get('SESSION_ID')?.trim() || undefined,
};
const tokenKey = `attune.session.${slug}`;
/** Where this tab keeps the end page of a withdrawal (the erasure took the session). */
const withdrawnKey = `attune.withdrawn.${slug}`;

const local = storage('localStorage');
/** Drafts of what a participant writes: kept in this tab only (not left on the computer). */
export const drafts = storage('sessionStorage');

/**
 * The stored session: `{token, external_id}` (older pages stored the bare token).
 * @returns {{ token: string, external_id: string | null | undefined } | null}
 */
function storedSession() {
  // A session that has ended lives on in its own tab only (see `endSession`).
  const raw = slug ? local.get(tokenKey) ?? drafts.get(tokenKey) : null;
  if (!raw) return null;
  try {
    const v = JSON.parse(raw);
    if (v && typeof v.token === 'string') return v;
  } catch { /* a bare token */ }
  return { token: raw, external_id: undefined };
}
// A pilot session opened from the console arrives as `#pilot=TOKEN` (a fragment: never sent to a
// server, never in a log): kept as this browser's session of the study, then taken off the address.
const pilotToken = location.hash.match(/^#pilot=([A-Za-z0-9_-]+)$/)?.[1];
if (slug && pilotToken) {
  local.set(tokenKey, JSON.stringify({ token: pilotToken, external_id: null }));
  history.replaceState(null, '', location.pathname + location.search);
}
// On a shared computer the next participant opens their own link: a different external id in the
// URL than the stored session's means a new participant, who joins anew.
/** @type {string | null} */
let token = (() => {
  const s = storedSession();
  if (!s) return null;
  if (externalId && s.external_id !== undefined && s.external_id !== externalId) return null;
  return s.token;
})();

/** The session's token; null before joining. */
export const sessionToken = () => token;

/**
 * Keeps the token of the session just joined, for this study on this browser.
 * @param {string} joined
 */
export function keepSession(joined) {
  token = joined;
  local.set(tokenKey, JSON.stringify({ token, external_id: externalId }));
}

/**
 * The participant's part has ended: their session leaves this computer's storage and stays in
 * this tab only, so a reload of the end page shows it again, while a new tab, a new window or
 * the next person on a lab computer starts anew and never sees it.
 */
export function endSession() {
  const raw = local.get(tokenKey);
  if (!raw) return;
  drafts.set(tokenKey, raw);
  local.remove(tokenKey);
}

/**
 * Starts the next participant on this computer (a lab study): this tab's ended session is
 * forgotten and the join page opened, with the id the researcher chose, if any.
 * @param {string} id
 */
export function nextParticipant(id) {
  drafts.remove(tokenKey);
  local.remove(tokenKey);
  const query = id ? `?external_id=${encodeURIComponent(id)}` : '';
  location.assign(`/join/${encodeURIComponent(slug)}${query}`);
}

export const announce = announcer(live);

/** @param {number} attempt @param {number} delay */
function showBanner(attempt, delay) {
  banner.hidden = false;
  banner.textContent = `Connection lost. Trying again in ${Math.ceil(delay / 1000)} s… Nothing you entered is lost.`;
}
function hideBanner() {
  if (!banner.hidden) announce('Connection restored.');
  banner.hidden = true;
}

/**
 * A request of this session, retried while the connection is down (the banner says so).
 * @param {string} method
 * @param {string} path
 * @param {unknown} [body]
 * @param {AbortSignal} [signal]
 * @returns {Promise<any>} the reply's JSON: the caller names its type
 */
export const api = (method, path, body, signal) => request(method, path, { token, body, signal, onRetry: showBanner, onRecovered: hideBanner });

// ---- the screen on show -----------------------------------------------------------------------

/** Whatever the current screen must undo when the next one replaces it. */
let leave = () => {};
/** @type {string | null} */
let lastKind = null;

/**
 * Sets what the current screen must undo when the next one replaces it (listeners, timers, a
 * stream).
 * @param {() => void} undo
 */
export function whenLeaving(undo) { leave = undo; }

function leaveScreen() {
  leave();
  leave = () => {};
}

/**
 * Replaces the page's content with a screen under a focusable heading.
 * @param {string} title
 * @param {...(Child | Child[])} children
 */
export function screen(title, ...children) {
  const heading = h('h1', { tabindex: '-1' }, title);
  const section = h('section', { class: 'screen' }, heading, ...children);
  main.replaceChildren(section);
  return { section, heading };
}

/**
 * The screens by step kind: each draws its step (the query screen, which loads its query first,
 * returns a promise and focuses its own heading).
 * @typedef {{ [K in StepView['kind']]: (step: Extract<StepView, { kind: K }>, same: boolean) => unknown }} StepScreens
 */

/** @type {Partial<StepScreens>} */
let screens = {};
/** How the page starts (and starts again after an error): given by app.js. */
let start = async () => {};

/**
 * Starts the page: `stepScreens` draw the steps, `begin` joins or resumes the session.
 * @param {StepScreens} stepScreens
 * @param {() => Promise<unknown>} begin
 */
export function startPage(stepScreens, begin) {
  screens = stepScreens;
  start = async () => { await begin(); };
  guard(start);
}

/**
 * Runs an action of a screen: a 409 means the step moved on (another tab, a retried post), so
 * re-read it; a 401 means the session is gone; anything else is shown with a way to retry.
 * @param {() => unknown} action
 */
export async function guard(action) {
  try {
    await action();
  } catch (e) {
    if (e instanceof ApiError && e.status === 409) return loadStep();
    if (e instanceof ApiError && e.status === 401) return sessionLost();
    showError(e);
  }
  return undefined;
}

/** @param {unknown} e */
export function showError(e) {
  leaveScreen();
  const { heading } = screen('Something went wrong',
    h('p', {}, 'The study could not continue: ', h('span', { class: 'error-text' }, messageOf(e))),
    h('p', {}, 'Your answers so far are saved. Try again, or contact the researcher if this keeps happening.'),
    h('button', { class: 'primary', onclick: () => guard(start) }, 'Try again'));
  heading.focus();
}

/**
 * Shows the end page of a withdrawal made in this tab, if there was one (a reload after it: the
 * erasure took the session, so there is nothing to ask the server).
 * @returns {boolean} whether there was one
 */
export function showWithdrawal() {
  const withdrawn = drafts.get(withdrawnKey);
  if (!withdrawn) return false;
  try {
    render(JSON.parse(withdrawn));
    return true;
  } catch {
    drafts.remove(withdrawnKey);
    return false;
  }
}

/** The server does not know this session any more: forget it, and offer a new one (or show the
 * end page of a withdrawal made in this tab, whose erasure took the session). */
export function sessionLost() {
  local.remove(tokenKey);
  drafts.remove(tokenKey);
  token = null;
  dropView();
  if (showWithdrawal()) return;
  const { heading } = screen('Your session was not found',
    h('p', {}, 'The server does not know this browser\'s session any more (it may have been reset).'),
    h('button', { class: 'primary', onclick: () => guard(start) }, 'Start a new session'));
  heading.focus();
}

export async function loadStep() {
  /** @type {CurrentStep} */
  const v = await api('GET', '/api/session/step');
  render(v.step);
}

/**
 * Shows a step: the last screen undone, the step marked on <body> (`data-step`, what styles and
 * the browser test go by), and its screen drawn.
 * @param {StepView} step
 */
export function render(step) {
  leaveScreen();
  const same = lastKind === step.kind;
  lastKind = step.kind;
  if ('round' in step && step.round) {
    roundInfo.textContent = `Round ${step.round.number} of ${step.round.of}: ${roundTopic(step.round)}`;
  } else roundInfo.textContent = '';
  document.body.dataset.step = step.kind;
  watchTime(step);
  // Withdrawing is offered from consent on (before, "I do not agree" says it) until nothing is
  // left to erase.
  withdrawButton.hidden = step.kind === 'consent' || (step.kind === 'done' && (step.outcome === 'withdrawn' || step.outcome === 'declined'));
  resumeLine.hidden = !step.resume_code;
  resumeLine.textContent = step.resume_code
    ? `Your resume code is ${step.resume_code}. To continue on another device, open your study link there and enter it.`
    : '';
  // A step this page does not know (the server is newer) has no screen.
  const draw = /** @type {Record<string, ((step: StepView, same: boolean) => unknown) | undefined>} */ (screens)[step.kind];
  if (!draw) return showError(new Error(`this page does not know the step “${step.kind}”; reload to update it`));
  const drawn = draw(step, same);
  // The query screen loads its states first and focuses its own heading when drawn.
  if (!(drawn instanceof Promise)) main.querySelector('h1')?.focus();
  return undefined;
}

/** @type {ReturnType<typeof setInterval> | undefined} */
let clock;

/**
 * For a study with a time limit: says how long is left once the warning time is reached, and
 * when the time is up asks the server for the step (which ends the study) unless a query is on
 * show, whose answer is still taken.
 * @param {StepView} step
 */
function watchTime(step) {
  clearInterval(clock);
  timeLine.hidden = true;
  if (step.time_left_ms == null || step.kind === 'done') return;
  const deadline = Date.now() + step.time_left_ms;
  const warnFrom = deadline - (step.warning_ms ?? 0);
  /** @param {string} text */
  const say = (text) => { if (timeLine.textContent !== text) timeLine.textContent = text; timeLine.hidden = false; };
  const tick = () => {
    const left = deadline - Date.now();
    if (Date.now() < warnFrom) return;
    if (left > 60_000) return say(`About ${Math.ceil(left / 60_000)} minutes left in this study.`);
    if (left > 0) return say('Less than a minute left in this study.');
    clearInterval(clock);
    if (step.kind === 'query' || step.kind === 'reward_query') return say('The time is up: give this answer, and the study ends.');
    say('The time is up.');
    return guard(loadStep);
  };
  tick();
  clock = setInterval(tick, 1000);
}

/**
 * Posts a step completion and renders the step the server answers with. `at` (the step's key
 * as the server gave it) makes a re-sent completion (api.js retries after a lost response)
 * recognisable: the server acknowledges it again instead of applying it to the next step of the
 * same kind. A 409 means the step moved on (re-read it), a 401 that the session is gone; any
 * other refusal is shown beside the button and what was entered stays. `onDone` runs once the
 * completion is stored.
 * @param {HTMLButtonElement} button
 * @param {StepView} step
 * @param {Completion} body
 * @param {() => void} [onDone]
 */
export async function complete(button, step, body, onDone) {
  const actions = /** @type {Element} */ (button.closest('.actions') ?? button.parentElement);
  let error = actions.previousElementSibling?.matches('.error-text[role="alert"]') ? actions.previousElementSibling : null;
  if (!error) {
    error = h('p', { class: 'error-text', role: 'alert' });
    actions.before(error);
  }
  error.textContent = '';
  button.disabled = true;
  button.setAttribute('aria-busy', 'true');
  /** @type {CompletionAck} */
  let r;
  try {
    /** @type {Completion} */
    const sent = step.at ? { ...body, at: step.at } : body;
    r = await api('POST', '/api/session/steps', sent);
  } catch (e) {
    button.disabled = false;
    button.removeAttribute('aria-busy');
    if (e instanceof ApiError && e.status === 409) return guard(loadStep);
    if (e instanceof ApiError && e.status === 401) return sessionLost();
    error.textContent = `This could not be saved: ${messageOf(e)}. What you entered is still here; try again, or contact the researcher if this keeps happening.`;
    return undefined;
  }
  onDone?.();
  render(r.step);
  return undefined;
}

/**
 * The values chosen on a page of rating scales (radio groups `NAME-i` in fieldsets `fs-i`), or
 * null after `error` says which are missing (`ask` words it) and the first of them has the focus.
 * @param {string} name
 * @param {number} count
 * @param {HTMLElement} error
 * @param {(missing: number[]) => string} ask
 * @returns {number[] | null}
 */
export function chosenValues(name, count, error, ask) {
  const values = Array.from({ length: count }, (_, i) => Number(/** @type {HTMLInputElement | null} */ (main.querySelector(`input[name="${name}-${i}"]:checked`))?.value ?? NaN));
  const missing = unanswered(values);
  if (missing.length) {
    error.textContent = ask(missing);
    /** @type {HTMLElement | null} */ (main.querySelector(`#fs-${missing[0]} input`))?.focus();
    return null;
  }
  return values;
}

// ---- keys and pointers ----------------------------------------------------------------------

/** Whether the main pointer is a finger (a phone or tablet): hints say "tap", not which key. */
export const touchScreen = () => window.matchMedia?.('(pointer: coarse)').matches ?? false;

/**
 * Listens to the keys pressed on the page, but not those typed into a field or pressed with a
 * modifier; returns the function that stops listening.
 * @param {(e: KeyboardEvent) => void} handler
 */
export function keyDown(handler) {
  /** @param {KeyboardEvent} e */
  const wrapped = (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const target = /** @type {Partial<Element>} */ (e.target);
    if (target.closest?.('input, textarea, select, [contenteditable]')) return;
    // Space on a focused button, link or summary presses it: leave it to the browser.
    if (e.key === ' ' && target.closest?.('button, summary, a')) return;
    handler(e);
  };
  document.addEventListener('keydown', wrapped);
  return () => document.removeEventListener('keydown', wrapped);
}

// ---- the streamed view, shared by the query, inspection and behaviour screens ---------------

/** @type {RenderView<ParticipantShow> | null} */
let view = null;
/** What the screen on show wants to hear from the shared view. */
export const viewListeners = {
  /** @type {((meta: FrameMessage, key: string | undefined) => void) | null} */
  frame: null,
  /** @type {((status: ViewStatus | 'error', message: string) => void) | null} */
  status: null,
  /** @type {((camera: Camera | { preset: CameraPreset }, how: CameraMove) => void) | null} */
  camera: null,
  /** @type {((show: ParticipantShow) => string | null) | null} */
  describe: null,
  /** Every change of the camera by the participant, while dragging too (the behaviour player
   *  leaves its loaded frames for the live view as soon as the camera moves).
   * @type {((camera: Camera) => void) | null} */
  move: null,
};

/** The view, kept across screens so that the stream stays open between queries. */
export function sharedView() {
  if (!view) {
    view = new RenderView({
      token,
      label: 'Robot scene',
      describe: (show) => viewListeners.describe?.(show) ?? 'The robot scene',
      onFrame: (m, key) => viewListeners.frame?.(m, key),
      onStatus: (s, msg) => viewListeners.status?.(s, msg),
      onCamera: (c, how) => viewListeners.camera?.(c, how),
      onMove: (c) => viewListeners.move?.(c),
    });
  }
  return view;
}

/** Closes the shared view: the study is over, or the session is gone. */
export function dropView() {
  view?.destroy();
  view = null;
}

/** @param {(preset: CameraPreset) => void} onPreset */
export const presetButtons = (onPreset) => cameraPresets(onPreset, { label: 'Camera', className: 'toolbar presets' });
