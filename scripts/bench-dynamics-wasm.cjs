// Per-call cost (µs) of the rigid-body algorithms in the wasm build under Node.
// Usage: node scripts/bench-dynamics-wasm.cjs PKG_DIR (from wasm-bindgen --target nodejs)
const { resolve } = require('node:path');
const core = require(resolve(process.argv[2], 'markerspace.js'));
for (const variant of ['default', 'paper']) {
  const b = new core.DynamicsBench(variant);
  const out = [];
  for (const alg of ['rnea', 'crba', 'crba_ltdl', 'jacobians', 'forward']) {
    b.run(alg, 500);
    let best = Infinity;
    for (let r = 0; r < 5; r++) {
      const t = performance.now();
      b.run(alg, 5000);
      best = Math.min(best, ((performance.now() - t) / 5000) * 1000);
    }
    out.push(`${alg} ${best.toFixed(2)} µs`);
  }
  console.log(`wasm (Node ${process.version}) ${variant} nv ${b.nv()}: ${out.join(' | ')}`);
}
