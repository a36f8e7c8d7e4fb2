//! Label swaps and mislabelled samples, found by the distances between markers on one rigid
//! segment (`METHOD.md` §1): those distances stay nearly constant, so a label that moves to
//! another marker shows as a jump in them.
//!
//! Per pair of markers on a segment, the pair's distance over the trial is cut into
//! segments where it jumps by more than [`JUMP_M`] between consecutive valid frames (plus
//! [`DRIFT_M_PER_S`] × the time across a gap). The longest run anchors the pair; walking
//! outwards from it, a run is consistent when it starts within the tolerance of the last
//! consistent distance, displaced otherwise (a swap's frames jump away and back again). A
//! marker is suspect at a frame when at least one of its pairs is displaced and no more of
//! them are consistent (a marker on a two-marker segment cannot be told from its partner:
//! both are suspect). Suspects at one frame are then tried in pairs: when exchanging two
//! suspects' samples puts every pair of both within the tolerance of its consistent
//! distance (interpolated across the displaced frames), the labels were swapped and are
//! exchanged back. Suspects left over are dropped (invalid; gap filling bridges short runs).
//!
//! Soft tissue moves markers on one segment against each other smoothly (up to 80 mm over
//! a pitch in `pitch_obp`, 15 mm between consecutive frames at a 60 Hz heel strike), so a
//! slow change is kept and only a jump counts.

use super::gaps;
use crate::c3d::Points;

/// Change of a pair's distance between consecutive valid frames above which it jumps (m).
pub const JUMP_M: f64 = 0.03;
/// Allowed drift of a pair's distance across a gap or a displaced run (m/s).
pub const DRIFT_M_PER_S: f64 = 0.25;

/// Two labels found exchanged over a run of frames, and exchanged back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Swap {
    /// The two points (file indices).
    pub a: usize,
    /// See `a`.
    pub b: usize,
    /// 0-based first frame and number of frames.
    pub start: usize,
    /// See `start`.
    pub len: usize,
}

/// What the check changed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RigidReport {
    /// Swaps exchanged back, in order of their first frame.
    pub swaps: Vec<Swap>,
    /// Per point (file index), runs of frames (0-based start, length) dropped as
    /// inconsistent with the segment's other markers.
    pub dropped: Vec<(usize, Vec<(usize, usize)>)>,
}

impl RigidReport {
    /// Warnings naming the labels and frames (`first_frame`: the file's first frame number).
    pub fn warnings(&self, labels: &[String], first_frame: u32) -> Vec<String> {
        let frame = |s: usize| first_frame as usize + s;
        let mut out = Vec::new();
        if !self.swaps.is_empty() {
            let list: Vec<String> = self
                .swaps
                .iter()
                .map(|s| {
                    format!(
                        "{}↔{} frames {}–{}",
                        labels[s.a],
                        labels[s.b],
                        frame(s.start),
                        frame(s.start + s.len - 1)
                    )
                })
                .collect();
            out.push(format!(
                "label swaps found by the distances within segments and exchanged back: {}",
                list.join(", ")
            ));
        }
        if !self.dropped.is_empty() {
            let list: Vec<String> = self
                .dropped
                .iter()
                .map(|(p, runs)| {
                    let n: usize = runs.iter().map(|r| r.1).sum();
                    format!(
                        "{} {n} frame(s) from frame {}",
                        labels[*p],
                        frame(runs[0].0)
                    )
                })
                .collect();
            out.push(format!(
                "samples whose distances to the other markers of their segment jump (mislabelled?) are left out: {}",
                list.join(", ")
            ));
        }
        out
    }
}

/// One pair of markers on a segment: its distance per frame (NaN where either is invalid),
/// whether that frame is consistent, and the nearest consistent frames around each frame.
struct Pair {
    i: usize,
    j: usize,
    ok: Vec<bool>,
    dist: Vec<f64>,
    prev_ok: Vec<u32>,
    next_ok: Vec<u32>,
}

const NONE: u32 = u32::MAX;

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Check the pairs within each of `groups` (point indices of the markers on one rigid
/// segment) and repair `points` in place: swapped labels exchanged back, samples left
/// inconsistent made invalid (residual −1). `to_m` converts the file's units to metres.
pub fn repair_by_segment_distances(
    points: &Points,
    to_m: f64,
    groups: &[Vec<usize>],
) -> Option<(Points, RigidReport)> {
    let (repaired, report) = repair(points, to_m, groups)?;
    (report != RigidReport::default()).then_some((repaired, report))
}

/// [`repair_by_segment_distances`]; `None` before copying the points when no pair has a
/// displaced frame.
fn repair(points: &Points, to_m: f64, groups: &[Vec<usize>]) -> Option<(Points, RigidReport)> {
    let n = points.count();
    let frames = points.frames;
    let rate = if points.rate.is_finite() && points.rate > 0.0 {
        points.rate
    } else {
        return None;
    };
    let pos = |p: &Points, f: usize, i: usize| -> Option<[f64; 3]> {
        let k = f * n + i;
        gaps::is_valid(p.xyz[k], p.residual[k]).then(|| p.xyz[k].map(|v| f64::from(v) * to_m))
    };
    let tol = |frames_apart: usize| JUMP_M + DRIFT_M_PER_S * frames_apart as f64 / rate;
    let mut pairs = Vec::new();
    for g in groups {
        for (x, &i) in g.iter().enumerate() {
            for &j in &g[x + 1..] {
                if i == j || i >= n || j >= n {
                    continue;
                }
                let dist: Vec<f64> = (0..frames)
                    .map(|f| match (pos(points, f, i), pos(points, f, j)) {
                        (Some(a), Some(b)) => distance(a, b),
                        _ => f64::NAN,
                    })
                    .collect();
                let ok = consistent_runs(&dist, &tol);
                if ok.iter().zip(&dist).all(|(&o, d)| o || d.is_nan()) {
                    continue; // nothing displaced: this pair cannot change anything
                }
                let mut prev_ok = vec![NONE; frames];
                let mut next_ok = vec![NONE; frames];
                let mut last = NONE;
                for f in 0..frames {
                    if ok[f] {
                        last = f as u32;
                    }
                    prev_ok[f] = last;
                }
                last = NONE;
                for f in (0..frames).rev() {
                    if ok[f] {
                        last = f as u32;
                    }
                    next_ok[f] = last;
                }
                pairs.push(Pair {
                    i,
                    j,
                    ok,
                    dist,
                    prev_ok,
                    next_ok,
                });
            }
        }
    }
    let mut report = RigidReport::default();
    if pairs.is_empty() {
        return None;
    }
    let mut owned = points.clone();
    let points = &mut owned;
    // Per point, the pairs it belongs to.
    let mut of_point: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, p) in pairs.iter().enumerate() {
        of_point[p.i].push(k);
        of_point[p.j].push(k);
    }
    // Every pair of every point in a group, with a displaced frame or not, for the tests
    // below: the reference distance of a pair with no displaced frame is its distance.
    let mut partners: Vec<Vec<usize>> = vec![Vec::new(); n];
    for g in groups {
        for &i in g {
            for &j in g {
                if i != j && i < n && j < n && !partners[i].contains(&j) {
                    partners[i].push(j);
                }
            }
        }
    }
    let pair_of = |i: usize, j: usize| {
        of_point[i]
            .iter()
            .copied()
            .find(|&k| (pairs[k].i == i && pairs[k].j == j) || (pairs[k].i == j && pairs[k].j == i))
    };
    let mut swapped_at: Vec<(usize, usize, usize)> = Vec::new();
    let mut dropped_at: Vec<(usize, usize)> = Vec::new();
    let mut suspects = Vec::new();
    for f in 0..frames {
        suspects.clear();
        for (i, ks) in of_point.iter().enumerate() {
            if ks.is_empty() || pos(points, f, i).is_none() {
                continue;
            }
            let (mut bad, mut good) = (0, 0);
            for &k in ks {
                let p = &pairs[k];
                if p.dist[f].is_nan() {
                    continue;
                }
                if p.ok[f] {
                    good += 1;
                } else {
                    bad += 1;
                }
            }
            // Pairs with nothing displaced count as consistent.
            for &j in &partners[i] {
                if pair_of(i, j).is_none() && pos(points, f, j).is_some() {
                    good += 1;
                }
            }
            if bad > 0 && bad >= good {
                suspects.push(i);
            }
        }
        if suspects.is_empty() {
            continue;
        }
        // The deviation of point i's pairs from their consistent distances, with i's sample
        // at `x`, and `other` (exchanged with i) left out; None when no pair can be judged.
        let judge =
            |points: &Points, i: usize, x: [f64; 3], other: usize| -> Option<(usize, usize, f64)> {
                let (mut bad, mut good, mut dev) = (0, 0, 0.0);
                for &j in &partners[i] {
                    if j == other {
                        continue;
                    }
                    let Some(xj) = pos(points, f, j) else {
                        continue;
                    };
                    let r = match pair_of(i, j) {
                        Some(k) => pairs[k].reference(f, &tol),
                        // Never displaced: its distance as it stands at f is consistent.
                        None => pos(points, f, i).map(|xi| (distance(xi, xj), tol(0))),
                    };
                    let Some((rd, t)) = r else {
                        continue;
                    };
                    let e = (distance(x, xj) - rd).abs();
                    dev += e;
                    if e <= t {
                        good += 1;
                    } else {
                        bad += 1;
                    }
                }
                (bad + good > 0).then_some((bad, good, dev))
            };
        // Where point i is expected at f from the (repaired) frames before: extrapolated
        // linearly from the last two valid samples within 0.1 s, or the last one.
        let lookback = ((0.1 * rate).ceil() as usize).max(2);
        let predict = |points: &Points, f: usize, i: usize| -> Option<[f64; 3]> {
            let earlier = |to: usize| {
                (to.saturating_sub(lookback)..to)
                    .rev()
                    .find_map(|g| pos(points, g, i).map(|x| (g, x)))
            };
            let (g1, x1) = earlier(f)?;
            match earlier(g1) {
                Some((g2, x2)) => {
                    let s = (f - g1) as f64 / (g1 - g2) as f64;
                    Some(std::array::from_fn(|k| x1[k] + s * (x1[k] - x2[k])))
                }
                None => Some(x1),
            }
        };
        let miss = |p: Option<[f64; 3]>, x: [f64; 3]| p.map_or(0.0, |p| distance(p, x));
        // Exchanges that make both points consistent, best first.
        loop {
            // Only points still inconsistent as they stand (an exchange repairs its partners'
            // pairs too) are tried.
            suspects.retain(|&i| {
                pos(points, f, i).is_some_and(|x| {
                    judge(points, i, x, usize::MAX)
                        .is_some_and(|(bad, good, _)| bad > 0 && bad >= good)
                })
            });
            let mut best: Option<(f64, usize, usize)> = None;
            for (x, &a) in suspects.iter().enumerate() {
                for &b in &suspects[x + 1..] {
                    let (Some(xa), Some(xb)) = (pos(points, f, a), pos(points, f, b)) else {
                        continue;
                    };
                    let (Some((ba, _, da)), Some((bb, _, db))) =
                        (judge(points, a, xb, b), judge(points, b, xa, a))
                    else {
                        continue;
                    };
                    if ba != 0 || bb != 0 {
                        continue;
                    }
                    // Two two-marker segments (a thigh and its knee, left and right) are
                    // also consistent with the other pair's labels exchanged: the swapped
                    // pair is the one whose exchange keeps both trajectories continuous.
                    let (pa, pb) = (predict(points, f, a), predict(points, f, b));
                    let keep = miss(pa, xa) + miss(pb, xb);
                    let exchanged = miss(pa, xb) + miss(pb, xa);
                    if exchanged > keep {
                        continue;
                    }
                    let score = da + db + exchanged;
                    if best.is_none_or(|(d, _, _)| score < d) {
                        best = Some((score, a, b));
                    }
                }
            }
            let Some((_, a, b)) = best else { break };
            points.xyz.swap(f * n + a, f * n + b);
            points.residual.swap(f * n + a, f * n + b);
            if points.cameras.len() == points.xyz.len() {
                points.cameras.swap(f * n + a, f * n + b);
            }
            swapped_at.push((a, b, f));
            suspects.retain(|&s| s != a && s != b);
        }
        // Suspects still inconsistent with most of their partners are dropped: the one
        // farthest from where its trajectory leads first, when it is clearly off it (then the
        // others are judged without it: on a two-marker segment its partner is kept), else
        // all of them (at the start of a trial nothing tells them apart).
        loop {
            let mut inconsistent = Vec::new();
            for &i in &suspects {
                let Some(x) = pos(points, f, i) else { continue };
                if let Some((bad, good, _)) = judge(points, i, x, usize::MAX) {
                    if bad > 0 && bad >= good {
                        let off = miss(predict(points, f, i), x);
                        inconsistent.push((off, i));
                    }
                }
            }
            let Some(&(off, worst)) = inconsistent.iter().max_by(|a, b| a.0.total_cmp(&b.0)) else {
                break;
            };
            if off > JUMP_M {
                points.residual[f * n + worst] = -1.0;
                dropped_at.push((worst, f));
                continue;
            }
            for (_, i) in inconsistent {
                points.residual[f * n + i] = -1.0;
                dropped_at.push((i, f));
            }
            break;
        }
    }
    // Runs of swaps (same two points, consecutive frames), and of dropped frames per point.
    swapped_at.sort_unstable_by_key(|&(a, b, f)| (a, b, f));
    for &(a, b, f) in &swapped_at {
        match report.swaps.last_mut() {
            Some(s) if s.a == a && s.b == b && s.start + s.len == f => s.len += 1,
            _ => report.swaps.push(Swap {
                a,
                b,
                start: f,
                len: 1,
            }),
        }
    }
    report.swaps.sort_unstable_by_key(|s| (s.start, s.a));
    dropped_at.sort_unstable();
    for &(i, f) in &dropped_at {
        match report.dropped.last_mut() {
            Some((p, runs)) if *p == i => match runs.last_mut() {
                Some(r) if r.0 + r.1 == f => r.1 += 1,
                _ => runs.push((f, 1)),
            },
            _ => report.dropped.push((i, vec![(f, 1)])),
        }
    }
    Some((owned, report))
}

impl Pair {
    /// The pair's consistent distance at frame `f` and its tolerance: interpolated between
    /// the nearest consistent frames around `f` (or the one on one side), the tolerance
    /// growing with the frames to it. None when the pair has no consistent frame.
    fn reference(&self, f: usize, tol: &dyn Fn(usize) -> f64) -> Option<(f64, f64)> {
        let (lo, hi) = (self.prev_ok[f], self.next_ok[f]);
        match (lo != NONE, hi != NONE) {
            (true, true) if lo == hi => Some((self.dist[lo as usize], tol(0))),
            (true, true) => {
                let (lo, hi) = (lo as usize, hi as usize);
                let s = (f - lo) as f64 / (hi - lo) as f64;
                let d = self.dist[lo] + s * (self.dist[hi] - self.dist[lo]);
                Some((d, tol((f - lo).min(hi - f))))
            }
            (true, false) => Some((self.dist[lo as usize], tol(f - lo as usize))),
            (false, true) => Some((self.dist[hi as usize], tol(hi as usize - f))),
            (false, false) => None,
        }
    }
}

/// Per frame, whether the distance `d` (NaN: not valid) is consistent: runs cut where it
/// jumps by more than `tol(frames apart − 1)`; the longest run is consistent, and walking
/// outwards from it, a run is consistent when it starts within `tol(frames since)` of the
/// last consistent distance.
fn consistent_runs(d: &[f64], tol: &dyn Fn(usize) -> f64) -> Vec<bool> {
    let mut runs: Vec<(usize, usize)> = Vec::new(); // first and last valid frame
    let mut last: Option<usize> = None;
    for (f, &x) in d.iter().enumerate() {
        if x.is_nan() {
            continue;
        }
        match last {
            Some(l) if (x - d[l]).abs() <= tol(f - l - 1) => runs.last_mut().unwrap().1 = f,
            _ => runs.push((f, f)),
        }
        last = Some(f);
    }
    let mut ok = vec![false; d.len()];
    if runs.is_empty() {
        return ok;
    }
    let count = |r: &(usize, usize)| d[r.0..=r.1].iter().filter(|x| !x.is_nan()).count();
    let anchor = (0..runs.len())
        .max_by_key(|&k| (count(&runs[k]), usize::MAX - k))
        .unwrap_or(0);
    let mark = |ok: &mut Vec<bool>, r: (usize, usize)| {
        for f in r.0..=r.1 {
            ok[f] = !d[f].is_nan();
        }
    };
    mark(&mut ok, runs[anchor]);
    let mut v = runs[anchor].1;
    for &r in &runs[anchor + 1..] {
        if (d[r.0] - d[v]).abs() <= tol(r.0 - v) {
            mark(&mut ok, r);
            v = r.1;
        }
    }
    let mut v = runs[anchor].0;
    for &r in runs[..anchor].iter().rev() {
        if (d[r.1] - d[v]).abs() <= tol(v - r.1) {
            mark(&mut ok, r);
            v = r.0;
        }
    }
    ok
}

/// The rotation R minimising Σ |R s_k − b_k|² (orthogonal Procrustes, by the SVD of
/// Σ b_k s_kᵀ).
pub fn procrustes(
    s: &[nalgebra::Vector3<f64>],
    b: &[nalgebra::Vector3<f64>],
) -> nalgebra::Matrix3<f64> {
    procrustes_of(&cross_covariance(s, b)).unwrap_or_else(nalgebra::Matrix3::identity)
}

/// The rotation R maximising tr(Rᵀ h) for a cross-covariance h = Σ b sᵀ (of centred
/// points): [`procrustes`]'s, by the SVD; `None` where the SVD fails.
pub fn procrustes_of(h: &nalgebra::Matrix3<f64>) -> Option<nalgebra::Matrix3<f64>> {
    use nalgebra::{Matrix3, Vector3};
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = (u * vt).determinant().signum();
    Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
}

/// Σ b_k s_kᵀ, whose rotation [`procrustes`] and [`rotation_toward`] find.
pub fn cross_covariance(
    s: &[nalgebra::Vector3<f64>],
    b: &[nalgebra::Vector3<f64>],
) -> nalgebra::Matrix3<f64> {
    s.iter()
        .zip(b)
        .fold(nalgebra::Matrix3::zeros(), |h, (s, b)| {
            h + b * s.transpose()
        })
}

/// The rotation R maximising tr(Rᵀ h) (the [`procrustes`] rotation of h = Σ b sᵀ), found
/// from `start` by the iteration of Müller, Bender, Chentanez and Macklin (2016, "A robust
/// method to extract the rotational part of deformations"): turn R by ω = Σ rᵢ × hᵢ /
/// |Σ rᵢ · hᵢ| (columns) until |ω| ≤ 10⁻⁹ rad. Each step ascends tr(Rᵀ h), whose only local
/// maximum on the rotations is the global one; from a start near it (the same fit a moment
/// earlier) it takes a step or two. `None` where [`ROTATION_STEPS`] do not settle it.
pub fn rotation_toward(
    h: &nalgebra::Matrix3<f64>,
    start: nalgebra::UnitQuaternion<f64>,
) -> Option<nalgebra::UnitQuaternion<f64>> {
    use nalgebra::{Unit, UnitQuaternion, Vector3};
    let mut q = start;
    for _ in 0..ROTATION_STEPS {
        let r = q.to_rotation_matrix().into_inner();
        let (mut cross, mut dot) = (Vector3::zeros(), 0.0);
        for c in 0..3 {
            cross += r.column(c).cross(&h.column(c));
            dot += r.column(c).dot(&h.column(c));
        }
        let omega = cross / (dot.abs() + 1e-300);
        let w = omega.norm();
        if !w.is_finite() {
            return None;
        }
        if w <= 1e-9 {
            return Some(q);
        }
        q = UnitQuaternion::from_axis_angle(&Unit::new_unchecked(omega / w), w) * q;
        q.renormalize();
    }
    None
}

/// Steps of [`rotation_toward`] at most.
const ROTATION_STEPS: usize = 50;

/// A marker's departure from where its cluster's other markers put it, at and above which it
/// is off its cluster (m), however rigid the cluster ([`drop_samples_off_their_cluster`]).
pub const OFF_CLUSTER_M: f64 = 0.02;
/// ... and at and above this many times the cluster's typical departure (the median over its
/// markers and frames), so that a skin-mounted set that deforms by a centimetre or two
/// keeps its samples.
pub const OFF_CLUSTER_TYPICAL: f64 = 5.0;

/// Clusters of more markers than this are not checked: technical clusters have three to six,
/// and the peeling's cost grows with the cube of the count (a file labelling a hundred
/// points `RTH1`…`RTH99` would take hours).
pub const MAX_CLUSTER: usize = 12;

/// The cluster's typical departure is the median over at most this many frames.
const TYPICAL_FRAMES: usize = 200;

/// Samples dropped by [`drop_samples_off_their_cluster`], per point.
#[derive(Debug, Clone, PartialEq)]
pub struct OffCluster {
    /// The point (file index).
    pub point: usize,
    /// Runs of frames dropped (0-based start, length).
    pub runs: Vec<(usize, usize)>,
    /// Its largest departure over them (m).
    pub max_m: f64,
    /// The departure at and above which its cluster's markers were dropped (m).
    pub threshold_m: f64,
}

/// Warnings naming what [`drop_samples_off_their_cluster`] dropped (`first_frame`: the
/// file's first frame number).
pub fn off_cluster_warnings(
    off: &[OffCluster],
    labels: &[String],
    first_frame: u32,
) -> Vec<String> {
    if off.is_empty() {
        return Vec::new();
    }
    let frame = |s: usize| first_frame as usize + s;
    let list: Vec<String> = off
        .iter()
        .map(|o| {
            let runs: Vec<String> = o
                .runs
                .iter()
                .map(|&(s, l)| match l {
                    1 => format!("{}", frame(s)),
                    _ => format!("{}–{}", frame(s), frame(s + l - 1)),
                })
                .collect();
            format!(
                "{} frame(s) {} (up to {:.0} mm off, threshold {:.0} mm)",
                labels[o.point],
                runs.join(", "),
                o.max_m * 1000.0,
                o.threshold_m * 1000.0
            )
        })
        .collect();
    vec![format!(
        "samples far from where their cluster's other markers put them (the others keeping their shape: a ghost, a mislabel or a knocked marker) are left out: {}",
        list.join("; ")
    )]
}

type V3 = nalgebra::Vector3<f64>;

/// How far `x` (a marker's sample) is from where the `mates` (their samples `at` and their
/// places `shape_*` in the cluster's reference shape) put it, the marker's place being
/// `own`: by the mates' rigid fit ([`procrustes`]) where three or more of them span a plane,
/// else on the circle two of them leave it (its distance along their line and from it), or
/// with one mate, how far its distance to it is from the shape's (a lower bound).
fn departure(own: V3, x: V3, mates: &[(V3, V3)]) -> Option<f64> {
    match mates {
        [] => return None,
        [(s, w)] => return Some(((x - w).norm() - (own - s).norm()).abs()),
        _ => {}
    }
    // The two mates farthest apart, and the line through them.
    let (mut a, mut b, mut far) = (0, 1, -1.0);
    for i in 0..mates.len() {
        for j in i + 1..mates.len() {
            let d = (mates[i].0 - mates[j].0).norm_squared();
            if d > far {
                (a, b, far) = (i, j, d);
            }
        }
    }
    let line = |p: V3, q: V3, y: V3| -> Option<(f64, f64)> {
        let u = (q - p).try_normalize(1e-9)?;
        let along = (y - p).dot(&u);
        Some((along, ((y - p) - along * u).norm()))
    };
    // A rigid fit where another mate lies 5 mm or more off that line (they span a plane).
    let (p, q) = (mates[a].0, mates[b].0);
    let spans = mates
        .iter()
        .any(|m| line(p, q, m.0).is_some_and(|(_, off)| off >= 0.005));
    if spans {
        let k = mates.len() as f64;
        let cs = mates.iter().map(|m| m.0).sum::<V3>() / k;
        let cw = mates.iter().map(|m| m.1).sum::<V3>() / k;
        let mut h = nalgebra::Matrix3::zeros();
        for m in mates {
            h += (m.1 - cw) * (m.0 - cs).transpose();
        }
        let r = procrustes_of(&h)?;
        return Some((r * (own - cs) + cw - x).norm());
    }
    let (sa, sr) = line(p, q, own)?;
    let (wa, wr) = line(mates[a].1, mates[b].1, x)?;
    Some((wa - sa).hypot(wr - sr))
}

/// Samples of markers on rigid clusters (`clusters`: point indices of each, three or more)
/// that are far from where the cluster's other markers put them while those keep their
/// shape, made invalid (residual −1); `to_m` converts the file's units to metres.
///
/// [`repair_by_segment_distances`] finds jumps; a ghost or a mislabel that drifts away from
/// its cluster over a few frames and back (eb015's PV3, 100 mm over 0.2 s) never jumps. Per
/// cluster: the reference distances are each pair's median over the trial, the reference
/// shape the frame whose distances are closest to them. Per frame the markers are peeled:
/// the one whose removal leaves the others' distances closest to the reference is off when
/// its departure from them ([`departure`]) is at and above the threshold and more than
/// twice the others' own deviation; then the next, while three or more remain. The
/// threshold is [`OFF_CLUSTER_M`] or [`OFF_CLUSTER_TYPICAL`] times the cluster's median
/// departure (from a first pass at [`OFF_CLUSTER_M`]), the larger; each run dropped then
/// widens while the marker stays at half the threshold or more (judged by its distance where
/// only one other marker is seen), so that an excursion goes whole. `None` when nothing is
/// dropped.
pub fn drop_samples_off_their_cluster(
    points: &Points,
    to_m: f64,
    clusters: &[Vec<usize>],
) -> Option<(Points, Vec<OffCluster>)> {
    let n = points.count();
    let frames = points.frames;
    let pos = |f: usize, i: usize| -> Option<V3> {
        let k = f * n + i;
        gaps::is_valid(points.xyz[k], points.residual[k])
            .then(|| V3::from(points.xyz[k].map(|v| f64::from(v) * to_m)))
    };
    let mut dropped: Vec<OffCluster> = Vec::new();
    for c in clusters {
        let m = c.len();
        if !(3..=MAX_CLUSTER).contains(&m) || c.iter().any(|&i| i >= n) {
            continue;
        }
        let x: Vec<Option<V3>> = (0..frames)
            .flat_map(|f| c.iter().map(move |&i| (f, i)))
            .map(|(f, i)| pos(f, i))
            .collect();
        let at = |f: usize, k: usize| x[f * m + k];
        // Each pair's median distance.
        let mut reference = vec![f64::NAN; m * m];
        let mut d = Vec::with_capacity(frames);
        for a in 0..m {
            for b in a + 1..m {
                d.clear();
                d.extend((0..frames).filter_map(|f| Some((at(f, a)? - at(f, b)?).norm())));
                if d.len() < FLOOR_MIN_FRAMES {
                    continue;
                }
                d.sort_by(f64::total_cmp);
                reference[a * m + b] = d[d.len() / 2];
                reference[b * m + a] = d[d.len() / 2];
            }
        }
        let deviation = |f: usize, a: usize, b: usize| -> Option<f64> {
            let r = reference[a * m + b];
            (r.is_finite()).then_some(((at(f, a)? - at(f, b)?).norm() - r).abs())
        };
        // The reference shape: the frame, all seen, whose distances are closest to the medians.
        let Some(f0) = (0..frames)
            .filter(|&f| (0..m).all(|k| at(f, k).is_some()))
            .filter_map(|f| {
                let mut sum = 0.0;
                for a in 0..m {
                    for b in a + 1..m {
                        sum += deviation(f, a, b)?;
                    }
                }
                Some((sum, f))
            })
            .min_by(|p, q| p.0.total_cmp(&q.0))
            .map(|p| p.1)
        else {
            continue;
        };
        let shape: Vec<V3> = (0..m).map(|k| at(f0, k).unwrap_or_default()).collect();
        // One frame's peeling at `threshold`: the markers found off (with their departures)
        // and the others' departures from each other.
        let mut mates: Vec<(V3, V3)> = Vec::with_capacity(m);
        let mut peel =
            |f: usize, threshold: f64, off: &mut Vec<(usize, f64)>, kept: &mut Vec<f64>| {
                off.clear();
                kept.clear();
                let mut live: Vec<usize> = (0..m).filter(|&k| at(f, k).is_some()).collect();
                let mut mates_of = |k: usize, live: &[usize]| -> Option<f64> {
                    mates.clear();
                    mates.extend(
                        live.iter()
                            .filter(|&&j| j != k)
                            .filter_map(|&j| Some((shape[j], at(f, j)?))),
                    );
                    departure(shape[k], at(f, k)?, &mates)
                };
                while live.len() >= 3 {
                    // The removal leaving the others closest to their reference distances.
                    let mut best: Option<(f64, usize)> = None;
                    for &k in &live {
                        let mut worst = 0.0f64;
                        for (p, &a) in live.iter().enumerate() {
                            for &b in &live[p + 1..] {
                                if a != k && b != k {
                                    worst = worst.max(deviation(f, a, b).unwrap_or(0.0));
                                }
                            }
                        }
                        if best.is_none_or(|(w, _)| worst < w) {
                            best = Some((worst, k));
                        }
                    }
                    let Some((others, k)) = best else { break };
                    match mates_of(k, &live) {
                        Some(dep) if dep >= threshold && others * 2.0 < dep => {
                            off.push((k, dep));
                            live.retain(|&j| j != k);
                        }
                        _ => break,
                    }
                }
                for &k in &live {
                    if let Some(dep) = mates_of(k, &live) {
                        kept.push(dep);
                    }
                }
            };
        let (mut off, mut kept) = (Vec::new(), Vec::new());
        // The typical departure, a median: from at most TYPICAL_FRAMES frames, evenly spaced.
        let every = frames.div_ceil(TYPICAL_FRAMES).max(1);
        let mut typical = Vec::with_capacity(TYPICAL_FRAMES * m);
        for f in (0..frames).step_by(every) {
            peel(f, OFF_CLUSTER_M, &mut off, &mut kept);
            typical.extend_from_slice(&kept);
        }
        if typical.is_empty() {
            continue;
        }
        typical.sort_by(f64::total_cmp);
        let threshold = OFF_CLUSTER_M.max(OFF_CLUSTER_TYPICAL * typical[typical.len() / 2]);
        // Per frame and marker: dropped, and the departure from the others kept.
        let mut is_off = vec![false; frames * m];
        let mut max_off = vec![0.0f64; m];
        for f in 0..frames {
            peel(f, threshold, &mut off, &mut kept);
            for &(k, dep) in &off {
                is_off[f * m + k] = true;
                max_off[k] = max_off[k].max(dep);
            }
        }
        if !is_off.iter().any(|&o| o) {
            continue;
        }
        // Widen each run while the marker stays at half the threshold or more from the others
        // (those not off at that frame).
        let mut departure_at = |f: usize, k: usize, is_off: &[bool]| -> Option<f64> {
            mates.clear();
            mates.extend(
                (0..m)
                    .filter(|&j| j != k && !is_off[f * m + j])
                    .filter_map(|j| Some((shape[j], at(f, j)?))),
            );
            departure(shape[k], at(f, k)?, &mates)
        };
        for k in 0..m {
            let core: Vec<usize> = (0..frames).filter(|&f| is_off[f * m + k]).collect();
            for &f in &core {
                for step in [-1isize, 1] {
                    let mut g = f as isize + step;
                    while g >= 0 && (g as usize) < frames && !is_off[g as usize * m + k] {
                        match departure_at(g as usize, k, &is_off) {
                            Some(dep) if dep >= threshold / 2.0 => {
                                is_off[g as usize * m + k] = true;
                                max_off[k] = max_off[k].max(dep);
                            }
                            _ => break,
                        }
                        g += step;
                    }
                }
            }
        }
        for (k, &i) in c.iter().enumerate() {
            let off_k: Vec<bool> = (0..frames).map(|f| is_off[f * m + k]).collect();
            let runs = gaps::valid_runs(&off_k);
            if !runs.is_empty() {
                dropped.push(OffCluster {
                    point: i,
                    runs,
                    max_m: max_off[k],
                    threshold_m: threshold,
                });
            }
        }
    }
    if dropped.is_empty() {
        return None;
    }
    let mut out = points.clone();
    for o in &dropped {
        for &(s, l) in &o.runs {
            for f in s..s + l {
                out.residual[f * n + o.point] = -1.0;
            }
        }
    }
    dropped.sort_by_key(|o| (o.runs[0].0, o.point));
    Some((out, dropped))
}

/// How closely any rigid segment can carry one set of markers ([`rigid_floor`]).
#[derive(Debug, Clone, PartialEq)]
pub struct RigidFloor {
    /// The frames fitted: where all of them were valid, at most [`FLOOR_FRAMES`] evenly
    /// spaced.
    pub fitted: Vec<usize>,
    /// RMS distance of the markers from the best rigid fit over those frames (m): no rigid
    /// body that carries all of them, in whatever pose per frame, fits them closer on
    /// average (to the fit's convergence), so at least one of them has at least this RMS
    /// error in any rigid-segment reconstruction.
    pub rms_m: f64,
    /// Per point, its RMS distance from that fit (m).
    pub point_rms_m: Vec<f64>,
    /// A bound on the worst error (m): the largest range of a pair's distance over every
    /// frame where all are valid, over four.
    /// At every frame a rigid body's two markers are off by at least the difference
    /// between the measured and the body's (constant) distance together, so some frame
    /// has one of them at least this far off.
    pub max_m: f64,
}

/// Fewest frames with every marker of a set valid for [`rigid_floor`] to judge it.
pub const FLOOR_MIN_FRAMES: usize = 10;
/// Most frames [`rigid_floor`] fits (evenly spaced), so that a long trial's analysis stays
/// a small part of its reconstruction.
pub const FLOOR_FRAMES: usize = 1000;
/// Rounds of generalised Procrustes analysis at most (it stops when the mean shape moves
/// less than 1 µm).
const GPA_ROUNDS: usize = 50;
/// The analysis converges first on at most this many frames, evenly spaced, then on all.
const GPA_SAMPLE: usize = 200;

/// The soft-tissue floor of a set of markers meant to sit on one rigid segment: their
/// least-squares rigid fit over `frames` of `traj`, by generalised Procrustes analysis
/// (Gower 1975: the mean shape and each frame's rotation alternately, the rotation by
/// [`procrustes`]), over the frames where all `points` are valid. Markers that move
/// against each other (skin over bone, a wobbling wand, a marker knocked, a segment the
/// model does not have) leave a residual that no rigid model, however scaled or posed,
/// removes. `None` for fewer than two points or [`FLOOR_MIN_FRAMES`] frames.
pub fn rigid_floor(
    traj: &super::Trajectories,
    points: &[usize],
    frames: std::ops::Range<usize>,
) -> Option<RigidFloor> {
    use nalgebra::{Rotation3, UnitQuaternion, Vector3};
    let n = points.len();
    if n < 2 {
        return None;
    }
    let np = traj.count();
    let used: Vec<usize> = frames
        .filter(|&f| points.iter().all(|&p| traj.is_valid(f, p)))
        .collect();
    if used.len() < FLOOR_MIN_FRAMES {
        return None;
    }
    // The worst-frame bound over every usable frame: each pair's distance range.
    let at = |f: usize, p: usize| Vector3::from(traj.pos[f * np + p]);
    let mut max_m = 0.0f64;
    for a in 0..n {
        for b in a + 1..n {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for &f in &used {
                let d = (at(f, points[a]) - at(f, points[b])).norm();
                lo = lo.min(d);
                hi = hi.max(d);
            }
            max_m = max_m.max((hi - lo) / 4.0);
        }
    }
    let step = used.len().div_ceil(FLOOR_FRAMES);
    let used: Vec<usize> = used.into_iter().step_by(step).collect();
    // Each fitted frame's markers about their centroid.
    let mut x: Vec<Vector3<f64>> = Vec::with_capacity(used.len() * n);
    for &f in &used {
        let c = points.iter().map(|&p| at(f, p)).sum::<Vector3<f64>>() / n as f64;
        x.extend(points.iter().map(|&p| at(f, p) - c));
    }
    let mut shape: Vec<Vector3<f64>> = x[..n].to_vec();
    // Each fitted frame's rotation (R_fᵀ x_f ≈ s): by orthogonal Procrustes the first time,
    // then refined by `rotation_toward` from where the round before left it (the shape
    // moves little from round to round: a step or two instead of an SVD), or by Procrustes
    // again where the steps do not settle.
    let frames_used = used.len();
    let mut rot: Vec<Option<UnitQuaternion<f64>>> = vec![None; frames_used];
    let fit = |k: usize, shape: &[Vector3<f64>], rot: &mut [Option<UnitQuaternion<f64>>]| {
        let xf = &x[k * n..(k + 1) * n];
        let svd = || {
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(procrustes(
                shape, xf,
            )))
        };
        let q = match rot[k] {
            None => svd(),
            Some(start) => rotation_toward(&cross_covariance(shape, xf), start).unwrap_or_else(svd),
        };
        rot[k] = Some(q);
        q.to_rotation_matrix().into_inner()
    };
    // One round over every `step`-th frame: each turned onto the shape, the shape their
    // mean; how far the shape moved.
    let mut round = |shape: &mut Vec<Vector3<f64>>, step: usize| {
        let mut mean = vec![Vector3::zeros(); n];
        let mut count = 0usize;
        for k in (0..frames_used).step_by(step) {
            let r = fit(k, shape, &mut rot);
            for (m, v) in mean.iter_mut().zip(&x[k * n..(k + 1) * n]) {
                *m += r.transpose() * v;
            }
            count += 1;
        }
        let mut moved = 0.0f64;
        for (s, m) in shape.iter_mut().zip(&mean) {
            let m = m / count as f64;
            moved = moved.max((m - *s).norm());
            *s = m;
        }
        moved
    };
    // Converged on at most GPA_SAMPLE frames evenly spaced, then on all of them (from
    // there, a round or two).
    for step in [frames_used.div_ceil(GPA_SAMPLE), 1] {
        for _ in 0..GPA_ROUNDS {
            if round(&mut shape, step) < 1e-6 {
                break;
            }
        }
    }
    // Residuals with the final shape, each frame's rotation fitted to it.
    let mut sq = vec![0.0; n];
    for k in 0..used.len() {
        let xf = &x[k * n..(k + 1) * n];
        let r = fit(k, &shape, &mut rot);
        for (j, (s, v)) in shape.iter().zip(xf).enumerate() {
            sq[j] += (r.transpose() * v - s).norm_squared();
        }
    }
    let point_rms_m: Vec<f64> = sq.iter().map(|s| (s / used.len() as f64).sqrt()).collect();
    let rms_m = (sq.iter().sum::<f64>() / (used.len() * n) as f64).sqrt();
    Some(RigidFloor {
        fitted: used,
        rms_m,
        point_rms_m,
        max_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rigid triangles (points 0–2 and 3–5, 0.1–0.2 m sides) walking along x at 1.5 m/s
    /// and turning, 0.5 m apart, 120 Hz, in mm; point 1's partners drift smoothly by `drift`
    /// mm (soft tissue) over frames 40–80.
    fn triangles(frames: usize, drift: f64) -> Points {
        let shape = [[0.0, 0.0, 0.0], [150.0, 0.0, 0.0], [40.0, 120.0, 0.0]];
        let mut xyz = Vec::new();
        for f in 0..frames {
            let t = f as f64 / 120.0;
            let a = t;
            for side in 0..2 {
                for (k, s) in shape.iter().enumerate() {
                    let mut s = *s;
                    if k == 1 && (40..80).contains(&f) {
                        s[0] += drift * (std::f64::consts::PI * (f - 40) as f64 / 40.0).sin();
                    }
                    let (c, si) = (a.cos(), a.sin());
                    let x = 1500.0 * t + c * s[0] - si * s[1];
                    let y = 500.0 * side as f64 + si * s[0] + c * s[1];
                    xyz.push([x as f32, y as f32, (900.0 + s[2]) as f32]);
                }
            }
        }
        let labels = ["A1", "A2", "A3", "B1", "B2", "B3"]
            .map(String::from)
            .to_vec();
        let residual = vec![1.0; xyz.len()];
        Points::from_samples(labels, "mm", 120.0, frames, xyz, residual)
    }

    fn groups() -> Vec<Vec<usize>> {
        vec![vec![0, 1, 2], vec![3, 4, 5]]
    }

    #[test]
    fn a_clean_trial_and_a_smooth_soft_tissue_drift_are_left_alone() {
        for drift in [0.0, 60.0] {
            let p = triangles(200, drift);
            assert!(
                repair_by_segment_distances(&p, 1e-3, &groups()).is_none(),
                "drift {drift} mm"
            );
        }
    }

    #[test]
    fn a_swap_between_segments_is_exchanged_back_even_from_the_first_frame() {
        let clean = triangles(200, 0.0);
        for (from, len) in [(100, 10), (0, 6)] {
            let mut p = clean.clone();
            for f in from..from + len {
                p.xyz.swap(f * 6 + 1, f * 6 + 4);
            }
            let (p, r) = repair_by_segment_distances(&p, 1e-3, &groups()).unwrap();
            assert_eq!(
                r.swaps,
                vec![Swap {
                    a: 1,
                    b: 4,
                    start: from,
                    len
                }],
                "{r:?}"
            );
            assert!(r.dropped.is_empty(), "{r:?}");
            assert_eq!(p.xyz, clean.xyz);
        }
    }

    #[test]
    fn a_label_on_a_stray_point_is_left_out_and_the_others_kept() {
        let clean = triangles(200, 0.0);
        let mut p = clean.clone();
        for f in 120..127 {
            p.xyz[f * 6 + 2][2] += 200.0;
        }
        // And a gap in the pair's partner: judged across it.
        for f in 60..70 {
            p.residual[f * 6] = -1.0;
        }
        let (p, r) = repair_by_segment_distances(&p, 1e-3, &groups()).unwrap();
        assert!(r.swaps.is_empty(), "{r:?}");
        assert_eq!(r.dropped, vec![(2, vec![(120, 7)])]);
        for f in 0..200 {
            for i in 0..6 {
                let k = f * 6 + i;
                let stray = i == 2 && (120..127).contains(&f);
                let gap = i == 0 && (60..70).contains(&f);
                assert_eq!(p.residual[k] < 0.0, stray || gap, "frame {f} point {i}");
            }
        }
        let labels = p.labels.clone();
        let w = r.warnings(&labels, 1);
        assert!(w[0].contains("A3 7 frame(s) from frame 121"), "{w:?}");
    }
}

#[cfg(test)]
mod floor_tests {
    use super::super::{SampleState, Trajectories};
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    /// `frames` frames of `shape(f)` (per marker, body frame), turned fast and far per frame
    /// and moved, plus `noise` (m) of a deterministic pseudo-random kind.
    fn moving(
        frames: usize,
        shape: impl Fn(usize) -> Vec<Vector3<f64>>,
        noise: f64,
    ) -> Trajectories {
        let n = shape(0).len();
        let mut pos = Vec::with_capacity(frames * n);
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for f in 0..frames {
            let t = f as f64 * 0.37;
            let q = UnitQuaternion::from_euler_angles(2.0 * t, 1.3 * t.sin(), 0.7 * t);
            let o = Vector3::new(t.cos(), 0.5 * t, 1.0);
            for s in shape(f) {
                let p = q * s + o + Vector3::new(rnd(), rnd(), rnd()) * noise;
                pos.push([p.x, p.y, p.z]);
            }
        }
        Trajectories {
            labels: (0..n).map(|i| format!("M{i}")).collect(),
            descriptions: vec![String::new(); n],
            rate: 100.0,
            first_frame: 1,
            frames,
            vel: vec![[0.0; 3]; pos.len()],
            acc: vec![[0.0; 3]; pos.len()],
            state: vec![SampleState::Measured; pos.len()],
            pos,
            cutoff_hz: vec![None; n],
            raised: vec![None; n],
            left_out: Vec::new(),
            up: [0.0, 0.0, 1.0],
            gravity: [0.0, 0.0, -9.81],
        }
    }

    fn cluster() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(0.0, 0.12, 0.02),
            Vector3::new(-0.05, -0.03, 0.09),
            Vector3::new(0.02, -0.08, -0.04),
        ]
    }

    /// The refinement from a start nearby, and from one turned far away (150°), gives the
    /// SVD's rotation; a pair (rank-one h) is turned onto its line.
    #[test]
    fn the_rotations_refinement_meets_procrustes() {
        use nalgebra::{Unit, UnitQuaternion, Vector3};
        let s: Vec<Vector3<f64>> = vec![
            Vector3::new(0.1, 0.0, 0.02),
            Vector3::new(-0.05, 0.08, 0.0),
            Vector3::new(-0.05, -0.08, 0.01),
            Vector3::new(0.0, 0.01, -0.03),
        ];
        let truth = UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)),
            2.1,
        );
        // Measured: turned, with a few millimetres of disagreement.
        let b: Vec<Vector3<f64>> = s
            .iter()
            .enumerate()
            .map(|(k, v)| truth * v + Vector3::new(0.003, -0.002, 0.001) * (k as f64 - 1.5))
            .collect();
        let h = cross_covariance(&s, &b);
        let svd = procrustes(&s, &b);
        for start in [
            truth * UnitQuaternion::from_euler_angles(0.05, -0.03, 0.02),
            truth * UnitQuaternion::from_euler_angles(2.6, 0.0, 0.0),
        ] {
            let q = rotation_toward(&h, start).expect("settles");
            let r = q.to_rotation_matrix().into_inner();
            assert!((r - svd).norm() < 1e-8, "{r} against {svd}");
        }
        let pair = [s[0], -s[0]];
        let turned = [truth * pair[0], truth * pair[1]];
        let h = cross_covariance(&pair, &turned);
        let q = rotation_toward(&h, UnitQuaternion::identity()).expect("settles");
        assert!((q * pair[0] - turned[0]).norm() < 1e-9);
    }

    #[test]
    fn a_rigid_cluster_turned_fast_has_no_floor_but_its_noise() {
        let exact = moving(300, |_| cluster(), 0.0);
        let r = rigid_floor(&exact, &[0, 1, 2, 3], 0..300).unwrap();
        assert_eq!(r.fitted.len(), 300);
        assert!(r.rms_m < 1e-9 && r.max_m < 1e-9, "{r:?}");
        // Uniform noise of ±1 mm: 0.58 mm RMS per coordinate, 1 mm in 3D; a rigid fit
        // absorbs the share of its six DOFs in the twelve coordinates: √(1 − 6/12) mm.
        let noisy = moving(300, |_| cluster(), 1e-3);
        let r = rigid_floor(&noisy, &[0, 1, 2, 3], 0..300).unwrap();
        assert!((0.62e-3..0.8e-3).contains(&r.rms_m), "{r:?}");
    }

    #[test]
    fn a_pair_whose_distance_swings_has_the_pairs_bound() {
        // The second marker slides ±10 mm along the pair's line: distance 0.2 ± 0.01 m.
        let a = 0.01;
        let t = moving(
            400,
            |f| {
                let d = 0.2 + a * (f as f64 * 0.1).sin();
                vec![Vector3::zeros(), Vector3::new(d, 0.0, 0.0)]
            },
            0.0,
        );
        let r = rigid_floor(&t, &[0, 1], 0..400).unwrap();
        // The best rigid pair splits each frame's difference from the mean distance: each
        // marker off by |d − d̄| / 2, RMS a / (2√2); the worst bound (2a) / 4.
        let want = a / (2.0 * 2f64.sqrt());
        assert!((r.rms_m - want).abs() < 0.02 * want, "{r:?} against {want}");
        assert!((r.point_rms_m[1] - want).abs() < 0.02 * want, "{r:?}");
        assert!((r.max_m - a / 2.0).abs() < 1e-4, "{r:?}");
    }

    #[test]
    fn one_marker_moving_on_its_cluster_is_found_and_bounded_by_the_truth() {
        // The third marker slides ±15 mm on the cluster: the truth's rigid shape (the
        // cluster) leaves exactly that marker's displacement, and the best fit can only
        // do better — but not much, since three markers hold the cluster.
        let a = 0.015;
        let t = moving(
            500,
            |f| {
                let mut c = cluster();
                c[2] += Vector3::new(0.3, 1.0, -0.5).normalize() * a * (f as f64 * 0.05).sin();
                c
            },
            0.0,
        );
        let r = rigid_floor(&t, &[0, 1, 2, 3], 0..500).unwrap();
        let truth = (a * a / 2.0 / 4.0).sqrt();
        assert!(r.rms_m <= truth, "{r:?} against the truth's {truth}");
        assert!(r.rms_m > 0.7 * truth, "{r:?} against the truth's {truth}");
        let worst = (0..4).max_by(|&i, &j| r.point_rms_m[i].total_cmp(&r.point_rms_m[j]));
        assert_eq!(worst, Some(2), "{r:?}");
    }

    #[test]
    fn a_long_trial_is_fitted_on_a_sample_and_bounded_on_every_frame() {
        // One frame off the sample (every third of 3000) has the pair 40 mm longer.
        let t = moving(
            3000,
            |f| {
                let d = if f == 1501 { 0.24 } else { 0.2 };
                vec![Vector3::zeros(), Vector3::new(d, 0.0, 0.0)]
            },
            0.0,
        );
        let r = rigid_floor(&t, &[0, 1], 0..3000).unwrap();
        assert_eq!(r.fitted.len(), FLOOR_FRAMES);
        assert!(r.fitted.iter().all(|&f| f % 3 == 0) && !r.fitted.contains(&1501));
        assert!(r.rms_m < 1e-9, "{}", r.rms_m);
        assert!((r.max_m - 0.01).abs() < 1e-9, "{}", r.max_m);
    }

    #[test]
    fn too_few_points_or_frames_are_not_judged() {
        let mut t = moving(50, |_| cluster(), 0.0);
        assert!(rigid_floor(&t, &[1], 0..50).is_none());
        for f in 0..45 {
            t.state[f * 4 + 3] = SampleState::Missing;
        }
        assert!(rigid_floor(&t, &[0, 1, 2, 3], 0..50).is_none());
        assert_eq!(rigid_floor(&t, &[0, 1, 2], 0..50).unwrap().fitted.len(), 50);
    }

    /// A four-marker cluster (points 0–3) and a three-marker one (4–6), 100–160 mm across,
    /// walking and turning at 100 Hz (mm), with ±1 mm of deterministic noise; `bump(f, k)`
    /// adds to point k's x at frame f (mm).
    fn clusters(frames: usize, bump: impl Fn(usize, usize) -> [f64; 3]) -> Points {
        let shapes: [&[[f64; 3]]; 2] = [
            &[
                [0.0, 0.0, 0.0],
                [120.0, 0.0, 10.0],
                [20.0, 110.0, -15.0],
                [130.0, 100.0, 40.0],
            ],
            &[[0.0, 0.0, 0.0], [160.0, 0.0, 0.0], [50.0, 90.0, 20.0]],
        ];
        let mut xyz = Vec::new();
        for f in 0..frames {
            let t = f as f64 / 100.0;
            let a = 0.8 * (2.0 * t).sin();
            let (c, si) = (a.cos(), a.sin());
            let mut k = 0;
            for (side, shape) in shapes.iter().enumerate() {
                for s in shape.iter() {
                    let noise = |axis: usize| ((f * 7 + k * 13 + axis * 29) as f64 * 0.7).sin();
                    let b = bump(f, k);
                    let (sx, sy, sz) = (s[0] + b[0], s[1] + b[1], s[2] + b[2]);
                    let x = 1200.0 * t + c * sx - si * sy + noise(0);
                    let y = 600.0 * side as f64 + si * sx + c * sy + noise(1);
                    xyz.push([x as f32, y as f32, (900.0 + sz + noise(2)) as f32]);
                    k += 1;
                }
            }
        }
        let labels = ["PV1", "PV2", "PV3", "PV4", "LTH1", "LTH2", "LTH3"]
            .map(String::from)
            .to_vec();
        let residual = vec![1.0; xyz.len()];
        Points::from_samples(labels, "mm", 100.0, frames, xyz, residual)
    }

    fn cluster_sets() -> Vec<Vec<usize>> {
        vec![vec![0, 1, 2, 3], vec![4, 5, 6]]
    }

    /// A smooth bump of `height` mm over frames `from..to`.
    fn excursion(f: usize, from: usize, to: usize, height: f64) -> f64 {
        if (from..to).contains(&f) {
            height * (std::f64::consts::PI * (f - from) as f64 / (to - from) as f64).sin()
        } else {
            0.0
        }
    }

    #[test]
    fn rigid_clusters_and_clusters_deforming_by_a_centimetre_keep_every_sample() {
        let still = clusters(300, |_, _| [0.0; 3]);
        assert!(drop_samples_off_their_cluster(&still, 1e-3, &cluster_sets()).is_none());
        // Each marker wanders smoothly by up to 8 mm, each its own way (skin under a
        // skin-mounted set).
        let soft = clusters(300, |f, k| {
            let w = 1.0 + 0.37 * k as f64;
            [
                8.0 * (w * f as f64 / 30.0).sin(),
                6.0 * (w * f as f64 / 23.0).cos(),
                0.0,
            ]
        });
        assert!(drop_samples_off_their_cluster(&soft, 1e-3, &cluster_sets()).is_none());
    }

    #[test]
    fn a_marker_that_drifts_off_its_cluster_and_back_is_dropped_over_its_excursion() {
        // PV2 drifts 80 mm away over frames 100–140 and back (a ghost taking its label);
        // LTH3, on a three-marker cluster, 50 mm over frames 200–230.
        let p = clusters(300, |f, k| match k {
            1 => [
                excursion(f, 100, 140, 80.0),
                0.0,
                excursion(f, 100, 140, 30.0),
            ],
            // Away from the line through the other two: a move along the circle about it
            // would not show in a three-marker cluster.
            6 => [0.0, excursion(f, 200, 230, 50.0), 0.0],
            _ => [0.0; 3],
        });
        let (kept, off) = drop_samples_off_their_cluster(&p, 1e-3, &cluster_sets()).unwrap();
        assert_eq!(
            off.iter().map(|o| o.point).collect::<Vec<_>>(),
            vec![1, 6],
            "{off:?}"
        );
        for (o, (from, to, height)) in off.iter().zip([(100, 140, 85.4), (200, 230, 50.0)]) {
            assert_eq!(o.runs.len(), 1, "{o:?}");
            let (s, l) = o.runs[0];
            // The run lies within the excursion and covers where it is at a fifth of its
            // height or more (the threshold is 20 mm; the run widens down to 10).
            let fifth = (to - from) as f64 * (0.2f64.asin() / std::f64::consts::PI);
            assert!(s >= from && s + l <= to, "{o:?}");
            assert!(s as f64 <= from as f64 + fifth + 1.0, "{o:?}");
            assert!((s + l) as f64 >= to as f64 - fifth - 1.0, "{o:?}");
            assert!((o.max_m * 1000.0 - height).abs() < 4.0, "{o:?}");
            assert!((o.threshold_m - OFF_CLUSTER_M).abs() < 1e-12, "{o:?}");
            for f in 0..300 {
                let dropped = (s..s + l).contains(&f);
                assert_eq!(kept.residual[f * 7 + o.point] < 0.0, dropped, "frame {f}");
            }
        }
        // Nothing else changed.
        for k in [0, 2, 3, 4, 5] {
            assert!(
                (0..300).all(|f| kept.residual[f * 7 + k] >= 0.0),
                "point {k}"
            );
        }
        let w = off_cluster_warnings(&off, &kept.labels, 1);
        assert!(w[0].contains("PV2 frame(s) 1"), "{w:?}");
        assert!(w[0].contains("LTH3 frame(s) 2"), "{w:?}");
    }

    #[test]
    fn a_set_too_large_for_a_cluster_is_not_checked() {
        // Forty points under one cluster's labels, one of them far off: left alone (the
        // check's cost grows with the cube of a cluster's size).
        let p = clusters(50, |f, k| {
            [if k == 1 { 100.0 * f as f64 } else { 0.0 }, 0.0, 0.0]
        });
        let big: Vec<usize> = (0..7).cycle().take(40).collect();
        assert!(drop_samples_off_their_cluster(&p, 1e-3, &[big]).is_none());
        let (_, off) = drop_samples_off_their_cluster(&p, 1e-3, &cluster_sets()).unwrap();
        assert_eq!(off[0].point, 1);
    }

    #[test]
    fn an_excursion_is_followed_where_only_one_other_marker_is_seen() {
        // LTH3 is off over frames 0–60 (50 mm, easing back by frame 60); LTH1 is missing
        // until frame 30, so frames 0–29 can be judged by the distance to LTH2 alone.
        let mut p = clusters(200, |f, k| match k {
            6 if f < 60 => [0.0, 50.0 * (1.0 - (f as f64 / 60.0).powi(2)), 0.0],
            _ => [0.0; 3],
        });
        for f in 0..30 {
            p.residual[f * 7 + 4] = -1.0;
        }
        let (_, off) = drop_samples_off_their_cluster(&p, 1e-3, &cluster_sets()).unwrap();
        assert_eq!(off.len(), 1, "{off:?}");
        assert_eq!(off[0].point, 6);
        assert_eq!(off[0].runs[0].0, 0, "{off:?}");
    }
}
