//! Trials of technical clusters alone, with no static trial of landmarks (c3d.org's
//! AMASS samples: `PV1`…`PV4` on the sacrum, `RTH1`…`RTH4` on the right thigh, `LSK1`… on
//! the left shank, `RFT1`… on the right foot). Each cluster's segment is told by its label
//! (a side letter, a segment code and a number), its pose per frame by a rigid fit of its
//! markers ([`cluster_poses`]), and the hips', knees' and ankles' centres by the clusters'
//! relative motion: the symmetrical centre of rotation estimation (SCoRE, Ehrig et al. 2006,
//! J Biomech 39:2798), the point fixed in both segments' frames ([`score_centre`]). From
//! them [`virtual_static`] makes a static trial of one frame of the trial, with the
//! landmarks Plug-in Gait scaling needs placed about those centres: scaling and the
//! calibrated-anatomical-systems attachment then take it as they take a real static trial.
//!
//! What clusters cannot tell, and is assumed: the pelvis is level at the chosen frame (its
//! ASIS and sacrum in one horizontal plane; a Plug-in Gait pelvis is tilted about 10°
//! anterior, so hip flexion reads that much lower), the ASIS width follows from the hip
//! centres by inverting Harrington's regression, the knee and ankle centres sit in the
//! hip's sagittal plane along their functional axes, and the feet's zero is their pose at
//! that frame.

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};

use crate::c3d::{Analog, C3d, Points};
use crate::signal::mapping::strip_prefix;
use crate::signal::Trajectories;

type V3 = Vector3<f64>;

/// A segment a cluster can be told to ride on by its label's code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClusterSegment {
    /// `PV`, `PEL`, `PELV`, `SAC` (with or without a side letter: s02's `RPV1`).
    Pelvis,
    /// `TH`, `THI`, `FEM`.
    Thigh,
    /// `SK`, `SH`, `SHK`, `SHN`, `TB`, `TIB`.
    Shank,
    /// `FT`, `FO`, `FOOT`.
    Foot,
}

/// The segment (and side, 0 left, 1 right) of a cluster marker's label: an optional side
/// letter, a segment code and a number (`LTH2`, `pv4`, `RPV1`); subject prefixes stripped,
/// case ignored. `None` for any other label, and for a limb's code without a side.
pub fn cluster_segment(
    label: &str,
    prefixes: &[String],
) -> Option<(Option<usize>, ClusterSegment)> {
    let l = strip_prefix(label, prefixes).trim().to_ascii_uppercase();
    let letters = l.trim_end_matches(|c: char| c.is_ascii_digit());
    let digits = l.len() - letters.len();
    if !(1..=2).contains(&digits) || !letters.chars().all(|c| c.is_ascii_alphabetic()) {
        return None;
    }
    let code = |c: &str| match c {
        "PV" | "PEL" | "PELV" | "SAC" => Some(ClusterSegment::Pelvis),
        "TH" | "THI" | "FEM" => Some(ClusterSegment::Thigh),
        "SK" | "SH" | "SHK" | "SHN" | "TB" | "TIB" => Some(ClusterSegment::Shank),
        "FT" | "FO" | "FOOT" => Some(ClusterSegment::Foot),
        _ => None,
    };
    if let Some(seg) = code(letters) {
        if seg == ClusterSegment::Pelvis {
            return Some((None, seg));
        }
    }
    let side = match letters.chars().next() {
        Some('L') => 0,
        Some('R') => 1,
        _ => return None,
    };
    code(&letters[1..]).map(|seg| match seg {
        ClusterSegment::Pelvis => (None, seg),
        _ => (Some(side), seg),
    })
}

/// The trial's clusters: point indices per segment (pelvis; thigh, shank, foot per side).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clusters {
    /// The pelvis's points.
    pub pelvis: Vec<usize>,
    /// The thighs' points (left, right).
    pub thigh: [Vec<usize>; 2],
    /// The shanks' points.
    pub shank: [Vec<usize>; 2],
    /// The feet's points.
    pub foot: [Vec<usize>; 2],
}

impl Clusters {
    /// The clusters `labels` name ([`cluster_segment`]).
    pub fn of(labels: &[String], prefixes: &[String]) -> Clusters {
        let mut c = Clusters::default();
        for (i, l) in labels.iter().enumerate() {
            match cluster_segment(l, prefixes) {
                Some((_, ClusterSegment::Pelvis)) => c.pelvis.push(i),
                Some((Some(s), ClusterSegment::Thigh)) => c.thigh[s].push(i),
                Some((Some(s), ClusterSegment::Shank)) => c.shank[s].push(i),
                Some((Some(s), ClusterSegment::Foot)) => c.foot[s].push(i),
                _ => {}
            }
        }
        c
    }

    /// The model body a cluster point rides on, by its segment.
    pub fn body_of(&self, point: usize) -> Option<&'static str> {
        const SIDES: [[&str; 3]; 2] = [
            ["femur_l", "tibia_l", "calcaneus_l"],
            ["femur_r", "tibia_r", "calcaneus_r"],
        ];
        if self.pelvis.contains(&point) {
            return Some("pelvis");
        }
        (0..2).find_map(|s| {
            [&self.thigh[s], &self.shank[s], &self.foot[s]]
                .iter()
                .position(|c| c.contains(&point))
                .map(|k| SIDES[s][k])
        })
    }

    /// Every cluster of three or more points: what a rigid fit can check.
    pub fn rigid_sets(&self) -> Vec<Vec<usize>> {
        std::iter::once(&self.pelvis)
            .chain(&self.thigh)
            .chain(&self.shank)
            .chain(&self.foot)
            .filter(|c| c.len() >= 3)
            .cloned()
            .collect()
    }

    /// Enough to scale a lower body: a pelvis and both thighs, three points each.
    pub fn usable(&self) -> bool {
        self.pelvis.len() >= 3 && self.thigh.iter().all(|t| t.len() >= 3)
    }
}

/// One cluster's rigid shape (each point's place in the cluster's frame) and, per frame, its
/// pose (world-from-cluster rotation and origin) where three or more of its points are seen.
#[derive(Debug, Clone)]
pub struct ClusterPoses {
    /// The points' places in the cluster frame (m; origin at their centroid).
    pub shape: Vec<V3>,
    /// Per frame, the pose, where it is known.
    pub pose: Vec<Option<(Matrix3<f64>, V3)>>,
    /// RMS distance of the seen points from the rigid shape, over the frames (mm).
    pub rms_mm: f64,
}

/// The rotation and translation taking `from` onto `to` in the least-squares sense (Kabsch).
fn rigid_fit(from: &[V3], to: &[V3]) -> (Matrix3<f64>, V3) {
    let n = from.len() as f64;
    let cf = from.iter().sum::<V3>() / n;
    let ct = to.iter().sum::<V3>() / n;
    let mut h = Matrix3::zeros();
    for (a, b) in from.iter().zip(to) {
        h += (b - ct) * (a - cf).transpose();
    }
    let Some(r) = crate::signal::rigid::procrustes_of(&h) else {
        return (Matrix3::identity(), ct - cf);
    };
    (r, ct - r * cf)
}

/// A cluster's poses in `traj`: its shape from the first frame in which all its points are
/// seen, refined once to each point's mean place in the fitted frames; `None` when no frame
/// sees them all or they are nearly in a line (spread under 5 mm across it).
pub fn cluster_poses(traj: &Trajectories, points: &[usize]) -> Option<ClusterPoses> {
    let n = traj.count();
    let at = |f: usize, p: usize| V3::from(traj.pos[f * n + p]);
    let first = (0..traj.frames).find(|&f| points.iter().all(|&p| traj.is_valid(f, p)))?;
    let seen: Vec<V3> = points.iter().map(|&p| at(first, p)).collect();
    let centroid = seen.iter().sum::<V3>() / seen.len() as f64;
    let mut shape: Vec<V3> = seen.iter().map(|p| p - centroid).collect();
    let mut cov = Matrix3::zeros();
    for s in &shape {
        cov += s * s.transpose();
    }
    let mut spread = SymmetricEigen::new(cov).eigenvalues;
    spread.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if spread[1] < 0.005f64.powi(2) {
        return None;
    }
    let fit = |shape: &[V3]| -> Vec<Option<(Matrix3<f64>, V3)>> {
        (0..traj.frames)
            .map(|f| {
                let (from, to): (Vec<V3>, Vec<V3>) = points
                    .iter()
                    .zip(shape)
                    .filter(|(&p, _)| traj.is_valid(f, p))
                    .map(|(&p, s)| (*s, at(f, p)))
                    .unzip();
                (from.len() >= 3).then(|| rigid_fit(&from, &to))
            })
            .collect()
    };
    let mut pose = fit(&shape);
    // Each point's mean place in the cluster's fitted frames.
    let mut sum = vec![(V3::zeros(), 0usize); points.len()];
    for (f, p) in pose.iter().enumerate() {
        let Some((r, t)) = p else { continue };
        for (k, &i) in points.iter().enumerate() {
            if traj.is_valid(f, i) {
                sum[k].0 += r.transpose() * (at(f, i) - t);
                sum[k].1 += 1;
            }
        }
    }
    if sum.iter().all(|s| s.1 > 0) {
        let mean: Vec<V3> = sum.iter().map(|(s, c)| s / *c as f64).collect();
        let c = mean.iter().sum::<V3>() / mean.len() as f64;
        shape = mean.iter().map(|m| m - c).collect();
        pose = fit(&shape);
    }
    let (mut sq, mut count) = (0.0, 0usize);
    for (f, p) in pose.iter().enumerate() {
        let Some((r, t)) = p else { continue };
        for (k, &i) in points.iter().enumerate() {
            if traj.is_valid(f, i) {
                sq += (r * shape[k] + t - at(f, i)).norm_squared();
                count += 1;
            }
        }
    }
    Some(ClusterPoses {
        shape,
        pose,
        rms_mm: (sq / count.max(1) as f64).sqrt() * 1000.0,
    })
}

/// A joint centre found by [`score_centre`]: its place in the parent's and the child's
/// cluster frames, and how well the two agree over the trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointCentre {
    /// In the parent cluster's frame (m).
    pub parent: V3,
    /// In the child cluster's frame (m).
    pub child: V3,
    /// RMS distance between the two over the frames where both clusters are seen (mm).
    pub rms_mm: f64,
    /// A hinge's axis, in the parent cluster's frame (unit).
    pub axis: Option<V3>,
    /// The smallest of the motion's determined directions, relative to the largest (how
    /// well the motion pins the centre down; small: the segments barely turned).
    pub conditioning: f64,
    /// How far the child turns from its orientation (relative to the parent) at the frame
    /// solved at, at most over the trial (deg).
    pub turn_deg: f64,
}

impl JointCentre {
    /// Its world position at frame `f` (the two clusters' estimates, averaged).
    pub fn at(&self, p: &ClusterPoses, c: &ClusterPoses, f: usize) -> Option<V3> {
        let (rp, tp) = p.pose.get(f).copied().flatten()?;
        let (rc, tc) = c.pose.get(f).copied().flatten()?;
        Some((rp * self.parent + tp + rc * self.child + tc) / 2.0)
    }

    /// Its axis in the world at frame `f`.
    pub fn axis_at(&self, p: &ClusterPoses, f: usize) -> Option<V3> {
        let (rp, _) = p.pose.get(f).copied().flatten()?;
        self.axis.map(|a| rp * a)
    }
}

/// The motion's directions below this fraction of the strongest count as undetermined.
const SCORE_DETERMINED: f64 = 1e-6;

/// Below this conditioning ([`JointCentre::conditioning`]) the hip's motion does not place
/// its centre across the body: the thigh must abduct and rotate (a star-arc calibration
/// does; gait, mostly flexion, does not, and SCoRE then puts hip centres several cm too far
/// apart).
pub const HIP_ML_DETERMINED: f64 = 1e-2;

/// SCoRE: the point fixed in both clusters' frames, the least-squares solution of
/// R_p(t) c_p + t_p(t) = R_c(t) c_c + t_c(t) over the frames where both are seen, solved in
/// the eigen-directions of its normal equations the motion determines, the others kept at
/// `prior` (a world point at frame `f0`; one direction at most). `fix` (a world unit normal n and a coordinate d)
/// holds the centre's coordinate along n at frame f0 to d, for what the motion leaves loose
/// (a hinge's centre along its axis; a hip's across the body in gait). `None` with fewer
/// than 20 shared frames or where the motion leaves the centre undetermined.
pub fn score_centre(
    p: &ClusterPoses,
    c: &ClusterPoses,
    f0: usize,
    prior: V3,
    fix: Option<(V3, f64)>,
) -> Option<JointCentre> {
    let mut nm = Matrix6::<f64>::zeros();
    let mut rhs = Vector6::<f64>::zeros();
    let mut frames = 0usize;
    for (a, b) in p.pose.iter().zip(&c.pose) {
        let (Some((rp, tp)), Some((rc, tc))) = (a, b) else {
            continue;
        };
        let mut m = nalgebra::Matrix3x6::<f64>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(rp);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rc));
        nm += m.transpose() * m;
        rhs += m.transpose() * (tc - tp);
        frames += 1;
    }
    if frames < 20 {
        return None;
    }
    let (rp0, tp0) = p.pose.get(f0).copied().flatten()?;
    let (rc0, tc0) = c.pose.get(f0).copied().flatten()?;
    let ordered = |m: &Matrix6<f64>| {
        let eig = SymmetricEigen::new(*m);
        let mut order: Vec<usize> = (0..6).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        (eig, order)
    };
    let (eig, order) = ordered(&nm);
    let max = eig.eigenvalues[order[5]];
    if max <= 0.0 {
        return None;
    }
    let conditioning = (eig.eigenvalues[order[0]] / max).max(0.0);
    if let Some((n, d)) = fix {
        let mut g = Vector6::<f64>::zeros();
        g.fixed_rows_mut::<3>(0).copy_from(&(rp0.transpose() * n));
        let w = nm.trace() / 3.0;
        nm += g * g.transpose() * w;
        rhs += g * (w * (d - tp0.dot(&n)));
    }
    let mut x0 = Vector6::<f64>::zeros();
    x0.fixed_rows_mut::<3>(0)
        .copy_from(&(rp0.transpose() * (prior - tp0)));
    x0.fixed_rows_mut::<3>(3)
        .copy_from(&(rc0.transpose() * (prior - tc0)));
    let (eig, order) = ordered(&nm);
    let max = eig.eigenvalues[order[5]];
    // One direction may be left at the prior (a hip that only flexes: across the body).
    let loose = order
        .iter()
        .filter(|&&k| eig.eigenvalues[k] < SCORE_DETERMINED * max)
        .count();
    if loose > 1 {
        return None;
    }
    let resid = rhs - nm * x0;
    let mut x = x0;
    for &k in &order[loose..] {
        let v = eig.eigenvectors.column(k);
        x += v * (v.dot(&resid) / eig.eigenvalues[k]);
    }
    let parent = V3::new(x[0], x[1], x[2]);
    let child = V3::new(x[3], x[4], x[5]);
    let (mut sq, mut count) = (0.0, 0usize);
    for (a, b) in p.pose.iter().zip(&c.pose) {
        if let (Some((rp, tp)), Some((rc, tc))) = (a, b) {
            sq += (rp * parent + tp - rc * child - tc).norm_squared();
            count += 1;
        }
    }
    let turn = rotation_axis(p, c, f0);
    Some(JointCentre {
        parent,
        child,
        rms_mm: (sq / count.max(1) as f64).sqrt() * 1000.0,
        axis: turn.map(|(a, _)| a),
        conditioning,
        turn_deg: turn.map_or(0.0, |(_, t)| t),
    })
}

/// The axis the child cluster turns about most, relative to the parent (in the parent's
/// frame): the principal direction of the rotation vectors taking the relative orientation
/// at `f0` to each frame's. A knee's is its flexion axis, an ankle's its plantar- and
/// dorsiflexion's. With it, the largest of those rotations (deg). `None` where they barely
/// turn.
pub fn rotation_axis(p: &ClusterPoses, c: &ClusterPoses, f0: usize) -> Option<(V3, f64)> {
    let (rp0, _) = p.pose.get(f0).copied().flatten()?;
    let (rc0, _) = c.pose.get(f0).copied().flatten()?;
    let rel0 = rp0.transpose() * rc0;
    let mut s = Matrix3::<f64>::zeros();
    let mut most = 0.0f64;
    for (a, b) in p.pose.iter().zip(&c.pose) {
        if let (Some((rp, _)), Some((rc, _))) = (a, b) {
            let turn =
                nalgebra::Rotation3::from_matrix_unchecked(rp.transpose() * rc * rel0.transpose());
            let w = turn.scaled_axis();
            most = most.max(w.norm());
            s += w * w.transpose();
        }
    }
    let eig = SymmetricEigen::new(s);
    let k = eig.eigenvalues.imax();
    (eig.eigenvalues[k] > 1e-6)
        .then(|| (eig.eigenvectors.column(k).into_owned(), most.to_degrees()))
}

/// A joint whose child cluster turns less than this far (deg) from its orientation at the
/// solved frame, relative to the parent, is not found from the motion (a still trial's
/// noise would place it anywhere; a walking hip turns 30–45°, an ankle 20–30°).
pub const MIN_TURN_DEG: f64 = 10.0;

/// A static trial made from the clusters' motion ([`virtual_static`]), and what it took.
#[derive(Debug, Clone)]
pub struct VirtualStatic {
    /// The static trial: one pose, repeated.
    pub c3d: C3d,
    /// The trial's frame (0-based) whose pose it holds.
    pub frame: usize,
    /// Each cluster point's body.
    pub bodies: Vec<(String, &'static str)>,
    /// One line on what was found and assumed.
    pub note: String,
}

/// Half the distance between the lateral and medial landmarks placed about a knee and an
/// ankle centre (m): a knee 100 mm and an ankle 70 mm wide, plus a marker's radius.
const KNEE_HALF: f64 = 0.057;
const ANKLE_HALF: f64 = 0.042;

/// Harrington's pelvis depth (mid-ASIS to mid-PSIS) is taken as this fraction of the ASIS
/// width (adults: about 160 of 240 mm).
const DEPTH_OF_WIDTH: f64 = 0.66;

/// A static trial of landmarks for a trial of clusters alone: the clusters' poses
/// ([`cluster_poses`]), the hip centres (SCoRE pelvis–thigh), knee centres (thigh–shank,
/// a hinge) and ankle centres (shank–foot, a hinge), and at the trial's frame in which the
/// legs are straightest (every cluster seen), LASI, RASI and SACR placed so that
/// Harrington's regression gives those hip centres (pelvis level, its depth
/// [`DEPTH_OF_WIDTH`] of its width), each knee's and ankle's lateral landmark and a medial
/// one (`MKNE`, `MANK`) on its functional axis either side of its centre, and the clusters
/// where they are. An error names what is missing or too still.
pub fn virtual_static(
    trial: &C3d,
    traj: &Trajectories,
    height_m: Option<f64>,
) -> Result<VirtualStatic, String> {
    let prefixes = &trial.subject.label_prefixes;
    let cl = Clusters::of(&traj.labels, prefixes);
    if !cl.usable() {
        return Err(
            "the clusters do not include a pelvis and both thighs, three markers each".into(),
        );
    }
    let track = |pts: &[usize], what: &str| -> Result<Option<ClusterPoses>, String> {
        if pts.len() < 3 {
            return Ok(None);
        }
        cluster_poses(traj, pts).map(Some).ok_or_else(|| {
            format!("the {what} cluster is never seen whole, or its markers lie in a line")
        })
    };
    let pelvis = track(&cl.pelvis, "pelvis")?.ok_or("no pelvis cluster")?;
    let side = ["left", "right"];
    let mut thigh = Vec::new();
    let mut shank = Vec::new();
    let mut foot = Vec::new();
    for (s, name) in side.iter().enumerate() {
        thigh.push(track(&cl.thigh[s], &format!("{name} thigh"))?.ok_or("no thigh cluster")?);
        shank.push(track(&cl.shank[s], &format!("{name} shank"))?);
        foot.push(track(&cl.foot[s], &format!("{name} foot"))?);
    }
    let up = V3::from(traj.up);
    let all_seen = |f: usize| {
        pelvis.pose[f].is_some()
            && (0..2).all(|s| {
                thigh[s].pose[f].is_some()
                    && shank[s].as_ref().is_none_or(|c| c.pose[f].is_some())
                    && foot[s].as_ref().is_none_or(|c| c.pose[f].is_some())
            })
    };
    let seen: Vec<usize> = (0..traj.frames).filter(|&f| all_seen(f)).collect();
    let &first = seen
        .first()
        .ok_or("no frame sees every cluster (three markers each)")?;
    let centroid = |c: &ClusterPoses, f: usize| c.pose[f].map(|(_, t)| t);
    // Solve at frame f0: the hips, then the knees and ankles in the hips' sagittal planes.
    struct Legs {
        hip: [JointCentre; 2],
        knee: [Option<JointCentre>; 2],
        ankle: [Option<JointCentre>; 2],
        /// The hips' separation, where the motion did not give it (m), and the height it
        /// came from.
        set_apart: Option<(f64, f64, &'static str)>,
    }
    let knees_and_ankles = |f0: usize, h: &[V3; 2]| {
        let lateral = (h[1] - h[0]).normalize();
        let mut knee = [None, None];
        let mut ankle = [None, None];
        for s in 0..2 {
            let Some(sk) = &shank[s] else { continue };
            let prior =
                (centroid(&thigh[s], f0).unwrap_or(h[s]) + centroid(sk, f0).unwrap_or(h[s])) / 2.0;
            knee[s] = score_centre(
                &thigh[s],
                sk,
                f0,
                prior,
                Some((lateral, h[s].dot(&lateral))),
            )
            .filter(|j| j.turn_deg >= MIN_TURN_DEG);
            let (Some(k), Some(ft)) = (knee[s], &foot[s]) else {
                continue;
            };
            let kc = k.at(&thigh[s], sk, f0).unwrap_or(h[s]);
            let prior = (centroid(sk, f0).unwrap_or(kc) + centroid(ft, f0).unwrap_or(kc)) / 2.0;
            ankle[s] = score_centre(sk, ft, f0, prior, Some((lateral, kc.dot(&lateral))))
                .filter(|j| j.turn_deg >= MIN_TURN_DEG);
        }
        (knee, ankle)
    };
    let solve = |f0: usize| -> Result<Legs, String> {
        let pc = centroid(&pelvis, f0).ok_or("pelvis unseen")?;
        let hip_at = |s: usize, fix: Option<(V3, f64)>| {
            let tc = centroid(&thigh[s], f0).unwrap_or(pc);
            // A start part of the way from the sacrum to the thigh cluster.
            let prior = pc + (tc - pc) * 0.4;
            let j = score_centre(&pelvis, &thigh[s], f0, prior, fix).ok_or_else(|| {
                format!("the {} thigh turns too little about the pelvis (or too few frames see both) to find its hip centre", side[s])
            })?;
            if j.turn_deg < MIN_TURN_DEG {
                return Err(format!(
                    "the {} thigh turns at most {:.0}° about the pelvis over the trial: too little to find its hip centre from the motion (walking turns it 30–45°)",
                    side[s], j.turn_deg
                ));
            }
            Ok(j)
        };
        let mut hip = [hip_at(0, None)?, hip_at(1, None)?];
        let centre = |hip: &[JointCentre; 2]| {
            [0, 1].map(|s| hip[s].at(&pelvis, &thigh[s], f0).unwrap_or(pc))
        };
        let mut h = centre(&hip);
        let (mut knee, mut ankle) = knees_and_ankles(f0, &h);
        let mut set_apart = None;
        if hip.iter().any(|j| j.conditioning < HIP_ML_DETERMINED) {
            // Across the body the motion leaves the hips loose: they are set apart as
            // Harrington's regression puts them for the pelvis width of a person of this
            // height (ASIS 0.14 of the height apart), about their midpoint.
            let (height, source) = match height_m {
                Some(hm) => (hm, "given"),
                None => {
                    let legs: Vec<f64> = (0..2)
                        .filter_map(|s| {
                            let sk = shank[s].as_ref()?;
                            let k = knee[s]?.at(&thigh[s], sk, f0)?;
                            let a = ankle[s]?.at(sk, foot[s].as_ref()?, f0)?;
                            Some((k - h[s]).norm() + (a - k).norm())
                        })
                        .collect();
                    if legs.is_empty() {
                        (1.75, "assumed")
                    } else {
                        let t = crate::model::deleva::table(crate::model::deleva::Sex::Male);
                        let leg = legs.iter().sum::<f64>() / legs.len() as f64;
                        (
                            (leg / (t.thigh.length + t.shank.length) * t.stature).clamp(0.5, 2.5),
                            "from the legs",
                        )
                    }
                }
            };
            let sep = 2.0 * (0.33 * 0.14 * height + 0.0073);
            let z = (h[1] - h[0]).normalize();
            let mid = (h[0] + h[1]).dot(&z) / 2.0;
            hip = [
                hip_at(0, Some((z, mid - sep / 2.0)))?,
                hip_at(1, Some((z, mid + sep / 2.0)))?,
            ];
            h = centre(&hip);
            (knee, ankle) = knees_and_ankles(f0, &h);
            set_apart = Some((sep, height, source));
        }
        Ok(Legs {
            hip,
            knee,
            ankle,
            set_apart,
        })
    };
    let first_pass = solve(first)?;
    // The frame whose legs are straightest (hip to ankle over the sum of the segments).
    let straightness = |legs: &Legs, f: usize| -> f64 {
        (0..2)
            .map(|s| {
                let h = legs.hip[s].at(&pelvis, &thigh[s], f);
                let k = shank[s]
                    .as_ref()
                    .and_then(|sk| legs.knee[s]?.at(&thigh[s], sk, f));
                let a = match (&shank[s], &foot[s]) {
                    (Some(sk), Some(ft)) => legs.ankle[s].and_then(|j| j.at(sk, ft, f)),
                    _ => None,
                };
                match (h, k, a) {
                    (Some(h), Some(k), Some(a)) => {
                        (a - h).norm() / ((k - h).norm() + (a - k).norm())
                    }
                    _ => 0.0,
                }
            })
            .sum()
    };
    let frame = seen
        .iter()
        .copied()
        .max_by(|&a, &b| straightness(&first_pass, a).total_cmp(&straightness(&first_pass, b)))
        .unwrap_or(first);
    let legs = solve(frame)?;
    let f = frame;
    let h: Vec<V3> = (0..2)
        .map(|s| legs.hip[s].at(&pelvis, &thigh[s], f).unwrap_or_default())
        .collect();
    let sep = (h[1] - h[0]).norm();
    if !(0.10..0.40).contains(&sep) {
        return Err(format!(
            "the hip centres found from the thighs' motion are {:.0} mm apart (a pelvis's are 150–250 mm): the thigh clusters may not move enough about the pelvis",
            sep * 1000.0
        ));
    }
    // Pelvis axes (ISB: x anterior, y up, z right), level at this frame.
    let z = (h[1] - h[0]) / sep;
    let y = (up - z * up.dot(&z)).normalize();
    let x = y.cross(&z);
    // Harrington (mm): hip = mid-ASIS + x(−0.24 PD − 9.9) + y(−0.30 PW − 10.9) ± z(0.33 PW + 7.3).
    let pw = (sep * 1000.0 / 2.0 - 7.3) / 0.33;
    let pd = DEPTH_OF_WIDTH * pw;
    let mid_asis =
        (h[0] + h[1]) / 2.0 - (x * (-0.24 * pd - 9.9) + y * (-0.30 * pw - 10.9)) / 1000.0;
    let mut points: Vec<(String, V3)> = vec![
        ("LASI".into(), mid_asis - z * pw / 2000.0),
        ("RASI".into(), mid_asis + z * pw / 2000.0),
        ("SACR".into(), mid_asis - x * pd / 1000.0),
    ];
    let mut found = vec![format!(
        "hips {:.1} / {:.1} mm",
        legs.hip[0].rms_mm, legs.hip[1].rms_mm
    )];
    let apart = legs.set_apart.map_or(String::new(), |(sep, height, source)| {
        format!(
            "; the thighs turn too little across the body to place the hips there (gait is mostly flexion), so they are set {:.0} mm apart, as Harrington's regression puts them for the pelvis of a person {height:.2} m tall ({source})",
            sep * 1000.0
        )
    });
    let sd = ["L", "R"];
    let sign = [-1.0, 1.0];
    let mut knees = Vec::new();
    let mut ankles = Vec::new();
    for s in 0..2 {
        let out = z * sign[s];
        // The axis, pointing out of the body; the pelvis's lateral axis where it runs
        // nearer up-down than across.
        let lateral = |a: Option<V3>, along: V3| -> V3 {
            let a = a.map(|a| if a.dot(&out) < 0.0 { -a } else { a });
            match a {
                Some(a) if a.dot(&out) > 0.7 => a,
                _ => (out - along * out.dot(&along)).normalize(),
            }
        };
        let Some(sk) = &shank[s] else { continue };
        let Some(k) = legs.knee[s] else { continue };
        let Some(kc) = k.at(&thigh[s], sk, f) else {
            continue;
        };
        let femur = (kc - h[s]).norm();
        if !(0.2..0.7).contains(&femur) {
            return Err(format!(
                "the {} knee centre found from the clusters' motion is {:.0} mm from the hip centre (a thigh is 300–550 mm long)",
                side[s],
                femur * 1000.0
            ));
        }
        let ka = lateral(k.axis_at(&thigh[s], f), (kc - h[s]) / femur);
        points.push((format!("{}KNE", sd[s]), kc + ka * KNEE_HALF));
        points.push((format!("{}MKNE", sd[s]), kc - ka * KNEE_HALF));
        knees.push(format!("{:.1}", k.rms_mm));
        let (Some(ft), Some(a)) = (&foot[s], legs.ankle[s]) else {
            continue;
        };
        let Some(ac) = a.at(sk, ft, f) else { continue };
        let tibia = (ac - kc).norm();
        if !(0.2..0.7).contains(&tibia) {
            return Err(format!(
                "the {} ankle centre found from the clusters' motion is {:.0} mm from the knee centre (a shank is 300–500 mm long)",
                side[s],
                tibia * 1000.0
            ));
        }
        let aa = lateral(a.axis_at(sk, f), (ac - kc) / tibia);
        points.push((format!("{}ANK", sd[s]), ac + aa * ANKLE_HALF));
        points.push((format!("{}MANK", sd[s]), ac - aa * ANKLE_HALF));
        ankles.push(format!("{:.1}", a.rms_mm));
    }
    if !knees.is_empty() {
        found.push(format!("knees {} mm", knees.join(" / ")));
    }
    let missed: Vec<String> = (0..2)
        .flat_map(|s| {
            let knee =
                (shank[s].is_some() && legs.knee[s].is_none()).then(|| format!("{} knee", side[s]));
            let ankle = (foot[s].is_some() && legs.knee[s].is_some() && legs.ankle[s].is_none())
                .then(|| format!("{} ankle", side[s]));
            [knee, ankle].into_iter().flatten()
        })
        .collect();
    let missed = if missed.is_empty() {
        String::new()
    } else {
        format!(
            "; the {} not found (turning under {MIN_TURN_DEG:.0}° or seen too little: those segments scaled from the height)",
            missed.join(", ")
        )
    };
    if !ankles.is_empty() {
        found.push(format!("ankles {} mm", ankles.join(" / ")));
    }
    // The clusters where they are (or where their rigid shape puts them) at that frame.
    let n = traj.count();
    let mut bodies = Vec::new();
    let tracks: Vec<(&Vec<usize>, &ClusterPoses)> = std::iter::once((&cl.pelvis, &pelvis))
        .chain((0..2).map(|s| (&cl.thigh[s], &thigh[s])))
        .chain((0..2).filter_map(|s| shank[s].as_ref().map(|c| (&cl.shank[s], c))))
        .chain((0..2).filter_map(|s| foot[s].as_ref().map(|c| (&cl.foot[s], c))))
        .collect();
    for (pts, track) in tracks {
        let Some((r, t)) = track.pose[f] else {
            continue;
        };
        for (k, &i) in pts.iter().enumerate() {
            let p = if traj.is_valid(f, i) {
                V3::from(traj.pos[f * n + i])
            } else {
                r * track.shape[k] + t
            };
            points.push((traj.labels[i].clone(), p));
            if let Some(b) = cl.body_of(i) {
                bodies.push((traj.labels[i].clone(), b));
            }
        }
    }
    // 0.2 s of the pose (10 to 100 frames, whatever the rate claims).
    let frames = ((0.2 * traj.rate).round() as usize).clamp(10, 100);
    let labels: Vec<String> = points.iter().map(|(l, _)| l.clone()).collect();
    let one: Vec<[f32; 3]> = points
        .iter()
        .map(|(_, p)| [0, 1, 2].map(|a| (p[a] * 1000.0) as f32))
        .collect();
    let xyz: Vec<[f32; 3]> = (0..frames).flat_map(|_| one.iter().copied()).collect();
    let mut pts = Points::from_samples(
        labels,
        "mm",
        traj.rate,
        frames,
        xyz,
        vec![1.0; frames * points.len()],
    );
    pts.x_screen = trial.points.x_screen.clone();
    pts.y_screen = trial.points.y_screen.clone();
    let mut c3d = C3d::new(pts, Analog::none(traj.rate));
    c3d.subject = trial.subject.clone();
    let note = format!(
        "no landmarks and no static trial: the {} cluster markers were told by their labels ({}), the hips', knees' and ankles' centres found from the clusters' motion (SCoRE; the two segments' estimates of each agree within {} RMS), and the model scaled to a static pose made of frame {} (the legs straightest){missed}{apart}, with the pelvis taken as level there (a Plug-in Gait pelvis tilts about 10° forward: hip flexion reads that much lower) and the feet's zero their pose there",
        bodies.len(),
        describe(&cl, &traj.labels),
        found.join(", "),
        traj.first_frame as usize + f
    );
    Ok(VirtualStatic {
        c3d,
        frame: f,
        bodies,
        note,
    })
}

/// `pelvis PV1–PV4, left thigh LTH1–LTH4, …` (`labels` the ones the clusters index).
pub fn describe(cl: &Clusters, labels: &[String]) -> String {
    let span = |pts: &[usize]| match (pts.first(), pts.last()) {
        (Some(&a), Some(&b)) if a != b => format!("{}–{}", labels[a], labels[b]),
        (Some(&a), _) => labels[a].clone(),
        _ => String::new(),
    };
    let mut parts = vec![format!("pelvis {}", span(&cl.pelvis))];
    for (s, name) in ["left", "right"].iter().enumerate() {
        for (pts, seg) in [
            (&cl.thigh[s], "thigh"),
            (&cl.shank[s], "shank"),
            (&cl.foot[s], "foot"),
        ] {
            if !pts.is_empty() {
                parts.push(format!("{name} {seg} {}", span(pts)));
            }
        }
    }
    parts.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cluster_labels_name_their_segments() {
        let none: Vec<String> = Vec::new();
        assert_eq!(
            cluster_segment("PV1", &none),
            Some((None, ClusterSegment::Pelvis))
        );
        assert_eq!(
            cluster_segment("pv4", &none),
            Some((None, ClusterSegment::Pelvis))
        );
        assert_eq!(
            cluster_segment("RPV2", &none),
            Some((None, ClusterSegment::Pelvis))
        );
        assert_eq!(
            cluster_segment("LTH3", &none),
            Some((Some(0), ClusterSegment::Thigh))
        );
        assert_eq!(
            cluster_segment("RSK4", &none),
            Some((Some(1), ClusterSegment::Shank))
        );
        assert_eq!(
            cluster_segment("LFT1", &none),
            Some((Some(0), ClusterSegment::Foot))
        );
        let p = vec!["A22:".to_string()];
        assert_eq!(
            cluster_segment("A22:RTH1", &p),
            Some((Some(1), ClusterSegment::Thigh))
        );
        for other in ["LKNE", "TH1", "RTA1", "LTHI", "RTH", "RAR2", "C7"] {
            assert_eq!(cluster_segment(other, &none), None, "{other}");
        }
    }

    /// Two clusters joined at a point, the child turning about it in two directions: SCoRE
    /// finds it (to 0.01 mm); a hinge's centre is held along its axis to the plane asked, and
    /// its axis is the one it turns about.
    #[test]
    fn score_finds_the_point_both_clusters_turn_about() {
        let centre = V3::new(0.1, 0.2, 0.9);
        let (cp, cc) = (V3::new(0.05, -0.1, 0.08), V3::new(-0.02, 0.2, 0.03));
        let rot =
            |a: f64, b: f64| nalgebra::Rotation3::from_euler_angles(a, b, 0.3 * a).into_inner();
        let mk = |hinge: bool| {
            let mut p = Vec::new();
            let mut c = Vec::new();
            for f in 0..200 {
                let t = f as f64 * 0.05;
                let rp = rot(0.1 * t.sin(), 0.05 * t.cos());
                let rel = if hinge {
                    nalgebra::Rotation3::from_axis_angle(&V3::x_axis(), 0.8 * t.sin()).into_inner()
                } else {
                    rot(0.5 * t.sin(), 0.4 * (1.3 * t).cos())
                };
                let rc = rp * rel;
                let tp = centre + V3::new(0.01 * t, 0.0, 0.0) - rp * cp;
                let tc = centre + V3::new(0.01 * t, 0.0, 0.0) - rc * cc;
                p.push(Some((rp, tp)));
                c.push(Some((rc, tc)));
            }
            let poses = |pose| ClusterPoses {
                shape: Vec::new(),
                pose,
                rms_mm: 0.0,
            };
            (poses(p), poses(c))
        };
        let (p, c) = mk(false);
        let j = score_centre(&p, &c, 0, V3::zeros(), None).unwrap();
        let at = j.at(&p, &c, 0).unwrap();
        let true0 = centre;
        assert!((at - true0).norm() < 1e-5, "{at:?}");
        assert!(j.rms_mm < 1e-3);
        let (p, c) = mk(true);
        let j = score_centre(&p, &c, 0, V3::new(0.3, 0.2, 0.9), Some((V3::x(), 0.0))).unwrap();
        let at = j.at(&p, &c, 0).unwrap();
        assert!(at.x.abs() < 1e-6, "{at:?}");
        assert!(j.rms_mm < 1e-3, "{}", j.rms_mm);
        // On the hinge's line through the true centre.
        let axis = j.axis_at(&p, 0).unwrap();
        let off = (at - centre) - axis * (at - centre).dot(&axis);
        assert!(off.norm() < 1e-5, "{off:?}");
        // Unheld, the hinge's centre along its axis is undetermined (left at the prior), and
        // said so by its conditioning.
        let free = score_centre(&p, &c, 0, V3::new(0.3, 0.2, 0.9), None).unwrap();
        assert!(free.conditioning < 1e-9, "{}", free.conditioning);
        assert!(j.axis_at(&p, 0).unwrap().x.abs() > 0.99);
    }
}
