// Unit tests of the browser helpers that need no browser: `node --test web/tests/` (scripts/test
// runs them before the Rust tests).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { frameSize } from '../viewer.js';
import { backoff } from '../api.js';

const CPU = { max_width: 3840, max_height: 3840, max_pixels: 1920 * 1080, pixel_budget: 1_300_000 };
const GPU = { max_width: 3840, max_height: 3840, max_pixels: 3840 * 2160, pixel_budget: 3840 * 2160 };

test('a view within the budget is asked for in device pixels', () => {
  assert.deepEqual(frameSize(916, 468, 1, CPU), [916, 468]);
  assert.deepEqual(frameSize(600, 400, 2, CPU), [1200, 800]);
});

test('a view beyond the budget is scaled down keeping its aspect, never above it', () => {
  for (const [w, h, dpr] of [[950, 600, 2], [400, 420, 3], [786, 788, 2], [2100, 1100, 1.5]]) {
    const [fw, fh] = frameSize(w, h, dpr, CPU);
    assert.ok(fw * fh <= CPU.pixel_budget, `${w}x${h}@${dpr}: ${fw}x${fh} within the budget`);
    assert.ok(fw * fh > CPU.pixel_budget * 0.99, `${w}x${h}@${dpr}: ${fw}x${fh} uses the budget`);
    assert.ok(Math.abs(fw / fh - w / h) < 0.01, `${w}x${h}@${dpr}: aspect kept (${fw}x${fh})`);
  }
  // a GPU's budget takes a 2x MacBook view at full resolution
  assert.deepEqual(frameSize(950, 600, 2, GPU), [1900, 1200]);
});

test('the largest side and the smallest frame hold', () => {
  const narrow = { ...GPU, max_width: 2048, max_height: 2048 };
  assert.deepEqual(frameSize(4096, 1024, 1, narrow), [2048, 512]);
  assert.deepEqual(frameSize(0, 0, 1, CPU), [16, 16], 'a view not laid out yet still asks for a frame the server draws');
  assert.deepEqual(frameSize(300, 200, 0, CPU), [300, 200], 'a missing density counts as 1');
});

test('retries back off from half a second, doubling to eight', () => {
  assert.deepEqual([0, 1, 2, 3, 4, 5, 9].map(backoff), [500, 1000, 2000, 4000, 8000, 8000, 8000]);
});
