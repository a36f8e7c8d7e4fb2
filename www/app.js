// The page: files in (button or drop), a compute worker that reads, conditions, scales and
// reconstructs, and the results: summary, per-marker table, plots with one time cursor,
// playback, exports, saved bundles. Heavy work never runs on this thread.
import uPlot from './vendor/uPlot.esm.js';
import { fileBytes, unzip, zipFiles } from './zip.js';
import { isBundle, readBundle } from './bundle.js';
import { View3D } from './view.js';

const $ = (id) => document.querySelector(`[data-testid="${id}"]`);
const SETTINGS_KEY = 'markerspace.settings.v1';

const state = {
  worker: null,
  workerReady: null,
  nextId: 1,
  pending: new Map(), // id → { resolve, reject, onProgress }
  c3d: [], // [{ name, bytes, info }]
  trialIndex: -1,
  staticIndex: -1,
  results: null,
  frame: 0,
  playing: false,
  running: null, // { id, started }
  plots: {},
};

// ---------------------------------------------------------------- errors
/** The banner; `append` keeps what it already shows (the messages joined). */
function showError(message, { append = false } = {}) {
  const el = $('error-text');
  el.textContent = append && !$('error').hidden && el.textContent ? `${el.textContent} · ${message}` : message;
  $('error').hidden = false;
}
function clearError() { $('error').hidden = true; }
$('error-close').addEventListener('click', clearError);

// ---------------------------------------------------------------- worker
function spawnWorker() {
  let worker;
  try {
    worker = new Worker(new URL('./worker.js', import.meta.url), { type: 'module' });
  } catch (err) {
    showError(`The compute worker could not start: ${err.message}. This browser may not support module workers.`);
    $('core-version').textContent = 'unavailable';
    return;
  }
  state.worker = worker;
  state.workerReady = new Promise((resolve) => {
    worker.onmessage = (event) => {
      const msg = event.data;
      if (msg.type === 'ready') {
        const { version, arch, release } = msg.info;
        $('core-version').textContent = `${version} (${arch}, ${release ? 'release' : 'debug'})`;
        $('core-where').textContent = msg.scope === 'DedicatedWorkerGlobalScope' ? 'Web Worker' : msg.scope;
        resolve();
        return;
      }
      const p = state.pending.get(msg.id ?? 'demo');
      if (msg.type === 'progress') { p?.onProgress?.(msg); return; }
      if (msg.type === 'chunk') { p?.onChunk?.(msg.chunk); return; }
      if (!p) {
        if (msg.type === 'error') showError(`The compute core reported an error: ${msg.message}`);
        return;
      }
      // A run's export files follow its results in a message of their own.
      if (p.onFiles && p.settled) {
        state.pending.delete(msg.id);
        if (msg.type === 'files') p.onFiles(msg.files);
        else if (msg.type === 'error') showError(`The export files could not be written: ${msg.message}`);
        return;
      }
      if (p.onFiles && msg.type === 'results') p.settled = true;
      else state.pending.delete(msg.id ?? 'demo');
      if (msg.type === 'error') {
        p.reject(new Error(msg.message));
        if (msg.fatal) restartWorker();
      } else {
        p.resolve(msg);
      }
    };
  });
  worker.onerror = (event) => {
    event.preventDefault();
    showError(`The compute core failed to load (${event.message || 'worker error'}). Reload the page; if it persists, the build in www/pkg may be missing.`);
    $('core-version').textContent = 'failed';
  };
  worker.postMessage({ type: 'hello' });
}

function restartWorker() {
  state.worker?.terminate();
  for (const p of state.pending.values()) p.reject(new Error('cancelled'));
  state.pending.clear();
  spawnWorker();
}

async function call(msg, { onProgress, onChunk, onFiles, transfer = [] } = {}) {
  await state.workerReady;
  const id = msg.type === 'demo' ? 'demo' : state.nextId++;
  return new Promise((resolve, reject) => {
    state.pending.set(id, { resolve, reject, onProgress, onChunk, onFiles });
    state.worker.postMessage({ ...msg, id }, transfer);
  });
}

// ---------------------------------------------------------------- settings
function loadSettings() {
  try {
    const h = JSON.parse(localStorage.getItem(`${SETTINGS_KEY}.hierarchy`) || 'null');
    if (h && Array.isArray(h.levels)) {
      state.customHierarchy = h;
      const opt = document.querySelector('#hierarchy option[value="custom"]');
      opt.disabled = false;
      opt.textContent = `custom (${h.levels.length} levels)`;
    }
  } catch { /* a damaged entry is ignored */ }
  let saved = {};
  try { saved = JSON.parse(localStorage.getItem(SETTINGS_KEY) || '{}'); } catch { saved = {}; }
  // (A damaged entry may parse to something other than an object.)
  if (typeof saved !== 'object' || saved === null) saved = {};
  for (const el of document.querySelectorAll('[data-setting]')) {
    const v = saved[el.dataset.setting];
    if (v === undefined || v === null) continue;
    // A choice an earlier version offered (the per-marker cut-off's "residual", now the
    // default) would leave the list blank: the default is kept instead.
    if (el.tagName === 'SELECT' && ![...el.options].some((o) => o.value === String(v))) continue;
    el.value = String(v);
  }
}
function saveSettings() {
  const out = {};
  for (const el of document.querySelectorAll('[data-setting]')) if (el.value !== '') out[el.dataset.setting] = el.value;
  localStorage.setItem(SETTINGS_KEY, JSON.stringify(out));
}
/** "LASI=L_ASIS, RASI=R_ASIS" → { LASI: 'L_ASIS', … }; throws naming a malformed pair. */
function parseMapping(text) {
  const out = {};
  for (const part of text.split(',').map((p) => p.trim()).filter(Boolean)) {
    const m = part.match(/^([^=\s]+)\s*=\s*(\S.*)$/);
    if (!m) throw new Error(`label override "${part}": write MODEL_MARKER=C3D_LABEL`);
    out[m[1]] = m[2].trim();
  }
  return out;
}

function currentSettings() {
  const s = {};
  for (const el of document.querySelectorAll('[data-setting]')) {
    if (el.value === '') continue;
    const key = el.dataset.setting;
    if (key === 'mapping') s.mapping = parseMapping(el.value);
    else if (key === 'hierarchy' && el.value === 'custom') s.hierarchy = state.customHierarchy;
    else if (key === 'refine_markers') s.refine_markers = el.value !== 'static';
    else if (key === 'check_swaps') s.check_swaps = el.value !== 'keep';
    else if (key === 'extra_markers') s.extra_markers = el.value !== 'ignore';
    else if (key === 'force_plates') s.force_plates = el.value !== 'ignore';
    else if (key === 'residual_analysis') {
      s.residual_analysis = el.value !== 'fixed';
      if (el.value === 'steady') s.time_varying = false;
    }
    else s[key] = el.type === 'number' ? Number(el.value) : el.value;
  }
  return s;
}

/** A dropped hierarchy file: { levels: [[names]] }; kept for this session and in storage. */
function setCustomHierarchy(h, name) {
  if (!h || !Array.isArray(h.levels) || !h.levels.every((l) => Array.isArray(l) && l.every((n) => typeof n === 'string'))) {
    throw new Error(`${name}: a hierarchy file holds {"levels": [["LASI", "RASI", …], […]]}`);
  }
  state.customHierarchy = { levels: h.levels };
  localStorage.setItem(`${SETTINGS_KEY}.hierarchy`, JSON.stringify(state.customHierarchy));
  const sel = document.getElementById('hierarchy');
  const opt = sel.querySelector('option[value="custom"]');
  opt.disabled = false;
  opt.textContent = `custom: ${name} (${h.levels.length} levels)`;
  sel.value = 'custom';
  saveSettings();
}
for (const el of document.querySelectorAll('[data-setting]')) el.addEventListener('change', saveSettings);
$('reset-settings').addEventListener('click', () => {
  localStorage.removeItem(SETTINGS_KEY);
  localStorage.removeItem(`${SETTINGS_KEY}.hierarchy`);
  state.customHierarchy = null;
  const opt = document.querySelector('#hierarchy option[value="custom"]');
  opt.disabled = true;
  opt.textContent = 'custom (drop a .json)';
  for (const el of document.querySelectorAll('[data-setting]')) el.value = el.tagName === 'SELECT' ? el.options[0].value : '';
});

// ---------------------------------------------------------------- files in
async function readFile(f) { return new Uint8Array(await f.arrayBuffer()); }

async function handleFiles(list) {
  const files = [...list];
  if (files.length === 0) return;
  clearError();
  try {
    const entries = [];
    for (const f of files) entries.push({ name: f.webkitRelativePath || f.name, bytes: await readFile(f) });
    const zips = entries.filter((e) => /\.zip$/i.test(e.name));
    if (zips.length) {
      const inner = await unzip(zips[0].bytes.buffer);
      return showBundle(inner, zips[0].name.replace(/\.zip$/i, ''));
    }
    if (isBundle(entries.map((e) => e.name))) {
      const obj = Object.fromEntries(entries.map((e) => [e.name, e.bytes]));
      return showBundle(obj, 'saved reconstruction');
    }
    for (const e of entries.filter((x) => /\.json$/i.test(x.name))) {
      let j;
      try { j = JSON.parse(new TextDecoder().decode(e.bytes)); } catch { j = null; }
      if (j && j.levels) setCustomHierarchy(j, e.name);
    }
    const c3ds = entries.filter((e) => !/\.(json|trc|mot|sto|csv|xml)$/i.test(e.name));
    if (c3ds.length === 0 && entries.every((e) => /\.json$/i.test(e.name)) && state.customHierarchy) {
      if (state.trialIndex >= 0) await runReconstruction();
      return;
    }
    if (c3ds.length === 0) throw new Error('none of these files is a C3D trial or a complete reconstruction bundle (summary.json, markers.trc, joint_angles.mot, joint_torques.sto)');
    const skipped = await openC3ds(c3ds);
    await runReconstruction();
    // What a session could not open, after the run (which clears the banner as it starts).
    if (skipped.length) showError(skipped.join(' · '), { append: true });
  } catch (err) {
    showError(err.message);
  }
}

// A session: a static trial and the motion trials of one subject, dropped together (a
// folder's files). More than this many at once are refused by name.
const MAX_SESSION_FILES = 40;

/** Opens the files (a trial, a trial and its static, or a session); resolves to what it
 * could not open, by name (a file of a session that is damaged, files over the limit). */
async function openC3ds(entries) {
  const opened = [];
  const skipped = [];
  for (const e of entries.slice(0, MAX_SESSION_FILES)) {
    try {
      const r = await call({ type: 'open', name: e.name, bytes: e.bytes.slice().buffer });
      opened.push({ name: e.name, bytes: e.bytes, info: r.info });
    } catch (err) {
      // One damaged file of a session names itself; the others open.
      if (entries.length <= 2) throw new Error(`${e.name}: ${err.message}`);
      skipped.push(`${e.name} not opened: ${err.message}`);
    }
  }
  if (entries.length > MAX_SESSION_FILES) skipped.push(`At most ${MAX_SESSION_FILES} C3D files are opened at a time; ignored: ${entries.slice(MAX_SESSION_FILES).map((e) => e.name).join(', ')}`);
  if (!opened.length) throw new Error(skipped.join(' · '));
  state.c3d = opened;
  // Results of this session's runs, by trial and static: picking a trial again shows them.
  state.kept = new Map();
  // Which is static: the one that looks static (little motion, or named so); of two, else
  // the one that moves less; of more, the stillest of those that look static, if any.
  if (opened.length === 2) {
    const [a, b] = opened;
    const sa = a.info.looks_static, sb = b.info.looks_static;
    let st = 1;
    if (sa && !sb) st = 0;
    else if (sa === sb) st = a.info.motion_m_per_s < b.info.motion_m_per_s ? 0 : 1;
    state.staticIndex = st;
    state.trialIndex = 1 - st;
  } else if (opened.length > 2) {
    const still = opened.map((o, i) => [o, i]).filter(([o]) => o.info.looks_static);
    still.sort((a, b) => a[0].info.motion_m_per_s - b[0].info.motion_m_per_s);
    state.staticIndex = still.length ? still[0][1] : -1;
    state.trialIndex = opened.findIndex((_, i) => i !== state.staticIndex);
  } else {
    state.trialIndex = 0;
    state.staticIndex = -1;
    if (opened[0].info.looks_static) {
      showError(`${opened[0].name} looks like a static trial (markers move ${(opened[0].info.motion_m_per_s * 1000).toFixed(0)} mm/s): open the motion trial together with it.`);
    }
  }
  showTrial();
  return skipped;
}

function showTrial() {
  const t = state.c3d[state.trialIndex];
  if (!t) return;
  const st = state.c3d[state.staticIndex];
  const i = t.info;
  const s = i.summary;
  $('trial-name').textContent = `trial: ${t.name}${st ? ` (+ static ${st.name})` : ''}`;
  const facts = [
    ['rate', `${s.point_rate} Hz, ${s.frames} frames (${s.duration_s.toFixed(2)} s)`],
    i.clusters
      ? ['markers', `technical clusters, no landmarks: ${i.clusters}`]
      : ['markers', `${i.mapped.length} mapped, ${i.missing.length} of the model's missing${i.missing.length ? `: ${i.missing.slice(0, 8).join(' ')}${i.missing.length > 8 ? ' …' : ''}` : ''}`],
    ['gaps', `${i.gaps_filled} filled${i.gaps_from_neighbours ? ` (${i.gaps_from_neighbours} from rigid neighbours)` : ''}, ${i.gaps_left} left`],
    ['up axis', `${i.up_axis.axis} (${i.up_axis.source})`],
    ['subject', `${i.mass_kg ? `${i.mass_kg.toFixed(1)} kg` : 'mass not in file'}, ${i.height_m ? `${i.height_m.toFixed(2)} m` : 'height not in file'}, ${i.sex ? i.sex : 'sex not in file'}`],
  ];
  if (i.warnings.length) {
    const first = i.warnings[0];
    facts.push([`warnings (${i.warnings.length})`, first.length > 140 ? `${first.slice(0, 140)}…` : first]);
  }
  const dl = $('trial-facts');
  dl.replaceChildren();
  for (const [k, v] of facts) {
    const dt = document.createElement('dt'); dt.textContent = k;
    const dd = document.createElement('dd'); dd.textContent = v;
    if (k.startsWith('warnings')) dd.title = i.warnings.join('\n');
    dl.append(dt, dd);
  }
  $('static-name').textContent = st ? `static: ${st.name}` : 'no static trial (scaled to its first 50 ms, or to a pose made from its clusters)';
  $('swap').hidden = state.c3d.length !== 2;
  showSession();
  document.getElementById('mass').placeholder = i.mass_kg ? `${i.mass_kg.toFixed(1)} (file)` : 'from file';
  document.getElementById('height').placeholder = i.height_m ? `${i.height_m.toFixed(2)} (file)` : 'from file';
  $('run').disabled = false;
  showResultsOf();
}

// Which run the markers panel, plots and exports show, and whether that is the trial (and
// static) now loaded: a file opened after a run, or one that failed, leaves the last
// results in place.
function loadedLabel() {
  return labelOf(state.trialIndex, state.staticIndex);
}

function showResultsOf() {
  const el = $('results-of');
  const r = state.results;
  if (!r || r.live || !r.source) { el.textContent = ''; el.classList.remove('stale'); return; }
  const loaded = loadedLabel();
  // A saved bundle is of no loaded trial: stale once another trial is opened after it.
  const stale = !!loaded && (r.fromBundle ? loaded !== r.loadedAtOpen : loaded !== r.source);
  el.textContent = stale ? `results of ${r.source}, not of the loaded ${loaded}` : `results of ${r.source}`;
  el.classList.toggle('stale', stale);
}

// ---------------------------------------------------------------- session
/** The motion trials of the loaded files (every file but the static). */
function sessionTrials() {
  return state.c3d.map((_, i) => i).filter((i) => i !== state.staticIndex);
}

function labelOf(trial, stat) {
  const t = state.c3d[trial];
  const st = state.c3d[stat];
  return t ? `${t.name}${st ? ` + static ${st.name}` : ''}` : null;
}

/** The trial and static pickers (for more than one trial, or more than two files) and
 * "Reconstruct all" with how many are left. */
function showSession() {
  const trials = sessionTrials();
  const kept = state.kept ?? new Map();
  const many = trials.length > 1;
  $('trial-pick-row').hidden = !many;
  if (many) {
    const pick = $('trial-pick');
    pick.replaceChildren(...trials.map((i) => {
      const o = document.createElement('option');
      o.value = String(i);
      o.textContent = `${state.c3d[i].name}${kept.has(labelOf(i, state.staticIndex)) ? ' ✓' : ''}`;
      return o;
    }));
    pick.value = String(state.trialIndex);
  }
  $('static-pick-row').hidden = state.c3d.length <= 2;
  if (state.c3d.length > 2) {
    const pick = $('static-pick');
    const none = Object.assign(document.createElement('option'), { value: '-1', textContent: 'none (scaled to the first 50 ms)' });
    pick.replaceChildren(none, ...state.c3d.map((c, i) => Object.assign(document.createElement('option'), {
      value: String(i),
      textContent: `${c.name}${c.info.looks_static ? ' (looks static)' : ''}`,
    })));
    pick.value = String(state.staticIndex);
  }
  const left = trials.filter((i) => !kept.has(labelOf(i, state.staticIndex))).length;
  $('run-all').hidden = !many;
  $('run-all').textContent = left ? `Reconstruct all (${left} left)` : 'Reconstruct all (done)';
  $('run-all').disabled = !!state.running || left === 0;
}

/** Show the kept results of the trial and static now picked, if this session has them. */
function showKept() {
  const res = state.kept?.get(loadedLabel());
  if (!res || state.results === res || state.running) return;
  showResults(res);
  $('progress-text').textContent = `results of this session's run of ${res.source} (kept, not recomputed)`;
}

$('trial-pick').addEventListener('change', (e) => {
  state.trialIndex = Number(e.target.value);
  showTrial();
  showKept();
});
$('static-pick').addEventListener('change', (e) => {
  state.staticIndex = Number(e.target.value);
  if (state.trialIndex === state.staticIndex) state.trialIndex = sessionTrials()[0] ?? -1;
  showTrial();
  showKept();
});

async function runAll() {
  for (const i of sessionTrials()) {
    if (state.kept?.has(labelOf(i, state.staticIndex))) continue;
    state.trialIndex = i;
    showTrial();
    // A failed or cancelled run stops the queue (the error names the trial).
    if (!(await runReconstruction())) return;
  }
}
$('run-all').addEventListener('click', runAll);

$('swap').addEventListener('click', () => {
  [state.trialIndex, state.staticIndex] = [state.staticIndex, state.trialIndex];
  showTrial();
  showKept();
});
$('file-input').addEventListener('change', (e) => { handleFiles(e.target.files); e.target.value = ''; });
document.addEventListener('dragover', (e) => { e.preventDefault(); document.body.classList.add('dropping'); });
document.addEventListener('dragleave', (e) => { if (!e.relatedTarget) document.body.classList.remove('dropping'); });
document.addEventListener('drop', (e) => {
  e.preventDefault();
  document.body.classList.remove('dropping');
  handleFiles(e.dataTransfer.files);
});

// ---------------------------------------------------------------- running
function setRunning(on) {
  $('run').disabled = on || state.trialIndex < 0;
  $('run-all').disabled = on;
  $('trial-pick').disabled = on;
  $('static-pick').disabled = on;
  $('cancel').hidden = !on;
  $('demo').disabled = on;
}

/** Reconstruct the picked trial; resolves to whether it succeeded. */
async function runReconstruction() {
  const t = state.c3d[state.trialIndex];
  if (!t || state.running) return false;
  let ok = false;
  const st = state.c3d[state.staticIndex];
  // Whose results these will be: the trial and static as the run starts.
  const source = loadedLabel();
  clearError();
  setRunning(true);
  const started = performance.now();
  state.running = { started };
  state.pausedByUser = false;
  // What was shown before stays safe: restored if this run fails or is cancelled.
  const previous = state.results && !state.results.live ? state.results : null;
  $('progress').value = 0;
  $('progress-text').textContent = 'starting…';
  // The export files arrive just after the results.
  const late = { res: null, files: null };
  const onFiles = (files) => {
    late.files = files;
    if (!late.res) return;
    late.res.files = files;
    if (state.results === late.res) fillExports();
  };
  try {
    const msg = await call(
      { type: 'run', trial: t.bytes.slice().buffer, static: st ? st.bytes.slice().buffer : null, settings: currentSettings() },
      {
        onProgress: ({ done, total, elapsed }) => {
          $('progress').value = total ? done / total : 0;
          const rate = t.info.summary.point_rate;
          const rt = elapsed > 0 ? done / rate / elapsed : 0;
          const eta = done > 0 ? (elapsed * (total - done)) / done : NaN;
          $('progress-text').textContent = `${done}/${total} frames · ${rt.toFixed(1)}× real time · ETA ${Number.isFinite(eta) ? eta.toFixed(1) : '…'} s`;
        },
        onChunk: (c) => showChunk(c, t.info.summary.point_rate),
        onFiles,
      },
    );
    const wall = (performance.now() - started) / 1000;
    const res = msg.results;
    late.res = res;
    if (late.files) res.files = late.files;
    res.name = t.name.replace(/\.c3d$/i, '');
    res.source = source;
    res.pageSeconds = wall;
    state.kept?.set(source, res);
    showResults(res);
    $('progress').value = 1;
    $('progress-text').textContent = `done: ${res.summary.realtime_factor.toFixed(1)}× real time in the core, ${wall.toFixed(2)} s from start to results`;
    ok = true;
  } catch (err) {
    state.live = null;
    if (previous) showResults(previous);
    else if (state.results?.live) { state.results = null; clearPlots(); }
    if (err.message === 'cancelled') {
      $('progress-text').textContent = 'cancelled';
    } else {
      $('progress-text').textContent = 'failed';
      showError(`${t.name}: ${err.message}`);
    }
  } finally {
    state.running = null;
    setRunning(false);
    showSession();
  }
  return ok;
}

$('run').addEventListener('click', runReconstruction);
$('cancel').addEventListener('click', () => {
  // A reconstruction is one synchronous call in the worker: stopping the worker is the only
  // way to stop it at once. Loaded files and earlier results stay on this page.
  restartWorker();
  $('progress-text').textContent = 'cancelled';
});

async function runDemo(seconds = 2.5) {
  if (state.running) return;
  clearError();
  try {
    const d = await call({ type: 'demo', seconds });
    await openC3ds([
      { name: 'demo_throw.c3d', bytes: new Uint8Array(d.trial) },
      { name: 'demo_throw_static.c3d', bytes: new Uint8Array(d.static) },
    ]);
    await runReconstruction();
  } catch (err) {
    showError(`demo: ${err.message}`);
  }
}
$('demo').addEventListener('click', () => runDemo());

// ---------------------------------------------------------------- results
// While a run goes on, frames arrive in chunks: the marker, angle and torque plots (and the
// powers and ground reactions the torque picker offers) fill in over time (the gait-cycle
// plots and the table come with the summary at the end).
// Plot work put off to a task of its own (a run's first frames: `deferPlots`); done at the
// latest when the next chunk comes, so that a short run's plots still appear while it goes on
// (the worker's messages may be handled before a timer).
let pendingPlots = null;
function deferPlots(work) {
  pendingPlots = work;
  setTimeout(flushPlots, 0);
}
function flushPlots() {
  const work = pendingPlots;
  pendingPlots = null;
  work?.();
}

function showChunk(c, rate) {
  flushPlots();
  let live = state.live;
  const m = c.names.length;
  if (!live || live.frames !== c.total || live.markerNames.length !== m) {
    const nan = (n) => new Float32Array(n).fill(NaN);
    live = {
      live: true, frames: c.total, rate, markerNames: c.names,
      time: Float64Array.from({ length: c.total }, (_, f) => f / rate),
      model: nan(c.total * m * 3), measured: nan(c.total * m * 3), errors: nan(c.total * m),
      filled: new Uint8Array(c.total * m),
      bodies: nan(c.total * c.parents.length * 3),
      // The ground reactions applied, drawn as the frames come (none where the trial has none).
      grfFeet: c.grf.length ? Array.from(c.grfFeet) : [],
      grf: c.grf.length ? nan(c.total * c.grfFeet.length * 6) : undefined,
      skeleton: { parents: Array.from(c.parents), marker_bodies: Array.from(c.markerBodies), up: state.c3d[state.trialIndex]?.info.up_axis ? upVector(state.c3d[state.trialIndex].info.up_axis.axis) : [0, 0, 1] },
      plates: state.c3d[state.trialIndex]?.info.summary?.force_platforms?.corners ?? [],
      // The joint angles, torques and powers, drawn as the frames come.
      angleNames: Array.from(c.angleNames ?? []), angles: nan(c.total * (c.angleNames?.length ?? 0)),
      torqueNames: Array.from(c.torqueNames ?? []), torques: nan(c.total * (c.torqueNames?.length ?? 0)),
      powerNames: Array.from(c.powerNames ?? []), powers: nan(c.total * (c.powerNames?.length ?? 0)),
    };
    state.live = live;
    const keep = state.results ? $('marker-pick').value : '';
    state.results = live;
    fillSelect($('marker-pick'), c.names, [c.names.includes(keep) ? keep : c.names[0]]);
    fillCoordinatePickers(live);
    $('scrub').max = String(c.total - 1);
    setViewSkeleton(live);
  }
  live.model.set(c.model, c.first * m * 3);
  live.measured.set(c.measured, c.first * m * 3);
  live.errors.set(c.errors, c.first * m);
  if (c.filled) live.filled.set(c.filled, c.first * m);
  live.bodies.set(c.bodies, c.first * c.parents.length * 3);
  if (live.grf && c.grf.length === c.count * live.grfFeet.length * 6) live.grf.set(c.grf, c.first * live.grfFeet.length * 6);
  const na = live.angleNames.length;
  const nt = live.torqueNames.length;
  if (c.angles?.length === c.count * na) live.angles.set(c.angles, c.first * na);
  if (c.torques?.length === c.count * nt) live.torques.set(c.torques, c.first * nt);
  const np = live.powerNames.length;
  if (c.powers?.length === c.count * np) live.powers.set(c.powers, c.first * np);
  // The torques' mass, and whether a second pass at the force platforms' weighed mass may
  // replace them (its frames come again from the first).
  live.massKg = c.massKg;
  live.provisional = !!c.provisional;
  live.kinetics = null;
  const firstChunk = !live.done;
  live.done = c.first + c.count;
  autoFollow(live, live.done);
  if (firstChunk) {
    // The view shows the first frames at once and plays them while the worker goes on
    // (looping over the frames so far); while the run lasts, `tick` paces the drawing to
    // what this machine's renderer costs, so the page stays responsive. A pause by the
    // user holds.
    setFrame(0);
    view?.fit();
    // That draw counts as the first of the paced ones (two frames in quick succession make a
    // CPU rasteriser stall the page).
    lastLiveDraw = performance.now();
    if (!state.playing && !state.pausedByUser) setPlaying(true);
  }
  // Redraw at most every 400 ms: on a small machine the page's drawing competes with the
  // worker for the CPU.
  const now = performance.now();
  if (!live.drawn || now - live.drawn > 400) {
    live.drawn = now;
    // The first frames' plots in a task of their own, after the view's and the pickers'
    // set-up (one long stretch of the main thread otherwise).
    if (firstChunk) deferPlots(drawPlots);
    else drawPlots();
  }
}

function showBundle(files, name) {
  const res = readBundle(files);
  res.name = name;
  res.source = `the saved ${name}`;
  res.loadedAtOpen = loadedLabel();
  showResults(res);
  $('trial-name').textContent = `saved reconstruction: ${name}`;
  $('progress-text').textContent = 'opened a saved reconstruction (not recomputed)';
}

const fmt = (x, d = 1) => (Number.isFinite(x) ? x.toFixed(d) : '—');
const errClass = (mm) => (mm < 10 ? 'e0' : mm < 20 ? 'e1' : mm < 40 ? 'e2' : 'e3');
const errMark = ['●', '▲', '◆', '✖'];

let sortKey = 'max_mm';
let sortDesc = true;

function showResults(res) {
  const fromRun = !!state.live;
  state.live = null;
  state.results = res;
  const s = res.summary;
  $('summary-rms-mm').textContent = fmt(s.rms_mm, 2);
  $('summary-max-mm').textContent = fmt(s.max_mm, 1);
  $('summary-over').textContent = `${s.frames_over_20mm} / ${s.frames_over_40mm}`;
  $('summary-speed').textContent = s.realtime_factor ? `${s.realtime_factor.toFixed(1)}× real time` : '';
  // A trial of clusters alone was scaled to a pose its clusters' motion gave, not to its
  // first frames.
  if (s.scaled_from === 'clusters') $('static-name').textContent = 'no static trial: scaled to a static pose made from its clusters (joint centres from their motion; see the notes)';
  // Ground reactions applied (saved results from before they were recorded have none).
  const contacts = s.ground_reactions || [];
  const residual = s.root_residual?.force_rms_percent_weight;
  // Over single support on the plates the platforms measure the whole support: the residual
  // there is the one that says how far the torques can be trusted.
  const supported = s.root_residual?.single_support;
  const supportText = supported && Number.isFinite(supported.force_rms_percent_weight)
    ? `, ${supported.force_rms_percent_weight.toFixed(0)} % in single support on the plates (${supported.frames} frames)`
    : '';
  $('summary-ground').textContent = contacts.length
    ? `ground reactions: ${contacts.length} contact${contacts.length === 1 ? '' : 's'} (plate${new Set(contacts.map((c) => c.platform)).size === 1 ? '' : 's'} ${[...new Set(contacts.map((c) => c.platform))].join(', ')})${Number.isFinite(residual) ? ` · pelvis residual ${residual.toFixed(0)} % of the weight${supportText}` : ''}`
    : '';
  if (s.mass_source === 'force platforms') {
    $('summary-ground').textContent += ` · mass ${fmt(s.mass_kg, 1)} kg, weighed by the plates`;
  }
  // What the run assumed or found (mass assumed, markers moved since the static trial, …).
  const warn = $('run-warnings');
  const notes = s.warnings || [];
  warn.hidden = notes.length === 0;
  warn.querySelector('summary').textContent = `${notes.length} note${notes.length === 1 ? '' : 's'} on this run`;
  warn.querySelector('ul').replaceChildren(...notes.map((t) => Object.assign(document.createElement('li'), { textContent: t })));
  showGaitParameters(s);
  fillTable();
  fillPickers();
  showResultsOf();
  $('scrub').max = String(res.frames - 1);
  const wasLive = state.playing;
  const autoplay = fromRun && !wasLive && !state.pausedByUser;
  setViewSkeleton(res);
  autoFollow(res, res.frames);
  setFrame(wasLive ? state.frame : 0);
  if (!wasLive) view?.fit();
  fillExports();
  // The plots in a task of their own, so the page answers in between; a fresh run then plays.
  setTimeout(() => {
    if (state.results !== res) return;
    drawPlots();
    if (autoplay) setPlaying(true);
  }, 0);
}

// The summary's spatio-temporal gait parameters, left and right, as Vicon's ANALYSIS names
// them (none where the trial has no stride).
function showGaitParameters(s) {
  const box = $('gait-parameters');
  const g = Array.isArray(s.gait_parameters) ? s.gait_parameters : [];
  box.hidden = g.length === 0;
  if (!g.length) return;
  const side = (n) => g.find((p) => p.side === n);
  const [l, r] = [side('left'), side('right')];
  const strides = (p) => p?.strides ?? 0;
  box.querySelector('summary').textContent = `gait: ${fmt(l?.cadence_steps_per_min ?? r?.cadence_steps_per_min, 0)} steps/min${Number.isFinite(l?.walking_speed_m_s ?? r?.walking_speed_m_s) ? `, ${fmt(l?.walking_speed_m_s ?? r?.walking_speed_m_s, 2)} m/s` : ''} (${strides(l)} left, ${strides(r)} right strides)`;
  const rows = [
    ['cadence (steps/min)', 'cadence_steps_per_min', 1],
    ['walking speed (m/s)', 'walking_speed_m_s', 2],
    ['stride time (s)', 'stride_time_s', 2],
    ['step time (s)', 'step_time_s', 2],
    ['stride length (m)', 'stride_length_m', 2],
    ['step length (m)', 'step_length_m', 2],
    ['foot off (%)', 'foot_off_percent', 1],
    ['opposite foot off (%)', 'opposite_foot_off_percent', 1],
    ['opposite foot contact (%)', 'opposite_foot_contact_percent', 1],
    ['single support (s)', 'single_support_s', 2],
    ['double support (s)', 'double_support_s', 2],
  ];
  // Where the strikes and foot offs came from: the file (the lab's), or found from the
  // markers, some timed by the force plates.
  const ev = (s.events ?? []).filter((e) => e.kind === 'strike' || e.kind === 'off');
  const count = (src) => ev.filter((e) => e.source === src).length;
  const plated = count('force plate');
  $('gait-events-source').textContent = count('file') === ev.length
    ? `events: the file's (${ev.length} strikes and foot offs)`
    : `events: found from the heel and toe markers (${ev.length}${plated ? `, ${plated} timed by the force plates' loads` : ''}); check them on the plots`;
  const cell = (p, key, digits) => (p && Number.isFinite(p[key]) ? fmt(p[key], digits) : '—');
  box.querySelector('tbody').replaceChildren(...rows.map(([label, key, digits]) => {
    const tr = document.createElement('tr');
    for (const t of [label, cell(l, key, digits), cell(r, key, digits)]) tr.append(Object.assign(document.createElement('td'), { textContent: t }));
    return tr;
  }));
}

// How closely any rigid segment can carry this marker with its segment's others (the
// summary's rigid_floor): what no model of rigid segments can do better than.
function floorNote(s, name) {
  const f = (s.rigid_floor || []).find((g) => g.markers.includes(name));
  if (!f) return '';
  return `; on ${f.body} with ${f.markers.filter((m) => m !== name).join(', ')}: no rigid segment carries them closer than ${fmt(f.rms_mm, 1)} mm RMS (this marker ${fmt(f.marker_rms_mm[name], 1)} mm in the best rigid fit; tracked at ${fmt(f.reconstruction_rms_mm, 1)})`;
}

// Where the marker's largest error is over 20 mm (the summary's worst_frame): how near the
// model's best pose of that frame has it, with the controller's priorities and without.
function worstNote(r) {
  const w = r.worst_frame;
  if (!w) return '';
  const why = w.prioritised_pose_mm >= 0.8 * w.error_mm
    ? 'the model or the data there, not the tracking'
    : w.prioritised_pose_mm <= 0.5 * w.error_mm ? 'the tracking fell behind' : 'partly the tracking';
  return `; worst at frame ${w.frame} (${fmt(w.error_mm, 1)} mm), where the best pose of the model has it at ${fmt(w.prioritised_pose_mm, 1)} mm with the controller's priorities, ${fmt(w.equal_pose_mm, 1)} mm with every marker alike: ${why}`;
}

function fillTable() {
  const s = state.results.summary;
  const rows = Object.entries(s.markers).map(([name, m]) => ({ name, ...m }));
  rows.sort((a, b) => {
    const x = a[sortKey], y = b[sortKey];
    const c = typeof x === 'string' ? x.localeCompare(y) : x - y;
    return sortDesc ? -c : c;
  });
  const body = $('marker-table').querySelector('tbody');
  body.replaceChildren();
  for (const r of rows) {
    const tr = document.createElement('tr');
    const cls = errClass(r.max_mm);
    tr.className = cls;
    tr.dataset.marker = r.name;
    tr.tabIndex = 0;
    const moved = s.placement_refinement?.moved_mm?.[r.name];
    tr.title = `${r.name} (C3D label ${r.label}): RMS ${fmt(r.rms_mm, 2)} mm, max ${fmt(r.max_mm, 1)} mm over the ${r.valid_frames} frames it was measured in`
      + (r.filled_frames ? `; ${r.filled_frames} filled frames not counted (the model passed within ${fmt(r.filled_max_mm, 1)} mm of the fill)` : '')
      + (r.cutoff_hz === undefined ? '' : `; low-passed at ${fmt(r.cutoff_hz, 1)} Hz`)
      + (r.raised === undefined ? '' : `, raised up to ${fmt(r.raised.max_cutoff_hz, 1)} Hz over ${r.raised.frames} frames`)
      + (moved === undefined ? '' : `; its placement refined on the trial moved it ${fmt(moved)} mm`)
      + floorNote(s, r.name)
      + worstNote(r);
    const cells = [r.name, r.level, fmt(r.rms_mm), `${errMark[Number(cls[1])]} ${fmt(r.max_mm)}`, r.valid_frames];
    for (const c of cells) {
      const td = document.createElement('td');
      td.textContent = String(c);
      tr.append(td);
    }
    const pick = () => { $('marker-pick').value = r.name; drawPlots(); updateView(); };
    tr.addEventListener('click', pick);
    tr.addEventListener('keydown', (e) => { if (e.key === 'Enter') pick(); });
    body.append(tr);
  }
  for (const th of $('marker-table').querySelectorAll('th button')) {
    th.setAttribute('aria-sort', th.dataset.sort === sortKey ? (sortDesc ? 'descending' : 'ascending') : 'none');
  }
}
for (const b of document.querySelectorAll('[data-sort]')) {
  b.addEventListener('click', () => {
    if (sortKey === b.dataset.sort) sortDesc = !sortDesc;
    else { sortKey = b.dataset.sort; sortDesc = sortKey !== 'name'; }
    if (state.results?.summary) fillTable();
  });
}

function fillSelect(sel, names, chosen) {
  sel.replaceChildren();
  for (const n of names) {
    const o = document.createElement('option');
    o.value = n; o.textContent = n; o.selected = chosen.includes(n);
    sel.append(o);
  }
}

// The torque plot also offers the joints' powers (joint_powers.sto, W) and the ground
// reactions applied (grf.mot's force columns, N): the kinetics' names and frames × columns
// values, the joint torques first.
const GRF_AXES = ['vx', 'vy', 'vz'];
function kinetics(r) {
  if (r.kinetics) return r.kinetics;
  const blocks = [{ names: r.torqueNames, values: r.torques }];
  if (r.powerNames?.length && r.powers?.length === r.frames * r.powerNames.length) {
    blocks.push({ names: r.powerNames, values: r.powers });
  }
  const feet = r.grfFeet ?? [];
  if (r.grf && feet.length && r.grf.length === r.frames * feet.length * 6) {
    const sides = feet.map((b) => b.split('_').pop());
    const values = new Float32Array(r.frames * feet.length * 3);
    for (let f = 0; f < r.frames; f++) {
      for (let k = 0; k < feet.length; k++) {
        for (let a = 0; a < 3; a++) values[(f * feet.length + k) * 3 + a] = r.grf[(f * feet.length + k) * 6 + a];
      }
    }
    blocks.push({ names: sides.flatMap((s) => GRF_AXES.map((a) => `ground_force_${s}_${a}`)), values });
  }
  const n = blocks.reduce((sum, b) => sum + b.names.length, 0);
  const values = new Float32Array(r.frames * n);
  for (let f = 0, at = 0; f < r.frames; f++) {
    for (const b of blocks) {
      const w = b.names.length;
      values.set(b.values.subarray(f * w, (f + 1) * w), at);
      at += w;
    }
  }
  r.kinetics = { names: blocks.flatMap((b) => b.names), values };
  return r.kinetics;
}

/** The torque plot's axis: the units of what is picked (N·m, N, W; per kg). */
function kineticsUnit(picked, perKg) {
  const units = new Set(picked.map((n) => (/_power$/.test(n) ? 'W' : /_force(_|$)|ground_force_/.test(n) ? 'N' : 'N·m')));
  if (!units.size) units.add('N·m');
  return ['N·m', 'N', 'W'].filter((u) => units.has(u)).map((u) => (perKg ? `${u}/kg` : u)).join(', ');
}

// The angle and torque pickers for results `r`: what was picked stays picked where `r` has
// it, else the defaults.
function fillCoordinatePickers(r) {
  const picked = (id) => [...$(id).selectedOptions].map((o) => o.value);
  const keep = (id, names, defaults) => {
    const had = picked(id).filter((n) => names.includes(n));
    fillSelect($(id), names, had.length ? had : defaults.filter((n) => names.includes(n)));
  };
  keep('angle-pick', r.angleNames, ['hip_flexion_l', 'hip_flexion_r', 'knee_angle_l', 'knee_angle_r', 'elbow_flex_l', 'elbow_flex_r']);
  // The knee is a hinge in the paper model and three rotations (moments about its child
  // frame's axes; z is the flexion axis) in the default one.
  const tdef = ['knee_angle_l_moment', 'knee_angle_r_moment', 'knee_l_z_moment', 'knee_r_z_moment', 'elbow_flex_l_moment', 'elbow_flex_r_moment'];
  keep('torque-pick', kinetics(r).names, tdef);
}

function fillPickers() {
  const r = state.results;
  const worst = Object.entries(r.summary.markers).sort((a, b) => b[1].max_mm - a[1].max_mm)[0]?.[0];
  fillSelect($('marker-pick'), r.markerNames, [worst ?? r.markerNames[0]]);
  fillCoordinatePickers(r);
  // Gait-cycle plots where the trial's events give strides.
  const n = gaitCycles(r).length;
  const opt = $('plot-x').querySelector('option[value="cycle"]');
  opt.disabled = n === 0;
  opt.textContent = n ? `gait cycle (%, ${n} strides)` : 'gait cycle (%: no strides in the events)';
  if (n === 0) $('plot-x').value = 'time';
}
for (const id of ['marker-pick', 'angle-pick', 'torque-pick', 'torque-unit', 'plot-x']) $(id).addEventListener('change', () => { drawPlots(); updateView(); });

// ---------------------------------------------------------------- plots
// The plots' boxes as the layout last had them. Asking the DOM for them while the page is
// being changed (a run's first frames fill the pickers and create the plots) forces a layout
// per plot: tens of ms each on a small machine, with the main thread blocked.
const plotBoxes = new Map();
if (typeof ResizeObserver === 'function') {
  const watch = new ResizeObserver((entries) => { for (const e of entries) plotBoxes.set(e.target, e.contentRect); });
  for (const id of ['plot-marker', 'plot-error', 'plot-angles', 'plot-torques']) watch.observe($(id));
}

const COLOURS = ['#1f77b4', '#d95f02', '#1b9e77', '#7570b3', '#e7298a', '#66a61e', '#a6761d', '#666666'];

// `unlisted`: indices into `names` of series drawn but left out of the legend. `opts`:
// `dashes` (per series, overriding the dash the name implies), `xLabel`, `draw` (the hook
// that draws the cursor and the events; time plots by default) and `seek` (a clicked x index
// to a frame; the index itself by default).
function makePlot(el, title, names, columns, unit, colours = names.map((_, i) => COLOURS[i % COLOURS.length]), unlisted = [], opts2 = {}) {
  const rect = plotBoxes.get(el) ?? el.getBoundingClientRect();
  const width = Math.max(200, rect.width - 4);
  // Leave room for the legend (one line per two or three series).
  const height = Math.max(110, rect.height - 30 - 12 * Math.ceil((names.length - unlisted.length) / 3));
  const series = [{ label: 't (s)' }];
  names.forEach((n, i) => series.push({
    label: n,
    stroke: colours[i],
    width: 1.25,
    dash: opts2.dashes?.[i] ?? (n.endsWith('model') ? [6, 3] : n.includes('fill') || n.startsWith('not measured') ? [2, 3] : undefined),
    spanGaps: false,
  }));
  const cycle = opts2.xLabel !== undefined;
  const opts = {
    title, width, height, series,
    scales: { x: { time: false } },
    axes: [{ label: opts2.xLabel ?? 's', size: 30 }, { label: unit, size: 50 }],
    legend: { live: false, markers: { width: 1 } },
    // The time plots share their cursor; a gait-cycle plot's x is not time.
    cursor: cycle ? {} : { sync: { key: 'markerspace-time' } },
    hooks: {
      draw: [opts2.draw ?? ((u) => { drawEvents(u); drawCursor(u); })],
    },
    plugins: [clickToSeek(opts2.seek ?? ((idx) => idx))],
  };
  el.replaceChildren();
  const u = new uPlot(opts, columns, el);
  const rows = u.root.querySelectorAll('.u-legend .u-series');
  // (A legend that is not live may leave out the x series' row.)
  const off = rows.length - names.length;
  for (const i of unlisted) if (rows[i + off]) rows[i + off].style.display = 'none';
  return u;
}

// The page's accent colour (the theme's), read once per theme: asking for a computed style
// in each plot's draw recalculates the page's styles whenever the DOM changed since.
let accent = null;
matchMedia('(prefers-color-scheme: dark)').addEventListener('change', () => { accent = null; });
function accentColour() {
  accent ??= getComputedStyle(document.body).getPropertyValue('--accent').trim() || '#1f5fbf';
  return accent;
}

function drawCursor(u) {
  const r = state.results;
  if (!r) return;
  const t = r.time[state.frame];
  const x = u.valToPos(t, 'x', true);
  const { ctx } = u;
  ctx.save();
  ctx.strokeStyle = accentColour();
  ctx.lineWidth = 1.5 * devicePixelRatio;
  ctx.beginPath();
  ctx.moveTo(x, u.bbox.top);
  ctx.lineTo(x, u.bbox.top + u.bbox.height);
  ctx.stroke();
  ctx.restore();
}

// The trial's events on a time plot: a line at each, solid for a foot strike and dashed for
// a foot off, in its side's colour, and labelled (L/R, FS/FO) so colour is not all that tells
// them apart.
const SIDE_COLOURS = { left: '#c0392b', right: '#1a7f4b', general: '#777777' };
function drawEvents(u) {
  const ev = state.results?.summary?.events;
  if (!Array.isArray(ev) || ev.length === 0) return;
  const { ctx } = u;
  const dpr = devicePixelRatio;
  ctx.save();
  ctx.lineWidth = dpr;
  ctx.font = `${9 * dpr}px sans-serif`;
  ctx.textAlign = 'center';
  // A label only where it does not run into the one before (a short plot of a long trial).
  let free = -Infinity;
  for (const e of ev) {
    const x = u.valToPos(e.time_s, 'x', true);
    if (!(x >= u.bbox.left && x <= u.bbox.left + u.bbox.width)) continue;
    const colour = SIDE_COLOURS[e.side] ?? SIDE_COLOURS.general;
    ctx.strokeStyle = colour;
    ctx.fillStyle = colour;
    ctx.setLineDash(e.kind === 'strike' ? [] : e.kind === 'off' ? [4 * dpr, 3 * dpr] : [dpr, 3 * dpr]);
    ctx.beginPath();
    ctx.moveTo(x, u.bbox.top + 10 * dpr);
    ctx.lineTo(x, u.bbox.top + u.bbox.height);
    ctx.stroke();
    const side = e.side === 'left' ? 'L' : e.side === 'right' ? 'R' : '';
    const what = e.kind === 'strike' ? 'FS' : e.kind === 'off' ? 'FO' : e.label.slice(0, 6);
    const label = `${side}${what}`;
    const w = ctx.measureText(label).width;
    if (x - w / 2 >= free) {
      ctx.fillText(label, x, u.bbox.top + 8 * dpr);
      free = x + w / 2 + 3 * dpr;
    }
  }
  ctx.restore();
}

function clickToSeek(seek) {
  return {
    hooks: {
      init: (u) => {
        u.over.addEventListener('click', () => {
          const idx = u.cursor.idx;
          if (idx !== null && idx !== undefined) setFrame(seek(idx));
        });
      },
    },
  };
}

function column(arr, stride, k, frames, scale = 1) {
  const out = new Float64Array(frames);
  for (let f = 0; f < frames; f++) {
    const v = arr[f * stride + k];
    out[f] = Number.isFinite(v) ? v * scale : NaN;
  }
  return Array.from(out, (v) => (Number.isNaN(v) ? null : v));
}

function clearPlots() {
  pendingPlots = null;
  for (const p of Object.values(state.plots)) if (p && p.destroy) p.destroy();
  state.plots = {};
  for (const id of ['plot-marker', 'plot-error', 'plot-angles', 'plot-torques']) $(id).replaceChildren();
}

function drawPlots() {
  const r = state.results;
  if (!r) return;
  const time = Array.from(r.time);
  const m = r.markerNames.length;
  const mk = Math.max(0, r.markerNames.indexOf($('marker-pick').value));
  const name = r.markerNames[mk];
  // A filled sample (a gap the conditioning closed) is drawn apart from the measured ones,
  // dotted, in the marker plot and in the error plot: the summary's errors leave it out.
  const isFilled = (f) => r.filled && r.filled[f * m + mk] === 1;
  let anyFilled = false;
  for (let f = 0; f < r.frames && !anyFilled; f++) anyFilled = isFilled(f);
  const split = (col) => [col.map((v, f) => (isFilled(f) ? null : v)), col.map((v, f) => (isFilled(f) ? v : null))];
  // The marker plot's fill joins the measured samples either side of it.
  const near = (f) => isFilled(f) || (f > 0 && isFilled(f - 1)) || (f + 1 < r.frames && isFilled(f + 1));
  const mcols = [];
  const mnames = [];
  const mcolours = [];
  const fills = [];
  // Each coordinate about the measured mean, so the three shapes share one axis (the means
  // are in the legend).
  for (const [a, axis] of ['x', 'y', 'z'].entries()) {
    const [meas, fill] = split(column(r.measured, m * 3, mk * 3 + a, r.frames, 1000));
    const valid = meas.filter((v) => v !== null);
    const mean = valid.length ? valid.reduce((p, v) => p + v, 0) / valid.length : 0;
    const less = (v) => (v === null ? null : v - mean);
    mcols.push(meas.map(less));
    mnames.push(`${axis} measured (${mean.toFixed(0)} mm +)`);
    mcolours.push(COLOURS[a]);
    mcols.push(column(r.model, m * 3, mk * 3 + a, r.frames, 1000).map(less));
    mnames.push(`${axis} model`);
    mcolours.push(COLOURS[a]);
    if (anyFilled) fills.push(fill.map((v, f) => (near(f) ? less(meas[f] ?? v) : null)));
  }
  // The fills last, one legend entry for the three.
  fills.forEach((col, a) => {
    mcols.push(col);
    mnames.push(a === 0 ? 'filled (dotted)' : `${'xyz'[a]} filled`);
    mcolours.push(COLOURS[a]);
  });
  const unlisted = fills.length ? [mnames.length - 2, mnames.length - 1] : [];
  const [emeas, efill] = split(column(r.errors, m, mk, r.frames));
  const ecols = anyFilled ? [emeas, efill] : [emeas];
  const enames = anyFilled ? ['error', 'filled (not counted)'] : ['error'];
  const sel = (id) => [...$(id).selectedOptions].map((o) => o.value);
  // Moments per kilogram of body mass, as clinical gait reports give them (the root's
  // residual forces then N/kg). While a run streams in, the mass its frames are at.
  const mass = r.summary?.mass_kg ?? r.massKg;
  const perKg = $('torque-unit').value === 'kg' && mass > 0;
  const kin = kinetics(r);
  const torques = perKg ? kin.values.map((v) => v / mass) : kin.values;
  // Forces (the ground reactions, the root's residual force) and powers share the axis.
  const tunit = kineticsUnit(sel('torque-pick'), perKg);
  // Against the gait cycle where the trial's strides allow (a run still streaming in has
  // none yet), else over time.
  const strides = gaitCycles(r);
  const cycles = $('plot-x').value === 'cycle' && strides.length > 0;
  const ap = cycles ? null : coordinatePlot(r, sel('angle-pick'), r.angleNames, r.angles, 'angles');
  const tp = cycles ? null : coordinatePlot(r, sel('torque-pick'), kin.names, torques, 'torques');
  const ttitle = r.provisional
    ? `joint torques (first pass, at an assumed ${Number(mass).toFixed(0)} kg: the force platforms' weighing follows)`
    : 'joint torques';
  // While a run streams in, its plots are updated in place (re-creating them each chunk
  // costs the page more than the data does).
  const key = r.live ? [r.frames, name, anyFilled, ap.names.join(','), tp.names.join(','), tunit, ttitle].join(':') : null;
  if (key && state.plots.marker && state.plots.liveKey === key) {
    state.plots.marker.setData([time, ...mcols]);
    state.plots.error.setData([time, ...ecols]);
    state.plots.angles?.setData([time, ...ap.columns]);
    state.plots.torques?.setData([time, ...tp.columns]);
    return;
  }
  clearPlots();
  state.plots.liveKey = key;
  // Each coordinate's series share a colour: measured solid, model dashed, filled dotted.
  state.plots.marker = makePlot($('plot-marker'), `${name}: measured vs reconstructed`, mnames, [time, ...mcols], 'mm − mean', mcolours, unlisted);
  state.plots.error = makePlot($('plot-error'), `${name}: error`, enames, [time, ...ecols], 'mm', [COLOURS[0], COLOURS[1]]);
  if (cycles) {
    const percent = Array.from({ length: 101 }, (_, k) => k);
    for (const [slot, id, title, pick, all, values, kind, unit] of [
      ['angles', 'plot-angles', 'joint angles over the gait cycle', 'angle-pick', r.angleNames, r.angles, 'angles', 'deg'],
      ['torques', 'plot-torques', 'joint torques over the gait cycle', 'torque-pick', kin.names, torques, 'torques', tunit],
    ]) {
      const p = cyclePlot(r, strides, sel(pick), all, values, kind);
      state.plots[slot] = makePlot($(id), title, p.names, [percent, ...p.columns], unit, p.colours, p.unlisted, {
        dashes: p.dashes,
        xLabel: '% of stride',
        draw: (u) => drawCycleMarks(u, p.used),
        seek: (idx) => frameAtPercent(r, p.used, idx),
      });
    }
    return;
  }
  const coordinatePlots = () => {
    state.plots.angles = makePlot($('plot-angles'), 'joint angles', ap.names, [time, ...ap.columns], 'deg', ap.colours, ap.unlisted);
    state.plots.torques = makePlot($('plot-torques'), ttitle, tp.names, [time, ...tp.columns], tunit, tp.colours, tp.unlisted);
  };
  // While a run streams in, the angle and torque plots are made in a task of their own (or
  // with the next chunk): the first frames' handling (the view's skeleton, the pickers, four
  // new plots) would otherwise hold the main thread for one long stretch. Unless the plots
  // were replaced meanwhile.
  if (!key) { coordinatePlots(); return; }
  const plots = state.plots;
  deferPlots(() => { if (state.plots === plots && !plots.angles) coordinatePlots(); });
}

// The strides of the summary's gait cycles that are well formed (older bundles have none).
function gaitCycles(r) {
  const c = r.summary?.gait_cycles;
  return Array.isArray(c) ? c.filter((s) => (s.side === 'left' || s.side === 'right') && Number.isFinite(s.start_s) && s.end_s > s.start_s) : [];
}

// Which side's strides a column goes over: `_l`/`_r` at its end or `_l_`/`_r_` inside
// (knee_angle_l, knee_l_z_moment); null for the pelvis, the trunk and the head.
function columnSide(name) {
  const has = (s) => name.endsWith(`_${s}`) || name.includes(`_${s}_`);
  const l = has('l');
  const rt = has('r');
  return l && !rt ? 'left' : rt && !l ? 'right' : null;
}

// A per-frame column (null where missing) at 0, 1, …, 100 % of a stride, linearly between
// frames as gait_cycles.csv has it (export::write_gait_cycles_csv, cycles::normalise_to_cycle);
// and a per-frame mask at the nearest frame.
function overStride(r, col, stride) {
  const t0 = r.time[0];
  return Array.from({ length: 101 }, (_, k) => {
    const x = Math.min(r.frames - 1, Math.max(0, (stride.start_s + (stride.end_s - stride.start_s) * k / 100 - t0) * r.rate));
    const i = Math.floor(x);
    const j = Math.min(r.frames - 1, i + 1);
    const a = col[i];
    const b = col[j];
    return a === null || b === null ? null : a + (b - a) * (x - i);
  });
}
function maskOverStride(r, mask, stride) {
  const t0 = r.time[0];
  return Uint8Array.from({ length: 101 }, (_, k) => mask[Math.min(r.frames - 1, Math.max(0, Math.round((stride.start_s + (stride.end_s - stride.start_s) * k / 100 - t0) * r.rate)))]);
}

// Solid where measured, and where not (mask), dotted joined to the solid either side.
function splitByMask(col, mask) {
  const near = (f) => mask[f] || (f > 0 && mask[f - 1]) || (f + 1 < col.length && mask[f + 1]);
  return [col.map((v, f) => (mask[f] ? null : v)), col.map((v, f) => (near(f) ? v : null))];
}

// The series of a gait-cycle plot: each chosen column over each stride of its side (an
// unsided one over both, the right's dashed), in the column's colour; one legend entry per
// column, naming its strides; frames not measured dotted, as on the time plots.
function cyclePlot(r, strides, chosen, all, values, kind) {
  const names = [];
  const columns = [];
  const colours = [];
  const dashes = [];
  const unlisted = [];
  const dotted = [];
  const used = new Set();
  chosen.forEach((n, i) => {
    const col = column(values, all.length, all.indexOf(n), r.frames);
    const mask = unmeasuredMask(r, n, kind);
    const side = columnSide(n);
    const colour = COLOURS[i % COLOURS.length];
    const mine = strides.filter((s) => !side || s.side === side);
    mine.forEach((s, j) => {
      used.add(s);
      let v = overStride(r, col, s);
      if (mask) {
        const [solid, dot] = splitByMask(v, maskOverStride(r, mask, s));
        if (dot.some((x) => x !== null)) dotted.push({ col: dot, colour });
        v = solid;
      }
      const sides = side ? `${mine.length} ${side} stride${mine.length === 1 ? '' : 's'}` : `${mine.length} strides, right dashed`;
      names.push(j === 0 ? `${n} (${sides})` : `${n} ${s.side} ${j + 1}`);
      if (j > 0) unlisted.push(names.length - 1);
      columns.push(v);
      colours.push(colour);
      dashes.push(!side && s.side === 'right' ? [6, 3] : undefined);
    });
  });
  const plot = { names, columns, colours, dashes, unlisted, used: [...used] };
  addDotted(plot, dotted);
  return plot;
}

// The dotted (not measured) series after a plot's others, one legend entry for them all.
function addDotted(plot, dotted) {
  dotted.forEach((d, k) => {
    plot.names.push(k === 0 ? 'not measured (dotted)' : `not measured ${k + 1}`);
    if (k > 0) plot.unlisted.push(plot.names.length - 1);
    plot.columns.push(d.col);
    plot.colours.push(d.colour);
    plot.dashes?.push([2, 3]);
  });
}

// A gait-cycle plot's marks: each side's mean foot off (dashed, in its colour, labelled),
// and where the time cursor falls in the stride of each side that holds it.
function drawCycleMarks(u, strides) {
  const r = state.results;
  const { ctx } = u;
  const dpr = devicePixelRatio;
  ctx.save();
  ctx.font = `${9 * dpr}px sans-serif`;
  ctx.textAlign = 'center';
  ctx.lineWidth = dpr;
  for (const side of ['left', 'right']) {
    const offs = strides.filter((s) => s.side === side && Number.isFinite(s.foot_off_percent)).map((s) => s.foot_off_percent);
    if (offs.length === 0) continue;
    const mean = offs.reduce((a, b) => a + b, 0) / offs.length;
    const x = u.valToPos(mean, 'x', true);
    ctx.strokeStyle = SIDE_COLOURS[side];
    ctx.fillStyle = SIDE_COLOURS[side];
    ctx.setLineDash([4 * dpr, 3 * dpr]);
    ctx.beginPath();
    ctx.moveTo(x, u.bbox.top + 20 * dpr);
    ctx.lineTo(x, u.bbox.top + u.bbox.height);
    ctx.stroke();
    // The right's label a line below the left's: the two are often a few % apart.
    ctx.fillText(`${side === 'left' ? 'L' : 'R'}FO ${mean.toFixed(0)} %`, x, u.bbox.top + (side === 'left' ? 8 : 18) * dpr);
  }
  if (r) {
    const t = r.time[state.frame];
    ctx.setLineDash([]);
    ctx.lineWidth = 1.5 * dpr;
    ctx.strokeStyle = accentColour();
    for (const side of ['left', 'right']) {
      const s = strides.find((c) => c.side === side && t >= c.start_s && t <= c.end_s);
      if (!s) continue;
      const x = u.valToPos(100 * (t - s.start_s) / (s.end_s - s.start_s), 'x', true);
      ctx.beginPath();
      ctx.moveTo(x, u.bbox.top);
      ctx.lineTo(x, u.bbox.top + u.bbox.height);
      ctx.stroke();
    }
  }
  ctx.restore();
}

// A click at `percent` of the stride: the frame there in the stride that holds the time
// cursor, else in the first stride plotted.
function frameAtPercent(r, strides, percent) {
  const t = r.time[state.frame];
  const s = strides.find((c) => t >= c.start_s && t <= c.end_s) ?? strides[0];
  if (!s) return state.frame;
  return Math.round((s.start_s + (s.end_s - s.start_s) * percent / 100 - r.time[0]) * r.rate);
}

// Frames (indices from the output's first) where column `name` of the angles or torques
// (`kind`) was not measured: the summary's `unmeasured` spans (file frame numbers), where no
// marker on that joint's segment or further out was seen. Null where there are none.
function unmeasuredMask(r, name, kind) {
  const spans = r.summary?.unmeasured;
  if (!Array.isArray(spans)) return null;
  const first = Number(r.summary.first_frame ?? r.firstFrame ?? 0);
  let mask = null;
  for (const s of spans) {
    if (!Array.isArray(s?.[kind]) || !s[kind].includes(name) || !Array.isArray(s.frames)) continue;
    mask ??= new Uint8Array(r.frames);
    const [a, b] = s.frames.map(Number);
    for (let f = Math.max(0, a - first); f <= Math.min(r.frames - 1, b - first); f++) mask[f] = 1;
  }
  return mask;
}

// The series of an angle or torque plot: each chosen column solid where measured and, where
// its joint was not (`unmeasuredMask`), dotted in the same colour, joined to the measured
// samples either side; one legend entry for the dotted ones.
function coordinatePlot(r, chosen, all, values, kind) {
  const names = [];
  const columns = [];
  const colours = [];
  const dotted = [];
  chosen.forEach((n, i) => {
    const col = column(values, all.length, all.indexOf(n), r.frames);
    const mask = unmeasuredMask(r, n, kind);
    const colour = COLOURS[i % COLOURS.length];
    names.push(n);
    colours.push(colour);
    if (!mask) { columns.push(col); return; }
    const [solid, dot] = splitByMask(col, mask);
    columns.push(solid);
    dotted.push({ col: dot, colour });
  });
  const plot = { names, columns, colours, unlisted: [] };
  addDotted(plot, dotted);
  return plot;
}

let resizeTimer = 0;
window.addEventListener('resize', () => { clearTimeout(resizeTimer); resizeTimer = setTimeout(drawPlots, 150); });

// ---------------------------------------------------------------- time cursor, playback
function setFrame(f) {
  const r = state.results;
  if (!r) return;
  state.frame = Math.max(0, Math.min(r.frames - 1, Math.round(f)));
  $('scrub').value = String(state.frame);
  $('time').textContent = `${r.time[state.frame].toFixed(3)} s · frame ${state.frame}`;
  for (const p of Object.values(state.plots)) if (p && p.redraw) p.redraw(false, false);
  updateView();
}

let lastTick = 0;
let playTime = 0;
let lastLiveDraw = 0;
function tick(now) {
  if (!state.playing || !state.results) return;
  const r = state.results;
  const dt = (now - lastTick) / 1000;
  lastTick = now;
  playTime += dt * Number($('speed').value);
  let f = playTime * r.rate;
  const last = r.live ? Math.max(0, (r.done ?? 1) - 1) : r.frames - 1;
  if (r.live && f > last) { playTime = 0; f = 0; }
  if (f > r.frames - 1) {
    if ($('loop').checked) { playTime = 0; f = 0; } else { setPlaying(false); f = r.frames - 1; }
  }
  // While the worker runs, draw at most every 100 ms (every 400 ms with a CPU rasteriser,
  // whose frames take a core from the worker), or less often where a frame costs this thread
  // more: at most a fifth of its time goes to playback. Time still runs at the chosen speed;
  // frames in between are skipped.
  const pace = Math.max(view?.view?.software() ? 400 : 100, 5 * (view?.drawCost ?? 0));
  if (!r.live || now - lastLiveDraw >= pace) {
    lastLiveDraw = now;
    setFrame(f);
  }
  requestAnimationFrame(tick);
}
function setPlaying(on) {
  state.playing = on && !!state.results;
  $('play').textContent = state.playing ? '❚❚' : '▶';
  if (state.playing) {
    playTime = state.results.time[state.frame];
    lastTick = performance.now();
    requestAnimationFrame(tick);
  }
}
$('play').addEventListener('click', () => { state.pausedByUser = state.playing; setPlaying(!state.playing); });
$('step-back').addEventListener('click', () => { state.pausedByUser = true; setPlaying(false); setFrame(state.frame - 1); });
$('step-fwd').addEventListener('click', () => { state.pausedByUser = true; setPlaying(false); setFrame(state.frame + 1); });
$('scrub').addEventListener('input', (e) => { setFrame(Number(e.target.value)); if (state.playing) playTime = state.results.time[state.frame]; });
document.addEventListener('keydown', (e) => {
  if (e.target.closest('input, select, textarea') && e.target.type !== 'range') return;
  if (!state.results) return;
  const last = state.results.frames - 1;
  const keys = { ' ': () => { state.pausedByUser = state.playing; setPlaying(!state.playing); }, ArrowLeft: () => setFrame(state.frame - 1), ArrowRight: () => setFrame(state.frame + 1), Home: () => setFrame(0), End: () => setFrame(last) };
  const k = keys[e.key];
  if (k) { e.preventDefault(); if (e.key !== ' ') { state.pausedByUser = true; setPlaying(false); } k(); }
});

// ---------------------------------------------------------------- exports
function download(name, content, type = 'text/plain') {
  const blob = content instanceof Blob ? content : new Blob([content], { type: typeof content === 'string' ? type : 'application/octet-stream' });
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url; a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

function fillExports() {
  const r = state.results;
  const menu = $('export-menu');
  menu.replaceChildren();
  const files = r.files;
  const all = document.createElement('button');
  all.type = 'button';
  all.dataset.testid = 'export-zip';
  if (!files) {
    all.disabled = true;
    all.textContent = 'preparing the files…';
    menu.append(all);
    return;
  }
  all.textContent = `All (${r.name}_reconstruction.zip)`;
  all.addEventListener('click', () => download(`${r.name}_reconstruction.zip`, zipFiles(files)));
  menu.append(all);
  // Every trial of the session reconstructed so far, a folder each.
  const session = [...(state.kept?.values() ?? [])].filter((k) => k.files);
  if (session.length > 1) {
    const st = state.c3d[state.staticIndex];
    const zipName = `${st ? st.name.replace(/\.c3d$/i, '') : 'markerspace'}_session.zip`;
    const b = document.createElement('button');
    b.type = 'button';
    b.dataset.testid = 'export-session';
    b.textContent = `Session, ${session.length} trials (${zipName})`;
    b.addEventListener('click', () => {
      const all = {};
      for (const k of session) for (const [n, v] of Object.entries(k.files)) all[`${k.name}/${n}`] = v;
      download(zipName, zipFiles(all));
    });
    menu.append(b);
  }
  for (const n of Object.keys(files)) {
    const b = document.createElement('button');
    b.type = 'button';
    b.textContent = `${r.name}_${n}`;
    b.dataset.file = n;
    b.addEventListener('click', async () => download(`${r.name}_${n}`, new Blob([await fileBytes(files[n])], { type: n.endsWith('.c3d') ? 'application/octet-stream' : 'text/plain' })));
    menu.append(b);
  }
}

// ---------------------------------------------------------------- 3D view
let view = null;

function upVector(axis) {
  const sign = axis.startsWith('-') ? -1 : 1;
  const a = axis.replace(/^[+-]/, '');
  return [a === 'X' ? sign : 0, a === 'Y' ? sign : 0, a === 'Z' ? sign : 0];
}

function setViewSkeleton(res) {
  if (!view) return;
  const sk = res.skeleton;
  view.setSkeleton({
    parents: sk ? sk.parents : [],
    markerBodies: sk ? sk.marker_bodies : res.markerNames.map(() => -1),
    up: sk?.up ?? [0, 0, 1],
  });
  // The force platforms' outlines: the results' summary's, or while a run streams the
  // trial's as opened.
  view.setPlates(Float32Array.from((res.summary?.force_platforms ?? res.plates ?? []).flat(2)));
}

// A subject who crosses the lab (a walk, a run-up) leaves a camera fitted on the first frame,
// which shows about 2 m either side of a standing subject: past 1.5 m the view follows the
// pelvis by itself (a throw's stride, about 1 m, stays in view), unless the user has set
// "follow pelvis" themselves.
const FOLLOW_TRAVEL_M = 1.5;

/** The farthest the pelvis gets along the floor from where it first is, over `frames` (m). */
function pelvisTravel(res, frames) {
  const nb = res.skeleton?.parents.length ?? 0;
  if (!nb || !res.bodies) return 0;
  const up = res.skeleton.up ?? [0, 0, 1];
  let start = null;
  let far = 0;
  for (let f = 0; f < frames; f++) {
    const o = f * nb * 3;
    const p = [res.bodies[o], res.bodies[o + 1], res.bodies[o + 2]];
    if (!p.every(Number.isFinite)) continue;
    const h = p[0] * up[0] + p[1] * up[1] + p[2] * up[2];
    const g = [p[0] - h * up[0], p[1] - h * up[1], p[2] - h * up[2]];
    if (!start) { start = g; continue; }
    far = Math.max(far, Math.hypot(g[0] - start[0], g[1] - start[1], g[2] - start[2]));
  }
  return far;
}

function autoFollow(res, frames) {
  const box = $('follow');
  if (state.followSetByUser) return;
  const travel = pelvisTravel(res, frames);
  const on = travel > FOLLOW_TRAVEL_M;
  box.closest('label').title = on
    ? `Keep the pelvis in the middle (on by itself: the pelvis travels ${travel.toFixed(1)} m)`
    : 'Keep the pelvis in the middle';
  if (box.checked === on) return;
  box.checked = on;
  view?.setOption('follow', on);
}

function selectedMarker() {
  const r = state.results;
  return r ? r.markerNames.indexOf($('marker-pick').value) : -1;
}

function updateView() {
  const r = state.results;
  if (!view || !r) return;
  const f = state.frame;
  const m = r.markerNames.length;
  const nb = r.skeleton ? r.skeleton.parents.length : 0;
  view.setSelection(selectedMarker(), view.hovered ?? -1);
  view.setFrame({
    bodies: r.bodies && nb ? r.bodies.subarray(f * nb * 3, (f + 1) * nb * 3) : new Float32Array(0),
    measured: r.measured.subarray(f * m * 3, (f + 1) * m * 3),
    model: r.model.subarray(f * m * 3, (f + 1) * m * 3),
    errors: r.errors.subarray(f * m, (f + 1) * m),
    filled: r.filled ? r.filled.subarray(f * m, (f + 1) * m) : undefined,
    grf: grfAt(r, f),
  });
}

/** Frame f's ground reactions (per foot: force N, centre of pressure m), or undefined. */
function grfAt(r, f) {
  const feet = r.grfFeet?.length ?? 0;
  if (!feet || !r.grf || r.grf.length < (f + 1) * feet * 6) return undefined;
  return r.grf.subarray(f * feet * 6, (f + 1) * feet * 6);
}

function placeLabel(el, k, extra = '') {
  const r = state.results;
  const p = k >= 0 && view ? view.markerOnScreen(k) : null;
  if (!r || !p) { el.hidden = true; return; }
  const e = r.errors[state.frame * r.markerNames.length + k];
  const fill = r.filled && r.filled[state.frame * r.markerNames.length + k] === 1 ? ' from the fill (not measured here)' : '';
  el.textContent = `${r.markerNames[k]} ${Number.isFinite(e) ? `${e.toFixed(1)} mm${fill}` : 'not measured'}${extra}`;
  el.style.left = `${p.x}px`;
  el.style.top = `${p.y}px`;
  el.hidden = false;
}

async function startView() {
  view = new View3D($('view'), {
    onPick: (k) => {
      const r = state.results;
      if (!r || k < 0) return;
      $('marker-pick').value = r.markerNames[k];
      drawPlots();
      updateView();
    },
    onHover: (k) => { placeLabel($('view-hover'), k); },
    onStatus: (text) => { $('view-backend').textContent = text; },
  });
  view.afterDraw = () => {
    placeLabel($('view-label'), selectedMarker());
    if ((view.hovered ?? -1) >= 0) placeLabel($('view-hover'), view.hovered);
  };
  try {
    const starting = view.start();
    warmPlots();
    const backend = await starting;
    $('view-backend').textContent = `${backend}${view.view.samples() > 1 ? `, ${view.view.samples()}× MSAA` : ''}${view.view.software() ? ', software' : ''}`;
    $('graphics').textContent = backend;
    if (state.results) { setViewSkeleton(state.results); updateView(); view.fit(); }
  } catch (err) {
    view = null;
    $('view-backend').textContent = 'no 3D view';
    const p = $('view-message');
    p.textContent = `The 3D view cannot draw here: ${err.message}. Everything else works.`;
    p.hidden = false;
    detectGraphics().then((name) => { $('graphics').textContent = name; });
  }
}

for (const b of document.querySelectorAll('[data-preset]')) b.addEventListener('click', () => view?.preset(b.dataset.preset));
$('view-fit').addEventListener('click', () => view?.fit());
$('follow').addEventListener('change', (e) => {
  state.followSetByUser = true;
  view?.setOption('follow', e.target.checked);
});
$('error-lines').addEventListener('change', (e) => view?.setOption('errorLines', e.target.checked));
$('show-forces').addEventListener('change', (e) => view?.setOption('forces', e.target.checked));
$('error-colours').addEventListener('change', (e) => view?.setOption('colourByError', e.target.checked));
$('view-png').addEventListener('click', async () => {
  if (!view) return;
  const blob = await view.png();
  const r = state.results;
  download(`${r ? r.name : 'markerspace'}_view_${String(state.frame).padStart(5, '0')}.png`, blob);
});

// WebM: record the canvas while the whole trial plays once (at the chosen speed).
let recording = null;
$('view-webm').addEventListener('click', () => {
  const r = state.results;
  if (!view || !r || r.live) return;
  if (recording) { recording.stop(); return; }
  if (typeof MediaRecorder === 'undefined' || !view.canvas.captureStream) {
    showError('This browser cannot record the view (no MediaRecorder).');
    return;
  }
  const type = ['video/webm;codecs=vp9', 'video/webm;codecs=vp8', 'video/webm'].find((t) => MediaRecorder.isTypeSupported(t));
  if (!type) { showError('This browser cannot record WebM video.'); return; }
  const stream = view.canvas.captureStream(30);
  const rec = new MediaRecorder(stream, { mimeType: type });
  const parts = [];
  rec.ondataavailable = (e) => { if (e.data.size) parts.push(e.data); };
  rec.onstop = () => {
    recording = null;
    $('view-webm').textContent = '● WebM';
    stream.getTracks().forEach((t) => t.stop());
    setPlaying(false);
    download(`${r.name}_view.webm`, new Blob(parts, { type: 'video/webm' }));
  };
  recording = rec;
  $('view-webm').textContent = '■ stop';
  $('loop').checked = false;
  setFrame(0);
  rec.start(250);
  setPlaying(true);
  // Stop when playback reaches the end.
  const watch = () => {
    if (!recording) return;
    if (!state.playing) { rec.stop(); return; }
    requestAnimationFrame(watch);
  };
  requestAnimationFrame(watch);
});

// A page's first uPlot costs the most (uPlot's code compiled, canvas text's fonts resolved):
// 60–250 ms of the main thread on a small machine. One throwaway plot while the page starts
// (the view's start waits on the graphics adapter meanwhile) takes that pause away from a
// run's first frames, when the page is to show them and stay responsive.
function warmPlots() {
  const u = makePlot(document.createElement('div'), 'warm-up', ['y'], [[0, 1], [0, 1]], 'mm');
  // (uPlot draws in a microtask after it is made.)
  setTimeout(() => u.destroy(), 0);
}

// ---------------------------------------------------------------- graphics backend
async function detectGraphics() {
  if (navigator.gpu) {
    try {
      const adapter = await navigator.gpu.requestAdapter();
      if (adapter) return 'WebGPU';
    } catch {
      // fall through to WebGL2
    }
  }
  const gl = document.createElement('canvas').getContext('webgl2');
  if (gl) return 'WebGL2';
  return 'none (neither WebGPU nor WebGL2 is available: the 3D view cannot draw)';
}

// ---------------------------------------------------------------- start
loadSettings();
spawnWorker();
startView();
// With no file, the page opens on the built-in demo (unless the URL says ?nodemo).
if (!new URLSearchParams(location.search).has('nodemo')) runDemo();
// Hooks for the end-to-end tests and the in-browser benchmark: the same path a drop takes.
async function openBytes(list) {
  await handleFiles(list.map(({ name, bytes }) => new File([bytes], name)));
}
async function demoBytes(seconds) {
  const d = await call({ type: 'demo', seconds });
  return [{ name: 'throw.c3d', bytes: new Uint8Array(d.trial) }, { name: 'throw_static.c3d', bytes: new Uint8Array(d.static) }];
}
// The text of one of the shown results' export files (they are kept packed).
async function fileText(name) {
  return new TextDecoder().decode(await fileBytes(state.results.files[name]));
}
window.markerspace = { state, runDemo, setFrame, setPlaying, openBytes, demoBytes, fileText, ready: () => state.workerReady, view: () => view };
