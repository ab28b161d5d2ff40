// Unit tests of the browser helpers that need no browser: `node --test web/tests/` (scripts/test
// runs them before the Rust tests).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { FrameStore, frameSize } from '../viewer.js';
import { ApiError, backoff, sleep } from '../api.js';
import { announcer, messageOf, storage } from '../page.js';
import { deviceClass } from '../device.js';
import { ranksOf, unanswered } from '../answers.js';
import { exampleSketch } from '../example.js';

const CPU = { max_width: 3840, max_height: 3840, max_pixels: 1920 * 1080, pixel_budget: 1_300_000 };
const GPU = { max_width: 3840, max_height: 3840, max_pixels: 3840 * 2160, pixel_budget: 3840 * 2160 };

test('a view within the budget is asked for in device pixels', () => {
  assert.deepEqual(frameSize(916, 468, 1, CPU), [916, 468]);
  assert.deepEqual(frameSize(600, 400, 2, CPU), [1200, 800]);
});

test('a view beyond the budget is scaled down keeping its aspect, never above it', () => {
  for (const [w, h, dpr] of [[950, 600, 2], [400, 420, 3], [786, 788, 2], [2100, 1100, 1.5]]) {
    const [fw, fh] = frameSize(w, h, dpr, CPU);
    assert.ok(fw * fh <= CPU.pixel_budget, `${w}x${h}@${dpr}: ${fw}x${fh} within the budget`);
    assert.ok(fw * fh > CPU.pixel_budget * 0.99, `${w}x${h}@${dpr}: ${fw}x${fh} uses the budget`);
    assert.ok(Math.abs(fw / fh - w / h) < 0.01, `${w}x${h}@${dpr}: aspect kept (${fw}x${fh})`);
  }
  // a GPU's budget takes a 2x MacBook view at full resolution
  assert.deepEqual(frameSize(950, 600, 2, GPU), [1900, 1200]);
});

test('the largest side and the smallest frame hold', () => {
  const narrow = { ...GPU, max_width: 2048, max_height: 2048 };
  assert.deepEqual(frameSize(4096, 1024, 1, narrow), [2048, 512]);
  assert.deepEqual(frameSize(0, 0, 1, CPU), [16, 16], 'a view not laid out yet still asks for a frame the server draws');
  assert.deepEqual(frameSize(300, 200, 0, CPU), [300, 200], 'a missing density counts as 1');
});

test('a view keeps the frames it showed by what was asked for, the least recently used out first', () => {
  const store = new FrameStore(3);
  const s1 = { kind: 'state', which: 1 }, s2 = { kind: 'state', which: 2 };
  const cam = { yaw: 0, pitch: 25, distance: 2.5 };
  const frame = (n) => ({ blob: new Blob([String(n)]), meta: { type: 'frame', seq: n, format: 'jpeg', width: 8, height: 8, camera: cam, render_ms: 1 } });
  const k1 = FrameStore.key(s1, cam, 320, 180);
  store.put(k1, frame(1));
  assert.equal(store.get(k1)?.meta.seq, 1, 'the same view again: the frame it has');
  for (const other of [
    FrameStore.key(s2, cam, 320, 180),
    FrameStore.key(s1, { ...cam, yaw: 0.5 }, 320, 180),
    FrameStore.key(s1, { preset: 'front' }, 320, 180),
    FrameStore.key(s1, cam, 321, 180),
    FrameStore.key(s1, cam, 320, 181),
  ]) {
    assert.notEqual(other, k1, 'a view that differs in what it shows, its camera or size is another frame');
    assert.equal(store.get(other), undefined);
  }
  // a camera's extra fields (none are sent) do not change the key
  assert.equal(FrameStore.key(s1, /** @type {any} */ ({ ...cam, fov: 40 }), 320, 180), k1);
  // bounded: the least recently used goes
  const k2 = FrameStore.key(s2, cam, 320, 180), k3 = FrameStore.key(s1, { preset: 'top' }, 320, 180), k4 = FrameStore.key(s2, { preset: 'top' }, 320, 180);
  store.put(k2, frame(2));
  store.put(k3, frame(3));
  store.get(k1); // k1 now the most recent; k2 the least
  store.put(k4, frame(4));
  assert.equal(store.size, 3);
  assert.equal(store.get(k2), undefined, 'the least recently used went');
  assert.ok(store.get(k1) && store.get(k3) && store.get(k4));
  store.clear();
  assert.equal(store.size, 0, 'a new query forgets them all');
});

test('retries back off from half a second, doubling to eight', () => {
  assert.deepEqual([0, 1, 2, 3, 4, 5, 9].map(backoff), [500, 1000, 2000, 4000, 8000, 8000, 8000]);
});

test('a wait ends early when it is aborted', async () => {
  const started = Date.now();
  await sleep(20);
  assert.ok(Date.now() - started >= 15, 'sleep waits');
  const stop = new AbortController();
  setTimeout(() => stop.abort(), 10);
  const aborted = Date.now();
  await sleep(60_000, stop.signal);
  assert.ok(Date.now() - aborted < 5000, 'an abort ends the wait');
});

test('a pointer that is not a finger makes a desktop; a touch screen is a phone under 600 CSS px', () => {
  assert.equal(deviceClass({ coarsePointer: false, width: 1366, height: 768 }), 'desktop');
  assert.equal(deviceClass({ coarsePointer: false, width: 390, height: 844 }), 'desktop', 'a mouse makes a desktop, whatever the size');
  assert.equal(deviceClass({ coarsePointer: true, width: 390, height: 844 }), 'phone');
  assert.equal(deviceClass({ coarsePointer: true, width: 844, height: 390 }), 'phone', 'the shorter side decides, in landscape too');
  assert.equal(deviceClass({ coarsePointer: true, width: 820, height: 1180 }), 'tablet');
  assert.equal(deviceClass({ coarsePointer: true, width: 599, height: 900 }), 'phone');
  assert.equal(deviceClass({ coarsePointer: true, width: 600, height: 900 }), 'tablet');
});

test('the unanswered items of a page are the ones without a value', () => {
  assert.deepEqual(unanswered([4, NaN, 2, NaN]), [1, 3]);
  assert.deepEqual(unanswered([1, 7, 0]), []);
  assert.deepEqual(unanswered([]), []);
});

test('a ranking is stored as the rank of each model, in model order', () => {
  assert.deepEqual(ranksOf([0, 1, 2]), [1, 2, 3]);
  // the rows show Relationship 3, 1, 2: Relationship 1 is ranked 2nd, 2 is 3rd, 3 is 1st
  assert.deepEqual(ranksOf([2, 0, 1]), [2, 3, 1]);
  assert.deepEqual(ranksOf([1, 0]), [2, 1]);
});

const DEMO_EXAMPLE = { environment: 'utensil', feature: 'stove', text: 'The stove is very hot. In State 1 the utensil is just above it; in State 2 it is far away. State 2 respects the stove distance better.' };

test("the worked example's sketch says what its text says", () => {
  const sketch = exampleSketch(DEMO_EXAMPLE);
  assert.ok(sketch, 'the demo study has a sketch');
  assert.match(sketch(1), /aria-label="State 1: the utensil is right above the hot stove"/);
  assert.match(sketch(2), /aria-label="State 2: the utensil is far from the hot stove"/);
  assert.match(sketch(1), /fill="#c62828"/, 'a hot stove is drawn red');
  const off = exampleSketch({ ...DEMO_EXAMPLE, text: 'The stove is off. In State 1 the utensil is near it; in State 2 it is far away.' });
  assert.ok(off);
  assert.match(off(1), /right above the stove"/);
  assert.doesNotMatch(off(1), /#c62828/);
  const person = exampleSketch({ environment: 'cup', feature: 'human', text: 'In State 1 the cup is close to the person; in State 2 it is away from them.' });
  assert.match(person?.(2) ?? '', /far from the person/);
});

test('no sketch is drawn that could contradict the example', () => {
  assert.equal(exampleSketch({ ...DEMO_EXAMPLE, text: 'In State 1 the utensil is far away; in State 2 it is just above the stove.' }), null);
  assert.equal(exampleSketch({ ...DEMO_EXAMPLE, text: 'State 2 respects the stove distance better.' }), null);
  assert.equal(exampleSketch({ ...DEMO_EXAMPLE, environment: 'broom' }), null, 'an environment without a drawing');
  assert.equal(exampleSketch({ ...DEMO_EXAMPLE, feature: 'window' }), null, 'a feature without a drawing');
});

test('blocked web storage keeps what is set in memory for the page', () => {
  // node has no window: every access fails, as when a browser blocks storage
  const blocked = storage('localStorage');
  assert.equal(blocked.get('k'), null);
  blocked.set('k', 'v');
  assert.equal(blocked.get('k'), 'v');
  blocked.remove('k');
  assert.equal(blocked.get('k'), null);
});

test('web storage that works is written through and read back from the browser', () => {
  const area = new Map([['kept', 'from an earlier visit']]);
  globalThis.window = { sessionStorage: { getItem: (k) => area.get(k) ?? null, setItem: (k, v) => area.set(k, v), removeItem: (k) => area.delete(k) } };
  try {
    const tab = storage('sessionStorage');
    assert.equal(tab.get('kept'), 'from an earlier visit', 'what the browser kept is read');
    tab.set('draft', 'text');
    assert.equal(area.get('draft'), 'text', 'what is set reaches the browser');
    tab.remove('kept');
    assert.equal(area.has('kept'), false);
    assert.equal(tab.get('kept'), null);
  } finally {
    delete globalThis.window;
  }
});

test('an error is said by its message, or as itself', () => {
  assert.equal(messageOf(new Error('the server is down')), 'the server is down');
  assert.equal(messageOf(new ApiError(409, 'not the current step', null)), 'not the current step');
  assert.equal(messageOf('plain words'), 'plain words');
  assert.equal(messageOf({ message: 'an object' }), 'an object');
  assert.equal(messageOf(null), 'null');
});

test('an announcement clears the live region first, so a repeated message is heard again', async () => {
  const region = { textContent: 'Answer saved.' };
  const say = announcer(region);
  say('Answer saved.');
  assert.equal(region.textContent, '');
  await sleep(60);
  assert.equal(region.textContent, 'Answer saved.');
});

test("the console's render rates are the difference between two polls of one server process", async () => {
  const { loadRates } = await import('../console/server.js');
  const poll = (ms, drawn, busy, hits, misses) => ({
    uptime_ms: ms, render_streams: 1, max_render_streams: 1000, overload_backlog: 6,
    render: { rendering: true, backlog: 0, ahead_waiting: 0, drawn, drawn_ahead: 0, ahead_dropped: 0, busy_ms: busy },
    frame_cache: { frames: 0, bytes: 0, capacity_bytes: 1, hits, misses, evictions: 0, held_ahead: 0, ahead_used: 0 },
  });
  const r = loadRates(poll(14_000, 150, 3000, 300, 150), poll(10_000, 50, 1000, 100, 50));
  assert.equal(r.seconds, 4);
  assert.equal(r.drawn_per_s, 25);
  assert.equal(r.busy, 0.5, 'two of the four seconds drawing');
  assert.equal(r.served_per_s, 75);
  assert.ok(Math.abs(r.hit_rate - 2 / 3) < 1e-12);
  assert.equal(loadRates(poll(10_500, 60, 1000, 100, 50), poll(10_000, 50, 1000, 100, 50)), null, 'under a second apart: no rate');
  assert.equal(loadRates(poll(4_000, 5, 100, 1, 1), poll(10_000, 50, 1000, 100, 50)), null, 'a restarted server: counters start again');
  assert.equal(loadRates(poll(4_000, 5, 100, 1, 1), null), null, 'the first poll');
});

test("the console's warm start shows short versions, how far each model moved, and none", async () => {
  const { warmStartRows, NO_WARM_START } = await import('../console/warm-start.js');
  const { fmtTime } = await import('../format.js');
  const a = 'ab12cd34ef56'.padEnd(64, '0'), b = '0123456789abcdef'.padEnd(64, 'f');
  const rows = warmStartRows({
    study: 'warm',
    priors: [
      { version: a, round: 'stove', kind: 'pretrained', participants: ['1', '2'], answers: 20, created_ms: 1798069584260 },
      { version: b, round: 'cup', kind: 'meta', participants: [], answers: 0, created_ms: 1798069000000 },
    ],
    models: [
      { participant: 3, round: 'stove', n_answers: 5, prior: a, moved: 0.2002 },
      { participant: 3, round: 'stove', n_answers: 10, prior: a, moved: 0 },
      { participant: 4, round: 'cup', n_answers: 5, prior: b, moved: null },
    ],
  });
  assert.deepEqual(rows.priors[0], {
    round: 'stove', kind: 'pretrained', version: 'ab12cd34ef56', full_version: a,
    pooled: 2, participants: '1, 2', answers: 20, created: fmtTime(1798069584260),
  });
  assert.equal(rows.priors[1].version, '0123456789ab', 'the first 12 hex digits');
  assert.deepEqual([rows.priors[1].pooled, rows.priors[1].participants], [0, '']);
  assert.deepEqual(rows.priors.map((p) => p.round), ['stove', 'cup'], "the server's order, newest first");
  assert.deepEqual(rows.models[0], { participant: 3, round: 'stove', answers: 5, prior: 'ab12cd34ef56', full_prior: a, moved: '0.200' });
  assert.equal(rows.models[1].moved, '0.000', 'the prior itself');
  assert.equal(rows.models[2].moved, 'prior erased');
  assert.equal(rows.models[2].prior, '0123456789ab');
  // the document makes `moved` optional as well as nullable: left out, it says the same
  assert.equal(warmStartRows({ study: 'warm', priors: [], models: [{ participant: 4, round: 'cup', n_answers: 5, prior: b }] }).models[0].moved, 'prior erased');
  assert.deepEqual(warmStartRows({ study: 'demo', priors: [], models: [] }), { priors: [], models: [] });
  assert.equal(NO_WARM_START, 'No round of this study starts from the crowd yet.');
});

test('a playing behaviour moves on a frame every 1/fps seconds and stops on its last frame, or loops', async () => {
  const { frameAt } = await import('../player.js');
  const how = { fps: 12, frames: 36 };
  assert.equal(frameAt(0, how), 0);
  assert.equal(frameAt(83, how), 0, 'just before the second frame');
  assert.equal(frameAt(1000 / 12, how), 1, "a frame's exact start is that frame, not the last");
  assert.equal(frameAt(1000, how), 12);
  assert.equal(frameAt(2999, how), 35);
  assert.equal(frameAt(60_000, how), 35, 'it stays on the last frame');
  assert.equal(frameAt(-5, how), 0, 'a clock that went back shows the first frame');
  assert.equal(frameAt(500, { ...how, from: 30 }), 35, 'from a paused frame: on from there, to the end');
  assert.equal(frameAt(250, { ...how, from: 10 }), 13);
  assert.equal(frameAt(3000, { ...how, loop: true }), 0, 'looping: the first frame again after the last');
  assert.equal(frameAt(3500, { ...how, loop: true }), 6);
  assert.equal(frameAt(1000, { ...how, from: 30, loop: true }), 6);
  assert.equal(frameAt(1000, { fps: 12, frames: 0 }), 0);
});

test('the frames are loaded one at a time, the behaviour on show first, then the others in order', async () => {
  const { nextToLoad, loadingText, frameText } = await import('../player.js');
  // the requests a loader makes: what nextToLoad says, one after the other
  const order = (frames, shownAt) => {
    const loaded = [Array(frames).fill(false), Array(frames).fill(false)];
    const asked = [];
    for (let n = 0, next; (next = nextToLoad(loaded, shownAt(n))); n++) {
      asked.push(next.join(':'));
      loaded[next[0]][next[1]] = true;
    }
    return asked;
  };
  assert.deepEqual(order(3, () => 0), ['0:0', '0:1', '0:2', '1:0', '1:1', '1:2']);
  assert.deepEqual(order(3, () => 1), ['1:0', '1:1', '1:2', '0:0', '0:1', '0:2'], 'Behaviour 2 on show: its frames first');
  // the participant shows Behaviour 2 after two frames of Behaviour 1 loaded: it goes next
  assert.deepEqual(order(3, (n) => (n < 2 ? 0 : 1)), ['0:0', '0:1', '1:0', '1:1', '1:2', '0:2']);
  assert.equal(nextToLoad([[true], [true]], 0), null, 'all loaded: nothing more to ask');
  assert.deepEqual(nextToLoad([[true, false], [false]], 5), [0, 1], 'a behaviour that is not there counts as none');
  assert.equal(loadingText(12, 72), 'Loading the robot\'s motion… 12 of 72 frames');
  assert.equal(loadingText(72, 72), 'The robot\'s motion is loaded.');
  assert.equal(frameText(0, 36, 12), 'Frame 1 of 36 · 0.0 of 3.0 s');
  assert.equal(frameText(35, 36, 12), 'Frame 36 of 36 · 2.9 of 3.0 s');
});

test("a behaviour comparison is completed with the behaviour chosen and each one's rating, in the order shown", async () => {
  const { behaviourCompletion } = await import('../answers.js');
  assert.deepEqual(behaviourCompletion('state1', [6, 3]), { kind: 'behaviour', answer: 'state1', values: [6, 3] });
  assert.deepEqual(behaviourCompletion('equal', [4, 4]), { kind: 'behaviour', answer: 'equal', values: [4, 4] });
  assert.deepEqual(behaviourCompletion('state2', [2, 7, 5]), { kind: 'behaviour', answer: 'state2', values: [2, 7] }, 'two ratings, never more');
  const events = [{ kind: 'play', which: 1, frame: 0, t_ms: 900 }];
  assert.deepEqual(behaviourCompletion('state1', [5, 2], { clientMs: 12345.6, events }),
    { kind: 'behaviour', answer: 'state1', values: [5, 2], client_ms: 12346, events }, 'with the time it took and the log');
});

test("the console shows a reward round's weights, behaviours and the participant's choices", async () => {
  const { rewardRows, rewardsSettled, comparisonLabel, readsText, choiceCells } = await import('../console/rewards.js');
  const context = (heat, choice) => ({
    context_values: [{ element: 'heat', value: heat }, { element: 'sharpness', value: 1 }],
    calibrated: { chosen: 12, learned_return: 0.8412, of: 100 }, comparison: { chosen: 40, learned_return: 0.5, of: 100 }, choice,
  });
  const round = {
    round: 'overall', environment: 'utensil', features: ['stove', 'human', 'point'], answered: 10, queries: 10, job: 'done', error: null,
    calibrated: { weights: [0.5, -0.25, 0.125], reads: [{ feature: 'stove', round: 'stove', n_answers: 25 }, { feature: 'human', round: 'human', n_answers: null }], pairs: 9 },
    comparison: { weights: [0.3, 0.3, 0.4], reads: [], pairs: 9 },
    comparison_kind: 'base',
    contexts: [
      context(0, { shown_first: 'comparison', preferred: 'calibrated', calibrated_rating: 6, comparison_rating: 3 }),
      context(1, null),
    ],
    frames: 36, frames_per_second: 12,
  };
  const rows = rewardRows(round);
  assert.equal(rows.status, '10 of 10 reward queries answered · job done');
  assert.deepEqual(rows.weights[0], { feature: 'distance to the stove', calibrated: '0.500', comparison: '0.300' });
  assert.equal(rows.weights[1].calibrated, '-0.250');
  assert.equal(rows.contexts[0].words, 'The stove is off; the utensil is very sharp.');
  assert.equal(rows.contexts[0].calibrated, '12 of 100 (return 0.84)');
  assert.deepEqual([rows.contexts[0].shownFirst, rows.contexts[0].preferred, rows.contexts[0].calibratedRating, rows.contexts[0].comparisonRating],
    ['comparison', 'calibrated (Behaviour 2)', '6', '3'], 'the calibrated reward was shown second: the participant preferred Behaviour 2');
  assert.equal(rows.contexts[1].preferred, '—', 'not compared yet');
  assert.equal(rows.contexts[1].learned, true);
  assert.equal(choiceCells({ shown_first: 'calibrated', preferred: 'equal', calibrated_rating: 4, comparison_rating: 4 }).preferred, 'equal');
  assert.equal(readsText(round.calibrated), 'distance to the stove: stove after 25 answers; distance to the person: base feature (no model)');
  // the document makes `n_answers` optional as well as nullable: left out, it says the same
  assert.equal(readsText({ weights: [1], reads: [{ feature: 'human', round: 'human' }], pairs: 1 }), 'distance to the person: base feature (no model)');
  assert.equal(comparisonLabel('base'), 'Comparison (base features)');
  assert.equal(comparisonLabel('models_after_5'), 'Comparison (models after 5 answers)');
  const before = rewardRows({ ...round, job: null, answered: 3, calibrated: null, comparison: null, contexts: [{ ...context(0, null), calibrated: null, comparison: null }] });
  assert.equal(before.status, '3 of 10 reward queries answered · no job yet');
  assert.deepEqual([before.weights[0].calibrated, before.contexts[0].calibrated, before.contexts[0].learned], ['—', '—', false]);
  assert.equal(rewardsSettled({ study: 's', participant: 1, rounds: [round] }), false, 'a comparison is still to come: read again');
  assert.equal(rewardsSettled({ study: 's', participant: 1, rounds: [{ ...round, contexts: [round.contexts[0]] }] }), true);
  assert.equal(rewardsSettled({ study: 's', participant: 1, rounds: [] }), true, 'a study without reward rounds: read once');
});
