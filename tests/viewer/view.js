// Open an aerograsp recording in a Foxglove-type web viewer (Lichtblick's web build, served on
// localhost) as a user would: import a layout from a file through the Layouts tab, open the
// recording as a local file, look at it, then seek to a moment of the flight and look again.
// Headless Chromium (Debian's) through playwright-core; README "Seen in Lichtblick".
//
//   node view.js VIEWER_URL RECORDING_PATH LAYOUT_PATH OUT_PREFIX [SEEK_FRACTION]
//
// RECORDING_PATH and LAYOUT_PATH are paths on the viewer's server (the page fetches them).
// Writes OUT_PREFIX-open.png and OUT_PREFIX-seek.png. Exits 1 when the viewer reports a
// problem with the recording (a channel it cannot read, say) or the layout does not load.
const { chromium } = require('playwright-core');

const [viewer, recording, layout, out, seekArg] = process.argv.slice(2);
if (!out) {
  console.error('usage: node view.js VIEWER_URL RECORDING_PATH LAYOUT_PATH OUT_PREFIX [SEEK_FRACTION]');
  process.exit(2);
}
const seek = seekArg === undefined ? 0.4 : Number(seekArg);

(async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    // This machine's network is closed: no background connections. SwiftShader draws WebGL.
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      '--use-gl=angle', '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  });
  const problems = [];
  const page = await browser.newPage({ viewport: { width: 1920, height: 1200 } });
  page.on('pageerror', (e) => problems.push(`page error: ${e}`));
  page.on('console', (m) => {
    if (m.type() === 'error' && /problem/i.test(m.text())) problems.push(m.text().slice(0, 400));
  });
  await page.goto(viewer, { waitUntil: 'load' });
  await page.waitForSelector('[data-testid="AppMenuButton"]', { timeout: 60000 });
  await page.waitForTimeout(1500);
  await page.keyboard.press('Escape');

  // The file picker a person would use: the server's file goes into the origin-private file
  // system and the app gets a real FileSystemFileHandle of it (the app stores handles for its
  // recent files, which a stand-in object would not survive).
  const pick = (url, name) => page.evaluate(async ([url, name]) => {
    const response = await fetch(url);
    if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
    const dir = await navigator.storage.getDirectory();
    const handle = await dir.getFileHandle(name, { create: true });
    const w = await handle.createWritable();
    await w.write(await response.blob());
    await w.close();
    window.showOpenFilePicker = async () => [handle];
  }, [url, name]);

  const layoutName = layout.split('/').pop();
  await pick(layout, layoutName);
  await page.getByRole('tab', { name: 'Layouts' }).click();
  await page.getByText('Import from file…').click();
  await page.getByText(layoutName.replace(/\.json$/, ''), { exact: true }).waitFor({ timeout: 20000 });

  const name = recording.split('/').pop();
  await pick(recording, name);
  await page.click('[data-testid="AppMenuButton"]');
  await page.hover('[data-testid="app-menu-file"]');
  await page.click('[data-testid="menu-item-open-local-file"]');
  await page.getByText(name, { exact: true }).first().waitFor({ timeout: 30000 });
  await page.waitForTimeout(15000); // the plots preload the whole file
  await page.screenshot({ path: `${out}-open.png` });

  // The time bar spans the window's width just above the playback controls.
  const vp = page.viewportSize();
  await page.mouse.click(12 + seek * (vp.width - 24), vp.height - 56);
  await page.waitForTimeout(5000);
  await page.screenshot({ path: `${out}-seek.png` });
  await browser.close();
  if (problems.length > 0) {
    console.error(problems.join('\n'));
    process.exit(1);
  }
  console.log(`wrote ${out}-open.png and ${out}-seek.png; the viewer reported no problem`);
})().catch((e) => {
  console.error(e);
  process.exit(1);
});
