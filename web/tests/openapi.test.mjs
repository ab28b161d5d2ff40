// The browser's wire types (web/api/openapi.d.ts, which web/types.js names) are what
// openapi-typescript makes of the committed OpenAPI document, so that a document changed without
// the types, or types edited by hand, fail here. server/app/tests/openapi_document.rs holds the
// document to the server; scripts/web-types writes both again.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawnSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { fileURLToPath } from 'node:url';

const cli = fileURLToPath(new URL('node_modules/openapi-typescript/bin/cli.js', import.meta.url));
const documentPath = fileURLToPath(new URL('../api/openapi.json', import.meta.url));
const committedPath = fileURLToPath(new URL('../api/openapi.d.ts', import.meta.url));

test('the committed wire types are what openapi-typescript makes of the committed document', () => {
  assert.ok(existsSync(cli), `openapi-typescript is not installed (${cli}): run \`npm ci --prefix web/tests\` from the repository root`);
  const dir = mkdtempSync(join(tmpdir(), 'attune-openapi-'));
  try {
    const out = join(dir, 'openapi.d.ts');
    // scripts/web-types's command; the scratch folder as the working directory, so that no
    // Redocly configuration of the caller's changes what is generated
    const run = spawnSync(process.execPath, [cli, documentPath, '--empty-objects-unknown', '--output', out], { cwd: dir, encoding: 'utf8' });
    assert.equal(run.error, undefined, `could not run openapi-typescript: ${run.error}`);
    assert.equal(run.status, 0, `openapi-typescript failed:\n${run.stdout}${run.stderr}`);
    const generated = readFileSync(out, 'utf8');
    const committed = readFileSync(committedPath, 'utf8');
    if (generated === committed) return;
    const [g, c] = [generated.split('\n'), committed.split('\n')];
    const line = g.findIndex((text, i) => text !== c[i]);
    const at = line === -1 ? c.length : line;
    assert.fail(`web/api/openapi.d.ts is not what openapi-typescript makes of web/api/openapi.json: run scripts/web-types and commit what it writes. `
      + `The first difference is at line ${at + 1}:\n  committed: ${c[at] ?? '(the file ends)'}\n  generated: ${g[at] ?? '(the output ends)'}`);
  } finally {
    rmSync(dir, { recursive: true, force: true });
  }
});
