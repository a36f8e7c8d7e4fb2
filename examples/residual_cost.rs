//! What residual analysis costs: the conditioning of the synthetic 10 s throw (40 markers,
//! 120 Hz, 1 mm noise, 3 gaps) with every marker at 15 Hz and with each marker's cut-off by
//! residual analysis, and the whole reconstruction's set-up and wall time each way; fastest
//! of 9 runs, the two alternating. Numbers for README ("Marker conditioning").
//!
//! `cargo run --release --example residual_cost`

use markerspace::reconstruct::{reconstruct, Settings};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let s = markerspace::synth::synthesize(&markerspace::synth::SynthSpec {
        noise_mm: 1.0,
        gaps: 3,
        duration_s: Some(10.0),
        ..Default::default()
    })?;
    let t0 = std::time::Instant::now();
    let clock = move || t0.elapsed().as_secs_f64();
    // [fixed, residual analysis] each: conditioning s, set-up ms, wall s.
    let mut best = [[f64::INFINITY; 3]; 2];
    for _ in 0..9 {
        for (k, ra) in [false, true].into_iter().enumerate() {
            let mut settings = Settings::default();
            if let Some(f) = settings.condition.filter.as_mut() {
                f.residual_analysis = ra;
            }
            let a = clock();
            markerspace::signal::condition(&s.trial, &settings.condition)?;
            best[k][0] = best[k][0].min(clock() - a);
            let r = reconstruct(
                &s.trial,
                Some(&s.static_trial),
                &settings,
                &mut |_, _| true,
                &clock,
            )?;
            best[k][1] = best[k][1].min(r.summary.step_cost.setup_ms);
            best[k][2] = best[k][2].min(r.summary.wall_s);
        }
    }
    for (name, b) in ["15 Hz for all", "residual analysis"].iter().zip(best) {
        println!(
            "{name:18}: conditioning {:.2} ms, reconstruction set-up {:.1} ms, wall {:.1} ms",
            1e3 * b[0],
            b[1],
            1e3 * b[2]
        );
    }
    Ok(())
}
