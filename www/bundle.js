// Reading a saved reconstruction (the exported zip, or the files of a `markerspace
// reconstruct`/`batch` output folder) into the same shape the worker's results have, so the
// page shows it without recomputing.

const NEEDED = ['summary.json', 'markers.trc', 'joint_angles.mot', 'joint_torques.sto'];

/** Is this set of file names (basenames) a reconstruction bundle? */
export function isBundle(names) {
  const base = names.map((n) => n.split('/').pop());
  return base.includes('summary.json') && (base.includes('markers.trc') || base.includes('joint_angles.mot'));
}

/** OpenSim storage (.mot/.sto): { names, rows: Float32Array (frames × columns), time }. */
function parseStorage(text, what) {
  const lines = text.split(/\r?\n/);
  const end = lines.findIndex((l) => l.trim().toLowerCase() === 'endheader');
  if (end < 0) throw new Error(`${what}: no "endheader" line: not an OpenSim storage file`);
  const header = lines[end + 1].split('\t');
  if (header[0] !== 'time') throw new Error(`${what}: the first column is "${header[0]}", not "time"`);
  const names = header.slice(1);
  const data = lines.slice(end + 2).filter((l) => l.trim() !== '');
  const time = new Float64Array(data.length);
  const rows = new Float32Array(data.length * names.length);
  data.forEach((l, f) => {
    const v = l.split('\t');
    time[f] = Number(v[0]);
    for (let c = 0; c < names.length; c++) rows[f * names.length + c] = Number(v[c + 1]);
  });
  return { names, rows, time };
}

/** markers.trc: measured markers, then `<name>_model` (mm) → positions in m. */
function parseTrc(text) {
  const lines = text.split(/\r?\n/);
  if (!lines[0].startsWith('PathFileType')) throw new Error('markers.trc: not a TRC file');
  const cols = lines[3].split('\t').slice(2).filter((n) => n !== '');
  const half = cols.length / 2;
  const names = cols.slice(0, half);
  if (!cols.slice(half).every((n, i) => n === `${names[i]}_model`)) {
    throw new Error('markers.trc: expected the measured markers, then the same markers as <name>_model');
  }
  const data = lines.slice(5).filter((l) => l.trim() !== '');
  const m = names.length;
  const measured = new Float32Array(data.length * m * 3);
  const model = new Float32Array(data.length * m * 3);
  data.forEach((l, f) => {
    const v = l.split('\t');
    for (let k = 0; k < m * 3; k++) {
      const a = v[2 + k];
      measured[f * m * 3 + k] = a === '' || a === undefined ? NaN : Number(a) / 1000;
      model[f * m * 3 + k] = Number(v[2 + m * 3 + k]) / 1000;
    }
  });
  const firstFrame = data.length ? Number(data[0].split('\t')[0]) : 1;
  return { names, measured, model, frames: data.length, firstFrame };
}

/**
 * `files`: { name: Uint8Array } (names may carry folders). Resolves to a results object, or
 * throws naming the missing or damaged file.
 */
export function readBundle(files) {
  const dec = new TextDecoder();
  const byBase = {};
  for (const [name, bytes] of Object.entries(files)) byBase[name.split('/').pop()] = bytes;
  for (const n of NEEDED) {
    if (!byBase[n]) throw new Error(`this reconstruction bundle lacks ${n}`);
  }
  const text = (n) => dec.decode(byBase[n]);
  let summary;
  try {
    summary = JSON.parse(text('summary.json'));
  } catch (err) {
    throw new Error(`summary.json: ${err.message}`);
  }
  const trc = parseTrc(text('markers.trc'));
  const mot = parseStorage(text('joint_angles.mot'), 'joint_angles.mot');
  const sto = parseStorage(text('joint_torques.sto'), 'joint_torques.sto');
  const frames = trc.frames;
  if (mot.time.length !== frames || sto.time.length !== frames) {
    throw new Error(`the bundle's files disagree: ${frames} frames in markers.trc, ${mot.time.length} in joint_angles.mot, ${sto.time.length} in joint_torques.sto`);
  }
  const m = trc.names.length;
  const errors = new Float32Array(frames * m);
  for (let f = 0; f < frames; f++) {
    for (let k = 0; k < m; k++) {
      const i = (f * m + k) * 3;
      const d = Math.hypot(trc.measured[i] - trc.model[i], trc.measured[i + 1] - trc.model[i + 1], trc.measured[i + 2] - trc.model[i + 2]);
      errors[f * m + k] = d * 1000;
    }
  }
  // The filled samples, from the summary's runs (file frame numbers; older bundles lack
  // them, and their fills are then drawn as measured).
  const filled = new Uint8Array(frames * m);
  trc.names.forEach((n, k) => {
    const runs = summary.markers?.[n]?.filled_runs;
    if (!Array.isArray(runs)) return;
    for (const run of runs) {
      const [a, b] = Array.isArray(run) ? run.map(Number) : [NaN, NaN];
      for (let f = Math.max(0, a - trc.firstFrame); f <= Math.min(frames - 1, b - trc.firstFrame); f++) filled[f * m + k] = 1;
    }
  });
  // The 3D view's extras (older bundles may lack them: markers are then drawn alone).
  let skeleton = null;
  let bodies = null;
  if (byBase['skeleton.json'] && byBase['bodies.csv']) {
    try {
      skeleton = JSON.parse(text('skeleton.json'));
      const rows = text('bodies.csv').split(/\r?\n/).slice(1).filter((l) => l.trim() !== '');
      const nb = skeleton.parents.length;
      bodies = new Float32Array(rows.length * nb * 3);
      rows.forEach((l, f) => {
        const v = l.split(',');
        for (let k = 0; k < nb * 3; k++) bodies[f * nb * 3 + k] = Number(v[k + 1]);
      });
      if (rows.length !== frames) { skeleton = null; bodies = null; }
    } catch { skeleton = null; bodies = null; }
  }
  // The ground reactions applied (grf.mot; bundles from before it, or of trials without
  // force platforms, have none): per foot the force, then its centre of pressure.
  let grf = null;
  let grfFeet = [];
  if (byBase['grf.mot']) {
    try {
      const g = parseStorage(text('grf.mot'), 'grf.mot');
      const sides = [...new Set(g.names.map((n) => n.match(/^ground_force_(\w+)_vx$/)?.[1]).filter(Boolean))];
      const cols = sides.map((s) => ['vx', 'vy', 'vz', 'px', 'py', 'pz'].map((a) => g.names.indexOf(`ground_force_${s}_${a}`)));
      if (g.time.length === frames && sides.length && cols.flat().every((c) => c >= 0)) {
        grf = new Float32Array(frames * sides.length * 6);
        for (let f = 0; f < frames; f++) {
          cols.forEach((c, k) => c.forEach((col, a) => { grf[(f * sides.length + k) * 6 + a] = g.rows[f * g.names.length + col]; }));
        }
        grfFeet = sides.map((s) => `calcaneus_${s}`);
      }
    } catch { grf = null; grfFeet = []; }
  }
  // The joints' powers (older bundles lack them).
  let powers = null;
  let powerNames = [];
  if (byBase['joint_powers.sto']) {
    try {
      const p = parseStorage(text('joint_powers.sto'), 'joint_powers.sto');
      if (p.time.length === frames) { powers = p.rows; powerNames = p.names; }
    } catch { powers = null; powerNames = []; }
  }
  const keep = {};
  for (const [n, b] of Object.entries(byBase)) keep[n] = dec.decode(b);
  return {
    frames,
    rate: frames > 1 ? (frames - 1) / (mot.time[frames - 1] - mot.time[0]) : 1,
    time: mot.time,
    markerNames: trc.names,
    measured: trc.measured,
    model: trc.model,
    errors,
    filled,
    firstFrame: trc.firstFrame,
    angleNames: mot.names,
    angles: mot.rows,
    torqueNames: sto.names,
    torques: sto.rows,
    summary,
    skeleton,
    bodies,
    grf,
    grfFeet,
    powers,
    powerNames,
    files: keep,
    fromBundle: true,
  };
}
