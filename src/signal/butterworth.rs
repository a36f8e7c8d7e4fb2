//! Digital Butterworth low-pass design and zero-lag (forward–backward) filtering, computed
//! the way SciPy does (`scipy.signal.butter(N, fc, fs=fs)` and `scipy.signal.filtfilt(b, a, x)`
//! with odd padding of 3·max(len(a), len(b)) samples and steady-state initial conditions), so
//! results match SciPy to rounding (`tests/butterworth_reference.rs`).

use super::SignalError;

/// A designed filter in transfer-function form, `a[0] = 1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Butterworth {
    /// Numerator coefficients (N + 1).
    pub b: Vec<f64>,
    /// Denominator coefficients (N + 1).
    pub a: Vec<f64>,
    /// Steady-state initial conditions for a unit step (`scipy.signal.lfilter_zi`).
    zi: Vec<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Complex {
    re: f64,
    im: f64,
}

impl Complex {
    fn mul(self, o: Complex) -> Complex {
        Complex {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }
    fn div(self, o: Complex) -> Complex {
        let d = o.re * o.re + o.im * o.im;
        Complex {
            re: (self.re * o.re + self.im * o.im) / d,
            im: (self.im * o.re - self.re * o.im) / d,
        }
    }
}

/// Coefficients of ∏ (x − rᵢ), highest power first (`numpy.poly`).
fn poly(roots: &[Complex]) -> Vec<Complex> {
    let mut c = vec![Complex { re: 1.0, im: 0.0 }];
    for r in roots {
        let mut next = c.clone();
        next.push(Complex { re: 0.0, im: 0.0 });
        for (k, ck) in c.iter().enumerate() {
            let t = ck.mul(*r);
            next[k + 1].re -= t.re;
            next[k + 1].im -= t.im;
        }
        c = next;
    }
    c
}

impl Butterworth {
    /// Design an order-`order` low-pass at `cutoff_hz` for `rate_hz` samples per second:
    /// analog prototype poles, frequency pre-warping and the bilinear transform, as
    /// `scipy.signal.butter` (zpk → tf) does.
    pub fn low_pass(order: usize, cutoff_hz: f64, rate_hz: f64) -> Result<Self, SignalError> {
        if !(1..=16).contains(&order) {
            return Err(SignalError::Parameter(format!(
                "filter order {order}: the design order must be between 1 and 16"
            )));
        }
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(SignalError::Parameter(format!(
                "sample rate {rate_hz} Hz: must be positive"
            )));
        }
        let nyquist = rate_hz / 2.0;
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < nyquist) {
            return Err(SignalError::Parameter(format!(
                "cut-off {cutoff_hz} Hz: must be above 0 and below the Nyquist frequency ({nyquist} Hz at {rate_hz} Hz)"
            )));
        }
        // SciPy normalises to Nyquist and designs at fs = 2.
        let wn = cutoff_hz / nyquist;
        let fs = 2.0;
        let warped = 2.0 * fs * (std::f64::consts::PI * wn / fs).tan();
        let n = order as f64;
        // buttap: p = −exp(iπm/(2N)), m = −N+1, −N+3, …, N−1; then lp2lp: p·ω, k = ωᴺ.
        let poles: Vec<Complex> = (0..order)
            .map(|k| {
                let m = -(order as f64) + 1.0 + 2.0 * k as f64;
                let th = std::f64::consts::PI * m / (2.0 * n);
                Complex {
                    re: -th.cos() * warped,
                    im: -th.sin() * warped,
                }
            })
            .collect();
        let k_analog = warped.powi(order as i32);
        // bilinear_zpk with fs2 = 2·fs.
        let fs2 = 2.0 * fs;
        let mut denom = Complex { re: 1.0, im: 0.0 };
        let pz: Vec<Complex> = poles
            .iter()
            .map(|&p| {
                let num = Complex {
                    re: fs2 + p.re,
                    im: p.im,
                };
                let den = Complex {
                    re: fs2 - p.re,
                    im: -p.im,
                };
                denom = denom.mul(den);
                num.div(den)
            })
            .collect();
        let k = k_analog * Complex { re: 1.0, im: 0.0 }.div(denom).re;
        let zeros = vec![Complex { re: -1.0, im: 0.0 }; order];
        let b: Vec<f64> = poly(&zeros).iter().map(|c| c.re * k).collect();
        let a: Vec<f64> = poly(&pz).iter().map(|c| c.re).collect();
        let zi = lfilter_zi(&b, &a);
        Ok(Self { b, a, zi })
    }

    /// Samples of odd padding on each side (SciPy's default `3·max(len(a), len(b))`).
    pub fn padlen(&self) -> usize {
        3 * self.a.len().max(self.b.len())
    }

    /// Direct form II transposed filter over the samples `x` yields, in place, starting
    /// from state `z` (one state per lane): `L` independent signals filtered in step, so
    /// their recursions overlap in the processor. Each lane's operations are those of a
    /// one-signal filter. The usual orders have their coefficients and states in fixed-size
    /// arrays (kept in registers, the loops unrolled): the same operations in the same order.
    fn lfilter<'x, const L: usize>(
        &self,
        x: impl Iterator<Item = &'x mut [f64; L]>,
        z: &mut [[f64; L]],
    ) {
        match z.len() {
            1 => self.lfilter_order::<L, 1>(x, z),
            2 => self.lfilter_order::<L, 2>(x, z),
            3 => self.lfilter_order::<L, 3>(x, z),
            4 => self.lfilter_order::<L, 4>(x, z),
            _ => self.lfilter_any(x, z),
        }
    }

    /// [`Butterworth::lfilter`] for order `N`.
    fn lfilter_order<'x, const L: usize, const N: usize>(
        &self,
        x: impl Iterator<Item = &'x mut [f64; L]>,
        z: &mut [[f64; L]],
    ) {
        let b: [f64; N] = std::array::from_fn(|i| self.b[i + 1]);
        let a: [f64; N] = std::array::from_fn(|i| self.a[i + 1]);
        let b0 = self.b[0];
        let mut s: [[f64; L]; N] = std::array::from_fn(|i| z[i]);
        for v in x {
            let xi = *v;
            let mut y = [0.0; L];
            for l in 0..L {
                y[l] = b0 * xi[l] + s[0][l];
            }
            for i in 0..N {
                let next = if i + 1 < N { s[i + 1] } else { [0.0; L] };
                for l in 0..L {
                    s[i][l] = b[i] * xi[l] + next[l] - a[i] * y[l];
                }
            }
            *v = y;
        }
        z.copy_from_slice(&s);
    }

    /// [`Butterworth::lfilter`] for any order.
    fn lfilter_any<'x, const L: usize>(
        &self,
        x: impl Iterator<Item = &'x mut [f64; L]>,
        z: &mut [[f64; L]],
    ) {
        let (b, a) = (&self.b, &self.a);
        let n = z.len();
        for v in x {
            let xi = *v;
            let mut y = [0.0; L];
            for l in 0..L {
                y[l] = b[0] * xi[l] + z[0][l];
            }
            for i in 0..n {
                let next = if i + 1 < n { z[i + 1] } else { [0.0; L] };
                for l in 0..L {
                    z[i][l] = b[i + 1] * xi[l] + next[l] - a[i + 1] * y[l];
                }
            }
            *v = y;
        }
    }

    /// Zero-lag filtering (`scipy.signal.filtfilt(b, a, x)`) of `L` signals sampled together
    /// (a marker's three coordinates, a platform's six channels), each lane filtered exactly
    /// as alone; `work` is scratch (resized, reused across calls). The signals must be longer
    /// than [`Butterworth::padlen`].
    pub fn filtfilt_lanes<const L: usize>(
        &self,
        x: &[[f64; L]],
        out: &mut [[f64; L]],
        work: &mut Vec<[f64; L]>,
    ) -> Result<(), SignalError> {
        let pad = self.padlen();
        let n = x.len();
        work.clear();
        work.resize(pad, [0.0; L]);
        work.extend_from_slice(x);
        work.resize(n + 2 * pad, [0.0; L]);
        self.filtfilt_padded(work)?;
        out.copy_from_slice(&work[pad..pad + n]);
        Ok(())
    }

    /// [`Butterworth::filtfilt_lanes`] in place: `work` holds the signal between
    /// [`Butterworth::padlen`] samples of room at each end, which the odd padding fills;
    /// the signal's part of `work` is then the filtered signal.
    pub fn filtfilt_padded<const L: usize>(
        &self,
        work: &mut [[f64; L]],
    ) -> Result<(), SignalError> {
        let pad = self.padlen();
        let n = work.len().saturating_sub(2 * pad);
        if n <= pad {
            return Err(SignalError::TooShort {
                samples: n,
                needed: pad + 1,
            });
        }
        // Odd extension: 2·x[0] − x[pad..1], x, 2·x[n−1] − x[n−2..n−pad−1].
        let (first, last) = (work[pad], work[pad + n - 1]);
        for i in 1..=pad {
            let (v, w) = (work[pad + i], work[pad + n - 1 - i]);
            work[pad - i] = std::array::from_fn(|l| 2.0 * first[l] - v[l]);
            work[pad + n - 1 + i] = std::array::from_fn(|l| 2.0 * last[l] - w[l]);
        }
        // The state on the stack for the orders used here, else on the heap.
        let order = self.zi.len();
        let (mut stack, mut heap) = ([[0.0; L]; 8], Vec::new());
        let z: &mut [[f64; L]] = if order <= 8 {
            &mut stack[..order]
        } else {
            heap.resize(order, [0.0; L]);
            &mut heap
        };
        let steady = |w: [f64; L], z: &mut [[f64; L]]| {
            for (s, v) in z.iter_mut().zip(&self.zi) {
                *s = std::array::from_fn(|l| v * w[l]);
            }
        };
        // Forward, then backward from the end (SciPy reverses, filters and reverses back:
        // the same operations).
        steady(work[0], z);
        self.lfilter(work.iter_mut(), z);
        steady(work[work.len() - 1], z);
        self.lfilter(work.iter_mut().rev(), z);
        Ok(())
    }

    /// Zero-lag filtering of one signal into a new vector.
    pub fn filtfilt(&self, x: &[f64]) -> Result<Vec<f64>, SignalError> {
        let lanes: Vec<[f64; 1]> = x.iter().map(|&v| [v]).collect();
        let mut out = vec![[0.0]; x.len()];
        self.filtfilt_lanes(&lanes, &mut out, &mut Vec::new())?;
        Ok(out.into_iter().map(|[v]| v).collect())
    }
}

/// Steady-state state of the transposed direct form for a unit step: solve
/// (I − Aᵀ) zi = b[1..] − a[1..]·b[0] with A the companion matrix of `a`
/// (`scipy.signal.lfilter_zi`), by Gaussian elimination with partial pivoting.
#[allow(clippy::needless_range_loop)] // Gaussian elimination reads best with indices.
fn lfilter_zi(b: &[f64], a: &[f64]) -> Vec<f64> {
    let n = a.len() - 1;
    if n == 0 {
        return Vec::new();
    }
    // companion(a): first row −a[1..]/a[0], ones on the sub-diagonal. M = I − companionᵀ.
    let mut m = vec![vec![0.0; n + 1]; n];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().take(n).enumerate() {
            let comp_t = if j == 0 {
                -a[i + 1] / a[0]
            } else if i + 1 == j {
                1.0
            } else {
                0.0
            };
            *v = f64::from(u8::from(i == j)) - comp_t;
        }
        row[n] = b[i + 1] - a[i + 1] * b[0];
    }
    for col in 0..n {
        let pivot = (col..n)
            .max_by(|&r, &s| m[r][col].abs().total_cmp(&m[s][col].abs()))
            .unwrap_or(col);
        m.swap(col, pivot);
        for r in col + 1..n {
            let f = m[r][col] / m[col][col];
            for c in col..=n {
                m[r][c] -= f * m[col][c];
            }
        }
    }
    let mut zi = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|c| m[r][c] * zi[c]).sum();
        zi[r] = (m[r][n] - s) / m[r][r];
    }
    zi
}

/// Winter's correction: the design cut-off that keeps the −3 dB point at `cutoff_hz` after
/// `passes` passes of an order-`order` Butterworth (Winter, *Biomechanics and Motor Control of
/// Human Movement*, 4th ed., 2009, §3.4.4.3): f_design = f_c / (2^(1/passes) − 1)^(1/(2·order)).
pub fn winter_corrected_cutoff(cutoff_hz: f64, order: usize, passes: usize) -> f64 {
    let c = (2f64.powf(1.0 / passes as f64) - 1.0).powf(1.0 / (2.0 * order as f64));
    cutoff_hz / c
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lanes filtered together give each signal's own filtering, bit for bit.
    #[test]
    fn signals_filtered_in_lanes_equal_each_filtered_alone() {
        let bw = Butterworth::low_pass(2, 6.0, 120.0).unwrap();
        let x: Vec<[f64; 3]> = (0..200)
            .map(|i| {
                let t = i as f64 / 120.0;
                [
                    (7.0 * t).sin(),
                    (3.0 * t).cos() + 0.1 * (40.0 * t).sin(),
                    t * t,
                ]
            })
            .collect();
        let mut out = vec![[0.0; 3]; x.len()];
        bw.filtfilt_lanes(&x, &mut out, &mut Vec::new()).unwrap();
        for l in 0..3 {
            let alone = bw
                .filtfilt(&x.iter().map(|v| v[l]).collect::<Vec<_>>())
                .unwrap();
            assert!(alone.iter().zip(&out).all(|(a, o)| *a == o[l]), "lane {l}");
        }
    }
}
