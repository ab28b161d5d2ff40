// The participant app. The server decides every step (GET /api/session/step); this file renders
// the step it is given and posts what the participant did. The session token is kept in
// localStorage per study, so a reload (or a lost connection) resumes where the participant was.

import { request, readEvents, ApiError, h, backoff } from './api.js';
import { RenderView } from './viewer.js';

const main = document.getElementById('app');
const live = document.getElementById('status');
const banner = document.getElementById('connection');
const roundInfo = document.getElementById('round-info');
const studyTitle = document.getElementById('study-title');

const params = new URLSearchParams(location.search);
const slug = decodeURIComponent(location.pathname.match(/^\/join\/([^/]+)/)?.[1] ?? params.get('study') ?? '');
// An empty ?PROLIFIC_PID= (a template not filled in) counts as no id, not as an invalid one.
const externalId = params.get('external_id')?.trim() || params.get('PROLIFIC_PID')?.trim() || null;
const tokenKey = `attune.session.${slug}`;

/** Web storage that may be blocked (private modes, strict cookie settings throw on access):
 *  falls back to memory for this page's lifetime, so the study still runs, only without resuming
 *  after a reload. */
function storage(kind) {
  const memory = new Map();
  const area = () => { try { return window[kind]; } catch { return null; } };
  return {
    get(key) { try { const v = area()?.getItem(key); if (v !== null && v !== undefined) return v; } catch { /* blocked */ } return memory.get(key) ?? null; },
    set(key, value) { memory.set(key, value); try { area()?.setItem(key, value); } catch { /* blocked or full */ } },
    remove(key) { memory.delete(key); try { area()?.removeItem(key); } catch { /* blocked */ } },
  };
}
const local = storage('localStorage');
const drafts = storage('sessionStorage');

/** The stored session: `{token, external_id}` (older pages stored the bare token). */
function storedSession() {
  const raw = slug ? local.get(tokenKey) : null;
  if (!raw) return null;
  try {
    const v = JSON.parse(raw);
    if (v && typeof v.token === 'string') return v;
  } catch { /* a bare token */ }
  return { token: raw, external_id: undefined };
}
// On a shared computer the next participant opens their own link: a different external id in the
// URL than the stored session's means a new participant, who joins anew.
let token = (() => {
  const s = storedSession();
  if (!s) return null;
  if (externalId && s.external_id !== undefined && s.external_id !== externalId) return null;
  return s.token;
})();

/** Whatever the current screen must undo when the next one replaces it. */
let leave = () => {};
let lastKind = null;

const CONTEXT_LABELS = { heat: 'Stove heat', weight: 'Block weight', fullness: 'Cup fullness', sharpness: 'Utensil sharpness' };
const QUESTIONNAIRES = {
  sus: { title: 'System Usability Scale', intro: 'How much do you agree with each statement about the query screen you just used?' },
  nasa_tlx: { title: 'Workload (NASA-TLX)', intro: 'Rate the task you just did on each scale, from 0 (very low) to 20 (very high). One scale runs the other way: for Performance, 0 means perfect and 20 means failure.' },
};
const AGREE_5 = ['Strongly disagree', 'Disagree', 'Neutral', 'Agree', 'Strongly agree'];

function announce(text) {
  // Clearing first makes screen readers repeat a message that is the same as the last one.
  live.textContent = '';
  setTimeout(() => { live.textContent = text; }, 30);
}

function showBanner(attempt, delay) {
  banner.hidden = false;
  banner.textContent = `Connection lost. Trying again in ${Math.ceil(delay / 1000)} s… Nothing you entered is lost.`;
}
function hideBanner() {
  if (!banner.hidden) announce('Connection restored.');
  banner.hidden = true;
}

const api = (method, path, body) => request(method, path, { token, body, onRetry: showBanner, onRecovered: hideBanner });

/** Runs an action of a screen: a 409 means the step moved on (another tab, a retried post), so
 *  re-read it; a 401 means the session is gone; anything else is shown with a way to retry. */
async function guard(action) {
  try {
    await action();
  } catch (e) {
    if (e instanceof ApiError && e.status === 409) return loadStep();
    if (e instanceof ApiError && e.status === 401) return sessionLost();
    showError(e);
  }
}

function screen(title, ...children) {
  const heading = h('h1', { tabindex: '-1' }, title);
  const section = h('section', { class: 'screen' }, heading, ...children);
  main.replaceChildren(section);
  return { section, heading };
}

function showError(e) {
  leave();
  leave = () => {};
  const { heading } = screen('Something went wrong',
    h('p', {}, 'The study could not continue: ', h('span', { class: 'error-text' }, e.message ?? String(e))),
    h('p', {}, 'Your answers so far are saved. Try again, or contact the researcher if this keeps happening.'),
    h('button', { class: 'primary', onclick: () => guard(start) }, 'Try again'));
  heading.focus();
}

function sessionLost() {
  local.remove(tokenKey);
  token = null;
  view?.destroy();
  view = null;
  const { heading } = screen('Your session was not found',
    h('p', {}, 'The server does not know this browser\'s session any more (it may have been reset).'),
    h('button', { class: 'primary', onclick: () => guard(start) }, 'Start a new session'));
  heading.focus();
}

/**
 * The kind of device this is, in the protocol's words: a mouse or trackpad makes a desktop (a
 * laptop with a touch screen too); a touch screen alone is a phone when its shorter side is under
 * 600 CSS pixels, else a tablet.
 * @returns {'desktop' | 'tablet' | 'phone'}
 */
function deviceClass() {
  const media = (q) => window.matchMedia?.(q).matches ?? false;
  if (!media('(pointer: coarse)')) return 'desktop';
  return Math.min(window.screen.width, window.screen.height) < 600 ? 'phone' : 'tablet';
}
const DEVICE_NAMES = { desktop: 'a desktop or laptop computer', tablet: 'a tablet', phone: 'a phone' };

/** The page for a device the study does not accept: before consent, and nothing is stored. */
function wrongDevice(device, instead) {
  const link = h('input', { id: 'study-link', readonly: true, value: location.href, 'aria-describedby': 'study-link-help' });
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { onclick: async () => {
    try { await navigator.clipboard.writeText(location.href); copied.textContent = 'Copied.'; } catch { link.select(); copied.textContent = 'Selected: copy it with your device\'s copy command.'; }
  } }, 'Copy the link');
  document.body.dataset.step = 'wrong-device';
  const { heading } = screen('Please use another device for this study',
    h('p', { class: 'lead' }, `You opened this study on ${DEVICE_NAMES[device] ?? 'this device'}. The researchers set it up for ${instead}.`),
    h('p', {}, `Please open the same link on ${instead}. You have not started the study, and nothing about you has been recorded.`),
    h('div', { class: 'inline-form' }, h('label', { for: 'study-link' }, 'The study link'), link, copy, copied),
    h('p', { class: 'hint', id: 'study-link-help' }, 'If you came from a recruiting platform, you can also open the study again from there on the other device.'));
  heading.focus();
}

async function start() {
  if (!slug) return noStudy();
  if (!token) {
    const device = deviceClass();
    let joined;
    try {
      // Which devices may join is checked before joining: a participant on another one is told
      // so here, before consent, and the server never hears of them.
      const info = await api('GET', `/api/studies/${encodeURIComponent(slug)}`);
      studyTitle.textContent = info.title;
      if (!info.devices.includes(device)) return wrongDevice(device, info.devices_in_words);
      const screenSize = { width: Math.round(window.screen.width), height: Math.round(window.screen.height), dpr: window.devicePixelRatio || 1 };
      joined = await api('POST', `/api/studies/${encodeURIComponent(slug)}/join`, { ...(externalId ? { external_id: externalId } : {}), device, screen: screenSize });
    } catch (e) {
      if (e instanceof ApiError && e.status === 404) return noStudy(`There is no study called “${slug}”.`);
      // The protocol changed between the two requests (a restart): ask again what it accepts.
      if (e instanceof ApiError && e.body?.error === 'device_not_accepted') return wrongDevice(device, (await api('GET', `/api/studies/${encodeURIComponent(slug)}`)).devices_in_words);
      throw e;
    }
    token = joined.token;
    local.set(tokenKey, JSON.stringify({ token, external_id: externalId }));
  }
  await loadStep();
}

function noStudy(problem) {
  const input = h('input', { id: 'study-slug', name: 'study', autocomplete: 'off', required: true });
  const { heading } = screen('Welcome to attune',
    problem ? h('p', { class: 'error-text', role: 'alert' }, problem) : '',
    h('p', {}, 'Please open the link the researcher gave you. It looks like …/join/STUDY.'),
    h('form', { class: 'inline-form', onsubmit: (e) => { e.preventDefault(); location.href = `/join/${encodeURIComponent(input.value.trim())}${location.search}`; } },
      h('label', { for: 'study-slug' }, 'Study code'), input, h('button', { class: 'primary', type: 'submit' }, 'Open')));
  heading.focus();
}

async function loadStep() {
  const v = await api('GET', '/api/session/step');
  render(v.step);
}

function render(step) {
  leave();
  leave = () => {};
  const same = lastKind === step.kind;
  lastKind = step.kind;
  if (step.round) {
    roundInfo.textContent = `Round ${step.round.number} of ${step.round.of}: ${step.round.feature_name}`;
  } else roundInfo.textContent = '';
  document.body.dataset.step = step.kind;
  const draw = SCREENS[step.kind];
  if (!draw) return showError(new Error(`this page does not know the step “${step.kind}”; reload to update it`));
  const drawn = draw(step, same);
  // The query screen loads its states first and focuses its own heading when drawn.
  if (!(drawn instanceof Promise)) main.querySelector('h1')?.focus();
}

/** Posts a step completion and renders the step the server answers with. `at` (the step's key
 *  as the server gave it) makes a re-sent completion (api.js retries after a lost response)
 *  recognisable: the server acknowledges it again instead of applying it to the next step of the
 *  same kind. A 409 means the step moved on (re-read it), a 401 that the session is gone; any
 *  other refusal is shown beside the button and what was entered stays. `onDone` runs once the
 *  completion is stored. */
async function complete(button, step, body, onDone) {
  const actions = button.closest('.actions') ?? button.parentElement;
  let error = actions.previousElementSibling?.matches('.error-text[role="alert"]') ? actions.previousElementSibling : null;
  if (!error) {
    error = h('p', { class: 'error-text', role: 'alert' });
    actions.before(error);
  }
  error.textContent = '';
  button.disabled = true;
  button.setAttribute('aria-busy', 'true');
  let r;
  try {
    r = await api('POST', '/api/session/steps', step.at ? { ...body, at: step.at } : body);
  } catch (e) {
    button.disabled = false;
    button.removeAttribute('aria-busy');
    if (e instanceof ApiError && e.status === 409) return guard(loadStep);
    if (e instanceof ApiError && e.status === 401) return sessionLost();
    error.textContent = `This could not be saved: ${e.message ?? e}. What you entered is still here; try again, or contact the researcher if this keeps happening.`;
    return undefined;
  }
  onDone?.();
  render(r.step);
  return undefined;
}

// ---- consent and instructions -----------------------------------------------------------------

function consent(step) {
  studyTitle.textContent = step.title;
  const box = h('input', { type: 'checkbox', id: 'agree' });
  const go = h('button', { class: 'primary', disabled: true }, 'Start the study');
  box.addEventListener('change', () => { go.disabled = !box.checked; });
  go.addEventListener('click', () => complete(go, step, { kind: 'consent' }));
  screen(step.title,
    h('p', { class: 'lead' }, 'Welcome, and thank you for taking part. You will teach a robot arm what you prefer by comparing pairs of robot positions.'),
    h('div', { class: 'card', 'aria-label': 'Consent information', role: 'region' }, h('h2', {}, 'Before you start'), h('p', {}, step.text)),
    h('p', { class: 'check' }, box, h('label', { for: 'agree' }, 'I have read the information above and agree to take part.')),
    h('div', { class: 'actions' }, go));
}

function instructions(step) {
  const last = step.page + 1 === step.pages;
  const go = h('button', { class: 'primary' }, last ? 'I understand, begin' : 'Next page');
  go.addEventListener('click', () => complete(go, step, { kind: 'instructions' }));
  screen(`Instructions${step.pages > 1 ? ` (page ${step.page + 1} of ${step.pages})` : ''}`,
    h('p', { class: 'lead' }, step.text),
    h('div', { class: 'instructions-grid' }, step.example ? workedExample(step.example) : '', last ? controlsHelp() : ''),
    h('div', { class: 'actions' }, go));
}

function workedExample(ex) {
  const sketch = exampleSketch(ex);
  return h('section', { class: 'card example', 'aria-labelledby': 'example-title' },
    h('h2', { id: 'example-title' }, 'Worked example'),
    sketch ? [h('div', { class: 'example-pair' }, sketch(1), sketch(2)),
      h('p', { class: 'hint' }, 'A sketch from above. In the study you see the robot in 3-D, one state at a time.')] : '',
    h('p', {}, ex.text));
}

// Sketches of what the worked example can be about, seen from above: what the robot carries (the
// environment) at (x, y), and the thing the feature measures the distance to, centred at (70, 62).
const EXAMPLE_OBJECTS = {
  utensil: (x, y) => `<g transform="translate(${x - 22},${y - 4})"><rect width="34" height="8" rx="4" fill="#37474f"/><ellipse cx="40" cy="4" rx="9" ry="6" fill="#37474f"/></g>`,
  cup: (x, y) => `<rect x="${x + 7}" y="${y - 3}" width="9" height="6" rx="2" fill="#5d4037"/><circle cx="${x}" cy="${y}" r="10" fill="#fafafa" stroke="#5d4037" stroke-width="3"/><circle cx="${x}" cy="${y}" r="6" fill="#8d6e63"/>`,
  block: (x, y) => `<rect x="${x - 10}" y="${y - 10}" width="20" height="20" rx="2" fill="#6d4c41"/>`,
};
const EXAMPLE_TARGETS = {
  stove: (hot) => `<circle cx="70" cy="62" r="24" fill="${hot ? '#c62828' : '#757575'}"/><circle cx="70" cy="62" r="14" fill="${hot ? '#ef6c00' : '#9e9e9e'}"/>`,
  laptop: () => '<rect x="42" y="44" width="56" height="36" rx="3" fill="#90a4ae" stroke="#455a64"/><rect x="42" y="40" width="56" height="6" rx="2" fill="#263238"/>',
  human: () => '<ellipse cx="70" cy="64" rx="28" ry="12" fill="#8e6c8a"/><circle cx="70" cy="62" r="11" fill="#d7b19d" stroke="#5d4037"/>',
};
const TARGET_NAMES = { stove: 'stove', laptop: 'laptop', human: 'person' };

/** The sketch of the protocol's example, or null when there is none that would match its text:
 *  only the environments and features above, and only where the text has State 1 close to the
 *  thing and State 2 far from it (a sketch that contradicted the text would mislead). */
function exampleSketch(ex) {
  const object = EXAMPLE_OBJECTS[ex.environment];
  const target = EXAMPLE_TARGETS[ex.feature];
  const text = ex.text ?? '';
  if (!object || !target) return null;
  if (!/State 1[^.;]*\b(above|over|near|close|next to|beside)\b/i.test(text) || !/State 2[^.;]*\b(far|away)\b/i.test(text)) return null;
  const hot = ex.feature === 'stove' && /\bhot\b/i.test(text);
  const targetName = ex.feature === 'stove' && hot ? 'hot stove' : TARGET_NAMES[ex.feature];
  return (which) => {
    const [x, y] = which === 1 ? [76, 58] : [160, 30];
    const svg = `<svg viewBox="0 0 200 120" role="img" aria-label="State ${which}: the ${ex.environment} is ${which === 1 ? `right above the ${targetName}` : `far from the ${targetName}`}">
    <rect x="4" y="4" width="192" height="112" rx="8" fill="#f1ede4" stroke="#8a7f6a"/>
    ${target(hot)}
    <text x="70" y="104" text-anchor="middle" font-size="11" fill="#1d1d1d">${targetName}</text>
    ${object(x, y)}
    <text x="${x}" y="${y - 14}" text-anchor="middle" font-size="11" fill="#1d1d1d">${ex.environment}</text>
  </svg>`;
    const fig = h('figure', { class: `example-state state-${which}` });
    fig.innerHTML = svg;
    fig.append(h('figcaption', {}, `State ${which}`));
    return fig;
  };
}

function controlsHelp() {
  return h('section', { class: 'card', 'aria-labelledby': 'controls-title' },
    h('h2', { id: 'controls-title' }, 'How the query screen works'),
    h('ul', {},
      h('li', {}, 'You see one state at a time. Switch with the buttons, or press ', h('kbd', {}, '1'), ' / ', h('kbd', {}, '2'), ' to show State 1 or State 2 and ', h('kbd', {}, 'Space'), ' to toggle.'),
      h('li', {}, 'Drag the picture to turn the scene (with a finger on a touch screen), scroll or pinch to zoom, or use the Front / Side / Top buttons.'),
      h('li', {}, 'Look at both states, then answer with the buttons or the keys ', h('kbd', {}, 'A'), ' State 1, ', h('kbd', {}, 'S'), ' equal, ', h('kbd', {}, 'D'), ' State 2.')));
}

// ---- the written preference -------------------------------------------------------------------

function preference(step) {
  // The draft survives a reload or an error in this tab (sessionStorage: not left on the computer).
  const draftKey = `attune.draft.${slug}.${step.at ?? step.round.id}`;
  const area = h('textarea', { id: 'preference-text', rows: 6, maxlength: 5000, 'aria-describedby': 'preference-help preference-count' });
  area.value = drafts.get(draftKey) ?? '';
  const count = h('span', { id: 'preference-count', class: 'hint' });
  const go = h('button', { class: 'primary' }, 'Continue');
  const changed = () => {
    go.disabled = !area.value.trim();
    count.textContent = `${area.value.length} / 5000 characters`;
  };
  area.addEventListener('input', () => { drafts.set(draftKey, area.value); changed(); });
  changed();
  go.addEventListener('click', () => complete(go, step, { kind: 'preference', text: area.value }, () => drafts.remove(draftKey)));
  screen(`Round ${step.round.number} of ${step.round.of}: your preference`,
    h('p', { class: 'lead', id: 'preference-help' }, `In this round you teach the robot about the ${step.round.feature_name}. Before the queries, describe in a few sentences what you prefer. There are no wrong answers.`),
    h('label', { for: 'preference-text', class: 'big-label' }, step.prompt),
    area, count,
    h('div', { class: 'actions' }, go));
}

// ---- the streamed view, shared by the query and inspection screens --------------------------

let view = null;
const viewListeners = { frame: null, status: null, camera: null, describe: null };
function sharedView() {
  if (!view) {
    view = new RenderView({
      token,
      label: 'Robot scene',
      describe: (show) => viewListeners.describe?.(show) ?? 'The robot scene',
      onFrame: (m, key) => viewListeners.frame?.(m, key),
      onStatus: (s, msg) => viewListeners.status?.(s, msg),
      onCamera: (c, how) => viewListeners.camera?.(c, how),
    });
  }
  return view;
}

function presetButtons(onPreset) {
  return h('div', { class: 'toolbar presets', role: 'group', 'aria-label': 'Camera' },
    h('span', { class: 'toolbar-label' }, 'Camera'),
    ...['front', 'side', 'top'].map((p) => h('button', { class: 'small', onclick: () => onPreset(p) }, p[0].toUpperCase() + p.slice(1))));
}

/** Whether the main pointer is a finger (a phone or tablet): hints say "tap", not which key. */
const touchScreen = () => window.matchMedia?.('(pointer: coarse)').matches ?? false;

function keyDown(handler) {
  const wrapped = (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    if (e.target.closest?.('input, textarea, select, [contenteditable]')) return;
    // Space on a focused button, link or summary presses it: leave it to the browser.
    if (e.key === ' ' && e.target.closest?.('button, summary, a')) return;
    handler(e);
  };
  document.addEventListener('keydown', wrapped);
  return () => document.removeEventListener('keydown', wrapped);
}

// ---- the query screen -------------------------------------------------------------------------

/** The text alternative of a frame of one of a query's states: which state of which query, the
 *  scene, and the state's context value (a state's two context values come last; the first is
 *  always stove heat, so a round about heat reads the first, any other round the second). */
function describeState(q, round, which) {
  const name = contextLabel({ context: q.context ?? round?.context });
  const state = q.states?.[which - 1];
  const value = Array.isArray(state) && state.length >= 2 ? state[state.length - (q.context === 'heat' ? 2 : 1)] : undefined;
  const scene = q.environment ?? round?.environment;
  return `State ${which} of query ${q.index + 1} of ${q.total}: the robot${scene ? ` in the ${scene} scene` : ''}`
    + `${typeof value === 'number' ? `, ${name.toLowerCase()} ${value.toFixed(2)}` : ''}.`;
}

async function queryScreen(step, same) {
  // The step already says i of N; the query route gives the states and marks the query served.
  const q = await api('GET', '/api/session/query').catch((e) => { guard(() => { throw e; }); return null; });
  if (!q) return;
  const v = sharedView();
  const events = [];
  let t0 = performance.now();
  const t = () => Math.round(performance.now() - t0);
  const log = (e) => { if (events.length < 1000) events.push({ ...e, t_ms: t() }); };
  let which = 1;
  const seen = { 1: false, 2: false };
  let busy = false;
  let waitedTooLong = false;

  const badge = h('div', { class: 'state-badge', 'aria-live': 'polite' });
  const viewBox = h('div', { class: 'view-frame' }, v.element, badge);
  const show1 = h('button', { class: 'state-btn state-1', onclick: () => select(1, 'button') }, 'Show State 1 ', h('kbd', {}, '1'));
  const show2 = h('button', { class: 'state-btn state-2', onclick: () => select(2, 'button') }, 'Show State 2 ', h('kbd', {}, '2'));
  const toggle = h('button', { class: 'state-btn', onclick: () => select(which === 1 ? 2 : 1, 'toggle-button') }, 'Switch ', h('kbd', {}, 'Space'));
  const answers = [
    ['state1', 'State 1', 'A', 'state-1'],
    ['equal', 'States are equal', 'S', 'equal'],
    ['state2', 'State 2', 'D', 'state-2'],
  ].map(([value, text, key, cls]) => h('button', { class: `answer ${cls}`, dataset: { answer: value }, onclick: () => submit(value, 'button') }, text, ' ', h('kbd', {}, key)));
  const hint = h('p', { class: 'hint', id: 'answer-hint', 'aria-live': 'polite' });
  const progress = h('progress', { max: q.total, value: q.index, 'aria-labelledby': 'progress-label' });
  const progressLabel = h('span', { id: 'progress-label', class: 'hint' }, `${q.index} of ${q.total} answered`);

  const { heading } = screen(`Query ${q.index + 1} of ${q.total}`);
  heading.id = 'query-count';
  heading.classList.add('query-count');
  main.querySelector('.screen').classList.add('query-screen');
  // One grid, its parts in reading order (the question, the picture, which state, the answers);
  // style.css places them: the picture left and the question and answers right on a landscape
  // screen, one column on a phone or a portrait tablet, with the answers right under the picture.
  main.querySelector('.screen').append(h('div', { class: 'query-grid' },
      h('div', { class: 'progress-row' }, progressLabel, progress),
      h('div', { class: 'card prompt' }, h('h2', {}, 'The question'), h('p', { id: 'query-prompt' }, q.prompt)),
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
    viewBox.dataset.state = which;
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
    else hint.textContent = touchScreen() ? 'Which state respects the feature better? Tap your answer.' : 'Which state respects the feature better? Answer with A, S or D.';
  }
  function select(n, via) {
    if (n !== which) log({ kind: 'show', which: n, via });
    which = n;
    if (!gating()) seen[n] = true;
    v.setShow({ kind: 'state', which: n });
    refresh();
  }
  async function submit(answer, via) {
    if (busy) return;
    if (!canAnswer()) { refresh(); announce(hint.textContent); return; }
    busy = true;
    refresh();
    log({ kind: 'answer', answer, via });
    const body = { round: q.round, index: q.index, answer, client_ms: t(), events };
    // busy stays set once the answer is stored: this screen is being replaced, and a second
    // click in between must not post again.
    await guard(async () => {
      try {
        const r = await api('POST', '/api/session/answer', body);
        announce(`Answer saved.${r.step.kind === 'query' ? ` Query ${r.step.index + 1} of ${r.step.total}.` : ''}`);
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
  viewListeners.camera = (c, how) => log(how === 'preset' ? { kind: 'preset', preset: c.preset } : { kind: 'camera', how, ...c });
  viewListeners.describe = (show) => show.kind === 'state' ? describeState(q, step.round, show.which) : null;
  const patience = setTimeout(() => { waitedTooLong = true; refresh(); }, 10000);
  const unbind = keyDown((e) => {
    const k = e.key.toLowerCase();
    if (e.key === '1' || e.key === '2') { e.preventDefault(); select(Number(e.key), 'key'); }
    else if (e.key === ' ') { e.preventDefault(); if (!e.repeat) select(which === 1 ? 2 : 1, 'key'); }
    else if (k === 'a' || k === 's' || k === 'd') {
      e.preventDefault();
      // A held key repeats: it must not answer the next query as well.
      if (!e.repeat) submit({ a: 'state1', s: 'equal', d: 'state2' }[k], 'key');
    }
  });
  leave = () => { unbind(); clearTimeout(patience); viewListeners.frame = viewListeners.status = viewListeners.camera = viewListeners.describe = null; };
  t0 = performance.now();
  // Frames (and errors) of the previous query carry the same view key as this one's states:
  // only what is asked for from now on counts as seen.
  v.reset();
  select(1, 'start');
  heading.focus();
  return heading;
}

// ---- questionnaires ---------------------------------------------------------------------------

function questionnaire(step) {
  const meta = QUESTIONNAIRES[step.questionnaire] ?? { title: step.questionnaire, intro: '' };
  const n = step.max - step.min + 1;
  const items = step.items.map((text, i) => {
    const name = `item-${i}`;
    const ends = step.questionnaire === 'nasa_tlx'
      ? (text.startsWith('Performance') ? ['perfect', 'failure'] : ['very low', 'very high'])
      : [AGREE_5[0], AGREE_5[4]];
    const tiles = [];
    for (let v = step.min; v <= step.max; v++) {
      const label = n === 5 ? AGREE_5[v - step.min] : String(v);
      tiles.push(h('label', { class: `tile${n > 7 ? ' narrow' : ''}` },
        h('input', { type: 'radio', name, value: v, 'aria-label': n === 5 ? `${v}: ${label}` : `${v}${v === step.min ? ` (${ends[0]})` : v === step.max ? ` (${ends[1]})` : ''}` }),
        h('span', {}, n === 5 ? h('span', {}, h('b', {}, v), h('small', {}, label)) : String(v))));
    }
    return h('fieldset', { class: 'item', id: `fs-${i}` },
      h('legend', {}, h('span', { class: 'item-number' }, `${i + 1}.`), ' ', text,
        step.questionnaire === 'nasa_tlx' && text.startsWith('Performance') ? h('span', { class: 'hint' }, ' (0 = perfect, 20 = failure)') : ''),
      h('div', { class: 'scale' }, h('div', { class: 'tiles' }, ...tiles)),
      n > 7 ? h('div', { class: 'ends', 'aria-hidden': 'true' }, h('span', {}, `${step.min} = ${ends[0]}`), h('span', {}, `${step.max} = ${ends[1]}`)) : '');
  });
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary' }, 'Continue');
  go.addEventListener('click', () => {
    const values = step.items.map((_, i) => Number(main.querySelector(`input[name="item-${i}"]:checked`)?.value ?? NaN));
    const missing = values.map((v, i) => (Number.isNaN(v) ? i : -1)).filter((i) => i >= 0);
    if (missing.length) {
      error.textContent = `Please answer item${missing.length > 1 ? 's' : ''} ${missing.map((i) => i + 1).join(', ')}.`;
      main.querySelector(`#fs-${missing[0]} input`)?.focus();
      return;
    }
    complete(go, step, { kind: 'questionnaire', values });
  });
  screen(meta.title, h('p', { class: 'lead' }, meta.intro), h('form', { class: 'questionnaire', onsubmit: (e) => e.preventDefault() }, ...items), error, h('div', { class: 'actions' }, go));
}

// ---- the break while models train -------------------------------------------------------------

/** After this long on the break, the participant is told that something is holding it up. */
const BREAK_PATIENCE_MS = 5 * 60_000;
const sleep = (ms, signal) => new Promise((resolve) => {
  const t = setTimeout(resolve, ms);
  signal.addEventListener('abort', () => { clearTimeout(t); resolve(); }, { once: true });
});

function breakScreen(step) {
  const count = h('p', { class: 'big-count', 'aria-live': 'polite' });
  const bar = h('progress', { max: step.models_total, value: step.models_ready, 'aria-label': 'Models ready' });
  const slow = h('p', { class: 'notice', role: 'alert', hidden: true });
  const update = (s) => {
    count.textContent = `${s.models_ready} of ${s.models_total} models ready`;
    bar.max = s.models_total;
    bar.value = s.models_ready;
  };
  update(step);
  screen('Take a short break',
    h('p', { class: 'lead' }, 'The robot is now learning from your answers. This usually takes a minute or two. Stretch, have a sip of water: the study continues by itself as soon as it is ready.'),
    h('div', { class: 'card break-card' }, h('div', { class: 'spinner', 'aria-hidden': 'true' }), count, bar),
    slow);
  const stop = new AbortController();
  // A training job that failed never finishes the break: say so rather than leave the
  // participant waiting, and keep listening in case it is retried.
  const patience = setTimeout(() => {
    slow.hidden = false;
    slow.textContent = 'Preparing the robot\'s models is taking much longer than expected. Please contact the researcher and tell them this page has been waiting; you can keep this page open, it will continue by itself if the models become ready.';
  }, BREAK_PATIENCE_MS);
  leave = () => { stop.abort(); clearTimeout(patience); };
  const onStep = (s) => {
    if (stop.signal.aborted) return;
    if (s.kind === 'break') update(s);
    else render(s);
  };
  const reread = async () => {
    const v = await request('GET', '/api/session/step', { token, signal: stop.signal, onRetry: showBanner, onRecovered: hideBanner });
    onStep(v.step);
  };
  (async () => {
    // The event stream first. The server ends it after an error event and after the finish
    // page, so a clean end means: re-read the step, and only while still on the break listen
    // again, after a pause that grows. If the stream cannot be had at all (a proxy that
    // buffers), long-poll.
    try {
      for (let attempt = 0, failures = 0; !stop.signal.aborted;) {
        const opened = performance.now();
        let events = 0;
        try {
          await readEvents('/api/session/events', token, (name, data) => {
            events++;
            if (name === 'step') onStep(JSON.parse(data).step);
          }, stop.signal);
          if (stop.signal.aborted) return;
          await reread();
        } catch (e) {
          if (stop.signal.aborted) return;
          if (e instanceof ApiError && e.status === 401) return sessionLost();
          if (!events && ++failures >= 2) break;
        }
        if (stop.signal.aborted) return;
        if (events && performance.now() - opened > 30_000) attempt = 0; // it worked for a while
        await sleep(backoff(attempt++), stop.signal);
      }
      while (!stop.signal.aborted) {
        const v = await request('GET', '/api/session/step?wait_ms=20000', { token, signal: stop.signal, onRetry: showBanner, onRecovered: hideBanner });
        onStep(v.step);
      }
    } catch (e) {
      if (stop.signal.aborted) return;
      guard(() => { throw e; });
    }
  })();
}

// ---- model inspection: Likert and ranking -----------------------------------------------------

/** What the inspection view shows; kept across Likert pages so switching keeps the context. */
const inspect = { position: 0, context: 0, round: null };

function inspector(step, { rating }) {
  const v = sharedView();
  const values = step.round.context_values;
  if (inspect.round !== step.round.id) {
    inspect.round = step.round.id;
    inspect.context = Math.floor((values.length - 1) / 2);
    // A new round's models share their view keys with the last round's: drop its frames.
    v.reset();
  }
  if (rating !== undefined) inspect.position = rating;
  // likert steps give the number of models, the ranking step their labels
  const k = Array.isArray(step.models) ? step.models.length : step.models;
  const badge = h('div', { class: 'state-badge model' });
  const frame = h('div', { class: 'view-frame' }, v.element, badge);
  const tabs = Array.from({ length: k }, (_, i) => h('button', { class: 'model-btn', onclick: () => pick(i) }, `Relationship ${i + 1}`));
  const contextName = contextLabel(step.round);
  const slider = h('input', { type: 'range', id: 'context-slider', min: 0, max: values.length - 1, step: 1, value: inspect.context });
  const shown = h('output', { for: 'context-slider', id: 'context-value' });
  const note = h('p', { class: 'hint', 'aria-live': 'polite' });
  const describe = (j) => `${values[j].toFixed(2)} (${j === 0 ? 'lowest, ' : j === values.length - 1 ? 'highest, ' : ''}${j + 1} of ${values.length})`;
  function refresh() {
    badge.textContent = `Relationship ${inspect.position + 1} · ${contextName.toLowerCase()} ${values[inspect.context].toFixed(2)}`;
    tabs.forEach((b, i) => b.setAttribute('aria-pressed', String(i === inspect.position)));
    slider.value = inspect.context;
    shown.textContent = describe(inspect.context);
    slider.setAttribute('aria-valuetext', `${contextName} ${describe(inspect.context)}`);
    note.textContent = rating !== undefined && inspect.position !== rating
      ? `You are looking at Relationship ${inspect.position + 1}; this page rates Relationship ${rating + 1}.` : '';
    v.setShow({ kind: 'model', position: inspect.position, context: inspect.context });
  }
  function pick(i) { inspect.position = i; refresh(); }
  slider.addEventListener('input', () => { inspect.context = Number(slider.value); refresh(); });
  const unbind = keyDown((e) => {
    const i = Number(e.key);
    if (i >= 1 && i <= k) { e.preventDefault(); pick(i - 1); }
  });
  leave = () => unbind();
  viewListeners.describe = (show) => show.kind !== 'model' ? null
    : `Relationship ${show.position + 1}${rating !== undefined && show.position !== rating ? ` (this page rates Relationship ${rating + 1})` : ''}: `
      + `how well the ${step.round.feature_name ?? 'relationship'} is respected across the ${step.round.environment ? `${step.round.environment} ` : ''}scene at ${contextName.toLowerCase()} ${describe(show.context)}; `
      + 'each dot is a place the object could be, yellow where the relationship is respected well, purple where poorly.';
  refresh();
  return h('div', { class: 'view-column' },
    colourKey(),
    frame,
    h('div', { class: 'toolbar models', role: 'group', 'aria-label': 'Which relationship to show' }, ...tabs),
    h('div', { class: 'slider-row' }, h('label', { for: 'context-slider' }, contextName), slider, shown),
    presetButtons((p) => v.setPreset(p)),
    note,
    h('p', { class: 'hint' }, `Each dot is a place the ${step.round.environment ?? 'object'} could be, coloured by how well the relationship is respected there according to what the robot learned. `,
      'Tip: move the slider to see one relationship across contexts, then switch relationships (keys ', h('kbd', {}, '1'), '–', h('kbd', {}, String(k)), ') to compare them in one context.'));
}

/** The human name of a round's context ("Stove heat"), never the protocol's key. */
const contextLabel = (round) => CONTEXT_LABELS[round.context] ?? String(round.context).replace(/_/g, ' ');

/** What the point cloud's colours mean: one line above the view, so it is in sight with the
 *  picture (the sentence under the view says what a dot is). */
function colourKey() {
  return h('p', { class: 'colour-key', id: 'colour-key' },
    h('span', { class: 'colour-key-title' }, 'Dot colours:'),
    h('span', {}, h('b', {}, 'purple'), ' 0, low: respected poorly'), h('span', { class: 'colour-ramp', 'aria-hidden': 'true' }), h('span', {}, h('b', {}, 'yellow'), ' 1, high: respected well'));
}

function emphasiseNot(text) {
  // S2 is worded negatively; make the negation hard to miss.
  return text.split(/\b(not)\b/).map((part) => (part === 'not' ? h('strong', {}, 'not') : part));
}

function likert(step) {
  const column = inspector(step, { rating: step.position });
  const items = step.items.map((text, i) => {
    const tiles = [];
    for (let v = step.min; v <= step.max; v++) {
      const end = v === step.min ? 'Strongly disagree' : v === step.max ? 'Strongly agree' : '';
      tiles.push(h('label', { class: 'tile' }, h('input', { type: 'radio', name: `likert-${i}`, value: v, 'aria-label': `${v}${end ? ` (${end})` : ''}` }), h('span', {}, String(v))));
    }
    return h('fieldset', { class: 'item', id: `fs-${i}` }, h('legend', {}, ...emphasiseNot(text.replace(/^S\d: /, ''))),
      h('div', { class: 'tiles' }, ...tiles),
      h('div', { class: 'ends', 'aria-hidden': 'true' }, h('span', {}, 'Strongly disagree'), h('span', {}, 'Strongly agree')));
  });
  const error = h('p', { class: 'error-text', role: 'alert' });
  const go = h('button', { class: 'primary' }, 'Save rating');
  go.addEventListener('click', () => {
    const values = step.items.map((_, i) => Number(main.querySelector(`input[name="likert-${i}"]:checked`)?.value ?? NaN));
    const missing = values.map((v, i) => (Number.isNaN(v) ? i : -1)).filter((i) => i >= 0);
    if (missing.length) {
      error.textContent = `Please rate statement${missing.length > 1 ? 's' : ''} ${missing.map((i) => i + 1).join(', ')}.`;
      main.querySelector(`#fs-${missing[0]} input`)?.focus();
      return;
    }
    complete(go, step, { kind: 'likert', values });
  });
  const { section } = screen(`Rate ${step.model_label} (${step.position + 1} of ${step.models})`);
  section.classList.add('inspect-screen');
  section.append(h('div', { class: 'query-layout' }, column,
    h('div', { class: 'side-panel' },
      h('p', {}, `The robot learned a relationship between the ${contextLabel(step.round).toLowerCase()} and the ${step.round.feature_name}. How much do you agree with each statement about `, h('strong', {}, step.model_label), '?'),
      h('form', { class: 'questionnaire compact', onsubmit: (e) => e.preventDefault() }, ...items), error, h('div', { class: 'actions' }, go))));
}

function ranking(step) {
  const column = inspector(step, {});
  const list = h('ol', { class: 'ranking', 'aria-label': 'Your ranking, best first' });
  const moved = h('p', { class: 'hint', 'aria-live': 'polite' });
  const order = step.models.map((_, i) => i);
  function draw(focusIndex = -1, focusDir = 0) {
    list.replaceChildren(...order.map((m, pos) => {
      const up = h('button', { class: 'small', 'aria-label': `Move ${step.models[m]} up`, disabled: pos === 0, title: 'Move up', onclick: () => move(pos, -1) }, '▲');
      const down = h('button', { class: 'small', 'aria-label': `Move ${step.models[m]} down`, disabled: pos === order.length - 1, title: 'Move down', onclick: () => move(pos, 1) }, '▼');
      const handle = h('span', { class: 'handle', 'aria-hidden': 'true', title: 'Drag to reorder' }, '⠿');
      const li = h('li', { class: 'rank-item', dataset: { model: m } }, handle, h('span', { class: 'rank-pos' }, `${pos + 1}.`), h('span', { class: 'rank-name' }, step.models[m]), up, down);
      bindDrag(li);
      // Keep the focus on the moved row's button in the direction it went, while it can go on.
      if (pos === focusIndex) queueMicrotask(() => ((focusDir < 0 ? !up.disabled : down.disabled) ? up : down).focus());
      return li;
    }));
  }
  function move(pos, dir) {
    const to = pos + dir;
    if (to < 0 || to >= order.length) return;
    [order[pos], order[to]] = [order[to], order[pos]];
    touched();
    moved.textContent = `${step.models[order[to]]} is now ranked ${to + 1}.`;
    draw(to, dir);
  }
  function bindDrag(li) {
    // Pointer events (not HTML drag and drop) so a finger on a tablet can drag too. The row is
    // moved in place while dragging and the order read back from the rows when it is let go;
    // moving a row drops its pointer capture, so the drag listens on the document.
    li.addEventListener('pointerdown', (e) => {
      if (e.target.closest('button')) return;
      e.preventDefault();
      li.classList.add('dragging');
      const onMove = (ev) => {
        const rows = [...list.children];
        const target = rows.findIndex((r) => { const b = r.getBoundingClientRect(); return ev.clientY >= b.top && ev.clientY <= b.bottom; });
        const at = rows.indexOf(li);
        if (target >= 0 && target !== at) list.insertBefore(li, target > at ? rows[target].nextSibling : rows[target]);
      };
      const onUp = () => {
        document.removeEventListener('pointermove', onMove);
        document.removeEventListener('pointerup', onUp);
        document.removeEventListener('pointercancel', onUp);
        const now = [...list.children].map((r) => Number(r.dataset.model));
        order.splice(0, order.length, ...now);
        const at = now.indexOf(Number(li.dataset.model));
        moved.textContent = `${step.models[order[at]]} is now ranked ${at + 1}.`;
        touched();
        // keep the focus on the row that moved (its ▲, or ▼ at the top)
        draw(at, -1);
      };
      document.addEventListener('pointermove', onMove);
      document.addEventListener('pointerup', onUp);
      document.addEventListener('pointercancel', onUp);
    });
  }
  draw();
  const go = h('button', { class: 'primary' }, 'Save ranking');
  // Saving the order as it was shown (Relationship 1 best) is a choice only if it was made:
  // ask once.
  let changed = false;
  let asked = false;
  const confirmNote = h('p', { class: 'notice', id: 'ranking-confirm', role: 'alert', hidden: true });
  function touched() {
    changed = true;
    confirmNote.hidden = true;
    go.textContent = 'Save ranking';
  }
  go.addEventListener('click', () => {
    if (!changed && !asked) {
      asked = true;
      confirmNote.hidden = false;
      confirmNote.textContent = 'You have not changed the order. Keep this order? Press the button again to save it as it is, or move the rows first.';
      go.textContent = 'Keep this order';
      return;
    }
    // values are ranks in model order: values[m] = the rank given to Relationship m+1
    const values = step.models.map((_, m) => order.indexOf(m) + 1);
    complete(go, step, { kind: 'ranking', values });
  });
  const { section } = screen('Rank the relationships');
  section.classList.add('inspect-screen');
  section.append(h('div', { class: 'query-layout' }, column,
    h('div', { class: 'side-panel' },
      h('p', {}, 'Order the relationships by how well each captures your preference: best at the top. Drag a row, or use its ▲ and ▼ buttons.'),
      list, moved, confirmNote, h('div', { class: 'actions' }, go))));
}

// ---- done -------------------------------------------------------------------------------------

function done(step) {
  view?.destroy();
  view = null;
  const code = h('output', { class: 'completion-code', id: 'completion-code', 'aria-label': 'Completion code' }, step.completion_code);
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { class: 'primary' }, 'Copy code');
  copy.addEventListener('click', async () => {
    try {
      await navigator.clipboard.writeText(step.completion_code);
      copied.textContent = 'Copied to the clipboard.';
    } catch {
      const range = document.createRange();
      range.selectNodeContents(code);
      getSelection().removeAllRanges();
      getSelection().addRange(range);
      copied.textContent = 'Selected: press Ctrl+C (or ⌘C) to copy.';
    }
  });
  screen('Thank you!',
    h('p', { class: 'lead' }, step.message),
    h('div', { class: 'card code-card' }, h('h2', {}, 'Your completion code'), code, h('div', { class: 'actions' }, copy, copied)),
    h('p', {}, 'Enter this code where the study asks for it (for example on Prolific). You can close this page now.'));
}

const SCREENS = { consent, instructions, preference, query: queryScreen, questionnaire, break: breakScreen, likert, ranking, done };

guard(start);
