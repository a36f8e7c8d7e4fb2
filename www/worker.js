// The compute worker: loads the wasm core and answers the page. Reconstruction (conditioning,
// scaling, control) runs here so that the main thread stays free for playback and the UI.
// Protocol (postMessage): page → worker { type: 'hello' }; worker → page
// { type: 'ready', info, scope } or { type: 'error', message }.
import init, { coreInfo } from './pkg/markerspace.js';

const ready = init();

function fail(err) {
  self.postMessage({ type: 'error', message: String(err && err.message ? err.message : err) });
}

self.onmessage = async (event) => {
  const msg = event.data || {};
  try {
    await ready;
    switch (msg.type) {
      case 'hello':
        self.postMessage({ type: 'ready', info: coreInfo(), scope: self.constructor.name });
        break;
      default:
        fail(`the worker does not know the message type "${msg.type}"`);
    }
  } catch (err) {
    fail(err);
  }
};
