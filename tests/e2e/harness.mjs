// Shared set-up for the end-to-end tests: the app's own server on a free port, and Debian's
// Chromium driven by playwright-core, launched with or without WebGPU.
import { spawn } from 'node:child_process';
import { mkdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

export const root = fileURLToPath(new URL('../..', import.meta.url));
export const shots = `${root}target/e2e`;
mkdirSync(shots, { recursive: true });

/** Start `scripts/serve.mjs` on a free port; resolves to { url, stop }. */
export function startServer() {
  return new Promise((resolve, reject) => {
    const child = spawn(process.execPath, ['scripts/serve.mjs', '--port', '0'], {
      cwd: root,
      stdio: ['ignore', 'pipe', 'inherit'],
    });
    let out = '';
    const timer = setTimeout(() => {
      child.kill();
      reject(new Error(`server did not print its URL within 10 s (got: ${out})`));
    }, 10_000);
    child.once('exit', (code) => reject(new Error(`server exited with ${code}: ${out}`)));
    child.stdout.on('data', (chunk) => {
      out += chunk;
      const m = out.match(/serving on (http:\/\/127\.0\.0\.1:\d+\/)/);
      if (m) {
        clearTimeout(timer);
        child.removeAllListeners('exit');
        resolve({
          url: m[1],
          stop: () => new Promise((done) => {
            if (child.exitCode !== null) return done();
            child.once('exit', () => done());
            child.kill('SIGTERM');
          }),
        });
      }
    });
  });
}

const baseArgs = [
  '--headless', '--no-sandbox', '--no-first-run', '--disable-background-networking',
  '--disable-component-update', '--disable-sync',
  // Software Vulkan (SwiftShader) under ANGLE: WebGL2 always, WebGPU with the flag below.
  '--enable-features=Vulkan', '--use-angle=vulkan',
];

/**
 * Launch Debian's Chromium. `webgpu: true` adds --enable-unsafe-webgpu (WebGPU on SwiftShader);
 * without it requestAdapter() returns null and the app must fall back to WebGL2.
 */
export function launch({ webgpu }) {
  return chromium.launch({
    executablePath: '/usr/bin/chromium',
    headless: true,
    args: webgpu ? [...baseArgs, '--enable-unsafe-webgpu'] : baseArgs,
    env: { ...process.env, VK_ICD_FILENAMES: '/usr/lib/chromium/vk_swiftshader_icd.json' },
  });
}

/**
 * Open a page that records console errors, uncaught exceptions and every request, so that
 * tests can assert nothing went wrong and nothing left the machine.
 */
export async function openPage(browser, url) {
  const page = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  const problems = [];
  const requests = [];
  page.on('console', (msg) => { if (msg.type() === 'error') problems.push(`console: ${msg.text()}`); });
  page.on('pageerror', (err) => problems.push(`page error: ${err.message}`));
  page.on('request', (req) => requests.push(req.url()));
  // Requests made by workers reach the context, not the page.
  page.context().on('request', (req) => { if (!requests.includes(req.url())) requests.push(req.url()); });
  await page.goto(url);
  return { page, problems, requests };
}

/** Requests to anything other than the local server (data: and blob: URLs are local). */
export function foreignRequests(requests, url) {
  const origin = new URL(url).origin;
  return requests.filter((r) => !r.startsWith('data:') && !r.startsWith('blob:') && new URL(r).origin !== origin);
}
