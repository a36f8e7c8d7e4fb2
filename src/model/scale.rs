//! Scaling the generic model to a subject from a static trial (or the first second of a
//! dynamic one): joint centres from markers (the hip by Harrington et al. 2007's regression),
//! segment lengths between them, body mass and height from the file or the user, a static
//! pose solve, then every model marker placed at its measured position in its segment's
//! frame, and the fit's residuals reported.

use super::default::{self, build, Dimensions, Subject, Variant};
use super::deleva::Sex;
use super::{Model, ModelDescription};
use crate::c3d::C3d;
use crate::dynamics::ik::{solve_pose, solve_pose_weighted, Target};
use crate::dynamics::{kinematics, Data};
use crate::signal::mapping::{map_labels, Mapping};
use crate::signal::rigid::procrustes;
use crate::signal::Trajectories;
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::collections::BTreeMap;

type V3 = Vector3<f64>;

/// What the user says about the subject (values from the file are used where these are
/// `None`).
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleOptions {
    /// Skeleton variant.
    pub variant: Variant,
    /// Body mass (kg).
    pub mass_kg: Option<f64>,
    /// Height (m).
    pub height_m: Option<f64>,
    /// Anthropometric table; `None`: the file's GENDER, else de Leva's male table.
    pub sex: Option<Sex>,
    /// Marker mapping overrides, model marker → C3D label (as the reconstruction's own:
    /// a pelvis marker the automatic mapping missed must scale too).
    pub mapping: BTreeMap<String, String>,
    /// Whether the trunk may bend at a thoracic joint.
    pub spine: Spine,
}

/// The trunk of the default model: one rigid torso on the lumbar joint, or an abdomen and a
/// thorax with a thoracic joint between them ([`Dimensions::thoracic_joint`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spine {
    /// The thoracic joint where the motion trial's trunk markers reject a rigid trunk by
    /// the margins of [`ThoracicFit::usable`] (the default).
    #[default]
    Auto,
    /// Always one rigid torso.
    Rigid,
    /// Always the thoracic joint (the default variant).
    Thoracic,
}

impl Spine {
    /// The spine named `auto`, `rigid` or `thoracic`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "rigid" => Ok(Self::Rigid),
            "thoracic" => Ok(Self::Thoracic),
            _ => Err(format!(
                "spine {s:?}: expected \"auto\", \"rigid\" or \"thoracic\""
            )),
        }
    }
}

/// The static fit of one marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerFit {
    /// Model marker name.
    pub name: String,
    /// The C3D label it was placed on.
    pub label: String,
    /// How far placement moved it from the generic model's position (mm).
    pub moved_mm: f64,
    /// RMS distance over the static frames after placement, each frame solved on its own (mm).
    pub rms_mm: f64,
    /// Largest distance over the static frames (mm).
    pub max_mm: f64,
}

/// A scaled model and how it was obtained.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scaled {
    /// The scaled model, markers placed.
    #[serde(skip)]
    pub description: ModelDescription,
    /// Segment dimensions used.
    pub dimensions: Dimensions,
    /// Body mass (kg).
    pub mass_kg: f64,
    /// Where the mass came from: `user`, `file` or `default`.
    pub mass_source: &'static str,
    /// Height (m).
    pub height_m: f64,
    /// Where the height came from: `user`, `file`, `markers` (head to floor), `legs` (the
    /// legs' length in de Leva's proportions) or `default`.
    pub height_source: &'static str,
    /// The anthropometric table (segment masses, inertias, unmeasured lengths).
    pub sex: Sex,
    /// Where it came from: `user`, `file` or `default`.
    pub sex_source: &'static str,
    /// The static pose (qpos) the markers were placed in.
    pub static_qpos: Vec<f64>,
    /// Per-marker fit, model marker order (placed markers only).
    pub markers: Vec<MarkerFit>,
    /// RMS over all placed markers and static frames (mm).
    pub rms_mm: f64,
    /// Largest marker distance over the static frames (mm).
    pub max_mm: f64,
    /// Model markers without data (kept at their generic positions).
    pub unplaced: Vec<String>,
    /// The label mapping used.
    pub mapping: Mapping,
    /// What was assumed.
    pub warnings: Vec<String>,
    /// The placement refined on the motion trial ([`refine_marker_placement`]), when it was.
    pub refinement: Option<Refinement>,
    /// The trial's markers the model does not name, attached to segments
    /// ([`attach_extra_markers`]).
    pub attached: Vec<Attachment>,
    /// The hip joint centres found from the motion ([`functional_hip_centres`]), where they
    /// replaced the regression's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub functional_hips: Option<FunctionalHips>,
    /// The lumbar joint found from the motion ([`functional_lumbar_centre`]), where it
    /// replaced the model's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub functional_lumbar: Option<FunctionalLumbar>,
    /// The trunk's fits with one joint and two ([`thoracic_joint_fit`]), where they were
    /// made; `dimensions.thoracic_joint` says whether the second joint was added.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub thoracic: Option<ThoracicFit>,
    /// Each side's ankle fits with two rotations and three ([`ankle_rotation_fit`]), where
    /// they were made (after the placement's refinement).
    pub ankle: Vec<AnkleFit>,
    /// Each side's shoulder girdle fit ([`functional_shoulder_centres`]), where made.
    pub shoulder: Vec<ShoulderFit>,
}

/// Hip joint centres found from the motion: each thigh's markers (THI, KNE) expressed in the
/// pelvis markers' frame move on spheres about the hip, whose common centre a least-squares
/// fit finds (the sphere-fit method; Ehrig et al. 2006 compare it with SCoRE).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FunctionalHips {
    /// The left and right hips, their centres in the pelvis markers' frame (origin mid-ASIS;
    /// x anterior, y superior, z right; m).
    pub hips: [FunctionalJoint; 2],
    /// Frames fitted.
    pub frames: usize,
    /// The regression's centres in the same frame, for comparison (m).
    pub regression: [[f64; 3]; 2],
    /// The knees' centres, left and right, fitted the same way from the shanks' markers
    /// (TIB, ANK) in each femur's frame about these hips; `None` without those markers.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub knees: Option<[FunctionalJoint; 2]>,
}

/// A functional hip centre replaces the regression only when both sides fit this closely
/// (mm): a ball joint seen through rigid markers (an inertial suit's landmarks: 0.4 mm);
/// skin markers over a walking or pitching thigh stay 2.4–12 mm off any sphere.
pub const FUNCTIONAL_HIP_MAX_RESIDUAL_MM: f64 = 2.0;
/// … and are determined this well (mm; the residual taken as at least
/// [`FUNCTIONAL_HIP_MIN_RESIDUAL_MM`]); a gait trial's thighs, which mostly flex, leave
/// 100–280 mm.
pub const FUNCTIONAL_HIP_MAX_UNCERTAINTY_MM: f64 = 10.0;
/// No markers are taken as more precise than this (mm), however well they fit: exact data
/// of a thigh that hardly moves would otherwise seem to determine its centre.
pub const FUNCTIONAL_HIP_MIN_RESIDUAL_MM: f64 = 0.5;
/// … and the thigh must turn at least this much (RMS, degrees) about the centre in every
/// direction (xsens_basketball's: 6.4° and 7.4°).
pub const FUNCTIONAL_HIP_MIN_SPREAD_DEG: f64 = 4.0;

/// The trajectory point a model marker is mapped to.
fn mapped_index(mapping: &Mapping, name: &str) -> Option<usize> {
    mapping
        .mapped
        .iter()
        .find(|m| m.model == name)
        .map(|m| m.index)
}

/// The pelvis markers' points (LASI, RASI, and LPSI/RPSI or else SACR behind), from which
/// the functional fits take each frame's pelvis frame.
struct PelvisPoints {
    la: usize,
    ra: usize,
    back: Vec<usize>,
}

/// One frame's pelvis markers' frame (origin mid-ASIS; x anterior, y superior, z right)
/// and the regression's hip joint centres there.
struct PelvisFrame {
    o: V3,
    axes: (V3, V3, V3),
    hips: (V3, V3),
}

impl PelvisFrame {
    /// `p` in this frame.
    fn local(&self, p: V3) -> V3 {
        let (x, y, z) = self.axes;
        let d = p - self.o;
        V3::new(d.dot(&x), d.dot(&y), d.dot(&z))
    }

    /// `c`, given in this frame, in the lab.
    fn world(&self, c: V3) -> V3 {
        let (x, y, z) = self.axes;
        self.o + x * c.x + y * c.y + z * c.z
    }
}

impl PelvisPoints {
    fn find(mapping: &Mapping) -> Option<Self> {
        let index = |name: &str| mapped_index(mapping, name);
        let back = match (index("LPSI"), index("RPSI"), index("SACR")) {
            (Some(l), Some(r), _) => vec![l, r],
            (_, _, Some(s)) => vec![s],
            _ => return None,
        };
        Some(PelvisPoints {
            la: index("LASI")?,
            ra: index("RASI")?,
            back,
        })
    }

    /// Frame `f`'s pelvis frame, where its markers are seen.
    fn frame(&self, traj: &Trajectories, f: usize) -> Option<PelvisFrame> {
        let n = traj.count();
        let at = |i: usize| traj.is_valid(f, i).then(|| V3::from(traj.pos[f * n + i]));
        let (l, r) = (at(self.la)?, at(self.ra)?);
        let b = self.back.iter().map(|&i| at(i)).sum::<Option<V3>>()? / self.back.len() as f64;
        Some(PelvisFrame {
            o: (l + r) / 2.0,
            axes: pelvis_axes(l, r, b),
            hips: hip_joint_centres(l, r, b),
        })
    }
}

/// [`FunctionalHips`] from the trial's frames, or `None` without the pelvis markers, two
/// markers on each thigh or 50 frames with all of them.
pub fn functional_hip_centres(traj: &Trajectories, mapping: &Mapping) -> Option<FunctionalHips> {
    let index = |name: &str| mapped_index(mapping, name);
    let pelvis = PelvisPoints::find(mapping)?;
    let n = traj.count();
    let at = |f: usize, i: usize| traj.is_valid(f, i).then(|| V3::from(traj.pos[f * n + i]));
    let mut regression = [[0.0; 3]; 2];
    let mut frames_used = usize::MAX;
    let blank = FunctionalJoint {
        centre: [0.0; 3],
        residual_mm: f64::NAN,
        uncertainty_mm: f64::NAN,
        spread_deg: f64::NAN,
    };
    let mut hips = [blank; 2];
    let mut knees = Some([blank; 2]);
    for (k, side) in ["L", "R"].into_iter().enumerate() {
        let thigh = [index(&format!("{side}THI"))?, index(&format!("{side}KNE"))?];
        // Each frame's thigh markers in the pelvis frame.
        let mut pts: [Vec<V3>; 2] = [Vec::new(), Vec::new()];
        let mut frames = Vec::new();
        let mut reg = V3::zeros();
        for f in 0..traj.frames {
            let (Some(t0), Some(t1)) = (at(f, thigh[0]), at(f, thigh[1])) else {
                continue;
            };
            let Some(pf) = pelvis.frame(traj, f) else {
                continue;
            };
            pts[0].push(pf.local(t0));
            pts[1].push(pf.local(t1));
            reg += pf.local(if k == 0 { pf.hips.0 } else { pf.hips.1 });
            frames.push((f, pf));
        }
        let count = pts[0].len();
        if count < 50 {
            return None;
        }
        frames_used = frames_used.min(count);
        regression[k] = (reg / count as f64).into();
        let (c, rms, spread) = sphere_fit(&pts)?;
        hips[k] = FunctionalJoint::from_fit((c, rms, spread));
        // The knee: the shank's markers (TIB, ANK) in the femur's frame about this hip.
        if let (Some(tib), Some(ank), Some(kn)) = (
            index(&format!("{side}TIB")),
            index(&format!("{side}ANK")),
            knees.as_mut(),
        ) {
            let mut shank: [Vec<V3>; 2] = [Vec::new(), Vec::new()];
            for (f, pf) in &frames {
                let f = *f;
                let (Some(t0), Some(t1), Some(a0), Some(a1)) =
                    (at(f, thigh[0]), at(f, thigh[1]), at(f, tib), at(f, ank))
                else {
                    continue;
                };
                let hip = pf.world(c);
                let (fx, fy, fz) = femur_axes(hip, t1, t0);
                let local =
                    |p: V3| V3::new((p - hip).dot(&fx), (p - hip).dot(&fy), (p - hip).dot(&fz));
                shank[0].push(local(a0));
                shank[1].push(local(a1));
            }
            match (shank[0].len() >= 50).then(|| sphere_fit(&shank)).flatten() {
                Some(fit) => kn[k] = FunctionalJoint::from_fit(fit),
                None => knees = None,
            }
        } else {
            knees = None;
        }
    }
    Some(FunctionalHips {
        hips,
        frames: frames_used,
        regression,
        knees,
    })
}

/// The lumbar joint found from the motion: the trunk's markers (C7, T10, CLAV, STRN, those
/// mapped) expressed in the pelvis markers' frame, fitted with spheres about one centre, as
/// the thighs' are about the hips ([`functional_hip_centres`]). A spine bends at many joints,
/// so no trunk fits a sphere as closely as a thigh does; the fit is used where it explains the
/// trunk's motion better than the model's lumbar joint does, by the margins of
/// [`FunctionalLumbar::usable`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FunctionalLumbar {
    /// The fitted centre, in the pelvis markers' frame (origin mid-ASIS; x anterior, y
    /// superior, z right; m), and its quality.
    pub joint: FunctionalJoint,
    /// The markers' RMS distance from their spheres about the model's own lumbar joint
    /// (each radius its best), for comparison (mm).
    pub model_residual_mm: f64,
    /// The fitted centre less the model's lumbar joint, in the same frame (mm).
    pub from_model_mm: [f64; 3],
    /// Frames fitted.
    pub frames: usize,
}

/// The functional lumbar joint is used only where the model's leaves at least this multiple
/// of its residual — where the trunk's motion rejects the model's joint (xsens_basketball,
/// whose suit bends its spine at four joints: 5.6 mm about the fitted centre against 8.8 mm
/// about the model's, 103 mm away; pitch_obp's skin markers over a pitching trunk 12.8
/// against 14.3 mm, 44 mm away; a walk's 1.05–1.15 times, but its trunk hardly turns)…
pub const FUNCTIONAL_LUMBAR_MIN_GAIN: f64 = 1.1;
/// … the trunk turns at least this much about it (RMS, degrees, in the direction it turns
/// least; xsens_basketball's 4.0°, pitch_obp's 4.9°, a walk's 0.8–0.9°, a seated reach's
/// 0.2°). The centre's uncertainty is not gated as the hips' is: a trunk's turns leave it
/// free along a line (xsens_basketball's residual rises from 5.6 to 6.5–7 mm 50 mm along it,
/// against 9–14 mm as far across it), and the gain above already asks that the data reject
/// the model's joint…
pub const FUNCTIONAL_LUMBAR_MIN_SPREAD_DEG: f64 = 3.0;
/// … and the centre lies within this distance of the model's joint (mm; a spine is where the
/// model puts it to within a vertebra or two, ~10 cm for an inertial suit's single-joint
/// equivalent of its four)…
pub const FUNCTIONAL_LUMBAR_MAX_SHIFT_MM: f64 = 150.0;
/// … and this near the midline (mm).
pub const FUNCTIONAL_LUMBAR_MAX_LATERAL_MM: f64 = 50.0;

impl FunctionalLumbar {
    /// Whether it should replace the model's lumbar joint.
    pub fn usable(&self) -> bool {
        let j = &self.joint;
        let d = V3::from(self.from_model_mm);
        j.spread_deg >= FUNCTIONAL_LUMBAR_MIN_SPREAD_DEG
            && d.norm() <= FUNCTIONAL_LUMBAR_MAX_SHIFT_MM
            && d.z.abs() <= FUNCTIONAL_LUMBAR_MAX_LATERAL_MM
            && self.model_residual_mm >= FUNCTIONAL_LUMBAR_MIN_GAIN * j.residual_mm
    }
}

/// How the warning of a functional lumbar joint begins.
const FUNCTIONAL_LUMBAR_NOTE: &str = "lumbar joint from the trial's motion";

/// [`FunctionalLumbar`] from the trial's frames, `model_lumbar` the model's lumbar joint
/// relative to the regression's mid hip joint centre (anterior, superior; m); `None`
/// without the pelvis markers, two trunk markers or 50 frames with them.
pub fn functional_lumbar_centre(
    traj: &Trajectories,
    mapping: &Mapping,
    model_lumbar: [f64; 2],
) -> Option<FunctionalLumbar> {
    let pelvis = PelvisPoints::find(mapping)?;
    let trunk: Vec<usize> = ["C7", "T10", "CLAV", "STRN"]
        .iter()
        .filter_map(|n| mapped_index(mapping, n))
        .collect();
    if trunk.len() < 2 {
        return None;
    }
    let n = traj.count();
    let at = |f: usize, i: usize| traj.is_valid(f, i).then(|| V3::from(traj.pos[f * n + i]));
    let mut sets: Vec<Vec<V3>> = vec![Vec::new(); trunk.len()];
    let (mut reg_mid, mut frames) = (V3::zeros(), 0usize);
    for f in 0..traj.frames {
        let Some(pf) = pelvis.frame(traj, f) else {
            continue;
        };
        let mut any = false;
        for (set, &i) in sets.iter_mut().zip(&trunk) {
            if let Some(p) = at(f, i) {
                set.push(pf.local(p));
                any = true;
            }
        }
        if any {
            reg_mid += pf.local((pf.hips.0 + pf.hips.1) / 2.0);
            frames += 1;
        }
    }
    sets.retain(|s| s.len() >= 50);
    if sets.len() < 2 || frames == 0 {
        return None;
    }
    let reg_mid = reg_mid / frames as f64;
    let joint = FunctionalJoint::from_fit(sphere_fit(&sets)?);
    let model = reg_mid + V3::new(model_lumbar[0], model_lumbar[1], 0.0);
    Some(FunctionalLumbar {
        joint,
        model_residual_mm: sphere_residual_about(&sets, model) * 1000.0,
        from_model_mm: ((V3::from(joint.centre) - model) * 1000.0).into(),
        frames,
    })
}

/// The least-squares centre of point sets on spheres about one point (a radius each):
/// the algebraic fit |p|² = 2 p·c + k_i (k_i = r_i² − |c|²), linear in (c, k₀, k₁, …), then
/// Gauss–Newton on the distances |p − c| − r_i. Returns the centre, the RMS residual (m) and
/// the centre's spread: the smallest eigenvalue of its block of JᵀJ per residual with the
/// radii eliminated (their Schur complement) — the squared RMS turn about the centre in the
/// direction the points vary least.
fn sphere_fit(pts: &[Vec<V3>]) -> Option<(V3, f64, f64)> {
    let sets = pts.len();
    let count: usize = pts.iter().map(Vec::len).sum();
    if sets == 0 || count < 3 + sets {
        return None;
    }
    let n = 3 + sets;
    let mut ata = DMatrix::<f64>::zeros(n, n);
    let mut atb = DVector::<f64>::zeros(n);
    let mut row = DVector::<f64>::zeros(n);
    for (i, set) in pts.iter().enumerate() {
        for p in set {
            row.fill(0.0);
            row.fixed_rows_mut::<3>(0).copy_from(&(2.0 * p));
            row[3 + i] = 1.0;
            ata.ger(1.0, &row, &row, 1.0);
            atb.axpy(p.norm_squared(), &row, 1.0);
        }
    }
    let sol = ata.lu().solve(&atb)?;
    let mut c = V3::new(sol[0], sol[1], sol[2]);
    let mut radius: Vec<f64> = (0..sets)
        .map(|i| (sol[3 + i] + c.norm_squared()).max(0.0).sqrt())
        .collect();
    let mut jtj = DMatrix::<f64>::zeros(n, n);
    let mut sq = 0.0;
    for _ in 0..8 {
        jtj.fill(0.0);
        let mut jtr = DVector::<f64>::zeros(n);
        sq = 0.0;
        for (i, set) in pts.iter().enumerate() {
            for p in set {
                let d = p - c;
                let len = d.norm().max(1e-9);
                let res = len - radius[i];
                row.fill(0.0);
                row.fixed_rows_mut::<3>(0).copy_from(&(-d / len));
                row[3 + i] = -1.0;
                jtj.ger(1.0, &row, &row, 1.0);
                jtr.axpy(res, &row, 1.0);
                sq += res * res;
            }
        }
        let step = jtj.clone().lu().solve(&(-jtr))?;
        c += step.fixed_rows::<3>(0);
        for (i, r) in radius.iter_mut().enumerate() {
            *r += step[3 + i];
        }
        if step.norm() < 1e-9 {
            break;
        }
    }
    let rms = (sq / count as f64).sqrt();
    let a = jtj.view((0, 0), (3, 3)).into_owned();
    let b = jtj.view((0, 3), (3, sets)).into_owned();
    let d = jtj.view((3, 3), (sets, sets)).into_owned();
    let schur = a - &b * d.try_inverse()? * b.transpose();
    let spread = schur.symmetric_eigenvalues().min() / count as f64;
    (c.iter().all(|v| v.is_finite()) && spread.is_finite()).then_some((c, rms, spread))
}

/// RMS distance (m) of point sets from spheres about a given centre, each set's radius its
/// mean distance (the best radius for that centre).
fn sphere_residual_about(pts: &[Vec<V3>], c: V3) -> f64 {
    let (mut sq, mut count) = (0.0, 0usize);
    for set in pts.iter().filter(|s| !s.is_empty()) {
        let d: Vec<f64> = set.iter().map(|p| (p - c).norm()).collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        sq += d.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
        count += d.len();
    }
    (sq / count.max(1) as f64).sqrt()
}

/// The thoracic joint from the motion: the trunk's markers (C7, T10, CLAV, STRN, those
/// mapped) in the pelvis markers' frame, fitted by a rigid trunk on one midline ball joint
/// (the model's lumbar joint, wherever the fit puts it) and by a thorax on two in series (the
/// lumbar joint and a thoracic joint `height` above it, the abdomen between them). A trunk
/// that bends along its spine (a seated reach over a box: its markers 7.5 mm RMS from any
/// rigid trunk on one joint; a pitch 18 mm) or translates on the pelvis is followed by the
/// second; a walk's trunk (2.4–2.9 mm) hardly needs it. Used where it explains the trunk's
/// markers better by the margins of [`ThoracicFit::usable`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThoracicFit {
    /// RMS distance (mm) of the trunk's markers from the best rigid trunk on one midline
    /// ball joint.
    pub one_joint_mm: f64,
    /// … and from the best thorax on two; not fitted (`None`) where one joint leaves less
    /// than [`THORACIC_MIN_ONE_JOINT_MM`] and the joint is not asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub two_joints_mm: Option<f64>,
    /// … and from the best thorax on two with the lumbar joint where the model has it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub two_joints_model_lumbar_mm: Option<f64>,
    /// The lumbar joint for two joints in the pelvis markers' frame (origin mid-ASIS; x
    /// anterior, y superior, z right; m): the fit's where it leaves the trunk's markers
    /// [`FUNCTIONAL_LUMBAR_MIN_GAIN`] times nearer than the model's does, else the model's.
    pub lumbar: [f64; 3],
    /// That lumbar joint relative to the model's (mm).
    pub from_model_mm: [f64; 3],
    /// Trunk markers and frames fitted.
    pub markers: usize,
    /// Frames fitted (evenly spaced, at most [`THORACIC_FIT_FRAMES`]).
    pub frames: usize,
}

/// The thoracic joint is added only where a rigid trunk on one joint leaves its markers at
/// least this far off (RMS mm; the shared walks' 2.4–2.9 mm are skin and noise)…
pub const THORACIC_MIN_ONE_JOINT_MM: f64 = 4.0;
/// … and the thorax on two joints at most this fraction of it.
pub const THORACIC_MAX_RATIO: f64 = 0.75;
/// At most this many frames, evenly spaced, are fitted.
pub const THORACIC_FIT_FRAMES: usize = 100;

impl ThoracicFit {
    /// Whether the model should bend at a thoracic joint.
    pub fn usable(&self) -> bool {
        let d = V3::from(self.from_model_mm);
        self.one_joint_mm >= THORACIC_MIN_ONE_JOINT_MM
            && self
                .two_joints_mm
                .is_some_and(|two| two <= THORACIC_MAX_RATIO * self.one_joint_mm)
            && d.norm() <= FUNCTIONAL_LUMBAR_MAX_SHIFT_MM
    }
}

/// [`ThoracicFit`] from the trial's frames, `model_lumbar` the model's lumbar joint relative
/// to the regression's mid hip joint centre (anterior, superior; m), `height` the thoracic
/// joint above it (m), `always`: fit two joints even where one fits within
/// [`THORACIC_MIN_ONE_JOINT_MM`]; `None` without the pelvis markers, or two trunk markers seen
/// together in 50 frames.
pub fn thoracic_joint_fit(
    traj: &Trajectories,
    mapping: &Mapping,
    model_lumbar: [f64; 2],
    height: f64,
    always: bool,
) -> Option<ThoracicFit> {
    let pelvis = PelvisPoints::find(mapping)?;
    let n = traj.count();
    let seen = |i: usize| (0..traj.frames).filter(|&f| traj.is_valid(f, i)).count();
    let trunk: Vec<usize> = ["C7", "T10", "CLAV", "STRN"]
        .iter()
        .filter_map(|m| mapped_index(mapping, m))
        .filter(|&i| seen(i) >= 50)
        .collect();
    if trunk.len() < 2 {
        return None;
    }
    let usable: Vec<(usize, PelvisFrame)> = (0..traj.frames)
        .filter(|&f| trunk.iter().all(|&i| traj.is_valid(f, i)))
        .filter_map(|f| Some((f, pelvis.frame(traj, f)?)))
        .collect();
    if usable.len() < 50 {
        return None;
    }
    let step = usable.len().div_ceil(THORACIC_FIT_FRAMES);
    let (mut reg_mid, mut sets) = (V3::zeros(), Vec::new());
    for (f, pf) in usable.iter().step_by(step) {
        reg_mid += pf.local((pf.hips.0 + pf.hips.1) / 2.0);
        sets.push(
            trunk
                .iter()
                .map(|&i| pf.local(V3::from(traj.pos[f * n + i])))
                .collect::<Vec<V3>>(),
        );
    }
    let reg_mid = reg_mid / sets.len() as f64;
    let model = reg_mid + V3::new(model_lumbar[0], model_lumbar[1], 0.0);
    let mut fit = TrunkFit::new(&sets, model);
    let one = fit.converge(&sets, model, 0.0, FREE);
    let two = (always || one * 1000.0 >= THORACIC_MIN_ONE_JOINT_MM).then(|| {
        let free = fit.converge(&sets, model, height, FREE) * 1000.0;
        // … and with the lumbar joint held where the model has it.
        let mut held = TrunkFit::new(&sets, model);
        held.converge(&sets, model, 0.0, HELD);
        (free, held.converge(&sets, model, height, HELD) * 1000.0)
    });
    // The lumbar joint moves where the fit moves it enough to matter (a trunk's turns leave
    // it free along a line: the synthetic throw's exact joint 11 mm off, for 0.75 against
    // 0.76 mm).
    let moved = two.is_some_and(|(free, held)| held >= FUNCTIONAL_LUMBAR_MIN_GAIN * free);
    let lumbar = if moved { fit.centre } else { model };
    Some(ThoracicFit {
        one_joint_mm: one * 1000.0,
        two_joints_mm: two.map(|t| t.0),
        two_joints_model_lumbar_mm: two.map(|t| t.1),
        lumbar: lumbar.into(),
        from_model_mm: ((lumbar - model) * 1000.0).into(),
        markers: trunk.len(),
        frames: sets.len(),
    })
}

/// [`TrunkFit::converge`]'s pull of the centre toward its prior (per point fitted): leaving it
/// free but where the motion does not place it…
const FREE: f64 = 1e-6;
/// … and holding it there.
const HELD: f64 = 1e6;

/// The trunk's markers m_fk (frame f, marker k, in the pelvis frame) as
/// c + ℓ u_f + R_f s_k: a joint at c on the midline, an abdomen of length ℓ pointing along
/// the unit u_f (ℓ = 0: one rigid trunk on c), the thorax turned by R_f, its markers at s_k.
/// Alternating least squares, each step exact for its block — per frame R_f (orthogonal
/// Procrustes) and u_f, then c and the s_k together (linear) — so the residual never rises.
struct TrunkFit {
    centre: V3,
    markers: Vec<V3>,
    rot: Vec<Matrix3<f64>>,
    dir: Vec<V3>,
}

impl TrunkFit {
    fn new(sets: &[Vec<V3>], centre: V3) -> Self {
        TrunkFit {
            centre,
            markers: sets[0].iter().map(|p| p - centre).collect(),
            rot: vec![Matrix3::identity(); sets.len()],
            dir: vec![V3::y(); sets.len()],
        }
    }

    /// Fit with abdomen length `len`, starting from the current solution (a one-joint fit
    /// is the two-joint one with the abdomen turned with the thorax: u_f = R_f ŷ, the markers
    /// ℓ lower); returns the RMS residual (m). `prior` holds the centre where the motion
    /// leaves it free (a trunk that hardly turns).
    fn converge(&mut self, sets: &[Vec<V3>], prior: V3, len: f64, ridge: f64) -> f64 {
        if len > 0.0 {
            for (u, r) in self.dir.iter_mut().zip(&self.rot) {
                *u = r * V3::y();
            }
            for s in self.markers.iter_mut() {
                *s -= V3::y() * len;
            }
        }
        let k = self.markers.len();
        let count = (sets.len() * k) as f64;
        let ridge = ridge * count;
        let mut last = f64::INFINITY;
        let mut rms = f64::INFINITY;
        let mut b = vec![V3::zeros(); k];
        for _ in 0..200 {
            // Per frame: the thorax's turn, and the abdomen's direction.
            let mut sq = 0.0;
            for ((m, r), u) in sets
                .iter()
                .zip(self.rot.iter_mut())
                .zip(self.dir.iter_mut())
            {
                for _ in 0..if len > 0.0 { 2 } else { 1 } {
                    for (bk, mk) in b.iter_mut().zip(m) {
                        *bk = mk - self.centre - *u * len;
                    }
                    *r = procrustes(&self.markers, &b);
                    if len > 0.0 {
                        let t = m
                            .iter()
                            .zip(&self.markers)
                            .map(|(mk, sk)| mk - self.centre - *r * sk)
                            .sum::<V3>();
                        if t.norm() > 1e-12 {
                            *u = t.normalize();
                        }
                    }
                }
            }
            // The centre (x, y) and the markers' places, linear.
            let nu = 2 + 3 * k;
            let mut a = DMatrix::<f64>::zeros(nu, nu);
            let mut rhs = DVector::<f64>::zeros(nu);
            for ((m, r), u) in sets.iter().zip(&self.rot).zip(&self.dir) {
                for (j, mk) in m.iter().enumerate() {
                    let bk = mk - *u * len;
                    let o = 2 + 3 * j;
                    for p in 0..2 {
                        a[(p, p)] += 1.0;
                        rhs[p] += bk[p];
                        for q in 0..3 {
                            a[(p, o + q)] += r[(p, q)];
                            a[(o + q, p)] += r[(p, q)];
                        }
                    }
                    for q in 0..3 {
                        a[(o + q, o + q)] += 1.0;
                    }
                    let rt = r.transpose() * bk;
                    for q in 0..3 {
                        rhs[o + q] += rt[q];
                    }
                }
            }
            for p in 0..2 {
                a[(p, p)] += ridge;
                rhs[p] += ridge * prior[p];
            }
            let Some(x) = a.cholesky().map(|c| c.solve(&rhs)) else {
                break;
            };
            self.centre = V3::new(x[0], x[1], 0.0);
            for (j, s) in self.markers.iter_mut().enumerate() {
                *s = V3::new(x[2 + 3 * j], x[3 + 3 * j], x[4 + 3 * j]);
            }
            for ((m, r), u) in sets.iter().zip(&self.rot).zip(&self.dir) {
                for (mk, sk) in m.iter().zip(&self.markers) {
                    sq += (mk - self.centre - *u * len - r * sk).norm_squared();
                }
            }
            rms = (sq / count).sqrt();
            if last - rms < 1e-4 * last.max(1e-6) {
                break;
            }
            last = rms;
        }
        rms
    }
}

/// A femur's axes from its hip centre and its KNE and THI markers: y from the knee marker to
/// the hip, z across the plane of the three (right-handed with x), x = y × z.
pub fn femur_axes(hip: V3, kne: V3, thi: V3) -> (V3, V3, V3) {
    let y = (hip - kne).normalize();
    let z = y.cross(&(thi - hip)).normalize();
    (y.cross(&z), y, z)
}

/// One joint's centre fitted from the motion (a hip's in the pelvis markers' frame, a knee's
/// in its femur's [`femur_axes`] frame about the hip centre; m), with the fit's quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FunctionalJoint {
    /// The centre.
    pub centre: [f64; 3],
    /// RMS of the markers' distances from their spheres (mm).
    pub residual_mm: f64,
    /// How well the centre is determined (mm): the residual (at least
    /// [`FUNCTIONAL_HIP_MIN_RESIDUAL_MM`]) over the spread below (a thigh that only flexes
    /// leaves the centre free along the flexion axis).
    pub uncertainty_mm: f64,
    /// The markers' RMS turn about it in the direction they vary least (degrees).
    pub spread_deg: f64,
}

impl FunctionalJoint {
    fn from_fit((c, rms, spread): (V3, f64, f64)) -> Self {
        FunctionalJoint {
            centre: c.into(),
            residual_mm: rms * 1000.0,
            uncertainty_mm: rms.max(FUNCTIONAL_HIP_MIN_RESIDUAL_MM / 1000.0)
                / spread.max(1e-12).sqrt()
                * 1000.0,
            spread_deg: spread.max(0.0).sqrt().to_degrees(),
        }
    }

    /// Whether it fits as a ball joint seen through rigid markers would, well enough to
    /// replace a regression or a marker-width rule.
    pub fn usable(&self) -> bool {
        self.residual_mm < FUNCTIONAL_HIP_MAX_RESIDUAL_MM
            && self.uncertainty_mm < FUNCTIONAL_HIP_MAX_UNCERTAINTY_MM
            && self.spread_deg >= FUNCTIONAL_HIP_MIN_SPREAD_DEG
    }
}

impl FunctionalHips {
    /// Whether both sides are fitted well enough to replace the regression.
    pub fn usable(&self) -> bool {
        self.hips.iter().all(FunctionalJoint::usable)
    }
}

/// The warning scaling gives when it assumes the body mass.
pub const ASSUMED_MASS_WARNING: &str =
    "no body mass given or in the file: 75 kg is assumed (joint torques scale with it)";

impl Scaled {
    /// The same scaled model at body mass `mass_kg` (from `source`): every segment's mass is
    /// a fraction of the body mass and its inertia that mass times fixed lengths (de Leva),
    /// so both scale with it; the geometry, the marker placement and the static pose stay.
    /// Equal to scaling again at that mass, to rounding (a test checks it).
    pub fn with_mass(mut self, mass_kg: f64, source: &'static str) -> Scaled {
        let k = mass_kg / self.mass_kg;
        for b in &mut self.description.bodies {
            b.mass *= k;
            b.inertia.iter_mut().for_each(|i| *i *= k);
        }
        self.mass_kg = mass_kg;
        self.mass_source = source;
        self.warnings.retain(|w| w != ASSUMED_MASS_WARNING);
        self
    }
}

/// Why scaling failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scaling: {0}")]
pub struct ScaleError(pub String);

/// Mean valid position of each mapped model marker over frames `range` of `traj`.
fn mean_positions(
    traj: &Trajectories,
    mapping: &Mapping,
    range: std::ops::Range<usize>,
) -> BTreeMap<String, V3> {
    let mut out = BTreeMap::new();
    for m in &mapping.mapped {
        if let Some(p) = mean_position(traj, m.index, range.clone()) {
            out.insert(m.model.clone(), p);
        }
    }
    out
}

/// Mean position of point `i` over its valid frames in `range`.
fn mean_position(traj: &Trajectories, i: usize, range: std::ops::Range<usize>) -> Option<V3> {
    let (mut sum, mut n) = (V3::zeros(), 0usize);
    for f in range {
        if traj.is_valid(f, i) {
            sum += V3::from(traj.pos[f * traj.count() + i]);
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// Names (normalised, after the side letter) of medial markers at the knee, ankle and elbow
/// in common marker sets: medial epicondyles and malleoli.
const MEDIAL_KNEE: &[&str] = &[
    "MKNE",
    "MKN",
    "KNEM",
    "KNM",
    "MFC",
    "MEK",
    "MFE",
    "FME",
    "KNEEM",
    "MEDKNEE",
    "KNEEMED",
    "KNEEMEDIAL",
    "MEDIALKNEE",
    "KNEEIN",
];
const MEDIAL_ANKLE: &[&str] = &[
    "MANK",
    "ANKM",
    "MMAL",
    "MMA",
    "MED",
    "ANKLEM",
    "MEDANKLE",
    "MM",
    "TAM",
    "ANKLEMED",
    "ANKLEMEDIAL",
    "MEDIALANKLE",
    "MEDMAL",
    "ANKLEIN",
];
const MEDIAL_ELBOW: &[&str] = &[
    "MELB",
    "ELBM",
    "MEP",
    "MEL",
    "HME",
    "ELBOWM",
    "MEDELBOW",
    "ELBOWMED",
    "ELBOWMEDIAL",
    "MEDIALELBOW",
    "ELBOWIN",
];
/// The lateral landmark's names besides the model marker's own aliases (which it may also
/// go by, [`crate::signal::mapping::sided_aliases`]): `LEPI` names either epicondyle, `LEP`
/// the elbow's, so neither is an alias; `LMA` comes in sets that name the lateral malleolus
/// so beside an `ANK` on the medial one (fp_type3: `LANK` and `LLMA`), where an alias would
/// be reported as a second candidate for the model's ANK. The joint's other lateral marker
/// is one of these that the model's own KNE / ANK / ELB did not take.
const LATERAL_KNEE_MORE: &[&str] = &["LEPI"];
const LATERAL_ANKLE_MORE: &[&str] = &["LMA"];
const LATERAL_ELBOW_MORE: &[&str] = &["LEP", "LEPI"];

/// What a trial without the pelvis landmarks has instead, for the error that says so: that
/// both are labelled but never seen in the frames used; else how many of its points map to
/// the model's markers, the labels that map to none (the first few), and, where most of them
/// are a segment code and a number (`RTH1`…`RTH4`, `PV1`: technical clusters), that clusters
/// alone do not scale the model.
fn landmarks_hint(traj: &Trajectories, mapping: &Mapping, prefixes: &[String]) -> String {
    use crate::signal::mapping::{is_computed_label, strip_prefix};
    let unseen: Vec<&str> = ["LASI", "RASI"]
        .into_iter()
        .filter(|n| mapping.index_of(n).is_some())
        .collect();
    if unseen.len() == 2 {
        return format!(
            ": {} are labelled in the trial but have no valid sample in the frames used for scaling",
            unseen.join(" and ")
        );
    }
    let unmapped: Vec<&str> = (0..traj.count())
        .filter(|&i| mapping.mapped.iter().all(|m| m.index != i))
        .map(|i| traj.labels[i].as_str())
        .filter(|l| !is_computed_label(l, prefixes))
        .collect();
    if unmapped.is_empty() {
        return String::new();
    }
    let shown: Vec<&str> = unmapped.iter().take(8).copied().collect();
    let more = unmapped.len() - shown.len();
    let mut hint = format!(
        ": {} of the trial's {} points map to the model's markers (not mapped: {}{}).",
        mapping.mapped.len(),
        traj.count(),
        shown.join(", "),
        if more > 0 {
            format!(" and {more} more")
        } else {
            String::new()
        }
    );
    let numbered = |l: &str| {
        let l = strip_prefix(l, prefixes).trim();
        let letters = l.trim_end_matches(|c: char| c.is_ascii_digit());
        letters.len() < l.len()
            && letters.len() >= 2
            && letters.chars().all(|c| c.is_ascii_alphabetic())
    };
    if unmapped.len() >= 6
        && unmapped.iter().filter(|l| numbered(l)).count() * 10 >= unmapped.len() * 7
    {
        hint.push_str(
            " They look like technical clusters, a segment code and a number: scaling needs anatomical landmarks (Plug-in Gait's or another set's pelvis, knee and ankle markers, in the trial or its static trial), or clusters whose codes name their segments (PV pelvis, TH thigh, SK shank, FT foot, after a side letter: PV1, LTH2, RSK3, LFT1), whose motion gives the joint centres; a trial of clusters alone is also tracked with a static trial that has the landmarks and the same clusters (--static; in the page, open both files together).",
        );
    }
    hint.push_str(" A landmark under another name can be mapped with --map LASI=<label> (in the page: the label overrides).");
    hint
}

/// Mean position over `range` of the first label of `traj` (subject prefix stripped,
/// normalised) equal to `side` + one of `names`, the model's own markers excluded.
fn unmapped_mean(
    traj: &Trajectories,
    prefixes: &[String],
    mapping: &Mapping,
    range: std::ops::Range<usize>,
    side: &str,
    names: &[&str],
) -> Option<V3> {
    use crate::signal::mapping::{normalise, strip_prefix};
    let i = (0..traj.count()).find(|&i| {
        let n = normalise(strip_prefix(&traj.labels[i], prefixes));
        !mapping.mapped.iter().any(|m| m.index == i)
            && names.iter().any(|c| n.strip_prefix(side) == Some(c))
    })?;
    mean_position(traj, i, range)
}

fn processing_mm(c3d: &C3d, name: &str) -> Option<f64> {
    c3d.parameters
        .get("PROCESSING", name)
        .and_then(|p| p.floats().first().copied())
        .filter(|v| v.is_finite() && *v > 1.0 && *v < 500.0)
        .map(|v| v / 1000.0)
}

/// Scale the default (or paper) model to the subject seen in frames `range` of `traj` (a
/// static trial, or the first second of a motion trial).
pub fn scale_to_static(
    c3d: &C3d,
    traj: &Trajectories,
    range: std::ops::Range<usize>,
    opts: &ScaleOptions,
) -> Result<Scaled, ScaleError> {
    scale(c3d, traj, range, opts, false, None)
}

/// [`scale_to_static`] with the motion trial it is for (`trial`, its conditioned points):
/// the trunk's joints are chosen from that motion ([`thoracic_joint_fit`]).
pub fn scale_to_static_for_trial(
    c3d: &C3d,
    traj: &Trajectories,
    range: std::ops::Range<usize>,
    opts: &ScaleOptions,
    trial: (&C3d, &Trajectories),
) -> Result<Scaled, ScaleError> {
    scale(c3d, traj, range, opts, false, Some(trial))
}

/// [`scale_to_static`] on frames `range` of a motion trial (no static trial): the hip and knee
/// joint centres from the whole trial's motion ([`functional_hip_centres`]) where they fit as
/// ball joints seen through rigid markers would ([`FunctionalHips::usable`]), else the
/// regression's and the marker-width rule's; and the lumbar joint from the trunk's motion
/// where it explains it better than the model's ([`functional_lumbar_centre`],
/// [`FunctionalLumbar::usable`]).
pub fn scale_to_trial(
    c3d: &C3d,
    traj: &Trajectories,
    range: std::ops::Range<usize>,
    opts: &ScaleOptions,
) -> Result<Scaled, ScaleError> {
    scale(c3d, traj, range, opts, true, None)
}

fn scale(
    c3d: &C3d,
    traj: &Trajectories,
    range: std::ops::Range<usize>,
    opts: &ScaleOptions,
    from_motion: bool,
    trial: Option<(&C3d, &Trajectories)>,
) -> Result<Scaled, ScaleError> {
    let mut warnings = Vec::new();
    let generic_model = Model::build(&super::default::generic(opts.variant, &Subject::default()))
        .map_err(|e| ScaleError(e.to_string()))?;
    let names: Vec<&str> = generic_model
        .marker_name
        .iter()
        .map(String::as_str)
        .collect();
    let mapping = map_labels(
        &traj.labels,
        &traj.descriptions,
        &c3d.subject.label_prefixes,
        &names,
        &opts.mapping,
    );
    let range = range.start.min(traj.frames)..range.end.min(traj.frames);
    let hips = from_motion
        .then(|| functional_hip_centres(traj, &mapping))
        .flatten()
        .filter(FunctionalHips::usable);
    if let Some(h) = &hips {
        let moved =
            |k: usize| (V3::from(h.hips[k].centre) - V3::from(h.regression[k])).norm() * 1000.0;
        warnings.push(format!(
            "hip joint centres from the trial's motion (the thighs' markers lie on spheres about them within {:.1} and {:.1} mm RMS): {:.0} and {:.0} mm from the regression's (left, right)",
            h.hips[0].residual_mm, h.hips[1].residual_mm, moved(0), moved(1)
        ));
        if let Some(k) = h.knees.filter(|k| k.iter().any(FunctionalJoint::usable)) {
            warnings.push(format!(
                "knee joint centres from the trial's motion where the shanks' markers fit spheres about them (left {}, right {}: within {:.1} and {:.1} mm RMS)",
                if k[0].usable() { "used" } else { "not used" },
                if k[1].usable() { "used" } else { "not used" },
                k[0].residual_mm, k[1].residual_mm
            ));
        }
    }
    let pos = mean_positions(traj, &mapping, range.clone());
    let get = |n: &str| pos.get(n).copied();
    let (Some(lasi), Some(rasi)) = (get("LASI"), get("RASI")) else {
        return Err(ScaleError(format!(
            "the pelvis markers LASI and RASI are needed for scaling and were not found{}",
            landmarks_hint(traj, &mapping, &c3d.subject.label_prefixes)
        )));
    };
    let Some(back) = pelvis_back(&get) else {
        return Err(ScaleError(
            "LPSI and RPSI, or SACR, are needed to orient the pelvis".into(),
        ));
    };
    // Pelvis frame (ISB): z right, x anterior, y superior.
    let (x, y, z) = pelvis_axes(lasi, rasi, back);

    let up = V3::from(traj.up);
    if y.dot(&up) < 0.5 {
        warnings.push(format!(
            "the pelvis is tilted {:.0}° from the lab's up axis in the static pose",
            y.dot(&up).clamp(-1.0, 1.0).acos().to_degrees()
        ));
    }
    // The pelvis origin is the regression's mid hip centre either way (the trunk hangs on
    // it); functional centres move the hip joints themselves (`Dimensions::hip_offset`).
    let (reg_l, reg_r) = hip_joint_centres(lasi, rasi, back);
    let mid_hjc = (reg_l + reg_r) / 2.0;
    // The scaling frames' pelvis frame, in which the functional fits give their centres.
    let pelvis = PelvisFrame {
        o: (lasi + rasi) / 2.0,
        axes: (x, y, z),
        hips: (reg_l, reg_r),
    };
    let (hjc_l, hjc_r) = match &hips {
        Some(h) => (
            pelvis.world(h.hips[0].centre.into()),
            pelvis.world(h.hips[1].centre.into()),
        ),
        None => pelvis.hips,
    };

    // Mass and height.
    let (mass_kg, mass_source) = match (opts.mass_kg, c3d.subject.mass_kg) {
        (Some(m), _) => (m, "user"),
        (None, Some(m)) => (m, "file"),
        _ => {
            warnings.push(ASSUMED_MASS_WARNING.into());
            (75.0, "default")
        }
    };
    let marker_radius = processing_mm(c3d, "MarkerDiameter").map_or(0.007, |d| d / 2.0);
    let head_top = ["LFHD", "RFHD", "LBHD", "RBHD"]
        .iter()
        .filter_map(|n| get(n))
        .map(|p| p.dot(&up))
        .fold(f64::NAN, f64::max);
    let floor = ["LHEE", "RHEE", "LTOE", "RTOE"]
        .iter()
        .filter_map(|n| get(n))
        .map(|p| p.dot(&up))
        .fold(f64::NAN, f64::min);
    let (sex, sex_source) = match (opts.sex, c3d.subject.sex) {
        (Some(x), _) => (x, "user"),
        (None, Some(x)) => (x, "file"),
        (None, None) => {
            warnings.push(
                "no sex given or in the file: de Leva's male table is used (segment masses and the trunk's proportions differ for women)"
                    .into(),
            );
            (Sex::Male, "default")
        }
    };
    // Without head markers (a lower-body set), the legs: each side's hip centre to its knee
    // marker and on to its ankle marker, in de Leva's proportion of thigh and shank to
    // stature (0.49 of it for men, 0.46 for women; people vary by a few per cent).
    let from_legs = {
        let legs: Vec<f64> = [("L", hjc_l), ("R", hjc_r)]
            .iter()
            .filter_map(|(sd, hjc)| {
                let (k, a) = (get(&format!("{sd}KNE"))?, get(&format!("{sd}ANK"))?);
                Some((k - hjc).norm() + (a - k).norm())
            })
            .collect();
        let t = super::deleva::table(sex);
        (!legs.is_empty())
            .then(|| {
                let leg = legs.iter().sum::<f64>() / legs.len() as f64;
                leg / (t.thigh.length + t.shank.length) * t.stature
            })
            .filter(|h| (0.5..2.5).contains(h))
    };
    let (height_m, height_source) = match (opts.height_m, c3d.subject.height_m) {
        (Some(h), _) => (h, "user"),
        (None, Some(h)) => (h, "file"),
        _ if head_top.is_finite() && floor.is_finite() => {
            // Head markers sit about 8 cm below the vertex; heel and toe markers a marker
            // radius above the floor.
            ((head_top - floor) + 0.08 + marker_radius, "markers")
        }
        _ if from_legs.is_some() => {
            let h = from_legs.unwrap_or(1.75);
            warnings.push(format!(
                "no height given, in the file, or measurable from head and foot markers: {h:.2} m is estimated from the legs (hip centre to knee and ankle markers, in de Leva's proportions; it scales the segments no marker measures: give --height to set it)"
            ));
            (h, "legs")
        }
        _ => {
            warnings.push("no height given, in the file, or measurable from head and foot markers: 1.75 m is assumed".into());
            (1.75, "default")
        }
    };
    if !(0.5..2.6).contains(&height_m) || !(5.0..400.0).contains(&mass_kg) {
        return Err(ScaleError(format!(
            "height {height_m:.2} m and mass {mass_kg:.1} kg are not plausible for a person"
        )));
    }
    let mut dims = Dimensions::from_height(sex, height_m);
    let s = dims.scale;

    // Joint centres from markers, both sides.
    let lateral = |side: f64| z * side;
    let width = |name: &str, default: f64| processing_mm(c3d, name).unwrap_or(default);
    let mut centres: Vec<(&'static str, V3)> = vec![("femur_l", hjc_l), ("femur_r", hjc_r)];
    let mut medial_used: Vec<String> = Vec::new();
    // Model markers (KNE, ANK, ELB) whose label sits on the medial side of its joint's pair.
    let mut medial_labels: Vec<(String, String)> = Vec::new();
    // The motion the toes and the trunk's joints are judged on: this trial's, or that of
    // the motion trial a static trial scales for.
    let motion = match trial {
        Some((c, t)) => Some((
            t,
            map_labels(
                &t.labels,
                &t.descriptions,
                &c.subject.label_prefixes,
                &names,
                &opts.mapping,
            ),
        )),
        None => from_motion.then(|| (traj, mapping.clone())),
    };
    // A toe marker that moves against the heel marker as one beyond the MTP joint does
    // rides on the toes.
    if let Some((motion, motion_mapping)) = &motion {
        for (k, side) in ["L", "R"].iter().enumerate() {
            let (Some(hee), Some(toe)) = (
                motion_mapping.index_of(&format!("{side}HEE")),
                motion_mapping.index_of(&format!("{side}TOE")),
            ) else {
                continue;
            };
            let Some(floor) =
                crate::signal::rigid::rigid_floor(motion, &[hee, toe], 0..motion.frames)
            else {
                continue;
            };
            if floor.max_m * 1000.0 >= TOE_BEND_MM {
                dims.toe_on_toes[k] = true;
                warnings.push(format!(
                    "{side}TOE rides on the toes (beyond the MTP joint): its distance to {side}HEE varies by {:.0} mm, as the toes bend (a rigid foot would leave one of them {:.0} mm off)",
                    floor.max_m * 4000.0,
                    floor.max_m * 1000.0
                ));
            }
        }
    }
    let mut lengths: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for (side, sd, hjc) in [(-1.0, "L", hjc_l), (1.0, "R", hjc_r)] {
        let lo = if side < 0.0 { "l" } else { "r" };
        let body = |b: &str| -> &'static str {
            match (b, lo) {
                ("tibia", "l") => "tibia_l",
                ("tibia", _) => "tibia_r",
                ("talus", "l") => "talus_l",
                ("talus", _) => "talus_r",
                ("humerus", "l") => "humerus_l",
                ("humerus", _) => "humerus_r",
                ("ulna", "l") => "ulna_l",
                ("ulna", _) => "ulna_r",
                ("wrist", "l") => "wrist_l",
                _ => "wrist_r",
            }
        };
        let m = |n: &str| get(&format!("{sd}{n}"));
        // The joint centre lies `offset` medial of the marker, the marker's offset at a right
        // angle to the segment from the proximal joint centre (Plug-in Gait's chord
        // function), in the plane of the proximal centre, the marker and the pelvis' lateral
        // axis. Shifting perpendicular to the proximal-centre-to-marker line instead would
        // put the centre d·sin(atan(d/L)) too far distal (~9 mm at the knee).
        let medial = |proximal: Option<V3>, marker: V3, offset: f64| -> V3 {
            let l = lateral(side);
            if let Some(p) = proximal {
                let span = (marker - p).norm();
                if span > 2.0 * offset {
                    let a = (marker - p) / span;
                    let perp = l - a * l.dot(&a);
                    if perp.norm() > 0.2 {
                        let w = perp.normalize();
                        let sin = offset / span;
                        let cos = (1.0 - sin * sin).sqrt();
                        return p + (a * cos - w * sin) * (span * cos);
                    }
                }
            }
            marker - l * offset
        };
        // Without the width in the file, a medial marker (epicondyle, malleolus) opposite
        // the lateral one gives the joint centre as their midpoint. The file's width wins:
        // the one the lab measured for this model.
        let medial_of = |names: &[&str]| {
            unmapped_mean(
                traj,
                &c3d.subject.label_prefixes,
                &mapping,
                range.clone(),
                sd,
                names,
            )
        };
        // How far lateral of the pelvis' midline a point lies, on this side.
        let outward = |p: V3| (p - mid_hjc).dot(&lateral(side));
        // The joint's other marker: a medial one, or a second lateral one beside the
        // model's. When the model's marker is the one nearer the midline (by 2 cm or more),
        // the file's label names the medial landmark (a lab's `LANK` on the medial
        // malleolus, its `LLMA` on the lateral one): the centre is still the pair's
        // midpoint, and the marker is placed on the medial side.
        let mut centre = |key: &str,
                          marker: V3,
                          proximal: Option<V3>,
                          param: &str,
                          default: f64,
                          [medial_names, lateral_more]: [&[&str]; 2]| {
            let lateral_names = [crate::signal::mapping::sided_aliases(key), lateral_more].concat();
            let paired = |names: &[&str]| {
                medial_of(names).filter(|o| (0.03..0.2).contains(&(marker - o).norm()))
            };
            let other_lateral = paired(&lateral_names);
            if let Some(o) = other_lateral.or_else(|| paired(medial_names)) {
                if outward(marker) + 0.02 < outward(o) {
                    medial_labels.push((format!("{sd}{key}"), param.replace("Width", "")));
                    return (marker + o) / 2.0;
                }
            }
            if processing_mm(c3d, param).is_none() {
                if let Some(med) = paired(medial_names) {
                    medial_used.push(param.replace("Width", ""));
                    return (marker + med) / 2.0;
                }
            }
            medial(
                proximal,
                marker,
                width(param, default) / 2.0 + marker_radius,
            )
        };
        // The functional knee, where the hips are functional and this knee fits as well.
        let knee = hips
            .and_then(|h| h.knees)
            .map(|k| k[if side < 0.0 { 0 } else { 1 }])
            .filter(FunctionalJoint::usable);
        let functional_kjc = match (knee, m("KNE"), m("THI")) {
            (Some(j), Some(kne), Some(thi)) => {
                let (fx, fy, fz) = femur_axes(hjc, kne, thi);
                Some(hjc + fx * j.centre[0] + fy * j.centre[1] + fz * j.centre[2])
            }
            _ => None,
        };
        let kjc = functional_kjc.or_else(|| {
            m("KNE").map(|k| {
                centre(
                    "KNE",
                    k,
                    Some(hjc),
                    &format!("{sd}KneeWidth"),
                    0.10 * s,
                    [MEDIAL_KNEE, LATERAL_KNEE_MORE],
                )
            })
        });
        let ajc = m("ANK").map(|a| {
            centre(
                "ANK",
                a,
                kjc,
                &format!("{sd}AnkleWidth"),
                0.07 * s,
                [MEDIAL_ANKLE, LATERAL_ANKLE_MORE],
            )
        });
        let sjc = m("SHO").map(|p| p - up * (0.04 * s + marker_radius));
        let ejc = m("ELB").map(|e| {
            centre(
                "ELB",
                e,
                sjc,
                &format!("{sd}ElbowWidth"),
                0.07 * s,
                [MEDIAL_ELBOW, LATERAL_ELBOW_MORE],
            )
        });

        let wjc = match (m("WRA"), m("WRB")) {
            (Some(a), Some(b)) => Some((a + b) / 2.0),
            _ => None,
        };
        let mut push = |k: &'static str, a: Option<V3>, b: Option<V3>| {
            if let (Some(a), Some(b)) = (a, b) {
                lengths.entry(k).or_default().push((a - b).norm());
            }
        };
        push("thigh", Some(hjc), kjc);
        push("shank", kjc, ajc);
        push("upper_arm", sjc, ejc);
        push("forearm", ejc, wjc);
        // The model puts FIN 0.9 of the hand's length down it and 0.01·s lateral.
        if let (Some(w), Some(f)) = (wjc, m("FIN")) {
            let d = (f - w).norm();
            let lateral = 0.01 * s;
            lengths
                .entry("hand")
                .or_default()
                .push((d * d - lateral * lateral).max(0.0).sqrt() / 0.9);
        }
        if let (Some(h), Some(t)) = (m("HEE"), m("TOE")) {
            lengths
                .entry("foot")
                .or_default()
                .push(if dims.toe_on_toes[usize::from(sd == "R")] {
                    // TOE at the toes' tip.
                    (h - t).norm()
                } else {
                    (((h - t).norm()) - 0.06 * s).max(0.05) / 0.6
                });
        }
        for (b, c) in [
            ("tibia", kjc),
            ("talus", ajc),
            ("humerus", sjc),
            ("ulna", ejc),
            ("wrist", wjc),
        ] {
            if let Some(c) = c {
                centres.push((body(b), c));
            }
        }
    }
    if !medial_labels.is_empty() {
        let list: Vec<String> = medial_labels
            .iter()
            .map(|(m, joint)| {
                let label = mapping
                    .mapped
                    .iter()
                    .find(|x| x.model == *m)
                    .map_or(m.as_str(), |x| x.label.as_str());
                format!("{label} ({joint})")
            })
            .collect();
        warnings.push(format!(
            "marker(s) on the medial side of their joint, nearer the midline than the joint's other marker, taken as medial landmarks (the joint centre at the pair's midpoint): {}",
            list.join(", ")
        ));
    }
    if !medial_used.is_empty() {
        warnings.push(format!(
            "joint centres at the midpoint of the lateral and medial markers (no joint width in the file): {}",
            medial_used.join(", ")
        ));
    }
    let mean = |k: &str| {
        lengths
            .get(k)
            .map(|v| v.iter().sum::<f64>() / v.len() as f64)
    };
    let measured: Vec<(&str, f64)> = ["thigh", "shank", "foot", "upper_arm", "forearm", "hand"]
        .into_iter()
        .filter_map(|k| mean(k).map(|v| (k, v)))
        .collect();
    for (k, v) in &measured {
        let default = match *k {
            "thigh" => &mut dims.thigh,
            "shank" => &mut dims.shank,
            "foot" => &mut dims.foot,
            "upper_arm" => &mut dims.upper_arm,
            "forearm" => &mut dims.forearm,
            _ => &mut dims.hand,
        };
        if (0.4..2.5).contains(&(v / *default)) {
            *default = *v;
        } else {
            warnings.push(format!("the measured {k} length {:.3} m is implausible next to {:.3} m from the height; the latter is used", v, *default));
        }
    }
    dims.hip_half_width = (hjc_r - hjc_l).norm() / 2.0;
    let hip_mid = (hjc_l + hjc_r) / 2.0 - mid_hjc;
    dims.hip_offset = [hip_mid.dot(&x), hip_mid.dot(&y)];
    // The lumbar joint from the trial's motion, where it explains the trunk's motion better.
    let model_lumbar = default::lumbar_position(&dims);
    let mut lumbar = from_motion
        .then(|| functional_lumbar_centre(traj, &mapping, model_lumbar))
        .flatten()
        .filter(FunctionalLumbar::usable);
    if let Some(l) = &lumbar {
        let at = pelvis.world(l.joint.centre.into()) - mid_hjc;
        dims.lumbar_offset = [at.dot(&x) - model_lumbar[0], at.dot(&y) - model_lumbar[1]];
        warnings.push(format!(
            "{FUNCTIONAL_LUMBAR_NOTE} (the trunk's markers lie on spheres about it within {:.1} mm RMS, against {:.1} mm about the model's): {:.0} mm from the model's ({:+.0} mm anterior, {:+.0} mm superior)",
            l.joint.residual_mm,
            l.model_residual_mm,
            (dims.lumbar_offset[0].powi(2) + dims.lumbar_offset[1].powi(2)).sqrt() * 1000.0,
            dims.lumbar_offset[0] * 1000.0,
            dims.lumbar_offset[1] * 1000.0
        ));
    }
    // The trunk from the lumbar joint to the sternoclavicular joints (CLAV 1 cm × size
    // above them), where plausible.
    let trunk_length = |dims: &Dimensions| {
        get("CLAV")
            .map(|clav| (clav - mid_hjc).dot(&y) - default::lumbar_position(dims)[1] + 0.01 * s)
            .filter(|t| (0.2..0.8).contains(t))
    };
    if let (Some(_), Some(l), Some(r)) = (
        get("CLAV"),
        centres.iter().find(|c| c.0 == "humerus_l"),
        centres.iter().find(|c| c.0 == "humerus_r"),
    ) {
        if let Some(trunk) = trunk_length(&dims) {
            dims.trunk = trunk;
        }
        let half = (r.1 - l.1).norm() / 2.0 - 0.025 * s;
        if (0.08..0.3).contains(&half) {
            dims.shoulder_half_width = half;
        }
    }
    // A thoracic joint where the trunk's markers reject one rigid trunk (the default
    // variant; its lumbar joint then where that fit puts it).
    let default_variant = opts.variant == Variant::Default;
    if opts.spine == Spine::Thoracic && !default_variant {
        warnings.push("the paper's model has one rigid torso: no thoracic joint".into());
    }
    // The model's own lumbar joint (without a functional one's offset).
    let base = default::lumbar_position(&Dimensions {
        lumbar_offset: [0.0, 0.0],
        ..dims
    });
    let thoracic = motion
        .as_ref()
        .filter(|_| default_variant && opts.spine != Spine::Rigid)
        .and_then(|(motion, motion_mapping)| {
            thoracic_joint_fit(
                motion,
                motion_mapping,
                base,
                default::thoracic_joint_height(sex, &dims),
                opts.spine == Spine::Thoracic,
            )
        });
    let forced = opts.spine == Spine::Thoracic && default_variant;
    let fitted = thoracic.filter(|t| forced || t.usable());
    if forced || fitted.is_some() {
        dims.thoracic_joint = true;
    }
    // The lumbar joint where the two-joint fit puts it (within the functional lumbar's
    // margin of the model's), replacing a functional lumbar fitted for a rigid trunk.
    if let Some(t) =
        fitted.filter(|t| V3::from(t.from_model_mm).norm() <= FUNCTIONAL_LUMBAR_MAX_SHIFT_MM)
    {
        let at = pelvis.world(t.lumbar.into()) - mid_hjc;
        dims.lumbar_offset = [at.dot(&x) - base[0], at.dot(&y) - base[1]];
        lumbar = None;
        warnings.retain(|w| !w.starts_with(FUNCTIONAL_LUMBAR_NOTE));
        if let Some(trunk) = trunk_length(&dims) {
            dims.trunk = trunk;
        }
    }
    match (dims.thoracic_joint, &thoracic) {
        (true, Some(t)) => warnings.push(format!(
            "a thoracic joint{}: the trunk's {} markers lie {:.1} mm RMS from a thorax on two joints, against {:.1} mm from a rigid trunk on one; the lumbar joint {:.0} mm from the model's ({:+.0} mm anterior, {:+.0} mm superior)",
            if forced { " (--spine thoracic)" } else { ", from the trial's motion" },
            t.markers,
            t.two_joints_mm.unwrap_or(f64::NAN),
            t.one_joint_mm,
            (dims.lumbar_offset[0].powi(2) + dims.lumbar_offset[1].powi(2)).sqrt() * 1000.0,
            dims.lumbar_offset[0] * 1000.0,
            dims.lumbar_offset[1] * 1000.0
        )),
        (true, None) => warnings.push(
            "a thoracic joint (--spine thoracic), where the model puts it: no trial motion of the trunk's markers to fit".into(),
        ),
        _ => {}
    }
    for k in ["thigh", "shank", "upper_arm", "forearm"] {
        if mean(k).is_none() {
            warnings.push(format!(
                "the {k} length could not be measured (markers missing): scaled from the height"
            ));
        }
    }

    // The scaled model with generic marker positions, and its joint centres as extra targets.
    let subject = Subject {
        mass_kg,
        height_m,
        sex,
    };
    let mut desc = build(opts.variant, &subject, &dims);
    let n_markers = desc.markers.len();
    // A medial landmark under a lateral marker's name: its generic place mirrored across
    // the joint (the offset is the third coordinate), so that the pose fitted to it is not
    // turned half a joint width about the segment.
    for mk in desc.markers.iter_mut() {
        if medial_labels.iter().any(|(m, _)| *m == mk.name) {
            mk.pos[2] = -mk.pos[2];
        }
    }
    for (body, _) in &centres {
        desc.markers.push(super::MarkerDesc {
            name: format!("joint centre {body}"),
            body: (*body).into(),
            pos: [0.0; 3],
        });
    }
    let model = Model::build(&desc).map_err(|e| ScaleError(e.to_string()))?;
    let mut data = Data::new(&model);
    data.gravity = V3::from(traj.gravity);
    // Root pose from the pelvis frame: no facing direction is assumed.
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    data.qpos[0..3].copy_from_slice(mid_hjc.as_slice());
    data.qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    let mut targets: Vec<Target> = Vec::new();
    for (i, name) in model.marker_name.iter().enumerate().take(n_markers) {
        if let Some(p) = get(name) {
            targets.push(Target {
                marker: i,
                position: p,
                weight: 1.0,
            });
        }
    }
    for (k, (_, c)) in centres.iter().enumerate() {
        targets.push(Target {
            marker: n_markers + k,
            position: *c,
            weight: 10.0,
        });
    }
    // The thoracic joint is held straight in the static pose: the trunk's markers do not
    // tell its bend from the lumbar joint's, and standing is the neutral of both.
    let mut posture = vec![1e-6; model.nv];
    if dims.thoracic_joint {
        for b in ["thoracic_spine", "torso"]
            .iter()
            .filter_map(|n| model.body(n))
        {
            posture[model.dof_adr[b]] = 1e3;
        }
    }
    solve_pose_weighted(&model, &mut data, &targets, 200, &posture);
    let static_qpos = data.qpos.clone();
    kinematics(&model, &mut data);

    // Place the markers.
    let mut moved = BTreeMap::new();
    let mut placed = desc.clone();
    placed.markers.truncate(n_markers);
    let mut unplaced = Vec::new();
    for (i, mk) in placed.markers.iter_mut().enumerate() {
        match get(&mk.name) {
            Some(p) => {
                let b = model.marker_body[i];
                let local = data.xrot[b].transpose() * (p - data.xpos[b]);
                moved.insert(mk.name.clone(), (local - V3::from(mk.pos)).norm());
                mk.pos = [local.x, local.y, local.z];
            }
            None => unplaced.push(mk.name.clone()),
        }
    }

    // Residuals: solve each static frame (up to 20, evenly spaced) with the placed markers.
    let placed_model = Model::build(&placed).map_err(|e| ScaleError(e.to_string()))?;
    let mut pd = Data::new(&placed_model);
    pd.qpos.copy_from_slice(&static_qpos);
    let frames: Vec<usize> = {
        let n = range.len().max(1);
        let step = n.div_ceil(20).max(1);
        (range.start..range.end).step_by(step).collect()
    };
    let mut sq: BTreeMap<String, (f64, f64, usize)> = BTreeMap::new();
    for &f in &frames {
        let mut t = Vec::new();
        for m in &mapping.mapped {
            if let (Some(i), true) = (placed_model.marker(&m.model), traj.is_valid(f, m.index)) {
                t.push(Target {
                    marker: i,
                    position: V3::from(traj.pos[f * traj.count() + m.index]),
                    weight: 1.0,
                });
            }
        }
        let sol = solve_pose(&placed_model, &mut pd, &t, 30, 1e-6);
        for (tg, d) in t.iter().zip(&sol.distances) {
            let e = sq
                .entry(placed_model.marker_name[tg.marker].clone())
                .or_insert((0.0, 0.0, 0));
            e.0 += d * d;
            e.1 = e.1.max(*d);
            e.2 += 1;
        }
    }
    let mut markers = Vec::new();
    let (mut all_sq, mut all_n, mut all_max) = (0.0, 0usize, 0.0f64);
    for name in &placed_model.marker_name {
        if let Some((s2, mx, n)) = sq.get(name) {
            let label = mapping
                .mapped
                .iter()
                .find(|m| &m.model == name)
                .map(|m| m.label.clone())
                .unwrap_or_default();
            markers.push(MarkerFit {
                name: name.clone(),
                label,
                moved_mm: moved.get(name).copied().unwrap_or(0.0) * 1000.0,
                rms_mm: (s2 / *n as f64).sqrt() * 1000.0,
                max_mm: mx * 1000.0,
            });
            all_sq += s2;
            all_n += n;
            all_max = all_max.max(*mx);
        }
    }
    Ok(Scaled {
        description: placed,
        dimensions: dims,
        mass_kg,
        mass_source,
        height_m,
        height_source,
        sex,
        sex_source,
        static_qpos,
        markers,
        rms_mm: (all_sq / all_n.max(1) as f64).sqrt() * 1000.0,
        max_mm: all_max * 1000.0,
        unplaced,
        mapping,
        warnings,
        refinement: None,
        attached: Vec::new(),
        functional_hips: hips,
        functional_lumbar: lumbar,
        thoracic,
        ankle: Vec::new(),
        shoulder: Vec::new(),
    })
}

/// The toe marker rides on the toes ([`Dimensions::toe_on_toes`]) where the heel and toe
/// markers' distance varies over the motion so that a rigid foot would leave one of them at
/// least this far off in some frame (mm; [`crate::signal::rigid::RigidFloor::max_m`], a
/// quarter of the distance's range): the shared gait trials' feet 2.1–5.3 mm (skin, shoe),
/// xsens_basketball's 14 and 28 mm (MVN's toe point on its toe segment), pitch_obp's
/// dragged back foot 23 mm.
pub const TOE_BEND_MM: f64 = 10.0;

/// The coordinates a static trial defines the zero of: the subtalar joints. Two foot
/// markers (heel, toe) and the ankle's on the shank do not tell the foot's eversion from its
/// toe-out, so the static fit turns a foot that points outward into ~20° of subtalar
/// eversion (pig_gait: −19.8° / −16.7° standing). As Plug-in Gait takes its foot offsets from
/// the static trial, the standing foot is the subtalar's zero.
pub const ZEROED_AT_STATIC: [&str; 2] = ["subtalar_angle_l", "subtalar_angle_r"];

/// Make the static pose the zero of the [`ZEROED_AT_STATIC`] hinges: each one's reference
/// angle (and range) moves by its static angle, which becomes 0 — the same geometry and
/// motion, the coordinate counted from the standing foot. Returns the angles moved (rad).
pub fn zero_at_static(scaled: &mut Scaled) -> Result<Vec<(String, f64)>, ScaleError> {
    let model = Model::build(&scaled.description).map_err(|e| ScaleError(e.to_string()))?;
    let mut moved = Vec::new();
    for name in ZEROED_AT_STATIC {
        let Some(b) = model.joint_name.iter().position(|j| j == name) else {
            continue;
        };
        let adr = model.qpos_adr[b];
        let theta = scaled.static_qpos[adr];
        if model.joint_kind[b] != super::JointKind::Hinge || !theta.is_finite() || theta == 0.0 {
            continue;
        }
        // The description's body of that name (its order need not be the model's).
        let body = &model.body_name[b];
        let Some(desc) = scaled
            .description
            .bodies
            .iter_mut()
            .find(|d| &d.name == body)
        else {
            continue;
        };
        if let super::JointDesc::Hinge {
            range, reference, ..
        } = &mut desc.joint
        {
            *reference -= theta;
            range[0] -= theta;
            range[1] -= theta;
            scaled.static_qpos[adr] = 0.0;
            moved.push((name.to_string(), theta));
        }
    }
    Ok(moved)
}

/// The back of the pelvis: the mean of LPSI and RPSI, or SACR.
fn pelvis_back(get: &impl Fn(&str) -> Option<V3>) -> Option<V3> {
    match (get("LPSI"), get("RPSI"), get("SACR")) {
        (Some(l), Some(r), _) => Some((l + r) / 2.0),
        (_, _, Some(s)) => Some(s),
        _ => None,
    }
}

/// Left and right hip joint centres by Harrington et al. (2007): in the pelvis frame from the
/// mid-ASIS (mm), x = −0.24 PD − 9.9, y = −0.30 PW − 10.9, z = ±(0.33 PW + 7.3), with PW the
/// ASIS distance and PD the mid-ASIS to mid-PSIS distance.
pub fn hip_joint_centres(lasi: V3, rasi: V3, back: V3) -> (V3, V3) {
    let (x, y, z) = pelvis_axes(lasi, rasi, back);
    let mid_asis = (lasi + rasi) / 2.0;
    let pw = (rasi - lasi).norm() * 1000.0;
    let pd = (mid_asis - back).norm() * 1000.0;
    let hjc = |side: f64| {
        mid_asis
            + (x * (-0.24 * pd - 9.9) + y * (-0.30 * pw - 10.9) + z * (side * (0.33 * pw + 7.3)))
                / 1000.0
    };
    (hjc(-1.0), hjc(1.0))
}

/// The pelvis axes (ISB: x anterior, y superior, z right) from the ASIS markers and the mean
/// of the PSIS markers (or SACR).
pub fn pelvis_axes(lasi: V3, rasi: V3, back: V3) -> (V3, V3, V3) {
    let z = (rasi - lasi).normalize();
    let x0 = (lasi + rasi) / 2.0 - back;
    let x = (x0 - z * x0.dot(&z)).normalize();
    (x, z.cross(&x), z)
}

/// The root's pose (mid hip joint centres, world-from-pelvis rotation) from pelvis markers,
/// by the same hip regression scaling uses; `None` without LASI, RASI and LPSI/RPSI or SACR.
pub fn root_pose_from_pelvis(
    get: impl Fn(&str) -> Option<V3>,
) -> Option<(V3, UnitQuaternion<f64>)> {
    let (lasi, rasi) = (get("LASI")?, get("RASI")?);
    let back = pelvis_back(&get)?;
    let (x, y, z) = pelvis_axes(lasi, rasi, back);
    let (l, r) = hip_joint_centres(lasi, rasi, back);
    let mid = (l + r) / 2.0;
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some((mid, UnitQuaternion::from_rotation_matrix(&rot)))
}

/// How [`refine_marker_placement`] moved the markers.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Refinement {
    /// Trial frames the placement was refined on.
    pub frames: usize,
    /// RMS marker distance of the best pose per frame (mm), with the static placement.
    pub rms_before_mm: f64,
    /// The same with the refined placement (mm).
    pub rms_after_mm: f64,
    /// How far each marker moved from its static-trial placement (mm), model marker name.
    pub moved_mm: BTreeMap<String, f64>,
    /// The frames' best poses with the refined placement (frame, qpos), for the fits that
    /// follow ([`ankle_rotation_fit`]).
    #[serde(skip)]
    pub poses: Vec<(usize, Vec<f64>)>,
}

/// The best pose for targets `t` at a frame far from the others: solved from the previous
/// frame's pose and from the static pose `start` (each with its root on this frame's pelvis,
/// `root`), the better one refined. Leaves the pose in `data.qpos`.
fn pose_far_frame(
    model: &Model,
    data: &mut Data,
    start: &[f64],
    previous: Option<&Vec<f64>>,
    root: Option<(V3, UnitQuaternion<f64>)>,
    t: &[Target],
) -> crate::dynamics::ik::Solution {
    let mut best: Option<(Vec<f64>, crate::dynamics::ik::Solution)> = None;
    let seeds: Vec<&[f64]> = match previous {
        Some(p) => vec![p, start],
        None => vec![start],
    };
    for seed in seeds {
        data.qpos.copy_from_slice(seed);
        if let Some((p, q)) = root {
            data.qpos[0..3].copy_from_slice(p.as_slice());
            data.qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
        }
        let s = solve_pose(model, data, t, 12, 1e-6);
        if best.as_ref().is_none_or(|b| s.rms < b.1.rms) {
            best = Some((data.qpos.clone(), s));
        }
    }
    let (q, _) = best.expect("one seed");
    data.qpos.copy_from_slice(&q);
    solve_pose(model, data, t, 40, 1e-6)
}

/// The largest pose-fit RMS (m) of `fits` (one per frame, not empty) that is not a local
/// minimum: twice the median, plus 1 mm.
fn local_minimum_cutoff(fits: &[f64]) -> f64 {
    let mut sorted = fits.to_vec();
    sorted.sort_by(f64::total_cmp);
    2.0 * sorted[sorted.len() / 2] + 1e-3
}

/// The pose-solve targets at frame `f`: each of `markers` (model marker, point) seen there.
fn frame_targets(
    model: &Model,
    traj: &Trajectories,
    markers: &[(usize, usize)],
    f: usize,
) -> Vec<Target> {
    let n = traj.count();
    markers
        .iter()
        .filter(|&&(m, p)| traj.is_valid(f, p) && m < model.marker_name.len())
        .map(|&(m, p)| Target {
            marker: m,
            position: V3::from(traj.pos[f * n + p]),
            weight: 1.0,
        })
        .collect()
}

/// The root's pose at frame `f` from the pelvis markers among `markers`, when seen.
fn frame_root(
    model: &Model,
    traj: &Trajectories,
    markers: &[(usize, usize)],
    f: usize,
) -> Option<(V3, UnitQuaternion<f64>)> {
    let n = traj.count();
    let seen = |m: usize| {
        markers
            .iter()
            .find(|&&(k, p)| k == m && traj.is_valid(f, p))
            .map(|&(_, p)| V3::from(traj.pos[f * n + p]))
    };
    root_pose_from_pelvis(|name| seen(model.marker(name)?))
        .or_else(|| root_pose_from_root_markers(model, seen))
}

/// The root's pose from the markers on the root body by a rigid fit (their places on it, as
/// the model has them, onto where `seen` has them measured; orthogonal Procrustes), for a
/// frame where [`root_pose_from_pelvis`] lacks its landmarks (a trial tracked by a technical
/// cluster on the pelvis, its landmarks taken off after the static trial). `None` with fewer
/// than three seen or all of them near one line (their spread across it under 1 cm).
pub fn root_pose_from_root_markers(
    model: &Model,
    seen: impl Fn(usize) -> Option<V3>,
) -> Option<(V3, UnitQuaternion<f64>)> {
    let pairs: Vec<(V3, V3)> = (0..model.marker_name.len())
        .filter(|&m| model.marker_body[m] == 0)
        .filter_map(|m| Some((model.marker_pos[m], seen(m)?)))
        .collect();
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let cl = pairs.iter().fold(V3::zeros(), |a, p| a + p.0) / n;
    let cw = pairs.iter().fold(V3::zeros(), |a, p| a + p.1) / n;
    let local: Vec<V3> = pairs.iter().map(|p| p.0 - cl).collect();
    let world: Vec<V3> = pairs.iter().map(|p| p.1 - cw).collect();
    let spread = local
        .iter()
        .fold(Matrix3::zeros(), |a, l| a + l * l.transpose())
        / n;
    let mut e: Vec<f64> = spread.symmetric_eigenvalues().iter().copied().collect();
    e.sort_by(|a, b| b.total_cmp(a));
    if e[1].is_nan() || e[1] <= 1e-4 {
        return None;
    }
    let r = procrustes(&local, &world);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let p = cw - r * cl;
    (p.iter().all(|v| v.is_finite())).then_some((p, q))
}

/// Frames of `traj` where at least three quarters of `markers` are seen, `count` of them
/// evenly spaced.
fn evenly_spaced_usable(
    traj: &Trajectories,
    markers: &[(usize, usize)],
    count: usize,
) -> Vec<usize> {
    let usable: Vec<usize> = (0..traj.frames)
        .filter(|&f| {
            markers
                .iter()
                .filter(|&&(_, p)| traj.is_valid(f, p))
                .count()
                * 4
                >= markers.len() * 3
        })
        .collect();
    let k = count.min(usable.len());
    (0..k).map(|i| usable[(i * usable.len()) / k]).collect()
}

/// A point of the trial the model does not name, attached to the segment that carries it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Attachment {
    /// The marker's name in the model (the C3D label without the subject's prefix).
    pub name: String,
    /// The trajectory point.
    #[serde(skip)]
    pub point: usize,
    /// The body it was attached to.
    pub body: String,
    /// The largest standard deviation of its distances to that body's joint centres and
    /// markers over the fitted frames (mm).
    pub spread_mm: f64,
}

/// What [`attach_extra_markers`] returns: the description with the markers added, the
/// attachments, and the candidates left out with why.
pub type Attached = (ModelDescription, Vec<Attachment>, Vec<(String, String)>);

/// A trial frame and every body's rotation and origin in it.
type PosedFrame = (usize, Vec<(Matrix3<f64>, V3)>);

/// Largest standard deviation (mm) of a point's distances to a segment's joint centres and
/// markers for it to be attached to that segment.
pub const ATTACH_SPREAD_MM: f64 = 8.0;
/// Farthest a point may sit from its segment (m): from the line between the segment's
/// origin and each child's, or its markers.
pub const ATTACH_REACH_M: f64 = 0.15;

/// Points of the trial the model does not name — technical clusters, medial markers,
/// anatomical landmarks of other marker sets — attached to the segment that carries them.
/// With the model posed on `frames` evenly spaced frames by its own `markers` (model marker,
/// point), each candidate of `extras` (name, point) is compared with every body that carries
/// a tracked marker: the standard deviation of its distance to each of the body's reference
/// points (its origin, its children's origins, its markers as measured), the largest of them.
/// Distances, unlike positions in the body's frame, do not depend on a rotation the body's
/// own markers leave unobserved (a thigh seen only by its knee marker turns freely about
/// the line through its hip and knee). The point goes to the best body when that spread is
/// at most [`ATTACH_SPREAD_MM`], no other body comes within 2× + 5 mm of it (a trial that
/// hardly moves, or a point near a joint, cannot tell them apart), it was seen on at least a
/// third of the frames, and its mean position in the body's frame lies within
/// [`ATTACH_REACH_M`] of the segment. That mean is its placement (refined with the others by
/// [`refine_marker_placement`] when that runs after). Names already in the model are
/// skipped.
pub fn attach_extra_markers(
    desc: &ModelDescription,
    start: &[f64],
    traj: &Trajectories,
    markers: &[(usize, usize)],
    extras: &[(String, usize)],
    frames: usize,
) -> Result<Attached, ScaleError> {
    let model = Model::build(desc).map_err(|e| ScaleError(e.to_string()))?;
    let mut out = desc.clone();
    let (mut attached, mut left) = (Vec::new(), Vec::new());
    let picked = evenly_spaced_usable(traj, markers, frames);
    if extras.is_empty() || picked.len() < 3 {
        return Ok((out, attached, left));
    }
    let n_pts = traj.count();
    let at = |f: usize, p: usize| V3::from(traj.pos[f * n_pts + p]);
    let mut data = Data::new(&model);
    data.gravity = V3::from(traj.gravity);
    // Poses per picked frame, and each body's frame there.
    let mut frames_rt: Vec<PosedFrame> = Vec::new();
    let mut fits = Vec::new();
    let mut previous: Option<Vec<f64>> = None;
    for &f in &picked {
        let t = frame_targets(&model, traj, markers, f);
        let root = frame_root(&model, traj, markers, f);
        let s = pose_far_frame(&model, &mut data, start, previous.as_ref(), root, &t);
        previous = Some(data.qpos.clone());
        kinematics(&model, &mut data);
        let frames_of_bodies = (0..model.nbody)
            .map(|b| (data.xrot[b], data.xpos[b]))
            .collect();
        frames_rt.push((f, frames_of_bodies));
        fits.push(s.rms);
    }
    // Frames whose pose solve found a local minimum do not vote.
    let worst_fit = local_minimum_cutoff(&fits);
    let good: Vec<&PosedFrame> = frames_rt
        .iter()
        .zip(&fits)
        .filter(|(_, &r)| r <= worst_fit)
        .map(|(x, _)| x)
        .collect();
    // The segments the marker set defines: bodies with a tracked marker (a point near a
    // joint cannot be told apart between short intermediate bodies, such as the talus
    // between the shank and the heel, and one on a body no marker poses only follows it).
    // Children per body.
    let mut carries = vec![false; model.nbody];
    for &(m, _) in markers {
        carries[model.marker_body[m]] = true;
    }
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); model.nbody];
    for b in 0..model.nbody {
        if let Some(p) = model.body_parent[b] {
            children[p].push(b);
        }
    }
    // Each body's reach: its origin, its children's origins and its markers (body frame).
    let reach = SegmentReach::of(&model);
    let reach = |b: usize, r: &V3| reach.distance(b, r);
    for (name, p) in extras {
        if model.marker(name).is_some() || out.markers.iter().any(|m| m.name == *name) {
            left.push((name.clone(), "the model has a marker of that name".into()));
            continue;
        }
        let seen: Vec<usize> = (0..good.len())
            .filter(|&k| traj.is_valid(good[k].0, *p))
            .collect();
        if seen.len() * 3 < good.len() || seen.len() < 3 {
            left.push((name.clone(), "seen on too few frames".into()));
            continue;
        }
        // Per body, how much the point's distances to the body's reference points vary (the
        // largest standard deviation over them): its origin, its children's origins (joint
        // centres) and its tracked markers as measured. Distances do not depend on the
        // body's rotation about the line through its joint centres, which its own markers
        // may leave unobserved (a thigh seen only by its knee marker) until this point is
        // attached.
        let mut spreads: Vec<(f64, usize)> = Vec::new();
        for b in 0..model.nbody {
            if !carries[b] {
                continue;
            }
            let (mut worst, mut refs) = (0.0f64, 0usize);
            let mut one = |dist: &dyn Fn(usize) -> Option<f64>| {
                let d: Vec<f64> = seen.iter().filter_map(|&k| dist(k)).collect();
                if d.len() * 2 >= seen.len() && d.len() >= 3 {
                    let mean = d.iter().sum::<f64>() / d.len() as f64;
                    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64;
                    worst = worst.max(var.sqrt());
                    refs += 1;
                }
            };
            let x = |k: usize| at(good[k].0, *p);
            one(&|k| Some((x(k) - good[k].1[b].1).norm()));
            for c in children[b].iter().copied() {
                one(&|k| Some((x(k) - good[k].1[c].1).norm()));
            }
            for &(m, q) in markers {
                if model.marker_body[m] == b {
                    one(&|k| {
                        traj.is_valid(good[k].0, q)
                            .then(|| (x(k) - at(good[k].0, q)).norm())
                    });
                }
            }
            if refs >= 2 {
                spreads.push((worst, b));
            }
        }
        spreads.sort_by(|a, b| a.0.total_cmp(&b.0));
        let Some(&(spread, b)) = spreads.first() else {
            left.push((name.clone(), "no segment to compare it with".into()));
            continue;
        };
        let spread_mm = spread * 1000.0;
        if spread_mm > ATTACH_SPREAD_MM {
            left.push((
                name.clone(),
                format!(
                    "moves against every segment (distances varying by ≥ {spread_mm:.0} mm SD)"
                ),
            ));
            continue;
        }
        // Another segment nearly as good: the trial does not move enough to tell them apart,
        // or the point sits near the joint between them. Either way it is left out (points
        // near joints attached to the neighbour by that margin made the fits worse).
        if let Some(&(second, c)) = spreads.get(1) {
            if second * 1000.0 < 2.0 * spread_mm + 5.0 {
                left.push((
                    name.clone(),
                    format!(
                        "{} or {}: the trial does not move enough to tell ({:.1} and {:.1} mm SD)",
                        model.body_name[b],
                        model.body_name[c],
                        spread_mm,
                        second * 1000.0
                    ),
                ));
                continue;
            }
        }
        let local: Vec<V3> = seen
            .iter()
            .map(|&k| {
                let (rot, pos) = good[k].1[b];
                rot.transpose() * (at(good[k].0, *p) - pos)
            })
            .collect();
        let mean = local.iter().fold(V3::zeros(), |a, r| a + r) / local.len() as f64;
        let away = reach(b, &mean);
        if away > ATTACH_REACH_M {
            left.push((
                name.clone(),
                format!(
                    "fixed to {} but {:.0} mm away from it",
                    model.body_name[b],
                    away * 1000.0
                ),
            ));
            continue;
        }
        attach(
            &mut out,
            &mut attached,
            name,
            *p,
            &model.body_name[b],
            mean,
            spread_mm,
        );
    }
    Ok((out, attached, left))
}

/// Adds marker `name` (trajectory point `point`) to `out` on `body` at `pos` (body frame),
/// and its attachment to `attached`.
fn attach(
    out: &mut ModelDescription,
    attached: &mut Vec<Attachment>,
    name: &str,
    point: usize,
    body: &str,
    pos: V3,
    spread_mm: f64,
) {
    out.markers.push(super::MarkerDesc {
        name: name.to_string(),
        body: body.to_string(),
        pos: [pos.x, pos.y, pos.z],
    });
    attached.push(Attachment {
        name: name.to_string(),
        point,
        body: body.to_string(),
        spread_mm,
    });
}

/// Each body's reach, in its frame: the lines from its origin to its children's origins and
/// to its markers.
struct SegmentReach {
    ends: Vec<Vec<V3>>,
}

impl SegmentReach {
    fn of(model: &Model) -> SegmentReach {
        let mut ends: Vec<Vec<V3>> = vec![Vec::new(); model.nbody];
        for b in 0..model.nbody {
            if let Some(p) = model.body_parent[b] {
                ends[p].push(model.body_pos[b]);
            }
        }
        for (m, &b) in model.marker_body.iter().enumerate() {
            ends[b].push(model.marker_pos[m]);
        }
        SegmentReach { ends }
    }

    /// How far `r` (body `b`'s frame) lies from the body's reach (m).
    fn distance(&self, b: usize, r: &V3) -> f64 {
        let mut d = r.norm();
        for e in &self.ends[b] {
            let len2 = e.norm_squared();
            let s = if len2 > 0.0 {
                (r.dot(e) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            d = d.min((r - e * s).norm());
        }
        d
    }
}

/// The static trial's points that the model does not name (technical clusters, kept on in
/// the motion trial where its landmarks are taken off: the calibrated anatomical systems
/// technique), attached to the segment nearest each in the static pose `pose` (the scaled
/// model's, solved on the static's own markers `markers`, model marker and point). A static
/// pose does not move, so [`attach_extra_markers`]' test of distances cannot tell segments
/// apart; each point's mean position goes instead to the segment whose reach — the lines
/// from its origin to its children's origins and to its markers — passes nearest, within
/// [`ATTACH_REACH_M`], where the next segment's is at least twice as far and 2 cm farther
/// (a point beside a joint is left out). Only bodies that carry one of `markers` compete,
/// and a point goes only to a body `to[b]` allows (left out otherwise, "its own markers").
/// A point `named` gives a body (a cluster told by its label, [`super::clusters`]) goes to
/// that body, nearest or not. `spread_mm` of each attachment is its distance to the segment
/// (mm).
pub fn attach_static_markers(
    desc: &ModelDescription,
    pose: &[f64],
    traj: &Trajectories,
    markers: &[(usize, usize)],
    extras: &[(String, usize)],
    to: &[bool],
    named: &[(String, &str)],
) -> Result<Attached, ScaleError> {
    let model = Model::build(desc).map_err(|e| ScaleError(e.to_string()))?;
    let mut out = desc.clone();
    let (mut attached, mut left) = (Vec::new(), Vec::new());
    if extras.is_empty() || pose.len() != model.nq {
        return Ok((out, attached, left));
    }
    let mut data = Data::new(&model);
    data.qpos.copy_from_slice(pose);
    kinematics(&model, &mut data);
    let mut carries = vec![false; model.nbody];
    for &(m, _) in markers {
        carries[model.marker_body[m]] = true;
    }
    let reach = SegmentReach::of(&model);
    let reach = |b: usize, r: &V3| reach.distance(b, r);
    let n = traj.count();
    for (name, p) in extras {
        if model.marker(name).is_some() || out.markers.iter().any(|m| m.name == *name) {
            left.push((name.clone(), "the model has a marker of that name".into()));
            continue;
        }
        let seen: Vec<V3> = (0..traj.frames)
            .filter(|&f| traj.is_valid(f, *p))
            .map(|f| V3::from(traj.pos[f * n + p]))
            .collect();
        if seen.is_empty() {
            left.push((name.clone(), "not seen in the static trial".into()));
            continue;
        }
        let mean = seen.iter().fold(V3::zeros(), |a, x| a + x) / seen.len() as f64;
        let local_in = |b: usize| data.xrot[b].transpose() * (mean - data.xpos[b]);
        let told = named
            .iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, b)| model.body(b));
        // The segment named for it, or the nearest one, if that is clear.
        let nearest = || -> Result<(f64, usize, V3), String> {
            let mut near: Vec<(f64, usize, V3)> = (0..model.nbody)
                .filter(|&b| carries[b])
                .map(|b| {
                    let local = local_in(b);
                    (reach(b, &local), b, local)
                })
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            let Some(&(d, b, local)) = near.first() else {
                return Err("no segment to attach it to".into());
            };
            if d > ATTACH_REACH_M {
                return Err(format!(
                    "{:.0} mm from the nearest segment in the static pose",
                    d * 1000.0
                ));
            }
            if !to.get(b).copied().unwrap_or(false) {
                return Err(format!(
                    "{} is tracked by its own markers",
                    model.body_name[b]
                ));
            }
            if let Some(&(d2, c, _)) = near.get(1) {
                if d2 < 2.0 * d || d2 < d + 0.02 {
                    return Err(format!(
                        "{} or {}: {:.0} and {:.0} mm from them in the static pose",
                        model.body_name[b],
                        model.body_name[c],
                        d * 1000.0,
                        d2 * 1000.0
                    ));
                }
            }
            Ok((d, b, local))
        };
        let placed = match told {
            Some(b) => {
                let local = local_in(b);
                Ok((reach(b, &local), b, local))
            }
            None => nearest(),
        };
        let (d, b, local) = match placed {
            Ok(x) => x,
            Err(why) => {
                left.push((name.clone(), why));
                continue;
            }
        };
        attach(
            &mut out,
            &mut attached,
            name,
            *p,
            &model.body_name[b],
            local,
            d * 1000.0,
        );
    }
    Ok((out, attached, left))
}

/// How one side's shank and foot markers fit the trial with the ankle's two rotations and
/// with a third ([`ankle_rotation_fit`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnkleFit {
    /// `"l"` or `"r"`.
    pub side: String,
    /// The side's markers on the shank and the foot, fitted.
    pub markers: Vec<String>,
    /// Frames fitted.
    pub frames: usize,
    /// Their RMS distance (mm) from the best pose with flexion and the subtalar joint…
    pub two_rotations_mm: f64,
    /// … and with the foot's rotation about the shank too.
    pub three_rotations_mm: f64,
    /// Whether the model got the third rotation.
    pub added: bool,
}

/// The ankle gets its third rotation ([`default::with_ankle_rotation`]) where that takes the
/// side's shank and foot markers to at most this fraction of their RMS distance with two
/// rotations (three quarters of their squared distance explained: the synthetic gait's foot
/// turned 25° on its shank 0.37; skin markers' soft tissue on the shared gait trials
/// 0.68–0.98 of the way, fp_type3's right foot and pig_gait's the lowest, from 16 frames;
/// a gate at 0.7 took fp_type3's right foot on one sampling and not on another)…
pub const ANKLE_ROTATION_MAX_RATIO: f64 = 0.5;
/// … and at least this much nearer (RMS mm; not a difference within the noise)…
pub const ANKLE_ROTATION_MIN_GAIN_MM: f64 = 0.3;
/// … or, whatever the fraction, this much nearer (RMS mm): more than the skin's motion over
/// a foot's bones leaves (the shared gait trials' feet come 0.1–1.1 mm nearer; an inertial
/// suit's ball-jointed ankle, xsens_basketball's right foot, 5.2 mm: 14.3 → 9.1).
pub const ANKLE_ROTATION_CLEAR_GAIN_MM: f64 = 3.0;
/// Frames, evenly spaced, [`pose_frames`] poses for [`ankle_rotation_fit`] where the
/// placement's refinement did not (as many as it poses).
pub const ANKLE_FIT_FRAMES: usize = REFINE_FRAMES;
/// Gauss–Newton iterations of the three-rotation pose from the two-rotation one.
const ANKLE_FIT_ITERATIONS: usize = 20;

/// Whether the trial's feet turn on their shanks in a way the ankle's flexion and subtalar
/// joint cannot follow: with the model's best `poses` (frame, qpos: the placement
/// refinement's, or [`pose_frames`]) by its own `markers` (model marker, point), and the
/// model with the third rotation at both ankles posed from them, each side's markers on the
/// shank and the foot compared. A side gets the rotation where it takes them to
/// [`ANKLE_ROTATION_MAX_RATIO`] of their distance (and [`ANKLE_ROTATION_MIN_GAIN_MM`]
/// nearer), or [`ANKLE_ROTATION_CLEAR_GAIN_MM`] nearer: an inertial suit's ball-jointed
/// ankle (xsens_basketball's right foot, 14.3 → 9.1 mm), not a heel and a toe marker's soft
/// tissue (the shared gait trials come 0.1–1.1 mm nearer, and there, with a rotation their
/// two foot markers hardly tell from the subtalar's, the two wound up against each other
/// past 70° in pig_gait when every ankle had it). Frames either
/// pose leaves in a local minimum do not count. Returns the description (with the rotation
/// where it was added), `start` (a qpos of `desc`) for it, and the fits.
pub fn ankle_rotation_fit(
    desc: &ModelDescription,
    start: &[f64],
    traj: &Trajectories,
    markers: &[(usize, usize)],
    poses: &[(usize, Vec<f64>)],
) -> Result<(ModelDescription, Vec<f64>, Vec<AnkleFit>), ScaleError> {
    let err = |e: super::ModelError| ScaleError(e.to_string());
    let two = Model::build(desc).map_err(err)?;
    let Some(both) =
        default::with_ankle_rotation(desc, "l").and_then(|d| default::with_ankle_rotation(&d, "r"))
    else {
        return Ok((desc.clone(), start.to_vec(), Vec::new()));
    };
    let three = Model::build(&both).map_err(err)?;
    let markers3: Vec<(usize, usize)> = markers
        .iter()
        .filter_map(|&(m, p)| three.marker(&two.marker_name[m]).map(|i| (i, p)))
        .collect();
    if poses.len() < 3
        || markers3.len() != markers.len()
        || poses.iter().any(|(_, q)| q.len() != two.nq)
    {
        return Ok((desc.clone(), start.to_vec(), Vec::new()));
    }
    // Per model and frame, the fit's RMS and each marker's distance (NaN where unseen): the
    // two-rotation model as posed (converged: solving on leaves the shared trials' fits
    // unchanged), the three-rotation one solved from that pose (at zero rotation the same,
    // so its fit can only come nearer).
    let distances = |model: &Model, t: &[Target], s: &crate::dynamics::ik::Solution| {
        let mut d = vec![f64::NAN; model.marker_name.len()];
        for (tg, dist) in t.iter().zip(&s.distances) {
            d[tg.marker] = *dist;
        }
        (s.rms, d)
    };
    let (mut data2, mut data3) = (Data::new(&two), Data::new(&three));
    data2.gravity = V3::from(traj.gravity);
    data3.gravity = data2.gravity;
    let (mut fit2, mut fit3) = (Vec::new(), Vec::new());
    for (f, q) in poses {
        let t = frame_targets(&two, traj, markers, *f);
        data2.qpos.copy_from_slice(q);
        let s = solve_pose(&two, &mut data2, &t, 0, 1e-6);
        fit2.push(distances(&two, &t, &s));
        let t3 = frame_targets(&three, traj, &markers3, *f);
        data3.qpos = three.qpos_from(&two, &data2.qpos);
        let s3 = solve_pose(&three, &mut data3, &t3, ANKLE_FIT_ITERATIONS, 1e-6);
        fit3.push(distances(&three, &t3, &s3));
    }
    let cut2 = local_minimum_cutoff(&fit2.iter().map(|x| x.0).collect::<Vec<_>>());
    let cut3 = local_minimum_cutoff(&fit3.iter().map(|x| x.0).collect::<Vec<_>>());
    let good: Vec<usize> = (0..poses.len())
        .filter(|&k| fit2[k].0 <= cut2 && fit3[k].0 <= cut3)
        .collect();
    let mut out = desc.clone();
    let mut fits = Vec::new();
    for side in ["l", "r"] {
        let on_leg = |b: &str| {
            ["tibia", "ankle", "talus", "calcaneus", "toes"]
                .iter()
                .any(|s| b == format!("{s}_{side}"))
        };
        let leg: Vec<(usize, usize)> = markers
            .iter()
            .zip(&markers3)
            .filter(|(&(m, _), _)| on_leg(&two.body_name[two.marker_body[m]]))
            .map(|(&(m, _), &(m3, _))| (m, m3))
            .collect();
        let (mut s2, mut s3, mut n) = (0.0, 0.0, 0usize);
        for &k in &good {
            for &(m, m3) in &leg {
                let (a, b) = (fit2[k].1[m], fit3[k].1[m3]);
                if a.is_finite() && b.is_finite() {
                    s2 += a * a;
                    s3 += b * b;
                    n += 1;
                }
            }
        }
        if n == 0 || leg.is_empty() {
            continue;
        }
        let (rms2, rms3) = (
            (s2 / n as f64).sqrt() * 1000.0,
            (s3 / n as f64).sqrt() * 1000.0,
        );
        let gain = rms2 - rms3;
        let added = (gain >= ANKLE_ROTATION_MIN_GAIN_MM && rms3 <= ANKLE_ROTATION_MAX_RATIO * rms2)
            || gain >= ANKLE_ROTATION_CLEAR_GAIN_MM;
        if added {
            if let Some(d) = default::with_ankle_rotation(&out, side) {
                out = d;
            }
        }
        fits.push(AnkleFit {
            side: side.into(),
            markers: leg
                .iter()
                .map(|&(m, _)| two.marker_name[m].clone())
                .collect(),
            frames: good.len(),
            two_rotations_mm: rms2,
            three_rotations_mm: rms3,
            added,
        });
    }
    let model = Model::build(&out).map_err(err)?;
    let start = model.qpos_from(&two, start);
    Ok((out, start, fits))
}

/// Where the shoulder girdle turns, from the trial's motion: the acromion marker (SHO) of
/// one side in the frame of the segment the clavicle hangs on (the thorax, placed per frame
/// on its own markers by orthogonal Procrustes), and the sphere it lies on. The model's
/// girdle (elevation and protraction, both at the clavicle's joint) keeps SHO on a sphere
/// about that joint: where the trial's sphere is centred elsewhere (an inertial suit's
/// shoulder, turning about a point near the spine: xsens_basketball's acromions lie on
/// spheres within 0.2 mm in MVN's T8 frame), the joint moves there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShoulderFit {
    /// `"l"` or `"r"`.
    pub side: String,
    /// Frames fitted.
    pub frames: usize,
    /// RMS distance (mm) of SHO from the best sphere about the model's clavicle joint…
    pub model_mm: f64,
    /// … and from the best sphere about any centre.
    pub fitted_mm: f64,
    /// The least spread of SHO's directions from the fitted centre (°): how well the motion
    /// pins the centre down.
    pub spread_deg: f64,
    /// The fitted centre's offset from the model's joint (mm, in the thorax's frame).
    pub moved_mm: [f64; 3],
    /// SHO's mean distance (mm) from the model's joint and from the fitted centre.
    pub radius_mm: [f64; 2],
    /// Whether the joint was moved there.
    pub used: bool,
}

/// A shoulder girdle's joint moves to the fitted centre where SHO lies at most this
/// fraction of its distance from the model's sphere…
pub const SHOULDER_CENTRE_MAX_RATIO: f64 = 0.5;
/// … at least this much nearer (mm RMS)…
pub const SHOULDER_CENTRE_MIN_GAIN_MM: f64 = 2.0;
/// … with SHO's directions from it spread at least this much (°) in the direction they vary
/// least (the shared gait trials' arm swing: 0.03–0.31°, the centre then anywhere along the
/// cap's axis; xsens_basketball 0.94 and 0.95; pitch_obp 0.55 and 3.0)…
pub const SHOULDER_CENTRE_MIN_SPREAD_DEG: f64 = 0.6;
/// … the centre within this distance of the model's joint (m)…
pub const SHOULDER_CENTRE_MAX_MOVE: f64 = 0.15;
/// … and SHO's distance from it within this fraction of its distance from the model's
/// joint.
pub const SHOULDER_CENTRE_MAX_RADIUS_CHANGE: f64 = 0.25;
/// Frames, evenly spaced, that [`functional_shoulder_centres`] fits at most.
const SHOULDER_FIT_FRAMES: usize = 300;

/// [`ShoulderFit`] for each side whose clavicle, scapula and SHO the model has and whose
/// thorax carries three or more tracked markers (`markers`: model marker, trajectory point).
/// Where the fit qualifies (the `SHOULDER_CENTRE_*` limits) the clavicle's joint moves to
/// the fitted centre, the girdle's bodies, markers and the shoulder joint moving the other
/// way in their frames (the model at zero the same), and SHO onto the fitted sphere.
pub fn functional_shoulder_centres(
    desc: &ModelDescription,
    traj: &Trajectories,
    markers: &[(usize, usize)],
) -> Result<(ModelDescription, Vec<ShoulderFit>), ScaleError> {
    let model = Model::build(desc).map_err(|e| ScaleError(e.to_string()))?;
    let n = traj.count();
    let mut out = desc.clone();
    let mut fits = Vec::new();
    for side in ["l", "r"] {
        let (Some(clav), Some(scap), Some(sho)) = (
            model.body(&format!("clavicle_{side}")),
            model.body(&format!("scapula_{side}")),
            model.marker(&format!("{}SHO", side.to_uppercase())),
        ) else {
            continue;
        };
        let Some(thorax) = model.body_parent[clav] else {
            continue;
        };
        if model.body_parent[scap] != Some(clav)
            || model.marker_body[sho] != scap
            || model.body_pos[scap].norm() > 1e-12
        {
            continue;
        }
        let Some(&(_, sho_point)) = markers.iter().find(|&&(m, _)| m == sho) else {
            continue;
        };
        let on_thorax: Vec<(V3, usize)> = markers
            .iter()
            .filter(|&&(m, _)| model.marker_body[m] == thorax)
            .map(|&(m, p)| (model.marker_pos[m], p))
            .collect();
        if on_thorax.len() < 3 {
            continue;
        }
        let usable: Vec<usize> = (0..traj.frames)
            .filter(|&f| {
                traj.is_valid(f, sho_point) && on_thorax.iter().all(|&(_, p)| traj.is_valid(f, p))
            })
            .collect();
        let step = usable.len().div_ceil(SHOULDER_FIT_FRAMES).max(1);
        // The thorax's markers as the model places them, about their mean.
        let sm = on_thorax.iter().map(|&(r, _)| r).sum::<V3>() / on_thorax.len() as f64;
        let sc: Vec<V3> = on_thorax.iter().map(|&(r, _)| r - sm).collect();
        let local: Vec<V3> = usable
            .iter()
            .step_by(step)
            .map(|&f| {
                let b: Vec<V3> = on_thorax
                    .iter()
                    .map(|&(_, p)| V3::from(traj.pos[f * n + p]))
                    .collect();
                let bm = b.iter().sum::<V3>() / b.len() as f64;
                let bc: Vec<V3> = b.iter().map(|x| x - bm).collect();
                let rot = procrustes(&sc, &bc);
                let origin = bm - rot * sm;
                rot.transpose() * (V3::from(traj.pos[f * n + sho_point]) - origin)
            })
            .collect();
        if local.len() < 50 {
            continue;
        }
        let c0 = model.body_pos[clav];
        let model_m = sphere_residual_about(std::slice::from_ref(&local), c0);
        let Some((c, rms, spread)) = sphere_fit(std::slice::from_ref(&local)) else {
            continue;
        };
        let moved = c - c0;
        let spread_deg = spread.max(0.0).sqrt().asin().to_degrees();
        let mean_distance =
            |c: V3| local.iter().map(|p| (p - c).norm()).sum::<f64>() / local.len() as f64;
        let (radius0, radius) = (mean_distance(c0), mean_distance(c));
        let used = rms <= SHOULDER_CENTRE_MAX_RATIO * model_m
            && (model_m - rms) * 1000.0 >= SHOULDER_CENTRE_MIN_GAIN_MM
            && spread_deg >= SHOULDER_CENTRE_MIN_SPREAD_DEG
            && moved.norm() <= SHOULDER_CENTRE_MAX_MOVE
            && (radius / radius0 - 1.0).abs() <= SHOULDER_CENTRE_MAX_RADIUS_CHANGE;
        if used {
            let (clav_name, scap_name) = (&model.body_name[clav], &model.body_name[scap]);
            let sho_name = &model.marker_name[sho];
            for b in out.bodies.iter_mut() {
                if b.name == *clav_name {
                    b.pos = [c.x, c.y, c.z];
                }
                if b.name == *clav_name || b.name == *scap_name {
                    b.com = (V3::from(b.com) - moved).into();
                }
                if b.parent.as_deref() == Some(scap_name.as_str()) {
                    b.pos = (V3::from(b.pos) - moved).into();
                }
            }
            for m in out.markers.iter_mut() {
                if m.body == *clav_name || m.body == *scap_name {
                    let mut p = V3::from(m.pos) - moved;
                    if m.name == *sho_name && p.norm() > 1e-9 {
                        p *= radius / p.norm();
                    }
                    m.pos = p.into();
                }
            }
        }
        fits.push(ShoulderFit {
            side: side.into(),
            frames: local.len(),
            model_mm: model_m * 1000.0,
            fitted_mm: rms * 1000.0,
            spread_deg,
            moved_mm: (moved * 1000.0).into(),
            radius_mm: [radius0 * 1000.0, radius * 1000.0],
            used,
        });
    }
    Ok((out, fits))
}

/// Largest number of trial frames [`refine_marker_placement`] fits.
pub const REFINE_FRAMES: usize = 16;

/// Marker placement refined on the motion trial itself: the markers' positions in their
/// segments that, with the best pose per frame, fit `frames` evenly spaced frames of `traj`
/// best, pulled toward the static placement with the weight of `prior` frames. Block
/// coordinate descent on Σ_f Σ_m |T_b(q_f) r_m − x_mf|² + prior Σ_m |r_m − r⁰_m|²: the poses
/// by [`solve_pose`], then each r_m in closed form (the prior-weighted mean of the measured
/// positions in the segment's frame), `rounds` times. Segment lengths and joint centres stay
/// the static trial's. A marker stuck on again elsewhere or swapped with its neighbour between
/// the trials otherwise leaves a constant error that no pose removes. `markers` pairs model
/// marker indices with trajectory points; the model's qpos `start` seeds the first pose (its
/// root is then put on the pelvis markers of each frame).
pub fn refine_marker_placement(
    desc: &ModelDescription,
    start: &[f64],
    traj: &Trajectories,
    markers: &[(usize, usize)],
    frames: usize,
    rounds: usize,
    prior: f64,
) -> Result<(ModelDescription, Refinement), ScaleError> {
    let mut model = Model::build(desc).map_err(|e| ScaleError(e.to_string()))?;
    let targets = |model: &Model, f: usize| frame_targets(model, traj, markers, f);
    // Frames with enough markers to pose every observed segment, evenly spaced.
    let picked = evenly_spaced_usable(traj, markers, frames);
    let mut out = Refinement::default();
    if picked.is_empty() || rounds == 0 {
        return Ok((desc.clone(), out));
    }
    out.frames = picked.len();
    let mut data = Data::new(&model);
    data.gravity = V3::from(traj.gravity);
    let mut poses: Vec<Vec<f64>> = Vec::with_capacity(picked.len());
    data.qpos.copy_from_slice(start);
    let pelvis = |f: usize| frame_root(&model, traj, markers, f);
    let root: Vec<Option<(V3, UnitQuaternion<f64>)>> = picked.iter().map(|&f| pelvis(f)).collect();
    let mut placed = desc.clone();
    let original: Vec<V3> = desc.markers.iter().map(|m| V3::from(m.pos)).collect();
    let residual = |sq: f64, n: usize| (sq / n.max(1) as f64).sqrt() * 1000.0;
    for round in 0..=rounds {
        let mut sums = vec![V3::zeros(); model.marker_name.len()];
        let mut counts = vec![0usize; model.marker_name.len()];
        let (mut sq, mut n) = (0.0, 0usize);
        let mut fits: Vec<f64> = Vec::with_capacity(picked.len());
        for (k, &f) in picked.iter().enumerate() {
            let t = targets(&model, f);
            let sol = if round == 0 {
                let s = pose_far_frame(&model, &mut data, start, poses.last(), root[k], &t);
                poses.push(data.qpos.clone());
                s
            } else {
                data.qpos.copy_from_slice(&poses[k]);
                let s = solve_pose(&model, &mut data, &t, 10, 1e-6);
                poses[k].copy_from_slice(&data.qpos);
                s
            };
            sq += sol.distances.iter().map(|d| d * d).sum::<f64>();
            n += sol.distances.len();
            fits.push(sol.rms);
        }
        // Frames whose pose solve found a local minimum (a fit far worse than the others')
        // would drag the markers along: they do not vote.
        let worst_fit = local_minimum_cutoff(&fits);
        for (k, &f) in picked.iter().enumerate() {
            if fits[k] > worst_fit {
                continue;
            }
            data.qpos.copy_from_slice(&poses[k]);
            kinematics(&model, &mut data);
            for tg in &targets(&model, f) {
                let b = model.marker_body[tg.marker];
                sums[tg.marker] += data.xrot[b].transpose() * (tg.position - data.xpos[b]);
                counts[tg.marker] += 1;
            }
        }
        if round == 0 {
            out.rms_before_mm = residual(sq, n);
        }
        out.rms_after_mm = residual(sq, n);
        if round == rounds {
            break;
        }
        for (i, mk) in placed.markers.iter_mut().enumerate() {
            let Some(m) = model.marker(&mk.name) else {
                continue;
            };
            if counts[m] == 0 {
                continue;
            }
            let r = (sums[m] + original[i] * prior) / (counts[m] as f64 + prior);
            mk.pos = [r.x, r.y, r.z];
        }
        model = Model::build(&placed).map_err(|e| ScaleError(e.to_string()))?;
    }
    for (i, mk) in placed.markers.iter().enumerate() {
        if markers
            .iter()
            .any(|&(m, _)| model.marker_name[m] == mk.name)
        {
            out.moved_mm.insert(
                mk.name.clone(),
                (V3::from(mk.pos) - original[i]).norm() * 1000.0,
            );
        }
    }
    out.poses = picked.into_iter().zip(poses).collect();
    Ok((placed, out))
}

/// The best pose of the model `desc` on `frames` evenly spaced frames of `traj` by its
/// `markers` (model marker, point; `start` the first frame's seed), as (frame, qpos): what
/// [`ankle_rotation_fit`] starts from where no placement refinement posed the frames.
pub fn pose_frames(
    desc: &ModelDescription,
    start: &[f64],
    traj: &Trajectories,
    markers: &[(usize, usize)],
    frames: usize,
) -> Result<Vec<(usize, Vec<f64>)>, ScaleError> {
    let model = Model::build(desc).map_err(|e| ScaleError(e.to_string()))?;
    let mut data = Data::new(&model);
    data.gravity = V3::from(traj.gravity);
    let mut previous: Option<Vec<f64>> = None;
    let mut out = Vec::new();
    for f in evenly_spaced_usable(traj, markers, frames) {
        let t = frame_targets(&model, traj, markers, f);
        let root = frame_root(&model, traj, markers, f);
        pose_far_frame(&model, &mut data, start, previous.as_ref(), root, &t);
        previous = Some(data.qpos.clone());
        out.push((f, data.qpos.clone()));
    }
    Ok(out)
}
