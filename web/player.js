// @ts-check
// The player of a robot's behaviours: the arm's motion under a learned reward, one animation per
// behaviour, played from frames loaded into memory so that it runs smoothly whatever the
// server's load. The frames are loaded one at a time through a view's stream (RenderView's
// fetchFrame) at the one camera and size the server draws them ahead at, during the break
// (the front preset, 960x540 JPEG), so that most of them come from its frame cache. Paused, the
// picture can be orbited: the player then gives way to the live streamed view of the same
// frame, and playing again returns to the loaded frames, from the front. The participant's
// comparison (screens/reward.js) and the researcher console (console/rewards.js) both use it.

import { backoff, sleep } from './api.js';
import { h } from './page.js';
import { StreamUnavailableError } from './viewer.js';
/**
 * @import { BehaviourAction, Camera, CameraPreset, Show } from './types.js'
 * @import { RenderView } from './viewer.js'
 */

/** The camera, size and format the server draws a behaviour's frames ahead at (its
 *  `BEHAVIOUR_SIZE`, the front preset, JPEG): asked for as anything else, each would be drawn anew. */
export const BEHAVIOUR_FRAME = /** @type {const} */ ({ preset: 'front', width: 960, height: 540 });

/**
 * The frame on show `ms` after playing began at frame `from`: it moves on `fps` times a second
 * and stays on the last frame once there (or, looping, starts again from the first).
 * @param {number} ms since playing began
 * @param {{ fps: number, frames: number, from?: number, loop?: boolean }} how
 * @returns {number} from 0
 */
export function frameAt(ms, { fps, frames, from = 0, loop = false }) {
  if (frames <= 0) return 0;
  // The small term keeps a frame's exact start (k / fps seconds) from rounding down to the last.
  const n = from + Math.floor((Math.max(0, ms) * fps) / 1000 + 1e-9);
  return loop ? n % frames : Math.min(frames - 1, n);
}

/**
 * The frame to load next: the first frame not yet loaded of the behaviour on show (it can play
 * the soonest), then those of the others, in order.
 * @param {boolean[][]} loaded per behaviour, per frame
 * @param {number} shown the behaviour on show
 * @returns {[number, number] | null} behaviour and frame, or null once all are loaded
 */
export function nextToLoad(loaded, shown) {
  const order = [shown, ...loaded.keys()].filter((b, i, all) => b >= 0 && b < loaded.length && all.indexOf(b) === i);
  for (const b of order) {
    const f = loaded[b].indexOf(false);
    if (f >= 0) return [b, f];
  }
  return null;
}

/**
 * What the loading bar says.
 * @param {number} done frames loaded
 * @param {number} total frames to load
 */
export const loadingText = (done, total) => (done >= total ? 'The robot\'s motion is loaded.' : `Loading the robot's motion… ${done} of ${total} frames`);

/**
 * Where a playing behaviour is, for the frame counter and the slider's spoken value.
 * @param {number} frame from 0
 * @param {number} frames
 * @param {number} fps
 */
export const frameText = (frame, frames, fps) => `Frame ${frame + 1} of ${frames} · ${(frame / fps).toFixed(1)} of ${(frames / fps).toFixed(1)} s`;

/**
 * What the participant did to a behaviour (`which` from 0), for the comparison's log.
 * @typedef {{ kind: BehaviourAction, which: number, frame: number }} PlayerAction
 */

/**
 * What the player tells its page: a behaviour's frames are all loaded, a behaviour was watched
 * from start to end, or the frames cannot be loaded now (the stream is unavailable, or the
 * server could not draw them; the player keeps trying).
 * @typedef {{ kind: 'loaded', which: number } | { kind: 'watched', which: number }
 *   | { kind: 'problem', unavailable: boolean, message: string } | { kind: 'state' }} PlayerEvent
 */

/** After this many failed loads in a row, the frames count as unavailable for now. */
const FAILURES_BEFORE_UNAVAILABLE = 3;

/**
 * A player of behaviours: the picture (the view's element, with the loaded frame over it), the
 * behaviour buttons, play/pause, the frame slider and counter and the loading bar. The page
 * puts `picture` and `controls` where it wants them, tells the player when the view's camera
 * moves (`viewMoved`) and when the view shows a frame (`viewFrame`), and calls `destroy` when
 * it goes.
 * @template {Show} S what the view shows
 */
export class BehaviourPlayer {
  /**
   * @param {{ view: RenderView<S>, labels: string[], frames: number, fps: number, id: string,
   *   showOf: (which: number, frame: number) => S, describe?: (which: number, frame: number) => string,
   *   onEvent?: (e: PlayerEvent) => void, onAction?: (e: PlayerAction) => void, keyHints?: boolean }} options
   *   `labels`: one per behaviour, in order; `id`: a prefix for the controls' ids; `showOf`: the
   *   stream's show of a frame of a behaviour (both from 0); `onAction`: what the participant did,
   *   for the comparison's log; `keyHints`: the buttons show their keys
   */
  constructor({ view, labels, frames, fps, id, showOf, describe, onEvent, onAction, keyHints = false }) {
    this.view = view;
    this.labels = labels;
    this.frames = frames;
    this.fps = fps > 0 ? fps : 12;
    this.showOf = showOf;
    this.describe = describe ?? ((which, frame) => `${labels[which]}, frame ${frame + 1} of ${frames}`);
    this.onEvent = onEvent ?? (() => {});
    this.onAction = onAction ?? (() => {});
    this.which = 0;
    this.frame = 0;
    this.playing = false;
    this.live = false; // the live view is shown (the participant orbited), not the loaded frames
    this.t0 = 0;
    this.from = 0;
    /** @type {number | undefined} */
    this.raf = undefined;
    /** @type {boolean[][]} */
    this.loaded = labels.map(() => Array(frames).fill(false));
    /** @type {(string | null)[][]} object URLs of the loaded frames */
    this.urls = labels.map(() => Array(frames).fill(null));
    /** @type {Set<number>[]} the frames each behaviour passed while playing */
    this.played = labels.map(() => new Set());
    /** @type {boolean[]} */
    this.watched = labels.map(() => false);
    /** @type {Camera | null} the front preset's camera, as the server gave it with a frame */
    this.front = null;
    this.failures = 0;
    /** @type {{ unavailable: boolean, message: string } | null} */
    this.problem = null;
    this.stop = new AbortController();

    this.img = h('img', { class: 'player-img', alt: '', draggable: 'false' });
    this.badge = h('div', { class: 'state-badge', 'aria-hidden': 'true' });
    this.loadingLabel = h('span', { id: `${id}-loading-label` });
    this.loadingBar = h('progress', { max: labels.length * frames, value: 0, 'aria-labelledby': `${id}-loading-label` });
    this.loading = h('div', { class: 'player-loading' }, this.loadingLabel, this.loadingBar);
    /** The picture: the view with the loaded frame over it, the behaviour's badge, the loading bar. */
    this.picture = h('div', { class: 'view-frame player-frame' }, view.element, this.img, this.badge, this.loading);
    this.tabs = labels.map((label, i) => h('button', { class: `state-btn state-${i + 1}`, onclick: () => this.select(i) },
      `Show ${label}`, keyHints ? [' ', h('kbd', {}, String(i + 1))] : [], h('span', { class: 'watched-mark' })));
    this.playButton = h('button', { class: 'play-btn', onclick: () => this.toggle() });
    this.slider = h('input', { type: 'range', class: 'scrub', id: `${id}-scrub`, min: 0, max: Math.max(0, frames - 1), step: 1, value: 0 });
    this.slider.addEventListener('input', () => this.seek(Number(this.slider.value)));
    this.counter = h('output', { class: 'frame-counter', for: `${id}-scrub` });
    this.note = h('p', { class: 'hint player-note' });
    this.controls = h('div', { class: 'player-controls' },
      h('div', { class: 'toolbar states', role: 'group', 'aria-label': 'Which behaviour to show' }, ...this.tabs),
      h('div', { class: 'player-row' }, this.playButton,
        h('label', { class: 'visually-hidden', for: `${id}-scrub` }, 'Frame'), this.slider, this.counter),
      this.note);
    this.onHidden = () => { if (document.hidden) this.pause(); };
    document.addEventListener('visibilitychange', this.onHidden);
    // The view asks for nothing of its own (what it showed last belongs to an earlier screen)
    // until the participant orbits.
    view.hold(showOf(0, 0));
    this.#refresh();
    this.#load();
  }

  /** Frames loaded, of all behaviours. */
  get loadedCount() { return this.loaded.reduce((n, l) => n + l.filter(Boolean).length, 0); }

  /** Whether behaviour `b`'s frames are all loaded. @param {number} b */
  ready(b) { return this.loaded[b].every(Boolean); }

  /** Shows behaviour `b` (from 0), paused at the same frame. @param {number} b */
  select(b) {
    if (b < 0 || b >= this.labels.length) return;
    this.pause();
    if (b !== this.which) this.onAction({ kind: 'select', which: b, frame: this.frame });
    this.which = b;
    this.#place();
    this.#refresh();
  }

  /** Plays, or pauses while playing. */
  toggle() {
    if (this.playing) this.pause(); else this.play();
  }

  /** Plays the behaviour on show from its loaded frames, from the front camera; at its end, from
   *  the start. */
  play() {
    if (this.playing || !this.ready(this.which)) return;
    if (this.frame >= this.frames - 1) this.frame = 0;
    this.live = false;
    this.playing = true;
    this.from = this.frame;
    this.t0 = performance.now();
    this.played[this.which].add(this.frame);
    this.#place();
    this.#refresh();
    this.raf = requestAnimationFrame(() => this.#tick());
  }

  pause() {
    if (!this.playing) return;
    this.onAction({ kind: 'pause', which: this.which, frame: this.frame });
    this.#halt();
    this.#place();
    this.#refresh();
  }

  /** Goes to frame `f`, paused: the loaded frame, or the live view's where the camera moved. @param {number} f */
  seek(f) {
    this.pause();
    this.frame = Math.max(0, Math.min(this.frames - 1, Math.round(f)));
    this.onAction({ kind: 'seek', which: this.which, frame: this.frame });
    this.#place();
    this.#refresh();
  }

  /** One frame on or back, paused. @param {number} by */
  step(by) { this.seek(this.frame + by); }

  /** A camera preset: the live view, paused, from the preset. @param {CameraPreset} p */
  preset(p) {
    this.pause();
    this.onAction({ kind: 'orbit', which: this.which, frame: this.frame });
    this.live = true;
    this.view.setShow(this.showOf(this.which, this.frame));
    this.view.setPreset(p);
    this.#refresh();
  }

  /** The view's camera moved (a drag, a key, the wheel): paused, the live view of this frame. */
  viewMoved() {
    if (this.live) return;
    // Not pause(): the view already asks for the held frame from where its camera went, and
    // holding it again would put the camera back.
    this.#halt();
    this.onAction({ kind: 'orbit', which: this.which, frame: this.frame });
    this.live = true;
    this.#refresh();
  }

  /** The view showed a frame: once it is the frame on show, the live picture takes over.
   *  @param {string | undefined} key what the frame shows (JSON) */
  viewFrame(key) {
    if (this.live && key === JSON.stringify(this.showOf(this.which, this.frame))) this.img.hidden = true;
  }

  destroy() {
    this.stop.abort();
    this.pause();
    document.removeEventListener('visibilitychange', this.onHidden);
    for (const u of this.urls.flat()) if (u) URL.revokeObjectURL(u);
  }

  /** Stops the animation where it is. */
  #halt() {
    this.playing = false;
    if (this.raf !== undefined) cancelAnimationFrame(this.raf);
    this.raf = undefined;
  }

  #tick() {
    this.raf = undefined;
    if (!this.playing) return;
    const f = frameAt(performance.now() - this.t0, { fps: this.fps, frames: this.frames, from: this.from });
    const b = this.which;
    for (let k = this.frame + 1; k <= f; k++) this.played[b].add(k);
    if (f !== this.frame) {
      this.frame = f;
      this.#draw();
    }
    if (f < this.frames - 1) {
      this.raf = requestAnimationFrame(() => this.#tick());
      return;
    }
    // The end: it stays on the last frame; played through from start to end, it counts as watched.
    this.onAction({ kind: 'end', which: b, frame: f });
    this.playing = false;
    this.#place();
    if (!this.watched[b] && this.played[b].size >= this.frames) {
      this.watched[b] = true;
      this.onEvent({ kind: 'watched', which: b });
    }
    this.#refresh();
  }

  /** Puts the frame on show where it belongs: the loaded picture over a view held at it, or,
   *  live, the view asked for it. */
  #place() {
    const show = this.showOf(this.which, this.frame);
    if (this.live) {
      this.view.setShow(show);
    } else {
      this.view.hold(show, this.front ?? undefined);
      this.#draw();
    }
  }

  /** The loaded frame over the view, and the slider and counter where the player is. */
  #draw() {
    const url = this.urls[this.which][this.frame];
    if (!this.live) {
      if (url) this.img.src = url; else this.img.removeAttribute('src');
      this.img.hidden = false;
      this.img.alt = url ? (this.playing ? `${this.labels[this.which]}, playing` : this.describe(this.which, this.frame)) : '';
    }
    this.slider.value = String(this.frame);
    const text = frameText(this.frame, this.frames, this.fps);
    this.counter.textContent = text;
    this.slider.setAttribute('aria-valuetext', `${this.labels[this.which]}: ${text}`);
  }

  #refresh() {
    const b = this.which;
    const ready = this.ready(b);
    this.picture.dataset.state = String(b + 1);
    this.picture.dataset.live = String(this.live);
    this.badge.className = `state-badge state-${b + 1}`;
    this.badge.textContent = this.labels[b];
    this.tabs.forEach((t, i) => {
      t.setAttribute('aria-pressed', String(i === b));
      const mark = /** @type {HTMLElement} */ (t.querySelector('.watched-mark'));
      mark.textContent = this.watched[i] ? ' ✓' : '';
      mark.title = this.watched[i] ? 'Watched to the end' : '';
      t.setAttribute('aria-label', `Show ${this.labels[i]}${this.watched[i] ? ' (watched to the end)' : ''}`);
    });
    const atEnd = this.frame >= this.frames - 1;
    this.playButton.textContent = this.playing ? '❚❚ Pause' : atEnd ? '↻ Play again' : '▶ Play';
    this.playButton.setAttribute('aria-label', `${this.playing ? 'Pause' : atEnd ? 'Play again' : 'Play'} ${this.labels[b]}`);
    this.playButton.disabled = !ready;
    this.note.textContent = !ready || this.playing ? ''
      : this.live ? 'Turned around: Play goes back to the front view.'
        : 'Paused: drag the picture (or focus it and use the arrow keys) to look from another side.';
    this.slider.disabled = !ready;
    const done = this.loadedCount;
    const total = this.labels.length * this.frames;
    this.loadingBar.value = done;
    this.loadingLabel.textContent = this.problem
      ? (this.problem.unavailable ? 'The pictures of the robot\'s motion are not available.' : `The robot's motion could not be loaded (${this.problem.message}); trying again…`)
      : loadingText(done, total);
    this.loading.hidden = done >= total;
    this.loading.classList.toggle('blocking', !ready);
    this.#draw();
    this.onEvent({ kind: 'state' });
  }

  /** Loads every frame, one at a time, the behaviour on show first; a failure is retried after a
   *  pause that grows, for as long as the player is on the page. */
  async #load() {
    const signal = this.stop.signal;
    for (;;) {
      if (signal.aborted) return;
      const next = nextToLoad(this.loaded, this.which);
      if (!next) return;
      const [b, f] = next;
      try {
        const { blob, meta } = await this.view.fetchFrame(this.showOf(b, f), BEHAVIOUR_FRAME, signal);
        if (signal.aborted) return;
        this.front ??= meta.camera;
        this.urls[b][f] = URL.createObjectURL(blob);
        this.loaded[b][f] = true;
        this.failures = 0;
        if (this.problem) { this.problem = null; this.onEvent({ kind: 'problem', unavailable: false, message: '' }); }
        // The first frame loaded is shown at once, the camera of the held view with it.
        if (b === this.which && f === this.frame && !this.live) this.#place();
        if (this.ready(b)) this.onEvent({ kind: 'loaded', which: b });
        this.#refresh();
      } catch (e) {
        if (signal.aborted) return;
        const unavailable = e instanceof StreamUnavailableError;
        this.failures++;
        const message = e instanceof Error ? e.message : String(e);
        if (unavailable || this.failures >= FAILURES_BEFORE_UNAVAILABLE) {
          this.problem = { unavailable: true, message };
          this.onEvent({ kind: 'problem', unavailable: true, message });
        } else {
          this.problem = { unavailable: false, message };
        }
        this.#refresh();
        // An unavailable stream retries its connection on its own: ask again now and then.
        await sleep(unavailable ? 5000 : backoff(this.failures), signal);
      }
    }
  }
}
