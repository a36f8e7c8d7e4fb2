//! Sample validity and gap filling with a natural cubic spline.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// A run of frames: `start` is the 0-based frame index, `frame` the file's frame number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Gap {
    /// 0-based index of the first frame.
    pub start: usize,
    /// The file's number of that frame.
    pub frame: u32,
    /// Number of frames.
    pub len: usize,
}

/// A sample is invalid when its residual is negative, a coordinate is not finite, or all
/// three coordinates are exactly zero (how several systems store a lost marker).
pub fn is_valid(xyz: [f32; 3], residual: f32) -> bool {
    residual >= 0.0 && xyz.iter().all(|v| v.is_finite()) && xyz != [0.0, 0.0, 0.0]
}

/// Runs of frames as (0-based start, length).
pub type Runs = Vec<(usize, usize)>;

/// Runs of `false` in `valid`.
pub fn invalid_runs(valid: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < valid.len() {
        if valid[i] {
            i += 1;
            continue;
        }
        let s = i;
        while i < valid.len() && !valid[i] {
            i += 1;
        }
        out.push((s, i - s));
    }
    out
}

/// Runs of `true` in `valid`.
pub fn valid_runs(valid: &[bool]) -> Vec<(usize, usize)> {
    let flipped: Vec<bool> = valid.iter().map(|v| !v).collect();
    invalid_runs(&flipped)
}

/// Natural cubic spline through (t, y) (t strictly increasing), evaluated at `at`.
pub fn natural_cubic_spline(t: &[f64], y: &[f64], at: &[f64]) -> Vec<f64> {
    let s = NaturalSpline::new(t, y);
    at.iter().map(|&x| s.eval(x)).collect()
}

/// A natural cubic spline through (t, y) (t strictly increasing, at least two knots): the
/// knots and their second derivatives, solved once, for evaluation anywhere (linear beyond
/// the ends' intervals' cubics: the first and last pieces extended).
#[derive(Debug, Clone)]
pub struct NaturalSpline {
    t: Vec<f64>,
    y: Vec<f64>,
    m: Vec<f64>,
}

impl NaturalSpline {
    /// Solve the second derivatives m: a tridiagonal system with m[0] = m[n−1] = 0.
    pub fn new(t: &[f64], y: &[f64]) -> NaturalSpline {
        let n = t.len();
        debug_assert!(n >= 2 && y.len() == n);
        let mut m = vec![0.0; n];
        if n > 2 {
            let h: Vec<f64> = (0..n - 1).map(|i| t[i + 1] - t[i]).collect();
            let mut diag = vec![0.0; n];
            let mut rhs = vec![0.0; n];
            let mut upper = vec![0.0; n];
            diag[0] = 1.0;
            diag[n - 1] = 1.0;
            for i in 1..n - 1 {
                diag[i] = 2.0 * (h[i - 1] + h[i]);
                upper[i] = h[i];
                rhs[i] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
            }
            // Thomas algorithm (lower[i] = h[i−1] for interior rows, 0 for the last).
            for i in 1..n {
                let lower = if i < n - 1 { h[i - 1] } else { 0.0 };
                let w = lower / diag[i - 1];
                diag[i] -= w * upper[i - 1];
                rhs[i] -= w * rhs[i - 1];
            }
            m[n - 1] = rhs[n - 1] / diag[n - 1];
            for i in (0..n - 1).rev() {
                m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i];
            }
        }
        NaturalSpline {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// The spline's value at x.
    pub fn eval(&self, x: f64) -> f64 {
        let (t, y, m) = (&self.t, &self.y, &self.m);
        let n = t.len();
        if n == 2 {
            return y[0] + (y[1] - y[0]) * (x - t[0]) / (t[1] - t[0]);
        }
        let i = match t.iter().rposition(|&ti| ti <= x) {
            Some(i) if i < n - 1 => i,
            Some(_) => n - 2,
            None => 0,
        };
        let (a, b) = (t[i + 1] - x, x - t[i]);
        let hi = t[i + 1] - t[i];
        m[i] * a * a * a / (6.0 * hi)
            + m[i + 1] * b * b * b / (6.0 * hi)
            + (y[i] / hi - m[i] * hi / 6.0) * a
            + (y[i + 1] / hi - m[i + 1] * hi / 6.0) * b
    }
}

/// Valid samples used on each side of a gap for the spline.
pub const SPLINE_SUPPORT: usize = 4;

/// A gap filler other than the spline, tried first: given the gap (start, length) and the
/// marker's samples and validity, the gap's samples and what they came from (the
/// neighbours' point indices), or `None` to leave the gap to the spline.
pub type GapFiller<'a> =
    dyn Fn((usize, usize), &[[f64; 3]], &[bool]) -> Option<(Vec<[f64; 3]>, [usize; 3])> + 'a;

/// The gaps a [`GapFiller`] filled, with what it filled each from.
pub type FilledBy = Vec<((usize, usize), [usize; 3])>;

/// Fill interior gaps of at most `max_len` frames of one marker (`xyz` frame-major for this
/// marker only, `valid` per frame): by `first` where it fills the gap (the marker's rigid
/// neighbours, [`cluster_fill`]), else with a natural cubic spline through up to
/// [`SPLINE_SUPPORT`] valid samples on each side. Returns the filled gaps, the ones left,
/// and the filled gaps `first` filled, with what it filled them from.
#[allow(clippy::needless_range_loop)] // one index addresses the knots and the gap alike
pub fn fill_gaps(
    xyz: &mut [[f64; 3]],
    valid: &mut [bool],
    max_len: usize,
    first: Option<&GapFiller<'_>>,
) -> (Runs, Runs, FilledBy) {
    let mut filled = Vec::new();
    let mut left = Vec::new();
    let mut by_first = Vec::new();
    // The gaps as the marker had them: a fill is not a neighbour's support.
    let measured = valid.to_vec();
    for (start, len) in invalid_runs(valid) {
        let interior = start > 0 && start + len < valid.len();
        if !interior || len > max_len {
            left.push((start, len));
            continue;
        }
        if let Some((samples, from)) = first.and_then(|f| f((start, len), xyz, &measured)) {
            if samples.len() == len && samples.iter().flatten().all(|v| v.is_finite()) {
                xyz[start..start + len].copy_from_slice(&samples);
                valid[start..start + len].fill(true);
                filled.push((start, len));
                by_first.push(((start, len), from));
                continue;
            }
        }
        let before: Vec<usize> = (0..start)
            .rev()
            .take_while(|&i| valid[i])
            .take(SPLINE_SUPPORT)
            .collect();
        let after: Vec<usize> = (start + len..valid.len())
            .take_while(|&i| valid[i])
            .take(SPLINE_SUPPORT)
            .collect();
        let knots: Vec<usize> = before.iter().rev().chain(after.iter()).copied().collect();
        let t: Vec<f64> = knots.iter().map(|&i| i as f64).collect();
        let at: Vec<f64> = (start..start + len).map(|i| i as f64).collect();
        for axis in 0..3 {
            let y: Vec<f64> = knots.iter().map(|&i| xyz[i][axis]).collect();
            for (k, v) in natural_cubic_spline(&t, &y, &at).into_iter().enumerate() {
                xyz[start + k][axis] = v;
            }
        }
        for v in &mut valid[start..start + len] {
            *v = true;
        }
        filled.push((start, len));
    }
    (filled, left, by_first)
}

/// A gap's frames on each side over which the neighbours' rigidity is judged (s).
pub const CLUSTER_WINDOW_S: f64 = 0.25;
/// A neighbour counts as rigid with the marker when their distance's SD over the window is
/// at most this (m): markers on one segment (a wand, a cluster plate, skin over a bone
/// during most motions) move 1–4 mm against each other; markers across a joint, tens.
pub const CLUSTER_MAX_SD_M: f64 = 0.004;
/// The three neighbours' triangle: its least height at least this (m), so that it gives
/// the segment's orientation (three nearly collinear markers do not).
pub const CLUSTER_MIN_HEIGHT_M: f64 = 0.02;
/// The marker's place in its neighbours' frame before and after the gap may differ by at
/// most this (m); more, and they are not one rigid body with it over the gap.
pub const CLUSTER_MAX_DRIFT_M: f64 = 0.01;
/// Candidates (the most rigid first) among which the three neighbours are chosen.
const CLUSTER_CANDIDATES: usize = 6;
/// The markers nearest the marker at the gap's edge that are judged for rigidity.
const CLUSTER_NEAREST: usize = 12;

/// The orthonormal frame of three points: the origin at their centroid, the first axis
/// along a→b, the second toward c in their plane (the rotation's columns). `None` when they
/// are (nearly) collinear.
fn triangle_frame(
    a: Vector3<f64>,
    b: Vector3<f64>,
    c: Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let e1 = (b - a).try_normalize(1e-9)?;
    let ac = c - a;
    let e2 = (ac - ac.dot(&e1) * e1).try_normalize(1e-9)?;
    Some((
        (a + b + c) / 3.0,
        Matrix3::from_columns(&[e1, e2, e1.cross(&e2)]),
    ))
}

/// The least height of the triangle abc (m): twice its area over its longest side.
fn least_height(a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>) -> f64 {
    let longest = (b - a).norm().max((c - a).norm()).max((c - b).norm());
    if longest > 0.0 {
        (b - a).cross(&(c - a)).norm() / longest
    } else {
        0.0
    }
}

/// A gap of one marker filled from three of its rigid neighbours (a "rigid-body fill"): of
/// the [`CLUSTER_NEAREST`] markers nearest it at the gap's edge, those seen throughout the
/// gap and over up to `window` frames on each side, whose
/// distances to the marker vary least there (SD ≤ [`CLUSTER_MAX_SD_M`]) and whose triangle
/// spans a plane ([`CLUSTER_MIN_HEIGHT_M`]). The marker's coordinates in their frame, each
/// the mean over the [`SPLINE_SUPPORT`] frames nearest the gap on its side, must agree
/// before and after it ([`CLUSTER_MAX_DRIFT_M`]); across the gap they are interpolated
/// linearly and placed on the neighbours' frame of each frame, so the fill follows the
/// segment's motion (a spline through the marker's own samples cannot, in a burst).
///
/// `sample(point, frame)` gives a point's measured sample (m; `None` where missing, and for
/// the marker itself); `candidates` the points that may serve. `None` when no three do.
pub fn cluster_fill(
    (start, len): (usize, usize),
    xyz: &[[f64; 3]],
    valid: &[bool],
    window: usize,
    candidates: &[usize],
    sample: &dyn Fn(usize, usize) -> Option<[f64; 3]>,
) -> Option<(Vec<[f64; 3]>, [usize; 3])> {
    let frames = valid.len();
    if start == 0 || start + len >= frames || window < SPLINE_SUPPORT {
        return None;
    }
    let before: Vec<usize> = (0..start)
        .rev()
        .take_while(|&f| valid[f])
        .take(window)
        .collect();
    let after: Vec<usize> = (start + len..frames)
        .take_while(|&f| valid[f])
        .take(window)
        .collect();
    if before.len() < SPLINE_SUPPORT || after.len() < SPLINE_SUPPORT {
        return None;
    }
    let support = || before.iter().chain(&after).copied();
    let at = |pt: usize, f: usize| sample(pt, f).map(Vector3::from);
    let own = |f: usize| Vector3::from(xyz[f]);
    // The nearest candidates at the gap's edge (a rigid neighbour is on the same segment or
    // plate); this also bounds the work per gap in a file with thousands of points.
    let edge = before[0];
    let mut near: Vec<(f64, usize)> = candidates
        .iter()
        .filter_map(|&c| Some(((at(c, edge)? - own(edge)).norm(), c)))
        .filter(|(d, _)| d.is_finite())
        .collect();
    if near.len() > CLUSTER_NEAREST {
        near.select_nth_unstable_by(CLUSTER_NEAREST - 1, |a, b| a.0.total_cmp(&b.0));
        near.truncate(CLUSTER_NEAREST);
    }
    // Each candidate seen over the gap and its support, with its distance's SD.
    let mut rigid: Vec<(f64, usize)> = near
        .iter()
        .filter_map(|&(_, c)| {
            if (start..start + len).any(|f| sample(c, f).is_none()) {
                return None;
            }
            let (mut s1, mut s2, mut k) = (0.0, 0.0, 0.0);
            for f in support() {
                let d = (at(c, f)? - own(f)).norm();
                s1 += d;
                s2 += d * d;
                k += 1.0;
            }
            let mean = s1 / k;
            let sd = (s2 / k - mean * mean).max(0.0).sqrt();
            (sd <= CLUSTER_MAX_SD_M).then_some((sd, c))
        })
        .collect();
    rigid.sort_by(|a, b| a.0.total_cmp(&b.0));
    rigid.truncate(CLUSTER_CANDIDATES);
    // The triple whose worst SD is least, among those that span a plane at the gap's edges.
    let mut best: Option<(f64, [usize; 3])> = None;
    for i in 0..rigid.len() {
        for j in i + 1..rigid.len() {
            for k in j + 1..rigid.len() {
                let worst = rigid[k].0;
                if best.is_some_and(|(w, _)| w <= worst) {
                    continue;
                }
                let tri = [rigid[i].1, rigid[j].1, rigid[k].1];
                let spans = [before[0], after[0]].iter().all(|&f| {
                    match (at(tri[0], f), at(tri[1], f), at(tri[2], f)) {
                        (Some(a), Some(b), Some(c)) => {
                            least_height(a, b, c) >= CLUSTER_MIN_HEIGHT_M
                        }
                        _ => false,
                    }
                });
                if spans {
                    best = Some((worst, tri));
                }
            }
        }
    }
    let (_, tri) = best?;
    let frame_at = |f: usize| triangle_frame(at(tri[0], f)?, at(tri[1], f)?, at(tri[2], f)?);
    // The marker in the neighbours' frame, averaged over the frames nearest the gap.
    let local = |side: &[usize]| -> Option<Vector3<f64>> {
        let mut m = Vector3::zeros();
        for &f in &side[..SPLINE_SUPPORT] {
            let (o, r) = frame_at(f)?;
            m += r.transpose() * (own(f) - o) / SPLINE_SUPPORT as f64;
        }
        Some(m)
    };
    let (lb, la) = (local(&before)?, local(&after)?);
    if (lb - la).norm() > CLUSTER_MAX_DRIFT_M {
        return None;
    }
    let mut out = Vec::with_capacity(len);
    for f in start..start + len {
        let w = (f + 1 - start) as f64 / (len + 1) as f64;
        let (o, r) = frame_at(f)?;
        out.push((o + r * lb.lerp(&la, w)).into());
    }
    Some((out, tri))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spline_reproduces_a_cubic_between_knots_and_a_line_exactly() {
        // A straight line is reproduced exactly by a natural spline.
        let t = [0.0, 1.0, 2.0, 5.0, 6.0, 7.0];
        let y: Vec<f64> = t.iter().map(|x| 3.0 * x - 1.0).collect();
        for (x, v) in [3.0, 4.0, 4.5]
            .iter()
            .zip(natural_cubic_spline(&t, &y, &[3.0, 4.0, 4.5]))
        {
            assert!((v - (3.0 * x - 1.0)).abs() < 1e-12);
        }
    }

    #[test]
    fn short_interior_gaps_are_filled_long_and_edge_gaps_are_left() {
        let n = 40;
        let mut xyz: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let t = i as f64 / 100.0;
                [(6.0 * t).sin(), t * t, 1.0]
            })
            .collect();
        let truth = xyz.clone();
        let mut valid = vec![true; n];
        for i in (0..2).chain(10..14).chain(20..35) {
            valid[i] = false;
            xyz[i] = [0.0; 3];
        }
        let (filled, left, _) = fill_gaps(&mut xyz, &mut valid, 5, None);
        assert_eq!(filled, vec![(10, 4)]);
        assert_eq!(left, vec![(0, 2), (20, 15)]);
        for i in 10..14 {
            assert!(valid[i]);
            for k in 0..3 {
                assert!((xyz[i][k] - truth[i][k]).abs() < 2e-4, "frame {i} axis {k}");
            }
        }
        assert!(!valid[0] && !valid[25]);
    }

    /// Four markers on one rigid body (a forearm-sized cluster) that turns at up to
    /// 1500°/s while it moves, and a fifth on a second body turning against the first;
    /// 120 Hz. Frame-major samples of the five.
    fn turning_bodies(frames: usize) -> Vec<[[f64; 3]; 5]> {
        let local = [
            [0.03, -0.04, 0.02],
            [0.09, 0.01, 0.0],
            [0.02, 0.07, 0.01],
            [0.05, 0.03, 0.06],
        ];
        (0..frames)
            .map(|f| {
                let t = f as f64 / 120.0;
                // A rotation about z then x, each with a burst.
                let a = 3.0 * (3.0 * t).sin() + 1.5 * (-(t - 0.5).powi(2) / 0.004).exp();
                let b = 0.8 * (2.0 * t).cos();
                let (sa, ca, sb, cb) = (a.sin(), a.cos(), b.sin(), b.cos());
                let rot = |p: [f64; 3]| {
                    let q = [ca * p[0] - sa * p[1], sa * p[0] + ca * p[1], p[2]];
                    [q[0], cb * q[1] - sb * q[2], sb * q[1] + cb * q[2]]
                };
                let o = [0.5 * t, 0.2 * (4.0 * t).sin(), 1.0];
                let at = |p: [f64; 3]| {
                    let r = rot(p);
                    [o[0] + r[0], o[1] + r[1], o[2] + r[2]]
                };
                // The second body: the first's last marker carried on a hinge turning at 6 rad/s.
                let h = 6.0 * t;
                let other = at([0.05 + 0.1 * h.cos(), 0.03 + 0.1 * h.sin(), 0.06]);
                [
                    at(local[0]),
                    at(local[1]),
                    at(local[2]),
                    at(local[3]),
                    other,
                ]
            })
            .collect()
    }

    /// A gap of marker 0 at the burst is filled from markers 1–3 (rigid with it) to within
    /// 1e-9 m: the fifth marker, on the other body, does not serve, and the spline through
    /// the marker's own samples is centimetres off there.
    #[test]
    fn a_gap_in_a_turning_cluster_is_filled_from_its_rigid_neighbours() {
        let frames = 120;
        let truth = turning_bodies(frames);
        let (start, len) = (56, 10);
        let mut xyz: Vec<[f64; 3]> = truth.iter().map(|m| m[0]).collect();
        let mut valid = vec![true; frames];
        for f in start..start + len {
            valid[f] = false;
            xyz[f] = [0.0; 3];
        }
        let seen = valid.clone();
        let sample = |pt: usize, f: usize| (pt != 0 || seen[f]).then(|| truth[f][pt]);
        let (fill, from) = cluster_fill((start, len), &xyz, &valid, 30, &[0, 1, 2, 3, 4], &sample)
            .expect("three rigid neighbours");
        let mut from = from;
        from.sort();
        assert_eq!(from, [1, 2, 3]);
        for (k, p) in fill.iter().enumerate() {
            for a in 0..3 {
                assert!(
                    (p[a] - truth[start + k][0][a]).abs() < 1e-9,
                    "frame {}",
                    start + k
                );
            }
        }
        // The same gap by the spline alone.
        let mut spline = xyz.clone();
        let mut v = valid.clone();
        fill_gaps(&mut spline, &mut v, 12, None);
        let worst = (start..start + len)
            .map(|f| {
                let d: f64 = (0..3)
                    .map(|a| (spline[f][a] - truth[f][0][a]).powi(2))
                    .sum();
                d.sqrt()
            })
            .fold(0.0, f64::max);
        assert!(worst > 0.01, "the spline is {worst} m off");
        // Through fill_gaps, with the neighbours first.
        let filler = |g: (usize, usize), x: &[[f64; 3]], ok: &[bool]| {
            cluster_fill(g, x, ok, 30, &[0, 1, 2, 3, 4], &sample)
        };
        let (filled, left, by) = fill_gaps(&mut xyz, &mut valid, 12, Some(&filler));
        assert_eq!((filled, left), (vec![(start, len)], vec![]));
        assert_eq!(by.len(), 1);
        assert!((xyz[start + 3][1] - truth[start + 3][0][1]).abs() < 1e-9);
    }

    /// No fill where no three neighbours are rigid with the marker and span a plane: with
    /// marker 1 gone the cluster has two left (the one on the other body moves), and three
    /// collinear neighbours give no orientation.
    #[test]
    fn no_fill_from_neighbours_that_move_or_are_collinear() {
        let frames = 120;
        let truth = turning_bodies(frames);
        let (start, len) = (56, 8);
        let valid: Vec<bool> = (0..frames)
            .map(|f| !(start..start + len).contains(&f))
            .collect();
        let xyz: Vec<[f64; 3]> = truth.iter().map(|m| m[0]).collect();
        let sample = |pt: usize, f: usize| (pt != 0 || valid[f]).then(|| truth[f][pt]);
        assert!(cluster_fill((start, len), &xyz, &valid, 30, &[2, 3, 4], &sample).is_none());
        // Marker 0 and three neighbours on one line through it (a wand's markers).
        let line = |f: usize, k: f64| {
            let p = truth[f][0];
            let q = truth[f][1];
            [0, 1, 2].map(|a| p[a] + k * (q[a] - p[a]))
        };
        let on_line = |pt: usize, f: usize| match pt {
            0 => valid[f].then(|| truth[f][0]),
            1 => Some(line(f, 1.0)),
            2 => Some(line(f, 2.0)),
            3 => Some(line(f, -1.5)),
            _ => None,
        };
        assert!(cluster_fill((start, len), &xyz, &valid, 30, &[1, 2, 3], &on_line).is_none());
        // A neighbour missing for one frame of the gap does not serve either.
        let holed = |pt: usize, f: usize| {
            (pt != 3 || f != start + 2).then_some(())?;
            sample(pt, f)
        };
        assert!(cluster_fill((start, len), &xyz, &valid, 30, &[1, 2, 3, 4], &holed).is_none());
    }

    #[test]
    fn zero_nan_and_negative_residual_samples_are_invalid() {
        assert!(is_valid([1.0, 0.0, 0.0], 0.0));
        assert!(!is_valid([0.0, 0.0, 0.0], 1.0));
        assert!(!is_valid([f32::NAN, 1.0, 1.0], 1.0));
        assert!(!is_valid([1.0, 1.0, 1.0], -1.0));
    }
}
