// @ts-check
// Before a step: joining the study (or resuming the stored session), and the two pages a
// participant may meet before consent, a link without a study and a device the study does not
// accept.

import { ApiError, sleep } from '../api.js';
import { h, messageOf, storage } from '../page.js';
import { deviceClass, DEVICE_NAMES } from '../device.js';
import { api, externalId, keepSession, recruiterIds, loadStep, screen, sessionToken, showWithdrawal, slug, studyTitle, touchScreen } from '../participant.js';
import { endPage } from './done.js';
/** @import { Device, EndPage, Join, Joined, ScreenedOutIds, StudyInfo } from '../types.js' */

/**
 * Joins the study unless this browser has a session of it already, then shows the step.
 * @param {string} [resumeCode] the participant's resume code, to continue here a study their id joined elsewhere
 * @returns {Promise<void>}
 */
export async function start(resumeCode) {
  if (!slug) return noStudy();
  if (!sessionToken() && showWithdrawal()) return;
  if (sessionToken()) {
    // A stored session resumes without joining: the title comes from the study's page (a
    // failure leaves the bar without it, never the study stopped).
    api('GET', `/api/studies/${encodeURIComponent(slug)}`).then((/** @type {StudyInfo} */ info) => { studyTitle.textContent = info.title; }, () => {});
  } else {
    const device = deviceClass({ coarsePointer: touchScreen(), width: window.screen.width, height: window.screen.height });
    /** @type {Joined} */
    let joined;
    try {
      /** @type {StudyInfo} */
      const info = await api('GET', `/api/studies/${encodeURIComponent(slug)}`);
      studyTitle.textContent = info.title;
      // A device the study does not accept joins all the same: the server refuses it (403
      // device_not_accepted, below), counts that someone was turned away, and keeps nothing else.
      const screenSize = { width: Math.round(window.screen.width), height: Math.round(window.screen.height), dpr: window.devicePixelRatio || 1 };
      const key = joinKey(slug);
      /** @type {Join} */
      const body = {
        ...(externalId ? { external_id: externalId } : {}), ...(resumeCode ? { resume_code: resumeCode } : {}), join_key: key, device, screen: screenSize,
        ...(recruiterIds.study_id ? { study_id: recruiterIds.study_id } : {}), ...(recruiterIds.session_id ? { session_id: recruiterIds.session_id } : {}),
      };
      joined = await api('POST', `/api/studies/${encodeURIComponent(slug)}/join`, body);
      joinKeys.remove(`attune.join.${slug}`);
    } catch (e) {
      if (e instanceof ApiError && e.status === 404) return noStudy(`There is no study called “${slug}”.`);
      // A study that takes no one new: one answer whether or not this id took part, with the
      // way back in for those who did.
      const code = e instanceof ApiError ? e.body?.error : undefined;
      if (code === 'study_full' || code === 'study_closed') return enrolmentOver(code, resumeCode ? messageOf(e) : undefined);
      // The id joined on another device: it takes that participant's resume code to go on here.
      if (code === 'resume_code_needed' || code === 'wrong_resume_code') return askResumeCode(code === 'wrong_resume_code' ? messageOf(e) : undefined);
      if (code === 'already_finished') return cannotResume();
      if (code === 'external_id_needed') return linkWithoutId(messageOf(e));
      // Many joining at once (a launch): wait as the server asks, then join with the same key.
      if (code === 'too_many_requests' && !resumeCode && e instanceof ApiError) return joiningSoon(e.retryAfter ?? 10);
      if (code === 'too_many_requests') return askResumeCode(messageOf(e));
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
    // 32 random bytes as URL-safe base64 (43 characters): the server takes at least 128 bits.
    const bytes = globalThis.crypto.getRandomValues(new Uint8Array(32));
    key = btoa(String.fromCharCode(...bytes)).replace(/\+/g, '-').replace(/\//g, '_').replace(/=+$/, '');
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
 * The end page for someone the study turns away before they join: the protocol's code for it
 * and the way back to the recruiter, filled in with the ids of this link.
 * @returns {Promise<EndPage>}
 */
function screenedOut() {
  // In the body, not the address: no proxy's access log keeps the ids.
  /** @type {ScreenedOutIds} */
  const ids = {
    ...(externalId ? { external_id: externalId } : {}),
    ...(recruiterIds.study_id ? { study_id: recruiterIds.study_id } : {}),
    ...(recruiterIds.session_id ? { session_id: recruiterIds.session_id } : {}),
  };
  return api('POST', `/api/studies/${encodeURIComponent(slug)}/screened-out`, ids);
}

/**
 * Many people are joining this study at once: the page waits as long as the server asked, then
 * joins again (with the same join key, so no second participant is made).
 * @param {number} seconds
 * @returns {Promise<void>}
 */
async function joiningSoon(seconds) {
  screen('Joining the study…', h('p', { class: 'lead', role: 'status' },
    `Many people are joining this study right now. You will be let in automatically in about ${Math.ceil(seconds)} seconds: please keep this page open.`));
  await sleep(Math.min(seconds, 60) * 1000);
  return start();
}

/**
 * The study link lacks the participant id the study needs (or it has another shape): nothing is
 * stored, and the way back is the recruiter's page.
 * @param {string} problem
 */
function linkWithoutId(problem) {
  document.body.dataset.step = 'link-without-id';
  const { heading } = screen('This study link is incomplete',
    h('p', { class: 'lead' }, 'The link you opened does not say who you are on the recruiting platform, so your time here could not be paid.'),
    h('p', {}, problem),
    h('p', {}, 'Please go back to the study on the recruiting platform (for example Prolific) and open it from there. You have not started the study, and nothing about you has been recorded.'));
  heading.focus();
}

/**
 * The page for a join the study cannot take (it has all its participants, or is closed): the
 * same for everyone, whether or not they took part before, with a field for those who did to
 * continue with their resume code. Nothing is stored.
 * @param {'study_full' | 'study_closed'} why
 * @param {string} [problem] why the last resume code was refused
 */
async function enrolmentOver(why, problem) {
  const page = await screenedOut();
  const input = h('input', { id: 'resume-code-input', name: 'resume_code', autocomplete: 'off', autocapitalize: 'characters', spellcheck: 'false', required: true, maxlength: 40 });
  const go = h('button', { type: 'submit' }, 'Continue');
  document.body.dataset.step = why === 'study_full' ? 'study-full' : 'study-closed';
  // The protocol's automatic redirect stands (the page offers to stay, for one who took part
  // before and needs the time to enter their code).
  endPage(page, {
    title: why === 'study_full' ? 'This study is full' : 'This study is closed',
    before: [
      h('p', { class: 'lead' }, why === 'study_full'
        ? 'Thank you for your interest: the study already has all the participants it needs.'
        : 'Thank you for your interest: the study is not taking new participants.'),
      h('p', {}, page.redirect || page.completion_code
        ? 'You have not started the study, and nothing about you has been recorded. Please take the code below back to the recruiting platform.'
        : 'You have not started the study, and nothing about you has been recorded. If you came from a recruiting platform, please return the study there.'),
    ],
    after: [
      h('h2', {}, 'Did you take part before?'),
      h('p', {}, 'If you started this study on another device, enter the resume code shown at the bottom of its page there to continue here.'),
      ...(problem ? [h('p', { class: 'error-text', role: 'alert' }, problem)] : []),
      h('form', { class: 'inline-form', onsubmit: (/** @type {Event} */ e) => { e.preventDefault(); go.disabled = true; start(input.value.trim()); } },
        h('label', { for: 'resume-code-input' }, 'Resume code'), input, go),
    ],
  });
}

/**
 * The page for a device the study does not accept: before consent, and nothing is stored.
 * @param {Device} device
 * @param {string} instead the devices it accepts, in words
 */
async function wrongDevice(device, instead) {
  const page = await screenedOut();
  const link = h('input', { id: 'study-link', readonly: true, value: location.href, 'aria-describedby': 'study-link-help' });
  const copied = h('span', { class: 'hint', 'aria-live': 'polite' });
  const copy = h('button', { onclick: async () => {
    try { await navigator.clipboard.writeText(location.href); copied.textContent = 'Copied.'; } catch { link.select(); copied.textContent = 'Selected: copy it with your device\'s copy command.'; }
  } }, 'Copy the link');
  document.body.dataset.step = 'wrong-device';
  // No automatic redirect: they may want the link for the other device first.
  endPage(page, {
    title: 'Please use another device for this study',
    keepHere: true,
    before: [
      h('p', { class: 'lead' }, `You opened this study on ${DEVICE_NAMES[device] ?? 'this device'}. The researchers set it up for ${instead}.`),
      h('p', {}, `Please open the same link on ${instead}. You have not started the study, and nothing about you has been recorded.`),
      h('div', { class: 'inline-form' }, h('label', { for: 'study-link' }, 'The study link'), link, copy, copied),
      h('p', { class: 'hint', id: 'study-link-help' }, page.redirect || page.completion_code
        ? 'If you cannot, please return to the recruiting platform with the code below.'
        : 'If you came from a recruiting platform, you can also open the study again from there on the other device.'),
    ],
  });
}

/**
 * This id joined the study on another device (or this browser forgot its session): continuing
 * here takes the resume code the study shows there. Nothing about the participant changes until
 * the right code is entered.
 * @param {string} [problem] why the last code was refused
 */
function askResumeCode(problem) {
  const input = h('input', { id: 'resume-code-input', name: 'resume_code', autocomplete: 'off', autocapitalize: 'characters', spellcheck: 'false', required: true, maxlength: 40 });
  const go = h('button', { class: 'primary', type: 'submit' }, 'Continue here');
  screen('Continue on this device',
    h('p', { class: 'lead' }, 'You have started this study before, on another device or in another browser.'),
    h('p', {}, 'To go on here, enter the resume code that the study shows at the bottom of its page on the device you started on. You can also simply go on there.'),
    problem ? h('p', { class: 'error-text', role: 'alert' }, problem) : '',
    h('form', { class: 'inline-form', onsubmit: (/** @type {Event} */ e) => { e.preventDefault(); go.disabled = true; start(input.value.trim()); } },
      h('label', { for: 'resume-code-input' }, 'Resume code'), input, go));
}

/** This id's part in the study has ended (the join brought its resume code). */
function cannotResume() {
  screen('Study ended', h('p', { class: 'lead' },
    'Your part in this study has ended. Its code was shown on the device you took part on; if you lost it, please write to the researcher.'));
}
