//! Winter's residual analysis: the low-pass cut-off of one marker chosen from its own data
//! (Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed., 2009, §3.4.4.3).
//!
//! The residual R(f) is the RMS difference between the signal and the signal filtered at
//! cut-off f. Where f is high enough that only noise is removed, R falls on a straight line
//! toward 0 at the Nyquist frequency; that line's intercept at 0 Hz, a, is the noise's RMS.
//! Below the signal's band R rises above the line (the filter removes signal too). The cut-off
//! is where R(f) = a: the distortion of the signal then equals the noise let through.
//!
//! R(f) is computed from each marker's power spectrum by Parseval's theorem, not by filtering
//! at every trial cut-off: the forward–backward Butterworth's gain is |H(f)|², so the residual
//! at any f is a weighted sum over one spectrum (one real FFT per coordinate and run, from
//! `realfft`). Each run, less the straight line through its end samples, is continued by odd
//! reflection into a periodic signal; the residual so computed equals the filtered residual
//! within a few per cent (the ends' transients aside), and the cut-offs chosen within
//! 0.3 Hz on the noisy synthetic trials, at a seventh of the cost (docs/decisions.md).

use super::butterworth::{winter_corrected_cutoff, Butterworth};
use super::SignalError;
use serde::Serialize;

/// The crossing is bracketed by bisection to this width (Hz), then interpolated linearly.
const BRACKET_HZ: f64 = 0.1;
/// The noise line is fitted to the residuals from this fraction of the Nyquist frequency…
const NOISE_FROM: f64 = 0.5;
/// … to this one, at this many cut-offs.
const NOISE_TO: f64 = 0.9;
const NOISE_POINTS: usize = 5;

/// The cut-off residual analysis chose for one marker.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ResidualCutoff {
    /// The cut-off (Hz), within the bounds asked for.
    pub cutoff_hz: f64,
    /// The noise's RMS estimated from the residuals' straight line (m).
    pub noise_m: f64,
}

/// How the filter is designed from a cut-off (the same as the conditioning's filter).
#[derive(Debug, Clone, Copy)]
pub struct Design {
    /// Order of each pass.
    pub order: usize,
    /// Winter's correction of the two passes' cut-off.
    pub winter_correction: bool,
    /// Sampling rate (Hz).
    pub rate: f64,
    /// Continue each run's ends before filtering (`ends`), else SciPy's odd padding.
    pub continue_ends: bool,
}

impl Design {
    /// Each pass's cut-off for the zero-lag cut-off `cutoff_hz` (raised by Winter's
    /// correction where it is on).
    pub fn design_cutoff_hz(&self, cutoff_hz: f64) -> f64 {
        if self.winter_correction {
            winter_corrected_cutoff(cutoff_hz, self.order, 2)
        } else {
            cutoff_hz
        }
    }

    /// The filter for the zero-lag cut-off `cutoff_hz`, or `None` when its design cut-off
    /// reaches the Nyquist frequency.
    pub fn filter(&self, cutoff_hz: f64) -> Result<Option<Butterworth>, SignalError> {
        let design = self.design_cutoff_hz(cutoff_hz);
        if design >= 0.5 * self.rate {
            return Ok(None);
        }
        Butterworth::low_pass(self.order, design, self.rate).map(Some)
    }
}

/// One marker's runs as a power spectrum, from which the residual at any cut-off follows by
/// Parseval's theorem instead of by filtering (module documentation). Reused across markers.
#[derive(Default)]
pub struct ResidualScratch {
    planner: Option<realfft::RealFftPlanner<f64>>,
    input: Vec<f64>,
    output: Vec<realfft::num_complex::Complex<f64>>,
    /// The last transform length's 1 / tan²(π k / m), k = 1 … m/2 (most runs of a trial
    /// have the same length).
    inv_tan2: (usize, Vec<f64>),
    /// Per spectral bin of every run but the constant one: 1 / tan²(π f_k / rate) …
    bin_inv_tan2: Vec<f64>,
    /// … and the bin's share of the pooled mean square.
    bin_power: Vec<f64>,
}

impl std::fmt::Debug for ResidualScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResidualScratch")
            .field("bins", &self.bin_power.len())
            .finish()
    }
}

impl ResidualScratch {
    /// The power spectrum of the runs, pooled over samples and coordinates. Each run, less the
    /// straight line through its end samples, is continued by odd reflection into a periodic
    /// signal of length 2(n − 1): continuous with a continuous slope, so its spectrum leaks
    /// little above the motion's band.
    fn spectrum(&mut self, runs: &[&[[f64; 3]]]) -> Result<(), SignalError> {
        self.bin_inv_tan2.clear();
        self.bin_power.clear();
        let total: usize = runs.iter().map(|r| r.len()).filter(|&n| n >= 3).sum();
        let planner = self
            .planner
            .get_or_insert_with(realfft::RealFftPlanner::new);
        for run in runs.iter().filter(|r| r.len() >= 3) {
            let n = run.len();
            let m = 2 * (n - 1);
            let fft = planner.plan_fft_forward(m);
            self.input.resize(m, 0.0);
            self.output.resize(m / 2 + 1, Default::default());
            if self.inv_tan2.0 != m {
                self.inv_tan2.0 = m;
                self.inv_tan2.1.clear();
                self.inv_tan2.1.extend((1..=m / 2).map(|k| {
                    let t = (std::f64::consts::PI * k as f64 / m as f64).tan();
                    1.0 / (t * t)
                }));
            }
            self.bin_inv_tan2.extend_from_slice(&self.inv_tan2.1);
            let first = self.bin_power.len();
            self.bin_power.resize(first + m / 2, 0.0);
            // Each coordinate's mean square over its run is Σ_k w_k |Z_k|² / m² (w = 1 at
            // 0 and m/2, else 2), weighted by the run's share of the pooled samples. The
            // constant bin (k = 0) passes every low-pass and is left out.
            let scale = n as f64 / (3 * total) as f64 / (m as f64 * m as f64);
            for l in 0..3 {
                let (x0, x1) = (run[0][l], run[n - 1][l]);
                let slope = (x1 - x0) / (n - 1) as f64;
                for (j, x) in run.iter().enumerate() {
                    let y = x[l] - x0 - slope * j as f64;
                    self.input[j] = y;
                    if j > 0 && j < n - 1 {
                        self.input[m - j] = -y;
                    }
                }
                self.input[0] = 0.0;
                self.input[n - 1] = 0.0;
                fft.process(&mut self.input, &mut self.output)
                    .map_err(|e| SignalError::Parameter(format!("residual analysis: {e}")))?;
                for (k, z) in self.output.iter().enumerate().skip(1) {
                    let w = if k == m / 2 { 1.0 } else { 2.0 };
                    self.bin_power[first + k - 1] += w * z.norm_sqr() * scale;
                }
            }
        }
        Ok(())
    }
}

/// The residual R(f) at cut-off `cutoff_hz` from the runs' spectrum: the RMS over every
/// sample and coordinate of the signal minus its forward–backward filtered self, whose gain
/// is |H|² = 1 / (1 + (tan(πf/rate) / tan(πf_d/rate))^(2N)) for an order-N digital
/// Butterworth designed at f_d. `None` when the filter cannot be designed there.
fn residual(design: &Design, scratch: &ResidualScratch, cutoff_hz: f64) -> Option<f64> {
    let fd = design.design_cutoff_hz(cutoff_hz);
    if !(fd > 0.0 && fd < 0.5 * design.rate) || scratch.bin_power.is_empty() {
        return None;
    }
    let tc = (std::f64::consts::PI * fd / design.rate).tan();
    let tc2 = tc * tc;
    let bins = scratch.bin_inv_tan2.iter().zip(&scratch.bin_power);
    // 1 − |H|² = 1 / (1 + (t_c² / t²)^N); the common second order written out, for speed.
    let sum: f64 = match design.order {
        2 => bins
            .map(|(&inv, &p)| {
                let r = tc2 * inv;
                let stop = 1.0 / (1.0 + r * r);
                p * stop * stop
            })
            .sum(),
        order => bins
            .map(|(&inv, &p)| {
                let stop = 1.0 / (1.0 + (tc2 * inv).powi(order as i32));
                p * stop * stop
            })
            .sum(),
    };
    Some(sum.sqrt())
}

/// Winter's residual analysis over a marker's runs: the cut-off in `[lo_hz, hi_hz]` where the
/// residual meets the noise line's intercept (module documentation). `None` when there is
/// nothing to analyse (no run) or the noise line cannot be fitted (a rate so low that its
/// upper band cannot be filtered); the caller then keeps its fixed cut-off.
pub fn residual_analysis_cutoff(
    design: &Design,
    runs: &[&[[f64; 3]]],
    lo_hz: f64,
    hi_hz: f64,
    scratch: &mut ResidualScratch,
) -> Result<Option<ResidualCutoff>, SignalError> {
    if runs.is_empty() || !(lo_hz > 0.0 && hi_hz >= lo_hz) {
        return Ok(None);
    }
    scratch.spectrum(runs)?;
    let bins = &*scratch;
    let nyquist = 0.5 * design.rate;
    // The noise line: least squares through the upper band's residuals.
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..NOISE_POINTS {
        let f =
            nyquist * (NOISE_FROM + (NOISE_TO - NOISE_FROM) * k as f64 / (NOISE_POINTS - 1) as f64);
        if let Some(r) = residual(design, bins, f) {
            n += 1.0;
            sx += f;
            sy += r;
            sxx += f * f;
            sxy += f * r;
        }
    }
    let det = n * sxx - sx * sx;
    if n < 3.0 || det <= 0.0 {
        return Ok(None);
    }
    let intercept = (sxx * sy - sx * sxy) / det;
    if !(intercept.is_finite() && intercept > 0.0) {
        // No noise to speak of (exact or already smoothed data): the highest cut-off allowed.
        return Ok(Some(ResidualCutoff {
            cutoff_hz: hi_hz,
            noise_m: intercept.max(0.0),
        }));
    }
    // The lowest cut-off whose residual is at or below the intercept: R falls as the
    // cut-off rises, so bisection between the bounds finds the crossing.
    let found = |cutoff_hz: f64| {
        Ok(Some(ResidualCutoff {
            cutoff_hz,
            noise_m: intercept,
        }))
    };
    let Some(r_lo) = residual(design, bins, lo_hz) else {
        return Ok(None);
    };
    if r_lo <= intercept {
        return found(lo_hz);
    }
    let r_hi = match residual(design, bins, hi_hz) {
        Some(r) if r <= intercept => r,
        // Signal all the way up (or a bound the filter cannot reach): the highest allowed.
        _ => return found(hi_hz),
    };
    let ((mut f0, mut r0), (mut f1, mut r1)) = ((lo_hz, r_lo), (hi_hz, r_hi));
    while f1 - f0 > BRACKET_HZ {
        let fm = 0.5 * (f0 + f1);
        let Some(rm) = residual(design, bins, fm) else {
            break;
        };
        if rm <= intercept {
            (f1, r1) = (fm, rm);
        } else {
            (f0, r0) = (fm, rm);
        }
    }
    found(f0 + (f1 - f0) * (r0 - intercept) / (r0 - r1).max(1e-300))
}

/// What residual analysis chose over several markers, `(cut-off Hz, noise mm)` each, in
/// words: "cut-offs are 4.2–15.0 Hz (median 8.0 Hz), noise 1.036–1.168 mm"; `None` for none.
pub fn describe_choices(choices: &[(f64, f64)]) -> Option<String> {
    if choices.is_empty() {
        return None;
    }
    let mut cut: Vec<f64> = choices.iter().map(|c| c.0).collect();
    cut.sort_by(f64::total_cmp);
    let noise = choices.iter().map(|c| c.1);
    Some(format!(
        "cut-offs are {:.1}–{:.1} Hz (median {:.1} Hz), noise {:.3}–{:.3} mm",
        cut[0],
        cut[cut.len() - 1],
        cut[cut.len() / 2],
        noise.clone().fold(f64::INFINITY, f64::min),
        noise.fold(0.0, f64::max)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A slow sine with white noise: the noise's RMS is recovered, and the cut-off sits above
    /// the sine's frequency and well below the Nyquist frequency; the cleaner signal gets the
    /// higher cut-off. The spectral residual equals the filtered one.
    #[test]
    fn residual_analysis_finds_the_noise_and_a_cutoff_above_the_signal() {
        let rate = 120.0;
        let design = Design {
            order: 2,
            winter_correction: false,
            rate,
            continue_ends: true,
        };
        // A deterministic uniform generator (xorshift), scaled to an RMS of `sigma`.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut noise = |sigma: f64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * sigma * 12f64.sqrt()
        };
        let signal = |t: f64| {
            let w = 2.0 * std::f64::consts::PI * 1.2 * t;
            0.3 * w.sin() + 0.05 * (3.0 * w).sin()
        };
        let make = |sigma: f64, noise: &mut dyn FnMut(f64) -> f64| -> Vec<[f64; 3]> {
            (0..1200)
                .map(|i| {
                    let t = i as f64 / rate;
                    [signal(t) + noise(sigma), noise(sigma), 1.0 + noise(sigma)]
                })
                .collect()
        };
        let noisy = make(1e-3, &mut noise);
        let clean = make(1e-4, &mut noise);
        let mut scratch = ResidualScratch::default();
        let mut cutoff = |x: &[[f64; 3]], lo, hi| {
            residual_analysis_cutoff(&design, &[x], lo, hi, &mut scratch)
                .unwrap()
                .unwrap()
        };
        let a = cutoff(&noisy, 1.0, 30.0);
        let b = cutoff(&clean, 1.0, 30.0);
        println!("{a:?} {b:?}");
        assert!((a.noise_m - 1e-3).abs() < 2e-4, "noise {:.2e} m", a.noise_m);
        assert!(a.cutoff_hz > 3.6 && a.cutoff_hz < 20.0, "{a:?}");
        assert!(b.cutoff_hz > a.cutoff_hz, "{a:?} {b:?}");
        // Bounds hold, and nothing to analyse says so.
        assert_eq!(cutoff(&noisy, 8.0, 8.0).cutoff_hz, 8.0);
        assert_eq!(
            residual_analysis_cutoff(&design, &[], 1.0, 30.0, &mut scratch).unwrap(),
            None
        );

        // The residual by Parseval equals the residual of the signal actually filtered (as
        // the conditioning filters it, ends continued) away from the ends' transients: over
        // two runs of different lengths, at cut-offs across the band.
        let runs: [&[[f64; 3]]; 2] = [&noisy[..700], &noisy[760..]];
        scratch.spectrum(&runs).unwrap();
        let mut out = Vec::new();
        let mut work = super::super::ends::RunScratch::default();
        for f in [2.0, 4.0, 8.0, 15.0, 30.0, 50.0] {
            let bw = design.filter(f).unwrap().unwrap();
            let (mut sum, mut count) = (0.0, 0);
            for run in runs {
                out.resize(run.len(), [0.0; 3]);
                super::super::ends::lowpass_run(&bw, rate, f, true, run, &mut out, &mut work)
                    .unwrap();
                for (x, y) in run.iter().zip(&out) {
                    sum += (0..3).map(|l| (x[l] - y[l]).powi(2)).sum::<f64>();
                }
                count += 3 * run.len();
            }
            let filtered = (sum / count as f64).sqrt();
            let spectral = residual(&design, &scratch, f).unwrap();
            println!("{f} Hz: filtered {filtered:.4e}, spectral {spectral:.4e}");
            assert!(
                (spectral / filtered - 1.0).abs() < 0.05,
                "{f} Hz: residual {spectral:.4e} by Parseval, {filtered:.4e} filtered"
            );
        }
    }
}
