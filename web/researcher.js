// @ts-check
// The researcher console: studies and participants with live progress, a participant's answers
// and models, training jobs, learned models as streamed point clouds beside the base feature,
// the study's plots and analysis (SUS, NASA-TLX, Likert with ANOVA, mean ranks) and one-click exports. Every call carries the researcher token as a bearer
// header, which is why plots and exports are fetched and shown or saved from blobs rather than
// linked. The token is kept for this tab only (sessionStorage) unless the researcher asks to be
// remembered on this computer (localStorage): a participant may use the same lab laptop.

import { request, ApiError } from './api.js';
import { h, byId, storage, announcer, cameraPresets, messageOf } from './page.js';
import { anovaText, contextLabel, contextPosition, fmtMeanSd, fmtMs, fmtStep, fmtTime, modelLabel } from './format.js';
import { RenderView } from './viewer.js';
/**
 * @import { Analysis, Balance, RoundAnalysis, JobView, LearnedShow, BaseShow, ParticipantAnswers, ParticipantOverview, RmAnova,
 *   RoundTimes, StudyOverview, ParticipantQuality, Tally } from './types.js'
 * @import { Child } from './page.js'
 */

const main = byId('app');
const live = byId('status');
const banner = byId('connection');
const signOut = byId('sign-out');
const TOKEN_KEY = 'attune.researcher';
const REFRESH_MS = 4000;
const TABLES = ['participants', 'answers', 'steps', 'jobs', 'models', 'pairs'];
/** @type {[string, string][]} */
const PLOTS = [
  ['response-times', 'Response times'],
  ['likert', 'Likert ratings by model'],
  ['ranking', 'Rankings by model'],
  ['figure-6', 'Figure 6: composite score and rank by query count'],
];

const tabStore = storage('sessionStorage');
const computerStore = storage('localStorage');
function forgetToken() {
  tabStore.remove(TOKEN_KEY);
  computerStore.remove(TOKEN_KEY);
  token = null;
}

/** @type {string | null} */
let token = tabStore.get(TOKEN_KEY) ?? computerStore.get(TOKEN_KEY);
/** @type {string | null} */
let selected = null; // slug
/** @type {StudyOverview[]} */
let studies = [];
/** @type {ReturnType<typeof setTimeout> | null} */
let refreshTimer = null;
/** @type {(RenderView<LearnedShow> | RenderView<BaseShow>)[]} */
let modelViews = [];
/** @type {string[]} */
let plotUrls = [];
/** A study's path prefix, its slug escaped. @param {string} slug */
const studyPath = (slug) => `/api/researcher/studies/${encodeURIComponent(slug)}`;

const announce = announcer(live);
/**
 * A request with the researcher's token; retried a few times while the server does not answer
 * (the banner says so).
 * @param {string} path
 * @param {{ method?: string, retries?: number, raw?: boolean }} [opts]
 * @returns {Promise<any>} the reply's JSON (the caller names its type), or the Response when `raw`
 */
const api = (path, opts = {}) => request(opts.method ?? 'GET', path, {
  token, retries: opts.retries ?? 3, raw: opts.raw,
  onRetry: (_, delay) => { banner.hidden = false; banner.textContent = `The server is not answering; trying again in ${Math.ceil(delay / 1000)} s…`; },
  onRecovered: () => { banner.hidden = true; },
});
/** @param {string} [problem] */
function signInForm(problem) {
  stopRefresh();
  signOut.hidden = true;
  const input = h('input', { id: 'token', type: 'password', autocomplete: 'off', required: true, 'aria-describedby': 'token-help' });
  const error = h('p', { class: 'error-text', role: 'alert' }, problem ?? '');
  const remember = h('input', { type: 'checkbox', id: 'remember' });
  main.replaceChildren(h('section', { class: 'panel', 'aria-labelledby': 'sign-in-title' },
    h('h1', { id: 'sign-in-title', tabindex: '-1' }, 'Sign in'),
    h('p', { id: 'token-help' }, 'Paste a researcher token. Create one on the server with ', h('code', {}, 'attune researcher-token --db …'), '. It is kept in this tab until you sign out or close it.'),
    h('form', { class: 'inline-form', onsubmit: async (e) => {
      e.preventDefault();
      token = input.value.trim();
      try {
        await api('/api/researcher/studies', { retries: 0 });
        forgetToken();
        token = input.value.trim();
        (remember.checked ? computerStore : tabStore).set(TOKEN_KEY, token);
        start();
      } catch (err) {
        token = null;
        error.textContent = err instanceof ApiError && err.status === 401 ? 'That is not a researcher token.' : `Could not sign in: ${messageOf(err)}`;
        input.focus();
      }
    } }, h('label', { for: 'token' }, 'Researcher token'), input, h('button', { class: 'primary', type: 'submit' }, 'Sign in'),
      h('p', { class: 'check' }, remember, h('label', { for: 'remember' }, 'Remember me on this computer (only on a computer no participant uses)'))),
    error));
  input.focus();
}

signOut.addEventListener('click', () => {
  forgetToken();
  selected = null;
  closeModels();
  signInForm();
});

function stopRefresh() { clearTimeout(refreshTimer ?? undefined); refreshTimer = null; }

/**
 * Runs `fn`; a refused token (401) signs out, and then the result is undefined.
 * @template T
 * @param {() => Promise<T>} fn
 * @returns {Promise<T | undefined>}
 */
async function guarded(fn) {
  try {
    return await fn();
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) { forgetToken(); signInForm('The token was refused; sign in again.'); return undefined; }
    throw e;
  }
}

// ---- layout -----------------------------------------------------------------------------------

/**
 * The console's parts that refresh redraws: `layout` makes the first three, `selectStudy` the
 * rest of them; `detailNumber` is the participant open, `models_` their models as last read
 * and `modelsKey` the finished training jobs they were read after.
 * @typedef {object} ConsoleParts
 * @property {HTMLElement} studies
 * @property {HTMLElement} updated
 * @property {HTMLElement} study
 * @property {HTMLElement} participants
 * @property {HTMLElement} jobs
 * @property {HTMLElement} balance
 * @property {HTMLElement} times
 * @property {HTMLElement} detail
 * @property {HTMLElement} models
 * @property {HTMLElement} plots
 * @property {HTMLElement} analysis
 * @property {number | undefined} detailNumber
 * @property {{ round: string, n_answers: number }[] | null} models_
 * @property {string | undefined} modelsKey
 */
// Empty until layout() and selectStudy() fill it, before anything reads it.
const els = /** @type {ConsoleParts} */ ({});
function layout() {
  signOut.hidden = false;
  els.studies = h('div', { class: 'scroll' });
  els.updated = h('span', { class: 'hint' });
  els.study = h('div');
  main.replaceChildren(
    h('h1', { tabindex: '-1' }, 'Studies'),
    h('section', { class: 'panel', 'aria-label': 'Studies' }, els.studies, els.updated),
    els.study);
}

/**
 * @param {string} id
 * @param {[string, string?][]} head the columns' titles, and classes
 * @param {HTMLTableRowElement[]} rows
 * @param {string} [caption]
 */
function table(id, head, rows, caption) {
  return h('table', { id },
    caption ? h('caption', { class: 'visually-hidden' }, caption) : '',
    h('thead', {}, h('tr', {}, ...head.map(([t, cls]) => h('th', { scope: 'col', class: cls ?? '' }, t)))),
    h('tbody', {}, ...rows));
}

/**
 * Replaces a container's content only when it changed, keeping the focus on the same control.
 * @param {HTMLElement} container
 * @param {string} key what the content is drawn from
 * @param {() => Node} build
 */
function update(container, key, build) {
  if (container.dataset.key === key) return;
  container.dataset.key = key;
  const focusKey = /** @type {HTMLElement | null | undefined} */ (document.activeElement?.closest?.('[data-focus-key]'))?.dataset.focusKey;
  container.replaceChildren(build());
  if (focusKey) /** @type {HTMLElement | null} */ (container.querySelector(`[data-focus-key="${CSS.escape(focusKey)}"]`))?.focus();
}

/** A box that scrolls when its table is long and that holds no button: focusable (tab stop), so
 *  that a keyboard user can scroll it with the arrow keys, and named by `label`, so that the focus
 *  says what it is. (The studies and participants boxes need neither: each row has a button.)
 * @param {string} cls @param {string} label @param {...Child} children */
const scrollBox = (cls, label, ...children) => h('div', { class: cls, tabindex: '0', role: 'region', 'aria-label': label }, ...children);

// ---- studies, participants, jobs: refreshed every few seconds ---------------------------------

async function refresh() {
  stopRefresh();
  await guarded(async () => {
    /** @type {{ studies: StudyOverview[] }} */
    const v = await api('/api/researcher/studies');
    studies = v.studies;
    update(els.studies, JSON.stringify(studies), () => table('studies',
      [['Study'], ['Title'], ['Participants', 'num'], ['Finished', 'num'], ['Rounds']],
      studies.map((s) => h('tr', { 'aria-selected': String(s.slug === selected) },
        h('td', {}, h('button', { class: 'link-btn', dataset: { focusKey: `study-${s.slug}` }, 'aria-pressed': String(s.slug === selected), onclick: () => selectStudy(s.slug) }, s.slug)),
        h('td', {}, s.title), h('td', { class: 'num' }, s.participants), h('td', { class: 'num' }, s.finished),
        h('td', {}, s.rounds.map((r) => `${r.id} (${r.queries})`).join(', ')))), 'Studies'));
    if (selected) await refreshStudy();
    els.updated.textContent = `Updated ${new Date().toLocaleTimeString()}; refreshes every ${REFRESH_MS / 1000} s.`;
  }).catch((e) => { els.updated.textContent = `Could not refresh: ${e.message}`; });
  if (token) refreshTimer = setTimeout(refresh, REFRESH_MS);
}

async function refreshStudy() {
  const slug = selected;
  if (slug === null) return;
  /** @type {[{ participants: ParticipantOverview[] }, { jobs: JobView[] }, { rounds: RoundTimes[] }, Balance]} */
  const [p, j, rt, b] = await Promise.all([
    api(`${studyPath(slug)}/participants`),
    api(`${studyPath(slug)}/jobs`),
    api(`${studyPath(slug)}/response-times`),
    api(`${studyPath(slug)}/balance`),
  ]);
  if (slug !== selected) return;
  update(els.participants, JSON.stringify(p.participants), () => table('participants',
    [['#', 'num'], ['External id'], ['Device'], ['Step'], ['Answered'], ['Answers'], ['Joined'], ['Finished']],
    p.participants.map((x) => h('tr', { 'aria-selected': String(x.number === els.detailNumber) },
      h('td', { class: 'num' }, h('button', { class: 'link-btn', dataset: { focusKey: `p-${x.number}` }, 'aria-label': `Participant ${x.number}: answers and models`, onclick: () => showParticipant(x.number) }, String(x.number))),
      h('td', {}, x.external_id ?? '—'),
      h('td', { title: x.screen ? `screen ${x.screen.replace('@', ' at ')}x` : '' }, x.device ?? '—'),
      h('td', {}, fmtStep(x.step), x.idle ? h('span', { class: 'tag failed', title: 'No request for longer than the idle time: their condition went to the next participant' }, ' idle') : '',
        ...x.skipped_models.map((m) => h('div', { class: 'hint', title: m.error }, `skips ${m.round} ${m.model}: training failed`))),
      h('td', {}, ...x.answered.map((a) => h('div', {}, h('span', { class: 'bar', role: 'img', 'aria-label': `${a.answered} of ${a.of}` }, h('span', { style: `width:${(100 * a.answered) / a.of}%` })), `${a.round} ${a.answered}/${a.of}`))),
      h('td', { class: 'quality' }, qualityCell(x.quality)),
      h('td', { class: 'nowrap' }, fmtTime(x.joined_ms)),
      h('td', { class: 'nowrap' }, x.finished_ms ? h('span', { class: 'tag done' }, fmtTime(x.finished_ms)) : '—'))), 'Participants'));
  update(els.jobs, JSON.stringify(j.jobs), () => (j.jobs.length ? table('jobs',
    [['Participant', 'num'], ['Round'], ['Answers', 'num'], ['Status'], ['Attempts', 'num'], ['Last error']],
    j.jobs.map((x) => h('tr', {}, h('td', { class: 'num' }, x.participant), h('td', {}, x.round), h('td', { class: 'num' }, x.n_answers),
      h('td', {}, h('span', { class: `tag ${x.status}` }, x.status)), h('td', { class: 'num' }, x.attempts), h('td', {}, x.error ?? '—'))), 'Training jobs')
    : h('p', { class: 'hint' }, 'No training jobs yet: they are queued when a participant finishes a round.')));
  update(els.times, JSON.stringify(rt.rounds), () => table('response-times',
    [['Round'], ['Answers', 'num'], ['Browser mean ms', 'num'], ['median', 'num'], ['p90', 'num'], ['Server mean ms', 'num'], ['median', 'num']],
    rt.rounds.map((r) => h('tr', {}, h('td', {}, r.round), h('td', { class: 'num' }, r.server_ms?.n ?? 0),
      h('td', { class: 'num' }, fmtMs(r.client_ms?.mean)), h('td', { class: 'num' }, fmtMs(r.client_ms?.median)), h('td', { class: 'num' }, fmtMs(r.client_ms?.p90)),
      h('td', { class: 'num' }, fmtMs(r.server_ms?.mean)), h('td', { class: 'num' }, fmtMs(r.server_ms?.median)))), 'Response times'));
  update(els.balance, JSON.stringify(b), () => h('div', {},
    h('p', { class: 'hint' }, `A participant idle for ${b.idle_minutes} minutes gives their condition to the next one to join, so those who finish stay balanced.`),
    table('balance', [['Condition', 'num'], ['Round order'], ['Finished', 'num'], ['Active', 'num'], ['Idle', 'num']],
      [...b.round_orders, ...b.conditions].map((c) => h('tr', {}, h('td', { class: 'num' }, c.condition_number ?? 'all'), h('td', {}, c.round_order.join(' → ')),
        h('td', { class: 'num' }, c.finished), h('td', { class: 'num' }, c.active), h('td', { class: 'num' }, c.idle))), 'Participants per condition')));
  if (els.detailNumber !== undefined) {
    // The models (with their weights) are fetched when a participant is opened and again only
    // when one of their training jobs finished since.
    const finished = JSON.stringify(j.jobs.filter((x) => x.participant === els.detailNumber && x.status === 'done').map((x) => [x.round, x.n_answers]));
    await refreshParticipant(finished !== els.modelsKey ? finished : undefined);
  }
}

/** @param {string} slug */
function selectStudy(slug) {
  selected = slug;
  closeModels();
  revokePlots();
  els.detailNumber = undefined;
  els.participants = h('div', { class: 'scroll' });
  els.jobs = scrollBox('scroll', 'Training jobs, scrollable');
  els.times = h('div');
  els.balance = scrollBox('scroll', 'Participants per condition, scrollable');
  els.detail = h('section', { class: 'panel', id: 'participant-detail', 'aria-labelledby': 'detail-title', hidden: true });
  els.models = h('section', { class: 'panel', id: 'model-view', 'aria-labelledby': 'model-title', hidden: true });
  els.plots = h('div', { class: 'plots' });
  els.analysis = h('div', { class: 'analysis', 'aria-busy': 'false' });
  const title = h('h2', { tabindex: '-1' }, `Study ${slug}`);
  els.study.replaceChildren(
    title,
    h('div', { class: 'columns' },
      h('section', { class: 'panel', 'aria-labelledby': 'participants-title' }, h('h2', { id: 'participants-title' }, 'Participants'), els.participants),
      h('div', {},
        h('section', { class: 'panel', 'aria-labelledby': 'jobs-title' }, h('h2', { id: 'jobs-title' }, 'Training jobs'), els.jobs),
        h('section', { class: 'panel', 'aria-labelledby': 'times-title' }, h('h2', { id: 'times-title' }, 'Response times'), els.times),
        h('section', { class: 'panel', 'aria-labelledby': 'balance-title' }, h('h2', { id: 'balance-title' }, 'Balance of conditions'), els.balance))),
    els.detail,
    els.models,
    exportsPanel(slug),
    h('section', { class: 'panel', 'aria-labelledby': 'plots-title' }, h('h2', { id: 'plots-title' }, 'Plots'), els.plots),
    h('section', { class: 'panel', id: 'analysis', 'aria-labelledby': 'analysis-title' }, h('h2', { id: 'analysis-title' }, 'Analysis'), els.analysis));
  els.studies.dataset.key = '';
  loadPlots(slug);
  refresh();
  title.focus();
}

// ---- a participant's answers and models -------------------------------------------------------

/** @param {number} number */
async function showParticipant(number) {
  els.detailNumber = number;
  els.models_ = null;
  els.modelsKey = undefined;
  els.detail.hidden = false;
  els.detail.dataset.key = '';
  els.detail.replaceChildren(h('h2', { id: 'detail-title', tabindex: '-1' }, `Participant ${number}`), h('p', { class: 'hint' }, 'Loading…'));
  els.participants.dataset.key = '';
  await guarded(() => refreshParticipant(null)).catch((e) => els.detail.append(h('p', { class: 'error-text' }, e.message)));
  els.detail.querySelector('h2')?.focus();
  refresh();
}

/** Redraws the open participant's answers; `modelsKey` (not undefined) re-reads their models
 *  too. A reply for a participant (or study) no longer shown is dropped.
 * @param {string | null | undefined} modelsKey */
async function refreshParticipant(modelsKey) {
  const number = els.detailNumber;
  const slug = selected;
  if (number === undefined || slug === null) return;
  /** @type {[ParticipantAnswers, { models: { round: string, n_answers: number }[] } | null]} */
  const [a, m] = await Promise.all([
    api(`${studyPath(slug)}/participants/${number}/answers`),
    modelsKey !== undefined || !els.models_ ? api(`${studyPath(slug)}/participants/${number}/models`) : null,
  ]);
  if (number !== els.detailNumber || slug !== selected) return;
  if (m) {
    els.models_ = m.models.map((x) => ({ round: x.round, n_answers: x.n_answers }));
    if (modelsKey) els.modelsKey = modelsKey;
  }
  const models = els.models_ ?? [];
  update(els.detail, JSON.stringify([number, a.answers, models]), () => h('div', {},
    h('h2', { id: 'detail-title', tabindex: '-1' }, `Participant ${number}${a.external_id ? ` (${a.external_id})` : ''}`),
    h('div', { class: 'columns' },
      h('div', {}, h('h3', {}, `Answers (${a.answers.length})`),
        scrollBox('scroll', `Answers of participant ${number}, scrollable`, table('answers',
          [['Round'], ['Query', 'num'], ['Answer'], ['Browser ms', 'num'], ['Server ms', 'num'], ['Answered at']],
          a.answers.map((x) => h('tr', {}, h('td', {}, x.round), h('td', { class: 'num' }, x.query_index), h('td', {}, x.answer),
            h('td', { class: 'num' }, fmtMs(x.client_ms)), h('td', { class: 'num' }, fmtMs(x.server_ms)),
            h('td', { class: 'nowrap' }, fmtTime(x.answered_ms)))), 'Answers'))),
      h('div', {}, h('h3', {}, 'Learned models'),
        models.length ? h('ul', {}, ...models.map((x) => h('li', {},
          h('button', { class: 'small', dataset: { focusKey: `m-${x.round}-${x.n_answers}` }, onclick: () => openModel(number, x.round, x.n_answers) }, `View model: ${x.round}, ${x.n_answers} answers`))))
          : h('p', { class: 'hint' }, 'No models yet.')))));
}

// ---- learned model beside the base feature ----------------------------------------------------

function closeModels() {
  for (const v of modelViews) v.destroy();
  modelViews = [];
}

/**
 * The model view: a participant's learned model beside the round's base feature, in one context
 * and from one camera.
 * @param {number} participant
 * @param {string} round
 * @param {number} nAnswers
 */
function openModel(participant, round, nAnswers) {
  closeModels();
  const slug = selected;
  if (slug === null) return;
  const study = studies.find((s) => s.slug === slug);
  const r = study?.rounds.find((x) => x.id === round);
  const values = r?.context_values?.length ? r.context_values : [0];
  const contextName = contextLabel(r);
  let context = 0;
  /** @param {{ context: number }} show */
  const at = (show) => `${contextName.toLowerCase()} ${values[show.context]?.toFixed(2) ?? show.context}`;
  const colours = 'yellow (1) where the relationship is respected well, purple (0) where poorly';
  /** @type {RenderView<LearnedShow>} */
  const learned = new RenderView({
    token, label: `Learned model, participant ${participant}, ${round}, ${nAnswers} answers`,
    describe: (show) => `Learned calibrated feature of participant ${participant}, ${round} after ${show.n_answers} answers, at ${at(show)}: point cloud coloured ${colours}.`,
  });
  /** @type {RenderView<BaseShow>} */
  const base = new RenderView({
    token, label: `Base feature, ${round}`,
    describe: (show) => `Base feature of ${round}, at ${at(show)}: point cloud coloured ${colours}.`,
  });
  modelViews = [learned, base];
  // Linked cameras: moving either view moves the other.
  learned.onMove = (c) => base.setCamera(c);
  base.onMove = (c) => learned.setCamera(c);
  const slider = h('input', { type: 'range', id: 'model-context', min: 0, max: values.length - 1, step: 1, value: 0 });
  const out = h('output', { for: 'model-context' });
  const show = () => {
    out.textContent = contextPosition(values, context);
    slider.setAttribute('aria-valuetext', `${contextName} ${out.textContent}`);
    learned.setShow({ kind: 'model', study: slug, participant, round, n_answers: nAnswers, context });
    base.setShow({ kind: 'base', study: slug, round, context });
  };
  slider.addEventListener('input', () => { context = Number(slider.value); show(); });
  const presets = cameraPresets((p) => { learned.setPreset(p); base.setPreset(p); }, { label: 'Camera of both views', className: 'toolbar' });
  els.models.hidden = false;
  els.models.replaceChildren(
    h('h2', { id: 'model-title', tabindex: '-1' }, `Participant ${participant}: ${round} after ${nAnswers} answers`),
    h('div', { class: 'pair' },
      h('div', {}, h('h3', {}, 'Learned calibrated feature'), h('div', { class: 'view-frame' }, learned.element)),
      h('div', {}, h('h3', {}, 'Base feature'), h('div', { class: 'view-frame' }, base.element))),
    h('div', { class: 'slider-row' }, h('label', { for: 'model-context' }, contextName), slider, out),
    h('p', { class: 'hint' }, `${r?.feature_name ? `Feature: ${r.feature_name}` : ''}${r?.environment ? ` (${r.environment} environment)` : ''}. Colours: yellow (1, high) where the relationship is respected well, purple (0, low) where poorly.`),
    presets,
    h('button', { class: 'small', onclick: () => { closeModels(); els.models.hidden = true; } }, 'Close the model view'));
  show();
  els.models.querySelector('h2')?.focus();
}

// ---- plots and exports ------------------------------------------------------------------------

function revokePlots() {
  for (const u of plotUrls) URL.revokeObjectURL(u);
  plotUrls = [];
}

/** @param {string} slug */
async function loadPlots(slug) {
  revokePlots();
  loadAnalysis(slug);
  els.plots.replaceChildren(...PLOTS.map(([name, title]) => {
    const fig = h('figure', { id: `plot-${name}` }, h('figcaption', {}, h('h3', {}, title)), h('p', { class: 'hint' }, 'Loading…'));
    (async () => {
      try {
        const res = await api(`${studyPath(slug)}/plots/${name}.svg`, { raw: true, retries: 1 });
        const blob = await res.blob();
        if (slug !== selected || !fig.isConnected) return; // reloaded or another study meanwhile
        const url = URL.createObjectURL(new Blob([blob], { type: 'image/svg+xml' }));
        plotUrls.push(url);
        const img = h('img', { src: url, alt: `${title} of study ${slug}` });
        fig.replaceChildren(h('figcaption', {}, h('h3', {}, title)), img);
      } catch (e) {
        const msg = e instanceof ApiError && e.status === 404
          ? 'Not available: this server has no such plot yet (it answered 404).' : `Could not load the plot: ${messageOf(e)}`;
        if (fig.isConnected) fig.replaceChildren(h('figcaption', {}, h('h3', {}, title)), h('p', { class: 'hint' }, msg));
      }
    })();
    return fig;
  }), h('p', {}, h('button', { class: 'small', onclick: () => loadPlots(slug) }, 'Reload plots and analysis')));
}

// ---- analysis: SUS, raw NASA-TLX, Likert items by model with ANOVA, mean ranks ------------------

/**
 * A table with a visible caption, column headers and row headers (the first cell of a row); a
 * cell given as `[content, class]` has that class.
 * @param {string} id
 * @param {string} caption
 * @param {[string, string?][]} head
 * @param {[Child, ...(Child | [Child, string])[]][]} rows
 */
function statTable(id, caption, head, rows) {
  return h('table', { id, class: 'stat-table' },
    h('caption', {}, caption),
    h('thead', {}, h('tr', {}, ...head.map(([t, cls]) => h('th', { scope: 'col', class: cls ?? '' }, t)))),
    h('tbody', {}, ...rows.map(([header, ...cells]) => h('tr', {}, h('th', { scope: 'row' }, header),
      ...cells.map((c) => (Array.isArray(c) ? h('td', { class: c[1] }, c[0]) : h('td', {}, c)))))));
}

/** @param {RmAnova | null} a */
function anovaCell(a) {
  const text = anovaText(a);
  if (!a || text === null) return h('td', { class: 'hint nowrap' }, 'not enough data');
  return h('td', { class: 'nowrap', title: `${a.subjects} participants who rated all ${a.conditions} models` }, text);
}

/** @param {RoundAnalysis} r @param {number} i */
function analysisRound(r, i) {
  const key = `r${i}`;
  const scores = statTable(`analysis-${key}-questionnaires`, `Round ${r.round}: questionnaires`,
    [['Scale'], ['n', 'num'], ['Mean ± SD', 'num']],
    [['SUS (0–100)', [r.sus.summary.n, 'num'], [fmtMeanSd(r.sus.summary, 1), 'num']],
      ['NASA-TLX raw (0–100)', [r.nasa_tlx_raw.summary.n, 'num'], [fmtMeanSd(r.nasa_tlx_raw.summary, 1), 'num']],
      // the paper reports NASA-TLX per subscale (0-20)
      ...Object.entries(r.nasa_tlx_subscales ?? {}).map(([name, s]) => /** @type {[string, [number, string], [string, string]]} */ (
        [`NASA-TLX ${name.toLowerCase()} (0–20)`, [s.n, 'num'], [fmtMeanSd(s, 1), 'num']]))]);
  const likert = h('table', { id: `analysis-${key}-likert`, class: 'stat-table' },
    h('caption', {}, `Round ${r.round}: Likert items (1–7) by model, mean ± SD (n), and a repeated-measures ANOVA across the models`),
    h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Item'),
      ...r.models.map((m) => h('th', { scope: 'col', class: 'num', dataset: { model: m } }, modelLabel(m))),
      h('th', { scope: 'col' }, 'ANOVA'))),
    h('tbody', {}, ...r.likert.map((it) => h('tr', { dataset: { item: it.item } },
      h('th', { scope: 'row' }, h('span', { class: 'item-id' }, it.item), ' ', h('span', { class: 'item-text' }, String(it.text).replace(/^S\d+:\s*/, ''))),
      ...r.models.map((m) => {
        const s = it.by_model?.[m];
        return h('td', { class: 'num nowrap', dataset: { model: m, n: String(s?.n ?? 0) } }, s?.n ? `${fmtMeanSd(s)} (${s.n})` : '— (0)');
      }),
      anovaCell(it.anova)))));
  const ranking = statTable(`analysis-${key}-ranking`, `Round ${r.round}: mean rank (1 = best) and composite Likert score (1–7, S2 reversed) by model`,
    [['Model'], ['n', 'num'], ['Mean rank ± SD', 'num'], ['Composite ± SD', 'num']],
    r.models.map((m) => [modelLabel(m), [r.ranking?.[m]?.n ?? 0, 'num'], [fmtMeanSd(r.ranking?.[m]), 'num'], [fmtMeanSd(r.composite?.[m]), 'num']]));
  /** @type {NodeListOf<HTMLElement>} */ (ranking.querySelectorAll('tbody tr')).forEach((tr, j) => { tr.dataset.model = r.models[j]; });
  return h('div', { class: 'analysis-round', dataset: { round: r.round } },
    h('h3', {}, `Round ${r.round}`),
    h('div', { class: 'analysis-pair' }, scores, ranking),
    scrollBox('scroll-x', `Round ${r.round}: Likert ratings by model, scrollable sideways`, likert));
}

/**
 * The paper's test: feature x query count on the composite score, and the post-hoc tests.
 * @param {Analysis} a
 */
function twoWay(a) {
  const p = (/** @type {number} */ x) => (x < 0.001 ? '< 0.001' : x.toFixed(3));
  if (!a.two_way_anova) {
    return h('p', { class: 'hint', id: 'analysis-two-way' }, 'Feature × query count (composite score): not enough data yet (every model of every experimental round rated by two or more participants).');
  }
  const effects = statTable('analysis-two-way', `Feature × query count on the composite score (${a.two_way_anova.subjects} participants)`,
    [['Effect'], ['F', 'num'], ['p', 'num'], ['p (Greenhouse-Geisser)', 'num'], ['partial η²', 'num'], ['Mauchly p', 'num']],
    a.two_way_anova.effects.map((e) => [e.effect, [`F(${e.df1}, ${e.df2}) = ${e.f.toFixed(2)}`, 'num'], [p(e.p), 'num'], [p(e.p_gg), 'num'],
      [e.partial_eta_squared.toFixed(3), 'num'], [e.mauchly ? p(e.mauchly.p) : '—', 'num']]));
  const post = statTable('analysis-posthoc', 'Query counts compared (paired t-tests, Bonferroni-corrected)',
    [['Pair'], ['t', 'num'], ['p (Bonferroni)', 'num']],
    a.posthoc.map((x) => [`${modelLabel(x.a)} – ${modelLabel(x.b)}`, [x.t.toFixed(2), 'num'], [p(x.p_bonferroni), 'num']]));
  return h('div', { class: 'analysis-pair' }, effects, post);
}

/**
 * A participant's answer quality: flagged with its reasons, or the signs in brief.
 * @param {ParticipantQuality} q
 */
function qualityCell(q) {
  const share = (/** @type {Tally} */ t) => `${t.hits}/${t.of}`;
  const sum = (/** @type {(r: ParticipantQuality['rounds'][number]) => Tally} */ f) =>
    q.rounds.map(f).reduce((a, t) => ({ hits: a.hits + t.hits, of: a.of + t.of }), { hits: 0, of: 0 });
  const [rep, fit, fast] = [sum((r) => r.repeats), sum((r) => r.held_out), sum((r) => r.fast)];
  const brief = `repeats ${share(rep)} · fit ${share(fit)} · fast ${share(fast)}`;
  if (!q.flagged) return h('span', { class: 'hint', title: 'repeats agreeing · held-out answers their own model predicts · answers faster than the protocol allows' }, brief);
  return h('div', {}, h('span', { class: 'tag failed' }, 'flagged'), ...q.reasons.map((r) => h('div', { class: 'hint' }, r)));
}

/** @type {boolean} */
let withoutFlagged = false;

/** @param {string} slug */
async function loadAnalysis(slug) {
  els.analysis.setAttribute('aria-busy', 'true');
  if (!els.analysis.childElementCount) els.analysis.replaceChildren(h('p', { class: 'hint' }, 'Loading…'));
  try {
    const query = withoutFlagged ? '?without_flagged=true' : '';
    /** @type {Analysis | undefined} */
    const a = await guarded(() => api(`${studyPath(slug)}/analysis${query}`, { retries: 1 }));
    if (!a || slug !== selected || !els.analysis.isConnected) return;
    const toggle = h('label', { class: 'hint' },
      h('input', { type: 'checkbox', id: 'analysis-without-flagged', checked: withoutFlagged, onchange: (/** @type {Event} */ e) => {
        withoutFlagged = /** @type {HTMLInputElement} */ (e.target).checked;
        loadAnalysis(slug);
      } }),
      ` leave out the ${a.flagged.length} participant${a.flagged.length === 1 ? '' : 's'} whose answers are flagged`);
    els.analysis.replaceChildren(
      h('p', { class: 'hint' }, `${a.participants} participant${a.participants === 1 ? '' : 's'}${a.left_out.length ? ` (${a.left_out.length} flagged left out)` : ''}; only completed questionnaires, ratings and rankings count.`),
      toggle,
      ...a.rounds.map(analysisRound),
      twoWay(a),
      h('p', { class: 'hint', id: 'analysis-notes' }, h('b', {}, 'Notes: '), a.notes ?? ''));
  } catch (e) {
    if (slug !== selected || !els.analysis.isConnected) return;
    const msg = e instanceof ApiError && e.status === 404
      ? 'Not available: this server has no analysis yet (it answered 404).' : `Could not load the analysis: ${messageOf(e)}`;
    els.analysis.replaceChildren(h('p', { class: 'hint' }, msg));
  } finally {
    els.analysis.setAttribute('aria-busy', 'false');
  }
}

/** @param {string} slug */
function exportsPanel(slug) {
  const status = h('p', { class: 'hint', 'aria-live': 'polite' });
  /** @param {string} file */
  const button = (file) => h('button', { class: 'small', onclick: (e) => download(slug, file, /** @type {HTMLButtonElement} */ (e.currentTarget), status) }, file);
  return h('section', { class: 'panel', 'aria-labelledby': 'exports-title' },
    h('h2', { id: 'exports-title' }, 'Exports'),
    h('p', {}, 'Every participant of the study. The bundle holds every table, the protocol and a manifest with a data dictionary.'),
    h('div', { class: 'exports' }, button('bundle.zip'), ...TABLES.flatMap((t) => [button(`${t}.csv`), button(`${t}.jsonl`)])),
    status);
}

/**
 * Fetches an export with the token and saves it as a download.
 * @param {string} slug
 * @param {string} file
 * @param {HTMLButtonElement} btn
 * @param {HTMLElement} status
 */
async function download(slug, file, btn, status) {
  btn.disabled = true;
  status.textContent = `Preparing ${file}…`;
  try {
    /** @type {Response | undefined} */
    const res = await guarded(() => api(`${studyPath(slug)}/export/${file}`, { raw: true }));
    if (!res) return;
    const blob = await res.blob();
    const url = URL.createObjectURL(blob);
    const a = h('a', { href: url, download: `${slug}-${file}`, hidden: true });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
    status.textContent = `Downloaded ${slug}-${file} (${(blob.size / 1024).toFixed(1)} KB).`;
  } catch (e) {
    status.textContent = `Could not export ${file}: ${messageOf(e)}`;
  } finally {
    btn.disabled = false;
  }
}

function start() {
  if (!token) return signInForm();
  layout();
  main.querySelector('h1')?.focus();
  refresh();
  announce('Signed in.');
}

start();
