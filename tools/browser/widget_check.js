// A real-browser check of the notebook widgets (not part of `make test`: it needs Chromium and npm).
//
//   apt-get install -y chromium && (cd tools/browser && npm install playwright-core@1)
//   tools/browser/check.sh
//
// check.sh starts JupyterLab from the project's venv on a scratch notebook that shows the S1
// panel; this script runs the cell in headless Chromium, moves the alpha slider and checks that
// the panel's figure is redrawn. Screenshots: tools/browser/before.png, after.png (not committed).
const { chromium } = require('playwright-core');
(async () => {
  const browser = await chromium.launch({ executablePath: '/usr/bin/chromium',
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'] });
  const page = await browser.newPage({ viewport: { width: 1400, height: 1100 } });
  await page.goto('http://127.0.0.1:8899/lab/tree/panel.ipynb?token=tok123');
  await page.waitForSelector('.jp-Notebook .jp-Cell', { timeout: 60000 });
  await page.waitForTimeout(4000);
  await page.click('.jp-Notebook .jp-Cell .jp-InputArea-editor');
  await page.keyboard.press('Shift+Enter');
  await page.waitForSelector('.widget-slider', { timeout: 90000 });
  await page.waitForSelector('.jp-OutputArea img', { timeout: 90000 });
  await page.waitForTimeout(2000);
  const before = await page.$eval('.widget-output img, .jp-OutputArea img', im => im.src.length + ':' + im.src.slice(-40));
  const labels = await page.$$eval('.widget-slider .widget-label', els => els.map(e => e.textContent));
  console.log('sliders:', JSON.stringify(labels));
  await page.screenshot({ path: __dirname + '/before.png' });
  // move the first slider: focus its handle and press the right arrow a few times
  const handle = await page.$('.widget-slider .noUi-handle');
  await handle.focus();
  for (let i = 0; i < 5; i++) await page.keyboard.press('ArrowRight');
  await page.waitForTimeout(6000);
  const after = await page.$eval('.widget-output img, .jp-OutputArea img', im => im.src.length + ':' + im.src.slice(-40));
  const readouts = await page.$$eval('.widget-readout', els => els.map(e => e.textContent));
  console.log('readouts after:', JSON.stringify(readouts));
  console.log('image changed:', before !== after);
  if (before === after) { console.error('FAILED: the figure did not change'); process.exit(1); }
  await page.screenshot({ path: __dirname + '/after.png' });
  await browser.close();
})().catch(e => { console.error('FAILED', e.message); process.exit(1); });
