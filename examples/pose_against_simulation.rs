//! Where a reconstruction's markers are far off, could the model have been there? For each
//! chosen frame: the simulated pose's marker errors, then those of a per-frame least-squares
//! pose solve (every tracked marker, weight 1) started from it, with the hinges' ranges
//! widened by the joint limits' backstop as the simulation's are, and the joints that differ
//! most between the two. Numbers for docs/decisions.md (pitch_obp's wrist at release).
//!
//! `cargo run --release --example pose_against_simulation -- TRIAL.c3d [STATIC.c3d]
//! [weights=W1,W2,…] FIRST:LAST:STEP MARKER…`, e.g. `… ../shared/c3d/pitch_obp.c3d 470:560:6
//! RWRA RWRB RFIN RELB RFRM RSHO`. `weights=`: the pose solve's weight per marker level
//! (the last reused below; default 1 for all), e.g. `weights=1e4,1e2,1` for a solve close to
//! the controller's strict priorities. `coords=NAME,…` (after the markers, e.g.
//! `coords=pro_sup_r,wrist_flex_r,shoulder_prot_r`): those coordinates (°), simulated / solved,
//! on a second line per frame (a ball joint's in the representation nearer its ranges).

use markerspace::c3d;
use markerspace::dynamics::ik::solve_pose;
use markerspace::dynamics::{self, Data};
use markerspace::model::{ball_angles, ball_angles_in_ranges, JointKind};
use markerspace::reconstruct::{frame_targets, reconstruct, Settings};
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: pose_against_simulation TRIAL.c3d [STATIC.c3d] [weights=W1,W2,…] FIRST:LAST:STEP MARKER…";
    let trial = c3d::read(&std::fs::read(args.first().ok_or(usage)?)?)?;
    let (static_trial, rest) = match args.get(1) {
        Some(p) if p.ends_with(".c3d") => (Some(c3d::read(&std::fs::read(p)?)?), &args[2..]),
        _ => (None, &args[1..]),
    };
    let (weights, rest): (Vec<f64>, &[String]) = match rest.first() {
        Some(w) if w.starts_with("weights=") => (
            w["weights=".len()..]
                .split(',')
                .map(str::parse)
                .collect::<Result<_, _>>()?,
            &rest[1..],
        ),
        _ => (vec![1.0], rest),
    };
    if weights.is_empty() || weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
        return Err("weights: positive numbers, one per marker level".into());
    }
    let range: Vec<usize> = rest
        .first()
        .ok_or(usage)?
        .split(':')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let [first, last, step] = range[..] else {
        return Err(usage.into());
    };
    // `spine=rigid|auto|thoracic` anywhere after the trial: the model's trunk.
    let mut settings = Settings::default();
    if let Some(sp) = args.iter().find_map(|a| a.strip_prefix("spine=")) {
        settings.spine = markerspace::model::scale::Spine::parse(sp)?;
    }
    let rest: Vec<String> = rest
        .iter()
        .filter(|a| !a.starts_with("spine="))
        .cloned()
        .collect();
    let rest = &rest[..];
    let r = reconstruct(
        &trial,
        static_trial.as_ref(),
        &settings,
        &mut |_, _| true,
        &|| 0.0,
    )?;
    let (m, t) = (&r.model, &r.trajectories);
    let n = t.labels.len();
    // (model marker, trajectory point) of each chosen marker.
    let coords: Vec<String> = rest[1..]
        .iter()
        .find_map(|a| a.strip_prefix("coords="))
        .map(|c| c.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    let rest: Vec<String> = rest
        .iter()
        .filter(|a| !a.starts_with("coords="))
        .cloned()
        .collect();
    // (body, axis) of each chosen coordinate: a hinge's joint name, or a ball joint's
    // coordinate name.
    let coord_at: Vec<(usize, usize)> = coords
        .iter()
        .map(|name| {
            (0..m.nbody)
                .find_map(|b| {
                    if m.joint_name[b] == *name && m.joint_kind[b] == JointKind::Hinge {
                        return Some((b, 0));
                    }
                    m.ball_coordinates[b]
                        .iter()
                        .position(|c| c.name == *name)
                        .map(|k| (b, k))
                })
                .ok_or_else(|| format!("{name} is not a coordinate of the model"))
        })
        .collect::<Result<_, _>>()?;
    let coordinate = |q: &[f64], (b, k): (usize, usize)| -> f64 {
        let a = m.qpos_adr[b];
        if m.joint_kind[b] == JointKind::Hinge {
            q[a].to_degrees()
        } else {
            let quat = [q[a], q[a + 1], q[a + 2], q[a + 3]];
            let coords = &m.ball_coordinates[b];
            ball_angles_in_ranges(coords, ball_angles(coords, quat)).0[k].to_degrees()
        }
    };
    let chosen: Vec<(usize, usize)> = rest[1..]
        .iter()
        .map(|name| {
            r.tracked
                .iter()
                .find(|&&(mk, _, _)| m.marker_name[mk] == *name)
                .map(|&(mk, p, _)| (mk, p))
                .ok_or_else(|| format!("{name} is not a tracked marker"))
        })
        .collect::<Result<_, _>>()?;
    println!(
        "frame: errors (mm) of {} — simulated | per-frame pose solve",
        rest[1..].join(" ")
    );
    // The solve gets the simulation's freedom: the hinges' ranges widened by the joint
    // limits' backstop (a coordinate may go that far past its range), where the solve keeps
    // the ranges themselves.
    let mut wide = m.clone();
    let margin = markerspace::control::BACKSTOP_MARGIN.abs();
    for (b, range) in wide.joint_range.iter_mut().enumerate() {
        if let (JointKind::Hinge, Some([lo, hi])) = (m.joint_kind[b], range.as_mut()) {
            *lo -= margin;
            *hi += margin;
        }
    }
    let mut data = Data::new(m);
    for f in (first..=last.min(r.qpos.len().saturating_sub(1))).step_by(step.max(1)) {
        let errors = |data: &mut Data| -> String {
            dynamics::kinematics(m, data);
            chosen
                .iter()
                .map(|&(mk, p)| {
                    if t.is_valid(f, p) {
                        let e = data.marker_pos[mk] - Vector3::from(t.pos[f * n + p]);
                        format!("{:5.0}", e.norm() * 1000.0)
                    } else {
                        "    -".to_string()
                    }
                })
                .collect()
        };
        let mut targets = frame_targets(&r.tracked, t, f);
        for tg in &mut targets {
            let level = r
                .tracked
                .iter()
                .find(|&&(mk, _, _)| mk == tg.marker)
                .map_or(0, |&(_, _, l)| l);
            tg.weight = weights[level.min(weights.len() - 1)];
        }
        data.qpos.copy_from_slice(&r.qpos[f]);
        let simulated = errors(&mut data);
        solve_pose(&wide, &mut data, &targets, 300, 1e-6);
        let solved = errors(&mut data);
        let mut d = vec![0.0; m.nv];
        markerspace::control::configuration_difference(m, &data.qpos, &r.qpos[f], &mut d);
        let mut joints: Vec<(f64, String)> = (6..m.nv)
            .map(|k| {
                let b = m.dof_body[k];
                let name = format!("{}[{}]", m.joint_name[b], k - m.dof_adr[b]);
                (d[k].to_degrees(), name)
            })
            .collect();
        joints.sort_by(|a, b| b.0.abs().total_cmp(&a.0.abs()));
        let joints: Vec<String> = joints[..3]
            .iter()
            .map(|(x, name)| format!("{name} {x:+.0}°"))
            .collect();
        println!(
            "{}: {simulated} | {solved}   solve − simulated: {}",
            t.first_frame as usize + f,
            joints.join(", ")
        );
        if !coord_at.is_empty() {
            let values: Vec<String> = coords
                .iter()
                .zip(&coord_at)
                .map(|(name, &c)| {
                    format!(
                        "{name} {:.0}° / {:.0}°",
                        coordinate(&r.qpos[f], c),
                        coordinate(&data.qpos, c)
                    )
                })
                .collect();
            println!("    simulated / solved: {}", values.join(", "));
        }
    }
    Ok(())
}
