// Drives the fluidrec editor in headless Chromium (Debian's /usr/bin/chromium through
// playwright-core). Run by `browser_end_to_end` in cli/tests/serve.rs:
//   node editor.mjs PLAN.json
// PLAN: { url, chromium, screenshot, feature: {x, y, radius}, area: {x, y, radius},
//         latency: [{x, y}, …] }. Prints one JSON line of results on stdout; fails (exit 1)
// on any page error or timeout.
import { chromium } from 'playwright-core';
import fs from 'node:fs';

const plan = JSON.parse(fs.readFileSync(process.argv[2], 'utf8'));
const T = 20000;

const browser = await chromium.launch({
  executablePath: plan.chromium,
  headless: true,
  args: [
    '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
  ],
  // playwright starts chromium with a fresh temporary --user-data-dir of its own.
});
const pageErrors = [];
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 1100 } });
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => { if (m.type() === 'error') pageErrors.push(m.text()); });
  await page.goto(plan.url);
  await page.waitForFunction(() => window.fluidrecEditor && window.fluidrecEditor.ready, null, { timeout: T });

  const setRange = (sel, value) => page.$eval(sel, (el, v) => {
    el.value = String(v);
    el.dispatchEvent(new Event('input', { bubbles: true }));
  }, value);
  const counts = () => page.evaluate(() => ({ ...window.fluidrecEditor.counts, errors: window.fluidrecEditor.errors.length }));
  const clickAt = async (side, x, y) => {
    const p = await page.evaluate(([s, x, y]) => window.fluidrecEditor.toClient(s, x, y), [side, x, y]);
    await page.mouse.click(p.x, p.y);
  };
  const waitFor = async (kind, before) => {
    await page.waitForFunction(([k, n, e]) => {
      const ed = window.fluidrecEditor;
      return ed.counts[k] > n || ed.errors.length > e;
    }, [kind, before[kind], before.errors], { timeout: T });
    const errors = await page.evaluate(() => window.fluidrecEditor.errors);
    if (errors.length > before.errors) throw new Error(`the page reported: ${errors.slice(before.errors).join('; ')}`);
  };
  const select = async (x, y) => {
    const before = await counts();
    await clickAt('a', x, y);
    await waitFor('select', before);
    return page.evaluate(() => {
      const s = window.fluidrecEditor.lastSelect;
      return { click: s.click, count: s.count, highlighted: s.highlighted, shown: s.shown,
        serverMs: s.serverMs, roundTripMs: s.roundTripMs, feedbackMs: s.feedbackMs };
    });
  };

  // Feature S: latency clicks around it, then the click whose selection is checked.
  await setRange('#radius-a', plan.feature.radius);
  const latency = [];
  for (const c of plan.latency) latency.push(await select(c.x, c.y));
  const feature = await select(plan.feature.x, plan.feature.y);
  const shownText = await page.textContent('#sel-count');

  // Area M on the second scene, with the live preview.
  await page.selectOption('#scene-b', String(plan.area.scene));
  await setRange('#radius-b', plan.area.radius);
  let before = await counts();
  await clickAt('b', plan.area.x, plan.area.y);
  await waitFor('preview', before);
  const preview = await page.evaluate(() => {
    const p = window.fluidrecEditor.lastPreview;
    return { area: p.request.area, placement: p.request.placement, fused: p.answer.fused,
      areaCount: p.answer.area_count, maxZeta: p.answer.max_zeta, frame: p.answer.frame,
      serverMs: p.answer.millis, feedbackMs: p.feedbackMs };
  });

  // Play a few frames (the preview follows), then pause.
  await page.click('#play');
  await page.waitForFunction(() => window.fluidrecEditor.state.t >= 2, null, { timeout: T });
  await page.click('#play');
  await page.waitForFunction(() => !window.fluidrecEditor.state.playing, null, { timeout: T });
  await page.$eval('#frame', (el) => { el.value = '0'; el.dispatchEvent(new Event('input', { bubbles: true })); });
  before = await counts();
  await page.waitForFunction(([n]) => window.fluidrecEditor.counts.preview > n
    && window.fluidrecEditor.lastPreview.answer.frame === 0, [before.preview - 1], { timeout: T });

  // Apply (saves the feature first), then write the batch file.
  await page.click('#apply');
  await page.waitForFunction(() => window.fluidrecEditor.lastApply || window.fluidrecEditor.errors.length, null, { timeout: T });
  const apply = await page.evaluate(() => window.fluidrecEditor.lastApply);
  if (!apply) throw new Error(`apply failed: ${await page.evaluate(() => window.fluidrecEditor.errors.join('; '))}`);
  await page.click('#export');
  await page.waitForFunction(() => window.fluidrecEditor.lastExport || window.fluidrecEditor.errors.length, null, { timeout: T });
  const exported = await page.evaluate(() => window.fluidrecEditor.lastExport);
  if (!exported) throw new Error(`export failed: ${await page.evaluate(() => window.fluidrecEditor.errors.join('; '))}`);
  const saved = await page.evaluate(() => window.fluidrecEditor.lastSave);

  await page.screenshot({ path: plan.screenshot, fullPage: true });
  if (pageErrors.length) throw new Error(`page errors: ${pageErrors.join('; ')}`);
  console.log(JSON.stringify({ latency, feature, shownText, preview, saved, apply, export: { out: exported.out, ops: exported.ops } }));
} finally {
  await browser.close();
}
