//! MJCF export: bodies with their inertials, joints (free, ball, hinge with ranges), marker
//! sites of the same names, and capsules between joint centres for viewing (without mass or
//! contacts), so MuJoCo and Pinocchio users can load any (scaled) model.

use super::{JointKind, Model};
use std::fmt::Write;

fn v3(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.10}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn xml_name(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The model as an MJCF document, with `gravity` (m/s², world) in its options.
pub fn to_mjcf(model: &Model, gravity: [f64; 3]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, r#"<mujoco model="{}">"#, xml_name(&model.name));
    let _ = writeln!(out, r#"  <compiler angle="radian" autolimits="true"/>"#);
    let _ = writeln!(
        out,
        r#"  <option gravity="{}" timestep="0.001" integrator="RK4"/>"#,
        v3(&gravity)
    );
    let _ = writeln!(
        out,
        r#"  <default><geom contype="0" conaffinity="0" rgba="0.75 0.78 0.82 1"/><site size="0.008" rgba="0.1 0.4 0.9 1"/></default>"#
    );
    let _ = writeln!(out, "  <worldbody>");
    write_body(model, 0, 2, &mut out);
    let _ = writeln!(out, "  </worldbody>");
    let _ = writeln!(out, "</mujoco>");
    out
}

fn write_body(model: &Model, b: usize, depth: usize, out: &mut String) {
    let pad = "  ".repeat(depth);
    let desc = &model.description.bodies[b];
    let quat = if model.body_parent[b].is_none() {
        desc.quat
            .map(|q| format!(r#" quat="{}""#, v3(&q)))
            .unwrap_or_default()
    } else {
        String::new()
    };
    let _ = writeln!(
        out,
        r#"{pad}<body name="{}" pos="{}"{quat}>"#,
        xml_name(&model.body_name[b]),
        v3(model.body_pos[b].as_slice())
    );
    let jn = xml_name(&model.joint_name[b]);
    match model.joint_kind[b] {
        JointKind::Free => {
            let _ = writeln!(out, r#"{pad}  <freejoint name="{jn}"/>"#);
        }
        JointKind::Ball => {
            let _ = writeln!(
                out,
                r#"{pad}  <joint name="{jn}" type="ball" limited="false"/>"#
            );
        }
        JointKind::Hinge => {
            let r = model.joint_range[b].unwrap_or([-std::f64::consts::PI, std::f64::consts::PI]);
            let reference = match model.joint_ref[b] {
                0.0 => String::new(),
                x => format!(r#" ref="{x}""#),
            };
            let _ = writeln!(
                out,
                r#"{pad}  <joint name="{jn}" type="hinge" axis="{}" range="{}"{reference}/>"#,
                v3(model.joint_axis[b].as_slice()),
                v3(&r)
            );
        }
    }
    let i = model.body_inertia[b];
    let _ = writeln!(
        out,
        r#"{pad}  <inertial pos="{}" mass="{:.10}" fullinertia="{}"/>"#,
        v3(model.body_com[b].as_slice()),
        model.body_mass[b],
        v3(&[
            i[(0, 0)],
            i[(1, 1)],
            i[(2, 2)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 2)]
        ])
    );
    let children: Vec<usize> = (0..model.nbody)
        .filter(|&c| model.body_parent[c] == Some(b))
        .collect();
    for &c in &children {
        let p = model.body_pos[c];
        if p.norm() > 1e-6 {
            let _ = writeln!(
                out,
                r#"{pad}  <geom type="capsule" size="0.02" fromto="0 0 0 {}" mass="0"/>"#,
                v3(p.as_slice())
            );
        }
    }
    if children.is_empty() {
        let _ = writeln!(
            out,
            r#"{pad}  <geom type="sphere" size="0.025" pos="{}" mass="0"/>"#,
            v3(model.body_com[b].as_slice())
        );
    }
    for m in 0..model.marker_name.len() {
        if model.marker_body[m] == b {
            let _ = writeln!(
                out,
                r#"{pad}  <site name="{}" pos="{}"/>"#,
                xml_name(&model.marker_name[m]),
                v3(model.marker_pos[m].as_slice())
            );
        }
    }
    for c in children {
        write_body(model, c, depth + 1, out);
    }
    let _ = writeln!(out, "{pad}</body>");
}
