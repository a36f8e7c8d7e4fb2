//! The 3D view: a wgpu renderer (WGSL shaders in `shaders/`) for the scaled skeleton, measured
//! and model markers, used on the page canvas (WebGPU, WebGL2 fallback) and off-screen in tests.
