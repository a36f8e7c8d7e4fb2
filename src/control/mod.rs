//! The prioritised operational-space marker controller (`METHOD.md` §2): per level, the task
//! inertia Λ = (J̃ A⁻¹ J̃ᵀ)⁺ with a singularity-robust inverse, dynamically consistent null
//! spaces applied recursively, bias-acceleration (J̇q̇) compensation, then a posture and
//! damping task in the remaining null space.
//!
//! # How the step is computed (and why it is fast)
//! With the tree-sparse factor A = Lᵀ D L of the mass matrix, the change of variables
//! u = D^½ L q̈ turns the A-metric into the Euclidean one: a marker row j becomes
//! k = j L⁻¹ D^-½ (one pass up the marker's path with the factor in articulated-body form,
//! `dynamics::factor_articulated`: `L[k][j] = l_k · S_j`), J A⁻¹ Jᵀ = K Kᵀ,
//! the dynamically consistent projector N = I − A⁻¹JᵀΛJ becomes the symmetric (damped) projector
//! I − KᵀΛK, and q̈ = L⁻¹ D^-½ u. Each level's rows are multiplied by the projector factors
//! of the levels above (X = K P, as blocked matrix products), its Gram matrix G = X Xᵀ is
//! J̃A⁻¹J̃ᵀ, and the damped inverse Λ = U diag(λ/(λ² + c²)) Uᵀ is W = G (G² + c² I)⁻¹,
//! through one Cholesky factor of G² + c² I instead of an eigen-decomposition; the level adds
//! u += Xᵀ W rhs and the factor I − Xᵀ W X. Γ = Lᵀ D^½ u + b + g. No n × n projector is
//! formed and nothing is allocated per step. [`dense::marker_space_step_dense`] is the same
//! law written out with
//! explicit projectors and eigen-decompositions; tests compare the two.

#![allow(clippy::needless_range_loop)] // matrix code reads best with indices

pub mod dense;
pub mod hierarchy;
pub mod linalg;

use crate::dynamics::Data;
use crate::model::{JointKind, Model};
use linalg::{
    cholesky_in_place, cholesky_solve_many, cholesky_solve_pair, count_above, dot, gemm,
    gemm_symmetric, mirror_upper, transpose, Mat,
};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Gains of one level: F* = ẍ_d + kv (ẋ_d − ẋ) + kp (x_d − x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Stiffness (1/s²).
    pub kp: f64,
    /// Damping (1/s).
    pub kv: f64,
}

impl Gains {
    /// Critically damped: kv = 2√kp.
    pub fn critical(kp: f64) -> Gains {
        Gains {
            kp,
            kv: 2.0 * kp.sqrt(),
        }
    }

    /// One gain written `KP` (critically damped) or `KP:KV` (1/s², 1/s), e.g. `2500` or
    /// `900:40`; kp in (0, 1e6), kv in [0, 1e4).
    pub fn parse(text: &str) -> Result<Gains, String> {
        let num = |s: &str, what: &str| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| format!("gain '{text}': {what} '{}' is not a number", s.trim()))
        };
        let (kp, kv) = match text.split_once(':') {
            Some((a, b)) => (num(a, "kp")?, Some(num(b, "kv")?)),
            None => (num(text, "kp")?, None),
        };
        if !(kp.is_finite() && kp > 0.0 && kp < 1e6) {
            return Err(format!(
                "gain '{text}': kp must be positive and below 1e6 (1/s²)"
            ));
        }
        match kv {
            Some(kv) if !(kv.is_finite() && (0.0..1e4).contains(&kv)) => Err(format!(
                "gain '{text}': kv must be at least 0 and below 1e4 (1/s)"
            )),
            Some(kv) => Ok(Gains { kp, kv }),
            None => Ok(Gains::critical(kp)),
        }
    }

    /// The longest step at which semi-implicit Euler (q̇ first, then q with the new q̇: the
    /// simulation's integrator) keeps this loop, ė̈ = −kp e − kv ė, from growing: its
    /// one-step matrix has determinant 1 − kv·h and trace 2 − kp·h² − kv·h, stable while
    /// kv·h < 2 and kp·h² + 2 kv·h < 4 (s). Critically damped at kp = 2500 that is 16.6 ms,
    /// a 60 Hz frame: one step per frame there is on the edge, at 50 Hz past it.
    pub fn stable_step(&self) -> f64 {
        let by_damping = if self.kv > 0.0 {
            2.0 / self.kv
        } else {
            f64::INFINITY
        };
        let by_both = (-self.kv + (self.kv * self.kv + 4.0 * self.kp).sqrt()) / self.kp;
        by_damping.min(by_both)
    }

    /// Gains per level, comma-separated (`2500,1600,900:40`; the last is reused for deeper
    /// levels).
    pub fn parse_levels(text: &str) -> Result<Vec<Gains>, String> {
        let v: Vec<Gains> = text
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(Gains::parse)
            .collect::<Result<_, _>>()?;
        if v.is_empty() {
            return Err("gains: give at least one level's kp".into());
        }
        Ok(v)
    }
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlSettings {
    /// Gains per marker level (the last is reused for deeper levels).
    pub levels: Vec<Gains>,
    /// Posture task gains (toward the reference pose, in the null space of all markers).
    pub posture: Gains,
    /// Joint limits: a coordinate moving toward a limit gets a top-priority task that stops
    /// it this far (rad) inside it — braked from a distance that grows with its speed,
    /// then held at the margin's edge; a negative margin lets it that far past the limit
    /// (the default, [`BACKSTOP_MARGIN`]); `None` turns the task off.
    pub limit_margin: Option<f64>,
    /// Gains of the joint-limit task.
    pub limit_gains: Gains,
    /// Eigenvalues of J̃A⁻¹J̃ᵀ below this fraction of the first level's largest are dropped
    /// (the singularity-robust inverse).
    pub singular_threshold: f64,
    /// Solve the root's pose from its markers first and exactly, ahead of the rest of the
    /// first level ([`root_first_level`]): the levels below then split by the root's subtrees,
    /// ~2× faster per step (on by default; docs/decisions.md for its effect on accuracy).
    #[serde(default = "yes")]
    pub root_first: bool,
    /// Two-rate control (m): the task structure — the levels' rows in u-space, their
    /// projections and damped inverses, which depend on the configuration only — is formed
    /// again once a tracked model marker has moved this far since it was formed (and when
    /// the targets or the joints held change); the steps between solve the formed structure
    /// for their own targets, velocities and bias forces, with Γ from their own mass
    /// matrix ([`marker_space_step`]). 0 forms it every step. docs/decisions.md for the
    /// default's effect on accuracy.
    #[serde(default = "default_refresh_m")]
    pub refresh_m: f64,
}

/// The default joint-limit margin (rad): coordinates are stopped 0.5 rad (29°) past their
/// ranges.
pub const BACKSTOP_MARGIN: f64 = -0.5;

fn yes() -> bool {
    true
}

fn default_refresh_m() -> f64 {
    0.02
}

impl ControlSettings {
    /// The longest stable step of all its loops ([`Gains::stable_step`]): the levels', the
    /// posture's and, where it is on, the joint-limit task's (s).
    pub fn stable_step(&self) -> f64 {
        let limits = self.limit_margin.map(|_| self.limit_gains);
        self.levels
            .iter()
            .chain(std::iter::once(&self.posture))
            .chain(limits.as_ref())
            .map(Gains::stable_step)
            .fold(f64::INFINITY, f64::min)
    }
}

impl Default for ControlSettings {
    fn default() -> Self {
        ControlSettings {
            // kp = 2500 /s² (ω = 50 rad/s), critically damped: see docs/decisions.md.
            levels: vec![Gains::critical(2500.0)],
            // kp = 5 /s² (ω ≈ 2.2 rad/s, a third of a stride's frequency): weak enough that
            // it no longer holds the weakly observed directions the damped inverse leaves to
            // it (the thigh's axial rotation), strong enough to hold the unobserved ones
            // (docs/decisions.md, session 14).
            posture: Gains::critical(5.0),
            singular_threshold: 1e-2,
            // A backstop by default: a coordinate may go past its range by up to 0.5 rad
            // (measurement and model errors do, by up to ~30° on the shared trials) but no
            // further — no wrist turned a full revolution, no forearm the wrong way round
            // (docs/decisions.md, session 17). Held inside the range (`--joint-limits`) it
            // costs marker error.
            limit_margin: Some(BACKSTOP_MARGIN),
            limit_gains: Gains::critical(400.0),
            root_first: true,
            refresh_m: default_refresh_m(),
        }
    }
}

/// One marker target at a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerTarget {
    /// Model marker index.
    pub marker: usize,
    /// Desired position, velocity, acceleration (world).
    pub x: [[f64; 3]; 3],
}

/// q ⊖ q_ref as a velocity-space vector (quaternion differences as rotation vectors in the
/// child frame).
pub fn configuration_difference(model: &Model, q: &[f64], q_ref: &[f64], out: &mut [f64]) {
    let quat = |v: &[f64]| {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]))
    };
    for b in 0..model.nbody {
        let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
        match model.joint_kind[b] {
            JointKind::Free => {
                for k in 0..3 {
                    out[d + k] = q[a + k] - q_ref[a + k];
                }
                let w: Vector3<f64> =
                    (quat(&q_ref[a + 3..a + 7]).inverse() * quat(&q[a + 3..a + 7])).scaled_axis();
                out[d + 3..d + 6].copy_from_slice(w.as_slice());
            }
            JointKind::Ball => {
                let w: Vector3<f64> =
                    (quat(&q_ref[a..a + 4]).inverse() * quat(&q[a..a + 4])).scaled_axis();
                out[d..d + 3].copy_from_slice(w.as_slice());
            }
            JointKind::Hinge => out[d] = q[a] - q_ref[a],
        }
    }
}

/// Scratch for the controller, sized for the model (allocated once per run).
#[derive(Debug, Clone)]
pub struct ControlData {
    /// Joint torques Γ of the last step (the root's six are its residual wrench).
    pub torque: Vec<f64>,
    /// The accelerations q̈ = A⁻¹ (Γ − b − g) the torques produce.
    pub qacc: Vec<f64>,
    /// Rank kept per task at the last step (the joint-limit task first when active): the
    /// eigenvalues of J̃A⁻¹J̃ᵀ above the cutoff. Counted only when `count_ranks` is set
    /// (an m³/6 factorisation per level); empty otherwise.
    pub rank: Vec<usize>,
    /// Whether to count `rank` (off by default; diagnostics and tests).
    pub count_ranks: bool,
    /// Joint rows held at the last step: coordinates at a limit, hinges not observed by any
    /// tracked marker, and three per ball joint not observed.
    pub limits_active: usize,
    /// Whether to split the levels below the root task by the root's subtrees (on by
    /// default; off evaluates the same law on all DOFs at once, for tests).
    pub split_subtrees: bool,
    /// Steps that formed the task structure (the others solved the one formed before:
    /// `ControlSettings::refresh_m`), and steps whose solve of the formed one was rejected
    /// and formed instead.
    pub formations: usize,
    pub rejected: usize,
    /// The reference's velocity and acceleration per DOF (zero by default: a reference
    /// pose held still). The joint task's rows for DOFs no marker observes follow
    /// q̈_ref − kp (q ⊖ q_ref) − kv (q̇ − q̇_ref), and the posture task damps q̇ − q̇_ref: a
    /// segment hidden for a while is carried along a path to where it reappears.
    pub ref_vel: Vec<f64>,
    pub ref_acc: Vec<f64>,
    /// Whether a structure is formed, for which targets (level, marker) in order, and the
    /// model markers' positions when it was.
    formed: bool,
    formed_targets: Vec<(usize, usize)>,
    formed_pos: Vec<Vector3<f64>>,
    formed_origin: Vector3<f64>,
    /// The first marker level's targets on the root body, and the others (scratch).
    root_targets: Vec<MarkerTarget>,
    rest_targets: Vec<MarkerTarget>,
    ws: Workspace,
}

#[derive(Debug, Clone)]
struct Workspace {
    /// Per body: the DOFs on the path from the root to it (ascending, ancestor-closed).
    paths: Vec<Vec<usize>>,
    /// Per DOF: whether some tracked marker moves with it; per body: whether every DOF on
    /// its path is known to be observed (scratch).
    observed: Vec<bool>,
    body_seen: Vec<bool>,
    /// 1/√D and √D of the factor.
    dinv_sqrt: Vec<f64>,
    d_sqrt: Vec<f64>,
    /// The current level's rows (row stride nv) and right-hand sides.
    rows: Vec<f64>,
    rhs: Vec<f64>,
    /// The projected rows X_l of the levels solved so far (stride nv), each level's Xᵀ
    /// (nv × m_l, stride m_l, at nv × the level's first row), and its W_l (m_l × m_l).
    xrows: Vec<f64>,
    xt: Vec<f64>,
    wmat: Vec<f64>,
    levels: Vec<LevelFactor>,
    /// m × m scratch: products, the Gram matrix G, H = G² + c² I and its factor.
    ymat: Vec<f64>,
    zmat: Vec<f64>,
    gram: Vec<f64>,
    hmat: Vec<f64>,
    ldl: Vec<f64>,
    /// Scratch vectors of the row count.
    y: Vec<f64>,
    z: Vec<f64>,
    zv: Vec<f64>,
    /// The solution in u-space, and scratch vectors of length nv.
    u: Vec<f64>,
    v: Vec<f64>,
    dq_ref: Vec<f64>,
    /// The joint task's rows as formed: the hinges and ball coordinates at a limit (the
    /// first `limit_rows`), then the hinges and ball joints (a row per axis) no marker
    /// observes; and this step's limit rows
    /// (scratch).
    limits: Vec<JointRow>,
    limit_rows: usize,
    limits_now: Vec<JointRow>,
    /// The current level's rows per body: (first row, end row, markers); for the joint
    /// task one group per row.
    groups: Vec<(usize, usize, usize)>,
    /// The body of each group of the level being built.
    group_body: Vec<usize>,
    /// Per target: F* − J̇q̇ (3 each).
    target_rhs: Vec<f64>,
    /// The motion subspace columns S_k as 6-vectors (ω, v_o), and per DOF a 6-vector
    /// accumulator of the factor's recursions.
    s6: Vec<[f64; 6]>,
    acc6: Vec<[f64; 6]>,
    /// Per body b and DOF j on its path (in path order, from `ujac_off[b]`): the 6-vector
    /// t_bj with which a spatial row Φ on b has the u-space entry (Φ · t_bj) / √D_j
    /// ([`body_u_jacobians`]).
    ujac: Vec<[f64; 6]>,
    ujac_off: Vec<usize>,
    /// Largest squared row norm of the first level (the reference for rounding noise).
    noise_ref: f64,
    /// Per body: the subtree of the root it lies in (`ROOT` for the root itself), and each
    /// subtree's DOFs as a column range; empty when the DOFs of a subtree are not contiguous.
    subtree_of_body: Vec<usize>,
    subtrees: Vec<(usize, usize)>,
    /// Per subtree: the last marker level with rows in it (scratch; `usize::MAX`: none).
    subtree_last: Vec<usize>,
    /// One level's rows over all DOFs (stride n) and groups (first row, end row, markers,
    /// subtree), while they are split by subtree; per subtree row, its row in the level
    /// and its root columns (scratch).
    frows: Vec<f64>,
    fgroups: Vec<(usize, usize, usize, usize)>,
    row_map: Vec<usize>,
    root_map: Vec<[f64; 6]>,
    /// The factor's l_k as formed (the solve's factor: `data.factor_l` may be newer).
    l6: Vec<[f64; 6]>,
    /// Per formed level: its rows K before projection, where each row's right-hand side
    /// comes from, and (levels split by subtree) the rows' root columns.
    krows: Vec<f64>,
    row_src: Vec<usize>,
    kroot: Vec<[f64; 6]>,
    /// The tasks' right-hand sides (per source, at `Source::srhs_off`), the sources, and
    /// the marker sources' groups, target order and offsets from the groups' centroids.
    srhs: Vec<f64>,
    sources: Vec<Source>,
    src_groups: Vec<RowGroup>,
    src_order: Vec<usize>,
    src_d: Vec<Vector3<f64>>,
    /// Per body Σ S_j q̈_j over its path, with this state's S_j and as formed (scratch).
    body_acc: Vec<[f64; 6]>,
    body_acc_formed: Vec<[f64; 6]>,
    /// One spatial vector per body (scratch).
    spatial: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// Elements of `xrows`/`xt`, `wmat`, `krows`, `row_src`/`kroot`, `srhs` and `src_order`
    /// in use by the formed levels.
    x_used: usize,
    w_used: usize,
    k_used: usize,
    map_used: usize,
    srhs_used: usize,
    order_used: usize,
}

/// The subtree index of the root body itself.
const ROOT: usize = usize::MAX;
/// The root's free joint: DOFs 0..6 (when the levels are split by subtree).
const ROOT_DOFS: usize = 6;

impl ControlData {
    /// Workspace for `model`.
    pub fn new(model: &Model) -> ControlData {
        let n = model.nv;
        let nm = model.marker_name.len();
        let cap = (3 * nm).max(n).max(1);
        // Rows over all tasks: the joint task (limit rows and unobserved hinges, at most two
        // per DOF) and every marker's three.
        let total = 2 * n + 3 * nm;
        let paths: Vec<Vec<usize>> = (0..model.nbody).map(|b| model.path_dofs(b)).collect();
        let (subtree_of_body, subtrees) = root_subtrees(model).unwrap_or_default();
        let ujac_off: Vec<usize> = paths
            .iter()
            .scan(0, |acc, p| {
                let o = *acc;
                *acc += p.len();
                Some(o)
            })
            .collect();
        let ujac_len = paths.iter().map(Vec::len).sum();
        ControlData {
            torque: vec![0.0; n],
            qacc: vec![0.0; n],
            rank: Vec::with_capacity(nm + 2),
            count_ranks: false,
            limits_active: 0,
            split_subtrees: true,
            formations: 0,
            rejected: 0,
            ref_vel: vec![0.0; n],
            ref_acc: vec![0.0; n],
            formed: false,
            formed_targets: Vec::with_capacity(nm),
            formed_pos: vec![Vector3::zeros(); nm],
            formed_origin: Vector3::zeros(),
            root_targets: Vec::with_capacity(nm),
            rest_targets: Vec::with_capacity(nm),
            ws: Workspace {
                paths,
                observed: vec![false; n],
                body_seen: vec![false; model.nbody],
                dinv_sqrt: vec![0.0; n],
                d_sqrt: vec![0.0; n],
                rows: vec![0.0; cap * n],
                rhs: vec![0.0; cap],
                xrows: vec![0.0; total * n],
                xt: vec![0.0; total * n],
                // W per level (m²), or G and H's factor for a level kept factored (2 m²).
                wmat: vec![0.0; 2 * total * cap],
                levels: Vec::with_capacity((nm + 2) * model.nbody.max(1)),
                ymat: vec![0.0; cap * cap],
                zmat: vec![0.0; cap * cap],
                gram: vec![0.0; cap * cap],
                hmat: vec![0.0; cap * cap],
                ldl: vec![0.0; cap * cap],
                y: vec![0.0; cap],
                z: vec![0.0; cap],
                zv: vec![0.0; cap],
                u: vec![0.0; n],
                v: vec![0.0; n],
                dq_ref: vec![0.0; n],
                limits: Vec::with_capacity(2 * n),
                limit_rows: 0,
                limits_now: Vec::with_capacity(2 * n),
                groups: Vec::with_capacity(model.nbody.max(n).max(1)),
                group_body: Vec::with_capacity(model.nbody.max(1)),
                target_rhs: vec![0.0; 3 * nm],
                s6: vec![[0.0; 6]; n],
                acc6: vec![[0.0; 6]; n],
                ujac: vec![[0.0; 6]; ujac_len],
                ujac_off,
                noise_ref: 0.0,
                subtree_last: vec![usize::MAX; subtrees.len()],
                subtree_of_body,
                subtrees,
                frows: vec![0.0; cap * n],
                fgroups: Vec::with_capacity(nm + n),
                row_map: vec![0; cap],
                root_map: vec![[0.0; 6]; cap],
                l6: vec![[0.0; 6]; n],
                krows: vec![0.0; total * n],
                row_src: vec![0; total],
                kroot: vec![[0.0; 6]; total],
                srhs: vec![0.0; total],
                sources: Vec::with_capacity(nm + 2),
                src_groups: Vec::with_capacity(nm.max(1)),
                src_order: vec![0; nm],
                src_d: vec![Vector3::zeros(); nm],
                spatial: vec![(Vector3::zeros(), Vector3::zeros()); model.nbody],
                body_acc: vec![[0.0; 6]; model.nbody],
                body_acc_formed: vec![[0.0; 6]; model.nbody],
                x_used: 0,
                w_used: 0,
                k_used: 0,
                map_used: 0,
                srhs_used: 0,
                order_used: 0,
            },
        }
    }
}

/// Per body its subtree of the root, and each subtree's DOF range.
type Subtrees = (Vec<usize>, Vec<(usize, usize)>);

/// The root's subtrees (one per child of the root body) and the subtree of every body, when
/// the root is a free joint on DOFs 0..6 and each subtree's DOFs are contiguous (as in a
/// depth-first layout); `None` otherwise.
fn root_subtrees(model: &Model) -> Option<Subtrees> {
    if model.nbody == 0
        || model.joint_kind[0] != JointKind::Free
        || model.body_parent[0].is_some()
        || model.dof_adr[0] != 0
    {
        return None;
    }
    let mut of_body = vec![ROOT; model.nbody];
    let mut of_top = vec![ROOT; model.nbody];
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    let mut count: Vec<usize> = Vec::new();
    for b in 1..model.nbody {
        // The ancestor of b that hangs from the root.
        let mut top = b;
        loop {
            match model.body_parent[top] {
                Some(0) => break,
                Some(p) => top = p,
                None => return None,
            }
        }
        if of_top[top] == ROOT {
            of_top[top] = ranges.len();
            ranges.push((usize::MAX, 0));
            count.push(0);
        }
        let k = of_top[top];
        of_body[b] = k;
        let (d, nd) = (model.dof_adr[b], model.joint_kind[b].sizes().1);
        let r = &mut ranges[k];
        r.0 = r.0.min(d);
        r.1 = r.1.max(d + nd);
        count[k] += nd;
    }
    // Contiguous: each range holds exactly its subtree's DOFs.
    let ok = ranges
        .iter()
        .zip(&count)
        .all(|(&(a, e), &c)| e - a == c && a >= ROOT_DOFS);
    ok.then_some((of_body, ranges))
}

/// With `settings.root_first`: the index of the first marker level when its markers on the
/// root body fix the root's pose: at least three of them, not close to a line (the second
/// principal spread of their positions above 5 mm). Their task then comes first and is solved exactly — it sets the
/// root's six u-space coordinates and nothing else — and the levels below act on the other
/// DOFs only. The reference law ([`dense`]) uses the same rule.
pub fn root_first_level(
    model: &Model,
    data: &Data,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
) -> Option<usize> {
    if !settings.root_first || model.nbody == 0 || model.joint_kind[0] != JointKind::Free {
        return None;
    }
    let li = levels.iter().position(|l| !l.is_empty())?;
    let on_root = || {
        levels[li]
            .iter()
            .filter(|t| model.marker_body[t.marker] == 0)
            .map(|t| data.marker_pos[t.marker])
    };
    let k = on_root().count();
    if k < 3 {
        return None;
    }
    let mean = on_root().fold(Vector3::zeros(), |a, p| a + p) / k as f64;
    let scatter = on_root().fold(nalgebra::Matrix3::zeros(), |a, p| {
        let d = p - mean;
        a + d * d.transpose()
    }) / k as f64;
    // The second principal spread above 5 mm: two eigenvalues of the scatter above 25 mm²,
    // counted by Sylvester's inertia (no eigen-decomposition: this runs every step).
    let mut w = [0.0; 9];
    (count_above(scatter.as_slice(), 3, 0.005 * 0.005, &mut w) >= 2).then_some(li)
}

/// The marker level whose rows, before any projection, set the singularity-robust cutoff's
/// reference: the first non-empty level — or, when the root task takes every marker of that
/// level (root first, all of them on the root), the next non-empty one, the first level
/// solved with the damped inverse (a reference from the heavy root alone damps too little:
/// a pelvis-only first level diverged). The reference law ([`dense`]) uses the same rule.
pub(crate) fn reference_level(
    model: &Model,
    levels: &[Vec<MarkerTarget>],
    root_level: Option<usize>,
) -> Option<usize> {
    let first = levels.iter().position(|l| !l.is_empty())?;
    let root_only = levels[first]
        .iter()
        .all(|t| model.marker_body[t.marker] == 0);
    if root_level == Some(first) && root_only {
        levels[first + 1..]
            .iter()
            .position(|l| !l.is_empty())
            .map(|k| first + 1 + k)
    } else {
        Some(first)
    }
}

#[inline]
fn dot6(a: &[f64; 6], b: &[f64; 6]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]
}

#[inline]
fn axpy6(y: &mut [f64; 6], s: f64, x: &[f64; 6]) {
    for k in 0..6 {
        y[k] += s * x[k];
    }
}

/// One step of a leaf-first pass over the articulated factor: DOF i's accumulated force
/// F_i plus its own y_i l_i goes to its parent DOF (the sum over each DOF's descendants that
/// Lᵀ's solves and products need).
#[inline]
fn carry_to_parent(acc6: &mut [[f64; 6]], parent: Option<usize>, i: usize, y: f64, l: &[f64; 6]) {
    if let Some(p) = parent {
        let mut f = acc6[i];
        axpy6(&mut f, y, l);
        for k in 0..6 {
            acc6[p][k] += f[k];
        }
    }
}

/// Every body's u-space Jacobian, as the 6-vectors t_bj of `ws.ujac`: a row x supported on
/// body b's path with x_j = Φ · S_j (a spatial row Φ, as a marker's row is) has the u-space
/// row k = x L⁻¹ D^-½ with k_j = (Φ · t_bj) / √D_j. With the factor in articulated-body form,
/// L[i][j] = l_i · S_j, the solve y L = x runs up the path carrying Φ M, with M ← M (I − S_j
/// l_jᵀ) at each DOF j. Over b's own joint (its last DOF first) that makes
/// M_b = I − Σ_own t_bj l_jᵀ with t_bj = M S_j, the M before DOF j; and t_bk = M_b t_pk for
/// each DOF k on the parent p's path. Applied as that sum, M_b costs a hinge 12 operations
/// per DOF above it instead of 36. Parents come before children in the model's order. No
/// step waits on a chain of dependent operations, where solving each row up its path is one
/// such chain per row.
fn body_u_jacobians(model: &Model, l6: &[[f64; 6]], ws: &mut Workspace) {
    // t ← t − Σ_own t_bj (l_j · t), over b's own DOFs solved so far (from `from`).
    fn minus_own(t: &mut [f64; 6], own: &[[f64; 6]], l6: &[[f64; 6]], d0: usize, from: usize) {
        for (i, ti) in own.iter().enumerate().skip(from) {
            let c = dot6(&l6[d0 + i], t);
            axpy6(t, -c, ti);
        }
    }
    for b in 0..model.nbody {
        let nd = model.joint_kind[b].sizes().1;
        let d0 = model.dof_adr[b];
        let off = ws.ujac_off[b];
        let np = ws.paths[b].len() - nd;
        let (head, own) = ws.ujac.split_at_mut(off + np);
        let own = &mut own[..nd];
        for j in (0..nd).rev() {
            let mut t = ws.s6[d0 + j];
            minus_own(&mut t, own, l6, d0, j + 1);
            own[j] = t;
        }
        if let Some(p) = model.body_parent[b] {
            let poff = ws.ujac_off[p];
            for k in 0..np {
                let mut t = head[poff + k];
                minus_own(&mut t, own, l6, d0, 0);
                head[off + k] = t;
            }
        }
    }
}

/// A joint-task row in u-space, k = x L⁻¹ D^-½ (`row`: stride n = `dinv_sqrt.len()`, all DOFs,
/// zero off the path), for x = the `joint`'s coefficients (first DOF, count, coefficients) on
/// one body's `path` (ascending, a chain from the root). With the factor in articulated-body
/// form, L[i][j] = l_i · S_j, the solve y L = x is one pass up the path carrying a 6-vector:
/// y_j = Ψ · S_j + x_j, Ψ ← Ψ − y_j l_j, from Ψ = 0 at the body. (A marker's rows, whose x is
/// a spatial row on the body, come from the bodies' u-space Jacobians instead:
/// [`body_u_jacobians`].)
fn joint_row_in_u_space(
    path: &[usize],
    s6: &[[f64; 6]],
    l6: &[[f64; 6]],
    dinv_sqrt: &[f64],
    joint: (usize, usize, [f64; 3]),
    row: &mut [f64],
) {
    row.fill(0.0);
    let mut psi = [0.0; 6];
    let (j0, nj, coef) = joint;
    for &j in path.iter().rev() {
        let x = if j >= j0 && j < j0 + nj {
            coef[j - j0]
        } else {
            0.0
        };
        let y = dot6(&psi, &s6[j]) + x;
        axpy6(&mut psi, -y, &l6[j]);
        row[j] = y * dinv_sqrt[j];
    }
}

/// The marker-space control law for one step: Γ = Σ_levels J̃ᵀ F + N_pᵀ A (posture), from
/// the state in `data` (kinematics, velocities, bias forces, the mass matrix's factor in
/// articulated-body form — `dynamics::factor_articulated` — and the markers' J̇q̇ must be
/// current; the mass matrix and the marker Jacobians themselves are not read). `levels[i]`
/// lists the targets of level i; `q_ref` is the posture reference. Writes Γ to `cd.torque`
/// and the resulting q̈ to `cd.qacc`.
///
/// Task order: the root's pose from its markers when they fix it ([`root_first_level`]),
/// exactly; the joint task (hinges at a limit, hinges no marker observes), exactly; then the
/// marker levels, damped; posture last. Once the root task has fixed the root's six u-space
/// coordinates, every row below is zero there, and the rows of different subtrees of the
/// root (the legs, the trunk with arms and head) share no column: the levels below are then
/// solved per subtree (`split_subtrees`) — the same law, with matrices a half to a fifth the
/// size.
///
/// Two rates (`ControlSettings::refresh_m`): the task structure — every level's rows in
/// u-space, their projections and damped inverses, which depend on the configuration only —
/// is formed ([`form_levels`]) at the first step, when a tracked model marker has moved
/// `refresh_m` relative to the root since it was last formed, when the targets or the
/// joints held change ([`formed_structure_holds`]), and when a solve of it fails its check
/// ([`solve_holds`]); every step solves it ([`solve_levels`]) for the current targets,
/// velocities and bias forces, and takes Γ from the current mass matrix, so Γ and q̈ always
/// satisfy A q̈ + b + g = Γ. `cd.formations` counts the steps that formed it.
pub fn marker_space_step(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
    q_ref: &[f64],
) {
    let reuse = formed_structure_holds(model, data, cd, settings, levels);
    if !marker_space_step_reusing(model, data, cd, settings, levels, q_ref, reuse) {
        marker_space_step_reusing(model, data, cd, settings, levels, q_ref, false);
    }
}

/// [`marker_space_step`] with the choice made by the caller: `reuse` only where
/// [`formed_structure_holds`] said so for this state. A step that reuses reads neither the
/// mass matrix nor its factor (Γ = A q̈ + b + g by RNEA), so the caller may leave
/// `dynamics::factor_articulated` out of it. Returns false when the formed structure failed
/// this step after all ([`solve_holds`]): its results are to be discarded, and the caller must
/// form it (with the factor current: `reuse` false).
pub fn marker_space_step_reusing(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
    q_ref: &[f64],
    reuse: bool,
) -> bool {
    if !reuse {
        form_levels(model, data, cd, settings, levels);
        cd.formations += 1;
    }
    solve_levels(model, data, cd, settings, levels, q_ref, !reuse);
    if reuse && !solve_holds(model, data, cd, settings) {
        cd.formed = false;
        cd.rejected += 1;
        return false;
    }
    true
}

/// Every tracked marker gets J q̈ from the formed rows J_f where this state's rows J apply:
/// its acceleration is off by (J − J_f) q̈. Where a level is near singular that is not small
/// (a straight knee at heel strike, a straight elbow: the damped inverse turns with the
/// configuration), and solving the same structure again would feed it back. The formed
/// structure holds while every such error stays below what the first level's stiffness turns
/// into 5 % of `refresh_m` (kp · 0.05 · refresh_m: 2.5 m/s² at the defaults), a lasting
/// position error of that size.
fn solve_holds(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
) -> bool {
    let Some(&(first, _)) = cd.formed_targets.first() else {
        return true;
    };
    let ws = &mut cd.ws;
    for b in 0..model.nbody {
        let (mut now, mut then) = model.body_parent[b].map_or(([0.0; 6], [0.0; 6]), |p| {
            (ws.body_acc[p], ws.body_acc_formed[p])
        });
        let d0 = model.dof_adr[b];
        for j in d0..d0 + model.joint_kind[b].sizes().1 {
            let (w, v) = data.cdof[j];
            axpy6(&mut now, cd.qacc[j], &[w.x, w.y, w.z, v.x, v.y, v.z]);
            axpy6(&mut then, cd.qacc[j], &ws.s6[j]);
        }
        ws.body_acc[b] = now;
        ws.body_acc_formed[b] = then;
    }
    let at = |c: &[f64; 6], p: Vector3<f64>| {
        Vector3::new(c[3], c[4], c[5]) + Vector3::new(c[0], c[1], c[2]).cross(&p)
    };
    let kp = settings.levels[first.min(settings.levels.len() - 1)].kp;
    let tol2 = (kp * REUSE_TOLERANCE * settings.refresh_m).powi(2);
    cd.formed_targets.iter().all(|&(_, m)| {
        let b = model.marker_body[m];
        let now = at(&ws.body_acc[b], data.marker_pos[m] - data.origin);
        let then = at(&ws.body_acc_formed[b], cd.formed_pos[m] - cd.formed_origin);
        // (A NaN fails.)
        (now - then).norm_squared() <= tol2
    })
}

/// The lasting error a reused structure may leave a marker, as a fraction of
/// `ControlSettings::refresh_m` ([`solve_holds`]).
const REUSE_TOLERANCE: f64 = 0.05;

/// Whether this step may solve the task structure formed before (two rates: see
/// [`marker_space_step`]; never with `refresh_m` 0): formed at all, for the same targets
/// level by level, the same joints held at their limits (their rows' right-hand sides are
/// then taken from this step), and no tracked model marker moved `refresh_m` or more since,
/// relative to the root's origin (the law's spatial quantities are taken about it, so a
/// translation of the whole body leaves the structure as it is). Needs the kinematics
/// current.
pub fn formed_structure_holds(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
) -> bool {
    // (A refresh that is not a positive finite distance forms every step.)
    if !settings.refresh_m.is_finite() || settings.refresh_m <= 0.0 || !cd.formed {
        return false;
    }
    let now = levels
        .iter()
        .enumerate()
        .flat_map(|(li, l)| l.iter().map(move |t| (li, t.marker)));
    if !now.eq(cd.formed_targets.iter().copied()) {
        return false;
    }
    // Relative to the root's origin: the structure does not change when the whole body
    // moves along (a walk), only when it bends or turns. (A NaN distance reads as moved.)
    let r2 = settings.refresh_m * settings.refresh_m;
    let shift = data.origin - cd.formed_origin;
    let moved = cd.formed_targets.iter().any(|&(_, m)| {
        let d2 = (data.marker_pos[m] - cd.formed_pos[m] - shift).norm_squared();
        d2.is_nan() || d2 >= r2
    });
    if moved {
        return false;
    }
    let ws = &mut cd.ws;
    joint_limit_rows_into(model, data, settings, &mut ws.limits_now);
    let same = ws.limits_now.len() == ws.limit_rows
        && ws
            .limits_now
            .iter()
            .zip(&ws.limits)
            .all(|(a, b)| a.dof == b.dof && a.coord == b.coord);
    if same {
        for r in 0..ws.limit_rows {
            ws.limits[r].acc = ws.limits_now[r].acc;
        }
    }
    same
}

/// The configuration-dependent half of [`marker_space_step`]: every level's rows K in
/// u-space (kept, with how each row's right-hand side is made from the targets), the rows
/// projected by the levels above, X = K P, and their damped inverses W, in `cd.ws.levels`
/// in the order they are solved. Reads no velocity, bias force or target.
fn form_levels(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
) {
    let n = model.nv;
    let ControlData {
        ws,
        rank: ranks,
        root_targets,
        rest_targets,
        ..
    } = cd;
    ranks.clear();
    ws.levels.clear();
    ws.sources.clear();
    ws.src_groups.clear();
    ws.x_used = 0;
    ws.w_used = 0;
    ws.k_used = 0;
    ws.map_used = 0;
    ws.srhs_used = 0;
    ws.order_used = 0;
    ws.l6.copy_from_slice(&data.factor_l);
    for i in 0..n {
        ws.d_sqrt[i] = data.factor_d[i].sqrt();
        ws.dinv_sqrt[i] = 1.0 / ws.d_sqrt[i];
        let (w, v) = data.cdof[i];
        ws.s6[i] = [w.x, w.y, w.z, v.x, v.y, v.z];
    }
    let l6 = &data.factor_l;
    body_u_jacobians(model, l6, ws);
    let count_rank = cd.count_ranks;
    let exact = LevelOptions {
        last: false,
        level: None,
        count_rank,
    };

    // The root's task, and the first marker level's reference for the cutoff and for
    // rounding noise (from its rows before any projection: the diagonal of J A⁻¹ Jᵀ).
    let root_level = root_first_level(model, data, settings, levels);
    let reference_level = reference_level(model, levels, root_level);
    root_targets.clear();
    rest_targets.clear();
    let mut split = false;
    let mut reference = 0.0f64;
    if let Some(li) = root_level {
        split_root_targets(model, &levels[li], root_targets, rest_targets);
        let m = level_rows(model, data, ws, &root_targets[..], TargetSet::Root(li));
        let (r, noise_ref) = group_norms(ws, n);
        ws.noise_ref = noise_ref;
        if reference_level == root_level {
            reference = r;
        }
        // Six rows on the root's six columns: the subtrees below decouple exactly.
        split = cd.split_subtrees && !ws.subtrees.is_empty() && m == ROOT_DOFS;
        let block = Block {
            n,
            col0: 0,
            subtree: if split { ROOT } else { 0 },
        };
        let noise = 1e-12 * ws.noise_ref;
        let rank = prioritised_level(ws, block, m, noise, None, exact, false);
        if count_rank {
            ranks.push(rank);
        }
    }

    // Hinges at a limit, and hinges no tracked marker observes (e.g. the toes without toe
    // markers), which would otherwise drift: held at the reference pose, exactly.
    joint_limit_rows_into(model, data, settings, &mut ws.limits);
    ws.limit_rows = ws.limits.len();
    ws.observed.fill(false);
    ws.body_seen.fill(false);
    for t in levels.iter().flatten() {
        let b = model.marker_body[t.marker];
        if ws.body_seen[b] {
            continue; // every DOF on its path is observed already
        }
        // The marker's Jacobian column of DOF d, v_d + ω_d × r (as `marker_jacobians` has
        // it; the law does not need the Jacobians themselves).
        let r = data.marker_pos[t.marker] - data.origin;
        let mut all = true;
        for &d in &ws.paths[b] {
            if !ws.observed[d] {
                let (w, v) = data.cdof[d];
                if v + w.cross(&r) != Vector3::zeros() {
                    ws.observed[d] = true;
                } else {
                    all = false;
                }
            }
        }
        ws.body_seen[b] = all;
    }
    for b in 0..model.nbody {
        let d = model.dof_adr[b];
        match model.joint_kind[b] {
            JointKind::Hinge => {
                if !ws.observed[d] && !ws.limits.iter().any(|l| l.dof == d) {
                    // Its right-hand side, toward the reference pose, is the solve's.
                    ws.limits.push(JointRow::hinge(d, 0.0));
                }
            }
            // A ball joint no marker observes (the trunk, head and arms of a lower-body
            // marker set) is held the same way, one row per axis — unless a limit row
            // holds one of its coordinates.
            JointKind::Ball => {
                if !ws.observed[d..d + 3].iter().any(|&o| o)
                    && !ws.limits[..ws.limit_rows].iter().any(|l| l.dof == d)
                {
                    for k in 0..3 {
                        ws.limits.push(JointRow::hinge(d + k, 0.0));
                    }
                }
            }
            JointKind::Free => {}
        }
    }
    cd.limits_active = ws.limits.len();
    if !ws.limits.is_empty() {
        let m = ws.limits.len();
        ws.groups.clear();
        ws.group_body.clear();
        for r in 0..m {
            let JointRow { dof: d, coef, .. } = ws.limits[r];
            let body = model.dof_body[d];
            // The joint's DOFs from d (a hinge's one, a ball joint's three).
            let nj = model.dof_adr[body] + model.joint_kind[body].sizes().1 - d;
            joint_row_in_u_space(
                &ws.paths[body],
                &ws.s6,
                l6,
                &ws.dinv_sqrt,
                (d, nj.min(3), coef),
                &mut ws.rows[r * n..(r + 1) * n],
            );
            ws.groups.push((r, r + 1, 1));
            ws.group_body.push(model.dof_body[d]);
        }
        new_source(ws, TargetSet::Limits, m);
        let noise = 1e-12 * group_norms(ws, n).1;
        // Rows on distinct joints, or a ball joint's rows of E⁻¹, are independent: solved
        // exactly.
        let rank = solve_level(ws, split, m, noise, None, exact);
        if count_rank {
            ranks.push(rank);
        }
    }

    // Per subtree, its last marker level: only the posture task follows it there, so that
    // level's W is kept as G and H's factor (applied to one vector) instead of formed.
    if split {
        ws.subtree_last.fill(usize::MAX);
        for (li, targets) in levels.iter().enumerate() {
            for t in targets {
                let st = ws.subtree_of_body[model.marker_body[t.marker]];
                if st != ROOT {
                    ws.subtree_last[st] = li;
                }
            }
        }
    }
    let last_level = levels.iter().rposition(|t| !t.is_empty());
    for (li, targets) in levels.iter().enumerate() {
        let (targets, set): (&[MarkerTarget], _) = if Some(li) == root_level {
            (&rest_targets[..], TargetSet::Rest(li))
        } else {
            (targets, TargetSet::Level(li))
        };
        if targets.is_empty() {
            continue;
        }
        let m = level_rows(model, data, ws, targets, set);
        if Some(li) == reference_level {
            let (r, noise_ref) = group_norms(ws, n);
            reference = reference.max(r);
            ws.noise_ref = ws.noise_ref.max(noise_ref);
        }
        let noise = 1e-10 * ws.noise_ref;
        let cutoff = Some(reference * settings.singular_threshold);
        let options = LevelOptions {
            last: Some(li) == last_level,
            level: Some(li),
            count_rank,
        };
        let rank = solve_level(ws, split, m, noise, cutoff, options);
        if count_rank {
            ranks.push(rank);
        }
    }
    cd.formed_targets.clear();
    cd.formed_targets.extend(
        levels
            .iter()
            .enumerate()
            .flat_map(|(li, l)| l.iter().map(move |t| (li, t.marker))),
    );
    cd.formed_pos.copy_from_slice(&data.marker_pos);
    cd.formed_origin = data.origin;
    cd.formed = true;
}

/// The state-dependent half of [`marker_space_step`], on the structure in `cd.ws`: the free
/// fall, each level's right-hand side from this step's targets and state (rhs − K u with the
/// levels above solved), u += Xᵀ W rhs level by level, the posture task in what is left,
/// q̈ = L⁻¹ D^-½ u, and Γ. With the structure formed this step, Γ = Lᵀ D^½ u + b + g; with
/// an earlier one (`formed_now` false: q̈ comes from its factor), Γ = A q̈ + b + g with the
/// current factor.
fn solve_levels(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
    q_ref: &[f64],
    formed_now: bool,
) {
    let n = model.nv;
    let ControlData {
        ws,
        root_targets,
        rest_targets,
        ref_vel,
        ref_acc,
        ..
    } = cd;
    // Free fall: u₀ = D^-½ L⁻ᵀ (0 − b − g). Lᵀ z = f leaf first: z_j = f_j − S_j · F_j, F_j
    // the sum of z_i l_i over j's descendants.
    ws.acc6.fill([0.0; 6]);
    for i in (0..n).rev() {
        let z = -data.bias[i] - dot6(&ws.s6[i], &ws.acc6[i]);
        ws.u[i] = z * ws.dinv_sqrt[i];
        carry_to_parent(&mut ws.acc6, model.dof_parent[i], i, z, &ws.l6[i]);
    }
    configuration_difference(model, &data.qpos, q_ref, &mut ws.dq_ref);

    // Every task's right-hand sides, from this step's targets and state.
    if !formed_now {
        // The same split of the root level as when formed (its targets are the same).
        if let Some(&Source {
            set: TargetSet::Root(li),
            ..
        }) = ws.sources.first()
        {
            split_root_targets(model, &levels[li], root_targets, rest_targets);
        }
    }
    for si in 0..ws.sources.len() {
        let s = ws.sources[si];
        let out = s.srhs_off;
        match s.set {
            TargetSet::Limits => {
                let g = settings.limit_gains;
                for r in 0..s.m {
                    let l = ws.limits[r];
                    ws.srhs[out + r] = if r < ws.limit_rows {
                        l.acc
                    } else {
                        let d = l.dof;
                        ref_acc[d] - g.kp * ws.dq_ref[d] - g.kv * (data.qvel[d] - ref_vel[d])
                    };
                }
            }
            TargetSet::Root(li) | TargetSet::Rest(li) | TargetSet::Level(li) => {
                let targets: &[MarkerTarget] = match s.set {
                    TargetSet::Root(_) => root_targets,
                    TargetSet::Rest(_) => rest_targets,
                    _ => &levels[li],
                };
                let gains = settings.levels[li.min(settings.levels.len() - 1)];
                level_rhs(model, data, ws, targets, gains, s);
            }
        }
    }

    // Posture and damping: Δu = Pᵀ D^½ L (−kp (q ⊖ q_ref) − kv q̇), with Pᵀ = F_L ⋯ F_1
    // (each factor symmetric) applied level by level below, F_1 first.
    let p = settings.posture;
    let l6 = &ws.l6;
    // (L v)_i = v_i + l_i · Σ_{ancestors j} S_j v_j, root first.
    for i in 0..n {
        let vi = -p.kp * ws.dq_ref[i] - p.kv * (data.qvel[i] - ref_vel[i]);
        let mut a = model.dof_parent[i].map_or([0.0; 6], |pj| ws.acc6[pj]);
        let s = vi + dot6(&l6[i], &a);
        axpy6(&mut a, vi, &ws.s6[i]);
        ws.acc6[i] = a;
        ws.v[i] = s * ws.d_sqrt[i];
    }
    // The levels in order: rhs − K u, then u += Xᵀ W rhs; and the posture's v ← v − Xᵀ W X v
    // (the two are independent: one pass over each level's X and W serves both). Factors of
    // different subtrees act on disjoint columns and commute. A factored level keeps G and
    // H's factor: W = H⁻¹ G.
    for li in 0..ws.levels.len() {
        let l = ws.levels[li];
        let Block { n: w, col0, .. } = l.block;
        let m = l.m;
        let src = ws.sources[l.src].srhs_off;
        let x = &ws.xrows[l.x_off..];
        for r in 0..m {
            let mut b = ws.srhs[src + ws.row_src[l.map_off + r]];
            if l.split_rows {
                b -= dot(&ws.kroot[l.map_off + r], &ws.u[..ROOT_DOFS]);
            }
            let k = &ws.krows[l.k_off + r * w..l.k_off + (r + 1) * w];
            ws.rhs[r] = b - dot(k, &ws.u[col0..col0 + w]);
            if !l.columns {
                ws.y[r] = dot(&x[r * w..(r + 1) * w], &ws.v[col0..col0 + w]);
            }
        }
        let wm = &ws.wmat[l.w_off..];
        if l.columns {
            // u += M H⁻¹ (Xᵀ rhs), v −= M H⁻¹ (M v) (see `columns_level`): H⁻¹ first, then
            // M, which takes out what H⁻¹ made of the rounding in the directions the levels
            // above hold (M's near-zero eigenvalues, over c²) — in the other order it would
            // reach the levels above.
            let t = &mut ws.z[..w];
            t.fill(0.0);
            for r in 0..m {
                let a = ws.rhs[r];
                let xr = &x[r * w..(r + 1) * w];
                for j in 0..w {
                    t[j] += a * xr[j];
                }
            }
            let v = &ws.v[col0..col0 + w];
            for i in 0..w {
                ws.zv[i] = dot(&wm[i * w..(i + 1) * w], v);
            }
            cholesky_solve_pair(&wm[w * w..2 * w * w], w, &mut ws.z, &mut ws.zv);
            let (u, v) = (&mut ws.u[col0..col0 + w], &mut ws.v[col0..col0 + w]);
            for i in 0..w {
                let mi = &wm[i * w..(i + 1) * w];
                u[i] += dot(mi, &ws.z[..w]);
                v[i] -= dot(mi, &ws.zv[..w]);
            }
            continue;
        }
        for i in 0..m {
            let wi = &wm[i * m..(i + 1) * m];
            ws.z[i] = dot(wi, &ws.rhs[..m]);
            ws.zv[i] = dot(wi, &ws.y[..m]);
        }
        if l.factored {
            cholesky_solve_pair(&wm[m * m..2 * m * m], m, &mut ws.z, &mut ws.zv);
        }
        for i in 0..m {
            let (a, c) = (ws.z[i], -ws.zv[i]);
            let xi = &x[i * w..(i + 1) * w];
            let (u, v) = (&mut ws.u[col0..col0 + w], &mut ws.v[col0..col0 + w]);
            for j in 0..w {
                u[j] += a * xi[j];
                v[j] += c * xi[j];
            }
        }
    }
    for k in 0..n {
        ws.u[k] += ws.v[k];
    }
    // q̈ = L⁻¹ D^-½ u, root first: x_i = y_i − l_i · Σ_{ancestors j} S_j x_j.
    for i in 0..n {
        let mut a = model.dof_parent[i].map_or([0.0; 6], |pj| ws.acc6[pj]);
        let x = ws.u[i] * ws.dinv_sqrt[i] - dot6(&l6[i], &a);
        axpy6(&mut a, x, &ws.s6[i]);
        ws.acc6[i] = a;
        cd.qacc[i] = x;
    }
    if formed_now {
        // Γ = Lᵀ D^½ u + b + g, leaf first: (Lᵀ t)_j = t_j + S_j · Σ_{descendants i} t_i l_i.
        ws.acc6.fill([0.0; 6]);
        for i in (0..n).rev() {
            let t = ws.u[i] * ws.d_sqrt[i];
            cd.torque[i] = t + dot6(&ws.s6[i], &ws.acc6[i]) + data.bias[i];
            carry_to_parent(&mut ws.acc6, model.dof_parent[i], i, t, &l6[i]);
        }
    } else {
        // Γ = A q̈ + b + g with this step's mass matrix (by RNEA: its factor is not needed).
        crate::dynamics::mass_times(model, data, &cd.qacc, &mut ws.spatial, &mut cd.torque);
        for i in 0..n {
            cd.torque[i] += data.bias[i];
        }
    }
}

/// Register a task's right-hand sides (`m` rows, made from `set` by the solve) as the
/// source of the levels formed next.
fn new_source(ws: &mut Workspace, set: TargetSet, m: usize) {
    let group0 = ws.src_groups.len();
    ws.sources.push(Source {
        set,
        srhs_off: ws.srhs_used,
        m,
        groups: (group0, group0),
    });
    ws.srhs_used += m;
}

/// From the level's rows in `ws` (before projection, stride n): the cutoff's reference — the
/// largest mean over one body's markers of the diagonal of J A⁻¹ Jᵀ (the trace of its rows / 3
/// per marker; invariant to the lab axes and to the row compression, unlike one entry) — and
/// the largest squared row norm (the reference for rounding noise).
fn group_norms(ws: &Workspace, n: usize) -> (f64, f64) {
    let (mut reference, mut largest) = (0.0f64, 0.0f64);
    for &(start, end, markers) in &ws.groups {
        let mut t = 0.0;
        for r in start..end {
            let row = &ws.rows[r * n..(r + 1) * n];
            let norm2 = dot(row, row);
            t += norm2;
            largest = largest.max(norm2);
        }
        reference = reference.max(t / (3 * markers.max(1)) as f64);
    }
    (reference, largest)
}

/// Form the level in `ws.rows` (all DOFs; the latest source's rows): per subtree of the
/// root when `split`, else on all columns at once.
fn solve_level(
    ws: &mut Workspace,
    split: bool,
    m: usize,
    noise: f64,
    cutoff: Option<f64>,
    options: LevelOptions,
) -> usize {
    if split {
        return solve_by_subtree(ws, noise, cutoff, options);
    }
    let whole = Block {
        n: ws.u.len(),
        col0: 0,
        subtree: 0,
    };
    prioritised_level(ws, whole, m, noise, cutoff, options, false)
}

/// Form the level in `ws.rows` (all DOFs, stride nv, groups in `ws.groups`) one subtree of
/// the root at a time, below the root's exact task: the rows' root columns are left out of
/// the subtree's rows (that task's projector zeroes them) and kept apart, for the solve to
/// take their part of rhs − K u with the root's coordinates of u final; each subtree's rows
/// go on its own chain of factors. The groups' bodies are in `ws.group_body`. Returns the
/// summed rank.
fn solve_by_subtree(
    ws: &mut Workspace,
    noise: f64,
    cutoff: Option<f64>,
    options: LevelOptions,
) -> usize {
    let n = ws.u.len();
    // The level's rows move to `frows` (a swap of equal buffers, not a copy); `rows` takes
    // each subtree's in turn.
    std::mem::swap(&mut ws.frows, &mut ws.rows);
    ws.fgroups.clear();
    for gi in 0..ws.groups.len() {
        let (start, end, markers) = ws.groups[gi];
        let sub = ws.subtree_of_body[ws.group_body[gi]];
        ws.fgroups.push((start, end, markers, sub));
    }
    let mut rank = 0;
    for st in 0..ws.subtrees.len() {
        let (c0, c1) = ws.subtrees[st];
        let w = c1 - c0;
        let mut mc = 0;
        ws.groups.clear();
        for gi in 0..ws.fgroups.len() {
            let (start, end, markers, sub) = ws.fgroups[gi];
            if sub != st {
                continue;
            }
            let first = mc;
            for r in start..end {
                let full = &ws.frows[r * n..(r + 1) * n];
                ws.rows[mc * w..(mc + 1) * w].copy_from_slice(&full[c0..c1]);
                ws.row_map[mc] = r;
                ws.root_map[mc].copy_from_slice(&full[..ROOT_DOFS]);
                mc += 1;
            }
            ws.groups.push((first, mc, markers));
        }
        if mc == 0 {
            continue;
        }
        let block = Block {
            n: w,
            col0: c0,
            subtree: st,
        };
        let options = LevelOptions {
            last: options.level.is_some() && options.level == Some(ws.subtree_last[st]),
            ..options
        };
        rank += prioritised_level(ws, block, mc, noise, cutoff, options, true);
    }
    rank
}

/// One level's rows in u-space, markers of one body compressed to at most six rows (see
/// below), each row k = j L⁻¹ D^-½ (from [`body_u_jacobians`]); registers the level as a
/// source, with each group's compression, for [`level_rhs`]. Returns the row count.
///
/// The rows of markers on one rigid body span at most its six spatial velocity components:
/// J_b = G S_b with G (3k × 6) the markers' lever arms and S_b the body's motion subspace
/// columns along its path. With G = Q R (Q with orthonormal columns), the task (R S_b, Qᵀ rhs_b)
/// has the same least-squares solution and null space as the 3k-row one, in at most six rows.
/// About the markers' centroid c the lever arms decouple: GᵀG = diag(k I, I_c) with
/// I_c = Σ (|p̃|² I − p̃ p̃ᵀ) (p̃ = p − c), so R is √k I for the translation at c and the
/// Cholesky factor of the 3 × 3 I_c for the rotation, and Qᵀ rhs = R⁻ᵀ Gᵀ rhs with
/// Gᵀ rhs = (Σ rhs_i, Σ p̃_i × rhs_i) — in closed form, from sums over the markers. A pivot
/// of I_c below 1e-10 of its trace is a rotation the markers do not observe (one marker:
/// all three; two: the one about their line) and its row is left out.
fn level_rows(
    model: &Model,
    data: &Data,
    ws: &mut Workspace,
    targets: &[MarkerTarget],
    set: TargetSet,
) -> usize {
    let n = model.nv;
    let order0 = ws.order_used;
    if order0 + targets.len() > ws.src_order.len() {
        // Only when a marker is a target twice (the capacity is one per model marker).
        ws.src_order.resize(order0 + targets.len(), 0);
        ws.src_d.resize(order0 + targets.len(), Vector3::zeros());
    }
    let order = &mut ws.src_order[order0..order0 + targets.len()];
    for (k, o) in order.iter_mut().enumerate() {
        *o = k;
    }
    order.sort_unstable_by_key(|&t| (model.marker_body[targets[t].marker], t));
    ws.order_used += targets.len();
    let group0 = ws.src_groups.len();
    let mut m = 0;
    let mut start = order0;
    ws.groups.clear();
    ws.group_body.clear();
    while start < ws.order_used {
        let body = model.marker_body[targets[ws.src_order[start]].marker];
        let mut end = start + 1;
        while end < ws.order_used && model.marker_body[targets[ws.src_order[end]].marker] == body {
            end += 1;
        }
        let first_row = m;
        let k = end - start;
        let rel = |t: usize| data.marker_pos[targets[t].marker] - data.origin;
        let c = ws.src_order[start..end]
            .iter()
            .fold(Vector3::zeros(), |a, &t| a + rel(t))
            / k as f64;
        let mut ic = nalgebra::Matrix3::zeros();
        for o in start..end {
            let d = rel(ws.src_order[o]) - c;
            ws.src_d[o] = d;
            ic += nalgebra::Matrix3::identity() * d.norm_squared() - d * d.transpose();
        }
        // Translation at the centroid: rows √k e_a (Φ: moment c × √k e_a, force √k e_a).
        let sk = (k as f64).sqrt();
        let mut phi = [[0.0f64; 6]; 6];
        for a in 0..3 {
            let e = Vector3::ith(a, sk);
            let cm = c.cross(&e);
            phi[a] = [cm.x, cm.y, cm.z, e.x, e.y, e.z];
        }
        let mut count = 3;
        // Rotation: I_c = Rᵀ R (upper R, unobserved pivots dropped), rows R_i (moment only).
        let tol = 1e-10 * ic.trace();
        let mut r = [[0.0f64; 3]; 3];
        let mut kept = [false; 3];
        for i in 0..3 {
            let mut piv = ic[(i, i)];
            for p in 0..i {
                piv -= r[p][i] * r[p][i];
            }
            // (A NaN pivot is dropped too.)
            if piv.is_nan() || piv <= tol {
                continue;
            }
            let rii = piv.sqrt();
            r[i][i] = rii;
            for j in i + 1..3 {
                let mut x = ic[(i, j)];
                for p in 0..i {
                    x -= r[p][i] * r[p][j];
                }
                r[i][j] = x / rii;
            }
            kept[i] = true;
            phi[count] = [r[i][0], r[i][1], r[i][2], 0.0, 0.0, 0.0];
            count += 1;
        }
        let rows = &mut ws.rows[m * n..(m + count) * n];
        rows.fill(0.0);
        let off = ws.ujac_off[body];
        for (k, &j) in ws.paths[body].iter().enumerate() {
            let t = &ws.ujac[off + k];
            let dj = ws.dinv_sqrt[j];
            for (r, ph) in phi[..count].iter().enumerate() {
                rows[r * n + j] = dot6(ph, t) * dj;
            }
        }
        ws.src_groups.push(RowGroup {
            first_row,
            targets: (start, end),
            sk,
            r,
            kept,
        });
        m += count;
        ws.groups.push((first_row, m, k));
        ws.group_body.push(body);
        start = end;
    }
    new_source(ws, set, m);
    let s = ws.sources.last_mut().expect("just pushed");
    s.groups = (group0, ws.src_groups.len());
    m
}

/// A marker source's right-hand sides from this step's targets and state: per target
/// F* − J̇q̇ (F* = ẍ_d + kv (ẋ_d − ẋ) + kp (x_d − x)), compressed per body as its rows were
/// ([`level_rows`]): Σ rhs_i / √k for the translation, R⁻ᵀ Σ p̃_i × rhs_i for the rotation.
fn level_rhs(
    model: &Model,
    data: &Data,
    ws: &mut Workspace,
    targets: &[MarkerTarget],
    g: Gains,
    s: Source,
) {
    for (t, tg) in targets.iter().enumerate() {
        let mk = tg.marker;
        // ẋ = J q̇: the marker's velocity from its body's spatial velocity.
        let (w, v) = data.cvel[model.marker_body[mk]];
        let xdot = v + w.cross(&(data.marker_pos[mk] - data.origin));
        for a in 0..3 {
            let f_star = tg.x[2][a]
                + g.kv * (tg.x[1][a] - xdot[a])
                + g.kp * (tg.x[0][a] - data.marker_pos[mk][a]);
            ws.target_rhs[3 * t + a] = f_star - data.marker_bias[mk][a];
        }
    }
    let out = s.srhs_off;
    for gi in s.groups.0..s.groups.1 {
        let grp = ws.src_groups[gi];
        let mut sum_rhs = Vector3::zeros();
        let mut moment = Vector3::zeros();
        for o in grp.targets.0..grp.targets.1 {
            let t = ws.src_order[o];
            let r = Vector3::new(
                ws.target_rhs[3 * t],
                ws.target_rhs[3 * t + 1],
                ws.target_rhs[3 * t + 2],
            );
            sum_rhs += r;
            moment += ws.src_d[o].cross(&r);
        }
        let row = out + grp.first_row;
        for a in 0..3 {
            ws.srhs[row + a] = sum_rhs[a] / grp.sk;
        }
        let mut count = 3;
        let mut z = [0.0f64; 3];
        for i in 0..3 {
            if !grp.kept[i] {
                continue;
            }
            let mut zi = moment[i];
            for p in 0..i {
                zi -= grp.r[p][i] * z[p];
            }
            z[i] = zi / grp.r[i][i];
            ws.srhs[row + count] = z[i];
            count += 1;
        }
    }
}

/// Form one level in u-space and extend the projector chain.
///
/// The level's `m` rows in `ws.rows` cover `n` columns from `col0` (all DOFs, or one subtree
/// of the root: stride n); `subtree` selects the formed levels whose factors apply (those of
/// the same subtree). The rows K are kept (the solve takes rhs − K u) with their map to the
/// latest source's right-hand sides (`split_rows`: `ws.row_map` and the root columns in
/// `ws.root_map`; else row r is the source's r), then multiplied by the projector P of the
/// levels above, X = K P, one level at a time as matrix products: X ← X − ((X X_jᵀ) W_j) X_j.
/// With the level's Gram matrix G = X Xᵀ (the image of J̃ A⁻¹ J̃ᵀ) and the cutoff c, the
/// damped inverse Λ = G (G² + c² I)⁻¹ = W — the eigenvalue map λ/(λ² + c²) without an
/// eigen-decomposition, through one Cholesky factor of H = G² + c² I — gives the solve's
/// u += Xᵀ W rhs and the level's factor I − Xᵀ W X: the image of the damped N = I − J̄ J̃,
/// which leaves a near-singular direction to the levels below instead of blocking it.
/// `cutoff` `None` solves exactly (W = G⁻¹, a hard projection). A level whose trace is at
/// most `noise` lies in the range of the levels above and is skipped. Returns the number of
/// eigenvalues of G above c (Sylvester's inertia of G − c I), when counted.
fn prioritised_level(
    ws: &mut Workspace,
    block: Block,
    m: usize,
    noise: f64,
    cutoff: Option<f64>,
    options: LevelOptions,
    split_rows: bool,
) -> usize {
    let Block {
        n,
        col0: _,
        subtree,
    } = block;
    let (k_off, map_off) = (ws.k_used, ws.map_used);
    if k_off + m * n > ws.krows.len() || map_off + m > ws.row_src.len() {
        return 0; // cannot happen with the capacity reserved in `ControlData::new`
    }
    ws.krows[k_off..k_off + m * n].copy_from_slice(&ws.rows[..m * n]);
    for r in 0..m {
        ws.row_src[map_off + r] = if split_rows { ws.row_map[r] } else { r };
        if split_rows {
            ws.kroot[map_off + r] = ws.root_map[r];
        }
    }
    // X ← X P: the factors of the levels above, in order.
    for li in 0..ws.levels.len() {
        let l = ws.levels[li];
        if l.block.subtree != subtree {
            continue;
        }
        let mj = l.m;
        let xj = Mat {
            data: &ws.xrows[l.x_off..],
            stride: n,
        };
        let xtj = Mat {
            data: &ws.xt[l.x_off..],
            stride: mj,
        };
        let wj = Mat {
            data: &ws.wmat[l.w_off..],
            stride: mj,
        };
        let x = Mat {
            data: &ws.rows,
            stride: n,
        };
        gemm(m, n, mj, 1.0, x, xtj, &mut ws.ymat, mj, false);
        let y = Mat {
            data: &ws.ymat,
            stride: mj,
        };
        gemm(m, mj, mj, 1.0, y, wj, &mut ws.zmat, mj, false);
        let z = Mat {
            data: &ws.zmat,
            stride: mj,
        };
        gemm(m, mj, n, -1.0, z, xj, &mut ws.rows, n, true);
    }
    let (off, w_off) = (ws.x_used, ws.w_used);
    // A factored level keeps G and H's Cholesky factor (2 m²), the others W (m²).
    if off + m * n > ws.xrows.len() || w_off + 2 * m * m > ws.wmat.len() {
        return 0; // cannot happen with the capacity reserved in `ControlData::new`
    }
    transpose(m, n, &ws.rows, n, &mut ws.xt[off..], m);
    // G = X Xᵀ.
    let x = Mat {
        data: &ws.rows,
        stride: n,
    };
    let xt = Mat {
        data: &ws.xt[off..],
        stride: m,
    };
    let c = cutoff.unwrap_or(0.0);
    // A last level with more rows than columns (pelvis first, then every other marker:
    // 48 rows on the trunk's 24 columns) is solved in its columns: with M = Xᵀ X, which has
    // G's nonzero eigenvalues, Xᵀ g(G) = g(M) Xᵀ for any function g, so the solve's
    // Xᵀ W rhs is M H⁻¹ (Xᵀ rhs) and the posture's Xᵀ W X v is M H⁻¹ M v with
    // H = M² + c² I: n × n work instead of m × m.
    let columns = options.last && c != 0.0 && m > n;
    if columns {
        return columns_level(ws, block, m, noise, c, options.count_rank, split_rows);
    }
    gemm_symmetric(m, n, x, xt, &mut ws.gram, m);
    let trace: f64 = (0..m).map(|i| ws.gram[i * m + i]).sum();
    if trace <= noise {
        return 0; // entirely in the range of the levels above: rounding noise only
    }
    let gram = &ws.gram[..m * m];
    let h = &mut ws.hmat[..m * m];
    let w = &mut ws.wmat[w_off..w_off + m * m];
    let mut rank = 0;
    let factored = options.last && c != 0.0;
    let diag = (0..m).map(|i| gram[i * m + i]).fold(0.0, f64::max);
    if c == 0.0 {
        // Exact (independent unit rows of the joint task, the root's pose): W = G⁻¹.
        h.copy_from_slice(gram);
        for i in 0..m {
            h[i * m + i] += 1e-14 * diag;
        }
        cholesky_in_place(h, m);
        w.fill(0.0);
        for i in 0..m {
            w[i * m + i] = 1.0;
        }
        cholesky_solve_many(h, m, w, m, m);
        if options.count_rank {
            rank = count_above(gram, m, 1e-9 * diag, &mut ws.ldl);
        }
    } else {
        // H = G² + c² I, W = H⁻¹ G (= G H⁻¹: G and H commute). G² carries rounding of
        // ~1e-16 of its scale, so c² is kept above 1e-12 of it (c ≥ 1e-6 × the largest
        // diagonal): a smaller cutoff would only damp rounding noise, and H must stay
        // positive definite.
        let c = c.max(1e-6 * diag);
        damped_square_factor(gram, m, c, h);
        w.copy_from_slice(gram);
        if !factored {
            // Levels below need W itself, applied to all their rows.
            cholesky_solve_many(h, m, w, m, m);
        }
        if options.count_rank {
            rank = count_above(gram, m, c, &mut ws.ldl);
        }
    }
    if factored {
        let hf = &mut ws.wmat[w_off + m * m..w_off + 2 * m * m];
        hf.copy_from_slice(&ws.hmat[..m * m]);
        mirror_upper(hf, m);
    }
    let w_len = if factored { 2 * m * m } else { m * m };
    keep_level(ws, block, m, w_len, (factored, false), split_rows);
    rank
}

/// H = G² + c² I for the symmetric k × k `gram` G, factored in place in `h` (Cholesky): the
/// damped inverse's G (G² + c² I)⁻¹ without an eigen-decomposition.
fn damped_square_factor(gram: &[f64], k: usize, c: f64, h: &mut [f64]) {
    let g = Mat {
        data: gram,
        stride: k,
    };
    gemm_symmetric(k, k, g, g, h, k);
    for i in 0..k {
        h[i * k + i] += c * c;
    }
    cholesky_in_place(h, k);
}

/// Keep the level just solved from `ws.rows` (m × block.n, projected): its X in `xrows`, its
/// `LevelFactor` (`factored`, `columns`; its rows K and row map were kept before the
/// projection, at the current `k_used` and `map_used`), and the buffers' use, `w_len` of
/// `wmat` from `w_used`.
fn keep_level(
    ws: &mut Workspace,
    block: Block,
    m: usize,
    w_len: usize,
    (factored, columns): (bool, bool),
    split_rows: bool,
) {
    let (n, off) = (block.n, ws.x_used);
    ws.xrows[off..off + m * n].copy_from_slice(&ws.rows[..m * n]);
    ws.levels.push(LevelFactor {
        x_off: off,
        m,
        w_off: ws.w_used,
        factored,
        columns,
        block,
        k_off: ws.k_used,
        map_off: ws.map_used,
        src: ws.sources.len() - 1,
        split_rows,
    });
    ws.x_used += m * n;
    ws.w_used += w_len;
    ws.k_used += m * n;
    ws.map_used += m;
}

/// [`prioritised_level`] for a last level with more rows than columns: the rows X
/// (m × n, projected, in `ws.rows`, Xᵀ at `ws.x_used` in `ws.xt`) are kept, and with
/// M = Xᵀ X, H = M² + c² I (c at least 1e-6 of the largest diagonal of G = X Xᵀ, as there)
/// its factor; the level is skipped when trace M = trace G is at most `noise`. The rank
/// counted is M's eigenvalues above c, which are G's.
fn columns_level(
    ws: &mut Workspace,
    block: Block,
    m: usize,
    noise: f64,
    c: f64,
    count_rank: bool,
    split_rows: bool,
) -> usize {
    let n = block.n;
    let (off, w_off) = (ws.x_used, ws.w_used);
    let x = Mat {
        data: &ws.rows,
        stride: n,
    };
    let xt = Mat {
        data: &ws.xt[off..],
        stride: m,
    };
    // M = Xᵀ X: the transpose (n × m) times its transpose.
    gemm_symmetric(n, m, xt, x, &mut ws.gram, n);
    let trace: f64 = (0..n).map(|i| ws.gram[i * n + i]).sum();
    if trace <= noise {
        return 0;
    }
    let diag = (0..m)
        .map(|r| {
            let row = &ws.rows[r * n..(r + 1) * n];
            dot(row, row)
        })
        .fold(0.0, f64::max);
    let c = c.max(1e-6 * diag);
    let gram = &ws.gram[..n * n];
    damped_square_factor(gram, n, c, &mut ws.hmat[..n * n]);
    ws.wmat[w_off..w_off + n * n].copy_from_slice(gram);
    let hf = &mut ws.wmat[w_off + n * n..w_off + 2 * n * n];
    hf.copy_from_slice(&ws.hmat[..n * n]);
    mirror_upper(hf, n);
    let rank = if count_rank {
        count_above(&ws.gram[..n * n], n, c, &mut ws.ldl)
    } else {
        0
    };
    keep_level(ws, block, m, 2 * n * n, (true, true), split_rows);
    rank
}

/// The columns a level acts on: `n` of them from `col0`, in `subtree` (0 when all DOFs are
/// solved together; a subtree of the root, or `ROOT` for the root's own task, when split).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Block {
    n: usize,
    col0: usize,
    subtree: usize,
}

/// How to solve one level: whether it is the last marker level (only the posture task
/// follows, so W is left as G and H's factor), which marker level it is (`None` for the
/// root's and the joint task; split by subtree, a level is last in a subtree when it is
/// that subtree's `subtree_last`), and whether to count its rank.
#[derive(Debug, Clone, Copy)]
struct LevelOptions {
    last: bool,
    level: Option<usize>,
    count_rank: bool,
}

/// One solved level: its projected rows X (m × block.n from `x_off` in `xrows`, and Xᵀ at
/// the same offset in `xt`) and W (m × m at `w_off`); its projector factor is I − Xᵀ W X on
/// the block's columns. When `factored` (the last level, or the last in its subtree), `w_off`
/// holds G and, m² further, the Cholesky factor of H: W = H⁻¹ G.
#[derive(Debug, Clone, Copy)]
struct LevelFactor {
    x_off: usize,
    m: usize,
    w_off: usize,
    factored: bool,
    /// Solved in its columns ([`columns_level`]): `w_off` holds M = Xᵀ X (n × n, n =
    /// block.n) and, n² further, the Cholesky factor of H = M² + c² I.
    columns: bool,
    block: Block,
    /// Its rows K (m × block.n in `krows`), and from `map_off` in `row_src` (and, with
    /// `split_rows`, in `kroot`: the rows' root columns) where each row's right-hand side
    /// comes from in source `src`.
    k_off: usize,
    map_off: usize,
    src: usize,
    split_rows: bool,
}

/// The root level's targets split into those on the root body (`root`, the six rows that
/// come first) and the others (`rest`), in the level's order; both lists are cleared first.
/// Their capacity is the marker count, so nothing is allocated.
fn split_root_targets(
    model: &Model,
    level: &[MarkerTarget],
    root: &mut Vec<MarkerTarget>,
    rest: &mut Vec<MarkerTarget>,
) {
    root.clear();
    rest.clear();
    for t in level {
        if model.marker_body[t.marker] == 0 {
            root.push(*t);
        } else {
            rest.push(*t);
        }
    }
}

/// Where a task's right-hand sides come from: the root level's targets on the root
/// (`Root`) and the others (`Rest`), a marker level's (`Level`), or the joint task.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TargetSet {
    Root(usize),
    Rest(usize),
    Level(usize),
    Limits,
}

/// One task's right-hand sides: `m` of them from `srhs_off` in `srhs`; a marker task's
/// groups (one per body) in `src_groups`.
#[derive(Debug, Clone, Copy)]
struct Source {
    set: TargetSet,
    srhs_off: usize,
    m: usize,
    groups: (usize, usize),
}

/// How one body's marker rows compress the markers' right-hand sides ([`level_rows`]): the
/// group's first row in its source, its targets' range in `src_order` (their offsets from
/// the centroid in `src_d`), √k, and I_c's factor R with the pivots kept.
#[derive(Debug, Clone, Copy)]
struct RowGroup {
    first_row: usize,
    targets: (usize, usize),
    sk: f64,
    r: [[f64; 3]; 3],
    kept: [bool; 3],
}

/// One row of the joint task: Σ_k `coef[k]` q̈[`dof` + k] = `acc`, over the joint's DOFs (one
/// for a hinge, three for a ball joint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct JointRow {
    pub dof: usize,
    /// Which of the joint's coordinates (0 for a hinge).
    pub coord: usize,
    pub coef: [f64; 3],
    pub acc: f64,
}

impl JointRow {
    fn hinge(dof: usize, acc: f64) -> JointRow {
        JointRow {
            dof,
            coord: 0,
            coef: [1.0, 0.0, 0.0],
            acc,
        }
    }
}

/// The deceleration that stops a coordinate `dist` (> 0) inside its margin's edge, moving
/// toward it at `speed` (> 0), exactly at the edge — v²/(2d), constant — once that is more
/// than the limit task's damping gives at this speed (kv·|v|): from `speed`/(2 kv) before
/// the edge, a distance that grows with the speed (22 rad/s, a wrist at ball release:
/// 16° at kv = 40 /s). Without it the task began at the edge, and the spring–damper let
/// a fast joint overshoot its range by far more than the margin (the test
/// `joint_limits_hold_a_fast_joint_within_its_range`). At most the deceleration that stops
/// it in a twentieth of the margin; with kv = 0 the zone is that of critical damping.
fn braking(dist: f64, speed: f64, g: Gains, margin: f64) -> Option<f64> {
    let kv = if g.kv > 0.0 { g.kv } else { 2.0 * g.kp.sqrt() };
    if !(dist > 0.0 && speed > 0.0) || 2.0 * kv * dist >= speed {
        return None;
    }
    // The floor on the distance: a twentieth of the margin either way (a backstop's margin
    // is negative), so the deceleration stays bounded.
    Some(speed * speed / (2.0 * dist.max(margin.abs().max(0.02) / 20.0)))
}

/// Joint coordinates beyond `limit_margin` inside their range and moving further out, with
/// the desired acceleration back to the margin: hinge angles, and each ball joint's reported
/// angles (`ball_angles`), whose rate is a row of E⁻¹ applied to the joint's angular velocity
/// ω = E θ̇ (E's columns: each coordinate's axis in the child frame; the small term Ė⁻¹ω is
/// left out of the desired acceleration). A ball joint near gimbal lock (|det E| < 0.2) is
/// skipped.
pub(crate) fn joint_limit_rows(
    model: &Model,
    data: &Data,
    settings: &ControlSettings,
) -> Vec<JointRow> {
    let mut rows = Vec::new();
    joint_limit_rows_into(model, data, settings, &mut rows);
    rows
}

/// [`joint_limit_rows`] into a reused vector.
fn joint_limit_rows_into(
    model: &Model,
    data: &Data,
    settings: &ControlSettings,
    rows: &mut Vec<JointRow>,
) {
    rows.clear();
    let g = settings.limit_gains;
    let Some(margin) = settings.limit_margin else {
        return;
    };
    let back = |q: f64, v: f64, [lo, hi]: [f64; 2], brake: bool| {
        let (lo_m, hi_m) = (lo + margin, hi - margin);
        // Past the edge and moving out: the spring–damper back to it. Inside, a hinge is
        // braked where that is due; a ball joint's coordinates are not (their rates grow
        // without bound near gimbal lock; braking them too, fp_type3 diverged at frame 315).
        if q < lo_m && v < 0.0 {
            Some(g.kp * (lo_m - q) - g.kv * v)
        } else if q > hi_m && v > 0.0 {
            Some(g.kp * (hi_m - q) - g.kv * v)
        } else if !brake {
            None
        } else if v < 0.0 {
            braking(q - lo_m, -v, g, margin)
        } else if v > 0.0 {
            braking(hi_m - q, v, g, margin).map(|a| -a)
        } else {
            None
        }
    };
    for b in 0..model.nbody {
        let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
        match (model.joint_kind[b], model.joint_range[b]) {
            (JointKind::Hinge, Some(range)) => {
                if let Some(acc) = back(data.qpos[a], data.qvel[d], range, true) {
                    rows.push(JointRow::hinge(d, acc));
                }
            }
            (JointKind::Ball, _) => {
                let coords = &model.ball_coordinates[b];
                if coords.len() != 3 {
                    continue;
                }
                let q = [
                    data.qpos[a],
                    data.qpos[a + 1],
                    data.qpos[a + 2],
                    data.qpos[a + 3],
                ];
                let theta = crate::model::ball_angles(coords, q);
                // Judged in the representation nearer the ranges, each angle at its turn
                // nearest its range (an arm raised past 90° is not 89° past its flexion
                // range); the second representation's middle angle turns the other way.
                let (judged, _, second) = crate::model::ball_angles_in_ranges(coords, theta);
                // Ball joints are not braked: no row unless an angle is past its margin's
                // edge (the rates below only say whether it is moving out).
                let past = (0..3).any(|i| {
                    let [lo, hi] = coords[i].range;
                    judged[i] < lo + margin || judged[i] > hi - margin
                });
                if !past {
                    continue;
                }
                let axis = |i: usize| Vector3::from(coords[i].axis);
                let rot = |i: usize| {
                    nalgebra::Rotation3::from_axis_angle(
                        &nalgebra::Unit::new_normalize(axis(i)),
                        theta[i],
                    )
                };
                let (r2, r3) = (rot(1), rot(2));
                let e = nalgebra::Matrix3::from_columns(&[
                    r3.inverse() * (r2.inverse() * axis(0)),
                    r3.inverse() * axis(1),
                    axis(2),
                ]);
                if e.determinant().abs() < 0.2 {
                    continue;
                }
                let Some(e_inv) = e.try_inverse() else {
                    continue;
                };
                let w = Vector3::new(data.qvel[d], data.qvel[d + 1], data.qvel[d + 2]);
                for i in 0..3 {
                    let sign = if second && i == 1 { -1.0 } else { 1.0 };
                    let r = e_inv.row(i) * sign;
                    let rate = r.dot(&w.transpose());
                    if let Some(acc) = back(judged[i], rate, coords[i].range, false) {
                        rows.push(JointRow {
                            dof: d,
                            coord: i,
                            coef: [r[0], r[1], r[2]],
                            acc,
                        });
                    }
                }
            }
            _ => {}
        }
    }
}
