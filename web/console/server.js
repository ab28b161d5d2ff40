// @ts-check
// The server panel: how busy the render thread is and how much the frame cache saves, so that a
// researcher watching a launch sees the load before participants feel it. The server sends
// counters since it started; rates are the difference between two polls.

import { h } from '../page.js';
/** @import { ServerLoad } from '../types.js' */

/** @type {ServerLoad | null} */
let previous = null;

/** @param {number} n */
const pct = (n) => `${Math.round(100 * n)}%`;
/** @param {number} bytes */
const mb = (bytes) => `${(bytes / (1 << 20)).toFixed(bytes < 10 << 20 ? 1 : 0)} MB`;

/**
 * The rates between two polls of the same server process at least a second apart (none for the
 * first poll, or after a restart, whose counters start again).
 * @param {ServerLoad} now @param {ServerLoad | null} before
 */
export function loadRates(now, before) {
  const dt = before ? (now.uptime_ms - before.uptime_ms) / 1000 : 0;
  if (!before || dt < 1 || now.render.drawn < before.render.drawn) return null;
  const hits = now.frame_cache.hits - before.frame_cache.hits;
  const misses = now.frame_cache.misses - before.frame_cache.misses;
  return {
    seconds: dt,
    drawn_per_s: (now.render.drawn - before.render.drawn) / dt,
    ahead_per_s: (now.render.drawn_ahead - before.render.drawn_ahead) / dt,
    served_per_s: (hits + misses) / dt,
    busy: Math.min(1, (now.render.busy_ms - before.render.busy_ms) / (dt * 1000)),
    hit_rate: hits + misses > 0 ? hits / (hits + misses) : null,
  };
}

/** The panel's content for a poll. @param {ServerLoad} s */
export function serverLoad(s) {
  const rates = loadRates(s, previous);
  // Polls in quick succession (a study opened just after a refresh) keep the older base, so
  // that the rates are over seconds rather than noise.
  const restarted = previous !== null && s.uptime_ms < previous.uptime_ms;
  if (rates || previous === null || restarted) previous = s;
  /** @param {number} t */
  const secs = (t) => `${t < 10 ? t.toFixed(1) : Math.round(t)} s`;
  if (!s.render.rendering) return h('p', { class: 'hint' }, 'This server draws no pictures (no graphics adapter): participants answer without the 3-D view.');
  const c = s.frame_cache;
  const lookups = c.hits + c.misses;
  const over = s.overload_backlog > 0 && s.render.backlog >= s.overload_backlog;
  /** @type {[string, string][]} */
  const rows = [
    ['Render streams open', `${s.render_streams} of at most ${s.max_render_streams}`],
    ['Views waiting to be drawn', `${s.render.backlog}${over ? ' (overloaded: live views are drawn smaller)' : s.overload_backlog > 0 ? ` (drawn smaller from ${s.overload_backlog})` : ''}`],
    ['Render thread busy', rates ? `${pct(rates.busy)} over the last ${secs(rates.seconds)}` : 'after the next refresh'],
    ['Frames served a second', rates ? `${rates.served_per_s.toFixed(1)}, ${rates.drawn_per_s.toFixed(1)} of them drawn` : 'after the next refresh'],
    ['Frames drawn ahead', `${s.render.drawn_ahead} (${c.ahead_used} of them asked for; ${s.render.ahead_waiting} waiting${s.render.ahead_dropped ? `, ${s.render.ahead_dropped} dropped unused` : ''})`],
    ['Frame cache', `${c.frames} frames, ${mb(c.bytes)} of ${mb(c.capacity_bytes)}; ${c.evictions} evicted`],
    ['Cache hit rate', `${lookups ? pct(c.hits / lookups) : '—'} since the server started${rates && rates.hit_rate !== null ? `, ${pct(rates.hit_rate)} over the last ${secs(rates.seconds)}` : ''}`],
  ];
  return h('dl', { class: 'server-load', id: 'server-load' }, ...rows.flatMap(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]));
}
