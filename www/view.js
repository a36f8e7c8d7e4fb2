// The 3D view on the main thread: the wasm core's `View` (wgpu: WebGPU, else WebGL2) on the
// page's canvas. This module owns the canvas size, the gestures (mouse, touch, keys) and
// drawing on demand; the app hands it frames and selections.
import init, { createView } from './pkg/markerspace.js';

export class View3D {
  constructor(canvas, { onPick, onHover, onStatus }) {
    this.canvas = canvas;
    this.view = null;
    this.onPick = onPick;
    this.onHover = onHover;
    this.onStatus = onStatus;
    this.pending = false;
    this.options = { errorLines: true, colourByError: true, follow: false, forces: true };
    this.pointers = new Map();
    this.frameData = null;
  }

  /** Start the renderer; resolves to the backend name, or throws with why it cannot draw. */
  async start() {
    await init();
    this.sizeCanvas();
    this.view = await createView(this.canvas);
    this.applyOptions();
    // The first frame now, while the page starts: it compiles every pipeline's shaders.
    this.drawNow();
    new ResizeObserver(() => this.resize()).observe(this.canvas);
    // Device-pixel-ratio changes (moving the window to another screen, zooming).
    const watchDpr = () => {
      matchMedia(`(resolution: ${devicePixelRatio}dppx)`).addEventListener('change', () => { this.resize(); watchDpr(); }, { once: true });
    };
    watchDpr();
    this.bindGestures();
    return this.view.backend();
  }

  async restart() {
    try {
      this.view?.free();
    } catch { /* already gone */ }
    this.view = null;
    const canvas = this.canvas.cloneNode();
    this.canvas.replaceWith(canvas);
    this.canvas = canvas;
    this.view = await createView(canvas);
    this.applyOptions();
    this.bindGestures();
    new ResizeObserver(() => this.resize()).observe(canvas);
    if (this.skeleton) this.setSkeleton(this.skeleton);
    if (this.plates) this.setPlates(this.plates);
    if (this.frameData) this.setFrame(this.frameData);
    this.onStatus?.(`${this.view.backend()} (restored after a lost context)`);
  }

  sizeCanvas() {
    const r = this.canvas.getBoundingClientRect();
    const w = Math.max(1, Math.round(r.width * devicePixelRatio));
    const h = Math.max(1, Math.round(r.height * devicePixelRatio));
    const changed = this.canvas.width !== w || this.canvas.height !== h;
    this.canvas.width = w;
    this.canvas.height = h;
    return changed;
  }

  resize() {
    if (!this.view) return;
    if (this.sizeCanvas()) {
      this.view.resize(this.canvas.width, this.canvas.height);
      this.draw();
    }
  }

  applyOptions() {
    this.view?.setOptions(this.options.errorLines, this.options.colourByError, this.options.follow, this.options.forces);
    // The background follows the system's theme, as the page does.
    const dark = matchMedia('(prefers-color-scheme: dark)');
    this.view?.setDark(dark.matches);
    if (!this.watchingTheme) {
      this.watchingTheme = true;
      dark.addEventListener('change', () => { this.applyOptions(); this.draw(); });
    }
  }

  setOption(name, on) {
    this.options[name] = on;
    this.applyOptions();
    this.draw();
  }

  setSkeleton({ parents, markerBodies, up }) {
    this.skeleton = { parents, markerBodies, up };
    if (!this.view) return;
    this.view.setSkeleton(Int32Array.from(parents), Int32Array.from(markerBodies));
    if (up) this.view.setUp(up[0], up[1], up[2]);
  }

  /** The force platforms' corners (plates × 4 × 3, m; a Float32Array, may be empty). */
  setPlates(corners) {
    this.plates = corners;
    this.view?.setPlates(corners);
  }

  /** { bodies, measured, model, errors, filled, grf } for one frame (typed-array views;
   * filled and grf — per foot the force, N, and its centre of pressure, m — may be absent). */
  setFrame(f) {
    this.frameData = f;
    if (!this.view) return;
    this.view.setFrame(f.bodies, f.measured, f.model, f.errors, f.filled ?? new Uint8Array(0));
    this.view.setForces(f.grf ?? new Float32Array(0));
    this.draw();
  }

  setSelection(selected, hovered = -1) {
    this.selected = selected;
    this.view?.setSelection(selected, hovered);
    this.draw();
  }

  fit() { this.view?.fit(); this.draw(); }
  preset(name) { this.view?.preset(name); this.draw(); }

  /** Draw on the next animation frame (one draw however many changes came before it). */
  draw() {
    if (this.pending || !this.view) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.drawNow();
    });
  }

  drawNow() {
    if (!this.view) return;
    if (this.view.lost()) { this.restart(); return; }
    const t0 = performance.now();
    this.view.render();
    // What one frame costs this thread (ms, smoothed): playback during a run paces on it.
    const ms = performance.now() - t0;
    this.drawCost = this.drawCost === undefined ? ms : 0.7 * this.drawCost + 0.3 * ms;
    this.afterDraw?.();
  }

  /** Canvas pixel of marker k, or null. */
  markerOnScreen(k) {
    const p = this.view?.markerOnScreen(k);
    return p && p.length === 2 ? { x: p[0] / devicePixelRatio, y: p[1] / devicePixelRatio } : null;
  }

  /** The current view as a PNG blob (drawn and read in the same task). */
  async png() {
    this.drawNow();
    return new Promise((resolve) => this.canvas.toBlob(resolve, 'image/png'));
  }

  bindGestures() {
    const c = this.canvas;
    c.addEventListener('webglcontextlost', (e) => { e.preventDefault(); this.onStatus?.('graphics context lost: restoring…'); });
    c.addEventListener('webglcontextrestored', () => this.restart());
    c.tabIndex = 0;
    const px = (e) => {
      const r = c.getBoundingClientRect();
      return { x: (e.clientX - r.left) * devicePixelRatio, y: (e.clientY - r.top) * devicePixelRatio, h: r.height };
    };
    let moved = 0;
    c.addEventListener('pointerdown', (e) => {
      c.setPointerCapture(e.pointerId);
      this.pointers.set(e.pointerId, { x: e.clientX, y: e.clientY, button: e.button, shift: e.shiftKey });
      moved = 0;
    });
    c.addEventListener('pointermove', (e) => {
      const p = this.pointers.get(e.pointerId);
      if (!p) {
        if (e.pointerType === 'mouse' && this.view) {
          const q = px(e);
          const k = this.view.pick(q.x, q.y);
          if (k !== this.hovered) {
            this.hovered = k;
            this.view.setSelection(this.selected ?? -1, k);
            this.onHover?.(k, e);
            this.draw();
          }
        }
        return;
      }
      const h = c.getBoundingClientRect().height || 1;
      const dx = (e.clientX - p.x) / h;
      const dy = (e.clientY - p.y) / h;
      moved += Math.abs(dx) + Math.abs(dy);
      if (this.pointers.size === 2) {
        // Pinch: the distance between the two touches zooms.
        const [a, b] = [...this.pointers.values()];
        const before = Math.hypot(a.x - b.x, a.y - b.y);
        p.x = e.clientX; p.y = e.clientY;
        const [a2, b2] = [...this.pointers.values()];
        const after = Math.hypot(a2.x - b2.x, a2.y - b2.y);
        if (before > 0 && after > 0) this.view?.zoom(before / after);
      } else {
        if (p.button === 2 || p.button === 1 || p.shift) this.view?.pan(dx, dy);
        else this.view?.orbit(dx, dy);
        p.x = e.clientX; p.y = e.clientY;
      }
      this.draw();
    });
    const up = (e) => {
      const p = this.pointers.get(e.pointerId);
      this.pointers.delete(e.pointerId);
      if (p && moved < 0.01 && this.view) {
        const q = px(e);
        this.onPick?.(this.view.pick(q.x, q.y));
      }
    };
    c.addEventListener('pointerup', up);
    c.addEventListener('pointercancel', (e) => this.pointers.delete(e.pointerId));
    c.addEventListener('contextmenu', (e) => e.preventDefault());
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.view?.zoom(Math.exp(e.deltaY * 0.001));
      this.draw();
    }, { passive: false });
    c.addEventListener('keydown', (e) => {
      const k = e.key.toLowerCase();
      const act = {
        a: () => this.view.orbit(-0.03, 0), d: () => this.view.orbit(0.03, 0),
        w: () => this.view.orbit(0, 0.03), s: () => this.view.orbit(0, -0.03),
        '+': () => this.view.zoom(0.9), '=': () => this.view.zoom(0.9), '-': () => this.view.zoom(1.1),
        1: () => this.view.preset('front'), 2: () => this.view.preset('side'), 3: () => this.view.preset('top'),
        f: () => this.view.fit(),
      }[k];
      if (act && this.view) { e.preventDefault(); e.stopPropagation(); act(); this.draw(); }
    });
  }
}
