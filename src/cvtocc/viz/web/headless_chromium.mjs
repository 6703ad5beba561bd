// Debian's Chromium, headless, with WebGL through SwiftShader, driven by the pinned playwright-core: shared by
// the viewer's browser test (tests/viewer) and scripts/viewer_screenshot.mjs. Not part of the viewer folder.
import fs from 'node:fs';
import { createRequire } from 'node:module';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
export const requireWeb = createRequire(path.join(here, 'package.json'));

export async function launchChromium() {
  const { chromium } = requireWeb('playwright-core');
  // Debian's /usr/bin/chromium is a shell wrapper around the binary; the binary itself is enough here.
  const executablePath = process.env.CHROMIUM ||
      (fs.existsSync('/usr/lib/chromium/chromium') ? '/usr/lib/chromium/chromium' : '/usr/bin/chromium');
  return chromium.launch({
    executablePath,
    args: ['--headless=new', '--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
}
