// A small static server for the app: serves index.html and www/ from the repository root on
// 127.0.0.1 only. Usage: node scripts/serve.mjs [--port N] (N = 0 picks a free port; default
// $PORT or 8080, falling back to a free port when that one is taken). Prints the URL.
import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = resolve(fileURLToPath(new URL('..', import.meta.url)));
const allowed = [join(root, 'index.html'), join(root, 'www') + sep];

const types = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.json': 'application/json; charset=utf-8',
  '.wasm': 'application/wasm',
  '.png': 'image/png',
  '.svg': 'image/svg+xml',
  '.c3d': 'application/octet-stream',
};

// Patient data stays on this machine: the page may talk to nothing but this server.
const headers = {
  'Content-Security-Policy': [
    "default-src 'self'",
    "script-src 'self' 'wasm-unsafe-eval'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "worker-src 'self' blob:",
    "connect-src 'self'",
  ].join('; '),
  'X-Content-Type-Options': 'nosniff',
  'Cache-Control': 'no-cache',
};

async function handle(req, res) {
  if (req.method !== 'GET' && req.method !== 'HEAD') {
    res.writeHead(405, { Allow: 'GET, HEAD' }).end();
    return;
  }
  let path;
  try {
    path = decodeURIComponent(new URL(req.url, 'http://localhost').pathname);
  } catch {
    res.writeHead(400).end('bad request');
    return;
  }
  if (path === '/') path = '/index.html';
  const file = normalize(join(root, path));
  if (!allowed.some((a) => file === a || (a.endsWith(sep) && file.startsWith(a)))) {
    res.writeHead(404, headers).end('not found');
    return;
  }
  try {
    if (!(await stat(file)).isFile()) throw new Error('not a file');
    const body = await readFile(file);
    res.writeHead(200, {
      ...headers,
      'Content-Type': types[extname(file)] || 'application/octet-stream',
      'Content-Length': body.length,
    });
    res.end(req.method === 'HEAD' ? undefined : body);
  } catch {
    res.writeHead(404, headers).end('not found');
  }
}

function listen(port) {
  return new Promise((ok, fail) => {
    const server = createServer((req, res) => {
      handle(req, res).catch(() => res.writeHead(500).end());
    });
    server.once('error', fail);
    server.listen(port, '127.0.0.1', () => ok(server));
  });
}

const argIndex = process.argv.indexOf('--port');
const requested = Number(argIndex > 0 ? process.argv[argIndex + 1] : (process.env.PORT ?? 8080));
if (!Number.isInteger(requested) || requested < 0 || requested > 65535) {
  console.error(`markerspace: invalid port "${process.argv[argIndex + 1] ?? process.env.PORT}"`);
  process.exit(2);
}

let server;
try {
  server = await listen(requested);
} catch (err) {
  if (err.code !== 'EADDRINUSE' || requested === 0) throw err;
  console.error(`markerspace: port ${requested} is in use; picking a free one`);
  server = await listen(0);
}
const { port } = server.address();
console.log(`markerspace: serving on http://127.0.0.1:${port}/`);
for (const signal of ['SIGINT', 'SIGTERM']) process.on(signal, () => server.close(() => process.exit(0)));
