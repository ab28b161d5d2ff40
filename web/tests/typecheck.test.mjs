// TypeScript's checker over the browser modules (web/jsconfig.json: checkJs, strict), so that
// `node --test web/tests/` fails when a module reads a field the API does not send (types.js) or
// passes the wrong thing between modules. TypeScript is pinned in package.json: `npm ci --prefix
// web/tests` installs it.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { existsSync } from 'node:fs';
import { fileURLToPath } from 'node:url';

const tsc = fileURLToPath(new URL('node_modules/typescript/bin/tsc', import.meta.url));
const project = fileURLToPath(new URL('../jsconfig.json', import.meta.url));

test('the browser modules type-check', () => {
  assert.ok(existsSync(tsc), `TypeScript is not installed (${tsc}): run \`npm ci --prefix web/tests\` from the repository root`);
  const run = spawnSync(process.execPath, [tsc, '-p', project, '--noEmit', '--pretty', 'false'], { encoding: 'utf8' });
  assert.equal(run.error, undefined, `could not run tsc: ${run.error}`);
  assert.equal(run.status, 0, `tsc -p web/jsconfig.json found problems:\n${run.stdout}${run.stderr}`);
});
