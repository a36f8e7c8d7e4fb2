// The 3D view in the page, with WebGPU (flag on) and on the WebGL2 fallback: after the demo
// the canvas is not blank, the backend is shown, playing changes the image, clicking a
// pelvis marker selects it; screenshots in target/e2e/.
import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { launch, openPage, shots, startServer } from './harness.mjs';

let server;
before(async () => { server = await startServer(); });
after(async () => { await server?.stop(); });

/** Mean and variance of the canvas's luminance, read right after a draw. */
async function canvasStats(page) {
  return page.evaluate(() => {
    const v = window.markerspace.view();
    v.drawNow();
    const src = v.canvas;
    const c = document.createElement('canvas');
    c.width = src.width; c.height = src.height;
    const g = c.getContext('2d');
    g.drawImage(src, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let sum = 0, sq = 0, n = 0, hash = 0;
    for (let i = 0; i < d.length; i += 4) {
      const y = 0.3 * d[i] + 0.59 * d[i + 1] + 0.11 * d[i + 2];
      sum += y; sq += y * y; n++;
      hash = (hash * 31 + d[i] + 7 * d[i + 1] + 13 * d[i + 2]) % 1000000007;
    }
    const mean = sum / n;
    return { mean, variance: sq / n - mean * mean, hash, w: c.width, h: c.height };
  });
}

for (const { name, webgpu, backend } of [
  { name: 'WebGPU', webgpu: true, backend: 'WebGPU' },
  { name: 'WebGL2 fallback', webgpu: false, backend: 'WebGL2' },
]) {
  describe(`3D view (${name})`, () => {
    let browser;
    before(async () => { browser = await launch({ webgpu }); });
    after(async () => { await browser?.close(); });

    test('draws the skeleton, plays, and picks the pelvis marker', { timeout: 180_000 }, async () => {
      const { page, problems } = await openPage(browser, server.url);
      await page.waitForFunction(() => /\d/.test(document.querySelector('[data-testid="summary-rms-mm"]').textContent), null, { timeout: 60_000 });
      await page.waitForFunction(() => !/starting/.test(document.querySelector('[data-testid="view-backend"]').textContent), null, { timeout: 30_000 });
      assert.match(await page.getByTestId('view-backend').textContent(), new RegExp(`^${backend}`));
      assert.equal(await page.getByTestId('graphics').textContent(), backend);
      await page.evaluate(() => { window.markerspace.setPlaying(false); window.markerspace.setFrame(0); window.markerspace.view().fit(); });
      const a = await canvasStats(page);
      assert.ok(a.variance > 50, `the canvas looks blank (luminance variance ${a.variance.toFixed(1)})`);
      await page.screenshot({ path: `${shots}/view-${webgpu ? 'webgpu' : 'webgl2'}-frame0.png` });
      // Playing moves the skeleton.
      await page.getByTestId('play').click();
      await page.waitForTimeout(600);
      // A software rasteriser on a busy machine may not have drawn a frame yet after 600 ms
      // (CI once saw frame 0 there): wait for the first one (up to 10 s) before pausing.
      await page.waitForFunction(() => !/frame 0$/.test(document.querySelector('[data-testid="time"]').textContent), null, { timeout: 10_000 }).catch(() => {});
      await page.getByTestId('play').click();
      const frame = await page.getByTestId('time').textContent();
      assert.doesNotMatch(frame, /frame 0$/, 'playback advanced');
      const b = await canvasStats(page);
      assert.notEqual(a.hash, b.hash, 'the image changed while playing');
      await page.screenshot({ path: `${shots}/view-${webgpu ? 'webgpu' : 'webgl2'}-playing.png` });
      // Click the pelvis: the marker on screen nearest the LASI marker's position.
      await page.evaluate(() => { window.markerspace.setFrame(0); });
      const target = await page.evaluate(() => {
        const r = window.markerspace.state.results;
        const k = r.markerNames.indexOf('LASI');
        const p = window.markerspace.view().markerOnScreen(k);
        const box = document.querySelector('[data-testid="view"]').getBoundingClientRect();
        return p && { x: box.left + p.x, y: box.top + p.y };
      });
      assert.ok(target, 'LASI is on screen');
      await page.mouse.click(target.x, target.y);
      const picked = await page.getByTestId('marker-pick').inputValue();
      assert.ok(['LASI', 'RASI', 'LPSI', 'RPSI', 'SACR'].includes(picked), `clicking the pelvis picked ${picked}`);
      // The label follows on the next drawn frame.
      await page.waitForFunction((name) => {
        const el = document.querySelector('[data-testid="view-label"]');
        return !el.hidden && el.textContent.startsWith(`${name} `);
      }, picked, { timeout: 10_000 });
      assert.match(await page.getByTestId('view-label').textContent(), new RegExp(`^${picked} \\d+\\.\\d mm`));
      // Presets and zoom redraw without errors; PNG export downloads an image.
      for (const p of ['front', 'side', 'top']) await page.locator(`[data-preset="${p}"]`).click();
      await page.mouse.move(target.x, target.y);
      await page.mouse.wheel(0, -300);
      const [download] = await Promise.all([page.waitForEvent('download'), page.getByTestId('view-png').click()]);
      assert.match(download.suggestedFilename(), /^demo_throw_view_\d{5}\.png$/);
      await page.screenshot({ path: `${shots}/view-${webgpu ? 'webgpu' : 'webgl2'}-picked.png` });
      if (!webgpu) {
        // WebM of the playback: 2.5 s at 2×.
        await page.getByTestId('speed').selectOption('2');
        const [video] = await Promise.all([
          page.waitForEvent('download', { timeout: 60_000 }),
          page.getByTestId('view-webm').click(),
        ]);
        assert.equal(video.suggestedFilename(), 'demo_throw_view.webm');
        const path = `${shots}/view.webm`;
        await video.saveAs(path);
        const head = readFileSync(path).subarray(0, 4);
        assert.deepEqual([...head], [0x1a, 0x45, 0xdf, 0xa3], 'a WebM (EBML) file');
        await page.getByTestId('speed').selectOption('1');
      }
      // Frame rate while playing (software rendering here: SwiftShader on 2 CPU cores).
      const fps = await page.evaluate(async () => {
        const m = window.markerspace;
        let frames = 0;
        const t0 = performance.now();
        await new Promise((done) => {
          const step = () => {
            m.setFrame((frames * 2) % m.state.results.frames);
            m.view().drawNow();
            frames++;
            if (performance.now() - t0 < 2000) requestAnimationFrame(step); else done();
          };
          requestAnimationFrame(step);
        });
        const rate = frames / ((performance.now() - t0) / 1000);
        // The page's own cost of one frame (scene build, upload, draw calls), without waiting
        // for the (software) GPU.
        const t1 = performance.now();
        for (let i = 0; i < 30; i++) m.view().drawNow();
        return { rate, cpu: (performance.now() - t1) / 30 };
      });
      console.log(`# 3D view (${name}, software rendering): ${fps.rate.toFixed(0)} frames/s while stepping through frames; ${fps.cpu.toFixed(2)} ms of main-thread work per drawn frame`);
      if (!webgpu) {
        // Context loss: the view rebuilds itself and draws again.
        const lost = await page.evaluate(async () => {
          const c = window.markerspace.view().canvas;
          const ext = c.getContext('webgl2')?.getExtension('WEBGL_lose_context');
          if (!ext) return false;
          ext.loseContext();
          await new Promise((r) => setTimeout(r, 200));
          ext.restoreContext();
          for (let i = 0; i < 100 && !/^WebGL2/.test(document.querySelector('[data-testid="view-backend"]').textContent); i++) {
            await new Promise((r) => setTimeout(r, 50));
          }
          await new Promise((r) => setTimeout(r, 300));
          return true;
        });
        assert.ok(lost, 'WEBGL_lose_context is available');
        const c = await canvasStats(page);
        assert.ok(c.variance > 50, `after a lost context the view is blank (variance ${c.variance.toFixed(1)})`);
      }
      assert.deepEqual(problems, [], 'console errors');
      await page.close();
    });
  });
}
