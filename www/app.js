// The page: starts the compute worker, shows what the core reports, detects the graphics
// backend the 3D view will use (WebGPU, else WebGL2).

const $ = (id) => document.querySelector(`[data-testid="${id}"]`);

function showError(message) {
  const banner = $('error');
  banner.textContent = message;
  banner.hidden = false;
}

function startWorker() {
  let worker;
  try {
    worker = new Worker(new URL('./worker.js', import.meta.url), { type: 'module' });
  } catch (err) {
    showError(`The compute worker could not start: ${err.message}. This browser may not support module workers.`);
    $('core-version').textContent = 'unavailable';
    return;
  }
  worker.onmessage = (event) => {
    const msg = event.data;
    if (msg.type === 'ready') {
      const { version, arch, release } = msg.info;
      $('core-version').textContent = `${version} (${arch}, ${release ? 'release' : 'debug'})`;
      $('core-where').textContent = msg.scope === 'DedicatedWorkerGlobalScope' ? 'Web Worker' : msg.scope;
    } else if (msg.type === 'error') {
      showError(`The compute core reported an error: ${msg.message}`);
    }
  };
  worker.onerror = (event) => {
    event.preventDefault();
    showError(`The compute core failed to load (${event.message || 'worker error'}). Reload the page; if it persists, the build in www/pkg may be missing.`);
    $('core-version').textContent = 'failed';
  };
  worker.postMessage({ type: 'hello' });
}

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

startWorker();
detectGraphics().then((name) => { $('graphics').textContent = name; });
