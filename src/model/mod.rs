//! The immutable skeleton: bodies, joints, ranges of motion, inertial parameters and markers,
//! built from a serde description (`ModelDescription`, JSON) so that a user can supply another
//! skeleton without code changes; `default.rs` builds the project's full-body model and the
//! seed paper's variant; `mjcf.rs` exports any model to MuJoCo's MJCF.
//!
//! Conventions (`METHOD.md` §3): generalised coordinates in MuJoCo's layout. A free joint has
//! qpos `[x y z qw qx qy qz]` (world position, world-from-body quaternion) and qvel
//! `[vx vy vz` (world) `ωx ωy ωz]` (body); a ball joint qpos `[qw qx qy qz]` (parent-from-child)
//! and qvel ω in the child frame; a hinge one angle (rad). Every joint sits at its child body's
//! origin, and body frames are parallel to their parent's when all joints are at zero.

pub mod clusters;
pub mod default;
pub mod deleva;
pub mod mjcf;
pub mod scale;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A joint, as described.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum JointDesc {
    /// Six degrees of freedom (the root).
    Free {
        /// Joint name.
        name: String,
    },
    /// Three rotational degrees of freedom.
    Ball {
        /// Joint name.
        name: String,
        /// The three reported angles: rotations about these child-frame axes in this order
        /// (intrinsic, R = R₁(θ₁) R₂(θ₂) R₃(θ₃)); each axis ± a coordinate axis, all three
        /// different. Empty: no reported angles.
        #[serde(default)]
        coordinates: Vec<BallCoordinate>,
    },
    /// One rotational degree of freedom about `axis` (child frame, unit length).
    Hinge {
        /// Joint (and coordinate) name.
        name: String,
        /// Rotation axis in the child frame.
        axis: [f64; 3],
        /// Range of motion (rad).
        range: [f64; 2],
        /// The angle at which the child sits as described (rad; MuJoCo's `ref`): the joint
        /// turns the child by the coordinate minus this. Scaling sets it where a static
        /// trial defines the coordinate's zero (the subtalar joint: the standing foot).
        #[serde(default, rename = "ref", skip_serializing_if = "is_zero")]
        reference: f64,
    },
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl JointDesc {
    /// Joint name.
    pub fn name(&self) -> &str {
        match self {
            Self::Free { name } | Self::Ball { name, .. } | Self::Hinge { name, .. } => name,
        }
    }
}

/// One reported angle of a ball joint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BallCoordinate {
    /// Coordinate name (OpenSim style, e.g. `hip_flexion_r`).
    pub name: String,
    /// Rotation axis (child frame): ±X, ±Y or ±Z.
    pub axis: [f64; 3],
    /// Range of motion (rad).
    pub range: [f64; 2],
}

/// A body, as described: the joint to its parent sits at `pos` in the parent's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyDesc {
    /// Body name.
    pub name: String,
    /// Parent body name; `None` for the root (which must come first and have a free joint).
    pub parent: Option<String>,
    /// The joint to the parent.
    pub joint: JointDesc,
    /// Joint centre in the parent frame (m); for the root, its initial world position.
    pub pos: [f64; 3],
    /// The root's initial orientation (world-from-body quaternion `[w, x, y, z]`); ignored
    /// for other bodies, whose frames are parallel to their parent's at zero.
    #[serde(default)]
    pub quat: Option<[f64; 4]>,
    /// Mass (kg), > 0.
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: [f64; 3],
    /// Inertia about the centre of mass in body axes (kg·m²): `[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`.
    pub inertia: [f64; 6],
}

/// A marker fixed to a body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerDesc {
    /// Marker name (Plug-in Gait names for the default model).
    pub name: String,
    /// Body it is attached to.
    pub body: String,
    /// Position in the body frame (m).
    pub pos: [f64; 3],
}

/// A whole model, as described (and as read from / written to JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDescription {
    /// Model name.
    pub name: String,
    /// Bodies, parents before children, the root first.
    pub bodies: Vec<BodyDesc>,
    /// Markers.
    pub markers: Vec<MarkerDesc>,
}

/// What is wrong with a model description.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("model: {0}")]
pub struct ModelError(pub String);

/// Joint kinds of the built model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// 7 qpos, 6 qvel.
    Free,
    /// 4 qpos, 3 qvel.
    Ball,
    /// 1 qpos, 1 qvel.
    Hinge,
}

impl JointKind {
    /// (nq, nv).
    pub fn sizes(self) -> (usize, usize) {
        match self {
            Self::Free => (7, 6),
            Self::Ball => (4, 3),
            Self::Hinge => (1, 1),
        }
    }
}

/// The built, immutable model.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Model name.
    pub name: String,
    /// Number of bodies (the world is not a body).
    pub nbody: usize,
    /// Number of position coordinates.
    pub nq: usize,
    /// Number of velocity coordinates (degrees of freedom).
    pub nv: usize,
    /// Body names.
    pub body_name: Vec<String>,
    /// Parent body index, `None` for the root.
    pub body_parent: Vec<Option<usize>>,
    /// Joint of each body.
    pub joint_kind: Vec<JointKind>,
    /// Joint names.
    pub joint_name: Vec<String>,
    /// Joint position in the parent frame.
    pub body_pos: Vec<Vector3<f64>>,
    /// Hinge axis (child frame; zero for other joints).
    pub joint_axis: Vec<Vector3<f64>>,
    /// First qpos index of each body's joint.
    pub qpos_adr: Vec<usize>,
    /// First qvel index of each body's joint.
    pub dof_adr: Vec<usize>,
    /// Body of each degree of freedom.
    pub dof_body: Vec<usize>,
    /// Previous degree of freedom on the path to the root (`None` at the root's first).
    pub dof_parent: Vec<Option<usize>>,
    /// Every DOF's ancestors on the path to the root, nearest first (the `dof_parent`
    /// chain, stored so that the tree-sparse factorisations do not chase it).
    pub dof_ancestors: Vec<Vec<usize>>,
    /// Body masses.
    pub body_mass: Vec<f64>,
    /// Centres of mass (body frame).
    pub body_com: Vec<Vector3<f64>>,
    /// Inertia about the centre of mass (body axes).
    pub body_inertia: Vec<Matrix3<f64>>,
    /// Hinge ranges (rad), `None` for free and ball joints.
    pub joint_range: Vec<Option<[f64; 2]>>,
    /// Per body: a hinge's reference angle (the coordinate at which the child sits as
    /// described; 0 for other joints): the joint turns the child by q − ref.
    pub joint_ref: Vec<f64>,
    /// Ball joints' reported angles (empty for other joints).
    pub ball_coordinates: Vec<Vec<BallCoordinate>>,
    /// Marker names.
    pub marker_name: Vec<String>,
    /// Marker bodies.
    pub marker_body: Vec<usize>,
    /// Marker positions in their body frame.
    pub marker_pos: Vec<Vector3<f64>>,
    /// The description it was built from.
    pub description: ModelDescription,
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl Model {
    /// Build and validate a model from its description. Bodies are numbered depth-first from
    /// the root (children in description order), as MuJoCo numbers an MJCF file, so that
    /// qpos and qvel have the layout of the exported `model.xml`.
    pub fn build(d: &ModelDescription) -> Result<Model, ModelError> {
        let err = |m: String| Err(ModelError(m));
        if d.bodies.is_empty() {
            return err("no bodies".into());
        }
        if d.bodies.len() > 1000 {
            return err(format!(
                "{} bodies: at most 1000 are supported",
                d.bodies.len()
            ));
        }
        let d = &depth_first(d);

        let n = d.bodies.len();
        let mut m = Model {
            name: d.name.clone(),
            nbody: n,
            nq: 0,
            nv: 0,
            body_name: Vec::with_capacity(n),
            body_parent: Vec::with_capacity(n),
            joint_kind: Vec::with_capacity(n),
            joint_name: Vec::with_capacity(n),
            body_pos: Vec::with_capacity(n),
            joint_axis: Vec::with_capacity(n),
            qpos_adr: Vec::with_capacity(n),
            dof_adr: Vec::with_capacity(n),
            dof_body: Vec::new(),
            dof_parent: Vec::new(),
            dof_ancestors: Vec::new(),
            body_mass: Vec::with_capacity(n),
            body_com: Vec::with_capacity(n),
            body_inertia: Vec::with_capacity(n),
            joint_range: Vec::with_capacity(n),
            joint_ref: Vec::with_capacity(n),
            ball_coordinates: Vec::with_capacity(n),
            marker_name: Vec::new(),
            marker_body: Vec::new(),
            marker_pos: Vec::new(),
            description: d.clone(),
        };
        for (i, b) in d.bodies.iter().enumerate() {
            if m.body_name.contains(&b.name) {
                return err(format!("body '{}' appears twice", b.name));
            }
            let parent = match (&b.parent, i) {
                (None, 0) => None,
                (None, _) => {
                    return err(format!(
                        "body '{}' has no parent; only the first body (the root) may",
                        b.name
                    ))
                }
                (Some(p), 0) => {
                    return err(format!("the root body '{}' has a parent '{p}'", b.name))
                }
                (Some(p), _) => match m.body_name.iter().position(|n| n == p) {
                    Some(k) => Some(k),
                    None => {
                        return err(format!(
                            "body '{}': parent '{p}' is not defined before it",
                            b.name
                        ))
                    }
                },
            };
            let mut joint_ref = 0.0;
            let (kind, axis, range, coords) = match &b.joint {
                JointDesc::Free { .. } => (JointKind::Free, Vector3::zeros(), None, vec![]),
                JointDesc::Ball { coordinates, .. } => {
                    if !coordinates.is_empty() {
                        let idx: Vec<Option<usize>> =
                            coordinates.iter().map(|c| axis_index(&c.axis)).collect();
                        let distinct = idx.len() == 3
                            && idx.iter().all(Option::is_some)
                            && idx[0] != idx[1]
                            && idx[1] != idx[2]
                            && idx[0] != idx[2];
                        if !distinct {
                            return err(format!(
                                "joint '{}': a ball joint reports three angles about ±X, ±Y, ±Z, each axis once",
                                b.joint.name()
                            ));
                        }
                    }
                    (JointKind::Ball, Vector3::zeros(), None, coordinates.clone())
                }
                JointDesc::Hinge {
                    axis,
                    range,
                    reference,
                    ..
                } => {
                    if !reference.is_finite() {
                        return err(format!(
                            "joint '{}': the reference angle must be a number",
                            b.joint.name()
                        ));
                    }
                    joint_ref = *reference;
                    let a = Vector3::from(*axis);
                    if !finite(axis) || a.norm() < 1e-9 {
                        return err(format!(
                            "joint '{}': the hinge axis must be a non-zero vector",
                            b.joint.name()
                        ));
                    }
                    if !finite(range) || range[0] > range[1] {
                        return err(format!(
                            "joint '{}': range {range:?} must be [min, max]",
                            b.joint.name()
                        ));
                    }
                    (JointKind::Hinge, a.normalize(), Some(*range), vec![])
                }
            };
            if (i == 0) != (kind == JointKind::Free) {
                return err(format!(
                    "body '{}': the root, and only the root, has a free joint",
                    b.name
                ));
            }
            if !(b.mass.is_finite() && b.mass > 0.0) {
                return err(format!(
                    "body '{}': mass {} kg must be positive",
                    b.name, b.mass
                ));
            }
            if !finite(&b.pos) || !finite(&b.com) || !finite(&b.inertia) {
                return err(format!(
                    "body '{}': position, centre of mass and inertia must be finite",
                    b.name
                ));
            }
            let [ixx, iyy, izz, ixy, ixz, iyz] = b.inertia;
            let inertia = Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
            let eig = inertia.symmetric_eigenvalues();
            let (a, bb, c) = (eig[0], eig[1], eig[2]);
            if a <= 0.0
                || bb <= 0.0
                || c <= 0.0
                || a + bb < c * (1.0 - 1e-9)
                || a + c < bb * (1.0 - 1e-9)
                || bb + c < a * (1.0 - 1e-9)
            {
                return err(format!(
                    "body '{}': the inertia is not physical (principal moments {eig:?})",
                    b.name
                ));
            }
            let (nq, nv) = kind.sizes();
            m.qpos_adr.push(m.nq);
            m.dof_adr.push(m.nv);
            for k in 0..nv {
                m.dof_body.push(i);
                let prev = if k > 0 {
                    Some(m.nv + k - 1)
                } else {
                    parent.map(|p| m.dof_adr[p] + m.joint_kind[p].sizes().1 - 1)
                };
                m.dof_parent.push(prev);
                let mut chain = Vec::new();
                let mut a = prev;
                while let Some(d) = a {
                    chain.push(d);
                    a = m.dof_parent[d];
                }
                m.dof_ancestors.push(chain);
            }
            m.nq += nq;
            m.nv += nv;
            m.body_name.push(b.name.clone());
            m.body_parent.push(parent);
            m.joint_kind.push(kind);
            m.joint_name.push(b.joint.name().to_string());
            m.body_pos.push(Vector3::from(b.pos));
            m.joint_axis.push(axis);
            m.body_mass.push(b.mass);
            m.body_com.push(Vector3::from(b.com));
            m.body_inertia.push(inertia);
            m.joint_range.push(range);
            m.joint_ref.push(joint_ref);
            m.ball_coordinates.push(coords);
        }
        for mk in &d.markers {
            let Some(body) = m.body_name.iter().position(|n| *n == mk.body) else {
                return err(format!("marker '{}': no body '{}'", mk.name, mk.body));
            };
            if m.marker_name.contains(&mk.name) {
                return err(format!("marker '{}' appears twice", mk.name));
            }
            if !finite(&mk.pos) {
                return err(format!("marker '{}': position must be finite", mk.name));
            }
            m.marker_name.push(mk.name.clone());
            m.marker_body.push(body);
            m.marker_pos.push(Vector3::from(mk.pos));
        }
        Ok(m)
    }

    /// The DOFs on body `b`'s path to the root (its own and every ancestor's), ascending: the
    /// only columns where a marker row of `b` can be nonzero.
    pub fn path_dofs(&self, b: usize) -> Vec<usize> {
        let mut p = Vec::new();
        let mut c = Some(b);
        while let Some(cb) = c {
            let d = self.dof_adr[cb];
            p.extend(d..d + self.joint_kind[cb].sizes().1);
            c = self.body_parent[cb];
        }
        p.sort_unstable();
        p
    }

    /// `q`, a configuration of `from`, as one of this model: each joint's coordinates copied
    /// from `from`'s joint of the same name and kind, the others (joints `from` lacks) at
    /// their neutral values.
    pub fn qpos_from(&self, from: &Model, q: &[f64]) -> Vec<f64> {
        let mut out = self.neutral_qpos();
        for b in 0..self.nbody {
            let Some(a) = from
                .joint_name
                .iter()
                .position(|j| *j == self.joint_name[b])
            else {
                continue;
            };
            if from.joint_kind[a] != self.joint_kind[b] {
                continue;
            }
            let n = self.joint_kind[b].sizes().0;
            let (i, j) = (self.qpos_adr[b], from.qpos_adr[a]);
            if let Some(src) = q.get(j..j + n) {
                out[i..i + n].copy_from_slice(src);
            }
        }
        out
    }

    /// The neutral configuration (MuJoCo's qpos0): the bodies as described — identity
    /// quaternions, hinges at their reference angles (zero unless scaling set one), the root at
    /// its described position.
    pub fn neutral_qpos(&self) -> Vec<f64> {
        let mut q = vec![0.0; self.nq];
        for b in 0..self.nbody {
            let a = self.qpos_adr[b];
            match self.joint_kind[b] {
                JointKind::Free => {
                    q[a..a + 3].copy_from_slice(self.body_pos[b].as_slice());
                    let r = self.description.bodies[b]
                        .quat
                        .unwrap_or([1.0, 0.0, 0.0, 0.0]);
                    let n = r.iter().map(|x| x * x).sum::<f64>().sqrt();
                    for k in 0..4 {
                        q[a + 3 + k] = if n > 0.0 {
                            r[k] / n
                        } else {
                            f64::from(u8::from(k == 0))
                        };
                    }
                }

                JointKind::Ball => q[a] = 1.0,
                JointKind::Hinge => q[a] = self.joint_ref[b],
            }
        }
        q
    }

    /// Index of a body by name.
    pub fn body(&self, name: &str) -> Option<usize> {
        self.body_name.iter().position(|n| n == name)
    }

    /// Index of a marker by name.
    pub fn marker(&self, name: &str) -> Option<usize> {
        self.marker_name.iter().position(|n| n == name)
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.body_mass.iter().sum()
    }
}

/// The description with its bodies in depth-first order from the root (children in their
/// order of appearance). Bodies whose parent is unknown keep their place at the end, so that
/// `Model::build` reports them.
fn depth_first(d: &ModelDescription) -> ModelDescription {
    let n = d.bodies.len();
    let mut order = Vec::with_capacity(n);
    let mut placed = vec![false; n];
    fn visit(d: &ModelDescription, i: usize, order: &mut Vec<usize>, placed: &mut [bool]) {
        if placed[i] {
            return;
        }
        placed[i] = true;
        order.push(i);
        for (c, b) in d.bodies.iter().enumerate() {
            if b.parent.as_deref() == Some(d.bodies[i].name.as_str()) && c != i {
                visit(d, c, order, placed);
            }
        }
    }
    visit(d, 0, &mut order, &mut placed);
    order.extend((0..n).filter(|&i| !placed[i]));

    ModelDescription {
        name: d.name.clone(),
        bodies: order.into_iter().map(|i| d.bodies[i].clone()).collect(),
        markers: d.markers.clone(),
    }
}

/// Which coordinate axis ±e_k a unit axis is, if it is one.
fn axis_index(a: &[f64; 3]) -> Option<usize> {
    let k = (0..3).max_by(|&i, &j| a[i].abs().total_cmp(&a[j].abs()))?;
    let others: f64 = (0..3).filter(|&i| i != k).map(|i| a[i].abs()).sum();
    ((a[k].abs() - 1.0).abs() < 1e-9 && others < 1e-9).then_some(k)
}

/// The parent-from-child rotation of a ball joint from its three reported angles (rad):
/// R = R₁(θ₁) R₂(θ₂) R₃(θ₃), as a quaternion `[w, x, y, z]`.
pub fn ball_quat(coords: &[BallCoordinate], angles: [f64; 3]) -> [f64; 4] {
    let mut q = nalgebra::UnitQuaternion::identity();
    for (c, a) in coords.iter().zip(angles) {
        let axis = nalgebra::Unit::new_normalize(Vector3::from(c.axis));
        q *= nalgebra::UnitQuaternion::from_axis_angle(&axis, a);
    }
    let c = q.into_inner().coords;
    [c.w, c.x, c.y, c.z]
}

/// The three reported angles (rad) of a ball joint's quaternion `[w, x, y, z]`: the
/// intrinsic Tait–Bryan decomposition about its coordinate axes (signs included).
pub fn ball_angles(coords: &[BallCoordinate], q: [f64; 4]) -> [f64; 3] {
    let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    ));
    let r = uq.to_rotation_matrix().into_inner();
    // Arrays, not vectors: the control step's joint limits call this (no allocation there).
    let idx: [usize; 3] =
        std::array::from_fn(|n| coords.get(n).and_then(|c| axis_index(&c.axis)).unwrap_or(0));
    let sign: [f64; 3] =
        std::array::from_fn(|n| coords.get(n).map_or(1.0, |c| c.axis[idx[n]].signum()));
    let (i, j, k) = (idx[0], idx[1], idx[2]);
    // Parity of (i, j, k): +1 for cyclic orders.
    let eps = if (i + 1) % 3 == j { 1.0 } else { -1.0 };
    let b = (eps * r[(i, k)]).clamp(-1.0, 1.0).asin();
    let a = (-eps * r[(j, k)]).atan2(r[(k, k)]);
    let c = (-eps * r[(i, j)]).atan2(r[(i, i)]);
    [a * sign[0], b * sign[1], c * sign[2]]
}

/// The turn of an angle (rad, defined modulo 2π) nearest a range, and how far past the range
/// it is there (0 inside).
pub fn nearest_turn(angle: f64, [lo, hi]: [f64; 2]) -> (f64, f64) {
    use std::f64::consts::TAU;
    let past = |q: f64| (lo - q).max(q - hi).max(0.0);
    let r = angle.rem_euclid(TAU);
    [r - TAU, r, r + TAU]
        .into_iter()
        .map(|q| (q, past(q)))
        .fold((angle, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
}

/// A ball joint's reported angles ([`ball_angles`]'s) as judged against its coordinates'
/// ranges: the rotation
/// R₁(θ₁) R₂(θ₂) R₃(θ₃) is also R₁(θ₁ + π) R₂(π − θ₂) R₃(θ₃ + π), and of the two the one
/// nearer the ranges (its largest excursion the smaller) is taken, each angle at its turn
/// nearest its range ([`nearest_turn`]). [`ball_angles`] alone gives |θ₂| ≤ 90°, so a middle
/// range wider than that (the shoulder's adduction, −180°…45°) needs the second: without it
/// an arm raised past 90° read as 89° past its flexion range. Returns the angles, how far
/// past each range they are, and whether it is the second representation (whose θ₂ has the
/// rate −θ̇₂ of [`ball_angle_rates`]'s).
pub fn ball_angles_in_ranges(coords: &[BallCoordinate], t: [f64; 3]) -> ([f64; 3], [f64; 3], bool) {
    use std::f64::consts::PI;
    let judge = |t: [f64; 3]| {
        let n = [0, 1, 2].map(|i| nearest_turn(t[i], coords[i].range));
        (n.map(|x| x.0), n.map(|x| x.1))
    };
    let (a, pa) = judge(t);
    let (b, pb) = judge([t[0] + PI, PI - t[1], t[2] + PI]);
    let worst = |p: [f64; 3]| p.iter().copied().fold(0.0, f64::max);
    if worst(pb) < worst(pa) {
        (b, pb, true)
    } else {
        (a, pa, false)
    }
}

/// Rates of the reported angles of a ball joint (rad/s, rad/s²) from its quaternion
/// `[w, x, y, z]` and its angular velocity and acceleration in the child frame (MuJoCo's
/// ball-joint q̇ and q̈). With R = R₁(θ₁) R₂(θ₂) R₃(θ₃) about the signed axes aᵢ, the
/// child-frame angular velocity is ω = E θ̇, E = [R₃ᵀR₂ᵀa₁, R₃ᵀa₂, a₃], so θ̇ = E⁻¹ ω and
/// θ̈ = E⁻¹ (ω̇ − Ė θ̇), with d(Rᵢᵀ)/dt = −θ̇ᵢ [aᵢ]× Rᵢᵀ. E is singular at gimbal lock
/// (θ₂ = ±90°), where the rates are undefined: NaN there.
pub fn ball_angle_rates(
    coords: &[BallCoordinate],
    q: [f64; 4],
    w: [f64; 3],
    wdot: [f64; 3],
) -> ([f64; 3], [f64; 3]) {
    use nalgebra::{Matrix3, Rotation3, Unit};
    let nan = ([f64::NAN; 3], [f64::NAN; 3]);
    if coords.len() != 3 {
        return nan;
    }
    let th = ball_angles(coords, q);
    let a: [Vector3<f64>; 3] = std::array::from_fn(|i| Vector3::from(coords[i].axis).normalize());
    let rot = |i: usize| Rotation3::from_axis_angle(&Unit::new_unchecked(a[i]), th[i]);
    let (r2t, r3t) = (rot(1).inverse(), rot(2).inverse());
    let r2t_a1 = r2t * a[0];
    let e = [r3t * r2t_a1, r3t * a[1], a[2]];
    let m = Matrix3::from_columns(&e);
    let Some(inv) = m.try_inverse() else {
        return nan;
    };
    if m.determinant().abs() < 1e-9 {
        return nan;
    }
    let td = inv * Vector3::from(w);
    let e2_dot = -td[2] * a[2].cross(&e[1]);
    let e1_dot = -td[2] * a[2].cross(&e[0]) + r3t * (-td[1] * a[1].cross(&r2t_a1));
    let tdd = inv * (Vector3::from(wdot) - td[0] * e1_dot - td[1] * e2_dot);
    ([td[0], td[1], td[2]], [tdd[0], tdd[1], tdd[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// θ̇ and θ̈ against central differences of the angles along a motion with constant
    /// child-frame angular acceleration, q(t) = q₀ ⊗ exp(ω₀ t + ω̇ t²/2) (exact to O(t³)).
    #[test]
    fn ball_angle_rates_match_differences_of_the_angles() {
        use nalgebra::UnitQuaternion;
        let coords: Vec<BallCoordinate> =
            [([0.0, 0.0, 1.0]), ([-1.0, 0.0, 0.0]), ([0.0, 1.0, 0.0])]
                .iter()
                .map(|&axis| BallCoordinate {
                    name: String::new(),
                    axis,
                    range: [-3.0, 3.0],
                })
                .collect();
        let q0 = ball_quat(&coords, [0.4, -0.6, 1.2]);
        let uq0 =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q0[0], q0[1], q0[2], q0[3]));
        let (w0, wd) = (Vector3::new(1.3, -2.1, 0.7), Vector3::new(-4.0, 3.0, 5.5));
        let at = |t: f64| {
            let c = (uq0 * UnitQuaternion::from_scaled_axis(w0 * t + wd * (t * t / 2.0)))
                .into_inner()
                .coords;
            [c.w, c.x, c.y, c.z]
        };
        let h = 1e-4;
        let (td, tdd) = ball_angle_rates(&coords, q0, w0.into(), wd.into());
        let (p, m) = (ball_angles(&coords, at(h)), ball_angles(&coords, at(-h)));
        // The angular velocity at ±h (child frame, to O(h²)): ω₀ + ω̇ t.
        let (tp, _) = ball_angle_rates(&coords, at(h), (w0 + wd * h).into(), wd.into());
        let (tm, _) = ball_angle_rates(&coords, at(-h), (w0 - wd * h).into(), wd.into());
        for k in 0..3 {
            let fd = (p[k] - m[k]) / (2.0 * h);
            assert!((td[k] - fd).abs() < 1e-6, "θ̇{k}: {} vs {fd}", td[k]);
            let fdd = (tp[k] - tm[k]) / (2.0 * h);
            assert!((tdd[k] - fdd).abs() < 1e-4, "θ̈{k}: {} vs {fdd}", tdd[k]);
        }
        // Gimbal lock: undefined, not a wrong number.
        let locked = ball_quat(&coords, [0.3, std::f64::consts::FRAC_PI_2, 0.2]);
        assert!(ball_angle_rates(&coords, locked, w0.into(), wd.into()).0[0].is_nan());
    }

    #[test]
    fn ball_angles_invert_ball_quat_for_every_axis_order_and_sign() {
        let orders = [
            [2, 0, 1],
            [0, 1, 2],
            [1, 2, 0],
            [2, 1, 0],
            [0, 2, 1],
            [1, 0, 2],
        ];
        for order in orders {
            for signs in [[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]] {
                let coords: Vec<BallCoordinate> = order
                    .iter()
                    .zip(signs)
                    .map(|(&k, s)| {
                        let mut axis = [0.0; 3];
                        axis[k] = s;
                        BallCoordinate {
                            name: String::new(),
                            axis,
                            range: [-3.0, 3.0],
                        }
                    })
                    .collect();
                for angles in [[0.3, -0.7, 1.1], [-2.0, 0.2, -0.4], [1.0, 1.3, 2.9]] {
                    let back = ball_angles(&coords, ball_quat(&coords, angles));
                    for k in 0..3 {
                        assert!(
                            (back[k] - angles[k]).abs() < 1e-12,
                            "{order:?} {signs:?} {angles:?} -> {back:?}"
                        );
                    }
                }
            }
        }
    }
}
