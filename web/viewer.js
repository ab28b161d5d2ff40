// @ts-check
// The streamed 3-D view: a WebSocket to /api/stream that sends the camera and what to show, and
// receives JPEG frames rendered on the server; orbit controls (drag, wheel, pinch, arrow keys)
// and camera presets. When the server has no renderer (or no stream route), the view says so and
// the rest of the page keeps working. The same socket also loads single frames for a page to keep
// (a behaviour's animation, played from memory): the stream draws only the latest of the views
// waiting for it, so those requests go one at a time and only while the live view waits for none.

import { backoff } from './api.js';
import { h } from './page.js';
/** @import { Camera, CameraPreset, FrameLimits, FrameMessage, Show, StreamError, StreamMessage, ViewMessage } from './types.js' */

/** A frame asked for with fetchFrame could not be had: the stream is not available (or closed). */
export class StreamUnavailableError extends Error {}

/**
 * Frames asked for with fetchFrame, in order; the first is sent once the socket is ready and the
 * live view waits for no frame.
 * @template S
 * @typedef {{ show: S, preset: CameraPreset, width: number, height: number,
 *   resolve: (frame: { blob: Blob, meta: FrameMessage }) => void, reject: (e: Error) => void }} FrameFetch
 */

/** @param {number} x @param {number} lo @param {number} hi */
const clamp = (x, lo, hi) => Math.max(lo, Math.min(hi, x));

/**
 * The frame size to ask for: the view's size in device pixels (sharp on a 2x or 3x screen), scaled
 * down, keeping its aspect, to the largest size within the server's limits and its live-view
 * pixel budget (sent when the stream authenticates). The browser scales the picture to the view.
 * @param {number} cssWidth the view's width in CSS pixels
 * @param {number} cssHeight the view's height in CSS pixels
 * @param {number} dpr window.devicePixelRatio
 * @param {FrameLimits} limits
 * @returns {[number, number]} width and height in pixels
 */
export function frameSize(cssWidth, cssHeight, dpr, limits) {
  const w = Math.max(1, cssWidth * (dpr > 0 ? dpr : 1));
  const h = Math.max(1, cssHeight * (dpr > 0 ? dpr : 1));
  const budget = Math.min(limits.pixel_budget, limits.max_pixels);
  const scale = Math.min(1, limits.max_width / w, limits.max_height / h, Math.sqrt(budget / (w * h)));
  // Floor: never a pixel beyond the limits; 16 px is the server's smallest side.
  return [Math.max(16, Math.floor(w * scale)), Math.max(16, Math.floor(h * scale))];
}
/**
 * The frames a view has shown, by everything its request said (what is shown, the camera or
 * preset, the size), so that going back to a view it already showed (state 1 after state 2, at
 * the same camera) shows the picture it has instead of asking the server again. Bounded, least
 * recently used out first; a view forgets them all when what its show keys mean changes (a new
 * query's states have the same keys as the last one's).
 */
export class FrameStore {
  /** @param {number} [limit] frames kept at most */
  constructor(limit = 24) {
    this.limit = limit;
    /** @type {Map<string, { blob: Blob, meta: FrameMessage }>} */
    this.frames = new Map();
  }

  /**
   * The key of a request: what it shows, from where (a preset or a camera) and at what size.
   * @param {unknown} show @param {{ preset: string } | Camera} camera @param {number} width @param {number} height
   */
  static key(show, camera, width, height) {
    const where = 'preset' in camera ? { preset: camera.preset } : { yaw: camera.yaw, pitch: camera.pitch, distance: camera.distance };
    return JSON.stringify([show, where, width, height]);
  }

  /** The frame kept for `key`, now the most recently used. @param {string} key */
  get(key) {
    const f = this.frames.get(key);
    if (f) { this.frames.delete(key); this.frames.set(key, f); }
    return f;
  }

  /** Keeps a frame under `key`. @param {string} key @param {{ blob: Blob, meta: FrameMessage }} frame */
  put(key, frame) {
    this.frames.delete(key);
    this.frames.set(key, frame);
    for (const k of this.frames.keys()) {
      if (this.frames.size <= this.limit) break;
      this.frames.delete(k);
    }
  }

  clear() { this.frames.clear(); }

  get size() { return this.frames.size; }
}

/** How long a frame asked for with fetchFrame may take before it is given up on (ms): a busy
 *  server draws a frame in well under a second, a backlog of many in seconds. */
const FETCH_PATIENCE_MS = 45_000;

// The stream's camera: yaw and pitch in degrees, distance in metres.
/** @type {Camera} */
const DEFAULT_CAMERA = { yaw: 0, pitch: 25, distance: 2.5 };

/**
 * One view. `token`: the session or researcher token sent as the first message. Callbacks:
 * `onStatus(status, message)` with status one of connecting, live, reconnecting, unavailable;
 * `onFrame(meta, showKey)` after a frame is shown; `onCamera(camera, how)` when the user moves
 * the camera (how: drag, wheel, key) or picks a preset (how: preset); `onMove(camera)` on every
 * change while dragging. `describe(show)`: the text alternative of a frame of `show` (which state
 * or model, in which context), set as the picture's alt when that frame is on screen; the
 * view's `label` when not given.
 * @template {Show} [S=Show] what this view shows
 */
export class RenderView {
  /**
   * @param {{ token?: string | null, label?: string, describe?: (show: S) => string | null,
   *   onStatus?: (status: ViewStatus | 'error', message: string) => void,
   *   onFrame?: (meta: FrameMessage, showKey: string | undefined) => void,
   *   onCamera?: (camera: Camera | { preset: CameraPreset }, how: CameraMove) => void,
   *   onMove?: (camera: Camera) => void }} [options]
   */
  constructor({ token, label = '3-D view', describe, onStatus, onFrame, onCamera, onMove } = {}) {
    this.token = token;
    this.onMove = onMove; // every camera change, for keeping a second view in step
    this.onStatus = onStatus ?? (() => {});
    this.onFrame = onFrame ?? (() => {});
    this.onCamera = onCamera ?? (() => {});
    /** @type {(show: S) => string | null} */
    this.describe = describe ?? (() => label);
    this.camera = { ...DEFAULT_CAMERA };
    /** @type {CameraPreset | null} */
    this.preset = 'front'; // sent with the first view; the frame tells us the camera it gave
    /** @type {S | null} */
    this.show = null;
    this.seq = 0;
    this.minSeq = 0; // frames and errors answering an earlier message than this are dropped
    this.shownSeq = 0; // frames answering an earlier message than this are kept, not shown: a newer picture is on screen
    /** @type {Map<number, { show: string, request: string }>} */
    this.sent = new Map(); // seq -> what that message asked to show, and its FrameStore key
    this.kept = new FrameStore();
    /** @type {ViewStatus} */
    this.status = 'connecting';
    this.message = '';
    /** @type {FrameMessage | null} */
    this.pendingMeta = null;
    /** @type {string | null} */
    this.url = null;
    this.attempt = 0;
    this.opened = false;
    this.destroyed = false;
    /** @type {Map<number, { x: number, y: number }>} */
    this.pointers = new Map();
    // Set as the stream and the controls go: the server's limits once it is ready, the socket,
    // what it said when it closed, and the drag and the timers in flight.
    /** @type {FrameLimits | null | undefined} */
    this.limits = undefined;
    /** @type {WebSocket | undefined} */
    this.ws = undefined;
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this.retryTimer = undefined;
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this.wheelTimer = undefined;
    this.serverSaidUnavailable = false;
    this.refused = false;
    this.frameRequested = false;
    /** @type {FrameFetch<S>[]} */
    this.fetches = [];
    /** @type {(FrameFetch<S> & { seq: number }) | null} the fetch sent, waiting for its frame */
    this.fetching = null;
    this.liveSent = 0; // the seq of the live view's last message
    this.answered = 0; // the highest seq the stream answered, with a frame or an error
    this.liveWaiting = false; // the live view had something to ask while a fetch was in flight
    /** @type {Set<number>} fetches given up on: their frames, if they come, are nobody's */
    this.abandoned = new Set();
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this.fetchTimer = undefined;
    this.held = false; // a picture drawn elsewhere is over the view: ask for nothing until the camera moves
    this.dragging = false;
    this.moved = false;

    this.img = h('img', { class: 'view-img', alt: '', draggable: 'false' });
    this.msg = h('div', { class: 'view-msg', hidden: true });
    this.loading = h('div', { class: 'view-loading', 'aria-hidden': 'true' }, 'Loading view…');
    this.element = h('div', {
      class: 'view', tabindex: '0', role: 'application', 'aria-roledescription': '3-D view',
      'aria-label': `${label}. Drag to orbit, scroll to zoom; with the view focused, arrow keys orbit and plus/minus zoom.`,
    }, this.img, this.loading, this.msg);
    this.#bindControls();
    this.resize = new ResizeObserver(() => this.#schedule());
    this.resize.observe(this.element);
    this.#connect();
  }

  /** What to show: a SHOW object of the stream spec. @param {S} show */
  setShow(show) {
    this.show = show;
    this.held = false;
    this.loading.hidden = false;
    this.#schedule();
  }

  /** Asks for a camera preset (front, side, top). @param {CameraPreset} name */
  setPreset(name) {
    this.preset = name;
    this.held = false;
    this.onCamera({ preset: name }, 'preset');
    this.#schedule();
  }

  /** Makes the next view start from a camera preset without telling onCamera: not the
   *  participant's move, the page's (a new query starts from the front).
   *  @param {CameraPreset} name */
  startAt(name) {
    this.preset = name;
  }

  /** Moves the camera without telling onCamera (used to keep two views in step). @param {Camera} camera */
  setCamera(camera) {
    this.camera = { ...camera };
    this.preset = null;
    this.held = false;
    this.#schedule();
  }

  /**
   * Says what is on show and from where without asking for it: the page shows a picture it has
   * (a loaded frame of an animation) over the view. The view asks for nothing, not even when it
   * is resized, until the camera moves (a drag, a key, a preset) or setShow is called; the move
   * then starts from `camera` and asks for `show` from where it went.
   * @param {S} show
   * @param {Camera} [camera] the camera the page's picture was drawn from
   */
  hold(show, camera) {
    this.show = show;
    if (camera) { this.camera = { ...camera }; this.preset = null; }
    this.held = true;
  }

  /**
   * One frame for the page to keep (not shown in the view): `show` drawn at a preset and size,
   * as JPEG. Frames asked for are sent one at a time, each once the last has arrived and the
   * live view waits for no frame of its own, so that neither request makes the stream drop the
   * other (it draws only the latest of the views waiting for it). A connection that drops sends
   * the frame again once it is back. Rejects with a StreamUnavailableError when the stream is not
   * available, with the server's message when the frame cannot be drawn, and when `signal` aborts
   * before the frame was sent.
   * @param {S} show
   * @param {{ preset?: CameraPreset, width?: number, height?: number }} [where]
   * @param {AbortSignal} [signal]
   * @returns {Promise<{ blob: Blob, meta: FrameMessage }>}
   */
  fetchFrame(show, { preset = 'front', width = 960, height = 540 } = {}, signal) {
    return new Promise((resolve, reject) => {
      if (this.destroyed || this.status === 'unavailable') {
        reject(new StreamUnavailableError(this.message || 'The 3-D view is not available.'));
        return;
      }
      if (signal?.aborted) { reject(new Error('aborted')); return; }
      /** @type {FrameFetch<S>} */
      const entry = { show, preset, width, height, resolve, reject };
      this.fetches.push(entry);
      signal?.addEventListener('abort', () => {
        const i = this.fetches.indexOf(entry);
        if (i >= 0) { this.fetches.splice(i, 1); reject(new Error('aborted')); }
      }, { once: true });
      this.#pump();
    });
  }

  /** Forgets what was shown: frames and errors answering messages sent before now are ignored
   *  and the picture is cleared. For a new query, whose states have the same view keys as the
   *  last one's. */
  reset() {
    this.held = false;
    this.minSeq = this.seq + 1;
    this.sent.clear();
    this.kept.clear();
    this.img.removeAttribute('src');
    delete this.img.dataset.seq;
    delete this.img.dataset.show;
    this.img.alt = ''; // no picture, nothing to describe
    if (this.url) URL.revokeObjectURL(this.url);
    this.url = null;
    this.loading.hidden = !this.available;
    if (this.status === 'live') this.msg.hidden = true;
    delete this.element.dataset.error;
  }

  get available() { return this.status !== 'unavailable'; }

  destroy() {
    this.destroyed = true;
    this.#dropFetches('the view is closed');
    this.resize.disconnect();
    clearTimeout(this.retryTimer);
    this.ws?.close();
    if (this.url) URL.revokeObjectURL(this.url);
  }

  /** @param {ViewStatus} status */
  #setStatus(status, message = '') {
    this.status = status;
    this.message = message;
    this.msg.hidden = status === 'live' || status === 'connecting';
    this.msg.replaceChildren(
      h('strong', {}, status === 'unavailable' ? 'The 3-D view is not available.' : 'Reconnecting the 3-D view…'),
      message ? h('span', {}, message) : '',
    );
    if (status === 'unavailable') {
      this.loading.hidden = true;
      this.#dropFetches(message || 'The 3-D view is not available.');
    }
    this.element.dataset.status = status;
    this.onStatus(status, message);
  }

  #connect() {
    if (this.destroyed) return;
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    let ws;
    try {
      ws = new WebSocket(`${proto}//${location.host}/api/stream`);
    } catch (e) {
      this.#setStatus('unavailable', String(e));
      return;
    }
    ws.binaryType = 'blob';
    this.ws = ws;
    ws.onopen = () => {
      // The backoff is reset by the first frame, not here: a server that accepts the socket
      // and then drops it must not be hammered.
      this.opened = true;
      this.limits = null; // views wait for the server's limits (its `ready` answer to the auth)
      ws.send(JSON.stringify({ type: 'auth', token: this.token }));
      if (this.status !== 'live') this.#setStatus('live');
    };
    ws.onmessage = (ev) => this.#receive(ev.data);
    ws.onclose = () => {
      if (this.destroyed || ws !== this.ws) return;
      // A fetch in flight is sent again on the next socket; nothing sent on this one is answered.
      if (this.fetching) {
        const { seq: _, ...entry } = this.fetching;
        this.fetches.unshift(entry);
        this.#settleFetch();
      }
      this.abandoned.clear();
      this.liveWaiting = false;
      if (this.status === 'unavailable' && (this.serverSaidUnavailable || this.refused)) return;
      // Never opened: the route is missing or refused us; say so at once (answering must not
      // wait) and keep trying now and then in case the server gains it. Opened before: the
      // connection dropped; reconnect with backoff.
      if (!this.opened) {
        this.#setStatus('unavailable', 'The server did not accept the render stream (/api/stream).');
        this.retryTimer = setTimeout(() => this.#connect(), Math.min(30000, 5000 * 2 ** this.attempt++));
      } else {
        this.opened = false;
        this.#setStatus('reconnecting', 'The connection dropped; trying again.');
        this.retryTimer = setTimeout(() => this.#connect(), backoff(this.attempt++));
      }
    };
  }

  /** @param {unknown} data a frame's picture (a Blob), or a message's JSON */
  #receive(data) {
    if (typeof data !== 'string') {
      const meta = this.pendingMeta;
      this.pendingMeta = null;
      if (!meta) return;
      this.attempt = 0; // the stream works
      this.answered = Math.max(this.answered, meta.seq);
      const type = meta.format === 'png' ? 'image/png' : 'image/jpeg';
      const blob = new Blob([/** @type {Blob} */ (data)], { type });
      const f = this.fetching;
      if (f && meta.seq === f.seq) {
        this.#settleFetch();
        f.resolve({ blob, meta });
        this.#afterFetch();
        return;
      }
      if (this.abandoned.delete(meta.seq)) { this.#pump(); return; }
      this.#liveFrame(blob, meta);
      this.#pump();
      return;
    }
    /** @type {StreamMessage} */
    let m;
    try { m = JSON.parse(data); } catch { return; }
    if (m.type === 'frame') this.pendingMeta = m;
    else if (m.type === 'ready') {
      this.limits = m.limits;
      this.answered = this.seq; // a new socket: nothing sent before is waited for
      this.#send();
      this.#pump();
    } else if (m.type === 'unavailable') {
      this.serverSaidUnavailable = true;
      this.#setStatus('unavailable', m.message ?? '');
      this.ws?.close();
    } else if (m.type === 'error') {
      if (typeof m.seq === 'number') this.answered = Math.max(this.answered, m.seq);
      const f = this.fetching;
      // An error without a seq answers a message the stream could not read: the fetch's, when
      // one is in flight (the live view waits for none then).
      if (f && (m.seq === f.seq || m.seq == null) && !/unknown token/.test(m.message ?? '')) {
        this.#settleFetch();
        f.reject(new Error(m.message ?? 'the frame could not be drawn'));
        this.#afterFetch();
        return;
      }
      if (typeof m.seq === 'number' && this.abandoned.delete(m.seq)) { this.#pump(); return; }
      this.#liveError(m);
      this.#pump();
    }
  }

  /** A frame answering the live view: kept, and shown unless a newer picture is on screen.
   *  @param {Blob} blob @param {FrameMessage} meta */
  #liveFrame(blob, meta) {
    if (meta.seq < this.minSeq) return; // a frame for what was shown before reset()
    const sent = this.sent.get(meta.seq);
    for (const s of this.sent.keys()) if (s < meta.seq) this.sent.delete(s);
    // Kept under the request and under the camera it was drawn from (a preset's request is
    // followed by requests with the camera it gave). Not a frame drawn smaller under load:
    // asked for again, it may come sharper.
    if (sent && !meta.reduced) {
      this.kept.put(sent.request, { blob, meta });
      const [show, , w, h] = JSON.parse(sent.request);
      this.kept.put(FrameStore.key(show, meta.camera, w, h), { blob, meta });
    }
    if (meta.seq < this.shownSeq) return; // a kept frame of a newer view is on screen
    this.#show(blob, meta, sent?.show, false);
  }

  /** An error answering the live view, or the stream's refusal of the token.
   *  @param {StreamError} m */
  #liveError(m) {
    if (typeof m.seq === 'number' && m.seq < this.minSeq) return;
    if (/unknown token/.test(m.message ?? '')) {
      // The session (or researcher token) is gone: reconnecting cannot help.
      this.refused = true;
      this.#setStatus('unavailable', m.message);
      this.ws?.close();
      return;
    }
    this.msg.hidden = false;
    this.msg.replaceChildren(h('strong', {}, 'The view could not be drawn.'), h('span', {}, m.message ?? ''));
    this.loading.hidden = true;
    this.element.dataset.error = m.message ?? 'error';
    this.onStatus('error', m.message ?? '');
  }

  /** A fetch was answered: what the live view waited to ask goes first, then the next fetch. */
  #afterFetch() {
    if (this.liveWaiting) {
      this.liveWaiting = false;
      this.#send();
    }
    this.#pump();
  }

  /** Sends the next fetch, if the socket is ready, none is in flight and the live view waits for
   *  no frame (the stream would drop one of the two). */
  #pump() {
    if (this.fetching || !this.limits || this.ws?.readyState !== WebSocket.OPEN) return;
    if (this.liveSent > this.answered) return;
    const next = this.fetches.shift();
    if (!next) return;
    const seq = ++this.seq;
    this.fetching = { ...next, seq };
    /** @type {ViewMessage<S>} */
    const msg = { type: 'view', seq, show: next.show, width: next.width, height: next.height, format: 'jpeg', preset: next.preset };
    this.ws.send(JSON.stringify(msg));
    // A frame that never comes must not hold every later one (and the live view) back.
    this.fetchTimer = setTimeout(() => {
      const f = this.fetching;
      if (!f || f.seq !== seq) return;
      this.abandoned.add(seq);
      this.#settleFetch();
      f.reject(new Error(`no frame within ${FETCH_PATIENCE_MS / 1000} s`));
      this.#afterFetch();
    }, FETCH_PATIENCE_MS);
  }

  /** The fetch in flight is answered (or given up on). */
  #settleFetch() {
    clearTimeout(this.fetchTimer);
    this.fetching = null;
  }

  /** Rejects every fetch, queued or in flight: the stream is gone. @param {string} message */
  #dropFetches(message) {
    const all = [...(this.fetching ? [this.fetching] : []), ...this.fetches];
    this.#settleFetch();
    this.fetches = [];
    for (const f of all) f.reject(new StreamUnavailableError(message));
  }

  /**
   * Puts a frame on screen.
   * @param {Blob} blob @param {FrameMessage} meta @param {string | undefined} key what it shows
   * @param {boolean} kept whether it is a frame the view had, shown without asking the server
   */
  #show(blob, meta, key, kept) {
    const url = URL.createObjectURL(blob);
    const old = this.url;
    this.url = url;
    this.img.src = url;
    if (old) URL.revokeObjectURL(old);
    if (this.status === 'live') this.msg.hidden = true; // a frame replaces an earlier error
    // Adopt the camera only from the newest message's frame, so a late frame of an earlier
    // drag position does not pull the camera back.
    if (meta.seq === this.seq && meta.camera && !this.dragging) {
      this.camera = { ...meta.camera };
      this.preset = null;
    }
    if (key === JSON.stringify(this.show)) this.loading.hidden = true;
    this.img.dataset.seq = String(meta.seq);
    this.img.dataset.show = key ?? '';
    this.img.dataset.kept = String(kept);
    // Say what this frame shows (not what was asked for last: a frame may still be on its way).
    let alt = '';
    try { alt = key ? this.describe(JSON.parse(key)) ?? '' : ''; } catch { alt = ''; }
    this.img.alt = alt;
    this.onFrame(meta, key);
  }

  #schedule() {
    if (this.frameRequested) return;
    this.frameRequested = true;
    requestAnimationFrame(() => { this.frameRequested = false; this.#send(); });
  }

  #send() {
    // A view that is not on the page (between screens) asks for nothing: the step it showed
    // may be over, and its size is zero. Nor does a view the page holds (a picture of its own is
    // over it).
    if (this.held || !this.show || !this.limits || !this.element.isConnected || this.ws?.readyState !== WebSocket.OPEN) return;
    // A fetch in flight first: sent now, this view would make the stream drop it.
    if (this.fetching) { this.liveWaiting = true; return; }
    const [width, height] = frameSize(this.element.clientWidth, this.element.clientHeight, window.devicePixelRatio || 1, this.limits);
    this.element.dataset.frame = `${width}x${height}`;
    const seq = ++this.seq;
    const show = JSON.stringify(this.show);
    const request = FrameStore.key(this.show, this.preset ? { preset: this.preset } : this.camera, width, height);
    this.element.dataset.camera = JSON.stringify(this.preset ? { preset: this.preset } : this.camera);
    delete this.element.dataset.error;
    const kept = this.kept.get(request);
    if (kept) {
      // Shown before at this camera and size: the picture the view has, and no request. Frames
      // still on their way for earlier views are kept but not shown over it.
      this.shownSeq = seq;
      if (this.status === 'live') this.msg.hidden = true;
      this.#show(kept.blob, { ...kept.meta, seq }, show, true);
      return;
    }
    /** @type {ViewMessage<S>} */
    const msg = { type: 'view', seq, show: this.show, width, height, format: 'jpeg' };
    if (this.preset) msg.preset = this.preset; else msg.camera = this.camera;
    this.sent.set(seq, { show, request });
    this.liveSent = seq;
    this.ws?.send(JSON.stringify(msg));
  }

  /**
   * @param {number} dyaw degrees
   * @param {number} dpitch degrees
   * @param {number} zoom the factor on the distance
   * @param {CameraMove | null} how what to tell onCamera; null: nothing (a drag tells it once, at its end)
   */
  #move(dyaw, dpitch, zoom, how) {
    this.preset = null;
    this.held = false;
    this.camera = {
      yaw: this.camera.yaw + dyaw,
      pitch: clamp(this.camera.pitch + dpitch, -89, 89),
      distance: clamp(this.camera.distance * zoom, 0.3, 20),
    };
    if (how) this.onCamera(this.camera, how);
    this.onMove?.(this.camera);
    this.#schedule();
  }

  #bindControls() {
    const el = this.element;
    el.addEventListener('pointerdown', (e) => {
      el.setPointerCapture(e.pointerId);
      this.pointers.set(e.pointerId, { x: e.clientX, y: e.clientY });
      this.dragging = true;
      this.moved = false;
    });
    el.addEventListener('pointermove', (e) => {
      const p = this.pointers.get(e.pointerId);
      if (!p) return;
      if (this.pointers.size === 1) {
        const dx = e.clientX - p.x, dy = e.clientY - p.y;
        if (dx || dy) { this.moved = true; this.#move(-dx * 0.4, dy * 0.4, 1, null); }
      } else if (this.pointers.size === 2) {
        const [a, b] = [...this.pointers.values()];
        const before = Math.hypot(a.x - b.x, a.y - b.y);
        p.x = e.clientX; p.y = e.clientY;
        const after = Math.hypot(a.x - b.x, a.y - b.y);
        if (before > 0 && after > 0) { this.moved = true; this.#move(0, 0, before / after, null); }
        return;
      }
      p.x = e.clientX; p.y = e.clientY;
    });
    /** @param {PointerEvent} e */
    const up = (e) => {
      this.pointers.delete(e.pointerId);
      if (this.pointers.size === 0) {
        this.dragging = false;
        // One event per drag, not per pixel: what the researcher needs is where it ended.
        if (this.moved) this.onCamera(this.camera, 'drag');
      }
    };
    el.addEventListener('pointerup', up);
    el.addEventListener('pointercancel', up);
    el.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.#move(0, 0, Math.exp(clamp(e.deltaY, -200, 200) * 0.0015), null);
      clearTimeout(this.wheelTimer);
      this.wheelTimer = setTimeout(() => this.onCamera(this.camera, 'wheel'), 250);
    }, { passive: false });
    el.addEventListener('keydown', (e) => {
      const step = 8; // degrees
      /** @type {Record<string, [number, number, number]>} */
      const moves = {
        ArrowLeft: [step, 0, 1], ArrowRight: [-step, 0, 1], ArrowUp: [0, step, 1], ArrowDown: [0, -step, 1],
        '+': [0, 0, 0.9], '=': [0, 0, 0.9], '-': [0, 0, 1 / 0.9], _: [0, 0, 1 / 0.9],
      };
      const m = moves[e.key];
      if (!m || e.ctrlKey || e.metaKey || e.altKey) return;
      e.preventDefault();
      e.stopPropagation();
      this.#move(...m, 'key');
    });
  }
}

/** @typedef {'connecting' | 'live' | 'reconnecting' | 'unavailable'} ViewStatus */
/** @typedef {'drag' | 'wheel' | 'key' | 'preset'} CameraMove how the camera was moved */
