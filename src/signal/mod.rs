//! Marker conditioning (`METHOD.md` §1, §6): validity and gap filling, zero-lag Butterworth
//! filtering of each contiguous valid run, velocities and accelerations, C²-continuous
//! interpolation between frames, label mapping and the lab's up axis. Output in metres.

pub mod adaptive;
pub mod axes;
pub mod butterworth;
pub mod derivatives;
pub mod ends;
pub mod gaps;
pub mod mapping;
pub mod residual;
pub mod rigid;

use crate::c3d::{C3d, C3dError, Points};
use axes::{decide_up, up_from_data, Axis, UpAxis};
use butterworth::Butterworth;
use gaps::Gap;
use serde::Serialize;

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.80665;

/// What can go wrong conditioning markers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignalError {
    /// A parameter is out of range (names it).
    #[error("{0}")]
    Parameter(String),
    /// A signal is too short for the filter's padding.
    #[error("{samples} samples are too few: the filter needs at least {needed}")]
    TooShort {
        /// Samples given.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// The file's data cannot be used.
    #[error(transparent)]
    C3d(#[from] C3dError),
}

/// The low-pass filter applied to marker trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FilterSpec {
    /// Cut-off (Hz): the −3 dB point of the zero-lag filter when `winter_correction` is on,
    /// otherwise the design cut-off of each pass.
    pub cutoff_hz: f64,
    /// Order of the zero-lag filter (even): the design order is half of it, run forward and
    /// backward. The biomechanics default "4th-order Butterworth" is 4.
    pub order: usize,
    /// Raise the design cut-off so that the two passes keep −3 dB at `cutoff_hz` (Winter).
    pub winter_correction: bool,
    /// Choose each marker's cut-off from its own data by Winter's residual analysis
    /// ([`residual::residual_analysis_cutoff`]), at most `cutoff_hz` and at least
    /// [`RESIDUAL_ANALYSIS_MIN_HZ`]; off, every marker gets `cutoff_hz`.
    pub residual_analysis: bool,
    /// Pad each run as SciPy's `filtfilt` does (odd reflection over 3·(order + 1) samples)
    /// instead of continuing its ends by their curvature ([`ends`]): the same samples as
    /// SciPy, with the acceleration pulled toward zero near each end.
    pub odd_padding: bool,
    /// With residual analysis, smooth each sample as little as its data require: a marker's
    /// own cut-off where it holds, raised (up to twice the ceiling) through bursts such as a
    /// throw's release, by the intersection-of-confidence-intervals rule ([`adaptive`]).
    pub time_varying: bool,
}

/// The lowest cut-off residual analysis may choose (Hz).
pub const RESIDUAL_ANALYSIS_MIN_HZ: f64 = 1.0;

/// Residual analysis's ceiling is at most this fraction of the Nyquist frequency (each pass's
/// design cut-off): a capture at a low rate (25–30 Hz video) gets a ceiling it can filter at
/// instead of an error.
pub const CEILING_OF_NYQUIST: f64 = 0.8;

/// The lowest cut-off the filter accepts (Hz): below it the design's coefficients lose their
/// precision and a human motion is filtered out with the noise.
pub const MIN_CUTOFF_HZ: f64 = 0.1;

impl Default for FilterSpec {
    /// 4th-order zero-lag Butterworth (2nd-order design, forward and backward), each
    /// marker's cut-off by residual analysis at most 15 Hz, raised through bursts.
    fn default() -> Self {
        Self {
            cutoff_hz: 15.0,
            order: 4,
            winter_correction: false,
            residual_analysis: true,
            odd_padding: false,
            time_varying: true,
        }
    }
}

/// How to condition a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditionSpec {
    /// The filter, or `None` for none.
    pub filter: Option<FilterSpec>,
    /// Longest gap (frames) filled by the spline; `None`: 10 frames at 120 Hz, scaled by rate.
    pub max_gap_frames: Option<usize>,
    /// The up axis, when the user sets it.
    pub up: Option<Axis>,
}

impl Default for ConditionSpec {
    fn default() -> Self {
        Self {
            filter: Some(FilterSpec::default()),
            max_gap_frames: None,
            up: None,
        }
    }
}

/// State of a conditioned sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SampleState {
    /// Measured (and filtered).
    Measured,
    /// Filled by the gap spline (then filtered).
    Filled,
    /// No usable sample.
    Missing,
}

/// The filter as applied.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FilterUsed {
    /// Requested cut-off (Hz).
    pub cutoff_hz: f64,
    /// Cut-off of each pass (Hz): equal to `cutoff_hz` unless Winter's correction is on.
    pub design_cutoff_hz: f64,
    /// Order of each pass.
    pub design_order: usize,
    /// Passes (2: forward and backward).
    pub passes: usize,
    /// Shortest run the filter can pad (samples).
    pub min_run: usize,
}

/// What conditioning did to one marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerReport {
    /// The C3D label.
    pub label: String,
    /// Frames with a usable sample after conditioning.
    pub valid_frames: usize,
    /// Gaps filled (from the marker's rigid neighbours, or by the spline).
    pub filled: Vec<Gap>,
    /// Those of `filled` filled from three rigid neighbours ([`gaps::cluster_fill`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub filled_from_neighbours: Vec<NeighbourFill>,
    /// Gaps left (too long, or at the start or end).
    pub gaps: Vec<Gap>,
    /// Valid runs too short to filter or differentiate, dropped rather than guessed.
    pub dropped: Vec<Gap>,
    /// The cut-off residual analysis chose for this marker (Hz), with its estimate of the
    /// noise's RMS (mm); `None` when it was not asked for or had nothing to analyse.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cutoff_hz: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_mm: Option<f64>,
    /// Where the time-varying low-pass ([`adaptive`]) smoothed samples less than `cutoff_hz`:
    /// how many, and the highest cut-off any was given (Hz).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub raised: Option<Raised>,
}

/// A gap filled from three of the marker's rigid neighbours ([`gaps::cluster_fill`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NeighbourFill {
    /// The gap.
    #[serde(flatten)]
    pub gap: Gap,
    /// The neighbours' labels.
    pub from: [String; 3],
}

/// The samples of one marker the time-varying low-pass smoothed less than its cut-off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Raised {
    /// Samples given a higher cut-off.
    pub frames: usize,
    /// The highest cut-off given (Hz).
    pub max_cutoff_hz: f64,
}

/// The conditioning report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConditioningReport {
    /// Longest gap filled (frames).
    pub max_gap_frames: usize,
    /// The filter, if any.
    pub filter: Option<FilterUsed>,
    /// Per marker, in file order.
    pub markers: Vec<MarkerReport>,
    /// Labels with no valid frame at all.
    pub no_data: Vec<String>,
    /// The up axis and the evidence for it.
    pub up_axis: UpAxis,
    /// Warnings naming the marker or parameter concerned.
    pub warnings: Vec<String>,
}

/// Conditioned marker trajectories in metres and seconds, frame-major (`frame * n + point`).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories {
    /// C3D labels, in file order.
    pub labels: Vec<String>,
    /// POINT:DESCRIPTIONS, parallel to `labels` (empty strings where the file has none).
    pub descriptions: Vec<String>,
    /// Frame rate (Hz).
    pub rate: f64,
    /// Number of the first frame.
    pub first_frame: u32,
    /// Number of frames.
    pub frames: usize,
    /// Positions (m).
    pub pos: Vec<[f64; 3]>,
    /// Velocities (m/s).
    pub vel: Vec<[f64; 3]>,
    /// Accelerations (m/s²).
    pub acc: Vec<[f64; 3]>,
    /// Sample states.
    pub state: Vec<SampleState>,
    /// Per point, the low-pass cut-off its samples were filtered at (Hz): the filter's, or
    /// the one residual analysis chose; `None` where unfiltered.
    pub cutoff_hz: Vec<Option<f64>>,
    /// Per point, where the time-varying low-pass raised its cut-off; `None` where it did not.
    pub raised: Vec<Option<Raised>>,
    /// Per point, runs of frames (0-based start, length) where the file has a sample that
    /// the checks before conditioning left out (a label swap's stray samples, a marker off
    /// its cluster: `reconstruct`'s); empty where none, or where conditioning was given the
    /// points as they are.
    pub left_out: Vec<Vec<(usize, usize)>>,
    /// Unit vector of the lab's up axis.
    pub up: [f64; 3],
    /// Gravity in the lab (m/s², along −up).
    pub gravity: [f64; 3],
}

impl Trajectories {
    /// Number of points.
    pub fn count(&self) -> usize {
        self.labels.len()
    }

    /// The state of `point`'s sample at `frame` (missing outside the trial).
    fn state_at(&self, frame: usize, point: usize) -> SampleState {
        if frame < self.frames && point < self.count() {
            self.state[frame * self.count() + point]
        } else {
            SampleState::Missing
        }
    }

    /// Whether `point` has a usable sample at `frame`.
    pub fn is_valid(&self, frame: usize, point: usize) -> bool {
        self.state_at(frame, point) != SampleState::Missing
    }

    /// Whether `point`'s sample at `frame` was measured (not filled, not missing).
    pub fn is_measured(&self, frame: usize, point: usize) -> bool {
        self.state_at(frame, point) == SampleState::Measured
    }

    /// Whether `point`'s sample at `frame` is the conditioning's fill (a gap closed from the
    /// rigid neighbours or by a spline), not a measurement.
    pub fn is_filled(&self, frame: usize, point: usize) -> bool {
        self.state_at(frame, point) == SampleState::Filled
    }

    /// Position, velocity and acceleration of `point` at time `t` (s from the first frame),
    /// interpolated C²-continuously (quintic Hermite) between the two frames around `t`;
    /// `None` where either is missing or `t` is outside the trial.
    pub fn sample(&self, point: usize, t: f64) -> Option<[[f64; 3]; 3]> {
        self.sample_at(point, &self.sample_time(t)?)
    }

    /// Where time `t` falls (its interval and the interpolation weights there), for
    /// [`Trajectories::sample_at`]: computed once for every point sampled at `t`. `None`
    /// outside the trial.
    pub fn sample_time(&self, t: f64) -> Option<SampleTime> {
        let h = 1.0 / self.rate;
        let u = t * self.rate;
        if u.is_nan() || u < 0.0 || u > (self.frames.saturating_sub(1)) as f64 {
            return None;
        }
        let f0 = (u.floor() as usize).min(self.frames.saturating_sub(2));
        let s = u - f0 as f64;
        Some(SampleTime {
            u,
            f0,
            basis: derivatives::QuinticBasis::new(h, s),
        })
    }

    /// [`Trajectories::sample`] of `point` at a time from [`Trajectories::sample_time`].
    #[allow(clippy::needless_range_loop)] // one axis index across position, velocity, acceleration
    pub fn sample_at(&self, point: usize, at: &SampleTime) -> Option<[[f64; 3]; 3]> {
        if point >= self.count() {
            return None;
        }
        let (u, f0) = (at.u, at.f0);
        if self.frames == 1 {
            let i = point;
            return self
                .is_valid(0, point)
                .then(|| [self.pos[i], self.vel[i], self.acc[i]]);
        }
        if !self.is_valid(f0, point) || !self.is_valid(f0 + 1, point) {
            // Exactly on a valid frame next to a missing one.
            let f = u.round() as usize;
            if (u - f as f64).abs() < 1e-9 && self.is_valid(f, point) {
                let i = f * self.count() + point;
                return Some([self.pos[i], self.vel[i], self.acc[i]]);
            }
            return None;
        }
        let (i, j) = (f0 * self.count() + point, (f0 + 1) * self.count() + point);
        let mut out = [[0.0; 3]; 3];
        for a in 0..3 {
            let (p, v, acc) = at.basis.eval([
                self.pos[i][a],
                self.vel[i][a],
                self.acc[i][a],
                self.pos[j][a],
                self.vel[j][a],
                self.acc[j][a],
            ]);
            out[0][a] = p;
            out[1][a] = v;
            out[2][a] = acc;
        }
        Some(out)
    }
}

/// A time inside a trial, as [`Trajectories::sample_at`] needs it: its frame position `u`
/// (fractional), the interval's first frame, and the interpolation weights there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleTime {
    u: f64,
    f0: usize,
    basis: derivatives::QuinticBasis,
}

fn gap(first_frame: u32, (start, len): (usize, usize)) -> Gap {
    Gap {
        start,
        frame: first_frame.saturating_add(start as u32),
        len,
    }
}

/// Condition every point of a trial: validity, gap filling, zero-lag filtering per valid
/// run, derivatives, up axis. Errors name the parameter (rate, cut-off, order, units).
pub fn condition(
    c3d: &C3d,
    spec: &ConditionSpec,
) -> Result<(Trajectories, ConditioningReport), SignalError> {
    condition_points(&c3d.points, &c3d.subject.label_prefixes, spec)
}

/// [`condition`] on a file's points (`prefixes`: the subject's label prefixes, for the up
/// axis's evidence).
pub fn condition_points(
    p: &Points,
    prefixes: &[String],
    spec: &ConditionSpec,
) -> Result<(Trajectories, ConditioningReport), SignalError> {
    condition_segments(p, prefixes, spec, &[])
}

/// A marker's samples with its gaps filled, and its own cut-off ([`condition_segments`]).
struct Prepared {
    xyz: Vec<[f64; 3]>,
    /// Measured or filled.
    valid: Vec<bool>,
    measured: Vec<bool>,
    filled: gaps::Runs,
    left: gaps::Runs,
    by_neighbours: gaps::FilledBy,
    /// The marker's own low-pass and residual analysis's finding, where it ran.
    chosen: Option<(Butterworth, residual::ResidualCutoff)>,
    own_rung: Option<adaptive::Rung>,
}

/// [`condition_points`], with `segments`: sets of points (indices into `p`) that one rigid
/// segment carries (a model body's markers). Where the time-varying low-pass runs, each
/// set's mean is tested for bursts too ([`adaptive::ici_pooled_run`]), and a burst found
/// there raises every member's cut-off: the mean of m markers has 1/√m of one marker's
/// noise, so a burst they share (a leg's at a throw's release) shows in it where no single
/// marker's own test can tell it from noise.
pub fn condition_segments(
    p: &Points,
    prefixes: &[String],
    spec: &ConditionSpec,
    segments: &[Vec<usize>],
) -> Result<(Trajectories, ConditioningReport), SignalError> {
    let rate = p.rate;
    if !(rate.is_finite() && rate > 0.0) {
        return Err(SignalError::Parameter(format!(
            "POINT:RATE is {rate} Hz: conditioning needs a positive frame rate"
        )));
    }
    let to_m = p.unit_to_metres()?;
    let max_gap = spec
        .max_gap_frames
        .unwrap_or_else(|| ((10.0 * rate / 120.0).round() as usize).max(1));
    // Residual analysis's ceiling, lowered below the Nyquist frequency where the rate is too
    // low for it (a note says so); a fixed cut-off there is an error.
    let mut ceiling_lowered = None;
    let filter = match &spec.filter {
        None => None,
        Some(f) => {
            let mut f = *f;
            if f.order < 2 || f.order % 2 != 0 || f.order > 32 {
                return Err(SignalError::Parameter(format!(
                    "filter order {}: the zero-lag order must be even, from 2 to 32 (4 = a 2nd-order design run forward and backward)",
                    f.order
                )));
            }
            let design_order = f.order / 2;
            let nyquist = rate / 2.0;
            // The same design serves the fixed cut-off and residual analysis's.
            let design = residual::Design {
                order: design_order,
                winter_correction: f.winter_correction,
                rate,
                continue_ends: !f.odd_padding,
            };
            if f.residual_analysis && f.cutoff_hz.is_finite() {
                // The design cut-off grows with the cut-off (Winter's correction raises it).
                let ratio = design.design_cutoff_hz(1.0);
                let limit = CEILING_OF_NYQUIST * nyquist / ratio;
                if f.cutoff_hz > limit {
                    ceiling_lowered = Some((f.cutoff_hz, limit));
                    f.cutoff_hz = limit;
                }
            }
            if f.cutoff_hz.is_finite() && f.cutoff_hz > 0.0 && f.cutoff_hz < MIN_CUTOFF_HZ {
                return Err(SignalError::Parameter(format!(
                    "filter cut-off {} Hz: below {MIN_CUTOFF_HZ} Hz a low-pass takes out the motion itself",
                    f.cutoff_hz
                )));
            }
            if !(f.cutoff_hz.is_finite() && f.cutoff_hz > 0.0 && f.cutoff_hz < nyquist) {
                return Err(SignalError::Parameter(format!(
                    "filter cut-off {} Hz: must be above 0 and below the Nyquist frequency, {nyquist} Hz at {rate} Hz",
                    f.cutoff_hz
                )));
            }
            let design_cutoff = design.design_cutoff_hz(f.cutoff_hz);
            if design_cutoff >= nyquist {
                return Err(SignalError::Parameter(format!(
                    "filter cut-off {} Hz: with Winter's correction each pass needs {design_cutoff:.2} Hz, at or above the Nyquist frequency ({nyquist} Hz)",
                    f.cutoff_hz
                )));
            }
            let bw = Butterworth::low_pass(design_order, design_cutoff, rate)?;
            let used = FilterUsed {
                cutoff_hz: f.cutoff_hz,
                design_cutoff_hz: design_cutoff,
                design_order,
                passes: 2,
                min_run: bw.padlen() + 1,
            };
            Some((bw, used, design))
        }
    };
    let n = p.count();
    let frames = p.frames;
    let h = 1.0 / rate;
    // A trial shorter than the filter's shortest run (a static trial of a few frames, or a
    // single one) is used unfiltered rather than left without a sample.
    let filter_min_run = filter.as_ref().map(|(_, used, _)| used.min_run.max(4));
    let too_short = filter_min_run.filter(|&need| frames < need);
    let filter = if too_short.is_some() { None } else { filter };
    let mut pos = vec![[0.0; 3]; n * frames];
    let mut vel = vec![[0.0; 3]; n * frames];
    let mut acc = vec![[0.0; 3]; n * frames];
    let mut state = vec![SampleState::Missing; n * frames];
    let mut markers = Vec::with_capacity(n);
    let mut cutoffs = Vec::with_capacity(n);
    let mut no_data = Vec::new();
    let mut warnings = Vec::new();
    if let Some(need) = too_short {
        warnings.push(format!(
            "the trial's {frames} frame(s) are fewer than the {need} the low-pass filter needs: its samples are used unfiltered"
        ));
    }
    let mut short_runs = Vec::new();
    let mut out = Vec::new();
    let mut scratch = ends::RunScratch::default();
    let mut spectra = residual::ResidualScratch::default();
    let mut ici = adaptive::IciScratch::default();
    // The time-varying low-pass's rungs, shared by the markers: from a multiple of the
    // ceiling (within the share of the Nyquist frequency the ceiling is held to) down to the
    // lowest cut-off residual analysis may choose.
    let ladder = match (&spec.filter, &filter) {
        (Some(f), Some((_, used, design))) if f.residual_analysis && f.time_varying => {
            let cap = CEILING_OF_NYQUIST * 0.5 * rate / design.design_cutoff_hz(1.0);
            let top = (adaptive::TOP_OF_CEILING * used.cutoff_hz).min(cap);
            Some(adaptive::Ladder::new(
                design,
                top,
                RESIDUAL_ANALYSIS_MIN_HZ,
            )?)
        }
        _ => None,
    };
    let (mut dv, mut da) = (Vec::new(), Vec::new());
    let mut filled_mask = Vec::new();
    // The raw samples, for the gaps' fills from the markers' neighbours.
    let sample = |pt: usize, f: usize| {
        let i = f * n + pt;
        gaps::is_valid(p.xyz[i], p.residual[i]).then(|| p.xyz[i].map(|v| f64::from(v) * to_m))
    };
    let cluster_window =
        ((gaps::CLUSTER_WINDOW_S * rate).round() as usize).max(gaps::SPLINE_SUPPORT);
    // Who may lend a gap its fill: the trial's markers, not the points other programs
    // computed (angles, joint centres, …). The marker itself is among them but never
    // serves: it is missing throughout its gap.
    let lenders: Vec<usize> = (0..n)
        .filter(|&pt| !mapping::is_computed_label(&p.labels[pt], prefixes))
        .collect();
    let min_run = if too_short.is_some() {
        1
    } else {
        filter_min_run.unwrap_or(4)
    };
    // One marker's samples, its gaps filled (from its rigid neighbours where three are seen
    // through a gap, else by the spline), and its own cut-off by residual analysis over its
    // runs, when asked for; `None` for a marker never seen.
    let prepare = |pt: usize,
                   spectra: &mut residual::ResidualScratch|
     -> Result<Option<Prepared>, SignalError> {
        let mut xyz = vec![[0.0f64; 3]; frames];
        let mut valid = vec![false; frames];
        for f in 0..frames {
            let i = f * n + pt;
            valid[f] = gaps::is_valid(p.xyz[i], p.residual[i]);
            xyz[f] = p.xyz[i].map(|v| f64::from(v) * to_m);
        }
        if !valid.iter().any(|&v| v) {
            return Ok(None);
        }
        let measured = valid.clone();
        let neighbours = |g: (usize, usize), xyz: &[[f64; 3]], valid: &[bool]| {
            gaps::cluster_fill(g, xyz, valid, cluster_window, &lenders, &sample)
        };
        let (filled, left, by_neighbours) =
            gaps::fill_gaps(&mut xyz, &mut valid, max_gap, Some(&neighbours));
        let mut chosen = None;
        let mut own_rung = None;
        if let (Some(f), Some((_, used, design))) = (&spec.filter, &filter) {
            if f.residual_analysis {
                // The ceiling as used (lowered at a low rate).
                let ceiling = used.cutoff_hz;
                let runs: Vec<&[[f64; 3]]> = gaps::valid_runs(&valid)
                    .into_iter()
                    .filter(|&(_, len)| len >= min_run)
                    .map(|(start, len)| &xyz[start..start + len])
                    .collect();
                let lo = RESIDUAL_ANALYSIS_MIN_HZ.min(ceiling);
                if let Some(c) =
                    residual::residual_analysis_cutoff(design, &runs, lo, ceiling, spectra)?
                {
                    if let Some(bw) = design.filter(c.cutoff_hz)? {
                        if ladder.is_some() {
                            own_rung =
                                Some(adaptive::Rung::with_filter(design, c.cutoff_hz, bw.clone()));
                        }
                        chosen = Some((bw, c));
                    }
                }
            }
        }
        Ok(Some(Prepared {
            xyz,
            valid,
            measured,
            filled,
            left,
            by_neighbours,
            chosen,
            own_rung,
        }))
    };
    // The segments' bursts: per member, the rung each sample needs at least (usize::MAX for
    // none), from the segment's mean over the frames where all of its members are seen.
    let mut prepared: Vec<Option<Prepared>> = (0..n).map(|_| None).collect();
    let mut raise: Vec<Vec<usize>> = vec![Vec::new(); n];
    if let (Some(l), Some((_, _, design))) = (&ladder, &filter) {
        for seg in segments {
            let mut members = Vec::new();
            for &pt in seg {
                if pt >= n || members.contains(&pt) {
                    continue;
                }
                if prepared[pt].is_none() {
                    prepared[pt] = prepare(pt, &mut spectra)?;
                }
                if prepared[pt]
                    .as_ref()
                    .is_some_and(|m| m.chosen.is_some() && m.own_rung.is_some())
                {
                    members.push(pt);
                }
            }
            if members.len() < 2 {
                continue;
            }
            let of = |pt: usize| prepared[pt].as_ref().expect("prepared");
            let own = |pt: usize| of(pt).chosen.as_ref().expect("a cut-off");
            // Tested down to the highest own cut-off; guarded by the lowest's period.
            let cutoff = |pt: usize| own(pt).1.cutoff_hz;
            let top = members
                .iter()
                .copied()
                .max_by(|&a, &b| cutoff(a).total_cmp(&cutoff(b)))
                .expect("two members");
            let floor = of(top).own_rung.as_ref().expect("a rung");
            let guard_hz = members
                .iter()
                .map(|&pt| cutoff(pt))
                .fold(f64::INFINITY, f64::min);
            let m = members.len() as f64;
            let noise_m = members
                .iter()
                .map(|&pt| own(pt).1.noise_m.powi(2))
                .sum::<f64>()
                .sqrt()
                / m;
            let all_seen: Vec<bool> = (0..frames)
                .map(|f| members.iter().all(|&pt| of(pt).valid[f]))
                .collect();
            let mut seg_raise = vec![usize::MAX; frames];
            for (start, len) in gaps::valid_runs(&all_seen) {
                if len < min_run {
                    continue;
                }
                let mean: Vec<[f64; 3]> = (start..start + len)
                    .map(|f| {
                        let mut c = [0.0; 3];
                        for &pt in &members {
                            for (c, x) in c.iter_mut().zip(of(pt).xyz[f]) {
                                *c += x / m;
                            }
                        }
                        c
                    })
                    .collect();
                let filled: Vec<bool> = (start..start + len)
                    .map(|f| members.iter().any(|&pt| !of(pt).measured[f]))
                    .collect();
                adaptive::ici_pooled_run(
                    l,
                    design,
                    floor,
                    guard_hz,
                    noise_m,
                    &mean,
                    &filled,
                    &mut seg_raise[start..start + len],
                    &mut ici,
                )?;
            }
            for &pt in &members {
                let r = &mut raise[pt];
                if r.is_empty() {
                    r.resize(frames, usize::MAX);
                }
                for (r, &s) in r.iter_mut().zip(&seg_raise) {
                    *r = (*r).min(s);
                }
            }
        }
    }
    for pt in 0..n {
        let label = p.labels[pt].clone();
        let prep = match prepared[pt].take() {
            Some(prep) => Some(prep),
            None => prepare(pt, &mut spectra)?,
        };
        let Some(Prepared {
            xyz,
            valid,
            measured,
            filled,
            left,
            by_neighbours,
            chosen,
            own_rung,
        }) = prep
        else {
            no_data.push(label.clone());
            markers.push(MarkerReport {
                label,
                valid_frames: 0,
                filled: vec![],
                filled_from_neighbours: vec![],
                gaps: vec![],
                dropped: vec![],
                cutoff_hz: None,
                noise_mm: None,
                raised: None,
            });
            cutoffs.push(None);
            continue;
        };
        let mut dropped = Vec::new();
        let mut raised = Raised {
            frames: 0,
            max_cutoff_hz: 0.0,
        };
        for (start, len) in gaps::valid_runs(&valid) {
            if len < min_run {
                dropped.push(gap(p.first_frame, (start, len)));
                continue;
            }
            // The three coordinates together, each as alone.
            let run = &xyz[start..start + len];
            out.resize(len, [0.0; 3]);
            // The marker's own filter where residual analysis chose one, else the fixed one.
            let lowpass = filter.as_ref().map(|(bw, used, d)| match &chosen {
                Some((own, c)) => (
                    own,
                    c.cutoff_hz,
                    d.continue_ends,
                    ladder
                        .as_ref()
                        .zip(own_rung.as_ref())
                        .map(|(l, own)| (l, own, d, c.noise_m)),
                ),
                None => (bw, used.cutoff_hz, d.continue_ends, None),
            });
            match lowpass {
                // The time-varying low-pass where residual analysis gave the noise.
                Some((_, _, _, Some((l, own, d, noise)))) => {
                    filled_mask.clear();
                    filled_mask.extend(measured[start..start + len].iter().map(|&m| !m));
                    let r = adaptive::ici_lowpass_run(
                        l,
                        own,
                        d,
                        noise,
                        run,
                        &filled_mask,
                        raise[pt].get(start..start + len).unwrap_or(&[]),
                        &mut out,
                        &mut ici,
                    )?;
                    raised.frames += r.raised;
                    raised.max_cutoff_hz = raised.max_cutoff_hz.max(r.max_cutoff_hz);
                }
                Some((bw, c, ends, None)) => {
                    ends::lowpass_run(bw, rate, c, ends, run, &mut out, &mut scratch)?
                }
                None => out.copy_from_slice(run),
            }
            dv.resize(len, [0.0; 3]);
            da.resize(len, [0.0; 3]);
            if len >= 4 {
                derivatives::central_differences_lanes(&out, h, &mut dv, &mut da);
            } else {
                // Too few samples for the stencils (a trial of one to three frames): at rest.
                dv.fill([0.0; 3]);
                da.fill([0.0; 3]);
            }
            for k in 0..len {
                let i = (start + k) * n + pt;
                pos[i] = out[k];
                vel[i] = dv[k];
                acc[i] = da[k];
            }
            for f in start..start + len {
                state[f * n + pt] = if measured[f] {
                    SampleState::Measured
                } else {
                    SampleState::Filled
                };
            }
        }
        // Points another program computed (angles, joint centres, …) are conditioned like
        // markers but not named in the warnings, which speak of markers.
        if !dropped.is_empty() && !mapping::is_computed_label(&label, prefixes) {
            short_runs.push(format!(
                "{label} ({} from frame {})",
                dropped.len(),
                dropped[0].frame
            ));
        }
        let valid_frames = (0..frames)
            .filter(|&f| state[f * n + pt] != SampleState::Missing)
            .count();
        markers.push(MarkerReport {
            label,
            valid_frames,
            filled: filled.into_iter().map(|g| gap(p.first_frame, g)).collect(),
            filled_from_neighbours: by_neighbours
                .into_iter()
                .map(|(g, from)| NeighbourFill {
                    gap: gap(p.first_frame, g),
                    from: from.map(|d| p.labels[d].clone()),
                })
                .collect(),
            gaps: left.into_iter().map(|g| gap(p.first_frame, g)).collect(),
            dropped,
            cutoff_hz: chosen.as_ref().map(|(_, c)| c.cutoff_hz),
            noise_mm: chosen.as_ref().map(|(_, c)| c.noise_m * 1e3),
            raised: (raised.frames > 0).then_some(raised),
        });
        cutoffs.push(match &chosen {
            Some((_, c)) => Some(c.cutoff_hz),
            None => filter.as_ref().map(|(_, used, _)| used.cutoff_hz),
        });
    }
    if let Some((asked, ceiling)) = ceiling_lowered {
        warnings.push(format!(
            "residual analysis's highest cut-off lowered from {asked} Hz to {ceiling:.1} Hz: {:.0} % of the Nyquist frequency at {rate} Hz is the most this rate can be filtered at",
            100.0 * CEILING_OF_NYQUIST
        ));
    }
    if !short_runs.is_empty() {
        warnings.push(format!(
            "valid runs shorter than {min_run} frames cannot be filtered and are left out, in {} marker(s): marker {}",
            short_runs.len(),
            short_runs.join(", marker ")
        ));
    }
    let empty: Vec<&String> = no_data
        .iter()
        .filter(|l| !mapping::is_computed_label(l, prefixes))
        .collect();
    match empty.len() {
        0 => {}
        1 => warnings.push(format!("marker {} has no valid frame", empty[0])),
        k => warnings.push(format!(
            "{k} markers have no valid frame: marker {}",
            empty
                .iter()
                .map(|s| s.as_str())
                .collect::<Vec<_>>()
                .join(", marker ")
        )),
    }
    let data_up = up_from_data(&p.labels, prefixes, frames, rate, |f, pt| {
        let i = f * n + pt;
        (state[i] != SampleState::Missing).then(|| pos[i])
    });
    let up_axis = decide_up(spec.up, p.y_screen.as_deref(), data_up);
    if let Some(w) = &up_axis.warning {
        warnings.push(w.clone());
    }
    let up_vec = Axis::parse(&up_axis.axis).map_or([0.0, 0.0, 1.0], Axis::vector);
    let raised = markers.iter().map(|m| m.raised).collect();
    let report = ConditioningReport {
        max_gap_frames: max_gap,
        filter: filter.map(|(_, u, _)| u),
        markers,
        no_data,
        up_axis,
        warnings,
    };
    let traj = Trajectories {
        labels: p.labels.clone(),
        descriptions: (0..p.labels.len())
            .map(|i| p.descriptions.get(i).cloned().unwrap_or_default())
            .collect(),
        rate,
        first_frame: p.first_frame,
        frames,
        pos,
        vel,
        acc,
        state,
        cutoff_hz: cutoffs,
        raised,
        left_out: Vec::new(),
        up: up_vec,
        gravity: up_vec.map(|u| -GRAVITY * u),
    };
    Ok((traj, report))
}
