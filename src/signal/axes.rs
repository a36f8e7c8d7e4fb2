//! The lab's vertical axis: from POINT:X_SCREEN/Y_SCREEN when present, checked against the
//! data (head, shoulder and pelvis markers above ankle, heel and foot markers over the first
//! second).

use super::mapping::{alias_table, normalise, strip_prefix};
use serde::Serialize;
use std::collections::BTreeMap;

/// A lab axis with a sign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Axis {
    /// 0 = X, 1 = Y, 2 = Z.
    pub index: usize,
    /// +1 or −1.
    pub sign: i8,
}

impl Axis {
    /// `+X` … `-Z`.
    pub fn name(self) -> String {
        format!(
            "{}{}",
            if self.sign > 0 { '+' } else { '-' },
            ['X', 'Y', 'Z'][self.index]
        )
    }

    /// Parse `+Z`, `-Y`, `Z`, … (case-insensitive).
    pub fn parse(s: &str) -> Option<Axis> {
        let s = s.trim().to_ascii_uppercase();
        let (sign, rest) = match s.strip_prefix('-') {
            Some(r) => (-1, r),
            None => (1, s.strip_prefix('+').unwrap_or(&s)),
        };
        let index = match rest {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            _ => return None,
        };
        Some(Axis { index, sign })
    }

    /// The unit vector.
    pub fn vector(self) -> [f64; 3] {
        let mut v = [0.0; 3];
        v[self.index] = f64::from(self.sign);
        v
    }
}

/// Which axis is up, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UpAxis {
    /// The axis used (`+Z` …).
    pub axis: String,
    /// Where it came from: `user`, `screen` (Y_SCREEN, confirmed or not contradicted by the
    /// data), `data`, or `default` (+Z, no evidence).
    pub source: &'static str,
    /// The axis Y_SCREEN names, if the file has one.
    pub screen: Option<String>,
    /// The axis the marker data points to, if it tells.
    pub data: Option<String>,
    /// Height of the upper markers above the lower ones along the data axis (m).
    pub separation_m: Option<f64>,
    /// A warning when evidence is missing or disagrees.
    pub warning: Option<String>,
}

/// Whether a (prefix-stripped, normalised) label is a head/shoulder/pelvis marker (+1), a
/// foot/ankle marker (−1), or neither (0): Plug-in Gait names and their aliases, foot (`RFT1`)
/// and pelvis (`RPV1`) cluster names, and long names with HEAD, HEEL or TOE. Model outputs
/// (angles, forces, moments, powers) hold no positions and are ignored.
fn body_height_class(label: &str, table: &BTreeMap<String, &'static str>) -> i8 {
    if [
        "ANGLE", "FORCE", "MOMENT", "POWER", "COM", "CENTRE", "CENTER",
    ]
    .iter()
    .any(|t| label.contains(t))
    {
        return 0;
    }
    if let Some(model) = table.get(label) {
        let upper = ["FHD", "BHD", "SHO", "ASI", "PSI", "SACR", "C7", "CLAV"]
            .iter()
            .any(|t| model.ends_with(t));
        let lower = ["ANK", "HEE", "TOE"].iter().any(|t| model.ends_with(t));
        return i8::from(upper) - i8::from(lower);
    }
    let digits_off = label.trim_end_matches(|c: char| c.is_ascii_digit());
    let upper = digits_off.ends_with("PV") || label.contains("HEAD");
    let lower = (digits_off.len() < label.len() && digits_off.ends_with("FT"))
        || label.contains("HEEL")
        || label.contains("TOE");
    i8::from(upper && !lower) - i8::from(lower && !upper)
}

/// The axis along which the upper body markers lie highest above the foot markers over the
/// first second in which both are seen, with that separation (m). `positions(frame, point)` gives valid samples in m.
pub fn up_from_data(
    labels: &[String],
    prefixes: &[String],
    frames: usize,
    rate: f64,
    positions: impl Fn(usize, usize) -> Option<[f64; 3]>,
) -> Option<(Axis, f64)> {
    let table = alias_table();
    let classes: Vec<i8> = labels
        .iter()
        .map(|l| body_height_class(&normalise(strip_prefix(l, prefixes)), table))
        .collect();
    // The first second in which both groups are seen (subjects often walk into the volume).
    let seen = |f: usize, want: i8| {
        classes
            .iter()
            .enumerate()
            .any(|(p, &c)| c == want && positions(f, p).is_some())
    };
    let start = (0..frames).find(|&f| seen(f, 1) && seen(f, -1))?;
    let span = (rate.max(1.0)) as usize;
    let mut sum = [[0.0f64; 3]; 2];
    let mut count = [0usize; 2];
    for f in start..(start + span).min(frames) {
        for (p, &c) in classes.iter().enumerate() {
            if c == 0 {
                continue;
            }
            if let Some(x) = positions(f, p) {
                let k = usize::from(c < 0);
                for a in 0..3 {
                    sum[k][a] += x[a];
                }
                count[k] += 1;
            }
        }
    }
    if count[0] == 0 || count[1] == 0 {
        return None;
    }
    let d: Vec<f64> = (0..3)
        .map(|a| sum[0][a] / count[0] as f64 - sum[1][a] / count[1] as f64)
        .collect();
    let index = (0..3).max_by(|&a, &b| d[a].abs().total_cmp(&d[b].abs()))?;
    let sep = d[index].abs();
    // A standing or moving body puts the pelvis at least ~0.5 m above the feet; less is no
    // evidence (lying down, markers mislabelled).
    let others = (0..3)
        .filter(|&a| a != index)
        .map(|a| d[a].abs())
        .fold(0.0, f64::max);
    if sep < 0.3 || sep < 1.5 * others {
        return None;
    }
    Some((
        Axis {
            index,
            sign: if d[index] > 0.0 { 1 } else { -1 },
        },
        sep,
    ))
}

/// Decide the up axis from the user's choice, Y_SCREEN and the data.
pub fn decide_up(user: Option<Axis>, y_screen: Option<&str>, data: Option<(Axis, f64)>) -> UpAxis {
    let screen = y_screen.and_then(Axis::parse);
    let mut up = UpAxis {
        axis: String::new(),
        source: "default",
        screen: screen.map(Axis::name),
        data: data.map(|d| d.0.name()),
        separation_m: data.map(|d| d.1),
        warning: None,
    };
    let chosen = match (user, screen, data) {
        (Some(u), _, _) => {
            up.source = "user";
            if let Some((d, _)) = data {
                if d != u {
                    up.warning = Some(format!(
                        "the up axis {} was set by the user; the markers point to {}",
                        u.name(),
                        d.name()
                    ));
                }
            }
            u
        }
        (None, Some(s), Some((d, _))) if s == d => {
            up.source = "screen";
            s
        }
        (None, Some(s), Some((d, sep))) => {
            up.source = "data";
            up.warning = Some(format!(
                "POINT:Y_SCREEN says {} is up but the head and pelvis markers are {sep:.2} m above the feet along {}; {} is used (override it if the subject was not upright)",
                s.name(),
                d.name(),
                d.name()
            ));
            d
        }
        (None, Some(s), None) => {
            up.source = "screen";
            up.warning = Some(format!(
                "the up axis {} comes from POINT:Y_SCREEN; no head/pelvis and foot markers were found to confirm it",
                s.name()
            ));
            s
        }
        (None, None, Some((d, _))) => {
            up.source = "data";
            d
        }
        (None, None, None) => {
            up.warning = Some("no POINT:Y_SCREEN and no head/pelvis and foot markers: +Z is assumed to be up; set the up axis if it is not".into());
            Axis { index: 2, sign: 1 }
        }
    };
    up.axis = chosen.name();
    up
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screen_data_and_user_evidence_are_combined_with_warnings() {
        let z = Axis::parse("+Z").unwrap();
        let y = Axis::parse("-y").unwrap();
        assert_eq!(y, Axis { index: 1, sign: -1 });
        assert_eq!(Axis::parse("W"), None);
        let agree = decide_up(None, Some("+Z"), Some((z, 1.2)));
        assert_eq!(
            (agree.axis.as_str(), agree.source, agree.warning.is_none()),
            ("+Z", "screen", true)
        );
        let disagree = decide_up(None, Some("+Z"), Some((y, 1.2)));
        assert_eq!((disagree.axis.as_str(), disagree.source), ("-Y", "data"));
        assert!(disagree.warning.unwrap().contains("POINT:Y_SCREEN says +Z"));
        let user = decide_up(Some(z), Some("+Z"), Some((y, 1.2)));
        assert_eq!((user.axis.as_str(), user.source), ("+Z", "user"));
        assert!(user.warning.is_some());
        let nothing = decide_up(None, None, None);
        assert_eq!((nothing.axis.as_str(), nothing.source), ("+Z", "default"));
        assert!(nothing.warning.unwrap().contains("assumed"));
    }

    #[test]
    fn the_data_axis_is_where_the_head_is_above_the_feet() {
        let labels: Vec<String> = ["LFHD", "RASI", "LHEE", "RTOE", "LKNE"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        // Y is up (negative): head at y = −1.7, pelvis −1.0, feet −0.05; x walks forward.
        let pos = |f: usize, p: usize| {
            let x = f as f64 * 0.01;
            Some(match p {
                0 => [x, -1.7, 0.1],
                1 => [x, -1.0, 0.1],
                2 | 3 => [x + 0.1, -0.05, 0.1],
                _ => [x, -0.5, 0.1],
            })
        };
        let (axis, sep) = up_from_data(&labels, &[], 200, 100.0, pos).unwrap();
        assert_eq!(axis.name(), "-Y");
        assert!((sep - 1.3).abs() < 1e-9);
        // Without foot markers there is no evidence.
        let none = up_from_data(&labels[..2], &[], 200, 100.0, pos);
        assert!(none.is_none());
    }
}
