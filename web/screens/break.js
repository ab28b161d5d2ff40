// @ts-check
// The break while the round's models train: how many are ready, live from the session's event
// stream (or by long-polling where a proxy buffers it), moving on by itself once they all are.
// The reward round's break (screens/reward.js) follows the step the same way.

import { ApiError, backoff, readEvents, sleep } from '../api.js';
import { h } from '../page.js';
import { api, guard, render, screen, sessionLost, sessionToken, whenLeaving } from '../participant.js';
/** @import { BreakStep, CurrentStep, StepView } from '../types.js' */

/** After this long on the break, the participant is told that something is holding it up. */
const BREAK_PATIENCE_MS = 5 * 60_000;

/** @param {BreakStep} step */
export function breakScreen(step) {
  const count = h('p', { class: 'big-count', 'aria-live': 'polite' });
  const bar = h('progress', { max: step.models_total, value: step.models_ready, 'aria-label': 'Models ready' });
  const slow = h('p', { class: 'notice', role: 'alert', hidden: true });
  /** @param {BreakStep} s */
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
  whenLeaving(() => { stop.abort(); clearTimeout(patience); });
  followSteps((s) => {
    if (s.kind === 'break') update(s);
    else render(s);
  }, stop.signal);
}

/**
 * Follows the session's step while a break lasts: `onStep` hears every step the server says,
 * live from the session's event stream or, where a proxy buffers it, by long-polling, until
 * `signal` aborts (the page leaves the break). The feature round's break and the reward round's
 * (screens/reward.js) wait on it.
 * @param {(step: StepView) => void} onStep
 * @param {AbortSignal} signal
 */
export function followSteps(onStep, signal) {
  /** @param {StepView} s */
  const hear = (s) => { if (!signal.aborted) onStep(s); };
  const reread = async () => {
    /** @type {CurrentStep} */
    const v = await api('GET', '/api/session/step', undefined, signal);
    hear(v.step);
  };
  (async () => {
    // The event stream first. The server ends it after an error event and after the finish
    // page, so a clean end means: re-read the step, and only while still on the break listen
    // again, after a pause that grows. If the stream cannot be had at all (a proxy that
    // buffers), long-poll.
    try {
      for (let attempt = 0, failures = 0; !signal.aborted;) {
        const opened = performance.now();
        let events = 0;
        try {
          await readEvents('/api/session/events', sessionToken(), (name, data) => {
            events++;
            if (name === 'step') hear(/** @type {CurrentStep} */ (JSON.parse(data)).step);
          }, signal);
          if (signal.aborted) return;
          await reread();
        } catch (e) {
          if (signal.aborted) return;
          if (e instanceof ApiError && e.status === 401) return sessionLost();
          if (!events && ++failures >= 2) break;
        }
        if (signal.aborted) return;
        if (events && performance.now() - opened > 30_000) attempt = 0; // it worked for a while
        await sleep(backoff(attempt++), signal);
      }
      while (!signal.aborted) {
        const asked = performance.now();
        /** @type {CurrentStep} */
        const v = await api('GET', '/api/session/step?wait_ms=20000', undefined, signal);
        hear(v.step);
        // A step the server does not wait on (it long-polls the feature round's break only)
        // answers at once: ask again after a pause, not in a tight loop.
        if (!signal.aborted && performance.now() - asked < 1000) await sleep(3000, signal);
      }
    } catch (e) {
      if (signal.aborted) return;
      guard(() => { throw e; });
    }
    return undefined;
  })();
}
