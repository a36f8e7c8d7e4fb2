// The compute worker: loads the wasm core and runs everything heavy — reading C3D files,
// conditioning, scaling and the controller — so that the page stays responsive.
//
// Protocol (postMessage), page → worker:
//   { type: 'hello' }
//   { type: 'open', id, name, bytes }                → { type: 'opened', id, name, info }
//   { type: 'demo', seconds }                         → { type: 'demo', trial, static }
//   { type: 'run', id, trial, static, settings }      → { type: 'progress', id, done, total, elapsed }
//                                                       and { type: 'chunk', id, chunk } (frames as they are simulated)…
//                                                       then { type: 'results', id, results }
//                                                       then { type: 'files', id, files } (the export files, packed: Results::packedFile)
// Any failure: { type: 'error', id, message, fatal }; `fatal` (a Rust panic) means the page
// should replace this worker. Cancelling a run is done by the page terminating the worker.
import init, {
  coreInfo, demoTrial, installPanicHook, lastPanic, openC3d, reconstructStreaming,
} from './pkg/markerspace.js';

const ready = init().then(() => installPanicHook());

function post(msg, transfer = []) { self.postMessage(msg, transfer); }

function describe(err) {
  // A Rust panic surfaces as a WebAssembly RuntimeError ("unreachable"); the hook kept why.
  if (err instanceof WebAssembly.RuntimeError) {
    const why = lastPanic();
    return { message: `internal error in the compute core: ${why || err.message}`, fatal: true };
  }
  return { message: String(err && err.message ? err.message : err), fatal: false };
}

function collect(r) {
  const arrays = {
    time: r.time(),
    measured: r.measured(),
    model: r.model(),
    errors: r.errors(),
    filled: r.filled(),
    angles: r.angles(),
    torques: r.torques(),
    bodies: r.bodies(),
    grf: r.grf(),
    powers: r.powers(),
  };
  const out = {
    frames: r.frames(),
    rate: r.rate(),
    markerNames: r.markerNames(),
    angleNames: r.angleNames(),
    torqueNames: r.torqueNames(),
    summary: JSON.parse(r.summaryJson()),
    skeleton: JSON.parse(r.skeleton()),
    grfFeet: r.grfFeet(),
    powerNames: r.powerNames(),
    ...arrays,
  };
  return [out, Object.values(arrays).map((a) => a.buffer)];
}

self.onmessage = async (event) => {
  const msg = event.data || {};
  try {
    await ready;
    switch (msg.type) {
      case 'hello':
        post({ type: 'ready', info: coreInfo(), scope: self.constructor.name });
        // Warm up: the engine first runs wasm from a quick baseline compile and optimises the
        // hot functions once they have run a while. A short reconstruction now (0.4 s of the
        // synthetic throw, ~50 ms) gets the controller optimised before the user's first run
        // instead of during it. Messages that arrive meanwhile wait for it.
        setTimeout(() => {
          try {
            const d = demoTrial(1.0);
            reconstructStreaming(d.trial, d.static, {}, () => true, undefined).free();
          } catch { /* only a warm-up */ }
        }, 0);
        break;
      case 'open':
        post({ type: 'opened', id: msg.id, name: msg.name, info: openC3d(new Uint8Array(msg.bytes), msg.name) });
        break;
      case 'demo': {
        const d = demoTrial(msg.seconds || 2.5);
        post({ type: 'demo', trial: d.trial, static: d.static }, [d.trial.buffer, d.static.buffer]);
        break;
      }
      case 'run': {
        const progress = (done, total, elapsed) => {
          post({ type: 'progress', id: msg.id, done, total, elapsed });
          return true;
        };
        const chunk = (c) => {
          post({ type: 'chunk', id: msg.id, chunk: c }, [c.model.buffer, c.measured.buffer, c.errors.buffer, c.filled.buffer, c.bodies.buffer, c.grf.buffer, c.angles.buffer, c.torques.buffer, c.powers.buffer]);
        };
        const r = reconstructStreaming(
          new Uint8Array(msg.trial),
          msg.static ? new Uint8Array(msg.static) : undefined,
          msg.settings || {},
          progress,
          chunk,
        );
        // The summary, plots and view first; the export files (formatting them takes longer
        // than everything else in this message) follow in their own message.
        const [results, transfer] = collect(r);
        post({ type: 'results', id: msg.id, results }, transfer);
        // Packed (deflated by the core, `Results::packedFile`): a long trial's files run to
        // hundreds of MB, which the page would otherwise hold as text for as long as it keeps
        // the results. Between files the worker answers other messages (a file opened
        // meanwhile).
        const packed = {};
        try {
          for (const name of r.fileNames()) {
            packed[name] = r.packedFile(name);
            await new Promise((resolve) => { setTimeout(resolve, 0); });
          }
        } finally {
          r.free();
        }
        post({ type: 'files', id: msg.id, files: packed }, Object.values(packed).map((p) => p.data.buffer));
        break;
      }
      default:
        post({ type: 'error', id: msg.id, message: `the worker does not know the message type "${msg.type}"`, fatal: false });
    }
  } catch (err) {
    post({ type: 'error', id: msg.id, ...describe(err) });
  }
};
