//! Winter's residual analysis: the low-pass cut-off of one marker chosen from its own data
//! (Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed., 2009, §3.4.4.3).
//!
//! The residual R(f) is the RMS difference between the signal and the signal filtered at
//! cut-off f. Where f is high enough that only noise is removed, R falls on a straight line
//! toward 0 at the Nyquist frequency; that line's intercept at 0 Hz, a, is the noise's RMS.
//! Below the signal's band R rises above the line (the filter removes signal too). The cut-off
//! is where R(f) = a: the distortion of the signal then equals the noise let through.

use super::butterworth::{winter_corrected_cutoff, Butterworth};
use super::ends::{lowpass_run, RunScratch};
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

/// The residual R(f) of the runs (each a marker's contiguous valid samples, longer than the
/// filter's padding) at cut-off `cutoff_hz`: the RMS over every sample and coordinate of the
/// signal minus its filtered self. `None` when the filter cannot be designed there.
fn residual(
    design: &Design,
    runs: &[&[[f64; 3]]],
    cutoff_hz: f64,
    out: &mut Vec<[f64; 3]>,
    scratch: &mut RunScratch,
) -> Result<Option<f64>, SignalError> {
    let Some(bw) = design.filter(cutoff_hz)? else {
        return Ok(None);
    };
    let (mut sum, mut count) = (0.0, 0usize);
    for run in runs {
        out.resize(run.len(), [0.0; 3]);
        // Filtered as the conditioning filters it.
        let ends = design.continue_ends;
        lowpass_run(&bw, design.rate, cutoff_hz, ends, run, out, scratch)?;
        for (x, y) in run.iter().zip(out.iter()) {
            for l in 0..3 {
                sum += (x[l] - y[l]).powi(2);
            }
        }
        count += 3 * run.len();
    }
    Ok((count > 0).then(|| (sum / count as f64).sqrt()))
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
) -> Result<Option<ResidualCutoff>, SignalError> {
    if runs.is_empty() || !(lo_hz > 0.0 && hi_hz >= lo_hz) {
        return Ok(None);
    }
    let (mut out, mut work) = (Vec::new(), RunScratch::default());
    let nyquist = 0.5 * design.rate;
    // The noise line: least squares through the upper band's residuals.
    let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..NOISE_POINTS {
        let f =
            nyquist * (NOISE_FROM + (NOISE_TO - NOISE_FROM) * k as f64 / (NOISE_POINTS - 1) as f64);
        if let Some(r) = residual(design, runs, f, &mut out, &mut work)? {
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
    let at = |f: f64, out: &mut Vec<[f64; 3]>, work: &mut RunScratch| {
        residual(design, runs, f, out, work)
    };
    let found = |cutoff_hz: f64| {
        Ok(Some(ResidualCutoff {
            cutoff_hz,
            noise_m: intercept,
        }))
    };
    let Some(r_lo) = at(lo_hz, &mut out, &mut work)? else {
        return Ok(None);
    };
    if r_lo <= intercept {
        return found(lo_hz);
    }
    let r_hi = match at(hi_hz, &mut out, &mut work)? {
        Some(r) if r <= intercept => r,
        // Signal all the way up (or a bound the filter cannot reach): the highest allowed.
        _ => return found(hi_hz),
    };
    let ((mut f0, mut r0), (mut f1, mut r1)) = ((lo_hz, r_lo), (hi_hz, r_hi));
    while f1 - f0 > BRACKET_HZ {
        let fm = 0.5 * (f0 + f1);
        let Some(rm) = at(fm, &mut out, &mut work)? else {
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
    /// higher cut-off.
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
        let a = residual_analysis_cutoff(&design, &[&noisy[..]], 1.0, 30.0)
            .unwrap()
            .unwrap();
        let b = residual_analysis_cutoff(&design, &[&clean[..]], 1.0, 30.0)
            .unwrap()
            .unwrap();
        println!("{a:?} {b:?}");
        assert!((a.noise_m - 1e-3).abs() < 2e-4, "noise {:.2e} m", a.noise_m);
        assert!(a.cutoff_hz > 3.6 && a.cutoff_hz < 20.0, "{a:?}");
        assert!(b.cutoff_hz > a.cutoff_hz, "{a:?} {b:?}");
        // Bounds hold, and nothing to analyse says so.
        let c = residual_analysis_cutoff(&design, &[&noisy[..]], 8.0, 8.0)
            .unwrap()
            .unwrap();
        assert_eq!(c.cutoff_hz, 8.0);
        assert_eq!(
            residual_analysis_cutoff(&design, &[], 1.0, 30.0).unwrap(),
            None
        );
    }
}
