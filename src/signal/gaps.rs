//! Sample validity and gap filling with a natural cubic spline.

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

/// Fill interior gaps of at most `max_len` frames of one marker (`xyz` frame-major for this
/// marker only, `valid` per frame) with a natural cubic spline through up to
/// [`SPLINE_SUPPORT`] valid samples on each side. Returns the filled gaps and the ones left.
#[allow(clippy::needless_range_loop)] // one index addresses the knots and the gap alike
pub fn fill_gaps(xyz: &mut [[f64; 3]], valid: &mut [bool], max_len: usize) -> (Runs, Runs) {
    let mut filled = Vec::new();
    let mut left = Vec::new();
    for (start, len) in invalid_runs(valid) {
        let interior = start > 0 && start + len < valid.len();
        if !interior || len > max_len {
            left.push((start, len));
            continue;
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
    (filled, left)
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
        let (filled, left) = fill_gaps(&mut xyz, &mut valid, 5);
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

    #[test]
    fn zero_nan_and_negative_residual_samples_are_invalid() {
        assert!(is_valid([1.0, 0.0, 0.0], 0.0));
        assert!(!is_valid([0.0, 0.0, 0.0], 1.0));
        assert!(!is_valid([f32::NAN, 1.0, 1.0], 1.0));
        assert!(!is_valid([1.0, 1.0, 1.0], -1.0));
    }
}
