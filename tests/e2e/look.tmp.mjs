import { launch, openPage, startServer, shots } from './harness.mjs';
const server = await startServer();
const browser = await launch({ webgpu: false });
const { page, problems } = await openPage(browser, server.url);
try {
  await page.waitForFunction(() => /\d/.test(document.querySelector('[data-testid="summary-rms-mm"]').textContent), null, { timeout: 60000 });
} catch (e) { console.log('timeout', await page.getByTestId('error').textContent(), await page.getByTestId('progress-text').textContent()); }
console.log('rms', await page.getByTestId('summary-rms-mm').textContent(), await page.getByTestId('progress-text').textContent());
await page.screenshot({ path: `${shots}/look.png` });
console.log(problems);
await browser.close(); await server.stop();
