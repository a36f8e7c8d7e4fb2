//! Which markers' low-pass distorts which torque: the exact synthetic gait (seed 4, no noise,
//! no gaps) with one group of markers low-passed at HZ before the pipeline (4th-order
//! zero-lag Butterworth on the raw samples; the pipeline's own 15 Hz then changes them
//! little), and the RMS error of the trunk's axial moment and the right hip's rotation moment
//! against the truth's inverse dynamics. Numbers for
//! docs/decisions.md (session 13, residual analysis).
//!
//! `cargo run --release --example lowpass_groups -- 4 FHD,BHD ASI,PSI,SACR C7,T10,CLAV,STRN,RBAK`
//! (a group is comma-separated label endings; `none` filters nothing).

use markerspace::c3d;
use markerspace::reconstruct::{reconstruct, Settings};
use markerspace::signal::butterworth::Butterworth;
use markerspace::synth::{synthesize, Motion, SynthSpec};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(hz) = args.first().and_then(|a| a.parse::<f64>().ok()) else {
        return Err("usage: lowpass_groups HZ GROUP…".into());
    };
    let s = synthesize(&SynthSpec {
        motion: Motion::Gait,
        seed: 4,
        ..SynthSpec::default()
    })?;
    let exact = c3d::read(&c3d::write(&s.trial)?)?;
    let st = c3d::read(&c3d::write(&s.static_trial)?)?;
    let bw = Butterworth::low_pass(2, hz, exact.points.rate)?;
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    for group in &args[1..] {
        let ends: Vec<&str> = group.split(',').filter(|g| *g != "none").collect();
        let mut trial = exact.clone();
        let (n, frames) = (trial.points.labels.len(), trial.points.frames);
        for p in 0..n {
            if !ends.iter().any(|g| trial.points.labels[p].ends_with(g)) {
                continue;
            }
            for k in 0..3 {
                let x: Vec<f64> = (0..frames)
                    .map(|f| f64::from(trial.points.xyz[f * n + p][k]))
                    .collect();
                for (f, y) in bw.filtfilt(&x)?.into_iter().enumerate() {
                    trial.points.xyz[f * n + p][k] = y as f32;
                }
            }
        }
        let r = reconstruct(
            &trial,
            Some(&st),
            &Settings::default(),
            &mut |_, _| true,
            &|| 0.0,
        )?;
        let m = &r.model;
        let mut line = format!("{group} at {hz} Hz:");
        for (name, k) in [("lumbar", 2usize), ("hip_r", 2)] {
            let b = (0..m.nbody)
                .find(|&b| m.joint_name[b] == name)
                .ok_or("no such joint")?;
            let d = m.dof_adr[b] + k;
            let err: Vec<f64> = (0..r.torque.len())
                .map(|f| r.torque[f][d] - s.truth.tau[f][d])
                .collect();
            let peak = s.truth.tau.iter().map(|t| t[d].abs()).fold(0.0, f64::max);
            // Away from the trial's ends, where the filter's edge transients sit.
            let edge = (0.3 * r.summary.frames as f64 / r.summary.duration_s) as usize;
            let inner = &err[edge.min(err.len())..err.len().saturating_sub(edge)];
            line += &format!(
                "  {name}[{k}] {:.2} N·m ({:.0} % of its peak; {:.2} without the first and last 0.3 s)",
                rms(&err),
                100.0 * rms(&err) / peak,
                rms(inner)
            );
        }
        println!("{line}");
    }
    Ok(())
}
