// @ts-check
// The break while the round's models train: how many are ready, live from the session's event
// stream (or by long-polling where a proxy buffers it), moving on by itself once they all are.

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
  /** @param {StepView} s */
  const onStep = (s) => {
    if (stop.signal.aborted) return;
    if (s.kind === 'break') update(s);
    else render(s);
  };
  const reread = async () => {
    /** @type {CurrentStep} */
    const v = await api('GET', '/api/session/step', undefined, stop.signal);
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
          await readEvents('/api/session/events', sessionToken(), (name, data) => {
            events++;
            if (name === 'step') onStep(/** @type {CurrentStep} */ (JSON.parse(data)).step);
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
        /** @type {CurrentStep} */
        const v = await api('GET', '/api/session/step?wait_ms=20000', undefined, stop.signal);
        onStep(v.step);
      }
    } catch (e) {
      if (stop.signal.aborted) return;
      guard(() => { throw e; });
    }
    return undefined;
  })();
}
