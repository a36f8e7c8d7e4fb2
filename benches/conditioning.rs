//! Conditioning speed: a synthetic 10 s, 40-marker, 120 Hz trial with gaps (validity, gap
//! filling, 15 Hz zero-lag filter, derivatives, up axis). `cargo bench --bench conditioning`.

use markerspace::c3d::{Analog, C3d, Points};
use markerspace::signal::{condition, ConditionSpec};
use std::time::Instant;

fn main() {
    let (markers, rate, seconds) = (40usize, 120.0, 10.0);
    let frames = (rate * seconds) as usize;
    let mut xyz = Vec::with_capacity(frames * markers);
    let mut residual = Vec::with_capacity(frames * markers);
    for f in 0..frames {
        let t = f as f64 / rate;
        for m in 0..markers {
            let phase = m as f64 * 0.3;
            xyz.push([
                (1000.0 * t + 50.0 * (6.0 * t + phase).sin()) as f32,
                (200.0 * (3.0 * t + phase).cos()) as f32,
                (100.0 + 40.0 * m as f64 + 20.0 * (9.0 * t).sin()) as f32,
            ]);
            // A 6-frame gap every 2 s in every fourth marker.
            let gap = m % 4 == 0 && f % 240 >= 100 && f % 240 < 106;
            residual.push(if gap { -1.0 } else { 0.8 });
        }
    }
    let labels = (0..markers).map(|m| format!("M{m:02}")).collect();
    let mut points = Points::from_samples(labels, "mm", rate, frames, xyz, residual);
    points.y_screen = Some("+Z".into());
    let c3d = C3d::new(points, Analog::none(rate));
    let spec = ConditionSpec::default();
    let _ = condition(&c3d, &spec).expect("conditions");
    let mut times: Vec<f64> = (0..50)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(condition(std::hint::black_box(&c3d), &spec).is_ok());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    println!(
        "conditioning {markers} markers × {frames} frames ({seconds} s at {rate} Hz): median {:.2} ms, best {:.2} ms (budget 50 ms: {:.0}× under)",
        times[25],
        times[0],
        50.0 / times[25]
    );
}
