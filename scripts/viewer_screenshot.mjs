// A screenshot of a viewer folder that `cvtocc view` wrote, in headless Chromium (the README's picture:
// node scripts/viewer_screenshot.mjs work_dirs/demo/viewer docs/viewer.png). Needs scripts/install-deps.sh's
// Chromium and the npm packages of src/cvtocc/viz/web.
//   node scripts/viewer_screenshot.mjs VIEWER_DIR OUT.png [QUERY, e.g. "frame=10&mode=side"]
import path from 'node:path';
import { pathToFileURL } from 'node:url';

import { launchChromium } from '../src/cvtocc/viz/web/headless_chromium.mjs';

const [viewer, out, query = ''] = process.argv.slice(2);
if (!viewer || !out) {
  console.error('usage: node scripts/viewer_screenshot.mjs VIEWER_DIR OUT.png [QUERY]');
  process.exit(2);
}
const browser = await launchChromium();
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  await page.goto(pathToFileURL(path.resolve(viewer, 'index.html')).href + (query ? '?' + query : ''));
  await page.waitForSelector('body[data-ready="1"]', { timeout: 60000 });
  await page.waitForTimeout(500);  // the camera images
  if (errors.length) throw new Error('the page threw: ' + errors.join('; '));
  await page.screenshot({ path: out });
  console.log(`wrote ${out}`);
} finally {
  await browser.close();
}
