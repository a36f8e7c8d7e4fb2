//! A run continued past its ends before zero-lag filtering, so that the filter's edge
//! transients fall outside it and the run's ends keep their acceleration.
//!
//! SciPy's `filtfilt` pads a signal with its odd reflection about each end sample over
//! 3·(order + 1) samples: x(−t) = 2 x(0) − x(t). That keeps the position and the velocity at
//! the end but turns the acceleration over (the reflection's second derivative is −a), and
//! its few samples are shorter than the transient of a low cut-off (~1/f_c). The filtered
//! run's acceleration is then pulled toward zero over the last ~1/f_c of each end: at 4 Hz a
//! quarter of a second, a fifth of a two-stride gait trial, and the joint torques computed
//! from it are wrong there.
//!
//! Here the reflection is corrected by the end's own curvature: x(−t) = 2 x(0) − x(t) + a t²,
//! with a the second derivative at the end of a least-squares cubic through the end's first
//! samples (one period of the cut-off, at least 0.1 s). For x(t) = x₀ + v t + a t²/2 + r(t) this is
//! x₀ − v t + a t²/2 − r(t): the Taylor expansion continued through third order (the cubic
//! term is odd, so the reflection keeps it), the rest (signal and noise beyond it) mirrored,
//! so the noise keeps its level across the end. The
//! continuation covers three periods of the cut-off, and the filter (with its own short odd
//! padding) runs over the whole.

use super::butterworth::Butterworth;
use super::SignalError;

/// Samples the continuation covers at each end: three periods of the cut-off, at most the
/// run's length less one (the reflection needs that many samples).
pub fn pad_length(rate_hz: f64, cutoff_hz: f64, run: usize) -> usize {
    let periods = (3.0 * rate_hz / cutoff_hz).ceil();
    let l = if periods.is_finite() && periods > 0.0 {
        periods.min(1e6) as usize
    } else {
        0
    };
    l.min(run.saturating_sub(1))
}

/// The shortest span the end's cubic is fitted over (s): a high cut-off's single period
/// (67 ms at 15 Hz) leaves too few samples to average the noise.
const FIT_MIN_S: f64 = 0.1;

/// Samples the end's cubic is fitted to: one period of the cut-off, at least
/// [`FIT_MIN_S`] and five samples.
pub fn fit_window(rate_hz: f64, cutoff_hz: f64, run: usize) -> usize {
    let period = (rate_hz / cutoff_hz).max(FIT_MIN_S * rate_hz).ceil();
    let w = if period.is_finite() && period > 0.0 {
        period.min(1e6) as usize
    } else {
        5
    };
    w.max(5).min(run)
}

/// Fewer samples than this give no curvature (the plain odd reflection): a cubic through
/// five or six noisy samples has a second derivative dominated by the noise, which the
/// continuation would then grow with the square of the distance.
const MIN_CURVATURE_FIT: usize = 8;

/// The second derivative (per sample²) at sample 0 of the least-squares cubic through
/// `x[0..w]`, for each of the three lanes, at sample positions 0, 1, …; zero when
/// `w < MIN_CURVATURE_FIT`.
/// A cubic rather than a parabola: a one-sided parabola takes the signal's third derivative
/// into its curvature (on a gait-like signal low-passed at 4 Hz, the ends' acceleration error
/// was 1.8 m/s² RMS with a parabola, 1.7 with SciPy's odd padding, 0.6 with a cubic).
fn end_curvature(x: impl Fn(usize) -> [f64; 3], w: usize) -> [f64; 3] {
    use nalgebra::{Matrix4, Vector4};
    if w < MIN_CURVATURE_FIT {
        return [0.0; 3];
    }
    // Normal equations of x ≈ c₀ + c₁ u + c₂ u² + c₃ u³ over u = j / (w − 1) ∈ [0, 1]
    // (scaled, so that long windows stay well conditioned).
    let scale = 1.0 / (w - 1) as f64;
    let mut a = Matrix4::<f64>::zeros();
    let mut b = [Vector4::<f64>::zeros(); 3];
    for j in 0..w {
        let u = j as f64 * scale;
        let p = Vector4::new(1.0, u, u * u, u * u * u);
        a += p * p.transpose();
        let v = x(j);
        for l in 0..3 {
            b[l] += p * v[l];
        }
    }
    let Some(ch) = a.cholesky() else {
        return [0.0; 3];
    };
    std::array::from_fn(|l| 2.0 * ch.solve(&b[l])[2] * scale * scale)
}

/// `out` = the run continued `l` samples past each end (module documentation), the
/// curvature fitted over `w` samples at each end: `out[l..l + run.len()]` is the run itself.
pub fn continue_run(run: &[[f64; 3]], l: usize, w: usize, out: &mut Vec<[f64; 3]>) {
    continue_run_within(run, l, w, 0, out);
}

/// [`continue_run`] with `room` unset samples (zero) before and after the continued run (a
/// filter's own padding goes there).
fn continue_run_within(run: &[[f64; 3]], l: usize, w: usize, room: usize, out: &mut Vec<[f64; 3]>) {
    let n = run.len();
    out.clear();
    if n == 0 {
        return;
    }
    let l = l.min(n - 1);
    let w = w.min(n);
    let a0 = end_curvature(|j| run[j], w);
    let a1 = end_curvature(|j| run[n - 1 - j], w);
    let (x0, x1) = (run[0], run[n - 1]);
    out.resize(room, [0.0; 3]);
    out.extend((1..=l).rev().map(|j| {
        let j2 = (j * j) as f64;
        std::array::from_fn(|k| 2.0 * x0[k] - run[j][k] + a0[k] * j2)
    }));
    out.extend_from_slice(run);
    out.extend((1..=l).map(|j| {
        let j2 = (j * j) as f64;
        std::array::from_fn(|k| 2.0 * x1[k] - run[n - 1 - j][k] + a1[k] * j2)
    }));
    out.resize(out.len() + room, [0.0; 3]);
}

/// Scratch for [`lowpass_run`], reused across runs.
#[derive(Default, Debug)]
pub struct RunScratch {
    work: Vec<[f64; 3]>,
}

/// The zero-lag low-pass of one run of a marker's three coordinates (`bw`, of cut-off
/// `cutoff_hz` at `rate_hz`), the run continued past its ends first ([`continue_run`]), or
/// with SciPy's odd padding alone where `continue_ends` is off; `out` has the run's length.
/// The run must be longer than the filter's own padding.
pub fn lowpass_run(
    bw: &Butterworth,
    rate_hz: f64,
    cutoff_hz: f64,
    continue_ends: bool,
    run: &[[f64; 3]],
    out: &mut [[f64; 3]],
    scratch: &mut RunScratch,
) -> Result<(), SignalError> {
    if !continue_ends {
        return bw.filtfilt_lanes(run, out, &mut scratch.work);
    }
    let n = run.len();
    let l = pad_length(rate_hz, cutoff_hz, n);
    let w = fit_window(rate_hz, cutoff_hz, n);
    // The continuation and the filter's odd padding in one buffer, filtered in place.
    let room = bw.padlen();
    continue_run_within(run, l, w, room, &mut scratch.work);
    bw.filtfilt_padded(&mut scratch.work)?;
    out.copy_from_slice(&scratch.work[room + l..room + l + n]);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gait-like signal (a cycle of 1.1 s and three harmonics, two cycles) low-passed at
    /// 4 Hz: with the ends continued, the filtered run's acceleration over its first and last
    /// quarter second stays near the signal's; with SciPy's odd padding alone it is pulled
    /// toward zero there.
    #[test]
    fn the_ends_keep_their_acceleration() {
        let rate = 120.0;
        let w = 2.0 * std::f64::consts::PI / 1.1;
        let harmonics = [(1.0, 0.05, 0.3), (2.0, 0.02, 1.1), (3.0, 0.008, 2.0)];
        let x = |t: f64| -> f64 {
            1.2 * t
                + harmonics
                    .iter()
                    .map(|(k, a, p)| a * (k * w * t + p).sin())
                    .sum::<f64>()
        };
        let acc = |t: f64| -> f64 {
            -harmonics
                .iter()
                .map(|(k, a, p)| a * (k * w).powi(2) * (k * w * t + p).sin())
                .sum::<f64>()
        };
        let n = 265;
        let run: Vec<[f64; 3]> = (0..n).map(|i| [x(i as f64 / rate), 0.0, 0.0]).collect();
        let bw = Butterworth::low_pass(2, 4.0, rate).unwrap();
        let mut ours = vec![[0.0; 3]; n];
        let mut scratch = RunScratch::default();
        lowpass_run(&bw, rate, 4.0, true, &run, &mut ours, &mut scratch).unwrap();
        let mut odd = vec![[0.0; 3]; n];
        lowpass_run(&bw, rate, 4.0, false, &run, &mut odd, &mut scratch).unwrap();
        // Second differences against the truth over the first and last 30 samples (m/s²).
        let edge_rms = |y: &[[f64; 3]]| {
            let e: Vec<f64> = (1..31)
                .chain(n - 31..n - 1)
                .map(|i| {
                    (y[i + 1][0] - 2.0 * y[i][0] + y[i - 1][0]) * rate * rate - acc(i as f64 / rate)
                })
                .collect();
            (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
        };
        let peak = (0..n)
            .map(|i| acc(i as f64 / rate).abs())
            .fold(0.0, f64::max);
        let (e_ours, e_odd) = (edge_rms(&ours), edge_rms(&odd));
        println!(
            "ends' acceleration error: continued {e_ours:.2}, odd {e_odd:.2} m/s² (peak {peak:.1})"
        );
        assert!(e_ours < 0.1 * peak, "continued: {e_ours:.2} m/s²");
        assert!(
            e_ours < 0.5 * e_odd,
            "continued {e_ours:.2} against odd {e_odd:.2} m/s²"
        );
    }

    /// A cubic continues as itself, exactly; the run sits in the middle unchanged.
    #[test]
    fn a_cubic_is_continued_exactly() {
        let f = |j: f64| {
            [
                1.0 + 0.5 * j - 0.02 * j * j + 1e-4 * j * j * j,
                -3.0 + 0.001 * j * j,
                7.0,
            ]
        };
        let run: Vec<[f64; 3]> = (0..40).map(|j| f(j as f64)).collect();
        let mut out = Vec::new();
        continue_run(&run, 12, 8, &mut out);
        assert_eq!(out.len(), 64);
        assert_eq!(&out[12..52], &run[..]);
        for (i, v) in out.iter().enumerate() {
            let want = f(i as f64 - 12.0);
            for k in 0..3 {
                assert!((v[k] - want[k]).abs() < 1e-9, "{i}: {v:?} against {want:?}");
            }
        }
    }

    /// The lengths follow the cut-off and stay within the run.
    #[test]
    fn the_continuation_covers_three_periods_of_the_cutoff() {
        assert_eq!(pad_length(120.0, 15.0, 1000), 24);
        assert_eq!(pad_length(120.0, 4.0, 1000), 90);
        assert_eq!(pad_length(120.0, 4.0, 20), 19);
        assert_eq!(fit_window(120.0, 15.0, 1000), 12);
        assert_eq!(fit_window(120.0, 6.0, 1000), 20);
        assert_eq!(fit_window(30.0, 15.0, 1000), 5);
        assert_eq!(fit_window(120.0, 4.0, 20), 20);
    }
}
