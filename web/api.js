// @ts-check
// HTTP helpers shared by the participant app and the researcher console: JSON requests with a
// bearer token, retried with backoff while the connection is down, and a Server-Sent Events reader
// built on fetch() (EventSource cannot send an Authorization header).

/** @import { ErrorBody } from './types.js' */

/** A refusal from the server (4xx/5xx with its JSON message). */
export class ApiError extends Error {
  /**
   * @param {number} status
   * @param {string} message
   * @param {ErrorBody | null} [body] the refusal's JSON, when it was JSON
   * @param {number} [retryAfter] seconds the server asked to wait (`Retry-After`), if it did
   */
  constructor(status, message, body, retryAfter) {
    super(message);
    this.status = status;
    this.body = body;
    this.retryAfter = retryAfter;
  }
}

/**
 * Waits `ms`, or less when `signal` aborts (it resolves then too, so a loop can check why).
 * @param {number} ms
 * @param {AbortSignal} [signal]
 * @returns {Promise<void>}
 */
export const sleep = (ms, signal) =>
  new Promise((resolve) => {
    const t = setTimeout(resolve, ms);
    signal?.addEventListener('abort', () => { clearTimeout(t); resolve(); }, { once: true });
  });

/**
 * Delay before retry `attempt` (0-based): 0.5 s doubling to at most 8 s.
 * @param {number} attempt
 */
export const backoff = (attempt) => Math.min(8000, 500 * 2 ** attempt);

/**
 * Sends one request and returns the parsed JSON (or the raw Response when `raw`). Network failures
 * and 502/503/504 are retried with backoff (`onRetry(attempt, delayMs, error)` is told, so the page
 * can say so); anything else the server refuses throws an ApiError carrying its message.
 * Retrying a POST is safe here: the server stores each answer once and refuses a step completion
 * that is no longer current with a 409, after which callers re-read the step.
 * @param {string} method
 * @param {string} path
 * @param {{ token?: string | null, body?: unknown, raw?: boolean, retries?: number, signal?: AbortSignal,
 *   onRetry?: (attempt: number, delayMs: number, error: unknown) => void, onRecovered?: () => void }} [options]
 * @returns {Promise<any>} the reply's JSON (its type is the caller's to name), null for a 204, or the Response when `raw`
 */
export async function request(method, path, { token, body, raw = false, retries = Infinity, onRetry, onRecovered, signal } = {}) {
  /** @type {Record<string, string>} */
  const headers = {};
  if (token) headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  for (let attempt = 0; ; attempt++) {
    let res;
    try {
      res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body), signal });
    } catch (e) {
      if (signal?.aborted || attempt >= retries) throw e;
      const delay = backoff(attempt);
      onRetry?.(attempt, delay, e);
      await sleep(delay, signal);
      continue;
    }
    if ([502, 503, 504].includes(res.status) && attempt < retries) {
      const delay = backoff(attempt);
      onRetry?.(attempt, delay, new Error(`server answered ${res.status}`));
      await sleep(delay, signal);
      continue;
    }
    if (attempt > 0) onRecovered?.();
    if (!res.ok) {
      /** @type {ErrorBody | null} */
      let payload = null;
      const text = await res.text();
      try { payload = JSON.parse(text); } catch { /* not JSON: use the text */ }
      const retryAfter = Number(res.headers.get('Retry-After')) || undefined;
      throw new ApiError(res.status, payload?.message ?? (text || `HTTP ${res.status}`), payload, retryAfter);
    }
    if (raw) return res;
    return res.status === 204 ? null : res.json();
  }
}

/**
 * Reads a Server-Sent Events stream with fetch() so the bearer token can be sent; calls
 * `onEvent(name, data)` for each event until the stream ends (resolves) or fails (rejects).
 * @param {string} path
 * @param {string | null} token
 * @param {(name: string, data: string) => void} onEvent
 * @param {AbortSignal} [signal]
 * @returns {Promise<void>}
 */
export async function readEvents(path, token, onEvent, signal) {
  const res = await fetch(path, { headers: { Authorization: `Bearer ${token}`, Accept: 'text/event-stream' }, signal });
  if (!res.ok || !res.body) throw new ApiError(res.status, `event stream: HTTP ${res.status}`);
  const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = '';
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let end;
    while ((end = buffer.search(/\r?\n\r?\n/)) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end).replace(/^\r?\n\r?\n/, '');
      let name = 'message';
      const data = [];
      for (const line of block.split(/\r?\n/)) {
        if (line.startsWith(':')) continue; // keep-alive comment
        const colon = line.indexOf(':');
        const field = colon < 0 ? line : line.slice(0, colon);
        const val = colon < 0 ? '' : line.slice(colon + 1).replace(/^ /, '');
        if (field === 'event') name = val;
        else if (field === 'data') data.push(val);
      }
      if (data.length) onEvent(name, data.join('\n'));
    }
  }
}
