//! The project's full-body model (`METHOD.md` §4) and the seed paper's variant, generated for
//! a body mass, a height and a sex (segment lengths scaled from de Leva's reference subjects;
//! scaling to a static trial replaces them with measured lengths).
//!
//! Body frames follow ISB (Wu 2002, 2005) in the neutral pose: X anterior, Y superior, Z to
//! the subject's right; every body frame is parallel to the pelvis frame when all joints are
//! at zero, which is standing upright with the arms hanging and the palms facing forward.
//! Hinge axes, positive directions:
//! - knee: −Z (flexion); ankle: +Z (dorsiflexion); MTP: +Z (toe extension);
//! - subtalar: the Inman axis, anterior-superior-medial, 42° above the foot's long axis and
//!   23° medial (inversion positive);
//! - elbow: +Z (flexion); forearm: +Y right, −Y left (pronation); wrist: +Z (flexion), then
//!   +X right, −X left (ulnar deviation);
//! - shoulder girdle: clavicle −X right, +X left (elevation), scapula +Y right, −Y left
//!   (protraction).
//!
//! Ball joints (lumbar, neck, hips, shoulders) report three angles by OpenSim's intrinsic
//! Z–X–Y decomposition (flexion, then ad/abduction, then axial rotation; the X and Y axes
//! mirrored on the left so that a positive angle means the same movement on both sides),
//! named after the Rajagopal (2016) model's coordinates. Ranges of motion are the
//! AAOS normal values (Greene & Heckman, *The Clinical Measurement of Joint Motion*, 1994),
//! widened by 10° where sport motion exceeds them.

use super::deleva::{table, Segment, Sex};
use super::{BallCoordinate, BodyDesc, JointDesc, MarkerDesc, ModelDescription};

/// Which skeleton.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// With the shoulder girdle (2 hinges per side) and a head on a neck ball joint.
    Default,
    /// The seed paper's: no shoulder girdle, no neck (32 joint DOFs plus the free pelvis).
    Paper,
}

/// What the generic model is built for.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Subject {
    /// Body mass (kg).
    pub mass_kg: f64,
    /// Height (m).
    pub height_m: f64,
    /// Anthropometric table.
    pub sex: Sex,
}

impl Default for Subject {
    fn default() -> Self {
        Subject {
            mass_kg: 75.0,
            height_m: 1.75,
            sex: Sex::Male,
        }
    }
}

const D: f64 = std::f64::consts::PI / 180.0;

/// Radius of a 14 mm marker: the lateral joint markers sit half a joint width plus this from
/// the joint centre, as Plug-in Gait assumes (and scaling inverts).
pub const MARKER_RADIUS: f64 = 0.007;

/// Inertia `[Ixx, Iyy, Izz, 0, 0, 0]` of a segment of `mass` and `length` (long axis Y).
fn inertia(s: &Segment, mass: f64, length: f64) -> [f64; 6] {
    let [rs, rt, rl] = s.radii;
    let i = |r: f64| mass * (r * length).powi(2);
    [i(rs), i(rl), i(rt), 0.0, 0.0, 0.0]
}

struct Builder {
    bodies: Vec<BodyDesc>,
    markers: Vec<MarkerDesc>,
}

impl Builder {
    #[allow(clippy::too_many_arguments)]
    fn body(
        &mut self,
        name: &str,
        parent: &str,
        joint: JointDesc,
        pos: [f64; 3],
        mass: f64,
        com: [f64; 3],
        inertia: [f64; 6],
    ) {
        self.bodies.push(BodyDesc {
            name: name.into(),
            parent: Some(parent.into()),
            joint,
            pos,
            quat: None,
            mass,
            com,
            inertia,
        });
    }
    fn marker(&mut self, name: &str, body: &str, pos: [f64; 3]) {
        self.markers.push(MarkerDesc {
            name: name.into(),
            body: body.into(),
            pos,
        });
    }
}

fn hinge(name: &str, axis: [f64; 3], lo: f64, hi: f64) -> JointDesc {
    JointDesc::Hinge {
        name: name.into(),
        axis,
        range: [lo * D, hi * D],
        reference: 0.0,
    }
}

/// A ball joint reporting flexion (about Z), then ad/abduction (about X, mirrored on the left)
/// and axial rotation (about Y, mirrored on the left): OpenSim's Z–X–Y order. Ranges in degrees.
fn ball(name: &str, side: f64, coords: [(&str, f64, f64); 3]) -> JointDesc {
    let axes = [[0.0, 0.0, 1.0], [side, 0.0, 0.0], [0.0, side, 0.0]];
    let [a, b, c] = coords;
    ball_with_axes(
        name,
        [
            (a.0, axes[0], a.1, a.2),
            (b.0, axes[1], b.1, b.2),
            (c.0, axes[2], c.1, c.2),
        ],
    )
}

/// A ball joint reported as three rotations (name, child-frame axis, range in degrees),
/// applied in this order.
fn ball_with_axes(name: &str, coords: [(&str, [f64; 3], f64, f64); 3]) -> JointDesc {
    JointDesc::Ball {
        name: name.into(),
        coordinates: coords
            .iter()
            .map(|&(n, axis, lo, hi)| BallCoordinate {
                name: n.into(),
                axis,
                range: [lo * D, hi * D],
            })
            .collect(),
    }
}

/// Segment dimensions (m): what scaling measures. Both sides share one value (the mean).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Dimensions {
    /// Hip to knee joint centre.
    pub thigh: f64,
    /// Knee to ankle joint centre.
    pub shank: f64,
    /// Heel to toe tip.
    pub foot: f64,
    /// Shoulder to elbow joint centre.
    pub upper_arm: f64,
    /// Elbow to wrist joint centre.
    pub forearm: f64,
    /// Wrist joint centre to the 2nd/3rd metacarpal heads.
    pub hand: f64,
    /// Head (vertex to mid-gonion).
    pub head: f64,
    /// Lumbar joint above the mid hip joint centres.
    pub lumbar_height: f64,
    /// Lumbar joint to the sternoclavicular joints.
    pub trunk: f64,
    /// Half the distance between the hip joint centres.
    pub hip_half_width: f64,
    /// The hip joint centres' midpoint relative to the pelvis origin, anterior and superior
    /// (m): zero for the regression's centres (the origin is their midpoint), where
    /// functional centres ([`crate::model::scale::functional_hip_centres`]) lie elsewhere.
    pub hip_offset: [f64; 2],
    /// The lumbar joint relative to where the model puts it ([`lumbar_position`]), anterior
    /// and superior (m): zero but where the trial's motion places it
    /// ([`crate::model::scale::functional_lumbar_centre`]).
    pub lumbar_offset: [f64; 2],
    /// Whether the trunk bends at a thoracic joint too (the default variant only): an
    /// abdomen (de Leva's middle trunk) on the lumbar joint and the thorax (his upper trunk)
    /// on a thoracic joint (two hinges) [`THORACIC_JOINT_HEIGHT`] of the middle trunk above it, where
    /// the trial's trunk markers reject one rigid trunk
    /// ([`crate::model::scale::thoracic_joint_fit`]); otherwise one rigid torso.
    pub thoracic_joint: bool,
    /// Per side (left, right), whether the toe marker (TOE) rides on the toes (beyond the
    /// MTP joint) rather than on the foot: where the trial's heel and toe markers move
    /// against each other as a toe marker does when the toes bend
    /// ([`crate::model::scale::TOE_BEND_MM`]); generically at the toes' tip, the foot's
    /// length from the heel marker.
    pub toe_on_toes: [bool; 2],
    /// Sternoclavicular to glenohumeral joint centre, laterally.
    pub shoulder_half_width: f64,
    /// Overall size relative to de Leva's reference subject (for marker offsets).
    pub scale: f64,
}

/// The lumbar joint in the pelvis frame (anterior, superior; m): 3 cm (scaled) behind and
/// [`Dimensions::lumbar_height`] above the pelvis origin, plus [`Dimensions::lumbar_offset`].
pub fn lumbar_position(dims: &Dimensions) -> [f64; 2] {
    [
        -0.03 * dims.scale + dims.lumbar_offset[0],
        dims.lumbar_height + dims.lumbar_offset[1],
    ]
}

/// The thoracic joint's height above the lumbar joint, as a fraction of the middle trunk
/// (de Leva's omphalion to xiphion, the lumbar joint at its lower end): about the
/// thoracolumbar junction (T12/L1), some 15 cm above the lumbar joint.
pub const THORACIC_JOINT_HEIGHT: f64 = 0.7;

/// The thoracic joint above the lumbar joint (m), for the trunk `dims` gives.
pub fn thoracic_joint_height(sex: Sex, dims: &Dimensions) -> f64 {
    let t = table(sex);
    let (upt, mpt) = (t.upper_trunk.length, t.middle_trunk.length);
    THORACIC_JOINT_HEIGHT * dims.trunk * mpt / (upt + mpt)
}

impl Dimensions {
    /// de Leva's mean segment lengths scaled to `height_m`.
    pub fn from_height(sex: Sex, height_m: f64) -> Dimensions {
        let t = table(sex);
        let s = height_m / t.stature;
        Dimensions {
            thigh: t.thigh.length * s,
            shank: t.shank.length * s,
            foot: t.foot.length * s,
            upper_arm: t.upper_arm.length * s,
            forearm: t.forearm.length * s,
            hand: t.hand.length * s,
            head: t.head.length * s,
            lumbar_height: 0.8 * t.lower_trunk.length * s,
            trunk: (t.upper_trunk.length + t.middle_trunk.length) * s,
            hip_half_width: 0.085 * s,
            hip_offset: [0.0, 0.0],
            lumbar_offset: [0.0, 0.0],
            thoracic_joint: false,
            toe_on_toes: [false, false],
            shoulder_half_width: 0.17 * s,
            scale: s,
        }
    }
}

/// Build the description of the generic model for `subject`, segment lengths scaled from
/// de Leva's reference subject by height.
pub fn generic(variant: Variant, subject: &Subject) -> ModelDescription {
    build(
        variant,
        subject,
        &Dimensions::from_height(subject.sex, subject.height_m),
    )
}

/// Build the model description for `subject` with the given segment dimensions: masses from
/// de Leva's fractions of body mass, inertias from his radii of gyration times these lengths.
pub fn build(variant: Variant, subject: &Subject, dims: &Dimensions) -> ModelDescription {
    let t = table(subject.sex);
    let s = dims.scale;
    let bm = subject.mass_kg;
    let l = |seg: &Segment| seg.length * s;
    let mut b = Builder {
        bodies: Vec::new(),
        markers: Vec::new(),
    };

    // Pelvis: origin midway between the hip joint centres; lower trunk mass.
    let lpt = dims.lumbar_height / 0.8;
    let pelvis_mass = t.lower_trunk.mass * bm;
    b.bodies.push(BodyDesc {
        name: "pelvis".into(),
        parent: None,
        joint: JointDesc::Free {
            name: "pelvis".into(),
        },
        pos: [0.0, 0.0, (dims.thigh + dims.shank + 0.06 * s).max(0.1)],
        // Y (superior) up in a Z-up world: +90° about X.
        quat: Some([
            std::f64::consts::FRAC_1_SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
            0.0,
            0.0,
        ]),
        mass: pelvis_mass,
        com: [0.0, (1.0 - t.lower_trunk.com) * lpt, 0.0],
        inertia: inertia(&t.lower_trunk, pelvis_mass, lpt),
    });
    // Pelvis markers placed so that Harrington's hip regression (which scaling uses) gives
    // back this model's hip joint centres: PW = (hip half width − 7.3 mm) / 0.33 between the
    // ASIS, 0.30·PW + 10.9 mm above and 0.24·PD + 9.9 mm in front of the hip centres.
    let pw = (dims.hip_half_width * 1000.0 - 7.3) / 0.33;
    let pd = 160.0 * s;
    let (ax, ay, az) = (
        (0.24 * pd + 9.9) / 1000.0,
        (0.30 * pw + 10.9) / 1000.0,
        pw / 2000.0,
    );
    b.marker("LASI", "pelvis", [ax, ay, -az]);
    b.marker("RASI", "pelvis", [ax, ay, az]);
    b.marker("LPSI", "pelvis", [ax - pd / 1000.0, ay, -0.045 * s]);
    b.marker("RPSI", "pelvis", [ax - pd / 1000.0, ay, 0.045 * s]);
    b.marker("SACR", "pelvis", [ax - pd / 1000.0 - 0.01 * s, ay, 0.0]);

    // Torso: upper and middle trunk (and the shoulder girdle's mass in the paper variant).
    let k_trunk = dims.trunk / (l(&t.upper_trunk) + l(&t.middle_trunk));
    let (upt, mpt) = (l(&t.upper_trunk) * k_trunk, l(&t.middle_trunk) * k_trunk);
    let with_girdle = variant == Variant::Default;
    let girdle_mass = 0.005 * bm; // per side: clavicle 0.15 %, scapula 0.35 % of body mass
    let (mu, mm) = (t.upper_trunk.mass * bm, t.middle_trunk.mass * bm);
    let head_mass = t.head.mass * bm;
    let with_head = variant == Variant::Default;
    let cu = mpt + (1.0 - t.upper_trunk.com) * upt;
    let cm = (1.0 - t.middle_trunk.com) * mpt;
    let iu = inertia(&t.upper_trunk, mu, upt);
    let im = inertia(&t.middle_trunk, mm, mpt);
    let thoracic = dims.thoracic_joint && variant == Variant::Default;
    // Torso-frame points are given from the lumbar joint; with a thoracic joint the torso
    // (the thorax) hangs from that joint, `oy` higher.
    let oy = if thoracic {
        thoracic_joint_height(subject.sex, dims)
    } else {
        0.0
    };
    let on_torso = |p: [f64; 3]| [p[0], p[1] - oy, p[2]];
    let girdle = if with_girdle { 2.0 * girdle_mass } else { 0.0 };
    let parallel = |m: f64, dy: f64| m * dy * dy;
    let (mut torso_mass, mut torso_com_y, mut ti) = if thoracic {
        (mu - girdle, cu - oy, [iu[0], iu[1], iu[2], 0.0, 0.0, 0.0])
    } else {
        let com = (mu * cu + mm * cm) / (mu + mm);
        (
            mu + mm - girdle,
            com,
            [
                iu[0] + im[0] + parallel(mu, cu - com) + parallel(mm, cm - com),
                iu[1] + im[1],
                iu[2] + im[2] + parallel(mu, cu - com) + parallel(mm, cm - com),
                0.0,
                0.0,
                0.0,
            ],
        )
    };
    let neck = on_torso([-0.02 * s, upt + mpt + 0.03 * s, 0.0]);
    let head_len = dims.head;
    let head_com_y = 0.05 * s + (1.0 - t.head.com) * head_len;
    if !with_head {
        // The head rides on the torso: add its mass at its centre of mass.
        let hy = neck[1] + head_com_y;
        let total = torso_mass + head_mass;
        let new_y = (torso_mass * torso_com_y + head_mass * hy) / total;
        let ih = inertia(&t.head, head_mass, head_len);
        ti[0] +=
            ih[0] + parallel(torso_mass, torso_com_y - new_y) + parallel(head_mass, hy - new_y);
        ti[1] += ih[1];
        ti[2] +=
            ih[2] + parallel(torso_mass, torso_com_y - new_y) + parallel(head_mass, hy - new_y);
        torso_mass = total;
        torso_com_y = new_y;
    }
    let lumbar = ball(
        "lumbar",
        1.0,
        [
            ("lumbar_extension", -90.0, 30.0),
            ("lumbar_bending", -30.0, 30.0),
            ("lumbar_rotation", -45.0, 45.0),
        ],
    );
    let lumbar_at = {
        let [a, b] = lumbar_position(dims);
        [a, b, 0.0]
    };
    if thoracic {
        b.body(
            "abdomen",
            "pelvis",
            lumbar,
            lumbar_at,
            mm,
            [0.0, cm, 0.0],
            im,
        );
        // The thorax on two hinges, extension then bending: with the lumbar joint's three
        // rotations, the five DOFs of a thorax whose joint may move on a sphere about the
        // lumbar joint. Axial rotation stays at the lumbar joint alone: the trunk's markers
        // cannot tell the abdomen's twist from the thorax's (a third hinge would leave a
        // direction no marker holds). A light intermediate body (5 % of the thorax; all of
        // it there would not bend sideways with the thorax).
        let light = 0.05;
        let share = |i: [f64; 6], k: f64| [i[0] * k, i[1] * k, i[2] * k, 0.0, 0.0, 0.0];
        b.body(
            "thoracic_spine",
            "abdomen",
            hinge("thoracic_extension", [0.0, 0.0, 1.0], -45.0, 25.0),
            [0.0, oy, 0.0],
            light * torso_mass,
            [0.0, torso_com_y, 0.0],
            share(ti, light),
        );
        b.body(
            "torso",
            "thoracic_spine",
            hinge("thoracic_bending", [1.0, 0.0, 0.0], -30.0, 30.0),
            [0.0; 3],
            (1.0 - light) * torso_mass,
            [0.0, torso_com_y, 0.0],
            share(ti, 1.0 - light),
        );
    } else {
        b.body(
            "torso",
            "pelvis",
            lumbar,
            lumbar_at,
            torso_mass,
            [0.0, torso_com_y, 0.0],
            ti,
        );
    }
    let top = upt + mpt;
    b.marker("C7", "torso", on_torso([-0.09 * s, top + 0.04 * s, 0.0]));
    b.marker("T10", "torso", on_torso([-0.12 * s, mpt + 0.02 * s, 0.0]));
    b.marker("CLAV", "torso", on_torso([0.07 * s, top - 0.01 * s, 0.0]));
    b.marker("STRN", "torso", on_torso([0.12 * s, mpt, 0.0]));
    // RBAK sits on the right scapula (Plug-in Gait: "in the middle of the right scapula"),
    // so it moves with the shoulder girdle where the model has one. Its scapula-frame
    // position is the same point in the neutral pose (the girdle's joints at `sc` below).
    if with_girdle {
        let sc = [0.03 * s, top - 0.02 * s, 0.025 * s];
        b.marker(
            "RBAK",
            "scapula_r",
            [-0.12 * s - sc[0], top - 0.08 * s - sc[1], 0.08 * s - sc[2]],
        );
    } else {
        b.marker(
            "RBAK",
            "torso",
            on_torso([-0.12 * s, top - 0.08 * s, 0.08 * s]),
        );
    }
    let head_parent = if with_head {
        b.body(
            "head",
            "torso",
            ball(
                "neck",
                1.0,
                [
                    ("neck_flexion", -60.0, 70.0),
                    ("neck_bending", -45.0, 45.0),
                    ("neck_rotation", -80.0, 80.0),
                ],
            ),
            neck,
            head_mass,
            [0.02 * s, head_com_y, 0.0],
            inertia(&t.head, head_mass, head_len),
        );
        ("head", [0.0; 3])
    } else {
        ("torso", neck)
    };
    let hp = head_parent.1;
    for (name, x, y, z) in [
        ("LFHD", 0.09, 0.17, -0.06),
        ("RFHD", 0.09, 0.17, 0.06),
        ("LBHD", -0.08, 0.15, -0.06),
        ("RBHD", -0.08, 0.15, 0.06),
    ] {
        b.marker(
            name,
            head_parent.0,
            [hp[0] + x * s, hp[1] + y * s, hp[2] + z * s],
        );
    }

    for (side, z) in [("l", -1.0), ("r", 1.0)] {
        let up = |n: &str| format!("{}{n}", side.to_uppercase());
        let name = |n: &str| format!("{n}_{side}");
        // Shoulder girdle or not: where the humerus hangs from.
        let sc = on_torso([0.03 * s, top - 0.02 * s, z * 0.025 * s]);
        let gh_from_sc = [-0.035 * s, -0.01 * s, z * dims.shoulder_half_width];
        let arm_parent = if with_girdle {
            let cm = 0.0015 * bm;
            let small = |m: f64, r: f64| [m * r * r, m * r * r, m * r * r, 0.0, 0.0, 0.0];
            b.body(
                &name("clavicle"),
                "torso",
                hinge(&name("shoulder_elev"), [-z, 0.0, 0.0], -15.0, 45.0),
                sc,
                cm,
                [0.0, 0.0, z * 0.07 * s],
                small(cm, 0.05 * s),
            );
            let sm = 0.0035 * bm;
            b.body(
                &name("scapula"),
                &name("clavicle"),
                hinge(&name("shoulder_prot"), [0.0, z, 0.0], -30.0, 35.0),
                [0.0; 3],
                sm,
                [-0.05 * s, -0.03 * s, z * 0.12 * s],
                small(sm, 0.06 * s),
            );
            b.marker(
                &up("SHO"),
                &name("scapula"),
                [
                    gh_from_sc[0],
                    gh_from_sc[1] + 0.04 * s + MARKER_RADIUS,
                    gh_from_sc[2],
                ],
            );
            (name("scapula"), gh_from_sc)
        } else {
            let gh = [
                sc[0] + gh_from_sc[0],
                sc[1] + gh_from_sc[1],
                sc[2] + gh_from_sc[2],
            ];
            b.marker(
                &up("SHO"),
                "torso",
                [gh[0], gh[1] + 0.04 * s + MARKER_RADIUS, gh[2]],
            );
            ("torso".to_string(), gh)
        };
        let (ua, fa, hd) = (dims.upper_arm, dims.forearm, dims.hand);
        let m_ua = t.upper_arm.mass * bm;
        b.body(
            &name("humerus"),
            &arm_parent.0,
            ball(
                &name("shoulder"),
                z,
                [
                    (&name("arm_flex"), -90.0, 180.0),
                    (&name("arm_add"), -180.0, 45.0),
                    (&name("arm_rot"), -180.0, 120.0),
                ],
            ),
            arm_parent.1,
            m_ua,
            [0.0, -t.upper_arm.com * ua, 0.0],
            inertia(&t.upper_arm, m_ua, ua),
        );
        b.marker(
            &up("UPA"),
            &name("humerus"),
            [-0.02 * s, -0.55 * ua, z * 0.045 * s],
        );
        b.marker(
            &up("ELB"),
            &name("humerus"),
            [0.0, -ua, z * (0.035 * s + MARKER_RADIUS)],
        );
        let m_fa = t.forearm.mass * bm;
        b.body(
            &name("ulna"),
            &name("humerus"),
            hinge(&name("elbow_flex"), [0.0, 0.0, 1.0], 0.0, 150.0),
            [0.0, -ua, 0.0],
            0.5 * m_fa,
            [0.0, -t.forearm.com * fa, 0.0],
            inertia(&t.forearm, 0.5 * m_fa, fa),
        );
        b.body(
            &name("radius"),
            &name("ulna"),
            hinge(&name("pro_sup"), [0.0, z, 0.0], -90.0, 90.0),
            [0.0; 3],
            0.5 * m_fa,
            [0.0, -t.forearm.com * fa, 0.0],
            inertia(&t.forearm, 0.5 * m_fa, fa),
        );
        b.marker(&up("FRM"), &name("radius"), [-0.025 * s, -0.55 * fa, 0.0]);
        b.marker(&up("WRA"), &name("radius"), [0.0, -fa, z * 0.03 * s]);
        b.marker(&up("WRB"), &name("radius"), [0.0, -fa, -z * 0.03 * s]);
        let m_h = t.hand.mass * bm;
        // The hand's mass is shared by the two bodies of the wrist's two hinges (both at the
        // hand's centre of mass): a near-massless intermediate body would make A(q) badly
        // conditioned.
        b.body(
            &name("wrist"),
            &name("radius"),
            hinge(&name("wrist_flex"), [0.0, 0.0, 1.0], -80.0, 80.0),
            [0.0, -fa, 0.0],
            0.5 * m_h,
            [0.0, -t.hand.com * hd, 0.0],
            inertia(&t.hand, 0.5 * m_h, hd),
        );
        b.body(
            &name("hand"),
            &name("wrist"),
            hinge(&name("wrist_dev"), [z, 0.0, 0.0], -25.0, 40.0),
            [0.0; 3],
            0.5 * m_h,
            [0.0, -t.hand.com * hd, 0.0],
            inertia(&t.hand, 0.5 * m_h, hd),
        );

        b.marker(&up("FIN"), &name("hand"), [0.0, -0.9 * hd, z * 0.01 * s]);

        let (th, sh, ft) = (dims.thigh, dims.shank, dims.foot);
        let m_th = t.thigh.mass * bm;
        b.body(
            &name("femur"),
            "pelvis",
            ball(
                &name("hip"),
                z,
                [
                    (&name("hip_flexion"), -30.0, 130.0),
                    (&name("hip_adduction"), -45.0, 40.0),
                    (&name("hip_rotation"), -45.0, 45.0),
                ],
            ),
            [
                dims.hip_offset[0],
                dims.hip_offset[1],
                z * dims.hip_half_width,
            ],
            m_th,
            [0.0, -t.thigh.com * th, 0.0],
            inertia(&t.thigh, m_th, th),
        );
        b.marker(&up("THI"), &name("femur"), [0.0, -0.55 * th, z * 0.08 * s]);
        b.marker(
            &up("KNE"),
            &name("femur"),
            [0.0, -th, z * (0.05 * s + MARKER_RADIUS)],
        );
        let m_sh = t.shank.mass * bm;
        b.body(
            &name("tibia"),
            &name("femur"),
            if variant == Variant::Default {
                // Three rotations, as Plug-in Gait reports them: real knees also turn and
                // bend sideways a little (and the skin over them more), and a hinge forces
                // that onto the thigh's markers (docs/decisions.md).
                ball_with_axes(
                    &name("knee"),
                    [
                        (&name("knee_angle"), [0.0, 0.0, -1.0], -10.0, 150.0),
                        (&name("knee_adduction"), [z, 0.0, 0.0], -20.0, 20.0),
                        (&name("knee_rotation"), [0.0, z, 0.0], -30.0, 30.0),
                    ],
                )
            } else {
                hinge(&name("knee_angle"), [0.0, 0.0, -1.0], -10.0, 150.0)
            },
            [0.0, -th, 0.0],
            m_sh,
            [0.0, -t.shank.com * sh, 0.0],
            inertia(&t.shank, m_sh, sh),
        );
        b.marker(&up("TIB"), &name("tibia"), [0.0, -0.6 * sh, z * 0.06 * s]);
        b.marker(
            &up("ANK"),
            &name("tibia"),
            [0.0, -sh, z * (0.035 * s + MARKER_RADIUS)],
        );
        let m_ft = t.foot.mass * bm;
        let foot_i = inertia(&t.foot, m_ft, ft);
        // The foot's long axis is X: swap the long-axis and antero-posterior moments.
        let foot_inertia = |m: f64| {
            let k = m / m_ft;
            [foot_i[1] * k, foot_i[0] * k, foot_i[2] * k, 0.0, 0.0, 0.0]
        };
        b.body(
            &name("talus"),
            &name("tibia"),
            hinge(&name("ankle_angle"), [0.0, 0.0, 1.0], -50.0, 30.0),
            [0.0, -sh, 0.0],
            0.1 * m_ft,
            [0.0, -0.02 * s, 0.0],
            foot_inertia(0.1 * m_ft),
        );
        let (c42, s42, c23, s23) = (
            (42.0 * D).cos(),
            (42.0 * D).sin(),
            (23.0 * D).cos(),
            (23.0 * D).sin(),
        );
        b.body(
            &name("calcaneus"),
            &name("talus"),
            hinge(
                &name("subtalar_angle"),
                // Mirrored as an axis of rotation (X and Y flip on the left, as in OpenSim's
                // gait models), so that inversion is positive on both sides.
                [z * c42 * c23, z * s42, -c42 * s23],
                -25.0,
                35.0,
            ),
            [-0.01 * s, -0.04 * s, 0.0],
            0.8 * m_ft,
            [(t.foot.com - 0.25) * ft, -0.01 * s, 0.0],
            foot_inertia(0.8 * m_ft),
        );
        b.marker(&up("HEE"), &name("calcaneus"), [-0.06 * s, -0.005 * s, 0.0]);
        let toe = [0.6 * ft, -0.015 * s, 0.0];
        let mtp = [0.7 * ft - 0.06 * s, -0.02 * s, 0.0];
        // In the markers' usual order either way; on the toes at their tip, the foot's
        // length from the heel marker.
        if dims.toe_on_toes[usize::from(side == "r")] {
            b.marker(
                &up("TOE"),
                &name("toes"),
                [ft - 0.06 * s - mtp[0], toe[1] - mtp[1], 0.0],
            );
        } else {
            b.marker(&up("TOE"), &name("calcaneus"), toe);
        }
        b.body(
            &name("toes"),
            &name("calcaneus"),
            hinge(&name("mtp_angle"), [0.0, 0.0, 1.0], -40.0, 80.0),
            mtp,
            0.1 * m_ft,
            [0.04 * s, 0.0, 0.0],
            foot_inertia(0.1 * m_ft),
        );
    }
    ModelDescription {
        name: match variant {
            Variant::Default => "markerspace-default".into(),
            Variant::Paper => "markerspace-paper".into(),
        },
        bodies: b.bodies,
        markers: b.markers,
    }
}

/// The range of the ankle's third rotation ([`with_ankle_rotation`]), degrees: the foot's
/// ab/adduction at the ankle complex (Greene & Heckman: some 20° each way), widened by 10°.
pub const ANKLE_ROTATION_RANGE_DEG: f64 = 30.0;

/// `desc` with a third rotation at the ankle of `side` (`"l"` or `"r"`): the foot turning
/// about the shank's long axis (`ankle_rotation_<side>`, internal positive on both sides, as
/// the knee's rotation), after the flexion and before the subtalar joint — three
/// independent axes, so the foot's orientation on the shank is free, as it is on a suit's
/// ball-jointed ankle. The talus (`talus_<side>`, flexion) becomes `ankle_<side>`, and a new
/// `talus_<side>` on it carries the rotation; the two share the talus's mass as the wrist's
/// two bodies share the hand's. `None` where the description has no such talus on a flexion
/// hinge, or has the rotation already. Everything else, markers included, is unchanged: at
/// zero rotation the model is the same.
pub fn with_ankle_rotation(desc: &ModelDescription, side: &str) -> Option<ModelDescription> {
    let (talus, ankle) = (format!("talus_{side}"), format!("ankle_{side}"));
    if desc.bodies.iter().any(|b| b.name == ankle) {
        return None;
    }
    let k = desc.bodies.iter().position(|b| {
        b.name == talus
            && matches!(&b.joint, JointDesc::Hinge { name, .. } if *name == format!("ankle_angle_{side}"))
    })?;
    let z = if side == "l" { -1.0 } else { 1.0 };
    let mut out = desc.clone();
    let half = |b: &mut BodyDesc| {
        b.mass *= 0.5;
        for i in b.inertia.iter_mut() {
            *i *= 0.5;
        }
    };
    let mut flexion = out.bodies[k].clone();
    flexion.name = ankle.clone();
    half(&mut flexion);
    let mut rotation = out.bodies[k].clone();
    rotation.parent = Some(ankle);
    rotation.joint = hinge(
        &format!("ankle_rotation_{side}"),
        [0.0, z, 0.0],
        -ANKLE_ROTATION_RANGE_DEG,
        ANKLE_ROTATION_RANGE_DEG,
    );
    rotation.pos = [0.0; 3];
    rotation.quat = None;
    half(&mut rotation);
    out.bodies[k] = flexion;
    out.bodies.insert(k + 1, rotation);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;

    #[test]
    fn the_ankles_third_rotation_turns_the_foot_about_the_shank_and_changes_nothing_at_zero() {
        use crate::dynamics::{kinematics, Data};
        let desc = generic(Variant::Default, &Subject::default());
        let two = Model::build(&desc).unwrap();
        let d = with_ankle_rotation(&desc, "r").unwrap();
        assert!(with_ankle_rotation(&d, "r").is_none(), "only once");
        assert!(with_ankle_rotation(&generic(Variant::Paper, &Subject::default()), "x").is_none());
        let three = Model::build(&d).unwrap();
        assert_eq!(three.nv, two.nv + 1);
        assert!((three.total_mass() - two.total_mass()).abs() < 1e-12);
        let b = three.body("talus_r").unwrap();
        assert_eq!(three.joint_name[b], "ankle_rotation_r");
        assert_eq!(three.body_parent[b], three.body("ankle_r"));
        assert_eq!(
            three.joint_name[three.body("ankle_r").unwrap()],
            "ankle_angle_r"
        );
        // The same pose, the same markers, at zero rotation…
        let mut q2 = two.neutral_qpos();
        for (name, v) in [
            ("ankle_angle_r", -0.3),
            ("subtalar_angle_r", 0.2),
            ("mtp_angle_r", 0.5),
        ] {
            let j = two.joint_name.iter().position(|j| j == name).unwrap();
            q2[two.qpos_adr[j]] = v;
        }
        let q3 = three.qpos_from(&two, &q2);
        let pos = |m: &Model, q: &[f64]| {
            let mut data = Data::new(m);
            data.qpos.copy_from_slice(q);
            kinematics(m, &mut data);
            data.marker_pos.clone()
        };
        let (p2, p3) = (pos(&two, &q2), pos(&three, &q3));
        for (k, name) in two.marker_name.iter().enumerate() {
            let m = three.marker(name).unwrap();
            assert!((p2[k] - p3[m]).norm() < 1e-12, "{name}");
        }
        // … and turned 20° inward, the right foot's markers swing medially (−Z) about the
        // shank's long axis (at the ankle joint centre), the shank's stay.
        let mut q = q3.clone();
        q[three.qpos_adr[b]] = 20f64.to_radians();
        let turned = pos(&three, &q);
        let mut data = Data::new(&three);
        data.qpos.copy_from_slice(&q);
        kinematics(&three, &mut data);
        let (ajc, shank) = (data.xpos[b], data.xrot[three.body("tibia_r").unwrap()]);
        for name in ["RTOE", "RHEE", "RANK"] {
            let m = three.marker(name).unwrap();
            // In the shank's frame (X anterior, Y superior, Z right).
            let moved = shank.transpose() * (turned[m] - p3[m]);
            if name == "RANK" {
                assert!(moved.norm() < 1e-12);
                continue;
            }
            // The same distance from the ankle, the same height over the ankle's axis.
            assert!(((turned[m] - ajc).norm() - (p3[m] - ajc).norm()).abs() < 1e-9);
            if name == "RTOE" {
                assert!(moved.z < -0.03, "{name}: {moved:?}");
            }
        }
    }

    #[test]
    fn both_variants_build_with_the_documented_degrees_of_freedom() {
        let subject = Subject::default();
        let d = Model::build(&generic(Variant::Default, &subject)).unwrap();
        let p = Model::build(&generic(Variant::Paper, &subject)).unwrap();
        // Paper: free pelvis (6) + lumbar 3 + per side (shoulder 3, elbow 1, pro/sup 1, wrist 2,
        // hip 3, knee 1, ankle 1, subtalar 1, MTP 1 = 14) × 2 = 6 + 31.
        assert_eq!(p.nv, 6 + 3 + 28);
        // Default adds the shoulder girdle (2 per side), the neck (3), and the knee's
        // adduction and rotation (2 per side).
        assert_eq!(d.nv, p.nv + 4 + 3 + 4);
        assert_eq!(
            d.joint_kind[d.body("tibia_l").unwrap()],
            crate::model::JointKind::Ball
        );
        assert!((d.total_mass() - 75.0).abs() < 0.2, "{}", d.total_mass());
        assert!((p.total_mass() - 75.0).abs() < 0.2, "{}", p.total_mass());
        for name in crate::signal::mapping::PLUG_IN_GAIT {
            assert!(d.marker(name).is_some(), "{name} missing");
            assert!(
                p.marker(name).is_some(),
                "{name} missing in the paper variant"
            );
        }
    }

    /// The thoracic joint splits the torso without moving anything: in the neutral pose
    /// every marker and the total mass are where the rigid torso has them, the whole-body
    /// centre of mass within the girdle's share; the model gains the thoracic joint's two
    /// DOFs.
    #[test]
    fn a_thoracic_joint_splits_the_torso_in_place() {
        use crate::dynamics::{kinematics, Data};
        let subject = Subject::default();
        let mut dims = Dimensions::from_height(subject.sex, subject.height_m);
        let rigid = Model::build(&build(Variant::Default, &subject, &dims)).unwrap();
        dims.thoracic_joint = true;
        let split = Model::build(&build(Variant::Default, &subject, &dims)).unwrap();
        assert_eq!(split.nv, rigid.nv + 2);
        let t = split.body("torso").unwrap();
        let a = split.body("abdomen").unwrap();
        let h = split.body("thoracic_spine").unwrap();
        assert_eq!(split.body_parent[t], Some(h));
        assert_eq!(split.body_parent[h], Some(a));
        assert_eq!(split.joint_name[t], "thoracic_bending");
        assert_eq!(split.joint_name[a], "lumbar");
        // The paper variant keeps its one torso.
        let paper = Model::build(&build(Variant::Paper, &subject, &dims)).unwrap();
        assert!(paper.body("abdomen").is_none());
        let pose = |m: &Model| {
            let mut d = Data::new(m);
            kinematics(m, &mut d);
            let com = (0..m.nbody)
                .map(|b| d.com[b] * m.body_mass[b])
                .sum::<nalgebra::Vector3<f64>>()
                / m.total_mass();
            (d.marker_pos.clone(), com)
        };
        let ((mr, cr), (ms, cs)) = (pose(&rigid), pose(&split));
        assert_eq!(rigid.marker_name, split.marker_name);
        for (k, (a, b)) in mr.iter().zip(&ms).enumerate() {
            assert!((a - b).norm() < 1e-12, "{} moved", rigid.marker_name[k]);
        }
        assert!((rigid.total_mass() - split.total_mass()).abs() < 1e-9);
        // The shoulder girdle's 1 % of body mass now comes off the upper trunk, where the
        // rigid torso took it off at the torso's centre of mass: 1.1 mm higher.
        assert!(
            (cr - cs).norm() < 2e-3,
            "centre of mass moved {:.2e} m",
            (cr - cs).norm()
        );
    }

    #[test]
    fn a_toe_marker_on_the_toes_sits_at_their_tip_and_turns_with_them() {
        use crate::dynamics::{kinematics, Data};
        let subject = Subject::default();
        let mut dims = Dimensions::from_height(subject.sex, subject.height_m);
        let foot = Model::build(&build(Variant::Default, &subject, &dims)).unwrap();
        dims.toe_on_toes = [false, true];
        let toes = Model::build(&build(Variant::Default, &subject, &dims)).unwrap();
        assert_eq!(foot.marker_name, toes.marker_name);
        let body = |m: &Model, n: &str| m.body_name[m.marker_body[m.marker(n).unwrap()]].clone();
        assert_eq!(body(&toes, "RTOE"), "toes_r");
        assert_eq!(body(&toes, "LTOE"), "calcaneus_l");
        let at = |m: &Model, mtp: f64, marker: &str| {
            let mut d = Data::new(m);
            let b = m.body("toes_r").unwrap();
            d.qpos[m.qpos_adr[b]] = mtp;
            kinematics(m, &mut d);
            d.marker_pos[m.marker(marker).unwrap()]
        };
        let heel = at(&toes, 0.0, "RHEE");
        assert!(((at(&toes, 0.0, "RTOE") - heel).norm() - dims.foot).abs() < 0.005);
        assert!((at(&foot, 0.5, "RTOE") - at(&foot, 0.0, "RTOE")).norm() < 1e-12);
        // Beyond the MTP joint it moves with the toes' flexion, and nearer the heel when
        // they bend up.
        assert!((at(&toes, 0.5, "RTOE") - at(&toes, 0.0, "RTOE")).norm() > 0.005);
        let bent = (at(&toes, 0.5, "RTOE") - heel).norm();
        assert!(bent < dims.foot - 0.001, "{bent} against {}", dims.foot);
    }
}
