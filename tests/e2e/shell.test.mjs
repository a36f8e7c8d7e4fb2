// The app shell: the page loads, the wasm core answers from a Web Worker, the graphics backend
// is detected (WebGPU when the browser offers it, WebGL2 otherwise), nothing errors and no
// request leaves the local server.
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { foreignRequests, launch, openPage, shots, startServer, root } from './harness.mjs';

const cargoVersion = readFileSync(`${root}Cargo.toml`, 'utf8').match(/^version = "([^"]+)"/m)[1];

let server;
before(async () => { server = await startServer(); });
after(async () => { await server?.stop(); });

for (const { name, webgpu, backend } of [
  { name: 'WebGPU', webgpu: true, backend: 'WebGPU' },
  { name: 'WebGL2 fallback', webgpu: false, backend: 'WebGL2' },
]) {
  describe(`app shell (${name})`, () => {
    let browser;
    before(async () => { browser = await launch({ webgpu }); });
    after(async () => { await browser?.close(); });

    test('shows the core version computed in a Web Worker, with no errors and no foreign requests', { timeout: 120_000 }, async () => {
      const { page, problems, requests } = await openPage(browser, server.url);
      const version = page.getByTestId('core-version');
      await page.waitForFunction(
        () => !/starting/.test(document.querySelector('[data-testid="core-version"]').textContent),
        null, { timeout: 30_000 },
      );
      assert.equal(await version.textContent(), `${cargoVersion} (wasm32, release)`);
      assert.equal(await page.getByTestId('core-where').textContent(), 'Web Worker');
      assert.equal(await page.getByTestId('error').isHidden(), true, 'no error banner');

      await page.waitForFunction(
        () => !/detecting/.test(document.querySelector('[data-testid="graphics"]').textContent),
        null, { timeout: 30_000 },
      );
      assert.equal(await page.getByTestId('graphics').textContent(), backend);

      const file = `${shots}/shell-${webgpu ? 'webgpu' : 'webgl2'}.png`;
      await page.screenshot({ path: file });
      assert.deepEqual(problems, [], 'console errors');
      assert.ok(requests.some((r) => r.endsWith('.wasm')), 'the wasm core was fetched');
      assert.deepEqual(foreignRequests(requests, server.url), [], 'requests to other hosts');
      await page.close();
    });
  });
}

test('the server refuses paths outside the app', async () => {
  const local = await startServer();
  try {
    for (const path of ['/Cargo.toml', '/../../etc/passwd', '/%2e%2e/Cargo.toml', '/scripts/serve.mjs']) {
      const res = await fetch(local.url.replace(/\/$/, '') + path);
      assert.equal(res.status, 404, path);
    }
    const page = await fetch(local.url);
    assert.equal(page.status, 200);
    assert.match(page.headers.get('content-security-policy'), /connect-src 'self'/);
  } finally {
    await local.stop();
  }
});
