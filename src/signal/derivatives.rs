//! Velocities and accelerations of sampled trajectories, and C²-continuous interpolation
//! between samples.
//!
//! Derivatives are central differences of the (filtered) signal: fourth-order five-point
//! stencils inside a run, second-order three-point ones next to its ends and one-sided
//! second-order stencils at the ends. On a 2 Hz sine sampled at 120 Hz the three-point
//! stencils would lose 0.18 % of the velocity amplitude (1 − sinc(ωh)) and 0.09 % of the
//! acceleration (1 − sinc²(ωh/2)); the five-point ones lose under 0.001 %
//! (`tests::central_differences_on_a_2_hz_sine`). After the 15 Hz filter the error left is
//! the filter's own 0.03 % at 2 Hz, so a smoothing spline's extra machinery would buy nothing.

/// Velocity and acceleration of one coordinate sampled every `h` seconds (at least 4
/// samples), written into `vel` and `acc`.
pub fn central_differences(x: &[f64], h: f64, vel: &mut [f64], acc: &mut [f64]) {
    let lanes: Vec<[f64; 1]> = x.iter().map(|&v| [v]).collect();
    let (mut v, mut a) = (vec![[0.0]; x.len()], vec![[0.0]; x.len()]);
    central_differences_lanes(&lanes, h, &mut v, &mut a);
    for i in 0..x.len() {
        vel[i] = v[i][0];
        acc[i] = a[i][0];
    }
}

/// [`central_differences`] of `L` coordinates sampled together (a marker's three).
pub fn central_differences_lanes<const L: usize>(
    x: &[[f64; L]],
    h: f64,
    vel: &mut [[f64; L]],
    acc: &mut [[f64; L]],
) {
    let n = x.len();
    debug_assert!(n >= 4 && vel.len() == n && acc.len() == n);
    let (h2, hh) = (2.0 * h, h * h);
    let (h12, hh12) = (12.0 * h, 12.0 * hh);
    for i in 1..n - 1 {
        let (xm, x0, xp) = (&x[i - 1], &x[i], &x[i + 1]);
        if i >= 2 && i + 2 < n {
            let (xmm, xpp) = (&x[i - 2], &x[i + 2]);
            for l in 0..L {
                vel[i][l] = (xmm[l] - 8.0 * xm[l] + 8.0 * xp[l] - xpp[l]) / h12;
                acc[i][l] = (-xmm[l] + 16.0 * xm[l] - 30.0 * x0[l] + 16.0 * xp[l] - xpp[l]) / hh12;
            }
        } else {
            for l in 0..L {
                vel[i][l] = (xp[l] - xm[l]) / h2;
                acc[i][l] = (xp[l] - 2.0 * x0[l] + xm[l]) / hh;
            }
        }
    }
    for l in 0..L {
        vel[0][l] = (-3.0 * x[0][l] + 4.0 * x[1][l] - x[2][l]) / h2;
        vel[n - 1][l] = (3.0 * x[n - 1][l] - 4.0 * x[n - 2][l] + x[n - 3][l]) / h2;
        acc[0][l] = (2.0 * x[0][l] - 5.0 * x[1][l] + 4.0 * x[2][l] - x[3][l]) / hh;
        acc[n - 1][l] =
            (2.0 * x[n - 1][l] - 5.0 * x[n - 2][l] + 4.0 * x[n - 3][l] - x[n - 4][l]) / hh;
    }
}

/// Position, velocity and acceleration at fraction `s` ∈ [0, 1] of an interval of length `h`
/// from the quintic Hermite polynomial that matches position, velocity and acceleration at
/// both ends. Consecutive intervals share their end values, so the interpolated trajectory is
/// C²: desired accelerations do not jump at frame boundaries.
#[allow(clippy::too_many_arguments)]
pub fn quintic_hermite(
    p0: f64,
    v0: f64,
    a0: f64,
    p1: f64,
    v1: f64,
    a1: f64,
    h: f64,
    s: f64,
) -> (f64, f64, f64) {
    QuinticBasis::new(h, s).eval([p0, v0, a0, p1, v1, a1])
}

/// [`quintic_hermite`]'s weights at one `s` and `h`: the weights of (p0, v0, a0, p1, v1, a1)
/// in the position, the velocity and the acceleration. They depend on the time alone, so
/// every coordinate of every marker sampled at that time shares them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuinticBasis {
    w: [[f64; 6]; 3],
}

impl QuinticBasis {
    /// The weights at fraction `s` of an interval of length `h`.
    pub fn new(h: f64, s: f64) -> QuinticBasis {
        let (s2, s3) = (s * s, s * s * s);
        let (s4, s5) = (s3 * s, s3 * s2);
        // Basis functions and their derivatives in s.
        let h00 = 1.0 - 10.0 * s3 + 15.0 * s4 - 6.0 * s5;
        let h01 = 10.0 * s3 - 15.0 * s4 + 6.0 * s5;
        let h10 = s - 6.0 * s3 + 8.0 * s4 - 3.0 * s5;
        let h11 = -4.0 * s3 + 7.0 * s4 - 3.0 * s5;
        let h20 = 0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5;
        let h21 = 0.5 * s3 - s4 + 0.5 * s5;
        let d00 = -30.0 * s2 + 60.0 * s3 - 30.0 * s4;
        let d10 = 1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s4;
        let d11 = -12.0 * s2 + 28.0 * s3 - 15.0 * s4;
        let d20 = s - 4.5 * s2 + 6.0 * s3 - 2.5 * s4;
        let d21 = 1.5 * s2 - 4.0 * s3 + 2.5 * s4;
        let e00 = -60.0 * s + 180.0 * s2 - 120.0 * s3;
        let e10 = -36.0 * s + 96.0 * s2 - 60.0 * s3;
        let e11 = -24.0 * s + 84.0 * s2 - 60.0 * s3;
        let e20 = 1.0 - 9.0 * s + 18.0 * s2 - 10.0 * s3;
        let e21 = 3.0 * s - 12.0 * s2 + 10.0 * s3;
        let (dp, ep) = (d00 / h, e00 / (h * h));
        QuinticBasis {
            w: [
                [h00, h * h10, h * h * h20, h01, h * h11, h * h * h21],
                [dp, d10, h * d20, -dp, d11, h * d21],
                [ep, e10 / h, e20, -ep, e11 / h, e21],
            ],
        }
    }

    /// Position, velocity and acceleration from the end values (p0, v0, a0, p1, v1, a1).
    #[inline]
    pub fn eval(&self, ends: [f64; 6]) -> (f64, f64, f64) {
        let row = |w: &[f64; 6]| {
            (w[0] * ends[0] + w[1] * ends[1] + w[2] * ends[2])
                + (w[3] * ends[3] + w[4] * ends[4] + w[5] * ends[5])
        };
        (row(&self.w[0]), row(&self.w[1]), row(&self.w[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Coordinates differenced in lanes give each one's own differences, bit for bit.
    #[test]
    fn coordinates_differenced_in_lanes_equal_each_alone() {
        let n = 40;
        let x: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let t = i as f64 * 0.01;
                [t.sin(), (2.0 * t).cos(), t * t * t]
            })
            .collect();
        let (mut v, mut a) = (vec![[0.0; 3]; n], vec![[0.0; 3]; n]);
        central_differences_lanes(&x, 0.01, &mut v, &mut a);
        for l in 0..3 {
            let xl: Vec<f64> = x.iter().map(|p| p[l]).collect();
            let (mut vl, mut al) = (vec![0.0; n], vec![0.0; n]);
            central_differences(&xl, 0.01, &mut vl, &mut al);
            assert!(
                (0..n).all(|i| vl[i] == v[i][l] && al[i] == a[i][l]),
                "lane {l}"
            );
        }
    }

    #[test]
    fn central_differences_on_a_2_hz_sine() {
        let (f, rate) = (2.0, 120.0);
        let w = 2.0 * std::f64::consts::PI * f;
        let h = 1.0 / rate;
        let x: Vec<f64> = (0..240).map(|i| (w * i as f64 * h).sin()).collect();
        let (mut v, mut a) = (vec![0.0; 240], vec![0.0; 240]);
        central_differences(&x, h, &mut v, &mut a);
        let mut worst_a: f64 = 0.0;
        let mut worst_v: f64 = 0.0;
        for i in 2..238 {
            let t = i as f64 * h;
            worst_a = worst_a.max((a[i] + w * w * (w * t).sin()).abs() / (w * w));
            worst_v = worst_v.max((v[i] - w * (w * t).cos()).abs() / w);
        }
        // Relative to the amplitudes; three-point stencils would give 9e-4 and 1.8e-3.
        assert!(worst_a < 1.0e-5, "acceleration error {worst_a}");
        assert!(worst_v < 1.0e-5, "velocity error {worst_v}");
        // One-sided ends stay within 1 %.
        assert!((a[0] + 0.0).abs() / (w * w) < 1e-2);
        assert!((v[0] - w).abs() / w < 1e-2);
    }

    #[test]
    fn quintic_hermite_matches_its_end_conditions_and_a_quintic_exactly() {
        let (p0, v0, a0, p1, v1, a1, h) = (1.0, -2.0, 3.0, 0.5, 4.0, -1.0, 0.01);
        let (p, v, a) = quintic_hermite(p0, v0, a0, p1, v1, a1, h, 0.0);
        assert!((p - p0).abs() < 1e-12 && (v - v0).abs() < 1e-9 && (a - a0).abs() < 1e-6);
        let (p, v, a) = quintic_hermite(p0, v0, a0, p1, v1, a1, h, 1.0);
        assert!((p - p1).abs() < 1e-12 && (v - v1).abs() < 1e-9 && (a - a1).abs() < 1e-6);
        // q(t) = t⁵ − t³ + 2t is reproduced with its derivatives anywhere in the interval.
        let q = |t: f64| {
            (
                t.powi(5) - t.powi(3) + 2.0 * t,
                5.0 * t.powi(4) - 3.0 * t * t + 2.0,
                20.0 * t.powi(3) - 6.0 * t,
            )
        };
        let (t0, h) = (0.3, 0.2);
        let (e0, e1) = (q(t0), q(t0 + h));
        for s in [0.1, 0.37, 0.5, 0.9] {
            let (p, v, a) = quintic_hermite(e0.0, e0.1, e0.2, e1.0, e1.1, e1.2, h, s);
            let w = q(t0 + s * h);
            assert!(
                (p - w.0).abs() < 1e-12 && (v - w.1).abs() < 1e-10 && (a - w.2).abs() < 1e-8,
                "s = {s}"
            );
        }
    }
}
