//! The markers' low-pass cutoff against the synthetic truth with 1 mm noise: for each cutoff
//! given, the marker RMS / max error, the joint torques (peak ≥ 10 N·m) whose RMS error
//! exceeds 5 % of their peak, and the coordinates (hinges; each ball joint's three axes)
//! over 1° RMS, then the three worst torques and the worst coordinate whatever their size.
//! Numbers for docs/decisions.md ("the noisy synthetic torques").
//!
//! `cargo run --release --example cutoff_sweep -- gait 15 10 8 6` (or `throw …`); `auto15` is
//! residual analysis at most 15 Hz. Options before the cut-offs: `noise=MM` (default 1),
//! `posture=KP[:KV]` (the posture task's gains; default the controller's), `static_noise=MM`
//! (the static trial's noise, if not the trial's), `refine=0|1` (the placement refinement),
//! `hierarchy=FILE.json` (a user hierarchy, as `reconstruct --hierarchy` reads it),
//! `trim=N` (angle and torque errors over the frames at least N from either end), `seed=S`
//! (the noise's and the gaps' seed; default 4), `steady=1` (each marker's residual-analysis
//! cut-off through the whole trial, without the time-varying low-pass).

use markerspace::c3d;
use markerspace::model::JointKind;
use markerspace::reconstruct::{reconstruct, Settings};
use markerspace::signal::FilterSpec;
use markerspace::synth::{synthesize, Motion, SynthSpec};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let all: Vec<String> = std::env::args().skip(1).collect();
    let option = |key: &str| all.iter().find_map(|a| a.strip_prefix(key));
    let noise_mm: f64 = option("noise=").map_or(Ok(1.0), str::parse)?;
    let seed: u64 = option("seed=").map_or(Ok(4), str::parse)?;
    let steady = option("steady=").is_some_and(|v| v != "0");
    let posture = option("posture=")
        .map(markerspace::control::Gains::parse)
        .transpose()?;
    let args: Vec<&String> = all.iter().filter(|a| !a.contains('=')).collect();
    let motion = match args.first().map(|a| a.as_str()) {
        Some("gait") => Motion::Gait,
        Some("throw") => Motion::Throw,
        _ => return Err("usage: cutoff_sweep gait|throw HZ…".into()),
    };
    let spec = |noise_mm| SynthSpec {
        motion,
        noise_mm,
        gaps: 3,
        seed,
        ..SynthSpec::default()
    };
    let s = synthesize(&spec(noise_mm))?;
    let trial = c3d::read(&c3d::write(&s.trial)?)?;
    // `static_noise=MM`: the static trial's noise, if not the trial's.
    let st = match option("static_noise=") {
        Some(v) => synthesize(&spec(v.parse()?))?.static_trial,
        None => s.static_trial.clone(),
    };
    let st = c3d::read(&c3d::write(&st)?)?;
    let refine = option("refine=").map(|v| v != "0");
    let trim: usize = option("trim=").map_or(Ok(0), str::parse)?;
    for hz in &args[1..] {
        // `auto15`: residual analysis per marker, at most 15 Hz.
        let (residual_analysis, cutoff_hz) = match hz.strip_prefix("auto") {
            Some(h) => (true, h.parse()?),
            None => (false, hz.parse()?),
        };
        let mut settings = Settings::default();
        settings.condition.filter = Some(FilterSpec {
            cutoff_hz,
            residual_analysis,
            time_varying: !steady,
            ..FilterSpec::default()
        });
        if let Some(r) = refine {
            settings.refine_markers = r;
        }
        if let Some(h) = option("hierarchy=") {
            settings.hierarchy = Some(serde_json::from_str(&std::fs::read_to_string(h)?)?);
        }
        if let Some(g) = posture {
            settings.control.posture = g;
        }
        let r = reconstruct(&trial, Some(&st), &settings, &mut |_, _| true, &|| 0.0)?;
        if residual_analysis {
            let (_, report) = markerspace::signal::condition(&trial, &settings.condition)?;
            let mut cut: Vec<(f64, &str)> = report
                .markers
                .iter()
                .filter_map(|m| Some((m.cutoff_hz?, m.label.as_str())))
                .collect();
            cut.sort_by(|a, b| a.0.total_cmp(&b.0));
            let noise: Vec<f64> = report.markers.iter().filter_map(|m| m.noise_mm).collect();
            let raised: Vec<String> = report
                .markers
                .iter()
                .filter_map(|m| {
                    let r = m.raised?;
                    Some(format!("{} {:.1} ({})", m.label, r.max_cutoff_hz, r.frames))
                })
                .collect();
            println!(
                "  cut-offs: {}; noise {:.2}–{:.2} mm\n  raised to (frames): {}",
                cut.iter()
                    .map(|(c, l)| format!("{l} {c:.1}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                noise.iter().cloned().fold(f64::INFINITY, f64::min),
                noise.iter().cloned().fold(0.0, f64::max),
                raised.join(", ")
            );
        }
        let (m, n) = (&r.model, r.torque.len());
        // `trim=N`: errors over the frames N or more from either end only (a diagnosis of the
        // ends' share; the figures are over every frame, the default).
        let trim = trim.min(n.saturating_sub(1) / 2);
        let rms = |e: &dyn Fn(usize) -> f64| {
            let frames = trim..n - trim;
            let count = frames.len() as f64;
            (frames.map(|f| e(f).powi(2)).sum::<f64>() / count).sqrt()
        };
        let mut torques: Vec<(f64, String)> = (6..m.nv)
            .filter_map(|d| {
                let peak = s.truth.tau.iter().map(|t| t[d].abs()).fold(0.0, f64::max);
                let e = rms(&|f| r.torque[f][d] - s.truth.tau[f][d]);
                let b = m.dof_body[d];
                (peak >= 10.0).then(|| {
                    (
                        e / peak,
                        format!(
                            "{}[{}] (peak {peak:.0} N·m)",
                            m.joint_name[b],
                            d - m.dof_adr[b]
                        ),
                    )
                })
            })
            .collect();
        torques.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut angles: Vec<(f64, String)> = Vec::new();
        for b in 0..m.nbody {
            let a = m.qpos_adr[b];
            match m.joint_kind[b] {
                JointKind::Hinge if !m.joint_name[b].starts_with("mtp") => {
                    let e = rms(&|f| r.qpos[f][a] - s.truth.qpos[f][a]);
                    angles.push((e.to_degrees(), m.joint_name[b].clone()));
                }
                JointKind::Ball => {
                    let quat = |q: &[f64]| {
                        UnitQuaternion::from_quaternion(Quaternion::new(
                            q[a],
                            q[a + 1],
                            q[a + 2],
                            q[a + 3],
                        ))
                    };
                    for c in &m.ball_coordinates[b] {
                        let e = rms(&|f| {
                            (quat(&s.truth.qpos[f]).inverse() * quat(&r.qpos[f]))
                                .scaled_axis()
                                .dot(&Vector3::from(c.axis))
                        });
                        angles.push((e.to_degrees(), c.name.clone()));
                    }
                }
                _ => {}
            }
        }
        angles.sort_by(|a, b| b.0.total_cmp(&a.0));
        let list = |v: &[(f64, String)], scale: f64, unit: &str, over: f64| {
            v.iter()
                .filter(|(e, _)| *e >= over)
                .map(|(e, name)| format!("{name} {:.1}{unit}", e * scale))
                .collect::<Vec<_>>()
                .join(", ")
        };
        println!(
            "{motion:?} at {cutoff_hz} Hz: markers {:.2} / {:.2} mm\n  torques over 5 % of their peak ({} of {}): {}\n  coordinates over 1° ({} of {}): {}",
            r.summary.rms_mm,
            r.summary.max_mm,
            torques.iter().filter(|t| t.0 >= 0.05).count(),
            torques.len(),
            list(&torques, 100.0, " %", 0.05),
            angles.iter().filter(|t| t.0 >= 1.0).count(),
            angles.len(),
            list(&angles, 1.0, "°", 1.0),
        );
        println!(
            "  worst torques: {}; worst coordinate: {}",
            list(&torques[..torques.len().min(3)], 100.0, " %", 0.0),
            list(&angles[..angles.len().min(1)], 1.0, "°", 0.0),
        );
    }
    Ok(())
}
