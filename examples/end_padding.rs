//! Ways of padding a run's ends before the zero-lag Butterworth, compared on a gait-like
//! signal (a 1.1 s cycle with four harmonics on a 1.2 m/s drift, 2.2 s at 120 Hz, without
//! and with 1 mm Gaussian noise): the RMS error of the filtered signal's acceleration
//! (second differences) over the first and last 0.3 s, at several cut-offs and fit windows.
//! Numbers for docs/decisions.md ("the runs' ends continued by their curvature").
//!
//! `cargo run --release --example end_padding`
//!
//! odd: SciPy's reflection 2x(0) − x(t); even: x(t); quad / cubic: the odd reflection plus
//! a t², a from a least-squares parabola / cubic through the end's first `w` samples (cubic is
//! what `signal::ends` does); poly2 / poly3: that polynomial itself, extrapolated.

use markerspace::signal::butterworth::Butterworth;
use nalgebra::{DMatrix, DVector};

/// Least-squares polynomial of degree `deg` through y[j] at j = 0, 1, …: its coefficients.
fn polyfit(y: &[f64], deg: usize) -> Vec<f64> {
    let w = y.len();
    let sc = 1.0 / (w - 1) as f64;
    let a = DMatrix::from_fn(w, deg + 1, |j, k| (j as f64 * sc).powi(k as i32));
    let c = a
        .svd(true, true)
        .solve(&DVector::from_column_slice(y), 1e-12)
        .expect("a full-rank fit");
    (0..=deg).map(|k| c[k] * sc.powi(k as i32)).collect()
}

/// The run with `l` samples of `method`'s padding before and after it.
fn padded(run: &[f64], l: usize, w: usize, method: &str) -> Vec<f64> {
    let n = run.len();
    let side = |x: &dyn Fn(usize) -> f64| -> Vec<f64> {
        let y: Vec<f64> = (0..w).map(x).collect();
        let sq = |j: usize| (j * j) as f64;
        match method {
            "odd" => (1..=l).map(|j| 2.0 * x(0) - x(j)).collect(),
            "even" => (1..=l).map(x).collect(),
            "quad" | "cubic" => {
                let c = polyfit(&y, if method == "quad" { 2 } else { 3 });
                (1..=l)
                    .map(|j| 2.0 * x(0) - x(j) + 2.0 * c[2] * sq(j))
                    .collect()
            }
            _ => {
                let c = polyfit(&y, if method == "poly2" { 2 } else { 3 });
                (1..=l)
                    .map(|j| {
                        let t = -(j as f64);
                        c.iter().rev().fold(0.0, |acc, ck| acc * t + ck)
                    })
                    .collect()
            }
        }
    };
    let mut out: Vec<f64> = side(&|j| run[j]).into_iter().rev().collect();
    out.extend_from_slice(run);
    out.extend(side(&|j| run[n - 1 - j]));
    out
}

fn main() {
    let rate = 120.0;
    let n = 265;
    let w0 = 2.0 * std::f64::consts::PI / 1.1;
    let harmonics = [
        (1.0, 0.05, 0.3),
        (2.0, 0.02, 1.1),
        (3.0, 0.008, 2.0),
        (4.0, 0.003, 0.5),
    ];
    let position = |t: f64| {
        1.2 * t
            + harmonics
                .iter()
                .map(|(k, a, p)| a * (k * w0 * t + p).sin())
                .sum::<f64>()
    };
    let acceleration = |t: f64| {
        -harmonics
            .iter()
            .map(|(k, a, p)| a * (k * w0).powi(2) * (k * w0 * t + p).sin())
            .sum::<f64>()
    };
    // Deterministic Gaussian noise (sum of twelve xorshift uniforms), σ = 1 mm.
    let mut state = 12345u64;
    let mut gauss = || {
        let mut s = 0.0;
        for _ in 0..12 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            s += (state >> 11) as f64 / (1u64 << 53) as f64;
        }
        s - 6.0
    };
    let noise: Vec<f64> = (0..n).map(|_| 0.001 * gauss()).collect();
    let edge = (0.3 * rate) as usize;
    println!(
        "RMS acceleration error over the first and last 0.3 s (m/s²), exact / with 1 mm noise"
    );
    for fc in [4.0, 6.0, 10.0, 15.0] {
        let bw = Butterworth::low_pass(2, fc, rate).expect("a valid design");
        let l = ((3.0 * rate / fc).ceil() as usize).min(n - 1);
        for periods in [1.0, 2.0] {
            let w = ((periods * rate / fc).ceil() as usize).max(5);
            let mut line = format!("{fc:>4} Hz, fit over {w:>3} samples:");
            for method in ["odd", "even", "quad", "cubic", "poly2", "poly3"] {
                let mut e = [0.0; 2];
                for (noisy, ek) in e.iter_mut().enumerate() {
                    let run: Vec<f64> = (0..n)
                        .map(|i| position(i as f64 / rate) + noisy as f64 * noise[i])
                        .collect();
                    let y = bw
                        .filtfilt(&padded(&run, l, w, method))
                        .expect("long enough");
                    let y = &y[l..l + n];
                    let sq: Vec<f64> = (1..edge)
                        .chain(n - edge..n - 1)
                        .map(|i| {
                            let a = (y[i + 1] - 2.0 * y[i] + y[i - 1]) * rate * rate;
                            (a - acceleration(i as f64 / rate)).powi(2)
                        })
                        .collect();
                    *ek = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt();
                }
                line += &format!("  {method} {:.2} / {:.2}", e[0], e[1]);
            }
            println!("{line}");
        }
    }
}
