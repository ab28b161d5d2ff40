// @ts-check
// The sketch beside the worked example of the instructions, seen from above: what the robot
// carries (the environment) and the thing the feature measures the distance to. Pure SVG text,
// so node's unit tests check when a sketch is drawn and what it says.

/** @import { WorkedExample } from './types.js' */

/** What the robot carries, at (x, y). @type {Record<string, (x: number, y: number) => string>} */
const EXAMPLE_OBJECTS = {
  utensil: (x, y) => `<g transform="translate(${x - 22},${y - 4})"><rect width="34" height="8" rx="4" fill="#37474f"/><ellipse cx="40" cy="4" rx="9" ry="6" fill="#37474f"/></g>`,
  cup: (x, y) => `<rect x="${x + 7}" y="${y - 3}" width="9" height="6" rx="2" fill="#5d4037"/><circle cx="${x}" cy="${y}" r="10" fill="#fafafa" stroke="#5d4037" stroke-width="3"/><circle cx="${x}" cy="${y}" r="6" fill="#8d6e63"/>`,
  block: (x, y) => `<rect x="${x - 10}" y="${y - 10}" width="20" height="20" rx="2" fill="#6d4c41"/>`,
};
/** What the feature measures the distance to, centred at (70, 62). @type {Record<string, (hot: boolean) => string>} */
const EXAMPLE_TARGETS = {
  stove: (hot) => `<circle cx="70" cy="62" r="24" fill="${hot ? '#c62828' : '#757575'}"/><circle cx="70" cy="62" r="14" fill="${hot ? '#ef6c00' : '#9e9e9e'}"/>`,
  laptop: () => '<rect x="42" y="44" width="56" height="36" rx="3" fill="#90a4ae" stroke="#455a64"/><rect x="42" y="40" width="56" height="6" rx="2" fill="#263238"/>',
  human: () => '<ellipse cx="70" cy="64" rx="28" ry="12" fill="#8e6c8a"/><circle cx="70" cy="62" r="11" fill="#d7b19d" stroke="#5d4037"/>',
};
/** @type {Record<string, string>} */
const TARGET_NAMES = { stove: 'stove', laptop: 'laptop', human: 'person' };

/**
 * The sketch of the protocol's example, as the SVG of State 1 or State 2, or null when there is
 * none that would match its text: only the environments and features above, and only where the
 * text has State 1 close to the thing and State 2 far from it (a sketch that contradicted the
 * text would mislead).
 * @param {WorkedExample} ex
 * @returns {((which: 1 | 2) => string) | null}
 */
export function exampleSketch(ex) {
  const object = EXAMPLE_OBJECTS[ex.environment];
  const target = EXAMPLE_TARGETS[ex.feature];
  const text = ex.text ?? '';
  if (!object || !target) return null;
  if (!/State 1[^.;]*\b(above|over|near|close|next to|beside)\b/i.test(text) || !/State 2[^.;]*\b(far|away)\b/i.test(text)) return null;
  const hot = ex.feature === 'stove' && /\bhot\b/i.test(text);
  const targetName = ex.feature === 'stove' && hot ? 'hot stove' : TARGET_NAMES[ex.feature];
  return (which) => {
    const [x, y] = which === 1 ? [76, 58] : [160, 30];
    return `<svg viewBox="0 0 200 120" role="img" aria-label="State ${which}: the ${ex.environment} is ${which === 1 ? `right above the ${targetName}` : `far from the ${targetName}`}">
    <rect x="4" y="4" width="192" height="112" rx="8" fill="#f1ede4" stroke="#8a7f6a"/>
    ${target(hot)}
    <text x="70" y="104" text-anchor="middle" font-size="11" fill="#1d1d1d">${targetName}</text>
    ${object(x, y)}
    <text x="${x}" y="${y - 14}" text-anchor="middle" font-size="11" fill="#1d1d1d">${ex.environment}</text>
  </svg>`;
  };
}
