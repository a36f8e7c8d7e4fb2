//! A time-varying low-pass: each sample smoothed as little as its own data require, by the
//! intersection-of-confidence-intervals (ICI) rule (Goldenshluger & Nemirovski 1997;
//! Katkovnik 1999) over a ladder of zero-lag Butterworth cut-offs.
//!
//! One cut-off for a whole trial trades a burst's peak against the quiet phases' noise: a
//! throw's release or a foot's impact lasts 50–100 ms and has content well above the cut-off
//! residual analysis finds for the rest of the trial, so a fixed low-pass flattens exactly the
//! accelerations (and joint torques) that matter most there (docs/decisions.md, "a
//! time-varying low-pass for bursts").
//!
//! The ladder runs from the marker's residual-analysis cut-off `f₀` (the most smoothing) up
//! to a top cut-off in steps of [`LADDER_STEP`]. Each rung's acceleration (the second
//! difference of its output) has a noise standard deviation σ_j = σ·s(f_j) that follows from
//! the noise σ residual analysis estimated and the filter's gain (white noise through the
//! second difference and the zero-lag Butterworth). Going down the ladder from the top, a
//! sample keeps the lowest cut-off whose interval a_j ± Γσ_j still intersects every interval
//! above it, in all three coordinates: while the lower rungs only remove noise their
//! estimates stay within each other's intervals, and where the smoothing starts to cut into
//! the signal the estimate leaves them. The chosen rung, an index per sample, is spread by a
//! minimum (the least smoothing) over a window of half a period of `f₀` and smoothed by a
//! moving average of the same width, so that the rungs are blended with weights that change
//! gradually and the blend adds no steps to the trajectory's derivatives.
//!
//! Where the data hold no burst every sample keeps `f₀`, and the output is the fixed
//! low-pass's.

use super::butterworth::Butterworth;
use super::ends::{self, RunScratch};
use super::residual::Design;
use super::SignalError;

/// The ratio of successive cut-offs on the ladder. 1.5 rather than 1.3: a third fewer rungs
/// to filter each marker and segment through, for the same accuracy (noisy synthetic throw
/// seeds 1–12: worst torque 4.92 → 4.98 % of its peak, gait's unchanged; the shared trials
/// within 0.06 mm), since the chosen rungs are blended anyway (docs/decisions.md).
pub const LADDER_STEP: f64 = 1.5;

/// The intervals' half-width in noise standard deviations (Γ). Each sample is tested against
/// up to a dozen rungs in three coordinates; at 3.5 σ a false alarm (noise alone raising the
/// cut-off) is rare over the whole test, where 3 σ raised the quiet parts of a gait trial's
/// cut-offs enough to let through more noise than it removed bias (docs/decisions.md).
pub const ICI_THRESHOLD: f64 = 3.5;

/// The top of the ladder is this multiple of the ceiling residual analysis searched under.
pub const TOP_OF_CEILING: f64 = 2.0;

/// One rung of the ladder: a zero-lag low-pass and its acceleration's noise.
#[derive(Debug, Clone)]
pub struct Rung {
    /// The zero-lag cut-off (Hz).
    pub cutoff_hz: f64,
    filter: Butterworth,
    /// The acceleration's noise SD per metre of white position noise (1/s²).
    accel_noise: f64,
}

impl Rung {
    /// The rung at `cutoff_hz`; `None` when the design cannot reach it (Nyquist).
    pub fn new(design: &Design, cutoff_hz: f64) -> Result<Option<Self>, SignalError> {
        Ok(design
            .filter(cutoff_hz)?
            .map(|filter| Rung::with_filter(design, cutoff_hz, filter)))
    }

    /// The rung of `filter`, `design`'s low-pass at `cutoff_hz` (a marker's own, designed
    /// already).
    pub fn with_filter(design: &Design, cutoff_hz: f64, filter: Butterworth) -> Self {
        Rung {
            cutoff_hz,
            accel_noise: accel_noise_gain(design, cutoff_hz),
            filter,
        }
    }
}

/// The standard deviation of the second difference (per s², at `rate`) of unit white noise
/// after the forward–backward Butterworth of `design` at the zero-lag cut-off `cutoff_hz`: the
/// square root of the mean over frequency of (second difference gain × |H|²)², integrated
/// over ln ω (the integrand grows as ω⁴ from 0, so the low end is negligible) so that a low
/// cut-off is resolved as well as a high one.
pub fn accel_noise_gain(design: &Design, cutoff_hz: f64) -> f64 {
    let fd = design.design_cutoff_hz(cutoff_hz);
    let tc = (std::f64::consts::PI * fd / design.rate).tan();
    let (grid, step) = accel_noise_grid();
    let mut sum = 0.0;
    for &(w, d2, tan_half) in grid {
        let t = tan_half / tc;
        let gain = 1.0 / (1.0 + t.powi(2 * design.order as i32));
        sum += (d2 * gain).powi(2) * w * step;
    }
    (sum / std::f64::consts::PI).sqrt() * design.rate * design.rate
}

/// The points of [`accel_noise_gain`]'s integral over ln ω, from 10⁻⁶ to π rad/sample: per
/// point ω, the second difference's gain 4 sin²(ω/2) and tan(ω/2), the same for every
/// cut-off (computed once); and the step in ln ω.
fn accel_noise_grid() -> (&'static [(f64, f64, f64)], f64) {
    const POINTS: usize = 400;
    type Grid = (Vec<(f64, f64, f64)>, f64);
    static GRID: std::sync::OnceLock<Grid> = std::sync::OnceLock::new();
    let (grid, step) = GRID.get_or_init(|| {
        let (lo, hi) = ((1e-6f64).ln(), std::f64::consts::PI.ln());
        let step = (hi - lo) / POINTS as f64;
        let grid = (0..POINTS)
            .map(|k| {
                // The midpoint rule in ln ω: ∫ f dω = ∫ f ω d ln ω.
                let w = (lo + step * (k as f64 + 0.5)).exp();
                (w, 4.0 * (0.5 * w).sin().powi(2), (0.5 * w).tan())
            })
            .collect();
        (grid, step)
    });
    (grid, *step)
}

/// The rungs above the markers' own cut-offs, shared by every marker of a trial: from the
/// top down in steps of [`LADDER_STEP`] to the lowest cut-off residual analysis may choose.
#[derive(Debug, Clone, Default)]
pub struct Ladder {
    /// Highest first.
    pub rungs: Vec<Rung>,
}

impl Ladder {
    /// The ladder from `top_hz` down to `lowest_hz`.
    pub fn new(design: &Design, top_hz: f64, lowest_hz: f64) -> Result<Self, SignalError> {
        let mut rungs = Vec::new();
        let mut c = top_hz;
        while c >= lowest_hz && rungs.len() < 64 {
            if let Some(r) = Rung::new(design, c)? {
                rungs.push(r);
            }
            c /= LADDER_STEP;
        }
        Ok(Ladder { rungs })
    }
}

/// A rung counts as above a marker's own cut-off when it is this much higher.
const ABOVE_BASE: f64 = 1.05;

/// How far from a filled sample (in periods of the marker's own cut-off) the cut-off is not
/// raised ([`ici_lowpass_run`]).
pub const FILLED_GUARD_PERIODS: f64 = 0.5;

/// Scratch of [`ici_lowpass_run`], reused across runs and markers.
#[derive(Debug, Default)]
pub struct IciScratch {
    rungs: Vec<Vec<[f64; 3]>>,
    chosen: Vec<f64>,
    half: Vec<f64>,
    spread: Vec<f64>,
    queue: std::collections::VecDeque<usize>,
    filled_before: Vec<u32>,
    run: RunScratch,
}

impl IciScratch {
    /// `count` rungs (`rung(j)`, highest cut-off first) run over `run` into `self.rungs`, and
    /// each one's interval half-width for noise `noise_m` (m/s²) into `self.half`.
    fn filter_rungs<'r>(
        &mut self,
        count: usize,
        rung: impl Fn(usize) -> &'r Rung,
        design: &Design,
        noise_m: f64,
        run: &[[f64; 3]],
    ) -> Result<(), SignalError> {
        self.rungs.resize_with(count, Vec::new);
        for (j, o) in self.rungs[..count].iter_mut().enumerate() {
            let r = rung(j);
            o.resize(run.len(), [0.0; 3]);
            ends::lowpass_run(
                &r.filter,
                design.rate,
                r.cutoff_hz,
                design.continue_ends,
                run,
                o,
                &mut self.run,
            )?;
        }
        self.half.clear();
        self.half
            .extend((0..count).map(|j| ICI_THRESHOLD * noise_m * rung(j).accel_noise));
        Ok(())
    }

    /// The filled samples before each index of `filled` (a prefix count), for
    /// [`IciScratch::near_fill`]; none kept where no sample is filled.
    fn count_filled(&mut self, filled: &[bool]) {
        self.filled_before.clear();
        if filled.iter().any(|&f| f) {
            self.filled_before.push(0);
            let mut c = 0u32;
            for &f in filled {
                c += u32::from(f);
                self.filled_before.push(c);
            }
        }
    }

    /// Whether a filled sample ([`IciScratch::count_filled`]) lies within `reach` of sample
    /// `k` of a run of `n`.
    fn near_fill(&self, k: usize, reach: usize, n: usize) -> bool {
        let fb = &self.filled_before;
        !fb.is_empty() && fb[(k + reach + 1).min(n)] > fb[k.saturating_sub(reach)]
    }
}

/// What [`ici_lowpass_run`] did to one run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IciRun {
    /// The highest cut-off any sample was given (Hz).
    pub max_cutoff_hz: f64,
    /// Samples smoothed less than the base cut-off.
    pub raised: usize,
}

/// The time-varying low-pass of one run (module documentation): `noise_m` is the noise's
/// standard deviation per coordinate (m), `out` has the run's length. `filled`, where not
/// empty, has the run's length and marks the samples a gap's fill put there: within
/// [`FILLED_GUARD_PERIODS`] of the own cut-off's period of one, the samples keep the own
/// cut-off. A fill is no evidence of a burst: a spline through the noisy samples beside a gap
/// bends where the motion may not, and a fill from the marker's neighbours carries their
/// noise, more than the marker's own; a raised cut-off passes either into the accelerations
/// (a 4-frame gap in C7 of the noisy synthetic gait put 8 % of the lumbar moment's peak into
/// its error, docs/decisions.md). `raise`, where not empty, has the run's length and gives per
/// sample the highest rung (an index into `ladder`, from the top) the marker's segment needs
/// there ([`ici_pooled_run`]; `usize::MAX` for none): the sample is smoothed no more than
/// that rung, whatever its own test found.
#[allow(clippy::too_many_arguments)] // the run, its masks and the ladder's parts, each distinct
pub fn ici_lowpass_run(
    ladder: &Ladder,
    own: &Rung,
    design: &Design,
    noise_m: f64,
    run: &[[f64; 3]],
    filled: &[bool],
    raise: &[usize],
    out: &mut [[f64; 3]],
    scratch: &mut IciScratch,
) -> Result<IciRun, SignalError> {
    let n = run.len();
    if !filled.is_empty() && filled.len() != n {
        return Err(SignalError::Parameter(format!(
            "the filled samples' mask has {} samples for a run of {n}",
            filled.len()
        )));
    }
    if !raise.is_empty() && raise.len() != n {
        return Err(SignalError::Parameter(format!(
            "the segment's raised rungs have {} samples for a run of {n}",
            raise.len()
        )));
    }
    let above = ladder
        .rungs
        .iter()
        .take_while(|r| r.cutoff_hz > own.cutoff_hz * ABOVE_BASE)
        .count();
    let rung = |j: usize| if j < above { &ladder.rungs[j] } else { own };
    let rungs = above + 1;
    let base = above;
    scratch.filter_rungs(rungs, rung, design, noise_m, run)?;
    let rate2 = design.rate * design.rate;
    scratch.chosen.clear();
    scratch.chosen.resize(n, base as f64);
    // Near the ends each rung's continuation extrapolates the end's curvature, and the
    // rungs differ there by more than their noise: those samples keep the base cut-off.
    let guard = ends::fit_window(design.rate, own.cutoff_hz, n).max(1);
    if rungs > 1 && n > 2 * guard && noise_m.is_finite() && noise_m > 0.0 {
        // The fills' guard.
        let reach = (FILLED_GUARD_PERIODS * design.rate / own.cutoff_hz).ceil() as usize;
        scratch.count_filled(filled);
        for k in guard..n - guard {
            if !scratch.near_fill(k, reach, n) {
                scratch.chosen[k] =
                    ici_rung(&scratch.rungs[..rungs], &scratch.half, k, rate2) as f64;
            }
        }
    }
    // The segment's bursts ([`ici_pooled_run`]) raise the cut-off too.
    for (c, &r) in scratch.chosen.iter_mut().zip(raise) {
        if r < above {
            *c = c.min(r as f64);
        }
    }
    // Spread the least smoothing over half a period of the base cut-off, then smooth the
    // index over the same width (both windows clipped at the run's ends).
    let half = ((0.25 * design.rate / own.cutoff_hz).round() as usize).min(n);
    // The sliding minimum by a monotone queue of sample indices (O(n) at any width).
    scratch.spread.clear();
    let (chosen, queue) = (&scratch.chosen, &mut scratch.queue);
    queue.clear();
    let mut next = 0;
    for k in 0..n {
        let last = (k + half).min(n - 1);
        while next <= last {
            while queue.back().is_some_and(|&b| chosen[b] >= chosen[next]) {
                queue.pop_back();
            }
            queue.push_back(next);
            next += 1;
        }
        let first = k.saturating_sub(half);
        while queue.front().is_some_and(|&f| f < first) {
            queue.pop_front();
        }
        scratch
            .spread
            .push(queue.front().map_or(base as f64, |&f| chosen[f]));
    }
    // A running sum for the moving average.
    let mut sum: f64 = scratch.spread[..(half + 1).min(n)].iter().sum();
    let mut report = IciRun::default();
    for (k, o) in out.iter_mut().enumerate() {
        let (a, b) = (k.saturating_sub(half), (k + half + 1).min(n));
        let j = sum / (b - a) as f64;
        // Slide the window: add the sample entering at the right, drop the one leaving.
        if k + half + 1 < n {
            sum += scratch.spread[k + half + 1];
        }
        if k >= half {
            sum -= scratch.spread[k - half];
        }
        let j = j.clamp(0.0, base as f64);
        let j0 = (j.floor() as usize).min(base);
        let j1 = (j0 + 1).min(base);
        let w = j - j0 as f64;
        let (o0, o1) = (&scratch.rungs[j0][k], &scratch.rungs[j1][k]);
        for l in 0..3 {
            o[l] = o0[l] * (1.0 - w) + o1[l] * w;
        }
        if j < base as f64 - 1e-9 {
            report.raised += 1;
            let c = rung(j0).cutoff_hz * (1.0 - w) + rung(j1).cutoff_hz * w;
            report.max_cutoff_hz = report.max_cutoff_hz.max(c);
        }
    }
    if report.raised == 0 {
        report.max_cutoff_hz = own.cutoff_hz;
    }
    Ok(report)
}

/// The ICI choice at sample `k` (1 ≤ k < n − 1) of the rungs' outputs `rungs` (highest cut-off
/// first, each with its interval half-width in `half`, m/s²): the lowest rung whose
/// acceleration interval still intersects every interval above it, in all three coordinates.
fn ici_rung(rungs: &[Vec<[f64; 3]>], half: &[f64], k: usize, rate2: f64) -> usize {
    let mut lo = [f64::NEG_INFINITY; 3];
    let mut hi = [f64::INFINITY; 3];
    let mut keep = 0;
    for (j, (o, &half)) in rungs.iter().zip(half).enumerate() {
        let o: &[[f64; 3]; 3] = o[k - 1..k + 2].try_into().expect("three samples");
        for l in 0..3 {
            let a = (o[2][l] - 2.0 * o[1][l] + o[0][l]) * rate2;
            lo[l] = lo[l].max(a - half);
            hi[l] = hi[l].min(a + half);
            if lo[l] > hi[l] {
                return keep;
            }
        }
        keep = j;
    }
    keep
}

/// The ICI test on the mean of the markers of one rigid segment, over a run where all of
/// them are seen: the mean is a point the segment carries, with the noise of one marker
/// over √m (`noise_m` is the mean's), so a burst the segment's markers share stands out of
/// it √m times more clearly than out of any one of them. The ladder's rungs above `floor`
/// (the member's with the highest own cut-off) and `floor` are tested; where `floor`
/// leaves the intervals above it, `raise` (the run's length, `usize::MAX` for none) gets
/// the rung kept there (if higher than what it holds), for [`ici_lowpass_run`] to smooth
/// each member no more than that. `filled` marks the samples any member's gap fill put
/// there; within [`FILLED_GUARD_PERIODS`] of the period of `guard_hz` (the members' lowest
/// own cut-off) of one, and near the run's ends, nothing is raised.
#[allow(clippy::too_many_arguments)] // the run, its mask and the ladder's parts, each distinct
pub fn ici_pooled_run(
    ladder: &Ladder,
    design: &Design,
    floor: &Rung,
    guard_hz: f64,
    noise_m: f64,
    run: &[[f64; 3]],
    filled: &[bool],
    raise: &mut [usize],
    scratch: &mut IciScratch,
) -> Result<(), SignalError> {
    let n = run.len();
    if filled.len() != n || raise.len() != n {
        return Err(SignalError::Parameter(format!(
            "the segment's masks have {} and {} samples for a run of {n}",
            filled.len(),
            raise.len()
        )));
    }
    let above = ladder
        .rungs
        .iter()
        .take_while(|r| r.cutoff_hz > floor.cutoff_hz * ABOVE_BASE)
        .count();
    let rung = |j: usize| if j < above { &ladder.rungs[j] } else { floor };
    let rungs = above + 1;
    let guard = ends::fit_window(design.rate, guard_hz, n).max(1);
    if above == 0 || n <= 2 * guard || !(noise_m.is_finite() && noise_m > 0.0) {
        return Ok(());
    }
    scratch.filter_rungs(rungs, rung, design, noise_m, run)?;
    let reach = (FILLED_GUARD_PERIODS * design.rate / guard_hz).ceil() as usize;
    scratch.count_filled(filled);
    let rate2 = design.rate * design.rate;
    for (k, r) in raise.iter_mut().enumerate().take(n - guard).skip(guard) {
        if scratch.near_fill(k, reach, n) {
            continue;
        }
        let keep = ici_rung(&scratch.rungs[..rungs], &scratch.half, k, rate2);
        if keep < above {
            *r = (*r).min(keep);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 120.0;

    fn design() -> Design {
        Design {
            order: 2,
            winter_correction: false,
            rate: RATE,
            continue_ends: true,
        }
    }

    /// Uniform white noise of RMS `sigma` (xorshift), deterministic.
    fn noise(seed: u64) -> impl FnMut(f64) -> f64 {
        let mut state = seed | 1;
        move |sigma: f64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * sigma * 12f64.sqrt()
        }
    }

    /// `run` through the time-varying low-pass (the ladder from 30 Hz down, the marker's own
    /// cut-off `base`, noise `noise_m`) and through the fixed filter at `base`.
    fn adaptive_and_fixed(
        d: &Design,
        base: f64,
        noise_m: f64,
        run: &[[f64; 3]],
    ) -> (IciRun, Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let ladder = Ladder::new(d, 30.0, 1.0).unwrap();
        let own = Rung::new(d, base).unwrap().unwrap();
        let mut out = vec![[0.0; 3]; run.len()];
        let r = ici_lowpass_run(
            &ladder,
            &own,
            d,
            noise_m,
            run,
            &[],
            &[],
            &mut out,
            &mut IciScratch::default(),
        )
        .unwrap();
        let mut fixed = vec![[0.0; 3]; run.len()];
        let bw = d.filter(base).unwrap().unwrap();
        ends::lowpass_run(
            &bw,
            RATE,
            base,
            true,
            run,
            &mut fixed,
            &mut RunScratch::default(),
        )
        .unwrap();
        (r, out, fixed)
    }

    fn second_difference(x: &[[f64; 3]], k: usize, l: usize) -> f64 {
        (x[k + 1][l] - 2.0 * x[k][l] + x[k - 1][l]) * RATE * RATE
    }

    /// The noise the intervals are built on: white noise through the filter and the second
    /// difference has the standard deviation `accel_noise_gain` predicts, at a low and a
    /// high cut-off.
    #[test]
    fn the_accelerations_noise_is_the_filters_gain() {
        let d = design();
        let mut e = noise(0x9e37_79b9_7f4a_7c15);
        let run: Vec<[f64; 3]> = (0..24_000).map(|_| [e(1.0), e(1.0), e(1.0)]).collect();
        let mut out = vec![[0.0; 3]; run.len()];
        let mut scratch = RunScratch::default();
        for cutoff in [3.0, 8.0, 25.0] {
            let bw = d.filter(cutoff).unwrap().unwrap();
            ends::lowpass_run(&bw, RATE, cutoff, true, &run, &mut out, &mut scratch).unwrap();
            let (mut sum, mut count) = (0.0, 0.0);
            for k in 500..run.len() - 500 {
                for l in 0..3 {
                    sum += second_difference(&out, k, l).powi(2);
                    count += 1.0;
                }
            }
            let measured = (sum / count).sqrt();
            let predicted = accel_noise_gain(&d, cutoff);
            assert!(
                (measured / predicted - 1.0).abs() < 0.03,
                "{cutoff} Hz: measured {measured:.1}, predicted {predicted:.1} /s² per m"
            );
        }
    }

    /// A smooth motion (a gait-like cycle) with 1 mm noise: the time-varying low-pass keeps
    /// the marker's own cut-off nearly everywhere, so its output is the fixed filter's.
    #[test]
    fn a_motion_without_bursts_keeps_its_cutoff() {
        let d = design();
        let mut e = noise(0x2545_f491_4f6c_dd1d);
        let n = 1200;
        let run: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let w = 2.0 * std::f64::consts::PI * 0.9 * i as f64 / RATE;
                [
                    0.3 * w.sin() + 0.04 * (3.0 * w).sin() + e(1e-3),
                    0.05 * (2.0 * w).cos() + e(1e-3),
                    0.9 + 0.02 * (2.0 * w).sin() + e(1e-3),
                ]
            })
            .collect();
        // The marker's own cut-off and noise, as conditioning has them.
        let chosen = super::super::residual::residual_analysis_cutoff(
            &d,
            &[&run],
            1.0,
            15.0,
            &mut Default::default(),
        )
        .unwrap()
        .unwrap();
        let base = chosen.cutoff_hz;
        let (r, out, fixed) = adaptive_and_fixed(&d, base, chosen.noise_m, &run);
        assert!(
            r.raised < n / 50,
            "{} of {n} samples raised above {base:.1} Hz (to {:.1} Hz)",
            r.raised,
            r.max_cutoff_hz
        );
        let worst = (0..n)
            .flat_map(|k| (0..3).map(move |l| (k, l)))
            .map(|(k, l)| (out[k][l] - fixed[k][l]).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-3,
            "{:.2} mm from the fixed low-pass",
            worst * 1e3
        );
    }

    /// Four markers of one segment: a slow cycle and, at sample `at` (if `amp_m` > 0), a
    /// burst of `amp_m` along x (a Gaussian bump of 2.5 samples' width, a 20 ms flick), each
    /// marker with its own offset and 1 mm of noise; with the truth's x accelerations.
    fn segment_with_burst(
        amp_m: f64,
        seed: u64,
        n: usize,
        at: usize,
        count: usize,
        s: f64,
    ) -> (Vec<Vec<[f64; 3]>>, Vec<f64>) {
        let mut e = noise(seed);
        let w0 = 2.0 * std::f64::consts::PI * 0.9;
        let h = 1.0 / RATE;
        let bump = |i: usize| {
            let u = (i as f64 - at as f64) / s;
            amp_m * (-0.5 * u * u).exp()
        };
        let truth: Vec<f64> = (0..n)
            .map(|i| {
                let u = (i as f64 - at as f64) / s;
                let t = i as f64 * h;
                -0.3 * w0 * w0 * (w0 * t).sin() + bump(i) * (u * u - 1.0) / (s * h).powi(2)
            })
            .collect();
        let markers = (0..count)
            .map(|m| {
                let off = [0.05 * m as f64, 0.03 * (m % 2) as f64, 0.1];
                (0..n)
                    .map(|i| {
                        let w = w0 * i as f64 / RATE;
                        [
                            off[0] + 0.3 * w.sin() + bump(i) + e(1e-3),
                            off[1] + 0.05 * (2.0 * w).cos() + e(1e-3),
                            off[2] + 0.9 + 0.02 * (2.0 * w).sin() + e(1e-3),
                        ]
                    })
                    .collect()
            })
            .collect();
        (markers, truth)
    }

    /// Per marker of `markers` (own cut-off 6 Hz, noise 1 mm), the time-varying low-pass's
    /// output, by its own test alone or also by the mean's ([`ici_pooled_run`]); with the
    /// samples raised and the samples the mean's test raised.
    fn own_or_pooled(
        markers: &[Vec<[f64; 3]>],
        pooled: bool,
    ) -> (Vec<Vec<[f64; 3]>>, usize, Vec<usize>) {
        let d = design();
        let ladder = Ladder::new(&d, 30.0, 1.0).unwrap();
        let own = Rung::new(&d, 6.0).unwrap().unwrap();
        let n = markers[0].len();
        let m = markers.len() as f64;
        let mut scratch = IciScratch::default();
        let mut raise = vec![usize::MAX; n];
        if pooled {
            let mean: Vec<[f64; 3]> = (0..n)
                .map(|k| {
                    let mut c = [0.0; 3];
                    for x in markers {
                        for l in 0..3 {
                            c[l] += x[k][l] / m;
                        }
                    }
                    c
                })
                .collect();
            ici_pooled_run(
                &ladder,
                &d,
                &own,
                6.0,
                1e-3 / m.sqrt(),
                &mean,
                &vec![false; n],
                &mut raise,
                &mut scratch,
            )
            .unwrap();
        }
        let by_mean: Vec<usize> = (0..n).filter(|&k| raise[k] != usize::MAX).collect();
        let mut raised = 0;
        let outs = markers
            .iter()
            .map(|x| {
                let mut out = vec![[0.0; 3]; n];
                let r = ici_lowpass_run(
                    &ladder,
                    &own,
                    &d,
                    1e-3,
                    x,
                    &[],
                    if pooled { &raise } else { &[] },
                    &mut out,
                    &mut scratch,
                )
                .unwrap();
                raised += r.raised;
                out
            })
            .collect();
        (outs, raised, by_mean)
    }

    /// A 6 mm flick shared by a limb's six markers, with 1 mm of noise on each: no
    /// marker's own test tells it from the noise, their mean's does, on every one of five
    /// noise seeds, and the markers' accelerations through it come a third closer to the
    /// truth; without the flick the mean's test raises (almost) nothing.
    #[test]
    fn a_burst_the_markers_share_is_found_in_their_mean() {
        let (n, at) = (1200, 600);
        let (mut quiet, mut quiet_samples) = (0, 0);
        for seed in 1..=5u64 {
            let (markers, truth) = segment_with_burst(0.006, seed * 0x9e37_79b9, n, at, 6, 4.0);
            // The x acceleration's RMS error over ±10 samples of the flick.
            let err = |outs: &[Vec<[f64; 3]>]| {
                let mut sq = 0.0;
                for o in outs {
                    for (k, t) in truth.iter().enumerate().take(at + 11).skip(at - 10) {
                        sq += (second_difference(o, k, 0) - t).powi(2);
                    }
                }
                (sq / (21 * outs.len()) as f64).sqrt()
            };
            let (own, own_raised, _) = own_or_pooled(&markers, false);
            let (pooled, _, by_mean) = own_or_pooled(&markers, true);
            assert_eq!(own_raised, 0, "seed {seed}: the markers' own tests raised");
            assert!(
                by_mean.iter().any(|k| k.abs_diff(at) <= 10),
                "seed {seed}: the mean raised {by_mean:?}"
            );
            let (e_own, e_pooled) = (err(&own), err(&pooled));
            assert!(
                e_pooled < 0.75 * e_own,
                "seed {seed}: {e_pooled:.2} m/s² against {e_own:.2} by the own tests"
            );
            let (still, _) = segment_with_burst(0.0, seed * 0x9e37_79b9, n, at, 6, 4.0);
            let (_, raised, _) = own_or_pooled(&still, true);
            quiet += raised;
            quiet_samples += 6 * n;
        }
        assert!(
            quiet * 100 < quiet_samples,
            "{quiet} of {quiet_samples} samples raised without a burst"
        );
    }

    /// A gap's fill that bends where the motion does not (20 mm over 8 samples, as a spline
    /// through noisy samples can): marked as filled, it raises no sample's cut-off within
    /// the guard; unmarked, the same samples read as a burst and are raised.
    #[test]
    fn a_fills_bend_raises_no_cutoff() {
        let d = design();
        let mut e = noise(0x0bad_f111_5eed_1234);
        let n = 600;
        let (start, len) = (300, 8);
        let run: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let w = 2.0 * std::f64::consts::PI * 0.9 * i as f64 / RATE;
                let bend = if (start..start + len).contains(&i) {
                    let u = (i - start) as f64 + 0.5;
                    0.02 * (std::f64::consts::PI * u / len as f64).sin()
                } else {
                    0.0
                };
                [
                    0.3 * w.sin() + bend + e(1e-3),
                    0.05 * (2.0 * w).cos() + e(1e-3),
                    0.9 + 0.02 * (2.0 * w).sin() + e(1e-3),
                ]
            })
            .collect();
        let ladder = Ladder::new(&d, 30.0, 1.0).unwrap();
        let own = Rung::new(&d, 6.0).unwrap().unwrap();
        let filled: Vec<bool> = (0..n).map(|i| (start..start + len).contains(&i)).collect();
        let mut out = vec![[0.0; 3]; n];
        let mut scratch = IciScratch::default();
        let unmarked = ici_lowpass_run(
            &ladder,
            &own,
            &d,
            1e-3,
            &run,
            &[],
            &[],
            &mut out,
            &mut scratch,
        )
        .unwrap();
        assert!(
            unmarked.raised > 0,
            "the bend reads as a burst when unmarked"
        );
        let marked = ici_lowpass_run(
            &ladder,
            &own,
            &d,
            1e-3,
            &run,
            &filled,
            &[],
            &mut out,
            &mut scratch,
        )
        .unwrap();
        assert_eq!(marked.raised, 0, "raised to {:.1} Hz", marked.max_cutoff_hz);
        // A mask of the wrong length is an error, not a panic.
        assert!(ici_lowpass_run(
            &ladder,
            &own,
            &d,
            1e-3,
            &run,
            &filled[1..],
            &[],
            &mut out,
            &mut scratch
        )
        .is_err());
    }

    /// A burst (a 60 ms acceleration pulse of 60 m/s², a throw's release) in a slow motion
    /// with 1 mm noise: the time-varying low-pass follows the burst's acceleration much
    /// closer than the fixed cut-off, and is no noisier away from it.
    #[test]
    fn a_burst_is_smoothed_less() {
        let d = design();
        let mut e = noise(0x5851_f42d_4c95_7f2d);
        let n = 720;
        let (t0, width, peak) = (3.0, 0.03, 60.0);
        // The pulse's position: the double integral of peak·exp(−((t − t0)/width)²/2).
        let pulse = |t: f64| {
            let u = (t - t0) / (width * std::f64::consts::SQRT_2);
            let erf = |x: f64| {
                // Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7).
                let s = x.signum();
                let x = x.abs();
                let k = 1.0 / (1.0 + 0.327_591_1 * x);
                let p = k
                    * (0.254_829_592
                        + k * (-0.284_496_736
                            + k * (1.421_413_741 + k * (-1.453_152_027 + k * 1.061_405_429))));
                s * (1.0 - p * (-x * x).exp())
            };
            let c = peak * width * (std::f64::consts::PI / 2.0).sqrt();
            let s = width * std::f64::consts::SQRT_2;
            // ∫∫ of the Gaussian: c·[(t − t0)(1 + erf u) + s e^{−u²}/√π].
            c * ((t - t0) * (1.0 + erf(u)) + s * (-u * u).exp() / std::f64::consts::PI.sqrt())
        };
        let accel = |t: f64| peak * (-0.5 * ((t - t0) / width).powi(2)).exp();
        let truth: Vec<f64> = (0..n).map(|i| 0.1 * (i as f64 / RATE).sin()).collect();
        let run: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let t = i as f64 / RATE;
                [truth[i] + pulse(t) + e(1e-3), e(1e-3), e(1e-3)]
            })
            .collect();
        let base = 5.0;
        let (r, out, fixed) = adaptive_and_fixed(&d, base, 1e-3, &run);
        let rms = |x: &[[f64; 3]], frames: &mut dyn Iterator<Item = usize>| {
            let (mut s, mut c) = (0.0, 0.0);
            for k in frames {
                let t = k as f64 / RATE;
                let a = accel(t) - 0.1 * t.sin();
                s += (second_difference(x, k, 0) - a).powi(2);
                c += 1.0;
            }
            (s / c).sqrt()
        };
        let burst = |k: usize| (k as f64 / RATE - t0).abs() < 0.1;
        let quiet = |k: usize| (k as f64 / RATE - t0).abs() > 0.5;
        let (b_ici, b_fixed) = (
            rms(&out, &mut (20..n - 20).filter(|&k| burst(k))),
            rms(&fixed, &mut (20..n - 20).filter(|&k| burst(k))),
        );
        let (q_ici, q_fixed) = (
            rms(&out, &mut (20..n - 20).filter(|&k| quiet(k))),
            rms(&fixed, &mut (20..n - 20).filter(|&k| quiet(k))),
        );
        assert!(r.raised > 0 && r.max_cutoff_hz > 1.5 * base, "{r:?}");
        assert!(
            b_ici < 0.5 * b_fixed,
            "over the burst: {b_ici:.2} m/s² against the fixed cut-off's {b_fixed:.2}"
        );
        assert!(
            q_ici < 1.1 * q_fixed,
            "away from it: {q_ici:.3} m/s² against {q_fixed:.3}"
        );
    }
}
