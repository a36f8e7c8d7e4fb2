//! Mapping C3D labels to model marker names: subject prefixes stripped, case and punctuation
//! ignored, an alias table for Plug-in Gait, the seed paper's names and common variants, the
//! points' POINT:DESCRIPTIONS where a label is unknown (`R` described as "Right ASIS"), and
//! user overrides that win.

use serde::Serialize;
use std::collections::BTreeMap;

/// The model's marker names: the Plug-in Gait full-body set (the paper's 22 markers map onto
/// it: acromion → SHO, hand → WRA, knuckle → FIN, MT5 → TOE, calcaneus → HEE, thigh → THI,
/// tibia → TIB, forearm → FRM, upper arm → UPA).
pub const PLUG_IN_GAIT: &[&str] = &[
    "LFHD", "RFHD", "LBHD", "RBHD", "C7", "T10", "CLAV", "STRN", "RBAK", "LSHO", "LUPA", "LELB",
    "LFRM", "LWRA", "LWRB", "LFIN", "RSHO", "RUPA", "RELB", "RFRM", "RWRA", "RWRB", "RFIN", "LASI",
    "RASI", "LPSI", "RPSI", "SACR", "LTHI", "LKNE", "LTIB", "LANK", "LHEE", "LTOE", "RTHI", "RKNE",
    "RTIB", "RANK", "RHEE", "RTOE",
];

/// Sided markers: the Plug-in Gait suffix and the other names it goes by (normalised:
/// upper case, letters and digits only), Xsens MVN's anatomical landmarks among them
/// (`pRightArmLatEpicondyle`, `pLeftRadialStyloid`, `pRightKneeLatEpicondyle`, …: the
/// landmark on the same bone as the Plug-in Gait marker; the ear stands in for the front
/// head marker). Each may be written with the side before or after,
/// as a letter (L/R) or a word (LEFT/RIGHT), e.g. `LASI`, `ASIS_L`, `L.ASIS`, `LeftASIS`;
/// the lateral landmark of a pair by its side (`R.Knee.Lat`, `RLKNE`, `L.Wrist.Lat` for the
/// radial styloid, `L.Wrist.Med` the ulnar; `R.Acromium` as OpenSim's example sets spell it);
/// OptiTrack's and Qualisys' animation sets' `LKneeOut`, `LAnkleOut`, `LElbowOut`,
/// `LShoulderTop`, `LHeelBack`, `LShin`, and the ISB code `L_CAJ` (acromioclavicular joint).
/// The ISB-style anatomical codes that Qualisys' and C-Motion's sets use (`L_IAS`, `R_IPS`,
/// `L_FLE`, `L_FAL`, `L_FCC`, `L_FM2`, `L_SAE`, `L_HLE`, `L_RSP`, `L_USP`, `L_HM2`, `SJN`,
/// `SXS`, `TV10`) name the same landmarks.
const SIDED: &[(&str, &[&str])] = &[
    ("FHD", &["FHD", "FRONTHEAD", "HEADFRONT", "AURICULARIS"]),
    ("BHD", &["BHD", "BACKHEAD", "HEADBACK"]),
    (
        "SHO",
        &[
            "SHO",
            "SHOULDER",
            "ACROMION",
            "ACROMIUM",
            "ACR",
            "SAE",
            "SHOULDERTOP",
            "CAJ",
        ],
    ),
    ("UPA", &["UPA", "UPPERARM", "ARM"]),
    (
        "ELB",
        &[
            "ELB",
            "ELBOW",
            "LEL",
            "ELBL",
            "ARMLATEPICONDYLE",
            "HLE",
            "ELBOWLAT",
            "ELBOWLATERAL",
            "LATERALELBOW",
            "ELBOWOUT",
            "LATELBOW",
        ],
    ),
    ("FRM", &["FRM", "FOREARM"]),
    (
        "WRA",
        &[
            "WRA",
            "HAND",
            "WRR",
            "RSTY",
            "RADIALSTYLOID",
            "RSP",
            "WRISTLAT",
            "WRISTRADIAL",
            "RADIALWRIST",
        ],
    ),
    (
        "WRB",
        &[
            "WRB",
            "WRU",
            "USTY",
            "ULNARSTYLOID",
            "USP",
            "WRISTMED",
            "WRISTULNAR",
            "ULNARWRIST",
        ],
    ),
    (
        "FIN",
        &["FIN", "KNUCKLE", "MCP2", "MH2", "TOPOFHAND", "HM2"],
    ),
    ("ASI", &["ASI", "ASIS", "IAS"]),
    ("PSI", &["PSI", "PSIS", "IPS"]),
    ("THI", &["THI", "THIGH", "GREATERTROCHANTER"]),
    (
        "KNE",
        &[
            "KNE",
            "KNEE",
            "LKN",
            "KNEL",
            "LFE",
            "LFC",
            "FLE",
            "KNEELATEPICONDYLE",
            "KNEELAT",
            "KNEELATERAL",
            "LATERALKNEE",
            "LKNE",
            "LKNEE",
            "KNEEOUT",
            "LATKNEE",
            "LEK",
        ],
    ),
    (
        "TIB",
        &["TIB", "TIBIA", "TIBIAL", "SHANK", "TIBIALTUB", "SHIN"],
    ),
    (
        "ANK",
        &[
            "ANK",
            "ANKLE",
            "ANKL",
            "LMAL",
            "LM",
            "LATMALLEOLUS",
            "FAL",
            "ANKLELAT",
            "ANKLELATERAL",
            "LATERALANKLE",
            "LANK",
            "ANKLEOUT",
            "LATANKLE",
            "LATMAL",
        ],
    ),
    (
        "HEE",
        &[
            "HEE",
            "HEEL",
            "CAL",
            "CALCANEUS",
            "HEELFOOT",
            "FCC",
            "HEELBACK",
        ],
    ),
    (
        "TOE",
        &[
            "TOE", "MT5", "MT2", "TOES", "MH5", "FM2", "GREATTOE", "BIGTOE",
        ],
    ),
];

/// The other names of the sided Plug-in Gait marker with suffix `suffix` (`KNE`, `ANK`, …;
/// normalised, without the side), as the alias table takes them; empty for another suffix.
pub fn sided_aliases(suffix: &str) -> &'static [&'static str] {
    SIDED
        .iter()
        .find(|(s, _)| *s == suffix)
        .map_or(&[], |&(_, a)| a)
}

/// Unsided markers and their other names.
const UNSIDED: &[(&str, &[&str])] = &[
    ("C7", &["C7", "CV7", "VC7", "C7SPINALPROCESS"]),
    // Xsens MVN has no T10 landmark: its T8 stands in (on the same thorax).
    (
        "T10",
        &["T10", "TH10", "TV10", "T10SPINALPROCESS", "T8SPINALPROCESS"],
    ),
    ("CLAV", &["CLAV", "IJ", "JN", "SJN", "CLAVICLE"]),
    ("STRN", &["STRN", "XIPH", "PX", "SXS", "STERNUM"]),
    // OpenSim's example sets (Cortex): `V.Sacral`, the virtual sacral marker.
    ("SACR", &["SACR", "SACRUM", "SAC", "VSACRAL", "SACRAL"]),
    ("RBAK", &["RBAK", "BACK"]),
];

/// Whole names (normalised) with the side inside them: OptiTrack Motive's and Qualisys'
/// animation sets' pelvis markers (`WaistLFront` on the anterior superior iliac spine,
/// `WaistLBack` on the back of the pelvis above the hip).
const WHOLE: &[(&str, &str)] = &[
    ("WAISTLFRONT", "LASI"),
    ("WAISTRFRONT", "RASI"),
    ("WAISTLBACK", "LPSI"),
    ("WAISTRBACK", "RPSI"),
];

/// Words a point's description may carry beside the landmark's name, that say how the marker
/// is mounted (Helen Hayes' "Right thigh wand", Vicon 370's "Sacral wand marker", "Right
/// Tibial Stick"): left out before the description is looked up.
const MOUNTING_WORDS: &[&str] = &["WAND", "MARKER", "MKR", "STICK", "MOUNTED"];

/// The model marker a point's description names, through the alias table: its words upper
/// case, the mounting words left out, joined (`Right thigh wand` → `RIGHTTHIGH` → RTHI).
/// `None` for a description that names no model marker exactly ("Right Medial Knee",
/// "SHANK" without a side, "Unknown").
pub fn description_alias(description: &str) -> Option<&'static str> {
    let key: String = description
        .split(|c: char| !c.is_ascii_alphanumeric())
        .map(str::to_ascii_uppercase)
        .filter(|w| !w.is_empty() && !MOUNTING_WORDS.contains(&w.as_str()))
        .collect();
    if key.is_empty() {
        return None;
    }
    alias_table().get(&key).copied()
}

/// Upper case, letters and digits only.
pub fn normalise(label: &str) -> String {
    label
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .map(|c| c.to_ascii_uppercase())
        .collect()
}

/// A label without its subject prefix: everything up to the last ':' (Vicon's
/// `Subject:LASI`), or a listed SUBJECTS:LABEL_PREFIXES prefix.
pub fn strip_prefix<'a>(label: &'a str, prefixes: &[String]) -> &'a str {
    for p in prefixes {
        if !p.is_empty() {
            if let Some(rest) = label.strip_prefix(p.as_str()) {
                return rest;
            }
        }
    }
    match label.rfind(':') {
        Some(i) => &label[i + 1..],
        None => label,
    }
}

/// Whether a point label (without its subject prefix) names what another program computed
/// rather than a marker: Plug-in Gait's segment points (`LFEO`, `PELA`, … : segment code and
/// Origin/Anterior/Lateral/Proximal), joint centres (`LHJC`, `midHJC`, `LCalJC`, …), centres
/// of mass, axis and origin points (`AXISXPelvis`, `ORIGINRCal`), axis components (`HEAD_X`),
/// force-plate points (`fp0corner0`), midpoints (`midASIS`), and angles, forces, moments and
/// powers stored as points. The file's POINT:ANGLES, FORCES, MOMENTS, POWERS and SCALARS
/// lists name more of them.
pub fn is_computed_point(label: &str) -> bool {
    let n = label.trim();
    let up = n.to_ascii_uppercase();
    let b = up.as_bytes();
    let segment_point = b.len() == 4 && matches!(b[3], b'O' | b'A' | b'L' | b'P') && {
        let code = &up[..3];
        ["PEL", "TRX", "HED"].contains(&code)
            || (matches!(b[0], b'L' | b'R')
                && ["FE", "TI", "FO", "TO", "CL", "HU", "RA", "HN"].contains(&&up[1..3]))
    };
    let joint_centre = up
        .match_indices("JC")
        .any(|(i, _)| i + 2 == up.len() || b[i + 2].is_ascii_digit());
    segment_point
        || joint_centre
        || up.starts_with("CENTREOFMASS")
        || up.starts_with("CENTEROFMASS")
        || up == "COM"
        || up.starts_with("AXIS")
        || up.starts_with("ORIGIN")
        || up.starts_with("MID")
        || ["_X", "_Y", "_Z"].iter().any(|s| up.ends_with(s))
        || (up.starts_with("FP") && b.get(2).is_some_and(u8::is_ascii_digit))
        || [
            "ANGLE", "ANGLES", "FORCE", "MOMENT", "POWER", "GRF", "ABS", "ROTATION",
        ]
        .iter()
        .any(|s| up.ends_with(s))
}

/// [`is_computed_point`] of a label as stored (its subject prefix stripped).
pub fn is_computed_label(label: &str, prefixes: &[String]) -> bool {
    is_computed_point(strip_prefix(label, prefixes))
}

/// The alias table: normalised alias → model marker name (built once, on first use).
pub fn alias_table() -> &'static BTreeMap<String, &'static str> {
    static TABLE: std::sync::OnceLock<BTreeMap<String, &'static str>> = std::sync::OnceLock::new();
    TABLE.get_or_init(build_alias_table)
}

fn build_alias_table() -> BTreeMap<String, &'static str> {
    let mut t = BTreeMap::new();
    for &name in PLUG_IN_GAIT {
        t.insert(name.to_string(), name);
    }
    for &(suffix, aliases) in SIDED {
        for (side, word) in [("L", "LEFT"), ("R", "RIGHT")] {
            let Some(&name) = PLUG_IN_GAIT.iter().find(|n| {
                n.len() == suffix.len() + 1 && n.starts_with(side) && n.ends_with(suffix)
            }) else {
                continue;
            };
            for a in aliases.iter() {
                for form in [
                    format!("{side}{a}"),
                    format!("{a}{side}"),
                    format!("{word}{a}"),
                    format!("{a}{word}"),
                    format!("P{word}{a}"),
                ] {
                    t.entry(form).or_insert(name);
                }
            }
        }
    }
    for &(name, aliases) in UNSIDED {
        for a in aliases.iter() {
            t.entry(a.to_string()).or_insert(name);
            t.entry(format!("P{a}")).or_insert(name);
        }
    }
    for &(alias, name) in WHOLE {
        t.entry(alias.to_string()).or_insert(name);
    }
    t
}

/// One mapped marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Mapped {
    /// The model marker name.
    pub model: String,
    /// The C3D label as stored.
    pub label: String,
    /// Index of the point in the file.
    pub index: usize,
    /// How it was matched: `exact`, `alias`, `description` (the label names no model marker,
    /// the point's POINT:DESCRIPTIONS entry does) or `override`.
    pub how: &'static str,
}

/// The mapping report.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Mapping {
    /// Model markers found in the file.
    pub mapped: Vec<Mapped>,
    /// C3D labels that map to no model marker.
    pub unmapped: Vec<String>,
    /// Model markers with no label in the file.
    pub missing: Vec<String>,
    /// Problems: overrides naming absent labels, labels claimed twice.
    pub warnings: Vec<String>,
}

impl Mapping {
    /// The point index of a model marker, if mapped.
    pub fn index_of(&self, model: &str) -> Option<usize> {
        self.mapped
            .iter()
            .find(|m| m.model == model)
            .map(|m| m.index)
    }
}

/// Map `labels` onto `model_markers`. `overrides` maps model marker → C3D label (as stored,
/// or without its prefix) and wins over everything else; then a label equal to the marker's
/// name, then a label the alias table knows, then the description (`descriptions`, parallel
/// to `labels`; shorter or empty where the file has none) of a point whose label names no
/// model marker. The markers mapped by description are listed in one warning, so the user
/// sees what was assumed.
pub fn map_labels(
    labels: &[String],
    descriptions: &[String],
    prefixes: &[String],
    model_markers: &[&str],
    overrides: &BTreeMap<String, String>,
) -> Mapping {
    let table = alias_table();
    let mut out = Mapping::default();
    let mut taken = vec![false; labels.len()];
    let stripped: Vec<String> = labels
        .iter()
        .map(|l| strip_prefix(l, prefixes).trim().to_string())
        .collect();
    // Each label normalised, and the model marker its alias names, once.
    let normalised: Vec<String> = stripped.iter().map(|l| normalise(l)).collect();
    let alias: Vec<Option<&'static str>> =
        normalised.iter().map(|n| table.get(n).copied()).collect();
    // The description's marker, only for a point whose label names none and is not another
    // program's output.
    let described: Vec<Option<&'static str>> = (0..labels.len())
        .map(|i| {
            let label_names_one =
                alias[i].is_some() || model_markers.iter().any(|m| normalise(m) == normalised[i]);
            if label_names_one || is_computed_point(&stripped[i]) {
                return None;
            }
            descriptions.get(i).and_then(|d| description_alias(d))
        })
        .collect();
    for (model, wanted) in overrides {
        if !model_markers.iter().any(|m| m == model) {
            out.warnings.push(format!(
                "override for '{model}': the model has no such marker"
            ));
            continue;
        }
        match (0..labels.len()).find(|&i| labels[i] == *wanted || stripped[i] == *wanted) {
            Some(i) => {
                taken[i] = true;
                out.mapped.push(Mapped {
                    model: model.clone(),
                    label: labels[i].clone(),
                    index: i,
                    how: "override",
                });
            }
            None => out.warnings.push(format!(
                "override {model} = '{wanted}': the file has no such label"
            )),
        }
    }
    for &model in model_markers {
        if out.mapped.iter().any(|m| m.model == model) {
            continue;
        }
        let key = normalise(model);
        let exact = (0..labels.len()).find(|&i| !taken[i] && normalised[i] == key);
        let found = exact
            .map(|i| (i, "exact"))
            .or_else(|| {
                (0..labels.len())
                    .find(|&i| !taken[i] && alias[i] == Some(model))
                    .map(|i| (i, "alias"))
            })
            .or_else(|| {
                (0..labels.len())
                    .find(|&i| !taken[i] && described[i] == Some(model))
                    .map(|i| (i, "description"))
            });
        match found {
            Some((i, how)) => {
                taken[i] = true;
                out.mapped.push(Mapped {
                    model: model.to_string(),
                    label: labels[i].clone(),
                    index: i,
                    how,
                });
                let others: Vec<usize> = (0..labels.len())
                    .filter(|&j| {
                        !taken[j]
                            && (alias[j] == Some(model) || described[j] == Some(model))
                            // Plug-in Gait's computed LFEL beside its LKNE is no rival.
                            && !(how == "exact" && is_computed_point(&stripped[j]))
                    })
                    .collect();
                if !others.is_empty() {
                    // Each by its label and its place in POINT:LABELS (1-based): two points
                    // may carry the same label.
                    let named = |j: usize| match described[j] {
                        Some(_) => format!(
                            "'{}' (point {}, described '{}')",
                            labels[j],
                            j + 1,
                            descriptions[j].trim()
                        ),
                        None => format!("'{}' (point {})", labels[j], j + 1),
                    };
                    let same = others.iter().any(|&j| labels[j] == labels[i]);
                    // The used point's own description beside a rival's: fp_type3's RANK
                    // is described "Right Medial Ankle", its RLMA "Right Lateral Ankle".
                    let used = match descriptions.get(i).map(|d| d.trim()) {
                        Some(d)
                            if !d.is_empty() && others.iter().any(|&j| described[j].is_some()) =>
                        {
                            format!("'{}' (point {}, described '{d}')", labels[i], i + 1)
                        }
                        _ => named(i),
                    };
                    out.warnings.push(format!(
                        "{model}: {used} is used; {} would also match{}",
                        others
                            .iter()
                            .map(|&j| named(j))
                            .collect::<Vec<_>>()
                            .join(", "),
                        if same {
                            " (the file labels several points alike: the first is tracked)"
                        } else {
                            ""
                        }
                    ));
                }
            }
            None => out.missing.push(model.to_string()),
        }
    }
    let by_description: Vec<String> = out
        .mapped
        .iter()
        .filter(|m| m.how == "description")
        .map(|m| {
            format!(
                "{} ('{}') → {}",
                m.label,
                descriptions[m.index].trim(),
                m.model
            )
        })
        .collect();
    if !by_description.is_empty() {
        out.warnings.push(format!(
            "{} marker{} mapped by the points' descriptions, their labels naming no model marker: {} (check them; --map MARKER=LABEL overrides)",
            by_description.len(),
            if by_description.len() == 1 { "" } else { "s" },
            by_description.join(", ")
        ));
    }
    out.unmapped = (0..labels.len())
        .filter(|&i| !taken[i])
        .map(|i| labels[i].clone())
        .collect();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// An ISB-coded set (Qualisys' / C-Motion's style): every code maps to the Plug-in Gait
    /// marker on the same landmark.
    #[test]
    fn isb_landmark_codes_map_to_the_plug_in_gait_markers() {
        let pairs = [
            ("L_IAS", "LASI"),
            ("R_IAS", "RASI"),
            ("L_IPS", "LPSI"),
            ("R_IPS", "RPSI"),
            ("L_FLE", "LKNE"),
            ("R_FAL", "RANK"),
            ("L_FCC", "LHEE"),
            ("R_FM2", "RTOE"),
            ("L_SAE", "LSHO"),
            ("R_HLE", "RELB"),
            ("L_RSP", "LWRA"),
            ("L_USP", "LWRB"),
            ("R_HM2", "RFIN"),
            ("SJN", "CLAV"),
            ("SXS", "STRN"),
            ("TV10", "T10"),
            ("CV7", "C7"),
        ];
        assert_maps(&pairs);
    }

    /// Each (label, model marker) pair's label, in a file of those labels, maps to that
    /// model marker, and nothing is reported.
    fn assert_maps(pairs: &[(&str, &str)]) {
        let l: Vec<String> = pairs.iter().map(|p| p.0.to_string()).collect();
        let m = map_labels(&l, &[], &[], PLUG_IN_GAIT, &BTreeMap::new());
        for &(label, model) in pairs {
            let got = m
                .mapped
                .iter()
                .find(|x| x.label == label)
                .map(|x| x.model.as_str());
            assert_eq!(got, Some(model), "{label}");
        }
        assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    }

    /// OpenSim's example marker names (Cortex's dotted style, the lateral landmark of each
    /// pair named as such), C-Motion's side-then-lateral codes and OptiTrack's / Qualisys'
    /// animation sets' names map to the Plug-in Gait markers on the same landmarks.
    #[test]
    fn opensim_and_c_motion_style_names_map() {
        for set in [
            &[
                ("R.ASIS", "RASI"),
                ("L.ASIS", "LASI"),
                ("V.Sacral", "SACR"),
                ("R.Knee.Lat", "RKNE"),
                ("L.Ankle.Lateral", "LANK"),
                ("R.Acromium", "RSHO"),
                ("L.Elbow.Lat", "LELB"),
                ("R.Wrist.Lat", "RWRA"),
                ("R.Wrist.Med", "RWRB"),
                ("L.Heel", "LHEE"),
            ][..],
            &[
                ("RLKNE", "RKNE"),
                ("LLKNEE", "LKNE"),
                ("RLANK", "RANK"),
                ("Ankle_Lat_L", "LANK"),
                ("Sacral", "SACR"),
            ][..],
            &[
                ("WaistLFront", "LASI"),
                ("WaistRFront", "RASI"),
                ("WaistLBack", "LPSI"),
                ("WaistRBack", "RPSI"),
                ("LKneeOut", "LKNE"),
                ("RAnkleOut", "RANK"),
                ("LElbowOut", "LELB"),
                ("RShoulderTop", "RSHO"),
                ("LHeelBack", "LHEE"),
                ("RShin", "RTIB"),
                ("L_CAJ", "LSHO"),
            ][..],
        ] {
            assert_maps(set);
        }
        // A medial marker is not taken for the lateral one.
        let l = labels(&[
            "R.Knee.Med",
            "L.Ankle.Medial",
            "R.Elbow.Med",
            "LKneeIn",
            "RAnkleIn",
        ]);
        let m = map_labels(&l, &[], &[], PLUG_IN_GAIT, &BTreeMap::new());
        assert!(m.mapped.is_empty(), "{:?}", m.mapped);
    }

    #[test]
    fn prefixes_case_aliases_and_overrides() {
        let l = labels(&[
            "A22:lasi",
            "Subject:RASI",
            "ASISl",
            "R.ASIS",
            "pLeftASI",
            "LSHO",
            "RAcromion",
            "LKnuckle",
            "RMT5",
            "Junk",
        ]);
        let m = map_labels(
            &l,
            &[],
            &[],
            &["LASI", "RASI", "LSHO", "RSHO", "LFIN", "RTOE", "C7"],
            &BTreeMap::new(),
        );
        let get = |n: &str| {
            m.mapped
                .iter()
                .find(|x| x.model == n)
                .map(|x| (x.label.as_str(), x.how))
        };
        assert_eq!(get("LASI"), Some(("A22:lasi", "exact")));
        assert_eq!(get("RASI"), Some(("Subject:RASI", "exact")));
        assert_eq!(get("RSHO"), Some(("RAcromion", "alias")));
        assert_eq!(get("LFIN"), Some(("LKnuckle", "alias")));
        assert_eq!(get("RTOE"), Some(("RMT5", "alias")));
        assert_eq!(m.missing, vec!["C7"]);
        assert!(m.unmapped.contains(&"Junk".to_string()));
        assert!(
            m.warnings.iter().any(|w| w.contains("ASISl")),
            "{:?}",
            m.warnings
        );
        let mut o = BTreeMap::new();
        o.insert("LASI".to_string(), "ASISl".to_string());
        o.insert("C7".to_string(), "nothere".to_string());
        let m = map_labels(&l, &[], &[], &["LASI", "C7"], &o);
        assert_eq!(m.mapped[0].label, "ASISl");
        assert_eq!(m.mapped[0].how, "override");
        assert!(m.warnings.iter().any(|w| w.contains("nothere")));
    }

    /// Points whose labels name no model marker are mapped by their descriptions (the
    /// mounting words left out); a label that names one wins over a description, a
    /// description naming a medial landmark or no side maps to nothing, and a point another
    /// program computed is never mapped by its description.
    #[test]
    fn descriptions_map_points_whose_labels_name_no_marker() {
        let l = labels(&[
            "H",
            "R",
            "B",
            "RF",
            "LD",
            "X1",
            "X2",
            "RKNE",
            "K9",
            "LKneeAngles",
        ]);
        let d = labels(&[
            "Sacrum",
            "Right ASIS",
            "Left ASIS",
            "Right thigh wand",
            "Left great toe",
            "Right Medial Knee",
            "SHANK",
            "Right knee",
            "Right lateral knee",
            "Left knee",
        ]);
        let m = map_labels(&l, &d, &[], PLUG_IN_GAIT, &BTreeMap::new());
        let get = |n: &str| {
            m.mapped
                .iter()
                .find(|x| x.model == n)
                .map(|x| (x.label.as_str(), x.how))
        };
        assert_eq!(get("SACR"), Some(("H", "description")));
        assert_eq!(get("RASI"), Some(("R", "description")));
        assert_eq!(get("LASI"), Some(("B", "description")));
        assert_eq!(get("RTHI"), Some(("RF", "description")));
        assert_eq!(get("LTOE"), Some(("LD", "description")));
        // The label RKNE wins; K9, described as the same landmark, is named beside it.
        assert_eq!(get("RKNE"), Some(("RKNE", "exact")));
        assert!(
            m.warnings.iter().any(|w| w.starts_with(
                "RKNE: 'RKNE' (point 8, described 'Right knee') is used; 'K9' (point 9, described 'Right lateral knee') would also match"
            )),
            "{:?}",
            m.warnings
        );
        // Plug-in Gait's computed LKneeAngles is not the left knee marker.
        assert_eq!(get("LKNE"), None);
        for label in ["X1", "X2", "K9", "LKneeAngles"] {
            assert!(m.unmapped.contains(&label.to_string()), "{label}");
        }
        let note = m
            .warnings
            .iter()
            .find(|w| w.contains("descriptions"))
            .unwrap();
        assert!(
            note.starts_with("5 markers mapped by the points' descriptions")
                && note.contains("RF ('Right thigh wand') → RTHI"),
            "{note}"
        );
        // An override wins over a description.
        let mut o = BTreeMap::new();
        o.insert("RASI".to_string(), "B".to_string());
        let m = map_labels(&l, &d, &[], &["RASI", "LASI"], &o);
        assert_eq!(m.mapped.len(), 1, "{:?}", m.mapped);
        assert_eq!(
            (m.mapped[0].label.as_str(), m.mapped[0].how),
            ("B", "override")
        );
        assert_eq!(description_alias("  "), None);
        assert_eq!(description_alias("Unknown"), None);
        assert_eq!(description_alias("Sacral wand marker"), Some("SACR"));
        assert_eq!(description_alias("Left tibial wand marker"), Some("LTIB"));
    }

    /// Two points labelled alike: the first is tracked, and the note names both by their
    /// place in the file.
    #[test]
    fn a_label_twice_tracks_the_first_and_names_both() {
        let l = labels(&["RASI", "LASI", "LPSI", "LASI"]);
        let m = map_labels(&l, &[], &[], &["LASI", "RASI"], &BTreeMap::new());
        let lasi = m.mapped.iter().find(|x| x.model == "LASI").unwrap();
        assert_eq!(lasi.index, 1);
        assert_eq!(
            m.warnings,
            vec!["LASI: 'LASI' (point 2) is used; 'LASI' (point 4) would also match (the file labels several points alike: the first is tracked)"]
        );
    }

    /// Xsens MVN's landmark names (c3d.org's Sample34 exports 64 of them) map onto the
    /// Plug-in Gait markers on the same bones; its medial landmarks have no counterpart.
    #[test]
    fn xsens_mvn_landmarks_map_onto_plug_in_gait() {
        let pairs = [
            ("pRightArmLatEpicondyle", "RELB"),
            ("pLeftRadialStyloid", "LWRA"),
            ("pLeftUlnarStyloid", "LWRB"),
            ("pRightTopOfHand", "RFIN"),
            ("pLeftGreaterTrochanter", "LTHI"),
            ("pRightKneeLatEpicondyle", "RKNE"),
            ("pLeftTibialTub", "LTIB"),
            ("pRightLatMalleolus", "RANK"),
            ("pLeftHeelFoot", "LHEE"),
            ("pRightAuricularis", "RFHD"),
            ("pT8SpinalProcess", "T10"),
            ("pC7SpinalProcess", "C7"),
            ("pIJ", "CLAV"),
            ("pPX", "STRN"),
        ];
        let l: Vec<String> = pairs
            .iter()
            .map(|p| p.0.to_string())
            .chain([
                "pRightArmMedEpicondyle".to_string(),
                "pLeftMedMalleolus".to_string(),
            ])
            .collect();
        let names: Vec<&str> = pairs.iter().map(|p| p.1).collect();
        let m = map_labels(&l, &[], &[], &names, &BTreeMap::new());
        for (label, model) in pairs {
            let got = m
                .mapped
                .iter()
                .find(|x| x.model == model)
                .map(|x| x.label.as_str());
            assert_eq!(got, Some(label), "{model}");
        }
        assert_eq!(m.unmapped.len(), 2, "{:?}", m.unmapped);
    }

    #[test]
    fn subject_prefixes_from_the_file_are_stripped() {
        assert_eq!(
            strip_prefix("70_2365LASI", &["70_2365".to_string()]),
            "LASI"
        );
        assert_eq!(strip_prefix("Daphnee:ASISr", &[]), "ASISr");
    }

    #[test]
    fn computed_points_are_told_from_markers() {
        for p in [
            "LFEO",
            "PELA",
            "HEDP",
            "TRXL",
            "RHNO",
            "LHJC",
            "midHJC",
            "LCalJC",
            "RHJC1",
            "CentreOfMass",
            "CentreOfMassFloor",
            "AXISXPelvis",
            "ORIGINRCal",
            "HEAD_X",
            "fp0corner0",
            "fp1origin",
            "midASIS",
            "LKneeAngles",
            "LAbsAnkleAngle",
            "LHipPower",
            "LGroundReactionForce",
            "RNormalisedGRF",
            "RTibiaRotation",
            "LHipForceAbs",
            "RAnkleMoment",
        ] {
            assert!(is_computed_point(p), "{p} is computed");
        }
        for m in [
            "RTH1",
            "LMKNE",
            "RTro",
            "LFIN",
            "LFRA",
            "RHEE",
            "LTOE",
            "PV1",
            "pv4",
            "C7",
            "LTRC",
            "RMMAL",
            "SCAP_AA",
            "pRightPinky",
            "LTIB",
            "RFHD",
            "DELT",
        ] {
            assert!(!is_computed_point(m), "{m} is a marker");
        }
    }
}
