// The pages' modules import one another without a cycle. In a cycle, which module's body runs
// first depends on which one the page loads first, and a module that reads an import at the top
// level (a `const` the other has not yet run) throws; the console once had one, every panel under
// console/ importing researcher.js back for its token and study. The modules are read as files:
// an import is a line that begins with `import` or `export ... from`.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync, readdirSync, readFileSync } from 'node:fs';
import { dirname, join, relative, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const web = fileURLToPath(new URL('..', import.meta.url));
const FOLDERS = ['.', 'console', 'screens'];
const IMPORT = /^\s*(?:import|export)\s+(?:[\w*{}\s,$]*?\s+from\s+)?['"]([^'"]+)['"]/gm;

/** Every module of the pages, by its path under web/, with the modules it imports. */
function importGraph() {
  /** @type {Map<string, string[]>} */
  const graph = new Map();
  for (const folder of FOLDERS) {
    for (const name of readdirSync(join(web, folder)).filter((n) => n.endsWith('.js')).sort()) {
      const file = join(web, folder, name);
      const imports = [...readFileSync(file, 'utf8').matchAll(IMPORT)].map((m) => m[1]);
      graph.set(relative(web, file), imports.map((spec) => {
        assert.ok(spec.startsWith('./') || spec.startsWith('../'), `${relative(web, file)} imports \`${spec}\`, which a page without an import map cannot load`);
        const target = resolve(dirname(file), spec);
        assert.ok(existsSync(target), `${relative(web, file)} imports \`${spec}\`, which is not there`);
        return relative(web, target);
      }));
    }
  }
  return graph;
}

/**
 * A cycle of `graph` as the modules on it, the first one again at the end; null when there is none.
 * @param {Map<string, string[]>} graph
 * @returns {string[] | null}
 */
function findCycle(graph) {
  /** @type {Map<string, 'open' | 'done'>} */
  const seen = new Map();
  /** @type {string[]} */
  const path = [];
  /** @param {string} node @returns {string[] | null} */
  const visit = (node) => {
    if (seen.get(node) === 'done') return null;
    if (seen.get(node) === 'open') return [...path.slice(path.indexOf(node)), node];
    seen.set(node, 'open');
    path.push(node);
    for (const next of graph.get(node) ?? []) {
      const cycle = visit(next);
      if (cycle) return cycle;
    }
    path.pop();
    seen.set(node, 'done');
    return null;
  };
  for (const node of graph.keys()) {
    const cycle = visit(node);
    if (cycle) return cycle;
  }
  return null;
}

test('the cycle finder finds a cycle, and none where there is none', () => {
  assert.deepEqual(findCycle(new Map([['a', ['b']], ['b', ['c']], ['c', ['b']]])), ['b', 'c', 'b']);
  assert.deepEqual(findCycle(new Map([['a', ['a']]])), ['a', 'a']);
  assert.equal(findCycle(new Map([['a', ['b', 'c']], ['b', ['c']], ['c', []]])), null);
});

test('the import lines are read: multi-line, bare and re-exporting ones, and not JSDoc imports', () => {
  const text = "import {\n  a,\n  b as c,\n} from './x.js';\nimport './y.js';\nexport { d } from '../z.js';\n/** @import { T } from './types.js' */\n// import { e } from './no.js';\n";
  assert.deepEqual([...text.matchAll(IMPORT)].map((m) => m[1]), ['./x.js', './y.js', '../z.js']);
});

test('the pages\' modules import one another without a cycle', () => {
  const graph = importGraph();
  // the graph is the pages' real one, not an empty reading of it
  assert.ok(graph.get('researcher.js')?.includes('console/state.js'), 'researcher.js imports console/state.js');
  assert.ok(graph.get('app.js')?.includes('screens/join.js'), 'app.js imports screens/join.js');
  const cycle = findCycle(graph);
  assert.equal(cycle, null, `the modules import one another in a cycle: ${cycle?.join(' → ')}`);
});

test('no console panel imports researcher.js, which draws the page and imports the panels', () => {
  for (const [module, imports] of importGraph()) {
    if (module.startsWith('console/')) assert.ok(!imports.includes('researcher.js'), `${module} imports researcher.js`);
  }
});
