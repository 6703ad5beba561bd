// The viewer in a real browser (ctest label `browser`): writes a small synthetic scene with class-prior
// predictions, runs `cvtocc view`, opens the page in headless Chromium (Debian's, driven by playwright-core),
// and checks the screenshots: the canvas is not blank, the colour of every class that shows from above
// appears, and a class hidden through the legend's own checkbox disappears while the others stay.
//   node viewer_browser_test.mjs CVTOCC_BINARY SOURCE_DIR WORK_DIR
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

import { launchChromium, requireWeb } from '../../src/cvtocc/viz/web/headless_chromium.mjs';

const [cvtocc, sourceDir, work] = process.argv.slice(2);
if (!cvtocc || !sourceDir || !work) {
  console.error('usage: node viewer_browser_test.mjs CVTOCC_BINARY SOURCE_DIR WORK_DIR');
  process.exit(2);
}
const { PNG } = requireWeb('pngjs');

function fail(message) {
  console.error('FAIL: ' + message);
  process.exit(1);
}
function run(...args) {
  execFileSync(cvtocc, args, { stdio: ['ignore', 'inherit', 'inherit'] });
}

fs.rmSync(work, { recursive: true, force: true });
fs.mkdirSync(work, { recursive: true });
const data = path.join(work, 'data'), prior = path.join(work, 'prior'), viewer = path.join(work, 'viewer');
const config = path.join(sourceDir, 'configs/tiny/cvtocc.yaml');
run('synth', '--preset', 'tiny', '--scenes', '2', '--val-scenes', '1', '--frames', '3', '--out', data, '--force',
    '--log-level', 'warn');
run('baseline', '--config', config, '--data', data, '--out', prior, '--fit-split', 'train', '--split', 'val',
    '--log-level', 'warn');
run('view', '--config', config, '--data', data, '--pred-dir', prior, '--out', viewer, '--method', 'class prior');

// The page's data, read independently of the page: the classes whose voxels show from straight above.
const text = fs.readFileSync(path.join(viewer, 'data.js'), 'utf8');
const json = JSON.parse(text.slice(text.indexOf('{'), text.lastIndexOf('}') + 1));
const [X, Y, Z] = json.grid.dims;
function words(b64) {
  const buf = Buffer.from(b64, 'base64');
  const out = [];
  for (let n = 0; n < buf.length; n += 4) out.push(buf.readUInt32LE(n));
  return out;
}
function topClasses(b64) {
  const top = new Map();  // column -> [k, class] of its highest observed voxel
  for (const w of words(b64)) {
    if (((w >> 5) & 1) === 0) continue;  // unobserved voxels are hidden by default
    const linear = w >>> 6, k = linear % Z, column = Math.floor(linear / Z);
    if (!top.has(column) || top.get(column)[0] < k) top.set(column, [k, w & 31]);
  }
  const columns = new Map();
  for (const [, [, cls]] of top) columns.set(cls, (columns.get(cls) || 0) + 1);
  return columns;
}
const expected = [...topClasses(json.frames[0].gt)].filter(([, n]) => n >= 10).map(([cls]) => cls);
if (expected.length < 2) fail(`the test scene shows fewer than two classes from above (${expected})`);
const rgb = (cls) => {
  const h = json.classes[cls].color;
  return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16));
};

const browser = await launchChromium();
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  // The page's own view: side by side with the default chase camera (the README's picture).
  await page.goto(pathToFileURL(path.join(viewer, 'index.html')).href);
  await page.waitForSelector('body[data-ready="1"]', { timeout: 30000 });
  await page.screenshot({ path: path.join(work, 'viewer_side_by_side.png') });
  // Ground truth alone, from above, without the ego and frusta.
  await page.goto(pathToFileURL(path.join(viewer, 'index.html')).href + '?mode=gt&view=top&frusta=0');
  await page.waitForSelector('body[data-ready="1"]', { timeout: 30000 });
  if (errors.length) fail('the page threw: ' + errors.join('; '));

  // Pixels of the canvas above the image strip, counted per class colour (a top face shows it exactly).
  async function countColours(file) {
    const box = await page.evaluate(() => {
      const c = document.getElementById('canvas').getBoundingClientRect();
      const strip = document.getElementById('images').getBoundingClientRect();
      return { x: c.x, y: c.y, width: c.width, height: Math.min(c.height, strip.y - c.y) };
    });
    const png = PNG.sync.read(await page.screenshot({ path: file, clip: box }));
    const counts = new Map(json.classes.map((_, cls) => [cls, 0]));
    const distinct = new Set();
    let background = 0;
    for (let p = 0; p < png.width * png.height; ++p) {
      const r = png.data[4 * p], g = png.data[4 * p + 1], b = png.data[4 * p + 2];
      distinct.add((r << 16) | (g << 8) | b);
      if (Math.abs(r - 0x1e) <= 2 && Math.abs(g - 0x21) <= 2 && Math.abs(b - 0x26) <= 2) background += 1;
      for (const [cls] of counts) {
        const [cr, cg, cb] = rgb(cls);
        if (Math.abs(r - cr) <= 2 && Math.abs(g - cg) <= 2 && Math.abs(b - cb) <= 2) counts.set(cls, counts.get(cls) + 1);
      }
    }
    return { counts, distinct: distinct.size, background, pixels: png.width * png.height };
  }

  const before = await countColours(path.join(work, 'viewer_top.png'));
  if (before.background > 0.98 * before.pixels || before.distinct < 5) {
    fail(`the canvas is blank (${before.distinct} colours, ${before.background} of ${before.pixels} pixels background)`);
  }
  for (const cls of expected) {
    if (before.counts.get(cls) < 10) fail(`class ${json.classes[cls].name} (${json.classes[cls].color}) does not appear`);
  }
  // Hide the class with the most pixels through the legend, as a user would.
  const hidden = expected.reduce((a, b) => (before.counts.get(a) >= before.counts.get(b) ? a : b));
  const renders = Number(await page.getAttribute('body', 'data-renders'));
  await page.click(`#class-${hidden}`);
  await page.waitForFunction((n) => Number(document.body.dataset.renders) > n, renders, { timeout: 10000 });
  const after = await countColours(path.join(work, 'viewer_top_hidden.png'));
  if (errors.length) fail('the page threw: ' + errors.join('; '));
  if (after.counts.get(hidden) > 2) {
    fail(`${json.classes[hidden].name} still shows ${after.counts.get(hidden)} pixels after its toggle`);
  }
  const kept = expected.filter((c) => c !== hidden);
  for (const cls of kept) {
    if (after.counts.get(cls) < 10) fail(`${json.classes[cls].name} vanished when ${json.classes[hidden].name} was hidden`);
  }
  const names = (list) => list.map((c) => `${json.classes[c].name} ${before.counts.get(c)} px`).join(', ');
  console.log(`viewer: ${names(expected)}; hid ${json.classes[hidden].name} (${before.counts.get(hidden)} -> ` +
              `${after.counts.get(hidden)} px), the others stayed; screenshots in ${work}`);
} finally {
  await browser.close();
}
