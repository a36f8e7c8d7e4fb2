// Real-time factor of the whole reconstruction (conditioning + scaling + simulation) in the
// wasm build under Node, on the synthetic throw. Usage: node scripts/bench-throw-wasm.cjs
// PKG_DIR [SECONDS] (PKG_DIR from wasm-bindgen --target nodejs).
const { resolve } = require('node:path');
const core = require(resolve(process.argv[2], 'markerspace.js'));
const seconds = Number(process.argv[3] || 10);
for (const variant of ['default', 'paper']) {
  const s = core.benchThrow(seconds, variant);
  const c = s.step_cost;
  console.log(
    `wasm (Node ${process.version}) ${variant}: ${s.duration_s.toFixed(1)} s in ${s.wall_s.toFixed(3)} s: ` +
      `${s.realtime_factor.toFixed(1)}× real time, ${c.steps} steps; µs/step: kinematics ${c.kinematics_us.toFixed(1)}, ` +
      `CRBA+LTDL ${c.crba_factor_us.toFixed(1)}, Jacobians ${c.jacobians_us.toFixed(1)}, control ${c.control_us.toFixed(1)}, ` +
      `integration ${c.integration_us.toFixed(1)}; RMS ${s.rms_mm.toFixed(2)} mm, max ${s.max_mm.toFixed(2)} mm`,
  );
}
