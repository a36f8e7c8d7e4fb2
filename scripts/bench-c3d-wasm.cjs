// Parse throughput of the wasm build of the C3D reader in Node (MB/s).
// Usage: node scripts/bench-c3d-wasm.cjs PKG_DIR FILE  (PKG_DIR from wasm-bindgen --target nodejs)
const { readFileSync } = require('node:fs');
const { basename, resolve } = require('node:path');
const [pkg, file] = process.argv.slice(2);
const core = require(resolve(pkg, 'markerspace.js'));
const bytes = new Uint8Array(readFileSync(file));
const mb = bytes.length / 1e6;
core.inspectC3d(bytes); // warm up
let t = performance.now();
core.inspectC3d(bytes);
const once = Math.max(performance.now() - t, 1e-3) / 1000;
const repeats = Math.min(2000, Math.max(5, Math.floor(2 / once)));
const times = [];
for (let i = 0; i < repeats; i++) {
  t = performance.now();
  core.inspectC3d(bytes);
  times.push((performance.now() - t) / 1000);
}
times.sort((a, b) => a - b);
console.log(`wasm (Node ${process.version}): ${basename(file)}: best ${(mb / times[0]).toFixed(0)} MB/s, median ${(mb / times[repeats >> 1]).toFixed(0)} MB/s over ${repeats} reads`);
