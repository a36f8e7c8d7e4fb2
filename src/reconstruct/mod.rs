//! The reconstruction pipeline: condition the trial, scale the model (static trial, or the
//! trial's first second), map labels, assign marker levels, solve the initial pose, then for
//! every control step interpolate the desired marker trajectories, compute the prioritised
//! marker-space torques and integrate the forward dynamics; detect divergence; report per
//! frame q, q̇, q̈, Γ, model markers and errors, and a summary.

pub mod cycles;
pub mod ground;

use crate::c3d::C3d;
use crate::control::hierarchy::{levels_by_rule, Hierarchy, LevelRule};
use crate::control::{
    formed_structure_holds, marker_space_step_reusing, ControlData, ControlSettings, MarkerTarget,
};
use crate::dynamics::ik::{solve_pose, Target};
use crate::dynamics::{self, Data};
use crate::model::default::Variant;
use crate::model::deleva::Sex;
use crate::model::scale::{
    attach_extra_markers, refine_marker_placement, root_pose_from_pelvis,
    scale_to_static_for_trial, Refinement, ScaleOptions, Scaled, Spine, REFINE_FRAMES,
};

/// Rounds of [`refine_marker_placement`] (pose solves, then placements).
const REFINE_ROUNDS: usize = 3;
/// Weight of the static placement in the refinement, in trial frames.
const REFINE_PRIOR: f64 = 1.0;
/// A marker the refinement moves farther than this (mm) is named in a warning.
const REFINE_WARN_MM: f64 = 15.0;
use crate::model::Model;
use crate::signal::mapping::map_labels;
use crate::signal::rigid::{
    drop_samples_off_their_cluster, off_cluster_warnings, repair_by_segment_distances,
};
use crate::signal::{condition_points, condition_segments, ConditionSpec, Trajectories};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// The singularity-robust cutoff (of the most mobile markers' inverse effective mass) at
/// most, where the model has a thoracic joint.
pub const THORACIC_SINGULAR_THRESHOLD: f64 = 1e-3;

/// The singularity-robust cutoff with the automatic root-first levels, when none is given
/// ([`Settings::singular_threshold`]).
pub const ROOT_FIRST_SINGULAR_THRESHOLD: f64 = 1e-3;

/// Everything a reconstruction can be told.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Skeleton variant.
    pub variant: Variant,
    /// Body mass (kg), overriding the files'.
    pub mass_kg: Option<f64>,
    /// Height (m), overriding the files'.
    pub height_m: Option<f64>,
    /// Anthropometric table; `None`: the file's (a GENDER parameter), else male.
    pub sex: Option<Sex>,
    /// Marker conditioning.
    pub condition: ConditionSpec,
    /// Control gains and thresholds.
    pub control: ControlSettings,
    /// A user hierarchy (marker names per level); `None`: the automatic one.
    pub hierarchy: Option<Hierarchy>,
    /// The automatic hierarchy's rule; `None`: the variant's ([`Settings::level_rule`]).
    pub level_rule: Option<LevelRule>,
    /// Control steps per frame; `None`: chosen so the fastest marker moves at most
    /// `max_step_mm` per step.
    pub substeps: Option<usize>,
    /// See `substeps`.
    pub max_step_mm: f64,
    /// A marker appearing after the start is taken in from where the model carries it over
    /// this long (s; [`Appearance`]); 0 gives its target at once.
    pub appearance_blend_s: f64,
    /// A marker error (m) that, held for `divergence_s` seconds, stops the run.
    pub divergence_error_m: f64,
    /// See `divergence_error_m` (a time, so the test means the same at every frame rate).
    pub divergence_s: f64,
    /// Marker mapping overrides: model marker → C3D label (win over the automatic mapping).
    pub mapping: BTreeMap<String, String>,
    /// Refine the static placement of the markers on the trial itself
    /// ([`crate::model::scale::refine_marker_placement`]).
    pub refine_markers: bool,
    /// Find label swaps and mislabelled samples by the distances within segments, and
    /// exchange them back or leave them out ([`crate::signal::rigid`]).
    pub check_swaps: bool,
    /// Attach the trial's markers the model does not name to the segments that carry them
    /// ([`attach_extra_markers`]) and track them too.
    pub extra_markers: bool,
    /// Apply the trial's force-platform loads to the feet ([`ground`]): joint torques with
    /// the ground reactions, the root's residual what they do not explain.
    pub force_plates: bool,
    /// Whether the trunk may bend at a thoracic joint (the default model).
    pub spine: Spine,
    /// The singularity-robust cutoff, when given: it then replaces `control`'s. `None`:
    /// [`ROOT_FIRST_SINGULAR_THRESHOLD`] with the automatic root-first levels, else
    /// `control`'s (the controller's default, 1e-2; docs/decisions.md).
    pub singular_threshold: Option<f64>,
}

impl Settings {
    /// The automatic hierarchy's rule: the one set, else the root first for the default
    /// model and the paper's rule for the paper's model (its Table 1).
    pub fn level_rule(&self) -> LevelRule {
        self.level_rule.unwrap_or(match self.variant {
            Variant::Default => LevelRule::RootFirst,
            Variant::Paper => LevelRule::Paper,
        })
    }
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            variant: Variant::Default,
            mass_kg: None,
            height_m: None,
            sex: None,
            condition: ConditionSpec::default(),
            control: ControlSettings::default(),
            hierarchy: None,
            level_rule: None,
            substeps: None,
            max_step_mm: 10.0,
            appearance_blend_s: APPEARANCE_BLEND_S,
            divergence_error_m: 0.15,
            divergence_s: 0.1,
            mapping: BTreeMap::new(),
            refine_markers: true,
            check_swaps: true,
            extra_markers: true,
            force_plates: true,
            spine: Spine::Auto,
            singular_threshold: None,
        }
    }
}

/// Why a reconstruction stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReconstructError {
    /// Bad input or settings.
    #[error("{0}")]
    Input(String),
    /// The simulation diverged.
    #[error("the reconstruction diverged at frame {frame} ({time:.3} s): {reason}; worst markers: {worst}")]
    Diverged {
        /// File frame number.
        frame: u32,
        /// Time (s).
        time: f64,
        /// What happened.
        reason: String,
        /// The worst markers and their errors.
        worst: String,
    },
    /// Cancelled by the progress callback.
    #[error("cancelled at frame {0}")]
    Cancelled(u32),
}

/// Per-marker statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerStats {
    /// Priority level (1 = highest).
    pub level: usize,
    /// The C3D label tracked.
    pub label: String,
    /// RMS error over the frames it was measured in (mm): a filled sample is the
    /// conditioning's estimate, not a measurement, so it is not counted here.
    pub rms_mm: f64,
    /// Largest error over the frames it was measured in (mm).
    pub max_mm: f64,
    /// Frames with a measured sample.
    pub valid_frames: usize,
    /// Frames with a filled sample (a gap closed by the conditioning), tracked as well.
    pub filled_frames: usize,
    /// The largest distance from a filled sample (mm), where it has any: how closely the
    /// model followed the fill, not an error against the capture.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub filled_max_mm: Option<f64>,
    /// The filled samples' runs, first and last frame of each (the file's numbering): where
    /// a plot or a reopened result draws them apart.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub filled_runs: Vec<[u32; 2]>,
    /// Runs of frames (first and last, the file's numbering) over the reconstruction where
    /// the file has a sample that the checks left out as inconsistent with its segment or
    /// cluster (the summary's warnings say why): neither tracked nor counted.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub left_out_runs: Vec<[u32; 2]>,
    /// The low-pass cut-off its trajectory was filtered at (Hz; per marker with residual
    /// analysis); absent where unfiltered.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cutoff_hz: Option<f64>,
    /// Where the time-varying low-pass smoothed it less (frames, highest cut-off).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub raised: Option<crate::signal::Raised>,
    /// Where its largest error is over [`WORST_FRAME_MM`]: that frame, and how far the
    /// model could have had it there ([`worst_frame_poses`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub worst_frame: Option<WorstFrame>,
}

/// A marker's worst frame against the model's best poses there ([`worst_frame_poses`]): if
/// the best pose with the controller's priorities leaves it about as far off, the model
/// (its joints, scaling or the marker's placement) or the data (soft tissue, a marker
/// artefact) cannot do better, and no controller could; if much nearer, the tracking lagged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WorstFrame {
    /// The frame (the file's numbering).
    pub frame: u32,
    /// The reconstruction's error there (mm): the marker's `max_mm`.
    pub error_mm: f64,
    /// Its error in the best pose of that frame with the controller's priorities: each
    /// marker level weighted 100× the next (mm).
    pub prioritised_pose_mm: f64,
    /// Its error in the best pose of that frame with every marker weighted alike (mm): the
    /// least-squares compromise, lower for it at the others' expense.
    pub equal_pose_mm: f64,
}

/// A marker's target blended in where the marker appears after the start (a marker hidden
/// for longer than the gap filler fills, or first seen late): the model carries the marker
/// somewhere (driven by the others and the posture) that is not where it is measured, and
/// a target that jumps there asks the controller for a jump in acceleration — a spike in
/// the joint torques (fp_type3's right hip, 20 N·m in swing when RKNE appeared 21 mm from
/// the model's). The target is the measured one plus an offset that starts at the model's
/// position and velocity less the measured and decays to zero over
/// [`Settings::appearance_blend_s`] T, e(τ) = (e₀ + ė₀ τ)(1 − s(τ/T)) with the quintic smoothstep s:
/// position, velocity and acceleration continuous at both ends. The errors reported are
/// against the measured marker throughout.
#[derive(Debug, Clone, Copy)]
struct Appearance {
    /// When the marker appeared (s).
    t0: f64,
    /// How long it is blended in (s; [`Settings::appearance_blend_s`]).
    length: f64,
    /// The model's marker less the measured, position (m) and velocity (m/s), at `t0`.
    offset: Vector3<f64>,
    offset_vel: Vector3<f64>,
}

/// How long an appearing marker's target takes to reach the measured one by default (s):
/// about the settling time of the markers' default gains (kp 2500: 4 / √kp = 80 ms).
pub const APPEARANCE_BLEND_S: f64 = 0.1;

impl Appearance {
    /// The offset's position, velocity and acceleration `tau` seconds after the appearance;
    /// `None` once the blend is over.
    fn offset_at(&self, tau: f64) -> Option<[Vector3<f64>; 3]> {
        let t = self.length;
        if tau.is_nan() || tau >= t {
            return None;
        }
        let u = (tau / t).max(0.0);
        // s = 10u³ − 15u⁴ + 6u⁵ and its derivatives in u.
        let s = u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
        let ds = 30.0 * u * u * (1.0 - u) * (1.0 - u);
        let dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u);
        let lin = self.offset + self.offset_vel * tau;
        Some([
            lin * (1.0 - s),
            self.offset_vel * (1.0 - s) - lin * (ds / t),
            -self.offset_vel * (2.0 * ds / t) - lin * (dds / (t * t)),
        ])
    }
}

/// A marker whose largest error is over this (mm) gets its worst frame's best poses
/// ([`WorstFrame`]).
pub const WORST_FRAME_MM: f64 = 20.0;

/// A marker whose best pose with the controller's priorities is at least this share of its
/// worst error is named as one the model cannot place there …
const MODEL_BOUND_SHARE: f64 = 0.8;
/// … and at most this share, as one the tracking fell behind.
const TRACKING_MISS_SHARE: f64 = 0.5;
/// Markers named in each of those warnings, the worst first.
const WORST_FRAMES_LISTED: usize = 6;

/// Per tracked marker (in `tracked` order) whose largest error over the reconstructed frames
/// is over [`WORST_FRAME_MM`]: its worst frame, and its error there in the model's best
/// poses — least squares on every tracked marker seen at that frame, from the simulated
/// pose, the hinges' ranges as wide as the joint-limit task lets the simulation go
/// (`limit_margin`) — with the controller's priorities and with equal weights. Markers
/// sharing a worst frame share its solves.
fn worst_frame_poses(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    out: &Recorder,
    traj: &Trajectories,
    first: usize,
    limit_margin: Option<f64>,
) -> Vec<Option<WorstFrame>> {
    let levels = tracked.iter().map(|t| t.2 + 1).max().unwrap_or(1);
    let worst: Vec<Option<(usize, f64)>> = (0..tracked.len())
        .map(|k| {
            (first..traj.frames)
                .filter(|&f| traj.is_measured(f, tracked[k].1))
                .filter_map(|f| {
                    let e = out.errors[f][k];
                    e.is_finite().then_some((f, e))
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|&(_, e)| e * 1000.0 > WORST_FRAME_MM)
        })
        .collect();
    if worst.iter().all(Option::is_none) {
        return vec![None; tracked.len()];
    }
    // The simulation's freedom: the hinges' ranges widened as the joint-limit task allows.
    let mut wide = model.clone();
    for (b, range) in wide.joint_range.iter_mut().enumerate() {
        if model.joint_kind[b] != crate::model::JointKind::Hinge {
            continue;
        }
        match (limit_margin, range.as_mut()) {
            (Some(m), Some([lo, hi])) => {
                *lo += m;
                *hi -= m;
            }
            (None, _) => *range = None,
            _ => {}
        }
    }
    let mut data = Data::new(model);
    // Per frame solved: each tracked marker's distance in the two poses.
    let mut solved: BTreeMap<usize, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let distances = |data: &mut Data, f: usize| -> Vec<f64> {
        dynamics::kinematics(model, data);
        let n = traj.count();
        tracked
            .iter()
            .map(|&(m, p, _)| {
                (data.marker_pos[m] - Vector3::from(traj.pos[f * n + p])).norm() * 1000.0
            })
            .collect()
    };
    worst
        .iter()
        .enumerate()
        .map(|(k, w)| {
            let (f, e) = (*w)?;
            let (prioritised, equal) = solved.entry(f).or_insert_with(|| {
                let mut targets = frame_targets(tracked, traj, f);
                let equal_targets = targets.clone();
                for t in &mut targets {
                    let l = tracked.iter().find(|x| x.0 == t.marker).map_or(0, |x| x.2);
                    t.weight = 100f64.powi((levels - 1 - l.min(levels - 1)).min(4) as i32);
                }
                data.qpos.copy_from_slice(&out.qpos[f]);
                solve_pose(&wide, &mut data, &targets, WORST_FRAME_ITERATIONS, 1e-6);
                let p = distances(&mut data, f);
                data.qpos.copy_from_slice(&out.qpos[f]);
                solve_pose(
                    &wide,
                    &mut data,
                    &equal_targets,
                    WORST_FRAME_ITERATIONS,
                    1e-6,
                );
                (p, distances(&mut data, f))
            });
            Some(WorstFrame {
                frame: traj.first_frame.saturating_add(f as u32),
                error_mm: e * 1000.0,
                prioritised_pose_mm: prioritised[k],
                equal_pose_mm: equal[k],
            })
        })
        .collect()
}

/// Iterations of each worst frame's pose solve at most.
const WORST_FRAME_ITERATIONS: usize = 100;

/// A joint coordinate that the reconstructed motion takes past the model's range of
/// motion ([`range_excursions`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RangeExcursion {
    /// The coordinate (a hinge's joint name, or a ball joint's coordinate name, as in
    /// `joint_angles.mot`).
    pub coordinate: String,
    /// Its range (°).
    pub range_deg: [f64; 2],
    /// How far past the range it went (°), and when (s, the results' `time`).
    pub max_past_deg: f64,
    pub at_s: f64,
    /// Frames more than [`EXCURSION_DEG`] past the range.
    pub frames: usize,
}

/// Excursions up to this far past a range (°) are not reported.
pub const EXCURSION_DEG: f64 = 1.0;

/// The coordinates that `qpos` (one configuration per frame, the first at `t0` s, `rate`
/// frames per second) takes more than [`EXCURSION_DEG`] past their ranges: hinges and each
/// ball joint's three reported angles ([`crate::model::ball_angles_in_ranges`]), the
/// farthest first.
/// Nothing in the control law keeps a coordinate inside its range unless joint limits are
/// on (`ControlSettings::limit_margin`), so a reconstruction that needs a joint past it —
/// markers the model cannot otherwise fit, a segment turned the wrong way round — says so.
pub fn range_excursions(
    model: &Model,
    qpos: &[Vec<f64>],
    t0: f64,
    rate: f64,
) -> Vec<RangeExcursion> {
    let tol = EXCURSION_DEG.to_radians();
    let mut out = Vec::new();
    // Per coordinate, how far past its range at each frame.
    let mut track = |name: &str, range: [f64; 2], values: &mut dyn Iterator<Item = f64>| {
        let (mut worst, mut at, mut frames) = (0.0f64, 0usize, 0usize);
        for (f, past) in values.enumerate() {
            if past > tol {
                frames += 1;
                if past > worst {
                    worst = past;
                    at = f;
                }
            }
        }
        if frames > 0 {
            out.push(RangeExcursion {
                coordinate: name.to_string(),
                range_deg: range.map(f64::to_degrees),
                max_past_deg: worst.to_degrees(),
                at_s: t0 + at as f64 / rate,
                frames,
            });
        }
    };
    for b in 0..model.nbody {
        let a = model.qpos_adr[b];
        match (model.joint_kind[b], model.joint_range[b]) {
            (crate::model::JointKind::Hinge, Some(range)) => track(
                &model.joint_name[b],
                range,
                &mut qpos
                    .iter()
                    .map(|q| (range[0] - q[a]).max(q[a] - range[1]).max(0.0)),
            ),
            (crate::model::JointKind::Ball, _) if model.ball_coordinates[b].len() == 3 => {
                let coords = &model.ball_coordinates[b];
                // In the representation nearer the ranges, each angle at its turn nearest
                // its range (`model::ball_angles_in_ranges`). Within 6° of gimbal lock the
                // first and last angles split their sum arbitrarily: not judged.
                let judged: Vec<Option<[f64; 3]>> = qpos
                    .iter()
                    .map(|q| {
                        let t =
                            crate::model::ball_angles(coords, [q[a], q[a + 1], q[a + 2], q[a + 3]]);
                        if t[1].cos().abs() < 0.1 {
                            return None;
                        }
                        Some(crate::model::ball_angles_in_ranges(coords, t).1)
                    })
                    .collect();
                for (i, c) in coords.iter().enumerate() {
                    let mut values = judged.iter().map(|e| e.map_or(0.0, |e| e[i]));
                    track(&c.name, c.range, &mut values);
                }
            }
            _ => {}
        }
    }
    out.sort_by(|a, b| b.max_past_deg.total_cmp(&a.max_past_deg));
    out
}

/// The run's summary (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Frames.
    pub frames: usize,
    /// Trial duration (s).
    pub duration_s: f64,
    /// Wall-clock time of conditioning, scaling and simulation (s; 0 where no clock exists).
    pub wall_s: f64,
    /// duration / wall.
    pub realtime_factor: f64,
    /// RMS over all tracked markers and the frames they were measured in (mm; filled
    /// samples are not counted: [`MarkerStats::rms_mm`]).
    pub rms_mm: f64,
    /// Largest error over measured samples (mm).
    pub max_mm: f64,
    /// Frames where some tracked marker's measured sample is more than 20 mm off.
    pub frames_over_20mm: usize,
    /// … more than 40 mm.
    pub frames_over_40mm: usize,
    /// Control steps per frame: the most any frame took (frames take as many as their
    /// fastest marker needs).
    pub substeps: usize,
    /// Per marker.
    pub markers: BTreeMap<String, MarkerStats>,
    /// Scaling: mass (kg) and its source, height (m) and its source, static fit RMS (mm).
    pub mass_kg: f64,
    /// Where the mass came from: `user`, `file`, `force platforms` or `default` (75 kg).
    pub mass_source: &'static str,
    /// See `mass_kg`.
    pub height_m: f64,
    /// The anthropometric table used, and where it came from (`user`, `file`, `default`).
    pub sex: Sex,
    /// See `sex`.
    pub sex_source: &'static str,
    /// Where the scaling came from: `static`, `trial`, or `clusters` (a static pose made of
    /// the trial's clusters, [`crate::model::clusters::virtual_static`]).
    pub scaled_from: &'static str,
    /// The marker placement refined on this trial (`None` when turned off).
    pub placement_refinement: Option<Refinement>,
    /// The settings that produced it (gains, cutoff, conditioning, step rule).
    pub settings: RunSettings,
    /// Static fit RMS (mm).
    pub static_fit_rms_mm: f64,
    /// Whether the model's trunk bends at a thoracic joint.
    pub thoracic_joint: bool,
    /// The toe markers that ride on the toes, where the trial's heel and toe markers move
    /// against each other more than one rigid foot allows
    /// ([`crate::model::default::Dimensions::toe_on_toes`]).
    pub toe_markers_on_toes: Vec<String>,
    /// The ankles that got a third rotation (their coordinates), where the trial's feet turn
    /// on their shanks as flexion and the subtalar joint cannot follow
    /// ([`crate::model::scale::ankle_rotation_fit`]).
    pub ankle_rotation: Vec<String>,
    /// Each side's fits with two ankle rotations and three, where they were made.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub ankle_fit: Vec<crate::model::scale::AnkleFit>,
    /// Each side's shoulder girdle fit: the acromion marker's sphere on the thorax about the
    /// model's joint and about the fitted centre ([`crate::model::scale::functional_shoulder_centres`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub shoulder_centres: Vec<crate::model::scale::ShoulderFit>,
    /// The trunk's fits with one joint and two, where the trial's motion was fitted
    /// ([`crate::model::scale::thoracic_joint_fit`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thoracic_fit: Option<crate::model::scale::ThoracicFit>,
    /// Model variant.
    pub variant: Variant,
    /// Warnings from conditioning, scaling and mapping.
    pub warnings: Vec<String>,
    /// Mean cost of one control step by stage.
    pub step_cost: StepCost,
    /// Force-platform contacts applied to the feet.
    pub ground_reactions: Vec<ground::Contact>,
    /// Every force platform's surface corners (m, lab axes), in the file's order (platform
    /// k + 1 of the contacts is the k-th).
    pub force_platforms: Vec<[[f64; 3]; 4]>,
    /// The root's residual: the pelvis' six generalised forces, which neither the joint
    /// torques nor the applied ground reactions explain (all of the body's weight and
    /// acceleration where no ground reaction is applied).
    pub root_residual: RootResidual,
    /// The body mass the force platforms weigh, where the trial has enough single support
    /// on them.
    pub mass_from_platforms: Option<PlatformMass>,
    /// Coordinates the motion takes past the model's ranges, the farthest first (also
    /// named in a warning).
    pub range_excursions: Vec<RangeExcursion>,
    /// Per segment with two or more tracked markers, the soft-tissue floor: how closely any
    /// rigid segment can carry its markers, against the reconstruction's error there
    /// ([`SegmentFloor`]), the highest first.
    pub rigid_floor: Vec<SegmentFloor>,
    /// The output's first frame (the file's numbering).
    pub first_frame: u32,
    /// Where segments' joints were not measured, by cause and span ([`Unmeasured`]); the
    /// page draws those spans of the angle and torque plots dotted.
    pub unmeasured: Vec<Unmeasured>,
    /// The trial's events within the reconstructed span, on the output's time axis.
    pub events: Vec<cycles::TrialEvent>,
    /// Each foot's strides between its strike events ([`cycles::gait_cycles`]):
    /// `gait_cycles.csv` and the page's gait-cycle plots.
    pub gait_cycles: Vec<cycles::GaitCycle>,
    /// Each side's spatio-temporal parameters over those strides ([`cycles::spatiotemporal`]).
    pub gait_parameters: Vec<cycles::GaitParameters>,
}

/// Frames where some segments' joint coordinates were not measured: no tracked marker on
/// those segments or further out was seen, so their angles and torques there come from what
/// the reconstruction assumed, not from the markers ([`Summary::unmeasured`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unmeasured {
    /// What the joints did there: `no marker` (no tracked marker on the segments or further
    /// out in the whole trial: held at the initial pose), `not yet seen` (held at the pose
    /// solved where their markers first appear), `hidden` (a smooth path from the pose where
    /// last seen to the one where seen again), `hidden to the end` (come to rest),
    /// `subject hidden` (too few markers seen to hold the model: every joint follows the
    /// few seen, and the model is posed again where they return).
    pub why: &'static str,
    /// First and last frame (the file's numbering, as `markers.trc`).
    pub frames: [u32; 2],
    /// The segments (model bodies) whose joints (to their parents) those are.
    pub segments: Vec<String>,
    /// Their columns in `joint_angles.mot`.
    pub angles: Vec<String>,
    /// Their columns in `joint_torques.sto`.
    pub torques: Vec<String>,
}

/// The soft-tissue floor of one segment's tracked markers ([`segment_floors`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentFloor {
    /// The model body that carries them.
    pub body: String,
    /// Its tracked markers (model names).
    pub markers: Vec<String>,
    /// Frames fitted: where all of them were valid, at most
    /// [`crate::signal::rigid::FLOOR_FRAMES`] evenly spaced.
    pub frames: usize,
    /// RMS distance of those markers from their best rigid fit over those frames (mm): no
    /// rigid segment, however the model is scaled or posed, tracks them closer on average
    /// ([`crate::signal::rigid::rigid_floor`]).
    pub rms_mm: f64,
    /// Some frame (of all where they are valid) has one of them at least this far off in
    /// any rigid-segment model (mm).
    pub max_mm: f64,
    /// Per marker, its RMS distance from the best rigid fit (mm).
    pub marker_rms_mm: BTreeMap<String, f64>,
    /// The reconstruction's RMS error over the same markers and fitted frames (mm), which
    /// cannot be below `rms_mm`.
    pub reconstruction_rms_mm: f64,
}

/// A segment whose markers' rigid floor is at least this (mm) is named in a warning.
pub const FLOOR_WARN_MM: f64 = 5.0;

/// Per model body with two or more tracked markers, how closely any rigid segment can
/// carry them over the reconstructed frames (`first..`), the highest floor first.
fn segment_floors(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    out: &Recorder,
    traj: &Trajectories,
    first: usize,
) -> Vec<SegmentFloor> {
    let mut by_body: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (k, &(m, _, _)) in tracked.iter().enumerate() {
        by_body.entry(model.marker_body[m]).or_default().push(k);
    }
    let mut floors: Vec<SegmentFloor> = by_body
        .into_iter()
        .filter_map(|(b, ks)| {
            let points: Vec<usize> = ks.iter().map(|&k| tracked[k].1).collect();
            let floor = crate::signal::rigid::rigid_floor(traj, &points, first..traj.frames)?;
            let names: Vec<String> = ks
                .iter()
                .map(|&k| model.marker_name[tracked[k].0].clone())
                .collect();
            // The reconstruction over the frames the floor fitted.
            let (mut sq, mut n) = (0.0, 0usize);
            for &f in &floor.fitted {
                for &k in &ks {
                    let e = out.errors[f][k];
                    if e.is_finite() {
                        sq += e * e;
                        n += 1;
                    }
                }
            }
            Some(SegmentFloor {
                body: model.body_name[b].clone(),
                marker_rms_mm: names
                    .iter()
                    .cloned()
                    .zip(floor.point_rms_m.iter().map(|r| r * 1000.0))
                    .collect(),
                markers: names,
                frames: floor.fitted.len(),
                rms_mm: floor.rms_m * 1000.0,
                max_mm: floor.max_m * 1000.0,
                reconstruction_rms_mm: (sq / n.max(1) as f64).sqrt() * 1000.0,
            })
        })
        .collect();
    floors.sort_by(|a, b| b.rms_mm.total_cmp(&a.rms_mm));
    floors
}

/// The body mass the force platforms weigh: over the frames of single support on them
/// ([`ground::GroundReactions::single_support`]), the vertical ground reaction equals
/// m (g + a_z) with a_z the vertical acceleration of the body's centre of mass, which the
/// reconstructed motion gives independently of the mass (the segments' masses all scale
/// with it): m = Σ F_z / Σ (g + a_z). The first and last fifth of each run of single support
/// are left out: there the load moves between the feet faster than the filtered signals
/// follow (pig_gait: 44.6 kg with them, 46.8 kg without, against its 47.5 kg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlatformMass {
    /// The estimate (kg).
    pub mass_kg: f64,
    /// Frames of single support it comes from.
    pub frames: usize,
    /// The spread of the per-frame estimates F_z / (g + a_z): their 10th to 90th
    /// percentile, as a percentage of `mass_kg`.
    pub spread_percent: f64,
}

/// Fewest frames of single support (and at least 0.1 s of them) for [`PlatformMass`].
const PLATFORM_MASS_FRAMES: usize = 10;

/// [`PlatformMass`] from the reconstructed frames and the frames of single support on the
/// plates with their vertical reactions (`all`, from `GroundReactions::single_support`;
/// `None` without enough of them).
fn mass_from_platforms(
    model: &Model,
    out: &Recorder,
    traj: &Trajectories,
    all: &[(usize, f64)],
    first: usize,
) -> Option<PlatformMass> {
    let need = PLATFORM_MASS_FRAMES.max((0.1 * traj.rate).ceil() as usize);
    if all.len() < need {
        return None;
    }
    // Each run's middle three fifths.
    let mut frames = Vec::with_capacity(all.len());
    let mut start = 0;
    while start < all.len() {
        let mut end = start + 1;
        while end < all.len() && all[end].0 == all[end - 1].0 + 1 {
            end += 1;
        }
        let cut = ((end - start) as f64 * 0.2).round() as usize;
        frames.extend_from_slice(&all[start + cut..end - cut]);
        start = end;
    }
    let up = Vector3::from(traj.up);
    let g = Vector3::from(traj.gravity).norm();
    let total = model.total_mass();
    let mut data = Data::new(model);
    let mut used: Vec<(f64, f64)> = Vec::with_capacity(frames.len());
    for (f, fz) in frames {
        if f < first || out.qpos[f].len() != model.nq || out.qacc[f].len() != model.nv {
            continue;
        }
        data.qpos.copy_from_slice(&out.qpos[f]);
        data.qvel.copy_from_slice(&out.qvel[f]);
        dynamics::kinematics(model, &mut data);
        dynamics::velocities(model, &mut data);
        // Without gravity, the root's translational forces are the rate of change of the
        // body's momentum, M a_com (its free joint's first three DOFs move along the world axes).
        dynamics::rnea(model, &mut data, Some(&out.qacc[f]), false);
        let a_z = up.dot(&Vector3::new(
            data.qfrc_inverse[0],
            data.qfrc_inverse[1],
            data.qfrc_inverse[2],
        )) / total;
        let support = g + a_z;
        if support > 0.2 * g && fz.is_finite() && support.is_finite() {
            used.push((fz, support));
        }
    }
    if used.len() < need {
        return None;
    }
    let mass = used.iter().map(|u| u.0).sum::<f64>() / used.iter().map(|u| u.1).sum::<f64>();
    let mut each: Vec<f64> = used.iter().map(|u| u.0 / u.1).collect();
    each.sort_by(f64::total_cmp);
    let pct = |q: f64| each[((each.len() - 1) as f64 * q).round() as usize];
    Some(PlatformMass {
        mass_kg: mass,
        frames: used.len(),
        spread_percent: 100.0 * (pct(0.9) - pct(0.1)) / mass,
    })
}

/// Size of the root's residual over the reconstructed frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RootResidual {
    /// RMS and largest magnitude of the residual force (N).
    pub force_rms_n: f64,
    /// See `force_rms_n`.
    pub force_max_n: f64,
    /// RMS and largest magnitude of the residual moment about the pelvis origin (N·m).
    pub moment_rms_nm: f64,
    /// See `moment_rms_nm`.
    pub moment_max_nm: f64,
    /// `force_rms_n` as a percentage of the body's weight.
    pub force_rms_percent_weight: f64,
    /// The same over the frames of single support on the force platforms (every loaded
    /// plate applied to one foot, the other in the air): there the platforms measure the
    /// whole support, so what is left is the model's and the motion's inconsistency with the
    /// measured loads — the figure that says how far the torques can be trusted. `None`
    /// without such frames.
    pub single_support: Option<SupportResidual>,
}

/// The root's residual over the frames where the platforms measure the whole support.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SupportResidual {
    /// How many frames.
    pub frames: usize,
    /// RMS of the residual force (N) and moment (N·m) there.
    pub force_rms_n: f64,
    /// See `force_rms_n`.
    pub moment_rms_nm: f64,
    /// `force_rms_n` as a percentage of the body's weight.
    pub force_rms_percent_weight: f64,
}

/// A reconstruction.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The scaled model.
    pub model: Model,
    /// Frame rate (Hz) and first frame number.
    pub rate: f64,
    /// First frame number.
    pub first_frame: u32,
    /// Times (s from the first frame).
    pub time: Vec<f64>,
    /// qpos per frame.
    pub qpos: Vec<Vec<f64>>,
    /// qvel per frame.
    pub qvel: Vec<Vec<f64>>,
    /// qacc per frame.
    pub qacc: Vec<Vec<f64>>,
    /// Γ per frame (the root's six: residual forces then moments).
    pub torque: Vec<Vec<f64>>,
    /// Model marker positions per frame (m), model marker order.
    pub marker_pos: Vec<Vec<[f64; 3]>>,
    /// Body origins (joint centres) per frame (m), body order.
    pub bodies: Vec<Vec<[f64; 3]>>,
    /// Tracked markers: (model marker index, trajectory index, level).
    pub tracked: Vec<(usize, usize, usize)>,
    /// Errors per frame per tracked marker (m; NaN where not measured).
    pub errors: Vec<Vec<f64>>,
    /// The conditioned trial.
    pub trajectories: Trajectories,
    /// Scaling result.
    pub scaled: Scaled,
    /// The ground reactions applied to the feet, per frame (`grf.mot`).
    pub ground: ground::GroundTrace,
    /// Summary.
    pub summary: Summary,
}

/// Reconstruct `trial` (scaled to `static_trial` when given). `progress(frames_done, total)`
/// is called every frame; returning `false` cancels. `clock()` returns seconds (for the
/// real-time factor; pass `|| 0.0` where none exists).
pub fn reconstruct(
    trial: &C3d,
    static_trial: Option<&C3d>,
    settings: &Settings,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    clock: &dyn Fn() -> f64,
) -> Result<Reconstruction, ReconstructError> {
    reconstruct_observed(trial, static_trial, settings, progress, clock, &mut |_| {})
}

/// One frame as soon as it is simulated (for results that stream while a run goes on).
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// Frame index (from 0).
    pub frame: usize,
    /// Frames in the trial.
    pub frames: usize,
    /// The model's generalised coordinates.
    pub qpos: &'a [f64],
    /// Tracked markers (same order as `Reconstruction::tracked`): model position (m).
    pub model: &'a [[f64; 3]],
    /// Tracked markers: measured position (m; NaN where missing).
    pub measured: &'a [[f64; 3]],
    /// Tracked markers: error (m; NaN where not measured).
    pub errors: &'a [f64],
    /// Tracked markers: whether this frame's sample was filled by the conditioning (a gap
    /// closed from the rigid neighbours or by a spline) rather than measured.
    pub filled: &'a [bool],
    /// Tracked markers' model names (the same every frame).
    pub names: &'a [String],
    /// Body origins (joint centres), world (m).
    pub bodies: &'a [[f64; 3]],
    /// Parent per body (−1 for the root), and the body of each tracked marker.
    pub parents: &'a [i32],
    /// See `parents`.
    pub marker_bodies: &'a [i32],
    /// The bodies ground reactions go to (the same every frame; see
    /// [`ground::GroundTrace::feet`]).
    pub feet: &'a [String],
    /// This frame's ground reaction on each of `feet`, as applied; empty where the trial
    /// applies none.
    pub loads: &'a [ground::FootLoad],
    /// This frame's generalised forces Γ per DOF (as [`Reconstruction::torque`]).
    pub torque: &'a [f64],
    /// The velocities the frame starts with (as [`Reconstruction::qvel`]).
    pub qvel: &'a [f64],
    /// The pass's scaled model (for the joint angles of `qpos`:
    /// [`crate::export::JointAngleRows`]).
    pub scaled_model: &'a Model,
    /// The lab's up axis.
    pub up: [f64; 3],
    /// The body mass the torques are at (kg).
    pub mass_kg: f64,
    /// Whether a second pass at the force platforms' weighed mass may follow this one: its
    /// frames then replace these (the torques change with the mass, the motion barely).
    pub provisional: bool,
}

/// The most control steps per frame (`Settings::substeps` and the automatic count).
pub const MAX_SUBSTEPS: usize = 64;

/// A warning where `settings` fix the control steps per frame at a count whose step (at
/// `rate` frames/s) is longer than the gains' loops stay stable at
/// ([`crate::control::ControlSettings::stable_step`]).
fn unstable_step(settings: &Settings, rate: f64) -> Option<String> {
    let n = settings.substeps?;
    let (step, stable) = (1.0 / (rate * n as f64), settings.control.stable_step());
    (step > stable).then(|| {
        format!(
            "{n} control step(s) per frame take {:.1} ms each, longer than the {:.1} ms at which the gains' loops stay stable: the motion may oscillate frame against frame and grow (leave the count automatic, or raise it)",
            step * 1000.0,
            stable * 1000.0
        )
    })
}

/// The automatic step is at most this share of the longest at which the gains' loops stay
/// stable ([`crate::control::ControlSettings::stable_step`]): a margin for the coupled,
/// nonlinear loop the nominal one stands for. At the default gains, 12.4 ms: one step per
/// frame at 100 Hz and above, two at 50 and 60 Hz.
pub const STABLE_SHARE: f64 = 0.75;

/// Platform-weighed masses outside this range (kg) are not used.
const PLATFORM_MASS_RANGE: std::ops::Range<f64> = 20.0..250.0;
/// A given mass that differs from the platforms' by more than this fraction is warned of.
const PLATFORM_MASS_MISMATCH: f64 = 0.15;

/// [`reconstruct`], calling `on_frame` with every frame as soon as it is simulated.
///
/// When no body mass is given or in the file and the force platforms weigh the subject
/// ([`PlatformMass`]), the trial is reconstructed a second time with that mass: the first
/// pass (at the assumed 75 kg) gives the motion the estimate needs, and the second the
/// torques at the subject's mass (`summary.mass_source` "force platforms"). Progress then
/// runs over both passes. A given mass the platforms contradict by more than 15 % is kept,
/// with a warning.
pub fn reconstruct_observed(
    trial: &C3d,
    static_trial: Option<&C3d>,
    settings: &Settings,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    clock: &dyn Fn() -> f64,
    on_frame: &mut dyn FnMut(FrameView<'_>),
) -> Result<Reconstruction, ReconstructError> {
    let t0 = clock();
    let subject = static_trial
        .and_then(|s| s.subject.mass_kg)
        .or(trial.subject.mass_kg);
    let may_weigh = settings.mass_kg.is_none()
        && subject.is_none()
        && settings.force_plates
        && !trial.force_platforms.is_empty();
    let prepared = prepare(trial, static_trial, settings, clock)?;
    // Kept for a second pass at the platforms' mass, when there may be one.
    let kept = may_weigh.then(|| prepared.clone());
    let mut first = {
        let mut half =
            |done: usize, total: usize| progress(if may_weigh { done / 2 } else { done }, total);
        let mut first_pass = |mut v: FrameView<'_>| {
            v.provisional = may_weigh;
            on_frame(v)
        };
        simulate(
            trial,
            settings,
            prepared,
            t0,
            &mut half,
            clock,
            &mut first_pass,
        )?
    };
    let Some(pm) = first.summary.mass_from_platforms else {
        return Ok(first);
    };
    if first.scaled.mass_source != "default" {
        let given = first.scaled.mass_kg;
        if (pm.mass_kg - given).abs() > PLATFORM_MASS_MISMATCH * given {
            first.summary.warnings.push(format!(
                "the force platforms weigh the subject at {:.1} kg ({} frames of single support, spread {:.0} %), the {} mass is {given:.1} kg: joint torques use {given:.1} kg",
                pm.mass_kg,
                pm.frames,
                pm.spread_percent,
                if first.scaled.mass_source == "user" { "given" } else { "file's" }
            ));
        }
        return Ok(first);
    }
    if !PLATFORM_MASS_RANGE.contains(&pm.mass_kg) {
        first.summary.warnings.push(format!(
            "the force platforms weigh the subject at {:.1} kg, which is not plausible: 75 kg stays assumed",
            pm.mass_kg
        ));
        return Ok(first);
    }
    let weighed = Settings {
        mass_kg: Some(pm.mass_kg),
        ..settings.clone()
    };
    let mut second = {
        let mut rest = |done: usize, total: usize| progress((total + done) / 2, total);
        // The first pass's preparation at the new mass: conditioning, scaling and the
        // marker placement do not depend on it.
        let t1 = clock();
        let again = match kept {
            Some(p) => p.with_mass(pm.mass_kg, "user"),
            None => prepare(trial, static_trial, &weighed, clock),
        };
        match again.and_then(|p| simulate(trial, &weighed, p, t1, &mut rest, clock, on_frame)) {
            Ok(r) => r,
            Err(e @ ReconstructError::Cancelled(_)) => return Err(e),
            Err(e) => {
                first.summary.warnings.push(format!(
                    "the force platforms weigh the subject at {:.1} kg, but the reconstruction at that mass failed ({e}): 75 kg stays assumed",
                    pm.mass_kg
                ));
                return Ok(first);
            }
        }
    };
    second.scaled.mass_source = "force platforms";
    let sm = &mut second.summary;
    sm.mass_source = "force platforms";
    sm.mass_from_platforms = Some(pm);
    sm.warnings.insert(
        0,
        format!(
            "no body mass given or in the file: the force platforms weigh the subject at {:.1} kg ({} frames of single support, per-frame spread {:.0} %), which the joint torques use (a second pass; give --mass to override)",
            pm.mass_kg, pm.frames, pm.spread_percent
        ),
    );
    let wall = clock() - t0;
    sm.wall_s = wall;
    sm.realtime_factor = if wall > 0.0 {
        sm.duration_s / wall
    } else {
        0.0
    };
    Ok(second)
}

/// What a reconstruction computes before it simulates that does not depend on the body
/// mass: the conditioned trajectories, the scaled model with its markers attached and their
/// placement refined, and the label mapping. A second pass at another mass (the force
/// platforms' estimate) starts from it ([`Prepared::with_mass`]) instead of from the file.
#[derive(Debug, Clone)]
struct Prepared {
    warnings: Vec<String>,
    traj: Trajectories,
    scaled: Scaled,
    scaled_from: &'static str,
    model: Model,
    mapping: crate::signal::mapping::Mapping,
    tracked_markers: Vec<(usize, usize)>,
    own_points: Vec<bool>,
    /// What the preparation's stages cost (ms; the rest of the set-up is filled in by
    /// `simulate`).
    setup: SetupCost,
}

impl Prepared {
    /// The same preparation at body mass `mass_kg` (the segments' masses and inertias
    /// scale with it; [`Scaled::with_mass`]).
    fn with_mass(self, mass_kg: f64, source: &'static str) -> Result<Prepared, ReconstructError> {
        let scaled = self.scaled.with_mass(mass_kg, source);
        let model = Model::build(&scaled.description)
            .map_err(|e| ReconstructError::Input(e.to_string()))?;
        let warnings = self
            .warnings
            .into_iter()
            .filter(|w| w != crate::model::scale::ASSUMED_MASS_WARNING)
            .collect();
        // Nothing of the preparation is redone (a second pass's set-up is its own).
        Ok(Prepared {
            warnings,
            scaled,
            model,
            setup: SetupCost::default(),
            ..self
        })
    }
}

/// The mass-independent part of a pass ([`Prepared`]).
fn prepare(
    trial: &C3d,
    static_trial: Option<&C3d>,
    settings: &Settings,
    clock: &dyn Fn() -> f64,
) -> Result<Prepared, ReconstructError> {
    let input = |e: String| ReconstructError::Input(e);
    let mut setup = SetupCost::default();
    let mut lap = {
        let mut last = clock();
        move || {
            let now = clock();
            let ms = (now - last) * 1e3;
            last = now;
            ms
        }
    };
    // Label swaps and mislabelled samples, found on the raw samples (before the filter
    // spreads them) by the distances within the model's segments.
    let mut warnings = Vec::new();
    // Each limb's and segment's markers are tested for bursts together too.
    let ToCondition {
        points: trial_points,
        warnings: swap_warnings,
        pooled,
        left_out,
    } = points_to_condition(trial, settings)?;
    let (mut traj, report) = condition_segments(
        &trial_points,
        &trial.subject.label_prefixes,
        &settings.condition,
        &pooled,
    )
    .map_err(|e| input(e.to_string()))?;
    traj.left_out = left_out;
    let traj = traj;
    drop(trial_points);
    setup.conditioning_ms = lap();
    warnings.extend(report.warnings.iter().cloned());
    warnings.extend(swap_warnings);
    let opts = ScaleOptions {
        variant: settings.variant,
        mass_kg: settings.mass_kg,
        height_m: settings.height_m,
        sex: settings.sex,
        mapping: settings.mapping.clone(),
        spine: settings.spine,
    };
    // A trial of technical clusters alone, with no static trial and no landmarks: a static
    // pose made of one of its frames, with landmarks placed about the joint centres the
    // clusters' motion gives (`model::clusters`).
    // A static trial of clusters alone adds nothing to them: it is set aside, and said.
    let stand_in = clusters_stand_in(trial, &traj, settings);
    let bare_static =
        stand_in && static_trial.is_some_and(|st| !has_pelvis_landmarks(st, settings));
    let from_clusters = if stand_in && (static_trial.is_none() || bare_static) {
        let v = crate::model::clusters::virtual_static(
            trial,
            &traj,
            settings.height_m.or(trial.subject.height_m),
        )
        .map_err(|e| {
            input(if bare_static {
                format!(
                    "neither the trial nor its static trial has landmarks to scale the model (LASI, RASI, knee and ankle markers), and the trial's clusters could not stand in for them: {e}"
                )
            } else {
                format!(
                    "the trial has no landmarks to scale the model (LASI, RASI, knee and ankle markers) and no static trial, and its clusters could not stand in for them: {e}. A static trial with the landmarks and the same clusters would track it (--static; in the page, open both files together)"
                )
            })
        })?;
        if bare_static {
            warnings.push(
                "the static trial has no pelvis landmarks (LASI, RASI) either: it is not used, and the trial's clusters scale the model (next note)"
                    .into(),
            );
            warnings.push(
                v.note
                    .replacen("no landmarks and no static trial", "no landmarks", 1),
            );
        } else {
            warnings.push(v.note.clone());
        }
        Some(v)
    } else {
        None
    };
    let static_trial = if from_clusters.is_some() {
        from_clusters.as_ref().map(|v| &v.c3d)
    } else {
        static_trial
    };
    let static_name = if from_clusters.is_some() {
        "the clusters' static pose"
    } else {
        "static trial"
    };
    let (mut scaled, scaled_from, static_traj) = match static_trial {
        Some(st) => {
            let ToCondition {
                points,
                warnings: swaps,
                ..
            } = points_to_condition(st, settings)?;
            warnings.extend(swaps.into_iter().map(|w| format!("{static_name}: {w}")));
            // A static trial has no bursts: its markers keep their cut-offs (the
            // time-varying low-pass would only cost time).
            let mut static_spec = ConditionSpec::default();
            if let Some(f) = static_spec.filter.as_mut() {
                f.time_varying = false;
            }
            let (straj, _) = condition_points(&points, &st.subject.label_prefixes, &static_spec)
                .map_err(|e| input(format!("{static_name}: {e}")))?;
            // The subject's mass and height as the static trial's file gives them, else as
            // the motion trial's (a lab may store them with the trial only).
            let subject = crate::c3d::Subject {
                mass_kg: st.subject.mass_kg.or(trial.subject.mass_kg),
                height_m: st.subject.height_m.or(trial.subject.height_m),
                ..st.subject.clone()
            };
            let with_trial_subject;
            let st_scaled = if subject != st.subject {
                with_trial_subject = C3d {
                    subject,
                    ..st.clone()
                };
                &with_trial_subject
            } else {
                st
            };
            let mut scaled = scale_to_static_for_trial(
                st_scaled,
                &straj,
                0..straj.frames,
                &opts,
                (trial, &traj),
            )
            .map_err(|e| input(format!("{static_name}: {e}")))?;
            // The standing foot is the subtalar's zero (a trial without a static one may
            // start in motion, so only here).
            crate::model::scale::zero_at_static(&mut scaled)
                .map_err(|e| input(format!("{static_name}: {e}")))?;
            (
                scaled,
                if from_clusters.is_some() {
                    "clusters"
                } else {
                    "static"
                },
                Some((st, straj)),
            )
        }
        None => {
            // Without a static trial the subject may already be moving: average only 50 ms
            // (at least one frame), where the pose is still one pose — the first 50 ms in
            // which the most markers are seen (a subject walking into the volume is seen
            // only later).
            let frames = ((0.05 * traj.rate).round() as usize).clamp(1, traj.frames.max(1));
            let start = scaling_window(&traj, frames);
            if start > 0 {
                warnings.push(format!(
                    "scaled to the trial's frames {}–{} (the first 50 ms in which the most markers are seen)",
                    traj.first_frame as usize + start,
                    traj.first_frame as usize + start + frames - 1
                ));
            }
            (
                crate::model::scale::scale_to_trial(
                    trial,
                    &traj,
                    start..(start + frames).min(traj.frames),
                    &opts,
                )
                .map_err(|e| input(e.to_string()))?,
                "trial",
                None,
            )
        }
    };
    warnings.extend(scaled.warnings.iter().cloned());
    let mut model = Model::build(&scaled.description).map_err(|e| input(e.to_string()))?;
    setup.scaling_ms = lap();
    // A motion trial whose landmarks were taken off after the static trial (the calibrated
    // anatomical systems technique): the static trial's points the model does not name
    // that the motion trial has too (technical clusters) are attached to the segments
    // nearest them in the static pose, where none of that segment's own markers is seen in
    // the motion trial, and track it. Segments that keep their markers get their other
    // points attached by their motion instead (below): a static pose cannot tell a marker
    // from a point another program computed (Plug-in Gait's head and hand origins, HC,
    // LHO, in cp_static).
    if let (true, Some((st, straj))) = (settings.extra_markers, &static_traj) {
        let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
        let in_static = map_labels(
            &straj.labels,
            &straj.descriptions,
            &st.subject.label_prefixes,
            &names,
            &settings.mapping,
        );
        let in_trial = map_labels(
            &traj.labels,
            &traj.descriptions,
            &trial.subject.label_prefixes,
            &names,
            &settings.mapping,
        );
        let static_markers: Vec<(usize, usize)> = in_static
            .mapped
            .iter()
            .filter_map(|m| model.marker(&m.model).map(|i| (i, m.index)))
            .collect();
        // The segments whose markers in the static trial are none of them seen in this one.
        let mut bare = vec![false; model.nbody];
        for m in &in_static.mapped {
            if let Some(k) = model.marker(&m.model) {
                bare[model.marker_body[k]] = true;
            }
        }
        for m in &in_static.mapped {
            let seen = in_trial
                .index_of(&m.model)
                .is_some_and(|i| (0..traj.frames).any(|f| traj.is_valid(f, i)));
            if let (true, Some(k)) = (seen, model.marker(&m.model)) {
                bare[model.marker_body[k]] = false;
            }
        }
        let trial_extras: Vec<String> = if bare.iter().any(|&b| b) {
            extra_marker_candidates(trial, &traj, &in_trial)
                .into_iter()
                .map(|(n, _)| n)
                .collect()
        } else {
            Vec::new()
        };
        let extras: Vec<(String, usize)> = extra_marker_candidates(st, straj, &in_static)
            .into_iter()
            .filter(|(n, _)| trial_extras.contains(n))
            .collect();
        if !extras.is_empty() {
            let (desc, attached, left) = crate::model::scale::attach_static_markers(
                &scaled.description,
                &scaled.static_qpos,
                straj,
                &static_markers,
                &extras,
                &bare,
                from_clusters.as_ref().map_or(&[][..], |v| &v.bodies[..]),
            )
            .map_err(|e| input(e.to_string()))?;
            if !attached.is_empty() {
                model = Model::build(&desc).map_err(|e| input(e.to_string()))?;
                scaled.description = desc;
                let list: Vec<String> = attached
                    .iter()
                    .map(|a| format!("{} ({}, {:.0} mm)", a.name, a.body, a.spread_mm))
                    .collect();
                warnings.push(if from_clusters.is_some() {
                    format!(
                        "{} cluster marker(s) were attached to the segments their labels name, where they sit in the static pose made from the clusters (their distance to that segment): {}",
                        attached.len(),
                        list.join(", ")
                    )
                } else {
                    format!(
                        "{} marker(s) of the static trial the model does not name, in the trial too, were attached to the segments nearest them in the static pose (their distance to that segment): {}",
                        attached.len(),
                        list.join(", ")
                    )
                });
                scaled.attached.extend(attached);
            }
            let left: Vec<&(String, String)> = left
                .iter()
                .filter(|(_, why)| !why.contains("its own markers"))
                .collect();
            if !left.is_empty() {
                let list: Vec<String> =
                    left.iter().map(|(n, why)| format!("{n} ({why})")).collect();
                warnings.push(format!(
                    "marker(s) of the static trial the model does not name were not attached in its pose: {}",
                    list.join(", ")
                ));
            }
        }
    }
    let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
    let mapping = map_labels(
        &traj.labels,
        &traj.descriptions,
        &trial.subject.label_prefixes,
        &names,
        &settings.mapping,
    );
    warnings.extend(mapping.warnings.iter().cloned());
    let mut tracked_markers: Vec<(usize, usize)> = mapping
        .mapped
        .iter()
        .filter_map(|m| model.marker(&m.model).map(|i| (i, m.index)))
        .collect();
    if tracked_markers.len() < 3 {
        return Err(input(format!(
            "only {} of the model's markers are in the trial: at least 3 are needed",
            tracked_markers.len()
        )));
    }
    // The model's own markers in the trial (they, not the attached ones, decide where the
    // subject is seen).
    let mut own_points = vec![false; traj.count()];
    for t in &tracked_markers {
        own_points[t.1] = true;
    }
    // The trial's other markers (clusters, medial markers, other marker sets' landmarks),
    // attached to the segments that carry them (then refined with the others).
    if settings.extra_markers {
        let extras = extra_marker_candidates(trial, &traj, &mapping);
        if !extras.is_empty() {
            let (desc, attached, left) = attach_extra_markers(
                &scaled.description,
                &scaled.static_qpos,
                &traj,
                &tracked_markers,
                &extras,
                ATTACH_FRAMES,
            )
            .map_err(|e| input(e.to_string()))?;
            if !attached.is_empty() {
                model = Model::build(&desc).map_err(|e| input(e.to_string()))?;
                scaled.description = desc;
                let list: Vec<String> = attached
                    .iter()
                    .map(|a| format!("{} ({}, {:.1} mm)", a.name, a.body, a.spread_mm))
                    .collect();
                warnings.push(format!(
                    "{} marker(s) the model does not name were attached to the segments that carry them (the largest SD of their distances to that segment's joint centres and markers): {}",
                    attached.len(),
                    list.join(", ")
                ));
                for a in &attached {
                    if let Some(i) = model.marker(&a.name) {
                        tracked_markers.push((i, a.point));
                    }
                }
            }
            let moving: Vec<String> = left
                .iter()
                .filter(|(_, why)| !why.contains("too few"))
                .map(|(n, why)| format!("{n} ({why})"))
                .collect();
            if !moving.is_empty() {
                warnings.push(format!(
                    "marker(s) the model does not name and no segment carries are not tracked: {}",
                    moving.join(", ")
                ));
            }
            scaled.attached.extend(attached);
        }
    }
    setup.extra_markers_ms = lap();
    if settings.refine_markers {
        let (desc, refinement) = refine_marker_placement(
            &scaled.description,
            &scaled.static_qpos,
            &traj,
            &tracked_markers,
            REFINE_FRAMES,
            REFINE_ROUNDS,
            REFINE_PRIOR,
        )
        .map_err(|e| input(e.to_string()))?;
        let far: Vec<String> = refinement
            .moved_mm
            .iter()
            .filter(|(_, &mm)| mm > REFINE_WARN_MM)
            .map(|(n, mm)| format!("{n} {mm:.0} mm"))
            .collect();
        if !far.is_empty() {
            warnings.push(if scaled_from == "static" {
                format!(
                    "over this trial some markers sit far from where the static trial placed them on their segments ({}): moved or relabelled between the trials? Their placement refined on this trial is used",
                    far.join(", ")
                )
            } else {
                format!(
                    "over this trial some markers sit far from where its first frames placed them on their segments ({}): skin moving over the bone, or a marker moved? Their placement refined on the whole trial is used",
                    far.join(", ")
                )
            });
        }
        model = Model::build(&desc).map_err(|e| input(e.to_string()))?;
        scaled.description = desc;
        scaled.refinement = Some(refinement);
    }
    setup.refinement_ms = lap();
    // A third rotation at an ankle whose foot turns on its shank as no flexion and subtalar
    // joint do (the default variant; after the placement's refinement, which the two-rotation
    // model's fit was made with).
    if settings.variant == Variant::Default {
        // The frames the placement's refinement posed, or as many posed here.
        let posed_here;
        let posed = match &scaled.refinement {
            Some(r) if !r.poses.is_empty() => &r.poses,
            _ => {
                posed_here = crate::model::scale::pose_frames(
                    &scaled.description,
                    &scaled.static_qpos,
                    &traj,
                    &tracked_markers,
                    crate::model::scale::ANKLE_FIT_FRAMES,
                )
                .map_err(|e| input(e.to_string()))?;
                &posed_here
            }
        };
        let (desc, start, fits) = crate::model::scale::ankle_rotation_fit(
            &scaled.description,
            &scaled.static_qpos,
            &traj,
            &tracked_markers,
            posed,
        )
        .map_err(|e| input(e.to_string()))?;
        let added: Vec<&crate::model::scale::AnkleFit> = fits.iter().filter(|f| f.added).collect();
        if !added.is_empty() {
            let new_model = Model::build(&desc).map_err(|e| input(e.to_string()))?;
            tracked_markers = tracked_markers
                .iter()
                .filter_map(|&(m, p)| new_model.marker(&model.marker_name[m]).map(|i| (i, p)))
                .collect();
            let list: Vec<String> = added
                .iter()
                .map(|f| {
                    format!(
                        "{} ({} markers {:.1} mm RMS from the best poses with three rotations, {:.1} mm with two)",
                        if f.side == "l" { "left" } else { "right" },
                        f.markers.join(", "),
                        f.three_rotations_mm,
                        f.two_rotations_mm
                    )
                })
                .collect();
            warnings.push(format!(
                "a third rotation at the ankle (the foot about the shank's long axis: ankle_rotation), from the trial's motion: {}",
                list.join("; ")
            ));
            model = new_model;
            scaled.description = desc;
            scaled.static_qpos = start;
        }
        scaled.ankle = fits;
        // The shoulder girdles' joints where the acromion markers turn about another point
        // of the thorax (no new coordinates: the same pose layout).
        let (desc, fits) = crate::model::scale::functional_shoulder_centres(
            &scaled.description,
            &traj,
            &tracked_markers,
        )
        .map_err(|e| input(e.to_string()))?;
        let used: Vec<String> = fits
            .iter()
            .filter(|f| f.used)
            .map(|f| {
                format!(
                    "{} ({}SHO {:.1} mm RMS from a sphere about the fitted centre, {:.1} mm about the model's; moved {:.0}, {:.0}, {:.0} mm)",
                    if f.side == "l" { "left" } else { "right" },
                    f.side.to_uppercase(),
                    f.fitted_mm,
                    f.model_mm,
                    f.moved_mm[0],
                    f.moved_mm[1],
                    f.moved_mm[2]
                )
            })
            .collect();
        if !used.is_empty() {
            warnings.push(format!(
                "the shoulder girdle's joint from the trial's motion (the acromion marker turns about it on the thorax): {}",
                used.join("; ")
            ));
            model = Model::build(&desc).map_err(|e| input(e.to_string()))?;
            scaled.description = desc;
        }
        scaled.shoulder = fits;
    }
    setup.joint_fits_ms = lap();
    // What residual analysis chose for the tracked markers, as a note on the run.
    if settings
        .condition
        .filter
        .is_some_and(|f| f.residual_analysis)
    {
        let chosen: Vec<(f64, f64)> = tracked_markers
            .iter()
            .filter_map(|&(_, p)| {
                let m = report.markers.get(p)?;
                Some((m.cutoff_hz?, m.noise_mm?))
            })
            .collect();
        if let Some(text) = crate::signal::residual::describe_choices(&chosen) {
            warnings.push(format!("residual analysis: the tracked markers' {text}"));
        }
    }
    Ok(Prepared {
        warnings,
        traj,
        scaled,
        scaled_from,
        model,
        mapping,
        tracked_markers,
        own_points,
        setup,
    })
}

/// The rest of a pass from its preparation (`t0`: when the pass began): the hierarchy, the
/// span reconstructed, the initial pose, the ground reactions and the simulation.
#[allow(clippy::needless_range_loop)] // frames index several per-frame arrays
fn simulate(
    trial: &C3d,
    settings: &Settings,
    prepared: Prepared,
    t0: f64,
    progress: &mut dyn FnMut(usize, usize) -> bool,
    clock: &dyn Fn() -> f64,
    on_frame: &mut dyn FnMut(FrameView<'_>),
) -> Result<Reconstruction, ReconstructError> {
    let input = |e: String| ReconstructError::Input(e);
    let Prepared {
        mut warnings,
        traj,
        scaled,
        scaled_from,
        model,
        mapping,
        tracked_markers,
        own_points,
        setup,
    } = prepared;
    // The singularity-robust cutoff. With the automatic root-first levels 1e-3 of the most
    // mobile markers' inverse effective mass: a segment seen by few markers close to one
    // line (a thigh by its wand alone while the shank is hidden, the thorax across the
    // abdomen's lever on a thoracic joint) keeps its weakly seen rotation, which 1e-2 drops
    // (docs/decisions.md); with the paper's levels or a hierarchy given, the controller's
    // 1e-2 (the paper's levels diverge at 1e-3). A cutoff given is used, but a thoracic joint
    // caps it at 1e-3 with the root-first levels.
    let root_first = settings.hierarchy.is_none() && settings.level_rule() == LevelRule::RootFirst;
    let mut eps = settings.singular_threshold.unwrap_or(if root_first {
        ROOT_FIRST_SINGULAR_THRESHOLD
    } else {
        settings.control.singular_threshold
    });
    if scaled.dimensions.thoracic_joint && root_first && eps > THORACIC_SINGULAR_THRESHOLD {
        warnings.push(format!(
            "with the thoracic joint the singularity-robust cutoff is {THORACIC_SINGULAR_THRESHOLD:e} (not {eps:e}): the thorax's sway across the abdomen is some 1/100 as mobile as the hands"
        ));
        eps = THORACIC_SINGULAR_THRESHOLD;
    }
    let capped;
    let settings = if eps != settings.control.singular_threshold {
        let mut c = settings.clone();
        c.control.singular_threshold = eps;
        capped = c;
        &capped
    } else {
        settings
    };
    // Levels.
    let marker_ids: Vec<usize> = tracked_markers.iter().map(|t| t.0).collect();
    let levels: Vec<Vec<usize>> = match &settings.hierarchy {
        Some(h) => {
            let mut out = Vec::new();
            for lvl in &h.levels {
                let mut l = Vec::new();
                for name in lvl {
                    match model.marker(name) {
                        Some(i) if marker_ids.contains(&i) => l.push(i),
                        Some(_) => {
                            warnings.push(format!("hierarchy: marker {name} is not in the trial"))
                        }
                        None => {
                            return Err(input(format!(
                                "hierarchy: the model has no marker '{name}'"
                            )))
                        }
                    }
                }
                out.push(l);
            }
            out
        }
        None => levels_by_rule(&model, &marker_ids, settings.level_rule()),
    };
    let level_of = |m: usize| levels.iter().position(|l| l.contains(&m));
    let tracked: Vec<(usize, usize, usize)> = tracked_markers
        .iter()
        .filter_map(|&(m, p)| level_of(m).map(|l| (m, p, l)))
        .collect();
    if settings.hierarchy.is_some() {
        let unlisted: Vec<&str> = scaled
            .attached
            .iter()
            .filter(|a| model.marker(&a.name).is_some_and(|m| level_of(m).is_none()))
            .map(|a| a.name.as_str())
            .collect();
        if !unlisted.is_empty() {
            warnings.push(format!(
                "attached markers the hierarchy does not list are not tracked: {}",
                unlisted.join(", ")
            ));
        }
    }

    // Reconstruct where the subject is seen: from the first to the last frame with three
    // quarters of the most tracked markers any frame has (and at least three). A subject
    // walking into the volume is otherwise posed from a few markers and starts far off; one
    // leaving it is driven by fewer and fewer markers, then by none (fp_type3 flailed and
    // diverged there). Later frames are dropped from the trajectories and the results.
    let seen: Vec<usize> = (0..traj.frames)
        .map(|f| {
            tracked
                .iter()
                .filter(|&&(_, p, _)| own_points[p] && traj.is_valid(f, p))
                .count()
        })
        .collect();
    let most = seen.iter().copied().max().unwrap_or(0);
    let enough = (3 * most).div_ceil(4).max(3);
    let first = (0..traj.frames)
        .find(|&f| seen[f] >= enough)
        .ok_or_else(|| input("no frame has three tracked markers".into()))?;
    let end = (0..traj.frames)
        .rposition(|f| seen[f] >= enough)
        .map_or(traj.frames, |l| l + 1);
    let tracked_count = tracked.iter().filter(|t| own_points[t.1]).count();
    if first > 0 {
        warnings.push(format!(
            "the reconstruction starts at frame {} (earlier frames have fewer than {enough} of the {tracked_count} tracked model markers)",
            traj.first_frame + first as u32,
        ));
    }
    let mut traj = traj;
    if end < traj.frames {
        warnings.push(format!(
            "the reconstruction ends at frame {} (later frames have fewer than {enough} of the {tracked_count} tracked model markers)",
            traj.first_frame + end as u32 - 1,
        ));
        let n = traj.count();
        traj.pos.truncate(end * n);
        traj.vel.truncate(end * n);
        traj.acc.truncate(end * n);
        traj.state.truncate(end * n);
        traj.frames = end;
    }
    let traj = traj;

    // Substeps per frame: in each frame interval the fastest tracked marker moves at most
    // max_step_mm per step (so slow phases take one step per frame and a fast throw's
    // release takes many); `settings.substeps` fixes the count instead.
    let n_pts = traj.count();
    let speed = |f: usize| {
        tracked
            .iter()
            .map(|&(_, p, _)| f * n_pts + p)
            .filter(|&i| traj.state[i] != crate::signal::SampleState::Missing)
            .map(|i| Vector3::from(traj.vel[i]).norm())
            .fold(0.0f64, f64::max)
    };
    let frame_speed: Vec<f64> = (0..traj.frames).map(speed).collect();
    // However slow the markers, a step stays within STABLE_SHARE of the longest the gains'
    // loops stay stable at: a 50 Hz trial's one step per frame (20 ms) made a still foot's
    // ankle oscillate, frame against frame, growing.
    let stable_substeps =
        (1.0 / (traj.rate * STABLE_SHARE * settings.control.stable_step())).ceil();
    let stable_substeps = if stable_substeps.is_finite() {
        (stable_substeps as usize).clamp(1, MAX_SUBSTEPS)
    } else {
        1
    };
    let substeps_of: Vec<usize> = (0..traj.frames)
        .map(|f| {
            let v = frame_speed[f].max(frame_speed[(f + 1).min(traj.frames - 1)]);
            settings
                .substeps
                .unwrap_or_else(|| {
                    (((v / traj.rate) / (settings.max_step_mm / 1000.0)).ceil() as usize)
                        .max(stable_substeps)
                })
                .clamp(1, MAX_SUBSTEPS)
        })
        .collect();
    let substeps = substeps_of.iter().copied().max().unwrap_or(1);
    let divergence_frames = (settings.divergence_s * traj.rate).ceil().max(1.0) as usize;

    // Initial pose: root from the pelvis markers, then converged pose solves at frames 0, 1, 2.
    let mut data = Data::new(&model);
    data.gravity = Vector3::from(traj.gravity);
    let frame_targets = |f: usize| frame_targets(&tracked, &traj, f);
    data.qpos.copy_from_slice(&scaled.static_qpos);
    // The root from the pelvis landmarks, else from a rigid fit of the markers on the pelvis
    // (a cluster, in a trial whose landmarks were taken off).
    let pelvis_at = |f: usize| {
        root_pose_from_pelvis(|n| {
            let m = mapping.mapped.iter().find(|x| x.model == n)?;
            traj.is_valid(f, m.index)
                .then(|| Vector3::from(traj.pos[f * n_pts + m.index]))
        })
        .or_else(|| {
            crate::model::scale::root_pose_from_root_markers(&model, |m| {
                let &(_, p, _) = tracked.iter().find(|t| t.0 == m)?;
                traj.is_valid(f, p)
                    .then(|| Vector3::from(traj.pos[f * n_pts + p]))
            })
        })
    };
    if let Some((p, q)) = pelvis_at(first) {
        data.qpos[0..3].copy_from_slice(p.as_slice());
        data.qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    }
    // The state from the markers: a converged pose solve at frame f (from the current pose),
    // others at f + 1 and f + 2, and the velocity at f from them by the second-order
    // one-sided difference (−3 q₀ + 4 q₁ − q₂) / 2h. The forward difference (q₁ − q₀) / h is
    // off by q̈ h / 2, and the controller's first frames then spend torque taking that error
    // out (on the exact synthetic gait, the left hip's rotation moment at frame 0 was half
    // the truth's).
    let pose_from_markers = |data: &mut Data, f: usize, iterations: usize| {
        solve_pose(&model, data, &frame_targets(f), iterations, 1e-6);
        let q0 = data.qpos.clone();
        let mut v0 = vec![0.0; model.nv];
        if f + 1 < traj.frames {
            solve_pose(&model, data, &frame_targets(f + 1), iterations / 2, 1e-6);
            let q1 = data.qpos.clone();
            crate::control::configuration_difference(&model, &q1, &q0, &mut v0);
            if f + 2 < traj.frames {
                solve_pose(&model, data, &frame_targets(f + 2), iterations / 2, 1e-6);
                let mut d2 = vec![0.0; model.nv];
                crate::control::configuration_difference(&model, &data.qpos, &q0, &mut d2);
                for (v, d) in v0.iter_mut().zip(&d2) {
                    *v = 2.0 * *v - 0.5 * d;
                }
            }
        }
        v0.iter_mut().for_each(|v| *v *= traj.rate);
        data.qpos.copy_from_slice(&q0);
        data.qvel.copy_from_slice(&v0);
    };
    pose_from_markers(&mut data, first, 200);
    // Segments whose markers all appear after the start (a foot that walks into the volume
    // a few frames after the pelvis) would otherwise start, and be held by the joint task,
    // in the static trial's pose, and their markers appear far from where the model has
    // them: their joints take the pose solved where those markers first appear, however
    // late.
    let mut q_ref = data.qpos.clone();
    let (unseen, unseen_paths) =
        pose_unseen_at_start(&model, &mut data, &mut q_ref, &tracked, &traj, first);
    if !unseen.is_empty() {
        let mut at: Vec<usize> = unseen.iter().map(|u| u.1).collect();
        at.sort_unstable();
        at.dedup();
        let groups: Vec<String> = at
            .iter()
            .map(|&g| {
                // The segment nearest the root names its chain (the talus its foot); a
                // chain's distal part seen later than its proximal one is named apart.
                let bodies: Vec<&str> = unseen
                    .iter()
                    .filter(|u| u.1 == g)
                    .filter(|u| {
                        !model.body_parent[u.0]
                            .is_some_and(|p| unseen.iter().any(|v| v.0 == p && v.1 == g))
                    })
                    .map(|u| model.body_name[u.0].as_str())
                    .collect();
                format!(
                    "{} (frame {})",
                    bodies.join(", "),
                    traj.first_frame + g as u32
                )
            })
            .collect();
        warnings.push(format!(
            "at the start no marker on {} is seen yet: posed as where the markers first appear instead of as in the static pose, held still, then carried over up to {:.1} s before it to how they move there",
            groups.join("; "),
            APPEARANCE_LEAD_S
        ));
    }
    // The joint task's reference: the start's pose, with the unseen segments' from where
    // their chains are seen.
    let q_ref = {
        let mut r = data.qpos.clone();
        for &(b, _) in &unseen {
            let (nq, _) = model.joint_kind[b].sizes();
            let a = model.qpos_adr[b];
            r[a..a + nq].copy_from_slice(&q_ref[a..a + nq]);
        }
        r
    };

    // Within the span, frames with fewer than `enough` markers (the subject hidden, or out
    // of the volume and back): the model follows only the markers seen there, which cannot
    // hold it (it drifts, or falls), so error-based divergence is not judged there and the
    // model is posed again from the markers where they return.
    let lost: Vec<(usize, usize)> = {
        let mut spans = Vec::new();
        let mut f = first;
        while f < end {
            if seen[f] < enough {
                let a = f;
                while f < end && seen[f] < enough {
                    f += 1;
                }
                spans.push((a, f));
            }
            f += 1;
        }
        spans
    };
    if !lost.is_empty() {
        let frames_lost: usize = lost.iter().map(|(a, b)| b - a).sum();
        let list = lost
            .iter()
            .take(5)
            .map(|&(a, b)| {
                let (a, b) = (traj.first_frame + a as u32, traj.first_frame + b as u32 - 1);
                if a == b {
                    format!("{a}")
                } else {
                    format!("{a}–{b}")
                }
            })
            .collect::<Vec<_>>()
            .join(", ");
        warnings.push(format!(
            "{frames_lost} frames ({list}{}) have fewer than {enough} of the {tracked_count} tracked model markers: the model there follows only the markers seen, and is posed again from the markers where they return",
            if lost.len() > 5 { ", …" } else { "" }
        ));
    }

    // Measured ground reactions on the feet.
    let ground = if settings.force_plates {
        let (g, w) = ground::GroundReactions::from_trial(
            trial,
            &traj,
            &model,
            &tracked,
            settings.condition.filter.as_ref(),
        );
        warnings.extend(w);
        g
    } else {
        ground::GroundReactions::default()
    };

    let mut cd = ControlData::new(&model);
    let nlev = levels.len();
    let loop_start = clock();
    let mut targets: Vec<Vec<MarkerTarget>> = vec![Vec::new(); nlev];
    // Per tracked marker: whether it had a target at the step before, and the blend that
    // takes it in where it has just appeared ([`Appearance`]). Markers seen where the pose
    // was solved from the markers (the start, a return from hiding) need none.
    let mut had_target = vec![false; tracked.len()];
    let mut appearing: Vec<Option<Appearance>> = vec![None; tracked.len()];
    let mut posed_here = true;
    let frames = traj.frames;
    let mut out = Recorder::new(frames);
    let mut over = 0usize;
    let mut qtmp = vec![0.0; model.nq];
    let mut cost = StepCost::default();
    let stream_names: Vec<String> = tracked
        .iter()
        .map(|&(m, _, _)| model.marker_name[m].clone())
        .collect();
    let stream_parents: Vec<i32> = model
        .body_parent
        .iter()
        .map(|p| p.map_or(-1, |x| x as i32))
        .collect();
    // What is applied to the feet, frame by frame (the page draws it while the run goes on).
    let trace = ground.trace(first, frames - first, traj.up);
    let stream_feet = trace.foot_names(&model);
    let stream_marker_bodies: Vec<i32> = tracked
        .iter()
        .map(|&(m, _, _)| model.marker_body[m] as i32)
        .collect();
    let mut stream_model = Vec::with_capacity(tracked.len());
    let mut stream_measured = Vec::with_capacity(tracked.len());
    let mut stream_filled = Vec::with_capacity(tracked.len());
    // Segments hidden for a while (every marker on them and further out missing, the
    // subject seen): carried along a path from where they were last seen to where they are
    // seen again, instead of being held toward the initial pose.
    let segment_gaps = hidden_segments(&model, &tracked, &traj, first, &seen, enough);
    if !segment_gaps.is_empty() {
        warnings.push(describe_hidden_segments(
            &model,
            &segment_gaps,
            traj.first_frame,
        ));
    }
    let unmeasured = unmeasured_spans(
        &model,
        &tracked,
        first,
        traj.frames,
        traj.first_frame,
        &unseen,
        &segment_gaps,
        &lost,
    );
    let mut paths: Vec<HiddenPath> = unseen_paths;
    let mut q_ref_now = q_ref.clone();
    // The return poses' solves' workspace, where there are gaps.
    let mut ik = (!segment_gaps.is_empty()).then(|| data.clone());
    for f in first..frames {
        let hidden = seen[f] < enough;
        // A path ends where its segment's markers are seen again; those starting at the
        // frame after this one begin here, from this state, toward the pose solved there.
        if paths.iter().any(|p| p.ret.is_some_and(|r| r <= f)) {
            paths.retain(|p| p.ret.is_none_or(|r| r > f));
            restore_reference(&q_ref, &mut q_ref_now, &mut cd);
        }
        let starting: Vec<&SegmentGap> = segment_gaps.iter().filter(|g| g.start == f + 1).collect();
        if let (false, Some(ik)) = (starting.is_empty(), ik.as_mut()) {
            start_paths(&model, &data, ik, &tracked, &traj, &starting, &mut paths);
        }
        if f > first && !hidden && seen[f - 1] < enough {
            // As at the start: the root from the pelvis markers first (the model may have
            // fallen or turned far while hidden).
            if let Some((p, q)) = pelvis_at(f) {
                data.qpos[0..3].copy_from_slice(p.as_slice());
                data.qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
            }
            pose_from_markers(&mut data, f, 100);
            posed_here = true;
        }
        let mut substeps = substeps_of[f];
        let mut dt = 1.0 / (traj.rate * substeps as f64);
        let mut s = 0;
        while s < substeps {
            let t = (f as f64 + s as f64 / substeps as f64) / traj.rate;
            for p in &paths {
                p.reference_at(&model, t, &mut q_ref_now, &mut cd);
            }
            let c0 = clock();
            dynamics::kinematics(&model, &mut data);
            dynamics::velocities(&model, &mut data);
            dynamics::bias_forces(&model, &mut data);
            ground.apply(&mut data, traj.rate, t);
            let c1 = clock();
            for l in targets.iter_mut() {
                l.clear();
            }
            let at = traj.sample_time(t);
            for (k, &(m, p, l)) in tracked.iter().enumerate() {
                let Some(mut x) = at.as_ref().and_then(|at| traj.sample_at(p, at)) else {
                    had_target[k] = false;
                    appearing[k] = None;
                    continue;
                };
                if !had_target[k] && !posed_here && settings.appearance_blend_s > 0.0 {
                    // Just appeared: from where the model carries it, not by a jump.
                    let (w, v) = data.cvel[model.marker_body[m]];
                    let at_model = data.marker_pos[m];
                    let v_model = v + w.cross(&(at_model - data.origin));
                    appearing[k] = Some(Appearance {
                        t0: t,
                        length: settings.appearance_blend_s,
                        offset: at_model - Vector3::from(x[0]),
                        offset_vel: v_model - Vector3::from(x[1]),
                    });
                }
                had_target[k] = true;
                if let Some(a) = appearing[k] {
                    match a.offset_at(t - a.t0) {
                        Some(e) => {
                            for (xi, ei) in x.iter_mut().zip(e) {
                                for c in 0..3 {
                                    xi[c] += ei[c];
                                }
                            }
                        }
                        None => appearing[k] = None,
                    }
                }
                targets[l].push(MarkerTarget { marker: m, x });
            }
            posed_here = false;
            // The control law reads the mass matrix's factor only, in articulated-body
            // form (the matrix itself is not formed), and only where it forms its task
            // structure: a step solving the structure formed before does not read it.
            let reuse = formed_structure_holds(&model, &data, &mut cd, &settings.control, &targets);
            if !reuse {
                dynamics::factor_articulated(&model, &mut data);
            }
            let c2 = clock();
            dynamics::marker_bias_accelerations(&model, &mut data);
            let c3 = clock();
            cost.kinematics_us += c1 - c0;
            cost.factor_us += c2 - c1;
            cost.marker_bias_us += c3 - c2;
            if s == 0 {
                out.record(&model, &data, &cd, &tracked, &traj, f);
                let worst = out.errors[f]
                    .iter()
                    .copied()
                    .filter(|e| e.is_finite())
                    .fold(0.0, f64::max);
                // A marker far from its target (a jump, a mislabelled marker) makes the
                // controller push hard: take steps as small as the error, as for speed.
                let by_error =
                    ((worst / (settings.max_step_mm / 1000.0)).ceil() as usize).min(MAX_SUBSTEPS);
                if settings.substeps.is_none() && by_error > substeps {
                    substeps = by_error;
                    dt = 1.0 / (traj.rate * substeps as f64);
                }
                over = if worst > settings.divergence_error_m && !hidden {
                    over + 1
                } else {
                    0
                };
                let bad_state = data.qpos.iter().chain(&data.qvel).any(|v| !v.is_finite())
                    || data.qvel.iter().any(|v| v.abs() > 1e3);
                if bad_state || over > divergence_frames {
                    let mut reason = if bad_state {
                        "the state became non-finite or its velocities exploded".to_string()
                    } else {
                        format!(
                            "marker errors above {:.0} mm for {} frames",
                            settings.divergence_error_m * 1000.0,
                            over
                        )
                    };
                    if let Some(held) = held_at_limits(&model, &data.qpos, &settings.control) {
                        reason.push_str(&held);
                    }
                    if let Some(w) = unstable_step(settings, traj.rate) {
                        reason.push_str("; ");
                        reason.push_str(&w);
                    }
                    // When the state blew up, this frame's errors say nothing: name the
                    // markers that were worst at the frame before.
                    let errs = if bad_state && f > first {
                        &out.errors[f - 1]
                    } else {
                        &out.errors[f]
                    };
                    return Err(diverged(
                        &model,
                        &tracked,
                        errs,
                        traj.first_frame + f as u32,
                        t,
                        reason,
                    ));
                }
                if !progress(f + 1 - first, frames - first) {
                    return Err(ReconstructError::Cancelled(traj.first_frame + f as u32));
                }
            }
            let c4 = clock();
            let formed = cd.formations;
            let control = &settings.control;
            let q_ref = &q_ref_now;
            if !marker_space_step_reusing(&model, &data, &mut cd, control, &targets, q_ref, reuse) {
                // The formed structure failed this step: form it, with the factor.
                dynamics::factor_articulated(&model, &mut data);
                marker_space_step_reusing(&model, &data, &mut cd, control, &targets, q_ref, false);
            }
            let c5 = clock();
            cost.control_us += c5 - c4;
            if cd.formations > formed {
                cost.control_formed_us += c5 - c4;
            } else {
                cost.control_reused_us += c5 - c4;
            }
            cost.steps += 1;
            data.qacc.copy_from_slice(&cd.qacc);
            if s == 0 {
                out.qacc[f] = data.qacc.clone();
                out.torque[f] = cd.torque.clone();
                // The frame streamed once its torque is known (its first control step's).
                {
                    stream_model.clear();
                    stream_measured.clear();
                    stream_filled.clear();
                    for &(m, p, _) in &tracked {
                        let x = data.marker_pos[m];
                        stream_model.push([x.x, x.y, x.z]);
                        stream_measured.push(if traj.is_valid(f, p) {
                            traj.pos[f * n_pts + p]
                        } else {
                            [f64::NAN; 3]
                        });
                        stream_filled.push(traj.is_filled(f, p));
                    }
                    on_frame(FrameView {
                        frame: f - first,
                        frames: frames - first,
                        qpos: &data.qpos,
                        model: &stream_model,
                        measured: &stream_measured,
                        errors: &out.errors[f],
                        filled: &stream_filled,
                        names: &stream_names,
                        bodies: &out.bodies[f],
                        parents: &stream_parents,
                        marker_bodies: &stream_marker_bodies,
                        feet: &stream_feet,
                        loads: trace.loads.get(f - first).map_or(&[], |l| &l[..]),
                        torque: &out.torque[f],
                        qvel: &out.qvel[f],
                        scaled_model: &model,
                        up: traj.up,
                        mass_kg: scaled.mass_kg,
                        provisional: false,
                    });
                }
                // The last frame: its acceleration and torque from its own control step;
                // nothing is integrated past it.
                if f + 1 == frames {
                    break;
                }
            }
            for k in 0..model.nv {
                data.qvel[k] += data.qacc[k] * dt;
            }
            qtmp.copy_from_slice(&data.qpos);
            dynamics::integrate_positions(&model, &qtmp, &data.qvel, dt, &mut data.qpos);
            cost.integration_us += clock() - c5;
            s += 1;
        }
    }
    let wall = clock() - t0;
    cost.formations = cd.formations;
    cost.setup_ms = (loop_start - t0) * 1e3;
    cost.setup = SetupCost {
        initial_pose_ms: (cost.setup_ms
            - setup.conditioning_ms
            - setup.scaling_ms
            - setup.extra_markers_ms
            - setup.refinement_ms
            - setup.joint_fits_ms)
            .max(0.0),
        ..setup
    };
    cost.other_us = (wall - cost.setup_ms * 1e-3)
        - (cost.kinematics_us
            + cost.factor_us
            + cost.marker_bias_us
            + cost.control_us
            + cost.integration_us);
    cost.finish();
    // Single support on the plates: it weighs the subject and bounds the residual.
    let support = ground.single_support(&traj);
    let platform_mass = mass_from_platforms(&model, &out, &traj, &support, first);
    let single_support: Vec<usize> = support
        .iter()
        .map(|&(f, _)| f)
        .filter(|&f| f >= first)
        .collect();
    let mut summary = summarise(
        &model,
        &tracked,
        &out,
        &traj,
        first,
        substeps,
        wall,
        &scaled,
        scaled_from,
        settings,
        warnings,
        cost,
        &ground.report,
        &single_support,
    );
    summary.mass_from_platforms = platform_mass;
    summary.unmeasured = unmeasured;
    summary.warnings.extend(unstable_step(settings, traj.rate));
    let t_first = first as f64 / traj.rate;
    summary.events = cycles::trial_events(
        &trial.events,
        traj.rate,
        traj.first_frame,
        (t_first, (traj.frames - 1) as f64 / traj.rate),
    );
    // No strike in the file's events: found from the heel and toe markers, where the motion
    // is walking.
    let found = if summary.events.iter().any(|e| e.kind == "strike") {
        None
    } else {
        cycles::detect_gait_events(
            &|n: &str| model.marker(n),
            &out.marker_pos[first..],
            traj.rate,
            t_first,
            traj.up,
            traj.first_frame,
        )
    };
    let detected = found.is_some();
    if !detected {
        // The file's own events against the plates: one more than 2.5 frames (at least
        // 25 ms) from where a plate times that foot's landing or lift-off is named.
        let tolerance = (2.5 / traj.rate).max(0.025);
        let off: Vec<String> =
            cycles::disagreements_with_plates(&summary.events, &ground.report.contacts, tolerance)
                .iter()
                .map(|(e, t, plate)| {
                    format!(
                        "{} {} at {:.3} s (frame {}) is {:.0} ms {} plate {plate}'s {}",
                        e.side,
                        e.label,
                        e.time_s,
                        e.frame,
                        (t - e.time_s).abs() * 1000.0,
                        if e.time_s < *t { "before" } else { "after" },
                        if e.kind == "strike" {
                            "landing"
                        } else {
                            "lift-off"
                        },
                    )
                })
                .collect();
        if !off.is_empty() {
            summary.warnings.push(format!(
                "the file's events against the force plates' loads (20 N): {}; check those events (the gait cycles use the file's)",
                off.join("; ")
            ));
        }
    }
    if let Some(found) = found {
        summary.events.extend(found);
        // Timed by the plates where a foot landed on or left one cleanly.
        cycles::time_by_plates(
            &mut summary.events,
            &ground.report.contacts,
            traj.rate,
            traj.first_frame,
            (t_first, (traj.frames - 1) as f64 / traj.rate),
        );
    }
    summary.gait_cycles = cycles::gait_cycles(&summary.events, traj.rate, traj.first_frame);
    if detected {
        let count = |side: &str| {
            summary
                .gait_cycles
                .iter()
                .filter(|c| c.side == side)
                .count()
        };
        let plates = summary
            .events
            .iter()
            .filter(|e| e.source == "force plate")
            .count();
        summary.warnings.push(format!(
            "the file has no foot-strike events: strikes and foot offs found from the model's heel and toe markers, farthest ahead of and behind the pelvis (Zeni et al. 2008){}, give {} left and {} right strides; check them against the plots",
            match plates {
                0 => String::new(),
                1 => ", one of them timed by a force plate's load".to_string(),
                n => format!(", {n} of them timed by the force plates' loads"),
            },
            count("left"),
            count("right")
        ));
    }
    if let (Some(l), Some(r)) = (model.marker("LHEE"), model.marker("RHEE")) {
        let heel =
            |m: usize| -> Vec<[f64; 3]> { out.marker_pos[first..].iter().map(|p| p[m]).collect() };
        let (l, r) = (heel(l), heel(r));
        summary.gait_parameters = cycles::spatiotemporal(
            &summary.gait_cycles,
            &summary.events,
            [&l, &r],
            t_first,
            traj.rate,
            traj.up,
        );
    }
    summary.rigid_floor = segment_floors(&model, &tracked, &out, &traj, first);
    let over: Vec<String> = summary
        .rigid_floor
        .iter()
        .filter(|s| s.rms_mm >= FLOOR_WARN_MM)
        .map(|s| {
            format!(
                "{} ({}) {:.1} mm RMS, worst ≥ {:.0} mm (tracked at {:.1})",
                s.body,
                s.markers.join(", "),
                s.rms_mm,
                s.max_mm,
                s.reconstruction_rms_mm
            )
        })
        .collect();
    if !over.is_empty() {
        summary.warnings.push(format!(
            "markers that move against each other on one segment (soft tissue, a wobbling wand, a marker knocked, or a joint the model lacks): no rigid segment can carry them closer than {} (summary.json rigid_floor)",
            over.join("; ")
        ));
    }
    summary.range_excursions = range_excursions(
        &model,
        &out.qpos[first..],
        first as f64 / traj.rate,
        traj.rate,
    );
    if !summary.range_excursions.is_empty() {
        let list: Vec<String> = summary
            .range_excursions
            .iter()
            .take(4)
            .map(|e| {
                format!(
                    "{} {:.0}° past {:.0}…{:.0}° at {:.2} s ({} frames)",
                    e.coordinate, e.max_past_deg, e.range_deg[0], e.range_deg[1], e.at_s, e.frames
                )
            })
            .collect();
        let more = summary.range_excursions.len().saturating_sub(4);
        summary.warnings.push(format!(
            "the motion takes {} coordinate{} past the model's range of motion: {}{}{}",
            summary.range_excursions.len(),
            if summary.range_excursions.len() == 1 { "" } else { "s" },
            list.join(", "),
            if more > 0 { format!(" and {more} more (summary.json)") } else { String::new() },
            if settings.control.limit_margin.is_none() {
                "; --joint-limits holds the joints to their ranges, at some cost in marker error (docs/decisions.md)"
            } else {
                ""
            }
        ));
    }
    // The markers' worst frames against the model's best poses there: the model's limit, or
    // the tracking's?
    let worst = worst_frame_poses(
        &model,
        &tracked,
        &out,
        &traj,
        first,
        settings.control.limit_margin,
    );
    // (error, text) of the markers the model cannot place closer there, and of those the
    // tracking missed (a pose fits them at most half as far off).
    let (mut bound, mut missed) = (Vec::new(), Vec::new());
    for (&(m, _, _), w) in tracked.iter().zip(worst) {
        let Some(w) = w else { continue };
        let text = format!(
            "{} ({:.0} mm at frame {}, {:.0} in the best pose)",
            model.marker_name[m], w.error_mm, w.frame, w.prioritised_pose_mm
        );
        if w.prioritised_pose_mm >= MODEL_BOUND_SHARE * w.error_mm {
            bound.push((w.error_mm, text));
        } else if w.prioritised_pose_mm <= TRACKING_MISS_SHARE * w.error_mm {
            missed.push((w.error_mm, text));
        }
        if let Some(s) = summary.markers.get_mut(&model.marker_name[m]) {
            s.worst_frame = Some(w);
        }
    }
    // The worst few first, the rest counted.
    let listed = |mut v: Vec<(f64, String)>| {
        v.sort_by(|a, b| b.0.total_cmp(&a.0));
        let more = v.len().saturating_sub(WORST_FRAMES_LISTED);
        let names: Vec<String> = v
            .into_iter()
            .take(WORST_FRAMES_LISTED)
            .map(|x| x.1)
            .collect();
        format!(
            "{}{}",
            names.join(", "),
            if more > 0 {
                format!(" and {more} more (summary.json, markers' worst_frame)")
            } else {
                String::new()
            }
        )
    };
    if !bound.is_empty() {
        summary.warnings.push(format!(
            "at their worst frames no pose of the model fits these markers much closer, with the controller's priorities: the model (its joints, scaling or the markers' placement) or the data there (soft tissue, a marker artefact), not the tracking: {}",
            listed(bound)
        ));
    }
    if !missed.is_empty() {
        summary.warnings.push(format!(
            "at their worst frames the tracking fell behind these markers (a pose of the model with the controller's priorities fits them at most half as far off): {}",
            listed(missed)
        ));
    }
    // Frames before the first with three tracked markers were not reconstructed: the
    // results (and the trajectories they pair with) start at that frame; times stay the
    // trial's (s from its first frame).
    let mut traj = traj;
    if first > 0 {
        for v in [
            &mut out.qpos,
            &mut out.qvel,
            &mut out.qacc,
            &mut out.torque,
            &mut out.errors,
        ] {
            v.drain(..first);
        }
        out.marker_pos.drain(..first);
        out.bodies.drain(..first);
        let n = traj.count();
        traj.pos.drain(..first * n);
        traj.vel.drain(..first * n);
        traj.acc.drain(..first * n);
        traj.state.drain(..first * n);
        traj.frames -= first;
        traj.first_frame += first as u32;
    }
    debug_assert!(trace.loads.is_empty() || trace.loads.len() == out.qpos.len());
    let ground = trace;
    summary.force_platforms = ground.outlines.clone();
    Ok(Reconstruction {
        model,
        rate: traj.rate,
        first_frame: traj.first_frame,
        time: (first..frames).map(|f| f as f64 / traj.rate).collect(),
        qpos: out.qpos,
        qvel: out.qvel,
        qacc: out.qacc,
        torque: out.torque,
        marker_pos: out.marker_pos,
        bodies: out.bodies,
        tracked,
        errors: out.errors,
        trajectories: traj,
        scaled,
        ground,
        summary,
    })
}

/// How long before its markers appear a segment not yet seen at the start begins to move
/// toward the pose and velocity solved where they appear, s ([`pose_unseen_at_start`]).
const APPEARANCE_LEAD_S: f64 = 0.2;

/// The segments of which no tracked marker (on them or on a segment further out) is seen at
/// the span's first frame `first`, but one is later. Without a pose of their own such a
/// segment starts, and is held by the joint task, in the static pose, and its markers appear
/// far from where the model has them (fp_type3's right foot, 24 mm); however late they
/// appear, a pose solved (from `data`'s) where the first of them appears is of the trial
/// and the static one is not. Each such segment's joint is given a path ([`HiddenPath`])
/// that ends at that pose and at the velocity solved from the frame after, and starts
/// [`APPEARANCE_LEAD_S`] before (or at the start) at rest, where it held until then: its
/// markers appear where and as they move (a shank appearing while it swings was held still,
/// and its marker, blended in from the model's velocity, went 48 mm off). `data` gets the
/// paths' start; the rest of the body keeps its velocity.
///
/// `q_ref`, the joint task's reference, gets each such segment's coordinates from the pose
/// solved where the last of the segments further out on its chain appears: a shank seen
/// before its foot (fp_type4: one shank marker, no heel) has a rotation its markers do not
/// show until the foot's do, which the joint task holds meanwhile, and the foot posed where
/// its markers appear sits on the shank as that later pose has it.
///
/// Returns (body, frame) for each segment posed so, in body order, and the paths.
fn pose_unseen_at_start(
    model: &Model,
    data: &mut Data,
    q_ref: &mut [f64],
    tracked: &[(usize, usize, usize)],
    traj: &Trajectories,
    first: usize,
) -> (Vec<(usize, usize)>, Vec<HiddenPath>) {
    let unseen: Vec<(usize, usize)> = subtree_points(model, tracked)
        .iter()
        .enumerate()
        .filter(|&(b, pts)| {
            model.joint_kind[b] != crate::model::JointKind::Free
                && !pts.iter().any(|&p| traj.is_valid(first, p))
        })
        .filter_map(|(b, pts)| {
            let appears = pts
                .iter()
                .filter_map(|&p| (first..traj.frames).find(|&f| traj.is_valid(f, p)))
                .min()?;
            Some((b, appears))
        })
        .collect();
    let mut paths = Vec::new();
    if unseen.is_empty() {
        return (unseen, paths);
    }
    // Per posed segment, the frame where the last posed segment of its subtree appears.
    let in_subtree = |u: usize, b: usize| {
        let mut x = Some(u);
        while let Some(y) = x {
            if y == b {
                return true;
            }
            x = model.body_parent[y];
        }
        false
    };
    let last: Vec<usize> = unseen
        .iter()
        .map(|&(b, g)| {
            unseen
                .iter()
                .filter(|&&(u, _)| in_subtree(u, b))
                .map(|u| u.1)
                .fold(g, usize::max)
        })
        .collect();
    let start_q = data.qpos.clone();
    let start_v = data.qvel.clone();
    let mut q = start_q.clone();
    let mut frames: Vec<usize> = unseen
        .iter()
        .map(|u| u.1)
        .chain(last.iter().copied())
        .collect();
    frames.sort_unstable();
    frames.dedup();
    let t_first = first as f64 / traj.rate;
    for g in frames {
        data.qpos.copy_from_slice(&start_q);
        solve_pose(model, data, &frame_targets(tracked, traj, g), 200, 1e-6);
        let qg = data.qpos.clone();
        let mut vg = vec![0.0; model.nv];
        if unseen.iter().any(|u| u.1 == g) && g + 1 < traj.frames {
            // The velocity from the markers seen at both frames: one appearing at the next
            // would read as a jump (s02's right foot cluster appears a marker a frame: its
            // RFT1 was 64 mm off three frames after the foot appeared, 23 mm now).
            let both: Vec<Target> = frame_targets(tracked, traj, g + 1)
                .into_iter()
                .filter(|t| {
                    tracked
                        .iter()
                        .any(|&(m, p, _)| m == t.marker && traj.is_valid(g, p))
                })
                .collect();
            solve_pose(model, data, &both, 100, 1e-6);
            crate::control::configuration_difference(model, &data.qpos, &qg, &mut vg);
            vg.iter_mut().for_each(|v| *v *= traj.rate);
            if !vg.iter().all(|v| v.is_finite()) {
                vg.fill(0.0);
            }
        }
        for (k, &(b, at)) in unseen.iter().enumerate() {
            let (nq, _) = model.joint_kind[b].sizes();
            let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
            if last[k] == g {
                q_ref[a..a + nq].copy_from_slice(&qg[a..a + nq]);
            }
            if at != g {
                continue;
            }
            let t1 = g as f64 / traj.rate;
            let t0 = (t1 - APPEARANCE_LEAD_S).max(t_first);
            let half = 0.5 * (t1 - t0);
            // At rest until t0, where the path starts: the state at the start is its start.
            let joint =
                match model.joint_kind[b] {
                    crate::model::JointKind::Hinge => {
                        let q0 = qg[a] - half * vg[d];
                        q[a] = q0;
                        PathJoint::Hinge {
                            q0,
                            v0: 0.0,
                            q1: qg[a],
                            v1: vg[d],
                        }
                    }
                    crate::model::JointKind::Ball => {
                        let end = nalgebra::UnitQuaternion::from_quaternion(
                            nalgebra::Quaternion::new(qg[a], qg[a + 1], qg[a + 2], qg[a + 3]),
                        );
                        let w1 = Vector3::new(vg[d], vg[d + 1], vg[d + 2]);
                        let start = end * nalgebra::UnitQuaternion::from_scaled_axis(-half * w1);
                        q[a..a + 4].copy_from_slice(&[start.w, start.i, start.j, start.k]);
                        PathJoint::Ball {
                            start,
                            w0: Vector3::zeros(),
                            r1: half * w1,
                            w1,
                        }
                    }
                    crate::model::JointKind::Free => continue,
                };
            paths.push(HiddenPath {
                body: b,
                ret: Some(g),
                t0,
                t1,
                joint,
            });
        }
    }
    data.qpos.copy_from_slice(&q);
    // The solves zero the velocities: the rest of the body keeps the start's.
    data.qvel.copy_from_slice(&start_v);
    for &(b, _) in &unseen {
        let (_, nv) = model.joint_kind[b].sizes();
        let d = model.dof_adr[b];
        data.qvel[d..d + nv].iter_mut().for_each(|v| *v = 0.0);
    }
    (unseen, paths)
}

/// Per body, the trajectory points of the tracked markers on it and on the segments further
/// out (its subtree's).
fn subtree_points(model: &Model, tracked: &[(usize, usize, usize)]) -> Vec<Vec<usize>> {
    let mut points: Vec<Vec<usize>> = vec![Vec::new(); model.nbody];
    for &(m, p, _) in tracked {
        let mut b = Some(model.marker_body[m]);
        while let Some(body) = b {
            points[body].push(p);
            b = model.body_parent[body];
        }
    }
    points
}

/// A segment hidden within the span: no tracked marker on it or on a segment further out is
/// valid (measured or filled) from frame `start` to the frame before `ret`, where one is seen
/// again (`None`: to the end). Frame indices into the trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SegmentGap {
    pub body: usize,
    pub start: usize,
    pub ret: Option<usize>,
}

/// Every segment hidden for a while after the span's first frame while the subject is
/// seen (frames with `seen[f] >= enough` throughout, and the frame before the gap too: a
/// subject hidden as a whole is posed again where it returns instead), in body order and
/// by start. A segment hidden from the first frame is [`pose_unseen_at_start`]'s.
pub fn hidden_segments(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    traj: &Trajectories,
    first: usize,
    seen: &[usize],
    enough: usize,
) -> Vec<SegmentGap> {
    let frames = traj.frames;
    let mut gaps = Vec::new();
    for (body, pts) in subtree_points(model, tracked).iter().enumerate() {
        if pts.is_empty() || model.joint_kind[body] == crate::model::JointKind::Free {
            continue;
        }
        let hidden = |f: usize| !pts.iter().any(|&p| traj.is_valid(f, p));
        let mut f = first + 1;
        while f < frames {
            if !hidden(f) || hidden(f - 1) {
                f += 1;
                continue;
            }
            let start = f;
            while f < frames && hidden(f) {
                f += 1;
            }
            let ret = (f < frames).then_some(f);
            let through = ret.unwrap_or(frames - 1);
            if (start - 1..=through).all(|g| seen[g] >= enough) {
                gaps.push(SegmentGap { body, start, ret });
            }
        }
    }
    gaps
}

/// The note on [`hidden_segments`]: which segments, over which frames (file numbers).
fn describe_hidden_segments(model: &Model, gaps: &[SegmentGap], first_frame: u32) -> String {
    // The outermost segment of each gap names it (the foot's gap also hides its toes).
    let inner = |g: &SegmentGap| {
        model.body_parent[g.body].is_some_and(|p| {
            gaps.iter()
                .any(|h| h.body == p && h.start == g.start && h.ret == g.ret)
        })
    };
    let named: Vec<String> = gaps
        .iter()
        .filter(|g| !inner(g))
        .map(|g| {
            let a = first_frame + g.start as u32;
            match g.ret {
                Some(r) => format!(
                    "{} (frames {a}–{})",
                    model.body_name[g.body],
                    first_frame + r as u32 - 1
                ),
                None => format!("{} (from frame {a} to the end)", model.body_name[g.body]),
            }
        })
        .collect();
    let shown = named.iter().take(6).cloned().collect::<Vec<_>>().join(", ");
    format!(
        "segments hidden for a while with every marker on them and further out: {shown}{}; their joints follow a smooth path from the pose where last seen to the one solved where seen again (held, to the end), so their angles and torques there are interpolated, not measured",
        if named.len() > 6 {
            format!(" and {} more", named.len() - 6)
        } else {
            String::new()
        }
    )
}

/// [`Summary::unmeasured`]: the segments no tracked marker is on (nor further out), those
/// not yet seen at the start (`unseen`: [`pose_unseen_at_start`]'s), those hidden for a
/// while (`gaps`), and the spans where the subject is hidden (`lost`, ends exclusive), in
/// that order. Frame indices into the trajectories (`frames` of them from `first`);
/// `first_frame` numbers them as the file does.
#[allow(clippy::too_many_arguments)]
fn unmeasured_spans(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    first: usize,
    frames: usize,
    first_frame: u32,
    unseen: &[(usize, usize)],
    gaps: &[SegmentGap],
    lost: &[(usize, usize)],
) -> Vec<Unmeasured> {
    let entry = |why: &'static str, a: usize, b: usize, bodies: &[usize]| Unmeasured {
        why,
        frames: [first_frame + a as u32, first_frame + b as u32],
        segments: bodies.iter().map(|&u| model.body_name[u].clone()).collect(),
        angles: bodies
            .iter()
            .flat_map(|&u| crate::export::joint_angle_names(model, u))
            .collect(),
        torques: bodies
            .iter()
            .flat_map(|&u| crate::export::joint_torque_names(model, u))
            .collect(),
    };
    let mut out = Vec::new();
    let last = frames.saturating_sub(1);
    let none: Vec<usize> = subtree_points(model, tracked)
        .iter()
        .enumerate()
        .filter(|&(b, pts)| pts.is_empty() && model.joint_kind[b] != crate::model::JointKind::Free)
        .map(|(b, _)| b)
        .collect();
    if !none.is_empty() {
        out.push(entry("no marker", first, last, &none));
    }
    let mut at: Vec<usize> = unseen.iter().map(|u| u.1).collect();
    at.sort_unstable();
    at.dedup();
    for g in at {
        let bodies: Vec<usize> = unseen.iter().filter(|u| u.1 == g).map(|u| u.0).collect();
        out.push(entry("not yet seen", first, g - 1, &bodies));
    }
    let mut spans: Vec<(usize, Option<usize>)> = gaps.iter().map(|g| (g.start, g.ret)).collect();
    spans.sort_unstable();
    spans.dedup();
    for (start, ret) in spans {
        let bodies: Vec<usize> = gaps
            .iter()
            .filter(|g| g.start == start && g.ret == ret)
            .map(|g| g.body)
            .collect();
        let (why, b) = match ret {
            Some(r) => ("hidden", r - 1),
            None => ("hidden to the end", last),
        };
        out.push(entry(why, start, b, &bodies));
    }
    let all: Vec<usize> = (0..model.nbody).collect();
    for &(a, b) in lost {
        out.push(entry("subject hidden", a, b - 1, &all));
    }
    out
}

/// How long a segment hidden to the end takes to come to rest, s ([`HiddenPath`]).
const HIDDEN_HOLD_S: f64 = 0.2;

/// The path a hidden segment's joint follows ([`hidden_segments`]): a cubic Hermite from
/// the state where it was last seen (t0) to the pose and velocity solved where it is seen
/// again (t1); a ball joint's in the rotation vector about its starting orientation.
#[derive(Debug, Clone)]
struct HiddenPath {
    body: usize,
    ret: Option<usize>,
    t0: f64,
    t1: f64,
    joint: PathJoint,
}

#[derive(Debug, Clone)]
enum PathJoint {
    Hinge {
        q0: f64,
        v0: f64,
        q1: f64,
        v1: f64,
    },
    Ball {
        start: nalgebra::UnitQuaternion<f64>,
        w0: Vector3<f64>,
        r1: Vector3<f64>,
        w1: Vector3<f64>,
    },
}

/// The cubic Hermite from (p0, m0) at s = 0 to (p1, m1) at s = 1 over `span` seconds, at
/// s: value, first and second time derivatives; before its start its start value and
/// velocity, past its end its end value and velocity, with no acceleration (a hold stays still, with no
/// feed-forward left over). Not the quintic the markers' targets use
/// (`signal::derivatives::quintic_hermite`): held to zero acceleration at both ends, the
/// path bows further from the motion over a gap (the synthetic gait's hidden knee 6.0°
/// off at worst against 4.8°).
fn hermite(s: f64, span: f64, p0: f64, m0: f64, p1: f64, m1: f64) -> [f64; 3] {
    if s >= 1.0 {
        return [p1, m1, 0.0];
    }
    if s < 0.0 {
        return [p0, m0, 0.0];
    }
    let (s2, s3) = (s * s, s * s * s);
    let (m0, m1) = (m0 * span, m1 * span);
    let p = (2.0 * s3 - 3.0 * s2 + 1.0) * p0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * p1
        + (s3 - s2) * m1;
    let d = (6.0 * s2 - 6.0 * s) * p0
        + (3.0 * s2 - 4.0 * s + 1.0) * m0
        + (-6.0 * s2 + 6.0 * s) * p1
        + (3.0 * s2 - 2.0 * s) * m1;
    let dd = (12.0 * s - 6.0) * p0
        + (6.0 * s - 4.0) * m0
        + (-12.0 * s + 6.0) * p1
        + (6.0 * s - 2.0) * m1;
    [p, d / span, dd / (span * span)]
}

impl HiddenPath {
    /// Writes the path's reference at time t into the joint's coordinates of `q_ref` and
    /// its DOFs' reference velocity and acceleration into `cd`.
    fn reference_at(&self, model: &Model, t: f64, q_ref: &mut [f64], cd: &mut ControlData) {
        let span = (self.t1 - self.t0).max(1e-9);
        let s = (t - self.t0) / span;
        let (a, d) = (model.qpos_adr[self.body], model.dof_adr[self.body]);
        match &self.joint {
            PathJoint::Hinge { q0, v0, q1, v1 } => {
                let [p, v, acc] = hermite(s, span, *q0, *v0, *q1, *v1);
                q_ref[a] = p;
                cd.ref_vel[d] = v;
                cd.ref_acc[d] = acc;
            }
            PathJoint::Ball { start, w0, r1, w1 } => {
                let mut r = Vector3::zeros();
                for k in 0..3 {
                    let [p, v, acc] = hermite(s, span, 0.0, w0[k], r1[k], w1[k]);
                    r[k] = p;
                    cd.ref_vel[d + k] = v;
                    cd.ref_acc[d + k] = acc;
                }
                let q = start * nalgebra::UnitQuaternion::from_scaled_axis(r);
                q_ref[a..a + 4].copy_from_slice(&[q.w, q.i, q.j, q.k]);
            }
        }
    }
}

/// Begins the paths of the segments hidden from the frame after this one (`data`'s state,
/// at its time t0): toward the pose solved (from this one, in `ik`) where each is seen
/// again, with the velocity from the frame after that; a segment hidden to the end comes
/// to rest over [`HIDDEN_HOLD_S`].
fn start_paths(
    model: &Model,
    data: &Data,
    ik: &mut Data,
    tracked: &[(usize, usize, usize)],
    traj: &Trajectories,
    starting: &[&SegmentGap],
    paths: &mut Vec<HiddenPath>,
) {
    let mut rets: Vec<Option<usize>> = starting.iter().map(|g| g.ret).collect();
    rets.sort_unstable();
    rets.dedup();
    for ret in rets {
        // The pose and velocity where seen again (none for a hold).
        // (A solve that did not give a finite pose leaves the segment to come to rest.)
        let end = ret.and_then(|r| {
            ik.qpos.copy_from_slice(&data.qpos);
            solve_pose(model, ik, &frame_targets(tracked, traj, r), 200, 1e-6);
            let q1 = ik.qpos.clone();
            let mut v1 = vec![0.0; model.nv];
            if r + 1 < traj.frames {
                solve_pose(model, ik, &frame_targets(tracked, traj, r + 1), 100, 1e-6);
                crate::control::configuration_difference(model, &ik.qpos, &q1, &mut v1);
                v1.iter_mut().for_each(|v| *v *= traj.rate);
            }
            q1.iter()
                .chain(&v1)
                .all(|v| v.is_finite())
                .then_some((q1, v1))
        });
        for g in starting.iter().filter(|g| g.ret == ret) {
            let t0 = (g.start - 1) as f64 / traj.rate;
            let t1 = ret.map_or(t0 + HIDDEN_HOLD_S, |r| r as f64 / traj.rate);
            let (a, d) = (model.qpos_adr[g.body], model.dof_adr[g.body]);
            let joint =
                match model.joint_kind[g.body] {
                    crate::model::JointKind::Hinge => {
                        let (q0, v0) = (data.qpos[a], data.qvel[d]);
                        let (q1, v1) = match &end {
                            Some((q, v)) => (q[a], v[d]),
                            None => (q0 + 0.5 * v0 * (t1 - t0), 0.0),
                        };
                        PathJoint::Hinge { q0, v0, q1, v1 }
                    }
                    crate::model::JointKind::Ball => {
                        let quat =
                            |q: &[f64]| {
                                nalgebra::UnitQuaternion::from_quaternion(
                                    nalgebra::Quaternion::new(q[a], q[a + 1], q[a + 2], q[a + 3]),
                                )
                            };
                        let start = quat(&data.qpos);
                        let w0 = Vector3::new(data.qvel[d], data.qvel[d + 1], data.qvel[d + 2]);
                        let (r1, w1) = match &end {
                            Some((q, v)) => (
                                (start.inverse() * quat(q)).scaled_axis(),
                                Vector3::new(v[d], v[d + 1], v[d + 2]),
                            ),
                            None => (0.5 * w0 * (t1 - t0), Vector3::zeros()),
                        };
                        PathJoint::Ball { start, w0, r1, w1 }
                    }
                    crate::model::JointKind::Free => continue,
                };
            paths.push(HiddenPath {
                body: g.body,
                ret: g.ret,
                t0,
                t1,
                joint,
            });
        }
    }
}

/// Back to the initial reference (still) for every joint, where a path has ended; the
/// paths still running write theirs again at the next step.
fn restore_reference(q_ref: &[f64], q_ref_now: &mut [f64], cd: &mut ControlData) {
    q_ref_now.copy_from_slice(q_ref);
    cd.ref_vel.fill(0.0);
    cd.ref_acc.fill(0.0);
}

/// A pose solve's targets at `frame`: each tracked marker (model marker, trajectory point,
/// level, as [`Reconstruction::tracked`]) valid there, at its conditioned position, weight 1.
pub fn frame_targets(
    tracked: &[(usize, usize, usize)],
    traj: &Trajectories,
    frame: usize,
) -> Vec<Target> {
    let n = traj.count();
    tracked
        .iter()
        .filter(|&&(_, p, _)| traj.is_valid(frame, p))
        .map(|&(m, p, _)| Target {
            marker: m,
            position: Vector3::from(traj.pos[frame * n + p]),
            weight: 1.0,
        })
        .collect()
}

/// Frames posed to attach the trial's other markers ([`attach_extra_markers`]).
const ATTACH_FRAMES: usize = 24;

/// The trial's points that no model marker maps to and that may be markers: not computed
/// by another program ([`is_computed_point`], or listed in POINT:ANGLES, FORCES, MOMENTS,
/// POWERS or SCALARS), and with the subject's label prefix when its mapped markers have
/// one (other prefixes are other subjects or objects). Named without the prefix, characters
/// other than letters, digits, '_', '-' and '.' replaced by '_'.
fn extra_marker_candidates(
    trial: &C3d,
    traj: &Trajectories,
    mapping: &crate::signal::mapping::Mapping,
) -> Vec<(String, usize)> {
    use crate::signal::mapping::{is_computed_point, strip_prefix};
    let prefixes = &trial.subject.label_prefixes;
    let prefix_of = |label: &str| {
        let rest = strip_prefix(label, prefixes);
        label[..label.len() - rest.len()].to_string()
    };
    let subject_prefix = mapping.mapped.first().map(|m| prefix_of(&m.label));
    let outputs = output_labels(trial);
    let mapped: Vec<usize> = mapping.mapped.iter().map(|m| m.index).collect();
    let mut out: Vec<(String, usize)> = Vec::new();
    for (i, label) in traj.labels.iter().enumerate() {
        if mapped.contains(&i) || label.trim().is_empty() {
            continue;
        }
        if subject_prefix
            .as_ref()
            .is_some_and(|p| prefix_of(label) != *p)
        {
            continue;
        }
        // Named for the result files (TRC columns are tab-separated, MJCF sites): letters,
        // digits, '_', '-' and '.' kept, anything else as '_'.
        let name: String = strip_prefix(label, prefixes)
            .trim()
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "_-.".contains(c) {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        if name.is_empty()
            || is_computed_point(&name)
            || outputs.contains(&name)
            || out.iter().any(|(n, _)| *n == name)
        {
            continue;
        }
        if (0..traj.frames).any(|f| traj.is_valid(f, i)) {
            out.push((name, i));
        }
    }
    out
}

/// The labels (without the subject's prefix) the file's POINT:ANGLES, FORCES, MOMENTS,
/// POWERS, SCALARS and REACTIONS name: points another program computed.
fn output_labels(trial: &C3d) -> Vec<String> {
    use crate::signal::mapping::strip_prefix;
    let prefixes = &trial.subject.label_prefixes;
    let mut outputs: Vec<String> = Vec::new();
    for name in [
        "ANGLES",
        "FORCES",
        "MOMENTS",
        "POWERS",
        "SCALARS",
        "REACTIONS",
    ] {
        outputs.extend(
            trial
                .strings("POINT", name)
                .iter()
                .map(|l| strip_prefix(l.trim(), prefixes).trim().to_string()),
        );
    }
    outputs
}

/// The points a reconstruction conditions, by index into `points` (the file's, repaired):
/// all but those another program computed (angles, forces, moments, powers, joint centres,
/// segment axes: [`crate::signal::mapping::is_computed_label`] or the file's output lists)
/// that no model marker is mapped to. A Plug-in Gait file from Nexus carries 150–300 such
/// points beside its ~40 markers, and filtering them was most of the set-up. `None` when
/// every point is kept.
pub(crate) fn marker_points(
    trial: &C3d,
    points: &crate::c3d::Points,
    mapping: &crate::signal::mapping::Mapping,
) -> Option<Vec<usize>> {
    use crate::signal::mapping::{is_computed_label, strip_prefix};
    let prefixes = &trial.subject.label_prefixes;
    let outputs = output_labels(trial);
    let keep: Vec<usize> = (0..points.count())
        .filter(|&i| {
            let label = &points.labels[i];
            let computed = is_computed_label(label, prefixes)
                || outputs
                    .iter()
                    .any(|o| o == strip_prefix(label, prefixes).trim());
            !computed || mapping.mapped.iter().any(|m| m.index == i)
        })
        .collect();
    (keep.len() < points.count()).then_some(keep)
}

/// The points a reconstruction conditions, from the file's: label swaps repaired
/// ([`checked_points`]), then the markers only ([`marker_points`]); with the swap checks'
/// warnings. The labels are mapped once, onto the generic model of the variant (the same
/// names and bodies as the scaled one), for both.
fn points_to_condition<'a>(
    c3d: &'a C3d,
    settings: &Settings,
) -> Result<ToCondition<'a>, ReconstructError> {
    let generic = crate::model::default::generic(settings.variant, &Default::default());
    let model = Model::build(&generic).map_err(|e| ReconstructError::Input(e.to_string()))?;
    let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
    // Repairs exchange samples, never labels: one mapping serves before and after.
    let mapping = map_labels(
        &c3d.points.labels,
        &c3d.points.descriptions,
        &c3d.subject.label_prefixes,
        &names,
        &settings.mapping,
    );
    let segments = segment_points(&model, &mapping);
    let (mut points, warnings) = checked_points(c3d, settings, &segments)?;
    let mut left_out = left_out_runs(&c3d.points, &points);
    let mut pooled = pooled_points(&model, &mapping, segments);
    if let Some(keep) = marker_points(c3d, &points, &mapping) {
        points = std::borrow::Cow::Owned(points.select(&keep));
        if !left_out.is_empty() {
            left_out = keep
                .iter()
                .map(|&i| std::mem::take(&mut left_out[i]))
                .collect();
        }
        // Renumbered into the points kept (every mapped point is).
        for g in &mut pooled {
            g.retain_mut(|i| match keep.binary_search(i) {
                Ok(k) => {
                    *i = k;
                    true
                }
                Err(_) => false,
            });
        }
        pooled.retain(|g| g.len() >= 2);
    }
    Ok(ToCondition {
        points,
        warnings,
        pooled,
        left_out,
    })
}

/// What [`points_to_condition`] gives: the points, the swap checks' warnings, and the sets
/// of their indices whose means the time-varying low-pass tests for bursts
/// ([`crate::signal::condition_segments`]): each limb's markers ([`limb_points`]) and each
/// other body's with two or more.
struct ToCondition<'a> {
    points: std::borrow::Cow<'a, crate::c3d::Points>,
    warnings: Vec<String>,
    pooled: Vec<Vec<usize>>,
    /// Per point of `points`, the runs the checks left out ([`Trajectories::left_out`]).
    left_out: Vec<Vec<(usize, usize)>>,
}

/// Per point, the runs of frames (0-based start, length) where `raw` has a valid sample and
/// `checked` (the same points after the checks) does not; empty when nothing was left out.
fn left_out_runs(
    raw: &crate::c3d::Points,
    checked: &crate::c3d::Points,
) -> Vec<Vec<(usize, usize)>> {
    use crate::signal::gaps::is_valid;
    let n = raw.count();
    if checked.count() != n || checked.frames != raw.frames || std::ptr::eq(raw, checked) {
        return Vec::new();
    }
    let runs: Vec<Vec<(usize, usize)>> = (0..n)
        .map(|i| {
            let left: Vec<bool> = (0..raw.frames)
                .map(|f| {
                    let k = f * n + i;
                    is_valid(raw.xyz[k], raw.residual[k])
                        && !is_valid(checked.xyz[k], checked.residual[k])
                })
                .collect();
            crate::signal::gaps::valid_runs(&left)
        })
        .collect();
    if runs.iter().all(Vec::is_empty) {
        Vec::new()
    } else {
        runs
    }
}

/// Per body of `model` with two or more markers that `mapping` maps, those markers' point
/// indices.
fn segment_points(model: &Model, mapping: &crate::signal::mapping::Mapping) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = vec![Vec::new(); model.nbody];
    for m in &mapping.mapped {
        if let Some(i) = model.marker(&m.model) {
            groups[model.marker_body[i]].push(m.index);
        }
    }
    groups.retain(|g| g.len() >= 2);
    for g in &mut groups {
        g.sort_unstable();
    }
    groups
}

/// The sets of points whose means the time-varying low-pass tests for bursts: each limb's
/// markers ([`limb_points`]), and each of `segments` ([`segment_points`]) not within a limb
/// (the pelvis's, the trunk's, the head's).
fn pooled_points(
    model: &Model,
    mapping: &crate::signal::mapping::Mapping,
    segments: Vec<Vec<usize>>,
) -> Vec<Vec<usize>> {
    let limbs = limb_points(model, mapping);
    let mut pooled: Vec<Vec<usize>> = segments
        .into_iter()
        .filter(|s| {
            !limbs
                .iter()
                .any(|l| s.iter().all(|i| l.binary_search(i).is_ok()))
        })
        .collect();
    pooled.extend(limbs);
    pooled
}

/// The markers' points of each limb of `model`: per highest body whose descendants form one
/// chain (neither it nor any body below it has two children: a thigh, shank and foot; a
/// shoulder girdle, upper arm, forearm and hand) and carry markers, the points of the
/// markers on it and below it, where they are more than its own. A joint's torque follows from the
/// accelerations of everything below it, so a burst anywhere down a limb is evidence its
/// joints need (the time-varying low-pass tests the limb's markers' mean for one:
/// [`crate::signal::condition_segments`]).
fn limb_points(model: &Model, mapping: &crate::signal::mapping::Mapping) -> Vec<Vec<usize>> {
    let nb = model.nbody;
    let mut children = vec![0usize; nb];
    for p in model.body_parent.iter().flatten() {
        children[*p] += 1;
    }
    let mut on: Vec<Vec<usize>> = vec![Vec::new(); nb];
    for m in &mapping.mapped {
        if let Some(i) = model.marker(&m.model) {
            on[model.marker_body[i]].push(m.index);
        }
    }
    // Bodies come after their parents: each body's chain test and points from its children.
    let mut chain = vec![true; nb];
    let mut below: Vec<Vec<usize>> = on.clone();
    for b in (0..nb).rev() {
        chain[b] = chain[b] && children[b] <= 1;
        if let Some(p) = model.body_parent[b] {
            chain[p] = chain[p] && chain[b];
            let mine = below[b].clone();
            below[p].extend(mine);
        }
    }
    (0..nb)
        .filter(|&b| {
            chain[b]
                && below[b].len() > on[b].len()
                && below[b].len() >= 2
                && !model.body_parent[b].is_some_and(|p| chain[p])
        })
        .map(|b| {
            let mut g = below[b].clone();
            g.sort_unstable();
            g
        })
        .collect()
}

/// The file's points with label swaps exchanged back and samples inconsistent with their
/// segment dropped ([`repair_by_segment_distances`]; unchanged when `settings.check_swaps`
/// is off), and warnings naming them. `segments` are the generic model's bodies' markers'
/// points ([`segment_points`]).
fn checked_points<'a>(
    c3d: &'a C3d,
    settings: &Settings,
    segments: &[Vec<usize>],
) -> Result<(std::borrow::Cow<'a, crate::c3d::Points>, Vec<String>), ReconstructError> {
    use std::borrow::Cow;
    if !settings.check_swaps {
        return Ok((Cow::Borrowed(&c3d.points), Vec::new()));
    }
    let Ok(to_m) = c3d.points.unit_to_metres() else {
        // Conditioning names the problem.
        return Ok((Cow::Borrowed(&c3d.points), Vec::new()));
    };
    let mut points = Cow::Borrowed(&c3d.points);
    let mut warnings = Vec::new();
    if !segments.is_empty() {
        if let Some((repaired, report)) = repair_by_segment_distances(&points, to_m, segments) {
            warnings = report.warnings(&repaired.labels, repaired.first_frame);
            points = Cow::Owned(repaired);
        }
    }
    // Technical clusters, told by their labels, are rigid by design: a sample far off its
    // cluster's shape is an artefact.
    let clusters =
        crate::model::clusters::Clusters::of(&points.labels, &c3d.subject.label_prefixes)
            .rigid_sets();
    if let Some((kept, off)) = drop_samples_off_their_cluster(&points, to_m, &clusters) {
        warnings.extend(off_cluster_warnings(&off, &kept.labels, kept.first_frame));
        points = Cow::Owned(kept);
    }
    Ok((points, warnings))
}

/// Whether `c3d`'s labels map LASI and RASI (with the settings' overrides) to points with a
/// valid sample.
fn has_pelvis_landmarks(c3d: &C3d, settings: &Settings) -> bool {
    let p = &c3d.points;
    pelvis_landmarks_seen(
        &p.labels,
        &p.descriptions,
        &c3d.subject.label_prefixes,
        settings,
        |i| p.valid_frames(i) > 0,
    )
}

/// Whether `labels` (with `descriptions`, `prefixes` and the settings' overrides) map LASI
/// and RASI to points `seen` says have a valid sample (true where no model can be built to
/// tell).
fn pelvis_landmarks_seen(
    labels: &[String],
    descriptions: &[String],
    prefixes: &[String],
    settings: &Settings,
    seen: impl Fn(usize) -> bool,
) -> bool {
    let generic = crate::model::default::generic(settings.variant, &Default::default());
    let Ok(model) = Model::build(&generic) else {
        return true;
    };
    let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
    let mapping = map_labels(labels, descriptions, prefixes, &names, &settings.mapping);
    ["LASI", "RASI"]
        .iter()
        .all(|n| mapping.index_of(n).is_some_and(&seen))
}

/// Whether `clusters` (those `c3d`'s labels name) would scale the model: a pelvis cluster
/// and both thighs', and no LASI and RASI ever seen in the file (what `inspect` and the page
/// show; [`clusters_stand_in`] decides the same on the conditioned trajectories).
pub fn scales_from_clusters(c3d: &C3d, clusters: &crate::model::clusters::Clusters) -> bool {
    clusters.usable() && !has_pelvis_landmarks(c3d, &Settings::default())
}

/// Whether a trial without a static one is scaled from its clusters: its labels name a
/// pelvis cluster and both thighs' ([`crate::model::clusters::Clusters::usable`]), and map
/// no LASI or RASI that is ever seen.
fn clusters_stand_in(trial: &C3d, traj: &Trajectories, settings: &Settings) -> bool {
    settings.extra_markers
        && crate::model::clusters::Clusters::of(&traj.labels, &trial.subject.label_prefixes)
            .usable()
        && !pelvis_landmarks_seen(
            &traj.labels,
            &traj.descriptions,
            &trial.subject.label_prefixes,
            settings,
            |i| (0..traj.frames).any(|f| traj.is_valid(f, i)),
        )
}

/// The first window of `frames` frames in which the most valid samples of all points are
/// seen: where a trial without a static trial is scaled.
fn scaling_window(traj: &Trajectories, frames: usize) -> usize {
    let n = traj.count();
    let seen: Vec<usize> = (0..traj.frames)
        .map(|f| (0..n).filter(|&p| traj.is_valid(f, p)).count())
        .collect();
    let mut best = (0usize, 0usize);
    let mut sum: usize = seen.iter().take(frames).sum();
    for start in 0..=traj.frames.saturating_sub(frames) {
        if start > 0 {
            sum = sum + seen[start + frames - 1] - seen[start - 1];
        }
        if sum > best.1 {
            best = (start, sum);
        }
    }
    best.0
}

struct Recorder {
    qpos: Vec<Vec<f64>>,
    qvel: Vec<Vec<f64>>,
    qacc: Vec<Vec<f64>>,
    torque: Vec<Vec<f64>>,
    marker_pos: Vec<Vec<[f64; 3]>>,
    bodies: Vec<Vec<[f64; 3]>>,
    errors: Vec<Vec<f64>>,
}

impl Recorder {
    fn new(frames: usize) -> Recorder {
        Recorder {
            qpos: vec![Vec::new(); frames],
            qvel: vec![Vec::new(); frames],
            qacc: vec![Vec::new(); frames],
            torque: vec![Vec::new(); frames],
            marker_pos: vec![Vec::new(); frames],
            bodies: vec![Vec::new(); frames],
            errors: vec![Vec::new(); frames],
        }
    }

    fn record(
        &mut self,
        model: &Model,
        data: &Data,
        cd: &ControlData,
        tracked: &[(usize, usize, usize)],
        traj: &Trajectories,
        f: usize,
    ) {
        self.qpos[f] = data.qpos.clone();
        self.qvel[f] = data.qvel.clone();
        self.qacc[f] = vec![0.0; model.nv];
        self.torque[f] = cd.torque.clone();
        self.marker_pos[f] = data.marker_pos.iter().map(|p| [p.x, p.y, p.z]).collect();
        self.bodies[f] = data.xpos.iter().map(|p| [p.x, p.y, p.z]).collect();
        let n = traj.count();
        self.errors[f] = tracked
            .iter()
            .map(|&(m, p, _)| {
                if traj.is_valid(f, p) {
                    (data.marker_pos[m] - Vector3::from(traj.pos[f * n + p])).norm()
                } else {
                    f64::NAN
                }
            })
            .collect();
    }
}

/// Where the joints are held within their ranges (`--joint-limits`: a margin inside them),
/// the hinges at a held limit in pose `qpos`, as a note for a divergence: the markers may ask
/// for more than the ranges allow. `None` with the default backstop (past the ranges) or off.
fn held_at_limits(model: &Model, qpos: &[f64], control: &ControlSettings) -> Option<String> {
    let margin = control.limit_margin.filter(|&m| m >= 0.0)?;
    let at: Vec<&str> = (0..model.nbody)
        .filter(|&b| model.joint_kind[b] == crate::model::JointKind::Hinge)
        .filter_map(|b| {
            let [lo, hi] = model.joint_range[b]?;
            let q = qpos[model.qpos_adr[b]];
            (q < lo + margin + 0.02 || q > hi - margin - 0.02)
                .then_some(model.joint_name[b].as_str())
        })
        .collect();
    Some(format!(
        "; the joints are held within their ranges of motion (--joint-limits){}: the markers may ask for more than the model's ranges allow (by default the joints are stopped 0.5 rad past them)",
        if at.is_empty() {
            String::new()
        } else {
            format!(", and {} are at their limits", at.join(", "))
        }
    ))
}

fn diverged(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    errors: &[f64],
    frame: u32,
    time: f64,
    reason: String,
) -> ReconstructError {
    let mut worst: Vec<(f64, &str)> = tracked
        .iter()
        .zip(errors)
        .filter(|(_, e)| e.is_finite())
        .map(|(&(m, _, _), &e)| (e, model.marker_name[m].as_str()))
        .collect();
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    let worst = worst
        .iter()
        .take(3)
        .map(|(e, n)| format!("{n} {:.0} mm", e * 1000.0))
        .collect::<Vec<_>>()
        .join(", ");
    let worst = if worst.is_empty() {
        "none (no tracked marker was seen at that frame)".to_string()
    } else {
        worst
    };
    ReconstructError::Diverged {
        frame,
        time,
        reason,
        worst,
    }
}

#[allow(clippy::too_many_arguments)]
fn summarise(
    model: &Model,
    tracked: &[(usize, usize, usize)],
    out: &Recorder,
    traj: &Trajectories,
    first: usize,
    substeps: usize,
    wall: f64,
    scaled: &Scaled,
    scaled_from: &'static str,
    settings: &Settings,
    warnings: Vec<String>,
    step_cost: StepCost,
    ground: &ground::GroundReport,
    single_support: &[usize],
) -> Summary {
    let variant = settings.variant;
    let mut markers = BTreeMap::new();
    let (mut sq, mut n, mut max) = (0.0, 0usize, 0.0f64);
    for (k, &(m, p, l)) in tracked.iter().enumerate() {
        let errs: Vec<f64> = (first..traj.frames)
            .filter(|&f| traj.is_measured(f, p))
            .map(|f| out.errors[f][k])
            .filter(|e| e.is_finite())
            .collect();
        let filled: Vec<f64> = (first..traj.frames)
            .filter(|&f| traj.is_filled(f, p))
            .map(|f| out.errors[f][k])
            .filter(|e| e.is_finite())
            .collect();
        let mut filled_runs: Vec<[u32; 2]> = Vec::new();
        for f in (first..traj.frames).filter(|&f| traj.is_filled(f, p)) {
            let at = traj.first_frame + f as u32;
            match filled_runs.last_mut() {
                Some(run) if run[1] + 1 == at => run[1] = at,
                _ => filled_runs.push([at, at]),
            }
        }
        let s2: f64 = errs.iter().map(|e| e * e).sum();
        let mx = errs.iter().copied().fold(0.0, f64::max);
        sq += s2;
        n += errs.len();
        max = max.max(mx);
        markers.insert(
            model.marker_name[m].clone(),
            MarkerStats {
                level: l + 1,
                label: traj.labels[p].clone(),
                rms_mm: if errs.is_empty() {
                    f64::NAN
                } else {
                    (s2 / errs.len() as f64).sqrt() * 1000.0
                },
                max_mm: mx * 1000.0,
                valid_frames: errs.len(),
                filled_frames: filled.len(),
                filled_max_mm: (!filled.is_empty())
                    .then(|| filled.iter().copied().fold(0.0, f64::max) * 1000.0),
                filled_runs,
                left_out_runs: traj
                    .left_out
                    .get(p)
                    .into_iter()
                    .flatten()
                    .filter_map(|&(s, l)| {
                        let (a, b) = (s.max(first), (s + l).min(traj.frames));
                        (a < b)
                            .then(|| [traj.first_frame + a as u32, traj.first_frame + b as u32 - 1])
                    })
                    .collect(),
                cutoff_hz: traj.cutoff_hz.get(p).copied().flatten(),
                raised: traj.raised.get(p).copied().flatten(),
                worst_frame: None,
            },
        );
    }
    let over = |mm: f64| {
        (first..traj.frames)
            .filter(|&f| {
                out.errors[f]
                    .iter()
                    .zip(tracked)
                    .any(|(&e, t)| traj.is_measured(f, t.1) && e.is_finite() && e > mm / 1000.0)
            })
            .count()
    };
    // What was reconstructed: from the first frame with three tracked markers.
    let duration = (traj.frames - first) as f64 / traj.rate;
    let norm3 = |v: &[f64]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let residual_at = |f: usize| (norm3(&out.torque[f][0..3]), norm3(&out.torque[f][3..6]));
    let residual: Vec<(f64, f64)> = (first..traj.frames)
        .filter(|&f| out.torque[f].len() >= 6)
        .map(residual_at)
        .collect();
    let rms = |r: &[(f64, f64)], k: fn(&(f64, f64)) -> f64| {
        (r.iter().map(|r| k(r).powi(2)).sum::<f64>() / r.len().max(1) as f64).sqrt()
    };
    let weight = scaled.mass_kg * Vector3::from(traj.gravity).norm();
    let percent = |n: f64| {
        if weight > 0.0 {
            100.0 * n / weight
        } else {
            f64::NAN
        }
    };
    let force_rms = rms(&residual, |r| r.0);
    let supported: Vec<(f64, f64)> = single_support
        .iter()
        .copied()
        .filter(|&f| f < traj.frames && out.torque[f].len() >= 6)
        .map(residual_at)
        .collect();
    let root_residual = RootResidual {
        force_rms_n: force_rms,
        force_max_n: residual.iter().map(|r| r.0).fold(0.0, f64::max),
        moment_rms_nm: rms(&residual, |r| r.1),
        moment_max_nm: residual.iter().map(|r| r.1).fold(0.0, f64::max),
        force_rms_percent_weight: percent(force_rms),
        single_support: (!supported.is_empty()).then(|| SupportResidual {
            frames: supported.len(),
            force_rms_n: rms(&supported, |r| r.0),
            moment_rms_nm: rms(&supported, |r| r.1),
            force_rms_percent_weight: percent(rms(&supported, |r| r.0)),
        }),
    };
    Summary {
        frames: traj.frames - first,
        duration_s: duration,
        wall_s: wall,
        realtime_factor: if wall > 0.0 { duration / wall } else { 0.0 },
        rms_mm: (sq / n.max(1) as f64).sqrt() * 1000.0,
        max_mm: max * 1000.0,
        frames_over_20mm: over(20.0),
        frames_over_40mm: over(40.0),
        substeps,
        markers,
        mass_kg: scaled.mass_kg,
        mass_source: scaled.mass_source,
        height_m: scaled.height_m,
        sex: scaled.sex,
        sex_source: scaled.sex_source,
        scaled_from,
        static_fit_rms_mm: scaled.rms_mm,
        thoracic_joint: scaled.dimensions.thoracic_joint,
        toe_markers_on_toes: ["LTOE", "RTOE"]
            .iter()
            .zip(scaled.dimensions.toe_on_toes)
            .filter(|(_, on)| *on)
            .map(|(m, _)| m.to_string())
            .collect(),
        thoracic_fit: scaled.thoracic,
        ankle_rotation: scaled
            .ankle
            .iter()
            .filter(|f| f.added)
            .map(|f| format!("ankle_rotation_{}", f.side))
            .collect(),
        ankle_fit: scaled.ankle.clone(),
        shoulder_centres: scaled.shoulder.clone(),
        placement_refinement: scaled.refinement.clone(),
        settings: RunSettings {
            control: settings.control.clone(),
            condition: settings.condition.clone(),
            substeps: settings.substeps,
            max_step_mm: settings.max_step_mm,
            appearance_blend_s: settings.appearance_blend_s,
            refine_markers: settings.refine_markers,
            check_swaps: settings.check_swaps,
            extra_markers: settings.extra_markers,
            force_plates: settings.force_plates,
            spine: settings.spine,
            user_hierarchy: settings.hierarchy.is_some(),
            level_rule: settings.level_rule(),
        },
        variant,
        warnings,
        step_cost,
        ground_reactions: ground.contacts.clone(),
        force_platforms: Vec::new(),
        root_residual,
        mass_from_platforms: None,
        range_excursions: Vec::new(),
        rigid_floor: Vec::new(),
        first_frame: traj.first_frame + first as u32,
        unmeasured: Vec::new(),
        events: Vec::new(),
        gait_cycles: Vec::new(),
        gait_parameters: Vec::new(),
    }
}

/// What [`Summary::settings`] records of [`Settings`] (with the hierarchy in the markers'
/// levels and the subject in the summary's own fields).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSettings {
    /// Gains, singularity threshold, joint limits, root first.
    pub control: ControlSettings,
    /// Filter and gap filling.
    pub condition: ConditionSpec,
    /// Fixed substeps per frame, when given.
    pub substeps: Option<usize>,
    /// Largest marker travel per control step (mm).
    pub max_step_mm: f64,
    /// How long an appearing marker is blended in (s).
    pub appearance_blend_s: f64,
    /// Whether the placement was refined on the trial.
    pub refine_markers: bool,
    /// Whether label swaps were looked for.
    pub check_swaps: bool,
    /// Whether the trial's other markers were attached to segments.
    pub extra_markers: bool,
    /// Whether force-platform loads were applied (where the trial has any).
    pub force_plates: bool,
    /// Whether the trunk could bend at a thoracic joint.
    pub spine: Spine,
    /// The user's hierarchy was used (else the automatic one).
    pub user_hierarchy: bool,
    /// The automatic hierarchy's rule (unused when `user_hierarchy`).
    pub level_rule: LevelRule,
}

/// Mean cost of one control step (µs) by stage, from the run's clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepCost {
    /// Control steps taken.
    pub steps: usize,
    /// Forward kinematics, velocities and bias forces.
    pub kinematics_us: f64,
    /// The mass matrix's LTDL factor in articulated-body form (`dynamics::factor_articulated`).
    pub factor_us: f64,
    /// The markers' bias accelerations J̇q̇ (the law forms no Jacobian matrix).
    pub marker_bias_us: f64,
    /// The prioritised control law (task projections), over all steps.
    pub control_us: f64,
    /// Steps that formed the task structure (`ControlSettings::refresh_m`), and the law's
    /// mean cost on those steps and on the others, which solve the structure formed before.
    pub formations: usize,
    pub control_formed_us: f64,
    pub control_reused_us: f64,
    /// Integration (the law gives q̈ itself).
    pub integration_us: f64,
    /// Once per run, before the first step: conditioning, scaling and the initial pose (ms).
    pub setup_ms: f64,
    /// `setup_ms` by stage (a second pass at the force platforms' mass reuses the first
    /// pass's preparation: its stages before the initial pose are 0).
    pub setup: SetupCost,
    /// Per step, everything else in the loop: target sampling, recording, streaming (µs).
    pub other_us: f64,
}

/// The set-up before the first control step, by stage (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SetupCost {
    /// Gap filling, label-swap checks and the low-pass (residual analysis, the
    /// time-varying cut-off): `signal::condition_points`.
    pub conditioning_ms: f64,
    /// Scaling the model to the static trial (or the trial's first frames).
    pub scaling_ms: f64,
    /// Attaching the markers the model does not name.
    pub extra_markers_ms: f64,
    /// The markers' placement refined over the trial.
    pub refinement_ms: f64,
    /// The ankle's third rotation and the shoulder girdles' centres fitted to the motion.
    pub joint_fits_ms: f64,
    /// The rest: hierarchy, span, the initial pose's static solve, ground reactions.
    pub initial_pose_ms: f64,
}

impl StepCost {
    /// Seconds summed over the steps → microseconds per step.
    fn finish(&mut self) {
        let k = 1e6 / self.steps.max(1) as f64;
        self.kinematics_us *= k;
        self.factor_us *= k;
        self.marker_bias_us *= k;
        self.control_us *= k;
        self.control_formed_us *= 1e6 / self.formations.max(1) as f64;
        self.control_reused_us *=
            1e6 / (self.steps - self.formations.min(self.steps)).max(1) as f64;
        self.integration_us *= k;
        self.other_us *= k;
    }
}

/// The benchmark of the issue tracker's real-time target: the synthetic left-handed throw of
/// `duration_s` seconds (1 mm noise, 3 gaps, seed 1, full Plug-in Gait set) with its static
/// trial, reconstructed with default settings on one thread. Synthesis is not timed; the
/// summary's `wall_s` and `realtime_factor` cover conditioning, scaling and simulation.
pub fn benchmark_throw(
    duration_s: f64,
    variant: Variant,
    root_first: bool,
    refresh_m: Option<f64>,
    clock: &dyn Fn() -> f64,
) -> Result<Summary, ReconstructError> {
    let s = crate::synth::synthesize(&crate::synth::SynthSpec {
        noise_mm: 1.0,
        gaps: 3,
        duration_s: Some(duration_s),
        ..Default::default()
    })
    .map_err(ReconstructError::Input)?;
    let mut settings = Settings {
        variant,
        ..Settings::default()
    };
    settings.control.root_first = root_first;
    if let Some(r) = refresh_m {
        settings.control.refresh_m = r;
    }
    let r = reconstruct(
        &s.trial,
        Some(&s.static_trial),
        &settings,
        &mut |_, _| true,
        clock,
    )?;
    Ok(r.summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On the default model with Plug-in Gait's markers, the sets tested for bursts together
    /// are the four limbs (each arm from its shoulder girdle, each leg from its thigh) and the
    /// pelvis, trunk and head.
    #[test]
    fn the_limbs_and_the_other_segments_are_tested_together() {
        let generic = crate::model::default::generic(
            crate::model::default::Variant::Default,
            &Default::default(),
        );
        let model = Model::build(&generic).unwrap();
        let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
        let labels = model.marker_name.clone();
        let mapping = map_labels(&labels, &[], &[], &names, &Default::default());
        let segments = segment_points(&model, &mapping);
        let mut got: Vec<String> = pooled_points(&model, &mapping, segments)
            .iter()
            .map(|g| {
                let mut l: Vec<&str> = g.iter().map(|&i| labels[i].as_str()).collect();
                l.sort_unstable();
                l.join(" ")
            })
            .collect();
        got.sort_unstable();
        assert_eq!(
            got,
            [
                "C7 CLAV STRN T10",
                "LANK LHEE LKNE LTHI LTIB LTOE",
                "LASI LPSI RASI RPSI SACR",
                "LBHD LFHD RBHD RFHD",
                "LELB LFIN LFRM LSHO LUPA LWRA LWRB",
                "RANK RHEE RKNE RTHI RTIB RTOE",
                "RBAK RELB RFIN RFRM RSHO RUPA RWRA RWRB",
            ]
        );
    }

    /// A recorded motion that is the truth except at one frame, where the left knee is bent
    /// 0.5 rad more: the shank's and foot's markers are over 20 mm off there, and that frame's
    /// best pose (from the bent one) brings them back near the truth — the tracking's miss,
    /// not the model's; markers that stayed on get no worst frame.
    #[test]
    fn a_pose_off_at_one_frame_is_found_and_its_best_pose_fits() {
        let s = crate::synth::synthesize(&crate::synth::SynthSpec {
            motion: crate::synth::Motion::Gait,
            noise_mm: 0.0,
            gaps: 0,
            ..Default::default()
        })
        .unwrap();
        let model = Model::build(&s.model).unwrap();
        let (traj, _) = crate::signal::condition(&s.trial, &ConditionSpec::default()).unwrap();
        let tracked: Vec<(usize, usize, usize)> = (0..model.marker_name.len())
            .filter_map(|m| {
                let p = traj
                    .labels
                    .iter()
                    .position(|l| *l == model.marker_name[m])?;
                let level = usize::from(!model.marker_name[m].contains("ASI"));
                Some((m, p, level))
            })
            .collect();
        let frames = traj.frames;
        let bent = frames / 2;
        let knee = model.qpos_adr[model.body("tibia_l").unwrap()];
        let mut out = Recorder::new(frames);
        let mut data = Data::new(&model);
        let n = traj.count();
        for f in 0..frames {
            let mut q = s.truth.qpos[f].clone();
            if f == bent {
                // The knee's flexion: the first coordinate of its ball joint or its hinge.
                match model.joint_kind[model.body("tibia_l").unwrap()] {
                    crate::model::JointKind::Hinge => q[knee] -= 0.5,
                    _ => {
                        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
                        let turn = nalgebra::UnitQuaternion::from_axis_angle(&axis, 0.5);
                        let j =
                            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                                q[knee],
                                q[knee + 1],
                                q[knee + 2],
                                q[knee + 3],
                            )) * turn;
                        q[knee..knee + 4].copy_from_slice(&[j.w, j.i, j.j, j.k]);
                    }
                }
            }
            data.qpos.copy_from_slice(&q);
            dynamics::kinematics(&model, &mut data);
            out.errors[f] = tracked
                .iter()
                .map(|&(m, p, _)| (data.marker_pos[m] - Vector3::from(traj.pos[f * n + p])).norm())
                .collect();
            out.qpos[f] = q;
        }
        let worst = worst_frame_poses(
            &model,
            &tracked,
            &out,
            &traj,
            0,
            Some(crate::control::BACKSTOP_MARGIN),
        );
        let mut found = 0;
        for (&(m, _, _), w) in tracked.iter().zip(&worst) {
            let name = &model.marker_name[m];
            let moved = ["LTIB", "LANK", "LHEE", "LTOE"].contains(&name.as_str());
            match w {
                Some(w) => {
                    println!("{name}: {w:?}");
                    assert!(moved, "{name}: {w:?}");
                    assert_eq!(w.frame, traj.first_frame + bent as u32);
                    assert!(
                        w.error_mm > 20.0 && w.prioritised_pose_mm < 3.0,
                        "{name}: {w:?}"
                    );
                    assert!(w.equal_pose_mm < 3.0, "{name}: {w:?}");
                    found += 1;
                }
                None => assert!(
                    !moved
                        || out.errors[bent][tracked.iter().position(|t| t.0 == m).unwrap()] < 0.02,
                    "{name}"
                ),
            }
        }
        assert!(
            found >= 3,
            "{found} of the shank's and foot's markers found"
        );
    }
}
