// @ts-check
// The researcher console: studies and participants with live progress, a participant's answers,
// models and reward rounds (their behaviours played as the participant saw them), training jobs, learned models as streamed point clouds beside the base feature, the
// study's plots and analysis (SUS, NASA-TLX, Likert with ANOVA, mean ranks), the priors its
// warm-started rounds start from, and one-click exports, each panel in its module under console/,
// as the participant's screens are under screens/. Every call carries the researcher token as a
// bearer header, which is why plots and exports are fetched and shown or saved from blobs rather
// than linked. What the console shows follows the token's role: a viewer sees progress, jobs and
// balance; an analyst also answers, models, plots, analysis, warm start and exports; an owner also
// the audit log and a way to give a participant a new resume code. The token is kept for this tab
// only (sessionStorage) unless the researcher asks to be remembered on this computer
// (localStorage): a participant may use the same lab laptop. The state the panels share is in
// console/state.js, and what they build with in console/shell.js: this module imports the panels,
// and nothing under console/ imports it.

import { ApiError } from './api.js';
import { h, byId, storage, announcer, messageOf } from './page.js';
import { fmtMs, fmtStep, fmtTime } from './format.js';
import { els, state } from './console/state.js';
import { api, connect, guarded, may, scrollBox, studyPath, table, update } from './console/shell.js';
import { exportsPanel } from './console/exports.js';
import { closeModels } from './console/models.js';
import { closeBehaviours } from './console/behaviours.js';
import { qualityCell, refreshParticipant, showParticipant } from './console/participant.js';
import { loadPlots, revokePlots } from './console/plots.js';
import { auditTable } from './console/audit.js';
import { pilotsPanel } from './console/pilots.js';
import { serverLoad } from './console/server.js';
import { warmStartPanel } from './console/warm-start.js';
/**
 * @import { AuditLog, Balance, Jobs, JobView, ParticipantOverview, Participants, ResponseTimes, ServerLoad, Studies, WarmStartView } from './types.js'
 */

const main = byId('app');
const live = byId('status');
const signOut = byId('sign-out');
const TOKEN_KEY = 'attune.researcher';
const REFRESH_MS = 4000;

const tabStore = storage('sessionStorage');
const computerStore = storage('localStorage');
function forgetToken() {
  tabStore.remove(TOKEN_KEY);
  computerStore.remove(TOKEN_KEY);
  state.token = null;
}

state.token = tabStore.get(TOKEN_KEY) ?? computerStore.get(TOKEN_KEY);
/** @type {ReturnType<typeof setTimeout> | null} */
let refreshTimer = null;

const announce = announcer(live);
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
      state.token = input.value.trim();
      try {
        await api('/api/researcher/studies', { retries: 0 });
        forgetToken();
        state.token = input.value.trim();
        (remember.checked ? computerStore : tabStore).set(TOKEN_KEY, state.token);
        start();
      } catch (err) {
        state.token = null;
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
  state.selected = null;
  closeModels();
  closeBehaviours();
  signInForm();
});

function stopRefresh() { clearTimeout(refreshTimer ?? undefined); refreshTimer = null; }

// ---- layout -----------------------------------------------------------------------------------

/** What each role may do, in the console's words. */
const ROLE_WORDS = {
  viewer: 'a viewer, who sees progress, training jobs and the balance of conditions.',
  analyst: 'an analyst, who also reads answers, models, plots and the analysis, and exports.',
  owner: 'an owner, who may do everything, the audit log included.',
};

function layout() {
  signOut.hidden = false;
  els.studies = h('div', { class: 'scroll' });
  els.updated = h('span', { class: 'hint' });
  els.who = h('p', { class: 'hint', id: 'signed-in-as' });
  els.study = h('div');
  els.server = h('div');
  main.replaceChildren(
    h('h1', { tabindex: '-1' }, 'Studies'),
    h('section', { class: 'panel', 'aria-label': 'Studies' }, els.who, els.studies, els.updated),
    h('details', { class: 'panel', id: 'server' }, h('summary', {}, h('h2', { class: 'inline' }, 'Server load')), els.server),
    els.study);
}

// ---- studies, participants, jobs: refreshed every few seconds ---------------------------------

async function refresh() {
  stopRefresh();
  await guarded(async () => {
    /** @type {[Studies, ServerLoad]} */
    const [v, load] = await Promise.all([api('/api/researcher/studies'), api('/api/researcher/server')]);
    els.server.replaceChildren(serverLoad(load));
    const me = v.token;
    state.me = me;
    state.studies = v.studies;
    els.who.textContent = `Signed in with token ${me.id} “${me.label}”: ${ROLE_WORDS[me.role]}${me.external_ids === 'pseudonymised' ? ' External ids are shown as pseudonyms.' : ''}`;
    update(els.studies, JSON.stringify(state.studies), () => table('studies',
      [['Study'], ['Title'], ['Participants', 'num'], ['Finished', 'num'], ['Rounds']],
      state.studies.map((s) => h('tr', { 'aria-selected': String(s.slug === state.selected) },
        h('td', {}, h('button', { class: 'link-btn', dataset: { focusKey: `study-${s.slug}` }, 'aria-pressed': String(s.slug === state.selected), onclick: () => selectStudy(s.slug) }, s.slug)),
        h('td', {}, s.title), h('td', { class: 'num' }, s.participants), h('td', { class: 'num' }, s.finished),
        h('td', {}, s.rounds.map((r) => `${r.id} (${r.queries})`).join(', ')))), 'Studies'));
    if (state.selected) await refreshStudy();
    els.updated.textContent = `Updated ${new Date().toLocaleTimeString()}; refreshes every ${REFRESH_MS / 1000} s.`;
  }).catch((e) => { els.updated.textContent = `Could not refresh: ${e.message}`; });
  if (state.token) refreshTimer = setTimeout(refresh, REFRESH_MS);
}

async function refreshStudy() {
  const slug = state.selected;
  if (slug === null) return;
  // Each view is asked for only by a token that may read it.
  /** @type {[Participants, Jobs, ResponseTimes | null, Balance, AuditLog | null]} */
  const [p, j, rt, b, audit] = await Promise.all([
    api(`${studyPath(slug)}/participants`),
    api(`${studyPath(slug)}/jobs`),
    may('analyst') ? api(`${studyPath(slug)}/response-times`) : null,
    api(`${studyPath(slug)}/balance`),
    may('owner') ? api(`${studyPath(slug)}/audit`) : null,
  ]);
  if (slug !== state.selected) return;
  if (audit) update(els.audit, JSON.stringify(audit.entries), () => auditTable(audit.entries));
  const ended = p.outcomes.filter((o) => o.participants > 0).map((o) => `${o.participants} ${o.outcome.replace('_', ' ')}`);
  const away = p.screened_out.reduce((n, c) => n + c.joins, 0);
  const pilots = p.participants.filter((x) => x.pilot).length;
  els.summary.textContent = [
    `${p.participants.length - pilots} participants`, ...ended,
    away ? `${away} turned away before joining (${p.screened_out.filter((c) => c.joins).map((c) => `${c.reason} ${c.joins}`).join(', ')})` : '',
    pilots ? `${pilots} pilot${pilots === 1 ? '' : 's'}` : '',
    `joins: ${p.joins.this_minute} this minute, busiest minute ${p.joins.busiest_minute} of ${p.joins.per_minute}`
      + (p.joins.refused ? `, ${p.joins.refused} asked to wait` : ''),
  ].filter(Boolean).join(' · ');
  lastParticipants = p.participants;
  drawParticipants();
  update(els.jobs, JSON.stringify(j.jobs), () => jobsSummary(j.jobs));
  if (rt) update(els.times, JSON.stringify(rt.rounds), () => table('response-times',
    [['Round'], ['Answers', 'num'], ['Browser mean ms', 'num'], ['median', 'num'], ['p90', 'num'], ['Server mean ms', 'num'], ['median', 'num']],
    rt.rounds.map((r) => h('tr', {}, h('td', {}, r.round), h('td', { class: 'num' }, r.server_ms?.n ?? 0),
      h('td', { class: 'num' }, fmtMs(r.client_ms?.mean)), h('td', { class: 'num' }, fmtMs(r.client_ms?.median)), h('td', { class: 'num' }, fmtMs(r.client_ms?.p90)),
      h('td', { class: 'num' }, fmtMs(r.server_ms?.mean)), h('td', { class: 'num' }, fmtMs(r.server_ms?.median)))), 'Response times'));
  update(els.balance, JSON.stringify(b), () => h('div', {},
    h('p', { class: 'hint' }, `A participant idle for ${b.idle_minutes} minutes gives their condition to the next one to join, so those who finish stay balanced.`),
    table('balance', [['Condition', 'num'], ['Round order'], ['Finished', 'num'], ['Active', 'num'], ['Idle', 'num']],
      [...b.round_orders, ...b.conditions].map((c) => h('tr', {}, h('td', { class: 'num' }, c.condition_number ?? 'all'), h('td', {}, c.round_order.join(' → ')),
        h('td', { class: 'num' }, c.finished), h('td', { class: 'num' }, c.active), h('td', { class: 'num' }, c.idle))), 'Participants per condition')));
  await refreshWarmStart(slug, JSON.stringify(j.jobs));
  if (els.detailNumber !== undefined) {
    // The models (with their weights) are fetched when a participant is opened and again only
    // when one of their training jobs finished since.
    const finished = JSON.stringify(j.jobs.filter((x) => x.participant === els.detailNumber && x.status === 'done').map((x) => [x.round, x.n_answers]));
    await refreshParticipant(finished !== els.modelsKey ? finished : undefined);
  }
}

/**
 * The warm start reads back every model of the study, so it is asked for when the study is
 * opened and again only when a training job changed: only the trainer writes priors and models,
 * and an erasure deletes the erased participant's jobs with the priors that pooled them. A
 * refusal other than the token's stays in the panel, so the rest of the console still refreshes.
 * @param {string} slug @param {string} jobsKey
 */
async function refreshWarmStart(slug, jobsKey) {
  if (!may('analyst') || jobsKey === els.warmKey) return;
  try {
    /** @type {WarmStartView} */
    const w = await api(`${studyPath(slug)}/warm-start`);
    if (slug !== state.selected) return;
    els.warmKey = jobsKey;
    update(els.warm, JSON.stringify(w), () => warmStartPanel(w));
  } catch (e) {
    if (e instanceof ApiError && e.status === 401) throw e;
    if (slug === state.selected) update(els.warm, `failed ${messageOf(e)}`, () => h('p', { class: 'error-text' }, `Could not read the warm start: ${messageOf(e)}`));
  }
}

/** The participants last read, drawn through the console's filter, search and order. @type {ParticipantOverview[]} */
let lastParticipants = [];
/** The filter, search and order of the participants table. */
const view = { status: 'all', search: '', order: 'joined' };

/** Which participants a status filter keeps. @type {Record<string, (x: ParticipantOverview) => boolean>} */
const STATUS = {
  all: () => true,
  active: (x) => !x.pilot && !x.outcome && !x.idle,
  idle: (x) => !x.pilot && !x.outcome && x.idle,
  completed: (x) => !x.pilot && x.outcome === 'completed',
  ended: (x) => !x.pilot && !!x.outcome && x.outcome !== 'completed',
  flagged: (x) => !x.pilot && x.quality.flagged,
  pilots: (x) => x.pilot,
};

/** Draws the participants table: the status filter, the search by external id or number, the order. */
function drawParticipants() {
  const needle = view.search.trim().toLowerCase();
  const keep = STATUS[view.status] ?? STATUS.all;
  const shown = lastParticipants
    .filter(keep)
    .filter((x) => !needle || String(x.number) === needle || (x.external_id ?? '').toLowerCase().includes(needle));
  if (view.order === 'active') shown.sort((a, b) => b.last_active_ms - a.last_active_ms);
  els.shownCount.textContent = shown.length === lastParticipants.length ? '' : `Showing ${shown.length} of ${lastParticipants.length}.`;
  update(els.participants, JSON.stringify([shown, view]), () => table('participants',
    [['#', 'num'], ['External id'], ['Device'], ['Step'], ['Answered'], ['Answers'], ['Joined'], ['Finished']],
    shown.map((x) => h('tr', { 'aria-selected': String(x.number === els.detailNumber) },
      h('td', { class: 'num' }, may('analyst')
        ? h('button', { class: 'link-btn', dataset: { focusKey: `p-${x.number}` }, 'aria-label': `Participant ${x.number}: answers and models`, onclick: () => showParticipant(x.number) }, String(x.number))
        : String(x.number), x.pilot ? h('span', { class: 'tag', title: 'A researcher\'s pilot session: counted nowhere' }, ' pilot') : ''),
      h('td', { class: 'ext', title: x.external_id ?? '' }, x.external_id ?? '—'),
      h('td', { title: x.screen ? `screen ${x.screen.replace('@', ' at ')}x` : '' }, x.device ?? '—'),
      h('td', {}, x.outcome ? h('span', { class: `tag ${x.outcome === 'completed' ? 'done' : 'failed'}` }, x.outcome.replace('_', ' ')) : fmtStep(x.step), x.idle ? h('span', { class: 'tag failed', title: 'No request for longer than the idle time: their condition went to the next participant' }, ' idle') : '',
        ...x.skipped_models.map((m) => h('div', { class: 'hint', title: m.error }, `skips ${m.round} ${m.model}: training failed`))),
      // <progress> draws its own fill: the page's policy allows no style attributes (a bar drawn
      // with `style` would show full whatever it says)
      h('td', { class: 'nowrap' }, ...x.answered.map((a) => h('div', {}, h('progress', { class: 'bar', value: String(a.answered), max: String(a.of), 'aria-label': `${a.round}: ${a.answered} of ${a.of} answered` }), `${a.round} ${a.answered}/${a.of}`))),
      h('td', { class: 'quality' }, qualityCell(x.quality)),
      h('td', { class: 'nowrap' }, fmtTime(x.joined_ms)),
      h('td', { class: 'nowrap' }, x.finished_ms ? h('span', { class: 'tag done' }, fmtTime(x.finished_ms)) : '—'))), 'Participants'));
}

/** The training jobs summarised by status, failures first: the failed, running and queued jobs
 *  listed, the finished ones counted (all of them one click away).
 * @param {JobView[]} jobs */
function jobsSummary(jobs) {
  if (!jobs.length) return h('p', { class: 'hint' }, 'No training jobs yet: they are queued when a participant finishes a round.');
  const order = ['failed', 'running', 'queued', 'done'];
  /** @param {string} st */
  const count = (st) => jobs.filter((x) => x.status === st).length;
  const line = h('p', { class: 'summary', id: 'jobs-summary' }, order.filter((st) => count(st)).map((st) => `${count(st)} ${st}`).join(' · '));
  /** @param {JobView[]} list @param {string} id */
  const rows = (list, id) => table(id,
    [['Participant', 'num'], ['Round'], ['Answers', 'num'], ['Status'], ['Attempts', 'num'], ['Last error']],
    list.map((x) => h('tr', {}, h('td', { class: 'num' }, x.participant), h('td', {}, x.round), h('td', { class: 'num' }, x.n_answers),
      h('td', {}, h('span', { class: `tag ${x.status}` }, x.status)), h('td', { class: 'num' }, x.attempts), h('td', {}, x.error ?? '—'))), 'Training jobs');
  const open = [...jobs].filter((x) => x.status !== 'done').sort((a, b) => order.indexOf(a.status) - order.indexOf(b.status));
  const done = jobs.filter((x) => x.status === 'done');
  return h('div', {}, line, open.length ? rows(open, 'jobs') : h('p', { class: 'hint' }, 'None failed, running or waiting.'),
    done.length ? h('details', {}, h('summary', {}, `The ${done.length} finished jobs`), rows(done, 'jobs-done')) : '');
}

/** The filter, search and order controls above the participants table. */
function participantControls() {
  const status = h('select', { id: 'participant-status' },
    ...[['all', 'Everyone'], ['active', 'Active'], ['idle', 'Idle'], ['completed', 'Completed'], ['ended', 'Ended otherwise'], ['flagged', 'Flagged'], ['pilots', 'Pilots']]
      .map(([v, label]) => h('option', { value: v, selected: v === view.status }, label)));
  status.addEventListener('change', () => { view.status = status.value; drawParticipants(); });
  const search = h('input', { id: 'participant-search', type: 'search', autocomplete: 'off', value: view.search });
  search.addEventListener('input', () => { view.search = search.value; drawParticipants(); });
  const order = h('select', { id: 'participant-order' },
    h('option', { value: 'joined', selected: view.order === 'joined' }, 'Join order'),
    h('option', { value: 'active', selected: view.order === 'active' }, 'Last active first'));
  order.addEventListener('change', () => { view.order = order.value; drawParticipants(); });
  return h('div', { class: 'inline-form filters' },
    h('label', { for: 'participant-status' }, 'Show'), status,
    h('label', { for: 'participant-search' }, 'Find (external id or #)'), search,
    h('label', { for: 'participant-order' }, 'Order'), order, els.shownCount);
}

/** @param {string} slug */
function selectStudy(slug) {
  state.selected = slug;
  closeModels();
  closeBehaviours();
  revokePlots();
  els.detailNumber = undefined;
  els.participants = scrollBox('scroll tall rows', 'Participants, scrollable');
  els.summary = h('p', { class: 'summary', id: 'participants-summary' });
  els.shownCount = h('span', { class: 'hint', 'aria-live': 'polite' });
  els.jobs = scrollBox('scroll', 'Training jobs, scrollable');
  lastParticipants = [];
  els.times = h('div');
  els.balance = scrollBox('scroll', 'Participants per condition, scrollable');
  els.detail = h('section', { class: 'panel', id: 'participant-detail', 'aria-labelledby': 'detail-title', hidden: true });
  els.models = h('section', { class: 'panel', id: 'model-view', 'aria-labelledby': 'model-title', hidden: true });
  els.behaviours = h('section', { class: 'panel', id: 'behaviour-view', 'aria-labelledby': 'behaviour-title', hidden: true });
  els.plots = h('div', { class: 'plots' });
  els.analysis = h('div', { class: 'analysis', 'aria-busy': 'false' });
  els.warm = h('div');
  els.warmKey = undefined;
  els.audit = scrollBox('scroll', 'Audit log, scrollable');
  const title = h('h2', { tabindex: '-1' }, `Study ${slug}`);
  const reads = may('analyst');
  // The participants across the page (a few hundred rows, one line each, in their own scroll
  // box), the jobs, times and balance in a row under them.
  els.study.replaceChildren(
    title,
    h('section', { class: 'panel', 'aria-labelledby': 'participants-title' }, h('h2', { id: 'participants-title' }, 'Participants'), els.summary, participantControls(), els.participants),
    h('div', { class: 'columns three' },
      h('section', { class: 'panel', 'aria-labelledby': 'jobs-title' }, h('h2', { id: 'jobs-title' }, 'Training jobs'), els.jobs),
      reads ? h('section', { class: 'panel', 'aria-labelledby': 'times-title' }, h('h2', { id: 'times-title' }, 'Response times'), els.times) : '',
      h('section', { class: 'panel', 'aria-labelledby': 'balance-title' }, h('h2', { id: 'balance-title' }, 'Balance of conditions'), els.balance)),
    els.detail,
    els.models,
    els.behaviours,
    reads ? exportsPanel(slug, may('owner')) : '',
    may('owner') ? pilotsPanel(slug) : '',
    reads ? h('section', { class: 'panel', 'aria-labelledby': 'plots-title' }, h('h2', { id: 'plots-title' }, 'Plots'), els.plots) : '',
    reads ? h('section', { class: 'panel', id: 'analysis', 'aria-labelledby': 'analysis-title' }, h('h2', { id: 'analysis-title' }, 'Analysis'), els.analysis) : '',
    reads ? h('section', { class: 'panel', id: 'warm-start', 'aria-labelledby': 'warm-start-title' }, h('h2', { id: 'warm-start-title' }, 'Warm start'), els.warm) : '',
    may('owner') ? h('section', { class: 'panel', id: 'audit', 'aria-labelledby': 'audit-title' }, h('h2', { id: 'audit-title' }, 'Audit log'),
      h('p', { class: 'hint' }, 'Every export, token change, study change and resume-code reset, with who, when and from where. attune never changes or deletes a line.'), els.audit) : '');
  els.studies.dataset.key = '';
  if (reads) loadPlots(slug);
  refresh();
  title.focus();
}

function start() {
  if (!state.token) return signInForm();
  layout();
  main.querySelector('h1')?.focus();
  refresh();
  announce('Signed in.');
}

// The panels refresh the console and sign out a refused token through console/shell.js.
connect({
  refresh,
  signIn: (problem) => { forgetToken(); signInForm(problem); },
});
start();
