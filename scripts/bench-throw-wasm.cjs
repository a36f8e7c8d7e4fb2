// Real-time factor of the whole reconstruction (conditioning + scaling + simulation) in the
// wasm build under Node, on the synthetic throw: the fastest of REPEAT runs (default 3), as
// `markerspace bench` reports natively (the first run also pays for the engine's tiering up
// of the wasm code). Usage: node scripts/bench-throw-wasm.cjs PKG_DIR [SECONDS] [REPEAT]
// (PKG_DIR from wasm-bindgen --target nodejs).
const { resolve } = require('node:path');
const core = require(resolve(process.argv[2], 'markerspace.js'));
const seconds = Number(process.argv[3] || 10);
const repeat = Math.max(1, Number(process.argv[4] || 3));
for (const variant of ['default', 'default-every-step', 'paper']) {
  const runs = [];
  for (let i = 0; i < repeat; i++) runs.push(core.benchThrow(seconds, variant));
  const s = runs.reduce((a, b) => (b.wall_s < a.wall_s ? b : a));
  const c = s.step_cost;
  const all = runs.map((r) => r.realtime_factor.toFixed(1) + '×').join(', ');
  console.log(
    `wasm (Node ${process.version}) ${variant}, fastest of ${repeat} runs (${all}): ${s.duration_s.toFixed(1)} s in ${s.wall_s.toFixed(3)} s: ` +
      `${s.realtime_factor.toFixed(1)}× real time, set-up ${c.setup_ms.toFixed(1)} ms, ${c.steps} steps; µs/step: kinematics ${c.kinematics_us.toFixed(1)}, ` +
      `mass-matrix factor ${c.factor_us.toFixed(1)}, markers' J̇q̇ ${c.marker_bias_us.toFixed(1)}, control ${c.control_us.toFixed(1)} (formed at ${c.formations} steps: ${c.control_formed_us.toFixed(1)}; solved: ${c.control_reused_us.toFixed(1)}), ` +
      `integration ${c.integration_us.toFixed(1)}, rest ${c.other_us.toFixed(1)}; RMS ${s.rms_mm.toFixed(2)} mm, max ${s.max_mm.toFixed(2)} mm`,
  );
}
