//! Synthetic captures with ground truth: the default model driven through a smooth scripted
//! motion (a maximum-velocity left-handed overhand throw like the seed paper's, a walk, a
//! reach), its Plug-in Gait markers written at 120 Hz as a C3D (with noise and gaps on
//! request), a static trial of the same subject facing another direction, and the truth: q,
//! q̇, q̈ and the inverse-dynamics generalised forces of every frame.
//!
//! Each coordinate follows a natural cubic spline through keyframes (C², so accelerations are
//! continuous); q̇ and q̈ are central differences of the exact q(t) at 0.1 ms (body-frame
//! angular velocity for quaternion joints), accurate to ~1e-6 of their range.

use crate::c3d::{Analog, C3d, Points};
use crate::dynamics::{self, Data};
use crate::model::default::{build, Dimensions, Subject, Variant};
use crate::model::deleva::Sex;
use crate::model::{ball_quat, JointKind, Model, ModelDescription};
use crate::signal::gaps::NaturalSpline;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

/// Which motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// Left-handed overhand throw at maximum velocity (2.5 s).
    Throw,
    /// Level walking at 1.2 m/s (2.2 s, two strides).
    Gait,
    /// Standing reach forward and up with the right hand (2.0 s).
    Reach,
}

/// What to synthesise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthSpec {
    /// The motion.
    pub motion: Motion,
    /// Gaussian marker noise (mm, per coordinate).
    pub noise_mm: f64,
    /// Number of gaps (3 to 8 frames each, random markers).
    pub gaps: usize,
    /// Random seed (noise, gaps).
    pub seed: u64,
    /// Frame rate (Hz).
    pub rate: f64,
    /// Trial length (s); `None`: the motion's own (throw 2.5 s, gait 2.2 s, reach 2.0 s).
    /// Longer trials repeat the motion, returning to its first pose in 1 s between
    /// repetitions (a pitcher stepping back to the mound).
    pub duration_s: Option<f64>,
    /// The truth's trunk bends at a thoracic joint too
    /// ([`crate::model::default::Dimensions::thoracic_joint`]); the throw's thoracic
    /// channels then move it.
    pub thoracic: bool,
}

impl Default for SynthSpec {
    fn default() -> Self {
        SynthSpec {
            motion: Motion::Throw,
            noise_mm: 0.0,
            gaps: 0,
            seed: 1,
            rate: 120.0,
            duration_s: None,
            thoracic: false,
        }
    }
}

/// Ground truth per frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Truth {
    /// Frame rate (Hz).
    pub rate: f64,
    /// Times (s) of the frames.
    pub time: Vec<f64>,
    /// qpos per frame (MuJoCo layout of the model).
    pub qpos: Vec<Vec<f64>>,
    /// qvel per frame.
    pub qvel: Vec<Vec<f64>>,
    /// qacc per frame.
    pub qacc: Vec<Vec<f64>>,
    /// Inverse-dynamics generalised forces per frame (no external forces: the root's six
    /// are the residual wrench).
    pub tau: Vec<Vec<f64>>,
    /// Subject the model was built for.
    pub mass_kg: f64,
    /// Height (m).
    pub height_m: f64,
}

/// A synthetic trial.
#[derive(Debug, Clone)]
pub struct Synthetic {
    /// The motion trial.
    pub trial: C3d,
    /// A 2 s static trial of the same subject (facing lab −Y, the motion faces +X).
    pub static_trial: C3d,
    /// The truth.
    pub truth: Truth,
    /// The model that generated it (markers at their true positions).
    pub model: ModelDescription,
}

/// Keyframed channels: name → (degrees or metres at the key times).
struct Script {
    times: Vec<f64>,
    channels: Vec<(&'static str, Vec<f64>)>,
    duration: f64,
    subject: Subject,
}

fn throw_script() -> Script {
    let times = vec![0.0, 0.5, 0.9, 1.2, 1.45, 1.6, 1.65, 1.7, 1.82, 2.1, 2.5];
    let c = |n: &'static str, v: &[f64]| (n, v.to_vec());
    Script {
        times,
        duration: 2.5,
        subject: Subject {
            mass_kg: 60.0,
            height_m: 1.70,
            sex: Sex::Female,
        },
        channels: vec![
            c(
                "root_x",
                &[0.0, 0.0, 0.2, 0.75, 0.85, 0.9, 0.92, 0.95, 1.0, 1.05, 1.05],
            ),
            c(
                "root_z",
                &[
                    0.91, 0.93, 0.88, 0.83, 0.82, 0.82, 0.83, 0.84, 0.83, 0.80, 0.86,
                ],
            ),
            c(
                "yaw",
                &[
                    90.0, 100.0, 85.0, 60.0, 35.0, 20.0, 10.0, 0.0, -15.0, -25.0, -25.0,
                ],
            ),
            c(
                "tilt",
                &[
                    0.0, 0.0, 5.0, 10.0, 15.0, 15.0, 15.0, 15.0, 20.0, 20.0, 10.0,
                ],
            ),
            c(
                "lumbar_extension",
                &[
                    0.0, 5.0, 10.0, 10.0, 15.0, 15.0, 5.0, -10.0, -30.0, -35.0, -15.0,
                ],
            ),
            c(
                "lumbar_rotation",
                &[
                    0.0, 10.0, 20.0, 30.0, 30.0, 20.0, 5.0, -15.0, -30.0, -35.0, -25.0,
                ],
            ),
            c(
                "lumbar_bending",
                &[
                    0.0, 0.0, 0.0, 0.0, -10.0, -15.0, -20.0, -25.0, -20.0, -10.0, 0.0,
                ],
            ),
            // Only where the truth has a thoracic joint (`SynthSpec::thoracic`): the trunk's
            // flexion and side bend shared with the thoracic spine.
            c(
                "thoracic_extension",
                &[
                    0.0, 5.0, 10.0, 10.0, 10.0, 5.0, 0.0, -10.0, -20.0, -25.0, -10.0,
                ],
            ),
            c(
                "thoracic_bending",
                &[
                    0.0, 0.0, 0.0, 5.0, -5.0, -10.0, -15.0, -15.0, -10.0, -5.0, 0.0,
                ],
            ),
            c(
                "shoulder_elev_l",
                &[0.0, 5.0, 10.0, 15.0, 20.0, 20.0, 18.0, 15.0, 10.0, 5.0, 0.0],
            ),
            c(
                "shoulder_prot_l",
                &[
                    0.0, -10.0, -20.0, -25.0, -28.0, -28.0, -10.0, 15.0, 25.0, 20.0, 5.0,
                ],
            ),
            c(
                "arm_flex_l",
                &[
                    0.0, -10.0, -20.0, -10.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 20.0,
                ],
            ),
            c(
                "arm_add_l",
                &[
                    -10.0, -30.0, -70.0, -90.0, -95.0, -95.0, -95.0, -90.0, -70.0, -40.0, -20.0,
                ],
            ),
            c(
                "arm_rot_l",
                &[
                    0.0, -10.0, -40.0, -80.0, -130.0, -150.0, -135.0, -95.0, -10.0, 30.0, 20.0,
                ],
            ),
            c(
                "elbow_flex_l",
                &[
                    20.0, 40.0, 80.0, 90.0, 100.0, 100.0, 90.0, 60.0, 30.0, 50.0, 40.0,
                ],
            ),
            c(
                "pro_sup_l",
                &[0.0, 0.0, 0.0, 20.0, 0.0, -20.0, 0.0, 40.0, 60.0, 40.0, 20.0],
            ),
            c(
                "wrist_flex_l",
                &[
                    0.0, -10.0, -20.0, -30.0, -40.0, -50.0, -30.0, 20.0, 30.0, 20.0, 10.0,
                ],
            ),
            c(
                "arm_flex_r",
                &[
                    0.0, 30.0, 60.0, 70.0, 60.0, 40.0, 20.0, -10.0, -30.0, -20.0, 0.0,
                ],
            ),
            c(
                "arm_add_r",
                &[
                    -10.0, -40.0, -60.0, -60.0, -40.0, -20.0, -15.0, -5.0, 0.0, -10.0, -10.0,
                ],
            ),
            c(
                "elbow_flex_r",
                &[
                    20.0, 60.0, 70.0, 70.0, 80.0, 90.0, 95.0, 100.0, 100.0, 80.0, 40.0,
                ],
            ),
            c(
                "hip_flexion_r",
                &[
                    0.0, 80.0, 60.0, 40.0, 40.0, 40.0, 45.0, 50.0, 55.0, 55.0, 30.0,
                ],
            ),
            c(
                "hip_adduction_r",
                &[
                    0.0, 10.0, -10.0, -20.0, -15.0, -10.0, -5.0, 0.0, 0.0, 0.0, 0.0,
                ],
            ),
            c(
                "hip_rotation_r",
                &[
                    0.0, 0.0, 10.0, 20.0, 15.0, 10.0, 5.0, -10.0, -15.0, -15.0, 0.0,
                ],
            ),
            c(
                "knee_angle_r",
                &[
                    5.0, 90.0, 40.0, 30.0, 35.0, 35.0, 30.0, 25.0, 20.0, 20.0, 15.0,
                ],
            ),
            c(
                "ankle_angle_r",
                &[0.0, -20.0, -10.0, 5.0, 10.0, 10.0, 5.0, 0.0, 0.0, 0.0, 0.0],
            ),
            c(
                "hip_flexion_l",
                &[
                    0.0, 0.0, 10.0, 10.0, 0.0, -10.0, -20.0, -30.0, -10.0, 20.0, 10.0,
                ],
            ),
            c(
                "hip_rotation_l",
                &[0.0, 0.0, 10.0, 20.0, 30.0, 30.0, 20.0, 0.0, -10.0, 0.0, 0.0],
            ),
            c(
                "knee_angle_l",
                &[
                    5.0, 10.0, 25.0, 35.0, 35.0, 30.0, 25.0, 20.0, 40.0, 70.0, 20.0,
                ],
            ),
            c(
                "ankle_angle_l",
                &[
                    0.0, 0.0, 10.0, 15.0, 15.0, 10.0, 0.0, -20.0, -30.0, -10.0, 0.0,
                ],
            ),
            c(
                "mtp_angle_l",
                &[0.0, 0.0, 0.0, 10.0, 20.0, 30.0, 30.0, 20.0, 10.0, 0.0, 0.0],
            ),
            c(
                "neck_rotation",
                &[
                    -60.0, -65.0, -60.0, -40.0, -25.0, -15.0, -10.0, 0.0, 10.0, 15.0, 15.0,
                ],
            ),
        ],
    }
}

fn gait_script() -> Script {
    // Two strides of a 1.1 s cycle, harmonic approximations of normal gait kinematics, keyed
    // from 0.5 s before the trial to 0.5 s after it: the trial is a window into a walk, so
    // its first and last frames move as a walk does there (a natural spline's ends have no
    // acceleration, which no trial cut from a walk has).
    let times: Vec<f64> = (-5..=27).map(|k| k as f64 * 0.1).collect();
    let w = 2.0 * std::f64::consts::PI / 1.1;
    let ch = |f: &dyn Fn(f64) -> f64| times.iter().map(|&t| f(t)).collect::<Vec<f64>>();
    let leg = |phase: f64| {
        let hip = move |t: f64| 15.0 + 22.0 * (w * t + phase).cos();
        let knee = move |t: f64| {
            30.0 - 28.0 * (w * t + phase - 1.2).cos() + 10.0 * (2.0 * (w * t + phase)).cos()
        };
        let ankle = move |t: f64| 2.0 + 10.0 * (w * t + phase + 1.5).sin();
        (hip, knee, ankle)
    };
    let (hr, kr, ar) = leg(0.0);
    let (hl, kl, al) = leg(std::f64::consts::PI);
    Script {
        duration: 2.2,
        subject: Subject::default(),
        channels: vec![
            ("root_x", ch(&|t| 1.2 * t)),
            ("root_z", ch(&|t| 0.95 + 0.02 * (2.0 * w * t).cos())),
            ("yaw", ch(&|t| 4.0 * (w * t).sin())),
            ("tilt", ch(&|_| 8.0)),
            ("hip_flexion_r", ch(&hr)),
            ("knee_angle_r", ch(&kr)),
            ("ankle_angle_r", ch(&ar)),
            ("hip_flexion_l", ch(&hl)),
            ("knee_angle_l", ch(&kl)),
            ("ankle_angle_l", ch(&al)),
            ("arm_flex_r", ch(&|t| -15.0 * (w * t).cos())),
            ("arm_flex_l", ch(&|t| 15.0 * (w * t).cos())),
            ("arm_add_r", ch(&|_| -8.0)),
            ("arm_add_l", ch(&|_| -8.0)),
            ("elbow_flex_r", ch(&|t| 25.0 - 10.0 * (w * t).cos())),
            ("elbow_flex_l", ch(&|t| 25.0 + 10.0 * (w * t).cos())),
            ("lumbar_rotation", ch(&|t| 5.0 * (w * t).sin())),
        ],
        times,
    }
}

fn reach_script() -> Script {
    let times = vec![0.0, 0.5, 1.0, 1.5, 2.0];
    let c = |n: &'static str, v: &[f64]| (n, v.to_vec());
    Script {
        times,
        duration: 2.0,
        subject: Subject::default(),
        channels: vec![
            c("root_z", &[0.95, 0.95, 0.95, 0.95, 0.95]),
            c("lumbar_extension", &[0.0, -5.0, -10.0, -5.0, 0.0]),
            c("shoulder_elev_r", &[0.0, 5.0, 15.0, 5.0, 0.0]),
            c("shoulder_prot_r", &[0.0, 10.0, 20.0, 10.0, 0.0]),
            c("arm_flex_r", &[5.0, 50.0, 110.0, 50.0, 5.0]),
            c("arm_add_r", &[-10.0, -15.0, -20.0, -15.0, -10.0]),
            c("elbow_flex_r", &[30.0, 60.0, 10.0, 60.0, 30.0]),
            c("wrist_flex_r", &[0.0, 10.0, -20.0, 10.0, 0.0]),
            c("arm_add_l", &[-10.0, -10.0, -10.0, -10.0, -10.0]),
            c("elbow_flex_l", &[15.0, 15.0, 15.0, 15.0, 15.0]),
        ],
    }
}

/// Evaluate a script's channels at time t (degrees → radians for angles): each channel's
/// spline solved once.
struct Evaluator {
    channels: Vec<(&'static str, NaturalSpline)>,
}

impl Evaluator {
    fn new(script: &Script) -> Evaluator {
        Evaluator {
            channels: script
                .channels
                .iter()
                .map(|(n, v)| (*n, NaturalSpline::new(&script.times, v)))
                .collect(),
        }
    }

    fn value(&self, name: &str, t: f64) -> Option<f64> {
        let (n, s) = self.channels.iter().find(|(n, _)| *n == name)?;
        let x = s.eval(t);
        Some(
            if n.starts_with("root_x") || n.starts_with("root_y") || n.starts_with("root_z") {
                x
            } else {
                x.to_radians()
            },
        )
    }
}

fn qpos_at(model: &Model, ev: &Evaluator, t: f64, out: &mut [f64]) {
    let get = |n: &str| ev.value(n, t).unwrap_or(0.0);
    out.copy_from_slice(&model.neutral_qpos());
    // Root: lab Z up; the model's Y (superior) up by +90° about X, then heading about Z,
    // then pelvis tilt (about the model's Z) and list (X).
    let base = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), get("yaw"));
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), get("tilt"));
    let list = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), get("list"));
    let r = yaw * base * tilt * list;
    let x = ev.value("root_x", t).unwrap_or(0.0);
    let y = ev.value("root_y", t).unwrap_or(0.0);
    let z = ev.value("root_z", t).unwrap_or(model.body_pos[0].z);
    out[0..3].copy_from_slice(&[x, y, z]);
    let c = r.into_inner().coords;
    out[3..7].copy_from_slice(&[c.w, c.x, c.y, c.z]);
    for b in 1..model.nbody {
        let a = model.qpos_adr[b];
        match model.joint_kind[b] {
            JointKind::Hinge => out[a] = get(&model.joint_name[b]),
            JointKind::Ball => {
                let coords = &model.ball_coordinates[b];
                let angles = [0, 1, 2].map(|k| coords.get(k).map_or(0.0, |c| get(&c.name)));
                out[a..a + 4].copy_from_slice(&ball_quat(coords, angles));
            }
            JointKind::Free => {}
        }
    }
}

/// q̇ at t by central differences of q(t) (body-frame ω for quaternions).
fn qvel_at(model: &Model, ev: &Evaluator, t: f64, h: f64, out: &mut [f64]) {
    let mut a = vec![0.0; model.nq];
    let mut b = vec![0.0; model.nq];
    qpos_at(model, ev, t - h, &mut a);
    qpos_at(model, ev, t + h, &mut b);
    let rel = |qa: &[f64], qb: &[f64]| {
        let ua =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qa[0], qa[1], qa[2], qa[3]));
        let ub =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qb[0], qb[1], qb[2], qb[3]));
        (ua.inverse() * ub).scaled_axis() / (2.0 * h)
    };
    for body in 0..model.nbody {
        let (qa, d) = (model.qpos_adr[body], model.dof_adr[body]);
        match model.joint_kind[body] {
            JointKind::Free => {
                for k in 0..3 {
                    out[d + k] = (b[qa + k] - a[qa + k]) / (2.0 * h);
                }
                // The mid-point frame's ω: the relative rotation over 2h, in the body frame.
                let w = rel(&a[qa + 3..qa + 7], &b[qa + 3..qa + 7]);
                out[d + 3..d + 6].copy_from_slice(w.as_slice());
            }
            JointKind::Ball => {
                let w = rel(&a[qa..qa + 4], &b[qa..qa + 4]);
                out[d..d + 3].copy_from_slice(w.as_slice());
            }
            JointKind::Hinge => out[d] = (b[qa] - a[qa]) / (2.0 * h),
        }
    }
}

struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[allow(clippy::too_many_arguments)]
fn capture(
    model: &Model,
    labels: &[String],
    frames: usize,
    rate: f64,
    mut qpos: impl FnMut(usize, &mut [f64]),
    noise_mm: f64,
    gaps: usize,
    rng: &mut Rng,
) -> C3d {
    let n = labels.len();
    let mut data = Data::new(model);
    let mut xyz = Vec::with_capacity(frames * n);
    let mut q = vec![0.0; model.nq];
    for f in 0..frames {
        qpos(f, &mut q);
        data.qpos.copy_from_slice(&q);
        dynamics::kinematics(model, &mut data);
        for p in &data.marker_pos {
            let noisy = [0, 1, 2].map(|k| (p[k] * 1000.0 + noise_mm * rng.normal()) as f32);
            xyz.push(noisy);
        }
    }
    let mut residual = vec![1.0f32; frames * n];
    for _ in 0..gaps {
        let marker = (rng.uniform() * n as f64) as usize % n;
        let len = 3 + (rng.uniform() * 6.0) as usize;
        let start = 2 + (rng.uniform() * (frames.saturating_sub(len + 4)) as f64) as usize;
        for f in start..(start + len).min(frames) {
            residual[f * n + marker] = -1.0;
            xyz[f * n + marker] = [0.0; 3];
        }
    }
    let mut points = Points::from_samples(labels.to_vec(), "mm", rate, frames, xyz, residual);
    points.scale = -0.1;
    points.x_screen = Some("+X".into());
    points.y_screen = Some("+Z".into());
    C3d::new(points, Analog::none(rate))
}

/// An occlusion: the markers `labels` missing from frame `frames.start` to the one before
/// `frames.end` (a limb hidden behind the body, a subject walking out of view), as a C3D
/// marks them (residual −1, coordinates 0). An unknown label or a span outside the trial
/// is an error naming it.
pub fn occlude(
    points: &mut Points,
    labels: &[&str],
    frames: std::ops::Range<usize>,
) -> Result<(), String> {
    if frames.start >= frames.end || frames.end > points.frames {
        return Err(format!(
            "frames {}..{}: expected a span within the trial's {} frames",
            frames.start, frames.end, points.frames
        ));
    }
    let n = points.count();
    for label in labels {
        let k = points.index_of(label).ok_or_else(|| {
            format!(
                "no marker '{label}' to hide (the trial has {})",
                points.labels.join(", ")
            )
        })?;
        for f in frames.clone() {
            points.residual[f * n + k] = -1.0;
            points.xyz[f * n + k] = [0.0; 3];
        }
    }
    Ok(())
}

/// The script repeated to `duration` (s): after each repetition every channel returns to its
/// first key in 1 s, then the keys repeat. A duration within the script cuts it short.
fn repeated(script: Script, duration: f64) -> Script {
    const RECOVERY: f64 = 1.0;
    // Keys outside the script's own span (a window into a longer motion) are left out.
    let keep: Vec<usize> = (0..script.times.len())
        .filter(|&i| (0.0..=script.duration).contains(&script.times[i]))
        .collect();
    let script = Script {
        times: keep.iter().map(|&i| script.times[i]).collect(),
        channels: script
            .channels
            .iter()
            .map(|(n, v)| (*n, keep.iter().map(|&i| v[i]).collect()))
            .collect(),
        ..script
    };
    let cycle = script.duration + RECOVERY;
    let mut times = script.times.clone();
    let mut channels = script.channels.clone();
    let mut start = 0.0;
    while start + script.duration < duration {
        start += cycle;
        // The next repetition's keys; its first is the recovery's end.
        for (i, &t) in script.times.iter().enumerate() {
            times.push(start + t);
            for (c, (_, v)) in channels.iter_mut().enumerate() {
                v.push(script.channels[c].1[i]);
            }
        }
    }
    Script {
        times,
        channels,
        duration,
        subject: script.subject,
    }
}

/// Synthesise a trial, its static trial and the truth.
pub fn synthesize(spec: &SynthSpec) -> Result<Synthetic, String> {
    if !(spec.rate.is_finite() && (10.0..=2000.0).contains(&spec.rate)) {
        return Err(format!("rate {} Hz: expected 10 to 2000", spec.rate));
    }
    if !(spec.noise_mm.is_finite() && (0.0..=50.0).contains(&spec.noise_mm)) {
        return Err(format!("noise {} mm: expected 0 to 50", spec.noise_mm));
    }
    let script = match spec.motion {
        Motion::Throw => throw_script(),
        Motion::Gait => gait_script(),
        Motion::Reach => reach_script(),
    };
    let script = match spec.duration_s {
        None => script,
        Some(d) if d.is_finite() && (0.1..=600.0).contains(&d) => repeated(script, d),
        Some(d) => return Err(format!("duration {d} s: expected 0.1 to 600")),
    };
    let description = {
        let subject = &script.subject;
        let mut dims = Dimensions::from_height(subject.sex, subject.height_m);
        dims.thoracic_joint = spec.thoracic;
        build(Variant::Default, subject, &dims)
    };
    let model = Model::build(&description).map_err(|e| e.to_string())?;
    let frames = (script.duration * spec.rate).round() as usize + 1;
    let h = 1e-4;
    let mut truth = Truth {
        rate: spec.rate,
        time: Vec::new(),
        qpos: Vec::new(),
        qvel: Vec::new(),
        qacc: Vec::new(),
        tau: Vec::new(),
        mass_kg: script.subject.mass_kg,
        height_m: script.subject.height_m,
    };
    let ev = Evaluator::new(&script);
    let mut data = Data::new(&model);
    let (mut q, mut v, mut vp, mut vm) = (
        vec![0.0; model.nq],
        vec![0.0; model.nv],
        vec![0.0; model.nv],
        vec![0.0; model.nv],
    );
    for f in 0..frames {
        let t = f as f64 / spec.rate;
        qpos_at(&model, &ev, t, &mut q);
        qvel_at(&model, &ev, t, h, &mut v);
        qvel_at(&model, &ev, t + h, h, &mut vp);
        qvel_at(&model, &ev, t - h, h, &mut vm);
        let a: Vec<f64> = (0..model.nv).map(|k| (vp[k] - vm[k]) / (2.0 * h)).collect();
        data.qpos.copy_from_slice(&q);
        data.qvel.copy_from_slice(&v);
        dynamics::kinematics(&model, &mut data);
        dynamics::velocities(&model, &mut data);
        dynamics::rnea(&model, &mut data, Some(&a), true);
        truth.time.push(t);
        truth.qpos.push(q.clone());
        truth.qvel.push(v.clone());
        truth.qacc.push(a);
        truth.tau.push(data.qfrc_inverse.clone());
    }
    let mut rng = Rng(spec.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let labels = model.marker_name.clone();
    let trial = capture(
        &model,
        &labels,
        frames,
        spec.rate,
        |f, out| out.copy_from_slice(&truth.qpos[f]),
        spec.noise_mm,
        spec.gaps,
        &mut rng,
    );
    // Static: standing, arms slightly abducted, facing lab −Y (the motion faces +X).
    let static_script = Script {
        times: vec![0.0, 1.0, 2.0],
        duration: 2.0,
        subject: script.subject,
        channels: vec![
            ("yaw", vec![-90.0; 3]),
            ("root_x", vec![0.4; 3]),
            ("root_y", vec![1.0; 3]),
            ("root_z", vec![model.body_pos[0].z; 3]),
            ("arm_add_l", vec![-15.0; 3]),
            ("arm_add_r", vec![-15.0; 3]),
            ("elbow_flex_l", vec![10.0; 3]),
            ("elbow_flex_r", vec![10.0; 3]),
        ],
    };
    let static_frames = (2.0 * spec.rate) as usize;
    let static_ev = Evaluator::new(&static_script);
    let static_trial = capture(
        &model,
        &labels,
        static_frames,
        spec.rate,
        |f, out| qpos_at(&model, &static_ev, f as f64 / spec.rate, out),
        spec.noise_mm,
        0,
        &mut rng,
    );
    let mut trial = trial;
    let mut static_trial = static_trial;
    for c in [&mut trial, &mut static_trial] {
        c.subject.mass_kg = Some(script.subject.mass_kg);
        c.subject.height_m = Some(script.subject.height_m);
        c.subject.sex = Some(script.subject.sex);
        c.parameters.set(
            "PROCESSING",
            "Bodymass",
            vec![],
            crate::c3d::ParamData::Float(vec![script.subject.mass_kg as f32]),
        );
        c.parameters.set(
            "PROCESSING",
            "Height",
            vec![],
            crate::c3d::ParamData::Float(vec![(script.subject.height_m * 1000.0) as f32]),
        );
        // As in Vicon's SUBJECT group: the table the subject's segments were built from.
        let sex = match script.subject.sex {
            Sex::Male => b"M",
            Sex::Female => b"F",
        };
        c.parameters.set(
            "SUBJECT",
            "GENDER",
            vec![1],
            crate::c3d::ParamData::Char(sex.to_vec()),
        );
    }
    Ok(Synthetic {
        trial,
        static_trial,
        truth,
        model: model.description.clone(),
    })
}
