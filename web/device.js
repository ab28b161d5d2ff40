// @ts-check
// Which kind of device a participant is on, in the protocol's words (server/study/src/devices.rs
// decides which kinds a study accepts). Pure, so node's unit tests check it: the page passes in
// what it measured.

/** @import { Device } from './types.js' */

/**
 * The kind of device this is: a mouse or trackpad makes a desktop (a laptop with a touch screen
 * too); a touch screen alone is a phone when its shorter side is under 600 CSS pixels, else a
 * tablet.
 * @param {{ coarsePointer: boolean, width: number, height: number }} screen whether the main
 *   pointer is a finger (`(pointer: coarse)`), and the screen's size in CSS pixels
 * @returns {Device}
 */
export function deviceClass({ coarsePointer, width, height }) {
  if (!coarsePointer) return 'desktop';
  return Math.min(width, height) < 600 ? 'phone' : 'tablet';
}

/** Each kind of device, as the wrong-device page names it. @type {Record<Device, string>} */
export const DEVICE_NAMES = { desktop: 'a desktop or laptop computer', tablet: 'a tablet', phone: 'a phone' };
