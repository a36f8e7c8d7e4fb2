//! Measured ground reactions (`METHOD.md` §1.6, §2: A q̈ + b + g = Γ + Γ_ext): the trial's
//! force platforms, low-pass filtered like the markers, sampled at the point frames, each
//! contact assigned to the foot its centre of pressure lies under, and applied to the model
//! as generalised forces Γ_ext = Jᵀ w of the wrench on that foot.
//!
//! A plate's load is kept as the force and the moment about its surface centre (both
//! continuous, unlike the centre of pressure, which is undefined while the plate is
//! unloaded); the centre of pressure only decides which foot carries it.

use crate::c3d::C3d;
use crate::dynamics::Data;
use crate::model::Model;
use crate::signal::residual::Design;
use crate::signal::{FilterSpec, SignalError, Trajectories};
use nalgebra::Vector3;
use serde::Serialize;

type V3 = Vector3<f64>;

/// Vertical force (N) above which a plate counts as loaded.
pub const CONTACT_N: f64 = 20.0;
/// Farthest (m, horizontally) a centre of pressure may lie from a foot's markers to be
/// that foot's.
pub const FOOT_REACH_M: f64 = 0.15;
/// Largest plausible load, in body weights (landing from a jump reaches about 10): a
/// contact above it is a fault of the file (channels, scales) and is not applied.
pub const MAX_BODY_WEIGHTS: f64 = 20.0;
/// Speed (m/s) above which every seen marker of a foot must move for the foot to count as
/// in the air (in stance the heel or the toe is nearly still, even while the heel rises or
/// the foot rolls; in mid swing the foot moves at several m/s).
pub const AIRBORNE_M_S: f64 = 1.0;
/// How far (m, horizontally) a loaded foot's marker may lie outside its plate's outline and
/// the foot still count as wholly on the plate: a marker's radius and the skin under it.
/// Farther out, part of the foot stands beside the plate (a pitcher's heel off the
/// rubber's plate), whose load the plate does not measure.
pub const OUTLINE_MARGIN_M: f64 = 0.01;
/// A foot's marker within this height (m) of the foot's lowest marker counts as on the
/// ground for the outline's test: in flat stance the heel and toe markers sit within a
/// centimetre or two of each other's height; a heel raised in push-off is higher.
pub const GROUNDED_M: f64 = 0.03;

/// One plate's load at one frame, on one foot body.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Load {
    body: usize,
    /// The plate (index into the trial's platforms).
    plate: usize,
    force: V3,
    /// Moment about `centre` (N·m).
    moment: V3,
    centre: V3,
}

/// What was applied, for the summary.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GroundReport {
    /// Per platform used (1-based): the foot body and the frames (of the trial's points,
    /// 1-based as the file counts them) of each contact applied.
    pub contacts: Vec<Contact>,
}

/// One contact: a run of loaded frames of one platform under one foot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contact {
    /// The platform (1-based).
    pub platform: usize,
    /// The foot body it was applied to.
    pub body: String,
    /// First and last frame (the file's numbering).
    pub frames: [u32; 2],
    /// Largest force (N).
    pub peak_n: f64,
    /// The low-pass cut-off its load was filtered at (Hz): its foot's markers' median;
    /// `None` unfiltered.
    pub cutoff_hz: Option<f64>,
    /// When the foot landed on the plate (s from the trial's first frame, the output's time
    /// axis): where the recorded vertical force first reaches [`CONTACT_N`], between the
    /// analog samples either side. `None` where that landing is not the foot's strike as a
    /// plate can time it: the plate loaded from the trial's first frame, the other foot on
    /// the plate too, or the foot's grounded markers past the plate's outline (part of it
    /// landed beside the plate).
    pub strike_s: Option<f64>,
    /// When the foot left the plate: where the vertical force last falls below
    /// [`CONTACT_N`]; `None` on the same terms (the plate still loaded at the last frame).
    pub off_s: Option<f64>,
}

/// How far the point `x` lies outside a plate's convex outline (`corners` in order, either
/// way round), horizontally (normal to `up`): the largest distance past an edge's line,
/// outward; 0 or less inside.
fn past_outline(x: V3, corners: &[V3; 4], up: V3) -> f64 {
    let horizontal = |v: V3| v - up * v.dot(&up);
    let x = horizontal(x);
    let c = corners.map(horizontal);
    let centre = c.iter().fold(V3::zeros(), |s, v| s + v) / 4.0;
    let mut worst = f64::NEG_INFINITY;
    for i in 0..4 {
        let (a, b) = (c[i], c[(i + 1) % 4]);
        let edge = b - a;
        let len = edge.norm();
        if len < 1e-9 {
            continue;
        }
        let mut normal = up.cross(&edge) / len;
        if normal.dot(&(centre - a)) > 0.0 {
            normal = -normal;
        }
        worst = worst.max((x - a).dot(&normal));
    }
    worst
}

/// The time (s) the vertical force `fz` (at `rate` Hz from sample 0) crosses `level` between
/// samples `a` and `b` (either order: a rise when fz(a) < level ≤ fz(b), a fall the other
/// way), interpolated linearly at the crossing nearest `a`; `None` if it does not cross there
/// or a sample is not finite.
fn crossing(fz: &dyn Fn(usize) -> f64, a: usize, b: usize, level: f64, rate: f64) -> Option<f64> {
    let below = |s: usize| fz(s) < level;
    if a == b || !(fz(a).is_finite() && fz(b).is_finite()) || below(a) == below(b) {
        return None;
    }
    let step = |s: usize| if b > a { s + 1 } else { s - 1 };
    let mut s = a;
    while s != b {
        let n = step(s);
        let (x, y) = (fz(s), fz(n));
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        if (x < level) != (y < level) {
            let w = (level - x) / (y - x);
            return Some((s as f64 + w * (n as f64 - s as f64)) / rate);
        }
        s = n;
    }
    None
}

/// The ground reaction on one foot at one frame, as applied: the loads of every plate under
/// it, summed into one force, its centre of pressure on the floor and the free moment about
/// the vertical there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FootLoad {
    /// Force (N, lab axes); zero where nothing is applied.
    pub force: [f64; 3],
    /// Centre of pressure (m, lab): the point of the plates' surface plane (their mean
    /// height) about which the loads' moment is along the vertical; `None` where the
    /// vertical force is under [`CONTACT_N`] (the point is then ill defined).
    pub cop: Option<[f64; 3]>,
    /// The moment about the vertical through the centre of pressure (N·m).
    pub free_moment: f64,
}

/// The ground reactions applied, per output frame and foot, with the plates' outlines: what
/// `grf.mot` and the page's view show.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundTrace {
    /// The foot bodies loads go to (the model's `calcaneus_l`, `calcaneus_r` where their
    /// markers are tracked), the order of each frame's loads.
    pub feet: Vec<usize>,
    /// `loads[frame][foot]`. Empty where no load is applied in the whole trial.
    pub loads: Vec<Vec<FootLoad>>,
    /// Every platform's surface corners (m, lab), in the file's order.
    pub outlines: Vec<[[f64; 3]; 4]>,
}

impl GroundTrace {
    /// The names of [`GroundTrace::feet`], in its order.
    pub fn foot_names(&self, model: &Model) -> Vec<String> {
        self.feet
            .iter()
            .map(|&b| model.body_name[b].clone())
            .collect()
    }
}

/// The trial's ground reactions at its point frames.
#[derive(Debug, Clone, Default)]
pub struct GroundReactions {
    /// `loads[frame]`: the loads of that frame (empty when none is applied).
    loads: Vec<Vec<Load>>,
    /// Each foot body's path (DOFs from the root), for Jᵀ w.
    paths: Vec<(usize, Vec<usize>)>,
    /// Each foot body with the trajectory points of its tracked markers.
    feet: Vec<(usize, Vec<usize>)>,
    /// Per frame: how many plates carry a load (applied or not); empty when some plate
    /// could not be read (then no frame can be known to have every load accounted for).
    plates_loaded: Vec<u8>,
    /// Per plate: its surface corners (m), in order round the outline.
    outlines: Vec<[V3; 4]>,
    /// Contacts applied.
    pub report: GroundReport,
}

impl GroundReactions {
    /// From the trial's force platforms, for the model's feet (the `calcaneus_l` /
    /// `calcaneus_r` bodies), each seen by the tracked markers `feet` (model marker,
    /// trajectory point) on its side's foot bodies. `filter` is the markers': a load is
    /// low-passed at the cut-off of the foot it is applied to, the median of its tracked
    /// markers' (the same for kinetics and kinematics, so that neither carries frequencies
    /// the other lacks: Bisseling & Hof 2006, Kristianslund et al. 2012). Warnings name what
    /// could not be used.
    pub fn from_trial(
        trial: &C3d,
        traj: &Trajectories,
        model: &Model,
        tracked: &[(usize, usize, usize)],
        filter: Option<&FilterSpec>,
    ) -> (GroundReactions, Vec<String>) {
        let mut out = GroundReactions::default();
        let mut warnings = Vec::new();
        if trial.force_platforms.is_empty() || traj.frames == 0 {
            return (out, warnings);
        }
        out.loads = vec![Vec::new(); traj.frames];
        let weight = model.body_mass.iter().sum::<f64>() * V3::from(traj.gravity).norm();
        // Each side's foot: the body loads go to, and the markers that say where it is.
        let up = V3::from(traj.up);
        let n_pts = traj.count();
        let mut feet: Vec<(usize, Vec<usize>)> = Vec::new();
        for side in ["l", "r"] {
            let Some(foot) = model.body(&format!("calcaneus_{side}")) else {
                continue;
            };
            let talus = format!("talus_{side}");
            // The talus, the heel and anything below it (the toes).
            let on_foot = |b: usize| {
                let mut x = Some(b);
                while let Some(c) = x {
                    if c == foot || model.body_name[c] == talus {
                        return true;
                    }
                    x = model.body_parent[c];
                }
                false
            };
            let points: Vec<usize> = tracked
                .iter()
                .filter(|&&(m, _, _)| on_foot(model.marker_body[m]))
                .map(|&(_, p, _)| p)
                .collect();
            if !points.is_empty() {
                feet.push((foot, points));
                out.paths.push((foot, model.path_dofs(foot)));
            }
        }
        if feet.is_empty() {
            warnings
                .push("force platforms not applied: the model has no tracked foot markers".into());
            out.loads.clear();
            return (out, warnings);
        }
        // Each foot's cut-off: the median of its markers' (residual analysis gives each its
        // own), else the filter's.
        let foot_cutoff: Vec<Option<f64>> = feet
            .iter()
            .map(|(_, points)| {
                let spec = filter?;
                let mut c: Vec<f64> = points.iter().filter_map(|&p| traj.cutoff_hz[p]).collect();
                c.sort_by(f64::total_cmp);
                let median = match c.len() {
                    0 => spec.cutoff_hz,
                    n if n % 2 == 1 => c[n / 2],
                    n => 0.5 * (c[n / 2 - 1] + c[n / 2]),
                };
                Some(median)
            })
            .collect();
        // The horizontal distance from a point to a foot at a frame: to the nearest of the
        // segments between its measured markers (or the marker, if only one is seen).
        let horizontal = |v: V3| v - up * v.dot(&up);
        let foot_distance = |f: usize, points: &[usize], cop: V3| -> Option<f64> {
            let seen: Vec<V3> = points
                .iter()
                .filter(|&&p| traj.is_valid(f, p))
                .map(|&p| horizontal(V3::from(traj.pos[f * n_pts + p])))
                .collect();
            let c = horizontal(cop);
            let mut best: Option<f64> = None;
            for (i, a) in seen.iter().enumerate() {
                let mut d = (c - a).norm();
                for b in &seen[i + 1..] {
                    let ab = b - a;
                    let s = ((c - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
                    d = d.min((c - (a + ab * s)).norm());
                }
                best = Some(best.map_or(d, |x: f64| x.min(d)));
            }
            best
        };
        let spf = trial.analog.samples_per_frame.max(1);
        out.plates_loaded = vec![0; traj.frames];
        out.outlines = trial
            .force_platforms
            .iter()
            .map(|p| std::array::from_fn(|i| V3::from(p.corners[i])))
            .collect();
        let mut all_read = true;
        for k in 0..trial.force_platforms.len() {
            let data = match trial.force_platform_data(k) {
                Ok(d) => d,
                Err(e) => {
                    warnings.push(format!("force platform {}: not applied ({e})", k + 1));
                    all_read = false;
                    continue;
                }
            };
            warnings.extend(data.warnings.iter().cloned());
            let c = &trial.force_platforms[k].corners;
            let centre = (0..4).fold(V3::zeros(), |s, i| s + V3::from(c[i])) / 4.0;
            // Force and moment channels as recorded (non-finite samples zeroed), then filtered
            // at the analog rate (the six together, each as alone) at each foot's cut-off.
            let raw: Vec<[f64; 6]> = (0..data.force.len())
                .map(|s| {
                    std::array::from_fn(|a| {
                        let v = if a < 3 {
                            data.force[s][a]
                        } else {
                            data.moment[s][a - 3]
                        };
                        if v.is_finite() {
                            v
                        } else {
                            0.0
                        }
                    })
                })
                .collect();
            let mut by_foot: Vec<Option<Vec<[f64; 6]>>> = vec![None; feet.len()];
            for i in 0..feet.len() {
                let (Some(spec), Some(cutoff_hz)) = (filter, foot_cutoff[i]) else {
                    continue;
                };
                // The other foot's, when its cut-off is the same.
                if let Some(j) = (0..i).find(|&j| foot_cutoff[j] == Some(cutoff_hz)) {
                    by_foot[i] = by_foot[j].clone();
                    continue;
                }
                // The markers' filter design (order, Winter's correction) at the analog rate.
                let design = Design {
                    order: (spec.order / 2).max(1),
                    winter_correction: spec.winter_correction,
                    rate: data.rate,
                    continue_ends: false,
                };
                let mut filtered = vec![[0.0; 6]; raw.len()];
                let done = design.filter(cutoff_hz).and_then(|bw| {
                    let bw = bw.ok_or_else(|| {
                        SignalError::Parameter(format!(
                            "its design cut-off reaches the Nyquist frequency at {} Hz",
                            data.rate
                        ))
                    })?;
                    bw.filtfilt_lanes(&raw, &mut filtered, &mut Vec::new())
                });
                match done {
                    Ok(()) => by_foot[i] = Some(filtered),
                    Err(e) => warnings.push(format!(
                        "force platform {}: not filtered at {cutoff_hz:.1} Hz ({e}); applied as recorded",
                        k + 1
                    )),
                }
            }
            // Per frame: loaded, and under which foot (by its unfiltered centre of pressure).
            let at = |f: usize| (f * spf).min(data.force.len().saturating_sub(1));
            let mut side: Vec<Option<usize>> = vec![None; traj.frames];
            // Frames where some foot's markers are seen (where the side could be judged).
            let mut judged = vec![false; traj.frames];
            let mut loaded = vec![false; traj.frames];
            for f in 0..traj.frames.min(data.force.len().div_ceil(spf)) {
                let s = at(f);
                let fz = V3::from(data.force[s]).dot(&up);
                // Unloaded, or not a number.
                if fz.is_nan() || fz < CONTACT_N {
                    continue;
                }
                loaded[f] = true;
                out.plates_loaded[f] = out.plates_loaded[f].saturating_add(1);
                let cop = V3::from(data.cop[s]);
                if !cop.iter().all(|v| v.is_finite()) {
                    continue;
                }
                let d: Vec<Option<f64>> = feet
                    .iter()
                    .map(|(_, pts)| foot_distance(f, pts, cop))
                    .collect();
                let best = (0..feet.len())
                    .filter_map(|i| d[i].map(|x| (x, i)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                judged[f] = best.is_some();
                if let Some((x, i)) = best {
                    // Both feet near the centre of pressure: both may stand on the plate.
                    let other = (0..feet.len())
                        .filter(|&j| j != i)
                        .filter_map(|j| d[j])
                        .fold(f64::INFINITY, f64::min);
                    if x <= FOOT_REACH_M && other > x + 0.05 {
                        side[f] = Some(i);
                    }
                }
            }
            // Contacts: runs of loaded frames, each given to the foot most of its frames
            // name (four fifths at least), else left out. Frames where no foot's markers
            // are seen (a gap the conditioning could not fill) do not vote: the run goes to
            // the foot four fifths of the others name, if they are half the run or 0.1 s.
            let min_votes = (0.1 * traj.rate).ceil() as usize;
            let mut f = 0;
            while f < traj.frames {
                if !loaded[f] {
                    f += 1;
                    continue;
                }
                let start = f;
                while f < traj.frames && loaded[f] {
                    f += 1;
                }
                let run = start..f;
                let mut votes = vec![0usize; feet.len()];
                for g in run.clone() {
                    if let Some(i) = side[g] {
                        votes[i] += 1;
                    }
                }
                let (i, v) = votes
                    .iter()
                    .enumerate()
                    .max_by_key(|x| *x.1)
                    .map_or((0, 0), |(i, v)| (i, *v));
                let first = traj.first_frame + start as u32;
                let last = traj.first_frame + (f - 1) as u32;
                let seen = run.clone().filter(|&g| judged[g]).count();
                if v * 5 < seen * 4 || (seen * 2 < run.len() && v < min_votes) || v == 0 {
                    warnings.push(format!(
                        "force platform {}: the load of frames {first}–{last} is under no single foot's markers: not applied (it stays in the root's residual)",
                        k + 1
                    ));
                    continue;
                }
                let body = feet[i].0;
                let peak = run
                    .clone()
                    .map(|g| V3::from(data.force[at(g)]).norm())
                    .fold(0.0, f64::max);
                let channels = by_foot[i].as_ref().unwrap_or(&raw);
                let wrench = |s: usize| {
                    (
                        V3::new(channels[s][0], channels[s][1], channels[s][2]),
                        V3::new(channels[s][3], channels[s][4], channels[s][5]),
                    )
                };
                let finite = run.clone().all(|g| {
                    let (f, m) = wrench(at(g));
                    f.iter().chain(m.iter()).all(|v| v.is_finite())
                });
                if !finite || peak > MAX_BODY_WEIGHTS * weight {
                    warnings.push(format!(
                        "force platform {}: loads up to {peak:.0} N in frames {first}–{last}, over {MAX_BODY_WEIGHTS} times the body's weight ({weight:.0} N): taken as a fault of the file and not applied",
                        k + 1
                    ));
                    continue;
                }
                if seen < run.len() {
                    warnings.push(format!(
                        "force platform {}: in {} of frames {first}–{last} no foot's markers are seen; the load goes to {} by the {seen} frames where they are (four fifths of them name it)",
                        k + 1,
                        run.len() - seen,
                        model.body_name[body],
                    ));
                }
                for g in run {
                    let s = at(g);
                    let (force, moment) = wrench(s);
                    out.loads[g].push(Load {
                        body,
                        plate: k,
                        force,
                        moment,
                        centre,
                    });
                }
                // The landing and the lift-off, from the recorded (unfiltered) vertical force
                // at the analog rate: within the frame before the run's first and after its
                // last. The outline and the other foot are looked at below.
                let fz = |s: usize| {
                    data.force
                        .get(s)
                        .map_or(f64::NAN, |v| V3::from(*v).dot(&up))
                };
                let strike_s = (start > 0)
                    .then(|| crossing(&fz, at(start - 1), at(start), CONTACT_N, data.rate))
                    .flatten();
                let off_s = (f < traj.frames && at(f) > at(f - 1))
                    .then(|| crossing(&fz, at(f), at(f - 1), CONTACT_N, data.rate))
                    .flatten();
                out.report.contacts.push(Contact {
                    platform: k + 1,
                    body: model.body_name[body].clone(),
                    frames: [first, last],
                    peak_n: peak,
                    cutoff_hz: by_foot[i].as_ref().and(foot_cutoff[i]),
                    strike_s,
                    off_s,
                });
            }
        }
        if out.report.contacts.is_empty() {
            // Nothing applied: `apply` then returns at once at every step.
            out.loads.clear();
        }
        if !all_read {
            out.plates_loaded.clear();
        }
        out.feet = feet;
        // A landing or a lift-off times the foot's strike or foot off only where that foot
        // alone is on the plate and lies within its outline there (the frame of the event and
        // the next or the one before).
        for c in 0..out.report.contacts.len() {
            let contact = &out.report.contacts[c];
            let (plate, body) = (contact.platform - 1, model.body(&contact.body));
            let [a, b] = contact.frames.map(|x| (x - traj.first_frame) as usize);
            let clean = |frames: [usize; 2]| {
                frames.iter().all(|&g| {
                    out.beyond_outlines(traj, g, body) <= OUTLINE_MARGIN_M
                        && !out.other_foot_over(traj, g, body, plate)
                })
            };
            let strike = clean([a, (a + 1).min(b)]);
            let off = clean([b.saturating_sub(1).max(a), b]);
            let contact = &mut out.report.contacts[c];
            if !strike {
                contact.strike_s = None;
            }
            if !off {
                contact.off_s = None;
            }
        }
        // Where a loaded foot reaches past the outlines of the plates it is on (a foot across
        // two plates side by side is within their union), per contact.
        for c in &out.report.contacts {
            let body = model.body(&c.body);
            let frames = (c.frames[0] - traj.first_frame) as usize
                ..=(c.frames[1] - traj.first_frame) as usize;
            let (over, farthest) = frames
                .map(|f| out.beyond_outlines(traj, f, body))
                .filter(|&d| d > OUTLINE_MARGIN_M)
                .fold((0usize, 0.0f64), |(n, m), d| (n + 1, m.max(d)));
            if over > 0 {
                warnings.push(format!(
                    "force platform {}: {} reaches past its outline in {over} of frames {}–{} (up to {:.0} mm): part of that foot's support is beside the plate and not measured, so those frames do not count as single support on the plates (the residual's, the mass weighed)",
                    c.platform,
                    c.body,
                    c.frames[0],
                    c.frames[1],
                    farthest * 1000.0
                ));
            }
        }
        (out, warnings)
    }

    /// How far (m, horizontally) the loaded feet at frame `f` reach past the plates they are
    /// on: over each loaded foot's markers on the ground (within [`GROUNDED_M`] of its
    /// lowest: a heel raised in push-off, or a forefoot still in the air at heel strike,
    /// stands on nothing beside the plate), the largest distance from the nearest of its
    /// plates' outlines; 0 when every one lies within one of them. `only`: that foot body's
    /// alone.
    fn beyond_outlines(&self, traj: &Trajectories, f: usize, only: Option<usize>) -> f64 {
        let up = V3::from(traj.up);
        let n_pts = traj.count();
        let Some(loads) = self.loads.get(f) else {
            return 0.0;
        };
        let mut worst = 0.0f64;
        for (body, points) in self
            .feet
            .iter()
            .filter(|(b, _)| only.is_none_or(|o| o == *b))
        {
            let plates: Vec<&[V3; 4]> = loads
                .iter()
                .filter(|l| l.body == *body)
                .filter_map(|l| self.outlines.get(l.plate))
                .collect();
            if plates.is_empty() {
                continue;
            }
            let seen: Vec<V3> = points
                .iter()
                .filter(|&&p| traj.is_valid(f, p))
                .map(|&p| V3::from(traj.pos[f * n_pts + p]))
                .collect();
            let lowest = seen
                .iter()
                .map(|v| v.dot(&up))
                .fold(f64::INFINITY, f64::min);
            for v in seen.iter().filter(|v| v.dot(&up) <= lowest + GROUNDED_M) {
                let nearest = plates
                    .iter()
                    .map(|c| past_outline(*v, c, up))
                    .fold(f64::INFINITY, f64::min);
                worst = worst.max(nearest);
            }
        }
        worst
    }

    /// What was applied, frame by frame from `first` (the output's first frame) for `frames`
    /// frames, per foot: [`GroundTrace`]. `up` is the lab's vertical.
    pub fn trace(&self, first: usize, frames: usize, up: [f64; 3]) -> GroundTrace {
        let up = V3::from(up);
        let outlines = self
            .outlines
            .iter()
            .map(|c| c.map(|v| [v.x, v.y, v.z]))
            .collect();
        let feet: Vec<usize> = self.feet.iter().map(|(b, _)| *b).collect();
        if self.loads.is_empty() {
            return GroundTrace {
                feet,
                loads: Vec::new(),
                outlines,
            };
        }
        let loads = (first..first + frames)
            .map(|f| {
                let at = self.loads.get(f).map_or(&[][..], |l| &l[..]);
                feet.iter()
                    .map(|&body| {
                        let on: Vec<&Load> = at.iter().filter(|l| l.body == body).collect();
                        let force = on.iter().fold(V3::zeros(), |s, l| s + l.force);
                        // The moment about the lab's origin, and the plates' surface height.
                        let moment = on
                            .iter()
                            .fold(V3::zeros(), |s, l| s + l.moment + l.centre.cross(&l.force));
                        let height = on.iter().map(|l| l.centre.dot(&up)).sum::<f64>()
                            / on.len().max(1) as f64;
                        let fz = force.dot(&up);
                        // The point p of the plane up·p = height where moment = p × F + T up.
                        let cop =
                            (fz >= CONTACT_N).then(|| (up.cross(&moment) + force * height) / fz);
                        let free_moment = cop.map_or(0.0, |p| (moment - p.cross(&force)).dot(&up));
                        FootLoad {
                            force: [force.x, force.y, force.z],
                            cop: cop.map(|p| [p.x, p.y, p.z]),
                            free_moment,
                        }
                    })
                    .collect()
            })
            .collect();
        GroundTrace {
            feet,
            loads,
            outlines,
        }
    }

    /// Whether a foot other than `body` has a seen marker over plate `plate`'s outline (within
    /// [`OUTLINE_MARGIN_M`], horizontally) at frame `f`: it may stand on that plate too.
    fn other_foot_over(
        &self,
        traj: &Trajectories,
        f: usize,
        body: Option<usize>,
        plate: usize,
    ) -> bool {
        let Some(corners) = self.outlines.get(plate) else {
            return false;
        };
        let up = V3::from(traj.up);
        let n_pts = traj.count();
        self.feet
            .iter()
            .filter(|(b, _)| Some(*b) != body)
            .any(|(_, points)| {
                points.iter().any(|&p| {
                    traj.is_valid(f, p)
                        && past_outline(V3::from(traj.pos[f * n_pts + p]), corners, up)
                            <= OUTLINE_MARGIN_M
                })
            })
    }

    /// Frames of single support on the platforms, with the vertical ground reaction there
    /// (N, filtered as applied): every loaded plate's load is applied, all to one foot,
    /// which is seen and lies within the plates' outlines ([`OUTLINE_MARGIN_M`]), and the other foot is
    /// in the air (each of its seen markers faster than [`AIRBORNE_M_S`]), so the plates
    /// measure the whole body's support.
    pub fn single_support(&self, traj: &Trajectories) -> Vec<(usize, f64)> {
        let mut out = Vec::new();
        if self.loads.is_empty() || self.plates_loaded.len() != self.loads.len() {
            return out;
        }
        let up = V3::from(traj.up);
        let n_pts = traj.count();
        for (f, loads) in self.loads.iter().enumerate() {
            let Some(first) = loads.first() else {
                continue;
            };
            // The loaded foot seen (else where it stands is not known).
            let seen = self
                .feet
                .iter()
                .any(|(b, points)| *b == first.body && points.iter().any(|&p| traj.is_valid(f, p)));
            if !seen
                || loads.iter().any(|l| l.body != first.body)
                || self.plates_loaded[f] as usize != loads.len()
                || self.beyond_outlines(traj, f, None) > OUTLINE_MARGIN_M
            {
                continue;
            }
            let mut others = self
                .feet
                .iter()
                .filter(|(b, _)| *b != first.body)
                .peekable();
            if others.peek().is_none() {
                continue;
            }
            let airborne = others.all(|(_, points)| {
                let seen: Vec<f64> = points
                    .iter()
                    .filter(|&&p| traj.is_valid(f, p))
                    .map(|&p| V3::from(traj.vel[f * n_pts + p]).norm())
                    .collect();
                !seen.is_empty() && seen.iter().all(|&v| v > AIRBORNE_M_S)
            });
            if airborne {
                out.push((f, loads.iter().map(|l| l.force.dot(&up)).sum()));
            }
        }
        out
    }

    /// Subtract the generalised forces of the loads at time `t` (s from the first frame;
    /// linear between frames, an unloaded frame counting as zero) from `data.bias`, so that the control law's A q̈ + b + g − Γ_ext = Γ. Needs the
    /// state's kinematics (the motion subspace `cdof`). Allocates nothing.
    pub fn apply(&self, data: &mut Data, rate: f64, t: f64) {
        if self.loads.is_empty() {
            return;
        }
        let x = (t * rate).max(0.0);
        let f0 = (x.floor() as usize).min(self.loads.len() - 1);
        let f1 = (f0 + 1).min(self.loads.len() - 1);
        let w1 = if f1 == f0 { 0.0 } else { x - f0 as f64 };
        for (frame, w) in [(f0, 1.0 - w1), (f1, w1)] {
            if w == 0.0 {
                continue;
            }
            for load in &self.loads[frame] {
                let Some((_, path)) = self.paths.iter().find(|(b, _)| *b == load.body) else {
                    continue;
                };
                // The wrench about the spatial reference point.
                let force = load.force * w;
                let moment = (load.moment + (load.centre - data.origin).cross(&load.force)) * w;
                for &d in path {
                    let (ang, lin) = data.cdof[d];
                    data.bias[d] -= force.dot(&lin) + moment.dot(&ang);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::{kinematics, marker_jacobians, velocities};
    use crate::model::default::{generic, Subject, Variant};

    /// A posed default model and the bias it starts with.
    fn posed() -> (Model, Data) {
        let m = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
        let mut d = Data::new(&m);
        d.qpos[2] = 1.0;
        d.qpos[3] = 1.0;
        for (k, q) in d.qpos.iter_mut().enumerate().skip(7) {
            *q += 0.05 * ((k as f64) * 1.3).sin();
        }
        kinematics(&m, &mut d);
        velocities(&m, &mut d);
        marker_jacobians(&m, &mut d);
        (m, d)
    }

    fn applied(m: &Model, d: &Data, loads: Vec<Load>) -> Vec<f64> {
        let foot = m.body("calcaneus_l").unwrap();
        let g = GroundReactions {
            loads: vec![loads],
            paths: vec![(foot, m.path_dofs(foot))],
            report: GroundReport::default(),
            ..GroundReactions::default()
        };
        let mut e = d.clone();
        e.bias.fill(0.0);
        g.apply(&mut e, 100.0, 0.0);
        e.bias.iter().map(|b| -b).collect()
    }

    /// A landing's and a lift-off's times between the analog samples: where the force
    /// crosses the level nearest the sample searched from, linearly; none without a
    /// crossing or through a sample that is not a number.
    #[test]
    fn the_force_s_crossing_is_interpolated_between_samples() {
        let fz = [0.0, 5.0, 15.0, 35.0, 300.0, 20.0, 30.0, 10.0, 0.0];
        let at = |s: usize| fz.get(s).copied().unwrap_or(f64::NAN);
        // Rising from sample 0: between 15 and 35 N, a quarter of the way.
        let t = crossing(&at, 0, 4, 20.0, 1000.0).unwrap();
        assert!((t - 2.25e-3).abs() < 1e-12, "{t}");
        // Falling, searched back from sample 8: the last fall, 30 → 10 N, halfway.
        let t = crossing(&at, 8, 4, 20.0, 1000.0).unwrap();
        assert!((t - 6.5e-3).abs() < 1e-12, "{t}");
        assert_eq!(
            crossing(&at, 4, 6, 20.0, 1000.0),
            None,
            "loaded at both ends"
        );
        assert_eq!(crossing(&at, 0, 0, 20.0, 1000.0), None);
        assert_eq!(crossing(&at, 0, 12, 20.0, 1000.0), None, "past the samples");
        let holed = [0.0, f64::NAN, 40.0];
        let at = |s: usize| holed[s];
        assert_eq!(crossing(&at, 0, 2, 20.0, 1000.0), None);
    }

    /// A foot across two plates side by side (its heel on one, its toe on the other) is
    /// within their union; on one plate alone its toe reaches 0.2 m past it; a heel raised
    /// 5 cm (push-off) beside the plate is not on the ground and does not count.
    #[test]
    fn a_foot_across_two_plates_is_within_their_union() {
        let mut traj = Trajectories {
            labels: vec!["HEE".into(), "TOE".into()],
            descriptions: vec![String::new(); 2],
            rate: 100.0,
            first_frame: 1,
            frames: 1,
            pos: vec![[0.4, 0.25, 0.02], [0.7, 0.25, 0.02]],
            vel: vec![[0.0; 3]; 2],
            acc: vec![[0.0; 3]; 2],
            state: vec![crate::signal::SampleState::Measured; 2],
            cutoff_hz: vec![None; 2],
            raised: vec![None; 2],
            left_out: Vec::new(),
            up: [0.0, 0.0, 1.0],
            gravity: [0.0, 0.0, -9.81],
        };
        let plate = |x0: f64| {
            [
                V3::new(x0 + 0.5, 0.5, 0.0),
                V3::new(x0, 0.5, 0.0),
                V3::new(x0, 0.0, 0.0),
                V3::new(x0 + 0.5, 0.0, 0.0),
            ]
        };
        let load = |plate| Load {
            body: 3,
            plate,
            force: V3::new(0.0, 0.0, 500.0),
            moment: V3::zeros(),
            centre: V3::zeros(),
        };
        let mut g = GroundReactions {
            loads: vec![vec![load(0), load(1)]],
            feet: vec![(3, vec![0, 1])],
            outlines: vec![plate(0.0), plate(0.5)],
            ..GroundReactions::default()
        };
        assert_eq!(g.beyond_outlines(&traj, 0, None), 0.0);
        assert_eq!(g.beyond_outlines(&traj, 0, Some(4)), 0.0);
        // The second plate's load gone: the toe is 0.2 m past the first's edge.
        g.loads[0].pop();
        assert!((g.beyond_outlines(&traj, 0, None) - 0.2).abs() < 1e-12);
        // The foot on the second plate alone, its heel beside it: 0.1 m past; raised 5 cm,
        // that heel is not on the ground.
        g.loads[0] = vec![load(1)];
        assert!((g.beyond_outlines(&traj, 0, Some(3)) - 0.1).abs() < 1e-12);
        traj.pos[0][2] = 0.07;
        assert_eq!(g.beyond_outlines(&traj, 0, Some(3)), 0.0);
    }

    /// A force at a point of the foot gives Jᵀ F (J: the point's Jacobian, here a marker's);
    /// a moment gives what the couple of two forces with that moment gives.
    #[test]
    fn a_load_on_the_foot_gives_the_transposed_jacobian_times_the_wrench() {
        let (m, d) = posed();
        let foot = m.body("calcaneus_l").unwrap();
        let heel = m.marker("LHEE").unwrap();
        let toe = m.marker("LTOE").unwrap();
        assert_eq!(m.marker_body[heel], foot);
        let force = V3::new(30.0, -20.0, 700.0);
        let at = |p: V3, f: V3, mo: V3| Load {
            body: foot,
            plate: 0,
            force: f,
            moment: mo,
            centre: p,
        };
        let tau = applied(&m, &d, vec![at(d.marker_pos[heel], force, V3::zeros())]);
        let nv = m.nv;
        for (k, t) in tau.iter().enumerate() {
            let jt: f64 = (0..3)
                .map(|a| d.marker_jac[3 * nv * heel + a * nv + k] * force[a])
                .sum();
            assert!((t - jt).abs() < 1e-9, "dof {k}: {t} against {jt}");
        }
        // The same force given about another centre, with the moment it has there.
        let elsewhere = V3::new(0.3, 0.2, 0.0);
        let moved = at(
            elsewhere,
            force,
            (d.marker_pos[heel] - elsewhere).cross(&force),
        );
        let tau2 = applied(&m, &d, vec![moved]);
        for k in 0..nv {
            assert!((tau[k] - tau2[k]).abs() < 1e-9);
        }
        // A couple: F at the toe and −F at the heel against the pure moment.
        let couple = applied(
            &m,
            &d,
            vec![
                at(d.marker_pos[toe], force, V3::zeros()),
                at(d.marker_pos[heel], -force, V3::zeros()),
            ],
        );
        let pure = applied(
            &m,
            &d,
            vec![at(
                V3::zeros(),
                V3::zeros(),
                (d.marker_pos[toe] - d.marker_pos[heel]).cross(&force),
            )],
        );
        for k in 0..nv {
            assert!((couple[k] - pure[k]).abs() < 1e-9);
        }
        // Only the foot's path carries it.
        let path = m.path_dofs(foot);
        for (k, t) in tau.iter().enumerate() {
            if !path.contains(&k) {
                assert_eq!(*t, 0.0);
            }
        }
    }

    /// Between frames the load is interpolated linearly.
    #[test]
    fn loads_are_interpolated_between_frames() {
        let (m, d) = posed();
        let foot = m.body("calcaneus_l").unwrap();
        let load = |fz: f64| Load {
            body: foot,
            plate: 0,
            force: V3::new(0.0, 0.0, fz),
            moment: V3::zeros(),
            centre: V3::zeros(),
        };
        let g = GroundReactions {
            loads: vec![vec![load(100.0)], vec![load(300.0)], vec![]],
            paths: vec![(foot, m.path_dofs(foot))],
            report: GroundReport::default(),
            ..GroundReactions::default()
        };
        let root_z = |t: f64| {
            let mut e = d.clone();
            e.bias.fill(0.0);
            g.apply(&mut e, 10.0, t);
            -e.bias[2]
        };
        assert!((root_z(0.0) - 100.0).abs() < 1e-9);
        assert!((root_z(0.025) - 150.0).abs() < 1e-9);
        assert!((root_z(0.15) - 150.0).abs() < 1e-9);
        assert!(root_z(0.2).abs() < 1e-12);
    }
}
