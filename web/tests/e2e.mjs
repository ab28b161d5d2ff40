// End-to-end test of the browser UI in headless Chromium: a participant completes the demo study
// by clicking and typing (with a reload mid-round, some queries answered by keyboard only, a
// held key's repeat ignored, and a Likert rating whose response is lost and re-sent), then the
// researcher console is checked against what they did. Run by
// server/app/tests/browser.rs; by hand:
//   ATTUNE_URL=http://127.0.0.1:8099 ATTUNE_RESEARCHER_TOKEN=... [ATTUNE_SCREENSHOTS=dir] node web/tests/e2e.mjs
// Exits 0 on success, 1 with a message naming the failed check.

import { chromium } from 'playwright-core';
import { mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { tmpdir } from 'node:os';
import { createRequire } from 'node:module';

let AXE;
try {
  AXE = createRequire(import.meta.url).resolve('axe-core/axe.min.js');
} catch {
  fail('axe-core is not installed: run `npm ci --prefix web/tests` (from the repository root)');
}
/** @type {string | undefined} */
let axeText;
/** axe-core's script, read once. */
function axeSource() {
  axeText ??= readFileSync(AXE, 'utf8');
  return axeText;
}

const URL_ = process.env.ATTUNE_URL;
const RESEARCHER = process.env.ATTUNE_RESEARCHER_TOKEN;
const SHOTS = process.env.ATTUNE_SCREENSHOTS;
const CHROMIUM = process.env.ATTUNE_CHROMIUM ?? '/usr/bin/chromium';
if (!URL_ || !RESEARCHER) fail('set ATTUNE_URL and ATTUNE_RESEARCHER_TOKEN');
if (SHOTS) mkdirSync(SHOTS, { recursive: true });

const started = Date.now();
const log = (...a) => console.log(`[${((Date.now() - started) / 1000).toFixed(1).padStart(5)} s]`, ...a);
function fail(message) {
  console.error(`E2E FAILED: ${message}`);
  process.exit(1);
}
function check(ok, message) { if (!ok) throw new Error(message); }

const externalId = `e2e-${Date.now()}`;
const WAIT = 15_000; // the longest any single element or event is waited for

async function shot(page, name) {
  if (!SHOTS) return;
  // Let a live view draw the frame it asked for, so the picture matches the controls.
  await page.waitForFunction(() => [...document.querySelectorAll('.view')].every((v) => v.dataset.status !== 'live' || v.querySelector('.view-loading')?.hidden), null, { timeout: 5000 }).catch(() => {});
  await page.screenshot({ path: join(SHOTS, `${name}.png`), scale: 'css' });
  log(`screenshot ${name}.png`);
}

/** Every screen audited, and the serious or critical violations found (they fail the run at the
 *  end, so that one run lists all of them). */
const audited = [];
const violations = [];

/** Runs axe-core's WCAG 2 A and AA rules on the page as it is now. Serious and critical
 *  violations fail the test (printed with rule, impact, help and selectors); moderate and minor
 *  ones are printed as warnings. */
async function audit(page, screen) {
  // Evaluated through the DevTools protocol, which the pages' Content-Security-Policy does not
  // govern (a <script> tag with axe inline would be refused, as it should be).
  if (!(await page.evaluate(() => typeof window.axe === 'object'))) await page.evaluate(axeSource());
  const result = await page.evaluate(async () => {
    const r = await window.axe.run(document, { runOnly: ['wcag2a', 'wcag2aa'], resultTypes: ['violations', 'incomplete'] });
    const why = (n) => [...n.any, ...n.all, ...n.none].map((c) => c.message).filter(Boolean).join('; ');
    const brief = (v) => ({ id: v.id, impact: v.impact, help: v.help, targets: v.nodes.map((n) => `${n.target.join(' ')}${why(n) ? ` (${why(n)})` : ''}`) });
    return { violations: r.violations.map(brief), incomplete: r.incomplete.map(brief) };
  });
  if (process.env.ATTUNE_AXE_REVIEW) {
    // what axe could not decide by itself (e.g. contrast of text over the picture): for a person to look at
    for (const v of result.incomplete) log(`accessibility to review: ${screen}: ${v.id} ${v.help}\n      ${v.targets.join('\n      ')}`);
  }
  audited.push(screen);
  for (const v of result.violations) {
    const line = `${screen}: ${v.id} (${v.impact}) ${v.help}\n      ${v.targets.join('\n      ')}`;
    if (v.impact === 'serious' || v.impact === 'critical') {
      violations.push(line);
      console.error(`ACCESSIBILITY ${line}`);
    } else log(`accessibility warning: ${line}`);
  }
  log(`audited ${screen}: ${result.violations.length ? result.violations.map((v) => `${v.id} (${v.impact})`).join(', ') : 'no violations'}`);
}

async function heading(page) {
  return (await page.locator('main h1').first().textContent({ timeout: WAIT })).trim();
}

/** Waits until the current step is `kind` (the page marks it on <body>). */
async function stepIs(page, kind) {
  await page.waitForFunction((k) => document.body.dataset.step === k, kind, { timeout: WAIT });
}

async function currentStep(page) {
  await page.waitForFunction(() => document.body.dataset.step, null, { timeout: WAIT });
  return page.evaluate(() => document.body.dataset.step);
}

async function queryNumber(page) {
  const text = await heading(page);
  const m = text.match(/^Query (\d+) of (\d+)$/);
  check(m, `the query screen's heading says which query it is, got "${text}"`);
  return [Number(m[1]), Number(m[2])];
}

/** Waits for the query screen of query `n` (1-based) to be drawn. */
async function queryShown(page, n) {
  await page.waitForFunction((want) => {
    const h1 = document.querySelector('main h1');
    return document.body.dataset.step === 'query' && h1?.textContent.startsWith(`Query ${want} of`) && document.querySelector('.answers');
  }, n, { timeout: WAIT });
}

/** Waits until the view shows a frame of state `which`, when the stream is live. */
async function stateDrawn(page, which) {
  await page.waitForFunction((w) => {
    const v = document.querySelector('.view');
    return v?.dataset.status !== 'live' || v.querySelector('img')?.dataset.show === JSON.stringify({ kind: 'state', which: w });
  }, which, { timeout: WAIT });
}

async function answerEnabled(page) {
  return page.locator('.answer[data-answer="equal"]').isEnabled();
}

async function participant(browser, streamNotes) {
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  /** The view messages the page sent on the render stream, to tell which frames it asked for. */
  const viewsSent = [];
  page.on('websocket', (ws) => {
    ws.on('framesent', (f) => {
      if (typeof f.payload !== 'string') return;
      try { const m = JSON.parse(f.payload); if (m.type === 'view') viewsSent.push(m); } catch { /* not JSON: not a view */ }
    });
    ws.on('framereceived', (f) => { if (typeof f.payload === 'string' && !f.payload.includes('"frame"')) log(`stream says: ${f.payload.slice(0, 300)}`); });
    ws.on('close', () => log('stream socket closed'));
  });
  page.on('console', (m) => { if (m.type() === 'error' && !/WebSocket|404|Failed to load resource/.test(m.text())) errors.push(`console: ${m.text()}`); });
  // the pages work under the server's Content-Security-Policy: anything it blocks fails the test
  page.on('console', (m) => { if (/Content Security Policy/.test(m.text())) errors.push(`blocked by the CSP: ${m.text()}`); });

  log('participant: open the join link');
  // The study URL as Prolific fills it in: the participant's, the study's and the submission's ids.
  await page.goto(`${URL_}/join/demo?PROLIFIC_PID=${externalId}&STUDY_ID=e2e-study&SESSION_ID=session-${externalId}`);
  await stepIs(page, 'consent');
  await shot(page, '01-consent');
  await audit(page, 'consent');
  const start = page.getByRole('button', { name: 'Start the study' });
  check(await start.isDisabled(), 'consent: the start button waits for the agreement');
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await start.click();

  log('participant: instructions');
  await stepIs(page, 'instructions');
  for (let pages = 0; await currentStep(page) === 'instructions'; pages++) {
    check(pages < 20, 'instructions: more than 20 pages');
    const last = await page.getByRole('button', { name: 'I understand, begin' }).count();
    if (last) {
      check(await page.getByRole('heading', { name: 'Worked example' }).isVisible(), 'the last instruction page has the worked example');
      await shot(page, '02-instructions-worked-example');
      await audit(page, `instructions page ${pages + 1} (worked example)`);
      await page.getByRole('button', { name: 'I understand, begin' }).click();
      await page.waitForFunction(() => document.body.dataset.step !== 'instructions', null, { timeout: WAIT });
    } else {
      const h = await heading(page);
      await audit(page, `instructions page ${pages + 1}`);
      await page.getByRole('button', { name: 'Next page' }).click();
      await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
    }
  }

  log('participant: written preference');
  await stepIs(page, 'preference');
  const text = page.locator('#preference-text');
  await text.click();
  await text.pressSequentially('Keep the utensil well away from the stove when it is hot; when it is off, distance does not matter.', { delay: 2 });
  await shot(page, '03-preference');
  await audit(page, 'preference');
  await page.getByRole('button', { name: 'Continue' }).click();

  log('participant: queries');
  await queryShown(page, 1);
  let [n, total] = await queryNumber(page);
  check(n === 1 && total === 10, `the round starts at query 1 of 10, got ${n} of ${total}`);
  let shotState2 = false;
  const keyboardOnly = new Set([3, 4, 5]);
  for (let i = 1; i <= total; i++) {
    await queryShown(page, i);
    const prompt = (await page.locator('#query-prompt').textContent()).trim();
    check(prompt.length > 10, `query ${i}: the query's wording is shown`);
    const badge = page.locator('.state-badge');
    check((await badge.textContent()).includes('State 1'), `query ${i}: starts by showing State 1`);
    const stream = await page.evaluate(() => document.querySelector('.view')?.dataset.status);
    if (i === 1) {
      streamNotes.participant = stream;
      if (stream === 'live' || stream === 'connecting') {
        check(!(await answerEnabled(page)), 'query 1: answers wait until both states were shown');
      }
      await shot(page, '04-query-state1');
      await audit(page, 'query (State 1)');
    }
    const answer = ['state1', 'state2', 'equal'][i % 3];
    if (i === 2) {
      await page.setViewportSize({ width: 1024, height: 768 });
      await shot(page, '04b-query-tablet-1024');
      await page.setViewportSize({ width: 1366, height: 768 });
    }
    if (i === 8) {
      // The connection drops as the answer is sent: the page says so, retries, and goes on.
      await page.getByRole('button', { name: /^Show State 2/ }).click();
      await page.locator('.answer:enabled').first().waitFor({ timeout: WAIT });
      await context.setOffline(true);
      await page.locator(`.answer[data-answer="${answer}"]`).click();
      await page.locator('#connection').waitFor({ state: 'visible', timeout: WAIT });
      check((await page.locator('#connection').textContent()).includes('Connection lost'), 'a dropped connection is shown');
      check(await page.locator('.answer[data-answer="state1"]').isDisabled(), 'answers are disabled while one is in flight');
      await shot(page, '06-query-connection-lost');
      await audit(page, 'query (connection lost)');
      await context.setOffline(false);
      await queryShown(page, 9);
      await page.locator('#connection').waitFor({ state: 'hidden', timeout: WAIT });
      continue;
    }
    if (keyboardOnly.has(i)) {
      // Keyboard only: 2 shows State 2, Space toggles back, D / A / S answer.
      await page.keyboard.press('2');
      check((await badge.textContent()).includes('State 2'), `query ${i}: key 2 shows State 2`);
      await stateDrawn(page, 2);
      if (i === 5) {
        // Space on a focused button presses that button; it does not also switch the state.
        await page.getByRole('button', { name: /^Show State 2/ }).focus();
        await page.keyboard.press(' ');
        check((await badge.textContent()).includes('State 2'), `query ${i}: Space on the focused Show State 2 button keeps State 2`);
        await page.locator('main h1').focus();
      }
      const sentBefore = viewsSent.length;
      await page.keyboard.press(' ');
      check((await badge.textContent()).includes('State 1'), `query ${i}: Space toggles back to State 1`);
      if (await page.evaluate(() => document.querySelector('.view')?.dataset.status) === 'live') {
        // State 1 at this camera was on screen before: the browser shows the frame it has and
        // asks the server for nothing.
        await stateDrawn(page, 1);
        const img = await page.evaluate(() => ({ ...document.querySelector('.view img').dataset }));
        check(img.kept === 'true', `query ${i}: back to State 1, the view shows the frame it kept (${JSON.stringify(img)})`);
        const asked = viewsSent.slice(sentBefore).filter((m) => m.show?.kind === 'state' && m.show.which === 1);
        check(asked.length === 0, `query ${i}: no request for the frame of State 1 the browser has, got ${JSON.stringify(asked)}`);
        log(`participant: query ${i}, back to State 1 from the frame the browser kept, nothing asked of the server`);
      }
      await page.waitForFunction(() => !document.querySelector('.answer[data-answer="equal"]').disabled, null, { timeout: WAIT });
      const key = { state1: 'a', state2: 'd', equal: 's' }[answer];
      if (i === 4) {
        // A held key repeats: the repeats (the first press answered the query before) must not
        // answer this one.
        await page.evaluate((k) => document.body.dispatchEvent(new KeyboardEvent('keydown', { key: k, repeat: true, bubbles: true, cancelable: true })), key);
        await page.waitForTimeout(400);
        [n] = await queryNumber(page);
        check(n === 4 && await answerEnabled(page), `query ${i}: an auto-repeated ${key} does not answer (now at query ${n})`);
      }
      await page.keyboard.press(key);
    } else {
      await page.getByRole('button', { name: /^Show State 2/ }).click();
      check((await badge.textContent()).includes('State 2'), `query ${i}: the button shows State 2`);
      if (i === 1) {
        await page.locator('.view').hover();
        await page.mouse.down();
        await page.mouse.move(700, 300, { steps: 5 });
        await page.mouse.up();
        await page.getByRole('button', { name: 'Top' }).click();
        await page.waitForFunction(() => !document.querySelector('.answer[data-answer="equal"]').disabled, null, { timeout: WAIT });
        await stateDrawn(page, 2);
        const alt = await page.evaluate(() => { const v = document.querySelector('.view'); return v.dataset.status === 'live' ? v.querySelector('img').alt : null; });
        check(alt === null || /^State 2 of query 1 of 10: the robot in the \w+ scene, stove heat \d\.\d\d, utensil sharpness \d\.\d\d\.$/.test(alt), `the picture's alt text says which state of which query and both contexts that vary: "${alt}"`);
        await shot(page, '05-query-state2');
        await audit(page, 'query (State 2)');
        shotState2 = true;
      }
      await page.locator('.answer:enabled').first().waitFor({ timeout: WAIT });
      await page.locator(`.answer[data-answer="${answer}"]`).click();
    }
    if (i === 6) {
      // A reload mid-round resumes at the same query.
      await queryShown(page, 7);
      log('participant: reload mid-round');
      await page.reload();
      await queryShown(page, 7);
      [n] = await queryNumber(page);
      check(n === 7, `after a reload the same query (7) is shown, got ${n}`);
      const progress = await page.locator('.progress-row progress').evaluate((p) => [p.value, p.max]);
      check(progress[0] === 6 && progress[1] === 10, `the progress bar says 6 of 10 answered, got ${progress}`);
    }
  }
  check(shotState2, 'State 2 was shown');

  // questionnaires (none in the demo study; answered if a protocol has them), then the break
  for (let guard = 0; guard < 10; guard++) {
    await page.waitForFunction(() => !['query'].includes(document.body.dataset.step), null, { timeout: WAIT });
    const kind = await currentStep(page);
    if (kind === 'questionnaire') {
      log('participant: questionnaire');
      const items = await page.locator('fieldset.item').count();
      for (let k = 0; k < items; k++) await page.locator(`fieldset#fs-${k} .tile`).nth(k % 3).click();
      await shot(page, `06-questionnaire-${guard}`);
      await audit(page, `questionnaire "${await heading(page)}"`);
      const h = await heading(page);
      await page.getByRole('button', { name: 'Continue' }).click();
      await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
    } else if (kind === 'break') {
      log('participant: break while the models train');
      await shot(page, '07-break');
      await audit(page, 'break');
      await page.waitForFunction(() => document.body.dataset.step !== 'break', null, { timeout: 120_000 });
    } else break;
  }

  log('participant: model inspection and Likert');
  await stepIs(page, 'likert');
  let likertPages = 0;
  while (await currentStep(page) === 'likert') {
    likertPages++;
    check(likertPages <= 6, 'more than 6 Likert pages');
    const slider = page.locator('#context-slider');
    await slider.focus();
    await page.keyboard.press('Home');
    const before = await page.locator('#context-value').textContent();
    await page.keyboard.press('ArrowRight');
    const after = await page.locator('#context-value').textContent();
    check(before !== after, `the context slider moves to the next context (${before} -> ${after})`);
    await page.keyboard.press('Home');
    check((await page.locator('#context-value').textContent()).includes('lowest'), 'Home moves the slider to the lowest context');
    if (likertPages === 1) {
      // switching models keeps the context
      await page.getByRole('button', { name: 'Relationship 2', exact: true }).click();
      check((await page.locator('#context-value').textContent()).includes('lowest'), 'switching models keeps the context');
      check((await page.locator('.view-column .hint').first().textContent()).includes('this page rates Relationship 1'), 'the page says which model it rates');
      await page.getByRole('button', { name: 'Relationship 1', exact: true }).click();
      await slider.focus();
      await page.keyboard.press('End');
      // the protocol's inspection contexts: four spread-out heats, as the paper's slider had
      const highest = await page.locator('#context-value').textContent();
      check(highest === '1.00 (highest, 4 of 4)', `the slider snaps to four contexts: "${highest}"`);
      const key = await page.locator('#colour-key').boundingBox();
      check(key && key.y >= 0 && key.y + key.height <= 768, `the colour key is in sight at 1366x768 without scrolling: ${JSON.stringify(key)}`);
      await shot(page, '08-likert');
      // the picture's alt text says which relationship, in which context, once its frame is shown
      await page.waitForFunction(() => {
        const v = document.querySelector('.view');
        const alt = v.querySelector('img').alt;
        return v.dataset.status !== 'live' || (alt.startsWith('Relationship 1: ') && alt.includes('highest'));
      }, null, { timeout: WAIT }).catch(async () => check(false, `the Likert picture's alt text names Relationship 1 at the highest context: "${await page.locator('.view img').getAttribute('alt')}"`));
      await audit(page, 'Likert');
    }
    const items = await page.locator('fieldset.item').count();
    check(items === 4, `four Likert items, got ${items}`);
    for (let k = 0; k < items; k++) await page.locator(`fieldset#fs-${k} .tile`).nth([4, 1, 5, 4][k]).click();
    const h = await heading(page);
    if (likertPages === 1) {
      // The first rating reaches the server but its response is lost: api.js sends it again,
      // and the repeat (same `at`) must not be stored as the next model's rating.
      let cut = 0;
      await page.route('**/api/session/steps', async (route) => {
        if (cut++ === 0) { await route.fetch(); await route.abort('failed'); } else await route.continue();
      });
      await page.getByRole('button', { name: 'Save rating' }).click();
      await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
      await page.unroute('**/api/session/steps');
      const next = await heading(page);
      check(cut === 2 && next === 'Rate Relationship 2 (2 of 3)', `a rating re-sent after its response was lost is stored once: after ${cut} posts the page is "${next}"`);
      continue;
    }
    await page.getByRole('button', { name: 'Save rating' }).click();
    await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
  }
  check(likertPages === 3, `three models rated (base, 5 and 10 answers), got ${likertPages}`);

  log('participant: ranking');
  await stepIs(page, 'ranking');
  const names = () => page.locator('.rank-name').allTextContents();
  check(JSON.stringify(await names()) === JSON.stringify(['Relationship 1', 'Relationship 2', 'Relationship 3']), 'ranking starts in model order');
  // saving the order untouched asks first
  await page.getByRole('button', { name: 'Save ranking' }).click();
  check(await page.locator('#ranking-confirm').isVisible() && await currentStep(page) === 'ranking', 'an untouched ranking asks "Keep this order?" before saving');
  check(await page.getByRole('button', { name: 'Keep this order' }).count() === 1, 'the save button then says "Keep this order"');
  await audit(page, 'ranking ("Keep this order?")');
  // drag the last row to the top, then move Relationship 1 up by its button
  const rows = page.locator('.rank-item');
  const from = await rows.nth(2).boundingBox();
  const to = await rows.nth(0).boundingBox();
  await page.mouse.move(from.x + 20, from.y + from.height / 2);
  await page.mouse.down();
  await page.mouse.move(to.x + 20, to.y + 5, { steps: 8 });
  await page.mouse.up();
  check(JSON.stringify(await names()) === JSON.stringify(['Relationship 3', 'Relationship 1', 'Relationship 2']), `dragging reorders: ${await names()}`);
  check(await page.evaluate(() => document.activeElement?.closest('.rank-item')?.querySelector('.rank-name')?.textContent) === 'Relationship 3', 'the dragged row keeps the focus');
  await page.getByRole('button', { name: 'Move Relationship 2 up' }).click();
  check(JSON.stringify(await names()) === JSON.stringify(['Relationship 3', 'Relationship 2', 'Relationship 1']), `the Up button reorders: ${await names()}`);
  await shot(page, '09-ranking');
  await audit(page, 'ranking');
  await page.getByRole('button', { name: 'Save ranking' }).click();

  log('participant: finish');
  await stepIs(page, 'done');
  const code = (await page.locator('#completion-code').textContent()).trim();
  check(/^[0-9A-F]{10}$/.test(code), `a 10-character completion code, got "${code}"`);
  await shot(page, '10-done');
  await audit(page, 'done');
  check(errors.length === 0, `the page had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
  return code;
}

/** Ways the start could get stuck: storage that throws, an empty PROLIFIC_PID, and a second
 *  participant on the same browser with another external id. */
async function startDeadEnds(browser) {
  log('start: blocked storage and an empty PROLIFIC_PID');
  let context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await context.addInitScript(() => {
    for (const k of ['localStorage', 'sessionStorage']) Object.defineProperty(window, k, { get() { throw new DOMException('blocked', 'SecurityError'); } });
  });
  let page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.goto(`${URL_}/join/demo?PROLIFIC_PID=`);
  await stepIs(page, 'consent');
  await context.close();

  log('start: a new participant with another external id on the same browser');
  context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  page = await context.newPage();
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.goto(`${URL_}/join/demo?PROLIFIC_PID=shared-a-${started}`);
  await stepIs(page, 'consent');
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await page.getByRole('button', { name: 'Start the study' }).click();
  await stepIs(page, 'instructions');
  await page.reload();
  await stepIs(page, 'instructions'); // the same participant resumes
  const resumeLine = (await page.locator('#resume-code').textContent({ timeout: WAIT })) ?? '';
  const resumeCode = resumeLine.match(/[A-Z0-9]{5}-[A-Z0-9]{5}/)?.[0];
  check(resumeCode !== undefined, `every step shows the resume code: “${resumeLine}”`);

  log('start: the same id on another device takes the resume code, and goes on where it was');
  const other = await browser.newContext({ viewport: { width: 390, height: 844 }, hasTouch: true, isMobile: true });
  const elsewhere = await other.newPage();
  elsewhere.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await elsewhere.goto(`${URL_}/join/demo?PROLIFIC_PID=shared-a-${started}`);
  // the id alone is asked for the code (waited for: the page draws it once the join is refused)
  await elsewhere.getByRole('heading', { name: 'Continue on this device' }).waitFor({ timeout: WAIT });
  await elsewhere.getByLabel('Resume code').fill('WRONG-CODE1');
  await elsewhere.getByRole('button', { name: 'Continue here' }).click();
  await elsewhere.getByRole('alert').filter({ hasText: 'does not continue this id' }).waitFor({ timeout: WAIT });
  await elsewhere.getByLabel('Resume code').fill(resumeCode.toLowerCase());
  await elsewhere.getByRole('button', { name: 'Continue here' }).click();
  await stepIs(elsewhere, 'instructions');
  await other.close();
  await page.goto(`${URL_}/join/demo?PROLIFIC_PID=shared-b-${started}`);
  await stepIs(page, 'consent'); // the next one starts their own session
  check(errors.length === 0, `the start pages had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** The demo study has no questionnaires: walk a participant of hri26 to its SUS and NASA-TLX
 *  through the API (as `attune simulate` would), then fill both in the browser. */
async function questionnaires(browser) {
  const post = async (path, token, body) => {
    const res = await fetch(`${URL_}${path}`, { method: 'POST', headers: { 'Content-Type': 'application/json', ...(token ? { Authorization: `Bearer ${token}` } : {}) }, body: JSON.stringify(body) });
    const v = await res.json();
    check(res.ok, `${path}: ${res.status} ${JSON.stringify(v)}`);
    return v;
  };
  const get = async (path, token) => (await fetch(`${URL_}${path}`, { headers: { Authorization: `Bearer ${token}` } })).json();
  const { token, participant: number } = await post('/api/studies/hri26/join', null, { external_id: `${externalId}-q` });
  const deadline = Date.now() + 120_000;
  for (;;) {
    check(Date.now() < deadline, 'hri26: reaching the questionnaires took over 120 s');
    const { step } = await get('/api/session/step?wait_ms=20000', token);
    if (step.kind === 'questionnaire') break;
    if (step.kind === 'query') {
      const q = await get('/api/session/query', token);
      await post('/api/session/answer', token, { round: q.round, index: q.index, answer: ['state1', 'state2', 'equal'][q.index % 3], client_ms: 500 });
    } else if (step.kind === 'break') continue;
    else {
      const body = { kind: step.kind };
      if (step.kind === 'preference') body.text = 'API walk to the questionnaires.';
      if (step.kind === 'likert') body.values = [4, 4, 4, 4];
      if (step.kind === 'ranking') body.values = step.models.map((_, i) => i + 1);
      await post('/api/session/steps', token, body);
    }
  }
  log('questionnaires: SUS and NASA-TLX in the browser');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  // the bare token, as pages before the {token, external_id} record stored it
  await context.addInitScript(([t]) => localStorage.setItem('attune.session.hri26', t), [token]);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.goto(`${URL_}/join/hri26`);
  const seen = [];
  while (seen.length < 2) {
    await stepIs(page, 'questionnaire');
    const title = await heading(page);
    const items = await page.locator('fieldset.item').count();
    seen.push([title, items]);
    await phoneQuestionnaire(browser, token, items === 10 ? 'sus' : 'nasa-tlx');
    // Continue with an item unanswered names it and keeps the page.
    await page.getByRole('button', { name: 'Continue' }).click();
    check((await page.locator('[role="alert"]').textContent()).includes('Please answer item'), 'unanswered items are named');
    for (let k = 0; k < items; k++) await page.locator(`fieldset#fs-${k} .tile`).nth((k * 3) % (items === 10 ? 5 : 21)).click();
    await page.locator('main h1').evaluate((e) => e.scrollIntoView());
    await shot(page, `06${seen.length === 1 ? 'c' : 'd'}-questionnaire-${items === 10 ? 'sus' : 'nasa-tlx'}`);
    await audit(page, `questionnaire ${items === 10 ? 'SUS' : 'NASA-TLX'}`);
    await page.getByRole('button', { name: 'Continue' }).click();
    await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, title, { timeout: WAIT });
  }
  const counts = seen.map(([, n]) => n).sort((a, b) => a - b);
  check(JSON.stringify(counts) === '[6,10]', `SUS (10 items) and NASA-TLX (6 items), got ${JSON.stringify(seen)}`);
  check(errors.length === 0, `the questionnaire pages had errors:\n  ${errors.join('\n  ')}`);
  const steps = await (await fetch(`${URL_}/api/researcher/studies/hri26/export/steps.jsonl`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).text();
  const mine = steps.split('\n').filter(Boolean).map((l) => JSON.parse(l)).filter((r) => r.participant === number && r.step.startsWith('questionnaire:'));
  const stored = mine.map((r) => r.payload.values.length).sort((a, b) => a - b);
  check(JSON.stringify(stored) === '[6,10]', `steps.jsonl holds the SUS and NASA-TLX values, got ${JSON.stringify(mine)}`);
  await context.close();
}

/** The same questionnaire on a 390x844 phone: the SUS tiles show their number above their words,
 *  NASA-TLX's 21 points wrap into rows of equal tiles, and the top bar keeps the study's title. */
async function phoneQuestionnaire(browser, token, which) {
  const context = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 3, isMobile: true, hasTouch: true });
  await context.addInitScript(([t]) => localStorage.setItem('attune.session.hri26', t), [token]);
  const page = await context.newPage();
  await page.goto(`${URL_}/join/hri26`);
  await stepIs(page, 'questionnaire');
  const layout = await page.evaluate(() => {
    const box = (e) => e.getBoundingClientRect();
    const first = document.querySelector('fieldset#fs-0');
    const tiles = [...first.querySelectorAll('.tile > span')].map(box);
    const number = first.querySelector('.tile b');
    const words = first.querySelector('.tile small');
    return {
      widths: tiles.map((t) => t.width), rows: new Set(tiles.map((t) => Math.round(t.top))).size,
      stacked: number && words ? box(words).top >= box(number).bottom - 1 : null,
      title: document.getElementById('study-title').textContent ? box(document.getElementById('study-title')).width : 0,
      overflow: document.documentElement.scrollWidth > window.innerWidth,
    };
  });
  check(layout.title > 100, `${which} on a phone: the top bar keeps the study's title (${layout.title.toFixed(0)} px wide)`);
  check(!layout.overflow, `${which} on a phone: nothing wider than the screen`);
  const spread = Math.max(...layout.widths) - Math.min(...layout.widths);
  check(spread < 1, `${which} on a phone: every tile of a scale is as wide as the others (${layout.widths.map((w) => w.toFixed(1)).join(', ')})`);
  if (which === 'sus') check(layout.stacked === true, 'SUS on a phone: each answer\'s number stands above its words');
  else check(layout.rows === 3, `NASA-TLX on a phone: the 21 points in three rows of seven, got ${layout.rows} rows`);
  await shot(page, `06${which === 'sus' ? 'e' : 'f'}-questionnaire-${which}-phone`);
  await audit(page, `questionnaire ${which} on a phone`);
  await context.close();
}

function parseCsv(text) {
  const rows = [];
  let row = [], field = '', quoted = false;
  for (let i = 0; i < text.length; i++) {
    const c = text[i];
    if (quoted) {
      if (c === '"' && text[i + 1] === '"') { field += '"'; i++; } else if (c === '"') quoted = false; else field += c;
    } else if (c === '"') quoted = true;
    else if (c === ',') { row.push(field); field = ''; }
    else if (c === '\n') { row.push(field); rows.push(row); row = []; field = ''; }
    else if (c !== '\r') field += c;
  }
  if (field || row.length) { row.push(field); rows.push(row); }
  return rows;
}

async function researcher(browser, streamNotes) {
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 }, acceptDownloads: true });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));

  // the console works under the server's Content-Security-Policy too: anything it blocks fails the test
  page.on('console', (m) => { if (/Content Security Policy/.test(m.text())) errors.push(`blocked by the CSP: ${m.text()}`); });

  log('researcher: sign in');
  await page.goto(`${URL_}/researcher`);
  await page.getByLabel('Researcher token').waitFor({ timeout: WAIT });
  await audit(page, 'console sign-in');
  await page.getByLabel('Researcher token').fill(RESEARCHER);
  await page.getByRole('button', { name: 'Sign in' }).click();
  await page.getByRole('button', { name: 'demo', exact: true }).click({ timeout: WAIT });
  const row = page.locator('#participants tr', { hasText: externalId });
  await row.waitFor({ timeout: WAIT });
  check((await row.textContent()).includes('completed'), `the console shows the participant finished: ${await row.textContent()}`);
  // a round all answered and one not begun must not look alike (a participant of the start checks is at consent)
  const fullBar = row.locator('progress').first();
  const emptyBar = page.locator('#participants progress[value="0"]').first();
  check(await fullBar.getAttribute('value') === await fullBar.getAttribute('max'), 'the finished participant answered every query of the round');
  check(!(await fullBar.screenshot()).equals(await emptyBar.screenshot({ timeout: WAIT })), 'a 0-answered bar is drawn like a full one');
  // the console's summary, search, filter and the jobs summarised, failures first
  const summary = await page.locator('#participants-summary').textContent();
  check(/\d+ participants/.test(summary) && summary.includes('completed'), `the participants summary: ${summary}`);
  const jobsLine = await page.locator('#jobs-summary').textContent({ timeout: WAIT });
  check(/\d+ done/.test(jobsLine), `the jobs summarised by status: ${jobsLine}`);
  await page.getByLabel('Find (external id or #)').fill(externalId);
  await page.waitForFunction(() => document.querySelectorAll('#participants tbody tr').length === 1, null, { timeout: WAIT });
  await page.getByLabel('Show', { exact: true }).selectOption('pilots');
  await page.waitForFunction(() => document.querySelectorAll('#participants tbody tr').length === 0, null, { timeout: WAIT });
  await page.getByLabel('Show', { exact: true }).selectOption('all');
  await page.getByLabel('Find (external id or #)').fill('');
  await row.waitFor({ timeout: WAIT });
  await shot(page, '11-console');
  await audit(page, 'console (study list and participants)');

  log('researcher: the server load');
  await page.locator('#server summary').click();
  const load = page.locator('#server-load');
  await load.waitFor({ timeout: WAIT });
  if (streamNotes.participant === 'live' || streamNotes.participant === 'connecting') {
    // the participant's views went through the frame cache: the panel says how many it saved
    await page.waitForFunction(() => /Render thread busy\s*\d+%/.test(document.querySelector('#server-load')?.textContent ?? ''), null, { timeout: WAIT });
    const text = await load.textContent();
    check(/Cache hit rate\s*\d+% since the server started/.test(text), `the server panel gives the cache's hit rate: ${text}`);
    check(/Frames drawn ahead\s*\d+ \(\d+ of them asked for/.test(text), `the server panel says how many frames were drawn ahead and used: ${text}`);
    log(`researcher: the server panel says ${text}`);
  }
  await load.scrollIntoViewIfNeeded();
  await shot(page, '11c-console-server-load');
  await audit(page, 'console (server load)');
  await page.locator('#server summary').click();

  log('researcher: export answers.csv');
  const [download] = await Promise.all([
    page.waitForEvent('download', { timeout: WAIT }),
    page.getByRole('button', { name: 'answers.csv' }).click(),
  ]);
  const file = join(tmpdir(), `attune-e2e-answers-${process.pid}.csv`);
  await download.saveAs(file);
  const rows = parseCsv(readFileSync(file, 'utf8'));
  const header = rows[0];
  const col = (name) => header.indexOf(name);
  check(col('external_id') >= 0 && col('query_index') >= 0 && col('client_ms') >= 0, `answers.csv has its columns: ${header}`);
  const mine = rows.slice(1).filter((r) => r[col('external_id')] === externalId);
  const indices = mine.map((r) => Number(r[col('query_index')])).sort((a, b) => a - b);
  check(JSON.stringify(indices) === JSON.stringify([0, 1, 2, 3, 4, 5, 6, 7, 8, 9]), `answers.csv holds each of the participant's 10 answers once, got query indices ${indices}`);
  for (const r of mine) {
    check(Number(r[col('client_ms')]) > 0, `each answer has a browser response time: ${r}`);
    const events = JSON.parse(r[col('events')] || '[]');
    check(events.some((e) => e.kind === 'show' && e.which === 2), `each answer's events record showing State 2: ${r[col('events')]}`);
  }

  const people = (await (await fetch(`${URL_}/api/researcher/studies/demo/export/participants.jsonl`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).text())
    .trim().split('\n').map((l) => JSON.parse(l));
  const me = people.find((p) => p.external_id === externalId);
  check(me?.study_id === 'e2e-study' && me?.session_id === `session-${externalId}`, `participants.jsonl keeps the recruiter's study and session ids: ${JSON.stringify(me)}`);

  log('researcher: participant detail and a learned model');
  await row.getByRole('button').first().click();
  await page.locator('#answers tbody tr').nth(9).waitFor({ timeout: WAIT });
  const model = page.getByRole('button', { name: /View model: stove, 10 answers/ });
  await model.click({ timeout: WAIT });
  await page.locator('#model-view').scrollIntoViewIfNeeded();
  // The learned model's point cloud must actually arrive: without a renderer this FAILS.
  const result = await page.waitForFunction(() => {
    const v = document.querySelector('#model-view .view');
    if (!v) return null;
    if (v.dataset.status === 'unavailable') return { unavailable: v.querySelector('.view-msg')?.textContent ?? '' };
    if (v.dataset.error) return { error: v.dataset.error };
    const img = v.querySelector('img');
    return img?.src && img.complete && img.naturalWidth > 0 ? { ok: img.naturalWidth } : null;
  }, null, { timeout: 30_000 }).then((h) => h.jsonValue()).catch(() => ({ timeout: true }));
  await shot(page, '12-console-model');
  if (result.ok) {
    const alts = await page.locator('#model-view .view img').evaluateAll((imgs) => imgs.map((i) => i.alt));
    check(/^Learned calibrated feature of participant \d+, stove after 10 answers, at .+ \d\.\d\d: point cloud/.test(alts[0] ?? ''), `the learned model's picture says what it shows: "${alts[0]}"`);
  }
  await audit(page, 'console (a participant and a model view open)');

  log('researcher: analysis');
  // Only this participant of the demo study rated and ranked: n = 1 for every model, the ANOVA
  // has too few participants, and the mean ranks are their ranks 1..k.
  const analysis = page.locator('#analysis');
  const s1 = analysis.locator('table[id$="-likert"] tbody tr[data-item="S1"]').first();
  await s1.waitFor({ timeout: WAIT });
  const models = await analysis.locator('table[id$="-likert"]').first().locator('thead th[data-model]').evaluateAll((ths) => ths.map((t) => [t.dataset.model, t.textContent]));
  check(models.length === 3 && models.some(([m, t]) => m === 'base' && t === 'Base feature') && models.some(([m, t]) => /^trained_\d+$/.test(m) && /^Learned, \d+ answers$/.test(t)),
    `the Likert table has a column per model, labelled as in the console: ${JSON.stringify(models)}`);
  const cells = await s1.locator('td[data-model]').evaluateAll((tds) => tds.map((t) => [t.dataset.n, t.textContent]));
  check(cells.length === 3 && cells.every(([n, t]) => n === '1' && t === '5.00 ± 0.00 (1)'), `S1 shows the participant's rating 5 once for each model: ${JSON.stringify(cells)}`);
  check((await s1.textContent()).includes('perceives accurately') && (await s1.locator('td').last().textContent()) === 'not enough data', `S1 has its text and no ANOVA with one participant: ${await s1.textContent()}`);
  const ranks = await analysis.locator('table[id$="-ranking"]').first().locator('tbody tr').evaluateAll((trs) => trs.map((tr) => [tr.children[1].textContent, tr.children[2].textContent]));
  const means = ranks.map(([, t]) => Number(t.split(' ± ')[0]));
  check(ranks.length === 3 && ranks.every(([n]) => n === '1') && JSON.stringify([...means].sort()) === JSON.stringify([1, 2, 3]),
    `the mean rank per model is the participant's ranking (n = 1, ranks 1..3): ${JSON.stringify(ranks)}`);
  check((await page.locator('#analysis-notes').textContent()).includes('ranks 1 = best'), 'the analysis shows its notes');
  await page.getByRole('button', { name: 'Close the model view' }).click(); // the screenshot shows the analysis
  await page.locator('#analysis').evaluate((el) => el.scrollIntoView({ block: 'start' }));
  await shot(page, '13-console-analysis');
  await audit(page, 'console (analysis)');
  check(errors.length === 0, `the console had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
  if (!result.ok) {
    const why = result.unavailable !== undefined ? `the render stream is unavailable: ${result.unavailable}`
      : result.error ? `the render stream answered an error: ${result.error}`
      : 'no frame of the model arrived within 30 s';
    throw new Error(`the researcher's view of the learned model shows no point cloud: ${why} (participant view: ${streamNotes.participant})`);
  }
}

/** The screens participants come on: each is walked from the join link to the first answered
 *  query and one model inspection. `touch`: a touch screen without a mouse (tablet, phone). */
const SCREENS = [
  { name: 'laptop-1366x768', width: 1366, height: 768, dpr: 1 },
  { name: 'desktop-1920x1080', width: 1920, height: 1080, dpr: 1 },
  { name: 'qhd-2560x1440', width: 2560, height: 1440, dpr: 1 },
  { name: 'windows-125pc-1536x864', width: 1536, height: 864, dpr: 1.25 },
  { name: '4k-150pc-2560x1440', width: 2560, height: 1440, dpr: 1.5 },
  { name: 'macbook-air-1440x900-2x', width: 1440, height: 900, dpr: 2 },
  { name: 'macbook-pro-1512x982-2x', width: 1512, height: 982, dpr: 2 },
  { name: 'ipad-portrait-820x1180-2x', width: 820, height: 1180, dpr: 2, touch: true },
  { name: 'ipad-landscape-1180x820-2x', width: 1180, height: 820, dpr: 2, touch: true },
  { name: 'phone-portrait-390x844-3x', width: 390, height: 844, dpr: 3, touch: true },
  { name: 'phone-landscape-844x390-3x', width: 844, height: 390, dpr: 3, touch: true },
];

/** What each screen got: the view's size, the frame it asked for and was sent (for the
 *  benchmark of the frames each screen gets, `attune bench frames`). */
const screenFrames = [];

/** Checks the view on screen: no error overlay, a frame of `show` drawn at the size the page
 *  asked for, within the server's budget; returns the view's size and the frame's. */
async function viewDrawn(page, screen, show, where) {
  const got = await page.waitForFunction((want) => {
    const v = document.querySelector('.view');
    if (!v) return null;
    if (v.dataset.error) return { error: v.dataset.error };
    if (v.dataset.status === 'unavailable') return { error: v.querySelector('.view-msg')?.textContent };
    const img = v.querySelector('img');
    if (img.dataset.show !== want || !img.complete || !img.naturalWidth) return null;
    return { frame: v.dataset.frame, natural: `${img.naturalWidth}x${img.naturalHeight}`, css: `${v.clientWidth}x${v.clientHeight}`, dpr: devicePixelRatio };
  }, JSON.stringify(show), { timeout: WAIT }).then((h) => h.jsonValue()).catch(() => ({ error: 'no frame arrived' }));
  check(!got.error, `${screen.name}, ${where}: the view shows an error or nothing: ${got.error}`);
  check(got.frame === got.natural, `${screen.name}, ${where}: the frame drawn (${got.natural}) is the size asked for (${got.frame})`);
  const overlay = await page.locator('.view-msg').isVisible();
  check(!overlay, `${screen.name}, ${where}: an error overlay is shown: ${await page.locator('.view-msg').textContent()}`);
  return got;
}

/** Fails unless each locator is wholly inside the viewport (nothing to scroll to reach it) and
 *  the page does not scroll sideways. */
async function inReach(page, screen, where, locators) {
  const vp = page.viewportSize();
  for (const [name, loc] of locators) {
    const b = await loc.boundingBox();
    const inside = b && b.y >= 0 && b.x >= 0 && b.y + b.height <= vp.height + 0.5 && b.x + b.width <= vp.width + 0.5;
    if (!inside && SHOTS) await page.screenshot({ path: join(SHOTS, `FAILED-${screen.name}.png`), scale: 'css' });
    check(b && b.y >= 0 && b.x >= 0 && b.y + b.height <= vp.height + 0.5 && b.x + b.width <= vp.width + 0.5,
      `${screen.name}, ${where}: ${name} is out of reach without scrolling (${JSON.stringify(b)} in ${vp.width}x${vp.height})`);
  }
  const sideways = await page.evaluate(() => document.scrollingElement.scrollWidth - innerWidth);
  check(sideways <= 0, `${screen.name}, ${where}: the page scrolls sideways by ${sideways} px`);
}

/** A one-finger drag and a two-finger pinch on the view, as touch events (Chromium makes the
 *  pointer events the view listens to): the camera turns, then zooms. */
async function touchOrbitAndPinch(page, cdp, screen) {
  const b = await page.locator('.view').boundingBox();
  const [cx, cy] = [b.x + b.width / 2, b.y + b.height / 2];
  const camera = async () => JSON.parse(await page.locator('.view').getAttribute('data-camera') ?? '{}');
  const touch = (type, points) => cdp.send('Input.dispatchTouchEvent', { type, touchPoints: points.map(([x, y], id) => ({ x, y, id })) });
  const before = await camera();
  await touch('touchStart', [[cx, cy]]);
  for (let i = 1; i <= 6; i++) await touch('touchMove', [[cx - i * 12, cy]]);
  await touch('touchEnd', []);
  await page.waitForFunction((b4) => document.querySelector('.view').dataset.camera !== b4, JSON.stringify(before), { timeout: WAIT })
    .catch(() => check(false, `${screen.name}: a one-finger drag turns the camera (still ${JSON.stringify(before)})`));
  const turned = await camera();
  check(typeof turned.yaw === 'number' && (before.preset || turned.yaw !== before.yaw), `${screen.name}: a one-finger drag turns the camera: ${JSON.stringify(before)} -> ${JSON.stringify(turned)}`);
  await touch('touchStart', [[cx - 30, cy], [cx + 30, cy]]);
  for (let i = 1; i <= 6; i++) await touch('touchMove', [[cx - 30 - i * 10, cy], [cx + 30 + i * 10, cy]]);
  await touch('touchEnd', []);
  await page.waitForFunction((d) => JSON.parse(document.querySelector('.view').dataset.camera).distance < d, turned.distance, { timeout: WAIT })
    .catch(() => check(false, `${screen.name}: spreading two fingers zooms in (distance ${turned.distance})`));
}

async function screenWalk(browser, screen) {
  const context = await browser.newContext({
    viewport: { width: screen.width, height: screen.height }, deviceScaleFactor: screen.dpr,
    isMobile: !!screen.touch, hasTouch: !!screen.touch,
  });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  page.on('console', (m) => { if (m.type() === 'error' && !/WebSocket|404|Failed to load resource/.test(m.text())) errors.push(`console: ${m.text()}`); });
  // the pages work under the server's Content-Security-Policy: anything it blocks fails the test
  page.on('console', (m) => { if (/Content Security Policy/.test(m.text())) errors.push(`blocked by the CSP: ${m.text()}`); });
  const press = (loc) => (screen.touch ? loc.tap() : loc.click());
  const id = `e2e-screen-${screen.name}-${started}`;
  log(`screen ${screen.name}: join`);
  await page.goto(`${URL_}/join/demo?PROLIFIC_PID=${id}`);
  await stepIs(page, 'consent');
  await press(page.getByLabel('I have read the information above and agree to take part.'));
  await press(page.getByRole('button', { name: 'Start the study' }));
  await stepIs(page, 'instructions');
  while (await currentStep(page) === 'instructions') {
    const h = await heading(page);
    await press(page.getByRole('button', { name: /^(Next page|I understand, begin)$/ }));
    await page.waitForFunction((old) => document.body.dataset.step !== 'instructions' || document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
  }
  await stepIs(page, 'preference');
  await page.locator('#preference-text').fill('Far from the stove when it is hot.');
  await press(page.getByRole('button', { name: 'Continue' }));

  await queryShown(page, 1);
  const s1 = await viewDrawn(page, screen, { kind: 'state', which: 1 }, 'query 1, State 1');
  const show2 = page.getByRole('button', { name: /^Show State 2/ });
  await inReach(page, screen, 'query 1', [['the picture', page.locator('.view-frame')], ['Show State 1', page.getByRole('button', { name: /^Show State 1/ })],
    ['Show State 2', show2], ...['state1', 'equal', 'state2'].map((a) => [`the answer ${a}`, page.locator(`.answer[data-answer="${a}"]`)]),
    ['the question', page.locator('#query-prompt')]]);
  const fontPx = await page.locator('#query-prompt').evaluate((e) => parseFloat(getComputedStyle(e).fontSize));
  check(fontPx >= 14, `${screen.name}: the question is readable (${fontPx} px)`);
  await press(show2);
  await viewDrawn(page, screen, { kind: 'state', which: 2 }, 'query 1, State 2');
  await page.locator('.answer:enabled').first().waitFor({ timeout: WAIT });
  // the screenshot from the preset camera, before the touch gestures move it
  await shotAlways(page, `screens/${screen.name}-query`);
  if (screen.touch) {
    const cdp = await context.newCDPSession(page);
    await touchOrbitAndPinch(page, cdp, screen);
    await viewDrawn(page, screen, { kind: 'state', which: 2 }, 'query 1 after touch orbit and pinch');
    const hint = await page.locator('#answer-hint').textContent();
    check(/Tap/.test(hint), `${screen.name}: on a touch screen the hint says to tap: "${hint}"`);
  }
  await press(page.locator('.answer[data-answer="state2"]'));
  await queryShown(page, 2);
  screenFrames.push({ screen: screen.name, viewport: `${screen.width}x${screen.height}`, dpr: screen.dpr, view_css: s1.css, frame: s1.frame });

  // The other queries through the API, as `attune simulate` would; then the break and the first
  // model inspection in the browser.
  const token = await page.evaluate(() => JSON.parse(localStorage.getItem('attune.session.demo')).token);
  await answerRestByApi(token);
  await page.reload();
  for (let guard = 0; guard < 3 && await currentStep(page) === 'break'; guard++) {
    await page.waitForFunction(() => document.body.dataset.step !== 'break', null, { timeout: 120_000 });
  }
  await stepIs(page, 'likert');
  const ctx = await page.locator('#context-value').textContent();
  const model = { kind: 'model', position: 0, context: await page.locator('#context-slider').evaluate((e) => Number(e.value)) };
  const m = await viewDrawn(page, screen, model, `model inspection (${ctx})`);
  await inReach(page, screen, 'model inspection', [['the picture', page.locator('.view-frame')],
    ['Relationship 1', page.getByRole('button', { name: 'Relationship 1', exact: true })],
    ['Relationship 3', page.getByRole('button', { name: 'Relationship 3', exact: true })]]);
  await page.locator('#context-slider').scrollIntoViewIfNeeded();
  await page.locator('#context-slider').focus();
  await page.keyboard.press('End');
  await viewDrawn(page, screen, { ...model, context: await page.locator('#context-slider').evaluate((e) => Number(e.max)) }, 'model inspection, highest context');
  await page.evaluate(() => window.scrollTo(0, 0));
  await shotAlways(page, `screens/${screen.name}-inspect`);
  for (let k = 0; k < 4; k++) await press(page.locator(`fieldset#fs-${k} .tile`).nth(3));
  const h = await heading(page);
  await press(page.getByRole('button', { name: 'Save rating' }));
  await page.waitForFunction((old) => document.querySelector('main h1')?.textContent !== old, h, { timeout: WAIT });
  screenFrames.at(-1).inspect_frame = m.frame;
  const { participants } = await (await fetch(`${URL_}/api/researcher/studies/demo/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  const me = participants.find((p) => p.external_id === id);
  const kind = !screen.touch ? 'desktop' : Math.min(screen.width, screen.height) < 600 ? 'phone' : 'tablet';
  check(me?.device === kind && me?.screen === `${screen.width}x${screen.height}@${screen.dpr}`,
    `${screen.name}: the participant is recorded as a ${kind} with its screen, got ${me?.device} ${me?.screen}`);
  check(errors.length === 0, `${screen.name}: the page had errors:\n  ${errors.join('\n  ')}`);
  log(`screen ${screen.name}: view ${s1.css} CSS px at ${screen.dpr}x, frame ${s1.frame}; inspection frame ${m.frame}`);
  await context.close();
}

/** A screenshot whether or not ATTUNE_SCREENSHOTS is set elsewhere: into its folder. */
async function shotAlways(page, name) {
  if (!SHOTS) return;
  mkdirSync(join(SHOTS, 'screens'), { recursive: true });
  // at CSS size: a 3x phone's picture would be 9 times larger and show nothing more
  await page.screenshot({ path: join(SHOTS, `${name}.png`), scale: 'css' });
}

/** Answers the current round's remaining queries through the API. */
async function answerRestByApi(token) {
  const auth = { Authorization: `Bearer ${token}` };
  for (let guard = 0; guard < 100; guard++) {
    const { step } = await (await fetch(`${URL_}/api/session/step`, { headers: auth })).json();
    if (step.kind !== 'query') return;
    const q = await (await fetch(`${URL_}/api/session/query`, { headers: auth })).json();
    const res = await fetch(`${URL_}/api/session/answer`, { method: 'POST', headers: { ...auth, 'Content-Type': 'application/json' },
      body: JSON.stringify({ round: q.round, index: q.index, answer: ['state1', 'state2', 'equal'][q.index % 3], client_ms: 900 }) });
    check(res.ok, `answering query ${q.index} by the API: ${res.status} ${await res.text()}`);
  }
}

/** Stands in for the recruiting platform's site, which the end pages send participants back to. */
async function recruiterSite(context) {
  await context.route('https://recruiter.example/**', (route) => route.fulfill({ status: 200, contentType: 'text/html', body: '<!doctype html><title>recruiter</title><p>Back at the recruiter.</p>' }));
}

/** The end page shows `outcome`'s code and a button back to the recruiter at `redirect`. */
async function endPageIs(page, outcome, code, redirect) {
  await page.waitForFunction((o) => document.body.dataset.outcome === o, outcome, { timeout: WAIT });
  const shown = (await page.locator('#completion-code').textContent({ timeout: WAIT }))?.trim();
  check(shown === code, `the ${outcome} page shows the code ${code}: "${shown}"`);
  const href = await page.locator('#back-to-recruiter').getAttribute('href');
  check(href === redirect, `the ${outcome} page's button goes back to the recruiter: ${href}`);
}

/** "I do not agree": the study ends at consent with the declined code, and nothing is kept but that. */
async function declinedConsent(browser) {
  log('declined consent: the declined code, and back to the recruiter on its own');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(context);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const id = `e2e-declines-${started}`;
  await page.goto(`${URL_}/join/paid?PROLIFIC_PID=${id}&STUDY_ID=st-${started}&SESSION_ID=se-${started}`);
  await stepIs(page, 'consent');
  await page.getByRole('button', { name: 'I do not agree' }).click();
  await stepIs(page, 'done');
  await endPageIs(page, 'declined', 'CDECLINE', `https://recruiter.example/complete?cc=CDECLINE&pid=${id}`);
  check((await page.locator('main').textContent()).includes('Nothing about you was kept'), 'the page says what was kept');
  await shot(page, '11-declined');
  await audit(page, 'declined');
  const list = await (await fetch(`${URL_}/api/researcher/studies/paid/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  const row = list.participants?.[0];
  check(row?.outcome === 'declined' && row.external_id === null && row.device === null, `stored: the outcome only: ${JSON.stringify(row)}`);
  await page.waitForURL(/^https:\/\/recruiter\.example\//, { timeout: WAIT });
  check(page.url() === `https://recruiter.example/complete?cc=CDECLINE&pid=${id}`, `redirected with the code: ${page.url()}`);
  check(errors.length === 0, `the declined page had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** Withdrawing mid-study: asked to confirm, then everything is erased and the study ends. */
async function withdrawal(browser) {
  log('withdrawal: confirmed in a dialog, the data erased, the withdrawn code');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(context);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const id = `e2e-withdraws-${started}`;
  await page.goto(`${URL_}/join/paid?PROLIFIC_PID=${id}`);
  await stepIs(page, 'consent');
  check(await page.locator('#withdraw').isHidden(), 'no withdraw button on the consent page ("I do not agree" is there)');
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await page.getByRole('button', { name: 'Start the study' }).click();
  await stepIs(page, 'instructions');
  await page.getByRole('button', { name: 'Withdraw from the study' }).click();
  check(await page.locator('#withdraw-dialog').isVisible(), 'withdrawing asks first');
  await audit(page, 'withdraw dialog');
  await shot(page, '12-withdraw-confirm');
  await page.getByRole('button', { name: 'Keep taking part' }).click();
  check(await page.locator('#withdraw-dialog').isHidden() && await currentStep(page) === 'instructions', 'keeping on changes nothing');
  await page.getByRole('button', { name: 'Withdraw from the study' }).click();
  await page.getByRole('button', { name: 'Withdraw and erase my data' }).click();
  await stepIs(page, 'done');
  await endPageIs(page, 'withdrawn', 'CWITHDRW', `https://recruiter.example/complete?cc=CWITHDRW&pid=${id}`);
  check(await page.locator('#withdraw').isHidden(), 'nothing left to withdraw');
  await page.getByRole('button', { name: 'Stay on this page' }).click();
  await audit(page, 'withdrawn');
  const list = await (await fetch(`${URL_}/api/researcher/studies/paid/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  const row = list.participants?.find((p) => p.outcome === 'withdrawn');
  check(row && row.external_id === null && row.answered.every((r) => r.answered === 0) && JSON.stringify(list).indexOf(id) < 0,
    `erased, a tombstone without the id: ${JSON.stringify(row)}`);
  check(errors.length === 0, `the withdrawal had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** A pilot session opened for the researcher: the real flow in the browser, marked pilot, in no
 *  export unless asked for. */
async function pilotSession(browser) {
  log('pilot: opened by the API, walked in the browser, left out of the export');
  const auth = { Authorization: `Bearer ${RESEARCHER}` };
  const opened = await fetch(`${URL_}/api/researcher/studies/paid/pilots`, { method: 'POST', headers: auth });
  check(opened.status === 201, `a pilot session: ${opened.status} ${await opened.clone().text()}`);
  const pilot = await opened.json();
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.goto(`${URL_}${pilot.url}`);
  await stepIs(page, 'consent');
  check(!page.url().includes('#'), `the token leaves the address bar: ${page.url()}`);
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await page.getByRole('button', { name: 'Start the study' }).click();
  await stepIs(page, 'instructions');
  await page.reload();
  await stepIs(page, 'instructions'); // the pilot's session is this browser's
  const list = await (await fetch(`${URL_}/api/researcher/studies/paid/participants`, { headers: auth })).json();
  const row = list.participants.find((p) => p.number === pilot.participant);
  check(row?.pilot === true && row.step.kind === 'instructions', `the console marks the pilot where it is: ${JSON.stringify(row)}`);
  const csv = await (await fetch(`${URL_}/api/researcher/studies/paid/export/participants.csv`, { headers: auth })).text();
  check(!csv.split('\n').some((l) => l.startsWith(`${pilot.participant},`)), `no pilot in the export: ${csv}`);
  const all = await (await fetch(`${URL_}/api/researcher/studies/paid/export/participants.csv?include_pilots=true`, { headers: auth })).text();
  check(all.split('\n').some((l) => l.startsWith(`${pilot.participant},`)), `the pilot when asked for: ${all}`);
  check(errors.length === 0, `the pilot had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** In the lab, one computer: a participant who has ended is not carried over to the next person;
 *  the researcher starts the next one in one step; a reload mid-study still resumes. */
async function labComputer(browser) {
  log('lab: two participants in turn on one browser');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(context);
  const page = await context.newPage();
  await page.goto(`${URL_}/join/paid`);
  await stepIs(page, 'consent');
  await page.getByRole('button', { name: 'I do not agree' }).click();
  await stepIs(page, 'done');
  await page.getByRole('button', { name: 'Stay on this page' }).click();
  await page.reload();
  await stepIs(page, 'done'); // the end page in its own tab, on a reload
  await page.getByRole('button', { name: 'Stay on this page' }).click();
  // A new tab on the same computer, from the same bare link: someone who ended is never resumed.
  const other = await context.newPage();
  await other.goto(`${URL_}/join/paid`);
  await stepIs(other, 'consent');
  await other.close();
  await page.locator('summary', { hasText: 'the next participant on this computer' }).click();
  await page.getByLabel('Their id (optional, e.g. P07)').fill(`lab-P02-${started}`);
  await page.getByRole('button', { name: 'Start the next participant' }).click();
  await stepIs(page, 'consent');
  check(new URL(page.url()).searchParams.get('external_id') === `lab-P02-${started}`, `the next participant's link carries their id: ${page.url()}`);
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await page.getByRole('button', { name: 'Start the study' }).click();
  await stepIs(page, 'instructions');
  await page.reload();
  await stepIs(page, 'instructions'); // mid-study, a reload resumes
  const list = await (await fetch(`${URL_}/api/researcher/studies/paid/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  const next = list.participants.find((p) => p.external_id === `lab-P02-${started}`);
  check(next && next.step.kind === 'instructions' && next.outcome === null, `the second participant is a participant of their own: ${JSON.stringify(next)}`);
  await context.close();
}

/** Consent and the one instruction page of a demo-shaped study. */
async function consentAndInstructions(page) {
  await stepIs(page, 'consent');
  await page.getByLabel('I have read the information above and agree to take part.').check();
  await page.getByRole('button', { name: 'Start the study' }).click();
  await stepIs(page, 'instructions');
  await page.getByRole('button', { name: 'I understand, begin' }).click();
}

/** Answers the query on show in the browser: State 2 looked at, then `answer`. */
async function answerInBrowser(page, answer) {
  await page.getByRole('button', { name: /^Show State 2/ }).click();
  await page.locator(`.answer[data-answer="${answer}"]`).click();
}

/** Walks a participant to the end through the API (queries, checks as asked, the break, the
 *  Likert pages, the ranking); returns the completion code. */
async function finishByApi(token) {
  const headers = { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' };
  const post = async (path, body) => {
    const r = await fetch(`${URL_}${path}`, { method: 'POST', headers, body: JSON.stringify(body) });
    check(r.ok, `${path}: ${r.status} ${await r.text()}`);
  };
  for (let guard = 0; guard < 100; guard++) {
    const { step } = await (await fetch(`${URL_}/api/session/step?wait_ms=20000`, { headers })).json();
    if (step.kind === 'done') return step.completion_code;
    if (step.kind === 'query') {
      const q = await (await fetch(`${URL_}/api/session/query`, { headers })).json();
      await post('/api/session/answer', { round: q.round, index: q.index, answer: 'state1', client_ms: 1500 });
    } else if (step.kind === 'attention_check') {
      await post('/api/session/steps', { kind: 'attention_check', answer: step.prompt.includes('“State 2”') ? 'state2' : step.prompt.includes('“State 1”') ? 'state1' : 'equal', at: step.at });
    } else if (step.kind === 'likert') {
      await post('/api/session/steps', { kind: 'likert', values: step.items.map(() => 4), at: step.at });
    } else if (step.kind === 'ranking') {
      await post('/api/session/steps', { kind: 'ranking', values: step.models.map((_, i) => i + 1), at: step.at });
    } else if (step.kind !== 'break') {
      throw new Error(`finishing by the API: an unexpected ${step.kind} step`);
    }
  }
  throw new Error('finishing by the API: more than 100 steps');
}

/** The session token this browser keeps for `slug`. */
const sessionToken = (page, slug) => page.evaluate((k) => JSON.parse(localStorage.getItem(k) ?? '{}').token, `attune.session.${slug}`);

/** The comprehension quiz and the attention checks (`checked`: checks after the 3rd and 6th
 *  answers, the study ended after two failed): a wrong try at the quiz then a right one, a
 *  passed and a failed check; then one participant who fails both checks and one who fails the
 *  quiz twice, each sent back to the recruiter with their outcome's code. */
async function checks(browser) {
  log('checks: the quiz (wrong, then right), a passed and a failed attention check');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(context);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const id = `e2e-checks-${started}`;
  await page.goto(`${URL_}/join/checked?PROLIFIC_PID=${id}`);
  await consentAndInstructions(page);
  await stepIs(page, 'comprehension');
  await shot(page, '03a-comprehension');
  await audit(page, 'comprehension quiz');
  await page.getByRole('radio', { name: 'State 1', exact: true }).check();
  await page.getByRole('radio', { name: 'No: I answer by my own preference' }).check();
  await page.getByRole('button', { name: 'Check my answers' }).click();
  await page.locator('.quiz.wrong').waitFor({ timeout: WAIT });
  const lead = await page.locator('main .lead').textContent();
  check(lead.includes('question 1 was not answered right') && lead.includes('This is your last try.'), `the second try says what was wrong: ${lead}`);
  check(await page.locator('details.reread').getAttribute('open') !== null, 'the instructions are open to read again');
  check(await page.getByRole('radio', { name: 'No: I answer by my own preference' }).isChecked(), 'a right answer stays chosen');
  await shot(page, '03b-comprehension-second-try');
  await audit(page, 'comprehension quiz (second try)');
  await page.getByRole('radio', { name: 'States are equal' }).check();
  await page.getByRole('button', { name: 'Check my answers' }).click();
  await stepIs(page, 'preference');
  await page.locator('#preference-text').fill('Far from a hot stove, anywhere near a cold one.');
  await page.getByRole('button', { name: 'Continue' }).click();
  for (let i = 1; i <= 3; i++) {
    await queryShown(page, i);
    await answerInBrowser(page, 'state1');
  }
  await stepIs(page, 'attention_check');
  const prompt = (await page.locator('#query-prompt').textContent()).trim();
  check(prompt.includes('choose “States are equal”'), `the check's question says what to answer: ${prompt}`);
  check((await heading(page)) === 'A question in between', `a check is not numbered as a query: ${await heading(page)}`);
  await stateDrawn(page, 1);
  await shot(page, '04c-attention-check');
  await audit(page, 'attention check');
  await answerInBrowser(page, 'equal');
  await queryShown(page, 4);
  for (let i = 4; i <= 6; i++) {
    await queryShown(page, i);
    await answerInBrowser(page, 'state2');
  }
  await stepIs(page, 'attention_check');
  await answerInBrowser(page, 'state2'); // the second check asks for State 1: failed, and the study goes on
  await queryShown(page, 7);
  const auth = { Authorization: `Bearer ${RESEARCHER}` };
  const csv = await (await fetch(`${URL_}/api/researcher/studies/checked/export/checks.csv`, { headers: auth })).text();
  for (const row of ['0,comprehension,,0,,"[1,1]","[0,1]",false', '0,comprehension,,1,,"[1,1]","[1,1]",true', '0,attention,stove,0,3,equal,equal,true', '0,attention,stove,1,6,state1,state2,false']) {
    check(csv.split('\n').includes(row), `checks.csv has ${row}:\n${csv}`);
  }
  const list = await (await fetch(`${URL_}/api/researcher/studies/checked/participants`, { headers: auth })).json();
  const first = list.participants.find((p) => p.external_id === id);
  check(first?.quality.reasons.includes('failed 1 of 2 attention checks') && first.answered[0].answered === 6,
    `one failed check is a quality reason, and the checks are not answers: ${JSON.stringify(first)}`);
  // One failed check of two does not end the study: the rest by the API, and the completed end
  // page (its generated code, the way back) in the browser.
  const code = await finishByApi(await sessionToken(page, 'checked'));
  await page.reload();
  await stepIs(page, 'done');
  await endPageIs(page, 'completed', code, `https://recruiter.example/complete?cc=${code}&pid=${id}`);
  await page.waitForURL(/^https:\/\/recruiter\.example\//, { timeout: WAIT });
  check(errors.length === 0, `the checks had errors:\n  ${errors.join('\n  ')}`);
  await context.close();

  log('checks: two failed attention checks end the study with their code');
  const careless = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(careless);
  const second = await careless.newPage();
  const other = `e2e-careless-${started}`;
  await second.goto(`${URL_}/join/checked?PROLIFIC_PID=${other}`);
  await consentAndInstructions(second);
  await stepIs(second, 'comprehension');
  await second.getByRole('radio', { name: 'States are equal' }).check();
  await second.getByRole('radio', { name: 'No: I answer by my own preference' }).check();
  await second.getByRole('button', { name: 'Check my answers' }).click();
  await stepIs(second, 'preference');
  await second.locator('#preference-text').fill('Whatever.');
  await second.getByRole('button', { name: 'Continue' }).click();
  await queryShown(second, 1);
  // The queries and the first check by the API; the second check in the browser.
  const token = await sessionToken(second, 'checked');
  const headers = { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' };
  for (let k = 0; k < 2; k++) {
    await answerRestByApi(token);
    const { step } = await (await fetch(`${URL_}/api/session/step`, { headers })).json();
    check(step.kind === 'attention_check', `check ${k + 1} comes after its answers: ${step.kind}`);
    if (k === 1) break;
    const r = await fetch(`${URL_}/api/session/steps`, { method: 'POST', headers, body: JSON.stringify({ kind: 'attention_check', answer: 'state2', at: step.at }) });
    check(r.ok, `a failed check is taken: ${r.status}`);
  }
  await second.reload();
  await stepIs(second, 'attention_check');
  await answerInBrowser(second, 'state2');
  await stepIs(second, 'done');
  await endPageIs(second, 'failed_checks', 'CFAILED', `https://recruiter.example/complete?cc=CFAILED&pid=${other}`);
  await shot(second, '10b-failed-checks');
  await audit(second, 'failed checks');
  await second.waitForURL(/^https:\/\/recruiter\.example\//, { timeout: WAIT });
  await careless.close();

  log('checks: the quiz failed on both tries screens out, with its code (on a phone)');
  const guessing = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 3, isMobile: true, hasTouch: true });
  await recruiterSite(guessing);
  const third = await guessing.newPage();
  const guesser = `e2e-guesser-${started}`;
  await third.goto(`${URL_}/join/checked?PROLIFIC_PID=${guesser}`);
  await consentAndInstructions(third);
  for (let k = 0; k < 2; k++) {
    await stepIs(third, 'comprehension');
    await third.getByRole('radio', { name: 'State 2', exact: true }).check();
    await third.getByRole('radio', { name: 'Yes', exact: true }).check();
    await third.getByRole('button', { name: 'Check my answers' }).click();
    if (k === 0) {
      await third.locator('.quiz.wrong').first().waitFor({ timeout: WAIT });
      const wide = await third.evaluate(() => document.scrollingElement.scrollWidth - window.innerWidth);
      check(wide <= 0, `the quiz fits a 390 px phone: ${wide} px too wide`);
      await shot(third, '03c-comprehension-phone');
      await audit(third, 'comprehension quiz (phone)');
    }
  }
  await stepIs(third, 'done');
  await endPageIs(third, 'screened_out', 'CSCREEN', `https://recruiter.example/complete?cc=CSCREEN&pid=${guesser}`);
  check((await third.locator('main').textContent()).includes('questions on the instructions'), 'the page says why it ended');
  await third.getByRole('button', { name: 'Stay on this page' }).click();
  await audit(third, 'screened out by the quiz');
  await guessing.close();
}

/** A participant of `timed` (`max_minutes = 1`) who reaches the first query and stays on it: the
 *  rest of the test runs while their minute passes (see `timeOutEnds`). */
async function timeOutStarts(browser) {
  log('time-out: a participant of the one-minute study reaches a query and stays');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  await recruiterSite(context);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const id = `e2e-timed-${started}`;
  await page.goto(`${URL_}/join/timed?PROLIFIC_PID=${id}`);
  await consentAndInstructions(page);
  await stepIs(page, 'preference');
  check(await page.locator('#time-left').isHidden(), 'no time line before the warning (a fifth of the minute before the end)');
  await page.locator('#preference-text').fill('Far from a hot stove.');
  await page.getByRole('button', { name: 'Continue' }).click();
  await queryShown(page, 1);
  return { context, page, id, errors };
}

/** The minute is up while the query is on show: the page says so and still takes the answer,
 *  then the study ends with the timed_out code and the way back. */
async function timeOutEnds({ context, page, id, errors }) {
  log('time-out: the minute is up on a query; its answer is taken, then the study ends');
  // The page counts down by itself; the limit is a minute from the join, long past by now.
  await page.locator('#time-left', { hasText: 'The time is up: give this answer, and the study ends.' }).waitFor({ timeout: 90_000 });
  check(await currentStep(page) === 'query', 'the query stays on show when the time runs out');
  await shot(page, '06g-query-time-up');
  await answerInBrowser(page, 'equal');
  await stepIs(page, 'done');
  await endPageIs(page, 'timed_out', 'CTIMEOUT', `https://recruiter.example/complete?cc=CTIMEOUT&pid=${id}`);
  check((await page.locator('main').textContent()).includes('The time for this study has run out'), 'the page says the time ran out');
  await page.getByRole('button', { name: 'Stay on this page' }).click();
  await audit(page, 'timed out');
  const list = await (await fetch(`${URL_}/api/researcher/studies/timed/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  const row = list.participants.find((p) => p.external_id === id);
  check(row?.outcome === 'timed_out' && row.answered[0].answered === 1, `the answer given in time is kept, the outcome timed_out: ${JSON.stringify(row)}`);
  check(errors.length === 0, `the time-out had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** The console at a crowd (`crowd`: 200 simulated participants and two pilots, walked before
 *  this script): the summary by outcome, compact rows, the filters and the search keep it usable. */
async function crowdConsole(browser) {
  log('console: 200 simulated participants');
  const auth = { Authorization: `Bearer ${RESEARCHER}` };
  const t0 = Date.now();
  const list = await (await fetch(`${URL_}/api/researcher/studies/crowd/participants`, { headers: auth })).json();
  const listMs = Date.now() - t0;
  const people = list.participants.filter((p) => !p.pilot);
  check(people.length === 200 && list.participants.length === 202, `200 participants and 2 pilots: ${people.length}, ${list.participants.length}`);
  const flagged = people.filter((p) => p.quality.flagged).length;
  const failed = list.outcomes.find((o) => o.outcome === 'failed_checks')?.participants ?? 0;
  const completed = list.outcomes.find((o) => o.outcome === 'completed')?.participants ?? 0;
  check(flagged > 0 && failed > 0 && completed > 100, `a crowd of every kind: ${flagged} flagged, ${failed} failed_checks, ${completed} completed`);
  const context = await browser.newContext({ viewport: { width: 1366, height: 900 } });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.goto(`${URL_}/researcher`);
  await page.getByLabel('Researcher token').fill(RESEARCHER);
  await page.getByRole('button', { name: 'Sign in' }).click();
  const opened = Date.now();
  await page.getByRole('button', { name: 'crowd', exact: true }).click({ timeout: WAIT });
  await page.waitForFunction(() => document.querySelectorAll('#participants tbody tr').length === 202, null, { timeout: WAIT });
  const drawnMs = Date.now() - opened;
  const summary = await page.locator('#participants-summary').textContent();
  check(summary.startsWith('200 participants') && summary.includes(`${completed} completed`) && summary.includes(`${failed} failed checks`) && summary.includes('2 pilots'),
    `the summary counts by outcome: ${summary}`);
  const rowHeight = await page.locator('#participants tbody tr').nth(10).evaluate((tr) => tr.getBoundingClientRect().height);
  check(rowHeight <= 48, `a participant is one compact row: ${rowHeight} px`);
  await page.getByLabel('Show', { exact: true }).selectOption('flagged');
  await page.waitForFunction((n) => document.querySelectorAll('#participants tbody tr').length === n, flagged, { timeout: WAIT });
  await page.getByLabel('Show', { exact: true }).selectOption('all');
  const someone = people.find((p) => p.outcome === 'failed_checks');
  await page.getByLabel('Find (external id or #)').fill(someone.external_id);
  await page.waitForFunction(() => document.querySelectorAll('#participants tbody tr').length === 1, null, { timeout: WAIT });
  await page.getByLabel('Find (external id or #)').fill('');
  await page.waitForFunction(() => document.querySelectorAll('#participants tbody tr').length === 202, null, { timeout: WAIT });
  const jobsLine = await page.locator('#jobs-summary').textContent({ timeout: WAIT });
  check(/\d+ done/.test(jobsLine), `the jobs summarised: ${jobsLine}`);
  await shot(page, '11b-console-200-participants');
  await audit(page, 'console (200 participants)');
  log(`console: 202 rows drawn ${drawnMs} ms after opening the study; the participants route took ${listMs} ms; ${flagged} flagged, ${failed} failed_checks`);
  check(errors.length === 0, `the crowd console had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

/** A phone on a study for desktops and tablets: told before consent, and nothing stored. */
/** A new participant on a study closed to new participants: told so, and nothing is stored. */
async function closedStudy(browser) {
  log('a closed study: a new participant is told, nothing is stored');
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  page.on('console', (m) => { if (/Content Security Policy/.test(m.text())) errors.push(`blocked by the CSP: ${m.text()}`); });
  const id = `e2e-closed-${started}`;
  await recruiterSite(context);
  await page.goto(`${URL_}/join/shut?PROLIFIC_PID=${id}`);
  await stepIs(page, 'study-closed');
  const text = await page.locator('main').textContent();
  check(/closed/.test(await heading(page)) && text.includes('nothing about you has been recorded'), `the closed page says so: ${text}`);
  await endPageIs(page, 'screened_out', 'CSCREEN', `https://recruiter.example/complete?cc=CSCREEN&pid=${id}`);
  await audit(page, 'closed study');
  // the page goes back to the recruiter on its own
  await page.waitForURL(/^https:\/\/recruiter\.example\//, { timeout: WAIT });
  check(page.url() === `https://recruiter.example/complete?cc=CSCREEN&pid=${id}`, `redirected with the code: ${page.url()}`);
  const list = await (await fetch(`${URL_}/api/researcher/studies/shut/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  check(Array.isArray(list.participants) && list.participants.length === 0, `nothing is stored for them: ${JSON.stringify(list).slice(0, 300)}`);
  check(errors.length === 0, `the closed page had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

async function wrongDevice(browser) {
  log('wrong device: a phone on the desktop-and-tablet study');
  const context = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 3, isMobile: true, hasTouch: true });
  await recruiterSite(context);
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  // joins through the API only (the page's own URL and the join screen's module say "join" too)
  const joins = [];
  page.on('request', (r) => { if (/^\/api\/studies\/[^/]+\/join$/.test(new URL(r.url()).pathname)) joins.push(r.url()); });
  const id = `e2e-phone-${started}`;
  await page.goto(`${URL_}/join/desk?PROLIFIC_PID=${id}`);
  await stepIs(page, 'wrong-device');
  const text = await page.locator('main').textContent();
  check(/another device/.test(await heading(page)) && text.includes('on a phone') && text.includes('a desktop or laptop computer, or a tablet'),
    `the wrong-device page says why and what to use: ${text}`);
  check(joins.length === 1, `the page asked to join once, and was refused: ${joins}`);
  await endPageIs(page, 'screened_out', 'CSCREEN', `https://recruiter.example/complete?cc=CSCREEN&pid=${id}`);
  check(await page.locator('#redirect-note').count() === 0, 'no automatic redirect from the wrong-device page: they may want the link first');
  await shot(page, '00-wrong-device-phone');
  await audit(page, 'wrong device');
  const list = await (await fetch(`${URL_}/api/researcher/studies/desk/participants`, { headers: { Authorization: `Bearer ${RESEARCHER}` } })).json();
  check(JSON.stringify(list).indexOf(id) < 0, `nothing is stored for the phone: ${JSON.stringify(list).slice(0, 300)}`);
  const turnedAway = list.screened_out?.find((c) => c.reason === 'device')?.joins;
  check(turnedAway === 1, `the console counts the phone turned away: ${JSON.stringify(list.screened_out)}`);
  check(errors.length === 0, `the wrong-device page had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
  // the same study on a tablet goes on to consent
  const tablet = await browser.newContext({ viewport: { width: 820, height: 1180 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true });
  const p2 = await tablet.newPage();
  await p2.goto(`${URL_}/join/desk?PROLIFIC_PID=${id}-tablet`);
  await stepIs(p2, 'consent');
  await tablet.close();
}

/** Walks a participant of `rewarded` through the API to its first reward query: the demo's
 *  stove round (queries, break, Likert pages, ranking). */
async function toRewardQueryByApi(token) {
  const headers = { Authorization: `Bearer ${token}`, 'Content-Type': 'application/json' };
  const post = async (path, body) => {
    const r = await fetch(`${URL_}${path}`, { method: 'POST', headers, body: JSON.stringify(body) });
    check(r.ok, `${path}: ${r.status} ${await r.text()}`);
  };
  for (let guard = 0; guard < 100; guard++) {
    const { step } = await (await fetch(`${URL_}/api/session/step?wait_ms=20000`, { headers })).json();
    if (step.kind === 'reward_query') return;
    if (step.kind === 'preference') await post('/api/session/steps', { kind: 'preference', text: 'Keep away from the hot stove.', at: step.at });
    else if (step.kind === 'query') {
      const q = await (await fetch(`${URL_}/api/session/query`, { headers })).json();
      await post('/api/session/answer', { round: q.round, index: q.index, answer: q.index % 2 ? 'state1' : 'state2', client_ms: 1500 });
    } else if (step.kind === 'likert') await post('/api/session/steps', { kind: 'likert', values: step.items.map(() => 4), at: step.at });
    else if (step.kind === 'ranking') await post('/api/session/steps', { kind: 'ranking', values: step.models.map((_, i) => i + 1), at: step.at });
    else if (step.kind !== 'break') throw new Error(`walking to the reward round: an unexpected ${step.kind} step`);
  }
  throw new Error('walking to the reward round: more than 100 steps');
}

/** Plays the behaviour on show to its end (after its frames loaded) and waits for it to count
 *  as watched. */
async function watchToTheEnd(page, label) {
  await page.getByRole('button', { name: new RegExp(`^Show ${label}`) }).click();
  const play = page.getByRole('button', { name: new RegExp(`^(Play|Play again) ${label}$`) });
  await play.waitFor({ timeout: 30_000 });
  await page.waitForFunction(() => document.querySelector('.player-loading')?.hidden !== false
    || !document.querySelector('.player-loading')?.offsetParent, null, { timeout: 60_000 }).catch(() => {});
  await play.click();
  await page.getByRole('button', { name: new RegExp(`^Show ${label} \\(watched to the end\\)`) }).waitFor({ timeout: 60_000 });
}

/** A reward round (`rewarded`: the demo's stove round, then 5 reward queries and a comparison of
 *  two behaviours in each of two contexts) in the browser, on `screen`: the reward queries with
 *  their context named, the break, then each comparison: both behaviours' frames loaded and
 *  played to the end before the answers open, paused, scrubbed and orbited (the live view of
 *  that frame), a choice and both ratings; what was stored is what the page said. */
async function rewardRound(browser, screen) {
  log(`reward round on ${screen.name}`);
  const context = await browser.newContext({
    viewport: { width: screen.width, height: screen.height }, deviceScaleFactor: screen.dpr,
    isMobile: Boolean(screen.touch), hasTouch: Boolean(screen.touch),
  });
  const page = await context.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  const id = `e2e-reward-${screen.name}-${started}`;
  await page.goto(`${URL_}/join/rewarded?PROLIFIC_PID=${id}`);
  await consentAndInstructions(page);
  await toRewardQueryByApi(await sessionToken(page, 'rewarded'));
  await page.reload();
  await stepIs(page, 'reward_query');
  const news = await page.locator('#reward-news').textContent({ timeout: WAIT });
  check(/overall/.test(news) && news.includes('distance to the stove'), `the first reward query says what is new: ${news}`);
  const where = await page.locator('#reward-context').textContent();
  check(where.startsWith('In both states:'), `a reward query names its context: ${where}`);
  await shot(page, `09b-reward-query-${screen.name}`);
  await audit(page, `reward query (${screen.name})`);
  for (let i = 0; i < 5; i++) {
    await page.waitForFunction((n) => document.body.dataset.step === 'reward_query' && document.querySelector('main h1')?.textContent.startsWith(`Overall preference ${n} of`), i + 1, { timeout: WAIT });
    await answerInBrowser(page, i % 2 ? 'state1' : 'state2');
  }
  // the break, until the rewards are learned (the page moves on by itself)
  await page.waitForFunction(() => document.body.dataset.step === 'behaviour', null, { timeout: 60_000 });
  const answersOpen = () => page.locator('#behaviour-save').isEnabled();
  check(!(await answersOpen()), 'the answers wait until both behaviours were watched');
  await watchToTheEnd(page, 'Behaviour 1');
  check(!(await answersOpen()), 'one behaviour watched is not both');
  await watchToTheEnd(page, 'Behaviour 2');
  check(await answersOpen(), 'both watched: the answers open');
  // scrub back, then orbit while paused: the live view of that frame at the new camera
  const scrub = page.locator('#behaviour-scrub');
  await scrub.fill('10');
  const picture = page.locator('.player-frame');
  const box = await picture.boundingBox();
  if (!screen.touch) {
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 80, box.y + box.height / 2, { steps: 5 });
    await page.mouse.up();
    await page.waitForFunction(() => document.querySelector('.player-frame')?.dataset.live === 'true', null, { timeout: WAIT });
  }
  await shot(page, `09c-behaviour-${screen.name}`);
  await audit(page, `behaviour comparison (${screen.name})`);
  // Behaviour 2 chosen, rated 3 and 6
  await page.locator('label[for="choice-state2"]').click();
  await page.locator('#fs-0 input[value="3"]').check({ force: true });
  await page.locator('#fs-1 input[value="6"]').check({ force: true });
  await page.locator('#behaviour-save').click();
  await page.waitForFunction(() => document.body.dataset.step === 'behaviour' && document.querySelector('#behaviour-save')?.disabled, null, { timeout: WAIT });
  // the second context: watched, equal, rated 4 and 4
  await watchToTheEnd(page, 'Behaviour 1');
  await watchToTheEnd(page, 'Behaviour 2');
  await page.locator('label[for="choice-equal"]').click();
  await page.locator('#fs-0 input[value="4"]').check({ force: true });
  await page.locator('#fs-1 input[value="4"]').check({ force: true });
  await page.locator('#behaviour-save').click();
  await stepIs(page, 'done');
  // what was stored is what the page said, by reward (the console's route)
  const auth = { Authorization: `Bearer ${RESEARCHER}` };
  const list = await (await fetch(`${URL_}/api/researcher/studies/rewarded/participants`, { headers: auth })).json();
  const me = list.participants.find((p) => p.external_id === id);
  check(me, `the reward participant is listed: ${id}`);
  const rewards = await (await fetch(`${URL_}/api/researcher/studies/rewarded/participants/${me.number}/rewards`, { headers: auth })).json();
  const [first, second] = rewards.rounds[0].contexts.map((c) => c.choice);
  check(first && second, `both comparisons stored: ${JSON.stringify(rewards.rounds[0].contexts)}`);
  const second_shown = first.shown_first === 'calibrated' ? 'comparison' : 'calibrated';
  check(first.preferred === second_shown, `Behaviour 2 is the reward shown second: ${JSON.stringify(first)}`);
  const [r1, r2] = first.shown_first === 'calibrated' ? [first.calibrated_rating, first.comparison_rating] : [first.comparison_rating, first.calibrated_rating];
  check(r1 === 3 && r2 === 6, `the ratings by position: ${JSON.stringify(first)}`);
  check(second.preferred === 'equal' && second.calibrated_rating === 4, `the second comparison: ${JSON.stringify(second)}`);
  // and what they did on it: both behaviours played to their end, the scrub (and, on the laptop, the orbit)
  const rows = (await (await fetch(`${URL_}/api/researcher/studies/rewarded/export/comparisons.jsonl`, { headers: auth })).text())
    .trim().split('\n').map((l) => JSON.parse(l)).filter((c) => c.participant === me.number);
  const firstLog = rows.find((c) => c.context === 0);
  const did = (kind, which) => firstLog.events.some((e) => e.kind === kind && (which === undefined || e.which === which));
  check(rows.length === 2 && firstLog.client_ms > 0 && did('end', 1) && did('end', 2) && did('seek') && (screen.touch || did('orbit')),
    `the comparison's log is stored with it: ${JSON.stringify(firstLog)}`);
  check(errors.length === 0, `the reward round had errors:\n  ${errors.join('\n  ')}`);
  await context.close();
}

const browser = await chromium.launch({
  executablePath: CHROMIUM,
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
}).catch((e) => fail(`could not start ${CHROMIUM}: ${e.message}`));
try {
  const timed = await timeOutStarts(browser);
  const notes = {};
  const code = await participant(browser, notes);
  log(`participant finished with code ${code}`);
  await questionnaires(browser);
  await startDeadEnds(browser);
  await wrongDevice(browser);
  await closedStudy(browser);
  await declinedConsent(browser);
  await withdrawal(browser);
  await pilotSession(browser);
  await labComputer(browser);
  await checks(browser);
  await crowdConsole(browser);
  await rewardRound(browser, SCREENS[0]);
  await rewardRound(browser, SCREENS.find((s) => s.name.startsWith('phone-portrait')));
  await timeOutEnds(timed);
  await researcher(browser, notes);
  for (const screen of SCREENS) await screenWalk(browser, screen);
  if (SHOTS) writeFileSync(join(SHOTS, 'screens.json'), `${JSON.stringify(screenFrames, null, 2)}\n`);
  log(`screens: ${SCREENS.length} walked to the first answer and a model inspection`);
  check(violations.length === 0, `${violations.length} serious or critical accessibility violation(s) (axe-core, WCAG 2 A and AA) on the ${audited.length} screens audited:\n  ${violations.join('\n  ')}`);
  log(`accessibility: ${audited.length} screens audited, no serious or critical violations`);
  log('all checks passed');
} catch (e) {
  await browser.close();
  fail(e.message);
}
await browser.close();
