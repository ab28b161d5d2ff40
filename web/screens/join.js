// @ts-check
// Before a step: joining the study (or resuming the stored session), and the two pages a
// participant may meet before consent, a link without a study and a device the study does not
// accept.

import { ApiError } from '../api.js';
import { h, storage } from '../page.js';
import { deviceClass, DEVICE_NAMES } from '../device.js';
import { api, externalId, keepSession, loadStep, screen, sessionToken, slug, studyTitle, touchScreen } from '../participant.js';
/** @import { Device, Joined, StudyInfo } from '../types.js' */

/** Joins the study unless this browser has a session of it already, then shows the step. */
export async function start() {
  if (!slug) return noStudy();
  if (!sessionToken()) {
    const device = deviceClass({ coarsePointer: touchScreen(), width: window.screen.width, height: window.screen.height });
    /** @type {Joined} */
    let joined;
    try {
      // Which devices may join is checked before joining: a participant on another one is told
      // so here, before consent, and the server never hears of them.
      /** @type {StudyInfo} */
      const info = await api('GET', `/api/studies/${encodeURIComponent(slug)}`);
      studyTitle.textContent = info.title;
      if (!info.devices.includes(device)) return wrongDevice(device, info.devices_in_words);
      const screenSize = { width: Math.round(window.screen.width), height: Math.round(window.screen.height), dpr: window.devicePixelRatio || 1 };
      const key = joinKey(slug);
      joined = await api('POST', `/api/studies/${encodeURIComponent(slug)}/join`, { ...(externalId ? { external_id: externalId } : {}), join_key: key, device, screen: screenSize });
      joinKeys.remove(`attune.join.${slug}`);
    } catch (e) {
      if (e instanceof ApiError && e.status === 404) return noStudy(`There is no study called “${slug}”.`);
      // A new participant of a study that enrols no one else (those enrolled still come back).
      const code = e instanceof ApiError ? e.body?.error : undefined;
      if (code === 'study_full' || code === 'study_closed') return enrolmentOver(code);
      // The protocol changed between the two requests (a restart): ask again what it accepts.
      if (e instanceof ApiError && e.body?.error === 'device_not_accepted') {
        /** @type {StudyInfo} */
        const info = await api('GET', `/api/studies/${encodeURIComponent(slug)}`);
        return wrongDevice(device, info.devices_in_words);
      }
      throw e;
    }
    keepSession(joined.token);
  }
  await loadStep();
  return undefined;
}

const joinKeys = storage('sessionStorage');

/**
 * This tab's key for joining `study`, kept until the join has answered: the request's own retries
 * and a reload mid-join send the same key, and the server returns the participant it enrolled
 * instead of enrolling another.
 * @param {string} study
 * @returns {string}
 */
export function joinKey(study) {
  const name = `attune.join.${study}`;
  let key = joinKeys.get(name);
  if (!key) {
    key = globalThis.crypto.randomUUID();
    joinKeys.set(name, key);
  }
  return key;
}

/** @param {string} [problem] */
function noStudy(problem) {
  const input = h('input', { id: 'study-slug', name: 'study', autocomplete: 'off', required: true });
  const { heading } = screen('Welcome to attune',
    problem ? h('p', { class: 'error-text', role: 'alert' }, problem) : '',
    h('p', {}, 'Please open the link the researcher gave you. It looks like …/join/STUDY.'),
    h('form', { class: 'inline-form', onsubmit: (e) => { e.preventDefault(); location.href = `/join/${encodeURIComponent(input.value.trim())}${location.search}`; } },
      h('label', { for: 'study-slug' }, 'Study code'), input, h('button', { class: 'primary', type: 'submit' }, 'Open')));
  heading.focus();
}

/**
 * The page for a new participant of a study that takes no one else: nothing is stored.
 * @param {'study_full' | 'study_closed'} why
 */
function enrolmentOver(why) {
  document.body.dataset.step = why === 'study_full' ? 'study-full' : 'study-closed';
  const { heading } = screen(why === 'study_full' ? 'This study is full' : 'This study is closed',
    h('p', { class: 'lead' }, why === 'study_full'
      ? 'Thank you for your interest: the study already has all the participants it needs.'
      : 'Thank you for your interest: the study is not taking new participants.'),
    h('p', {}, 'You have not started the study, and nothing about you has been recorded. If you came from a recruiting platform, please return the study there.'));
  heading.focus();
}

/**
 * The page for a device the study does not accept: before consent, and nothing is stored.
 * @param {Device} device
 * @param {string} instead the devices it accepts, in words
 */
function wrongDevice(device, instead) {
  const link = h('input', { id: 'study-link', readonly: true, value: location.href, 'aria-describedby': 'study-link-help' });
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { onclick: async () => {
    try { await navigator.clipboard.writeText(location.href); copied.textContent = 'Copied.'; } catch { link.select(); copied.textContent = 'Selected: copy it with your device\'s copy command.'; }
  } }, 'Copy the link');
  document.body.dataset.step = 'wrong-device';
  const { heading } = screen('Please use another device for this study',
    h('p', { class: 'lead' }, `You opened this study on ${DEVICE_NAMES[device] ?? 'this device'}. The researchers set it up for ${instead}.`),
    h('p', {}, `Please open the same link on ${instead}. You have not started the study, and nothing about you has been recorded.`),
    h('div', { class: 'inline-form' }, h('label', { for: 'study-link' }, 'The study link'), link, copy, copied),
    h('p', { class: 'hint', id: 'study-link-help' }, 'If you came from a recruiting platform, you can also open the study again from there on the other device.'));
  heading.focus();
}
