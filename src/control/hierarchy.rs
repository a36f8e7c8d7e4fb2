//! Marker priority levels by the seed paper's rule: level 1 holds the markers of the root and
//! of the leaf segments (the last segment with markers on each chain); the markers of the
//! intermediate segments follow, deepest segments first, each in the first level where it is
//! independent of every marker already there on another segment — two markers are
//! independent when at least three degrees of freedom separate their segments. Markers on
//! the same segment share its level. For the paper's 22-marker set on the paper model this
//! yields its Table 1 (`tests::the_papers_table_1`).
//!
//! The default model's automatic hierarchy is [`LevelRule::RootFirst`] instead: the root's
//! markers first, every other marker in one level in its null space (docs/decisions.md,
//! "Session 17: the root first, then every marker": the leaves' priority forced their
//! markers' errors onto the segments between, on every trial measured).

use crate::model::Model;
use serde::{Deserialize, Serialize};

/// Marker names per level, level 1 first (the JSON form a user may supply).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hierarchy {
    /// Levels of marker names.
    pub levels: Vec<Vec<String>>,
}

/// How the automatic hierarchy is made from the model and the marker set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LevelRule {
    /// The seed paper's rule ([`assign_levels`]): the root and the leaves first, then the
    /// intermediate segments, deepest first, by independence.
    Paper,
    /// The root's markers first, then every other marker in one level
    /// ([`root_first_levels`]).
    RootFirst,
}

impl LevelRule {
    /// The rule named `paper` or `root-first`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Self::Paper),
            "root-first" => Ok(Self::RootFirst),
            _ => Err(format!(
                "levels {s:?}: expected \"root-first\" or \"paper\""
            )),
        }
    }
}

/// Levels by `rule` for the model markers `markers` (indices into the model's markers).
pub fn levels_by_rule(model: &Model, markers: &[usize], rule: LevelRule) -> Vec<Vec<usize>> {
    match rule {
        LevelRule::Paper => assign_levels(model, markers),
        LevelRule::RootFirst => root_first_levels(model, markers),
    }
}

/// The markers on the root body (body 0) in level 1, every other one in level 2, each in
/// the order given; an empty level is left out.
pub fn root_first_levels(model: &Model, markers: &[usize]) -> Vec<Vec<usize>> {
    let (root, rest): (Vec<usize>, Vec<usize>) =
        markers.iter().partition(|&&m| model.marker_body[m] == 0);
    [root, rest].into_iter().filter(|l| !l.is_empty()).collect()
}

/// Degrees of freedom on the tree path between two bodies.
pub fn dofs_between(model: &Model, a: usize, b: usize) -> usize {
    let path = |mut x: usize| {
        let mut v = vec![x];
        while let Some(p) = model.body_parent[x] {
            v.push(p);
            x = p;
        }
        v
    };
    let (pa, pb) = (path(a), path(b));
    let common = pa.iter().find(|x| pb.contains(x)).copied().unwrap_or(0);
    let count = |p: &[usize]| -> usize {
        p.iter()
            .take_while(|&&x| x != common)
            .map(|&x| model.joint_kind[x].sizes().1)
            .sum()
    };
    count(&pa) + count(&pb)
}

fn depth(model: &Model, mut b: usize) -> usize {
    let mut d = 0;
    while let Some(p) = model.body_parent[b] {
        d += 1;
        b = p;
    }
    d
}

/// Assign the model markers listed in `markers` (indices into the model's markers) to levels.
pub fn assign_levels(model: &Model, markers: &[usize]) -> Vec<Vec<usize>> {
    let bodies: Vec<usize> = {
        let mut b: Vec<usize> = markers.iter().map(|&m| model.marker_body[m]).collect();
        b.sort_unstable();
        b.dedup();
        b
    };
    let is_ancestor = |a: usize, mut b: usize| {
        while let Some(p) = model.body_parent[b] {
            if p == a {
                return true;
            }
            b = p;
        }
        false
    };
    let leaf = |b: usize| !bodies.iter().any(|&o| o != b && is_ancestor(b, o));
    let mut levels: Vec<Vec<usize>> = vec![Vec::new()];
    let mut level_of_body: Vec<Option<usize>> = vec![None; model.nbody];
    for &b in &bodies {
        if model.body_parent[b].is_none() || leaf(b) {
            level_of_body[b] = Some(0);
        }
    }
    let mut rest: Vec<usize> = bodies
        .iter()
        .copied()
        .filter(|&b| level_of_body[b].is_none())
        .collect();
    rest.sort_by_key(|&b| std::cmp::Reverse(depth(model, b)));

    for b in rest {
        let mut level = 1;
        loop {
            let clash = bodies.iter().any(|&o| {
                o != b && level_of_body[o] == Some(level) && dofs_between(model, b, o) < 3
            });
            if !clash {
                break;
            }
            level += 1;
        }
        level_of_body[b] = Some(level);
    }
    for &m in markers {
        let l = level_of_body[model.marker_body[m]].unwrap_or(0);
        if levels.len() <= l {
            levels.resize(l + 1, Vec::new());
        }
        levels[l].push(m);
    }
    levels.retain(|l| !l.is_empty());
    levels
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::default::{generic, Subject, Variant};
    use crate::model::MarkerDesc;

    #[test]
    fn root_first_puts_the_pelvis_markers_above_all_others() {
        let m = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
        let all: Vec<usize> = (0..m.marker_name.len()).collect();
        let levels = levels_by_rule(&m, &all, LevelRule::RootFirst);
        assert_eq!(levels.len(), 2);
        let names =
            |l: &[usize]| -> Vec<&str> { l.iter().map(|&i| m.marker_name[i].as_str()).collect() };
        for name in ["LASI", "RASI", "LPSI", "RPSI"] {
            assert!(names(&levels[0]).contains(&name), "{name} not in level 1");
        }
        assert!(levels[0].iter().all(|&i| m.marker_body[i] == 0));
        assert!(levels[1].iter().all(|&i| m.marker_body[i] != 0));
        assert_eq!(levels[0].len() + levels[1].len(), all.len());
        // Without a marker on the root: one level.
        let off_root: Vec<usize> = levels[1].clone();
        assert_eq!(root_first_levels(&m, &off_root), vec![off_root.clone()]);
        assert_eq!(
            levels_by_rule(&m, &all, LevelRule::Paper),
            assign_levels(&m, &all)
        );
        assert_eq!(LevelRule::parse("root-first"), Ok(LevelRule::RootFirst));
        assert!(LevelRule::parse("leaves").is_err());
    }

    #[test]
    fn the_papers_table_1() {
        // The paper's 22 markers on the paper model: hand and knuckle on the hand, MT5 on the
        // toes, calcaneus on the calcaneus, acromion, C7 and CLAV on the torso.
        let mut d = generic(Variant::Paper, &Subject::default());
        d.markers.clear();
        let mut add = |name: &str, body: &str| {
            d.markers.push(MarkerDesc {
                name: name.into(),
                body: body.into(),
                pos: [0.0, 0.0, 0.0],
            })
        };
        add("RASI", "pelvis");
        add("LASI", "pelvis");
        add("C7", "torso");
        add("CLAV", "torso");
        for s in ["l", "r"] {
            add(&format!("{s} hand"), &format!("hand_{s}"));
            add(&format!("{s} knuckle"), &format!("hand_{s}"));
            add(&format!("{s} MT5"), &format!("toes_{s}"));
            add(&format!("{s} acromion"), "torso");
            add(&format!("{s} thigh"), &format!("femur_{s}"));
            add(&format!("{s} forearm"), &format!("radius_{s}"));
            add(&format!("{s} calcaneus"), &format!("calcaneus_{s}"));
            add(&format!("{s} upper arm"), &format!("humerus_{s}"));
            add(&format!("{s} tibia"), &format!("tibia_{s}"));
        }
        let m = Model::build(&d).unwrap();
        let all: Vec<usize> = (0..m.marker_name.len()).collect();
        let levels = assign_levels(&m, &all);
        let names = |l: &[usize]| {
            let mut v: Vec<String> = l.iter().map(|&i| m.marker_name[i].clone()).collect();
            v.sort();
            v
        };
        let sorted = |v: &[&str]| {
            let mut v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
            v.sort();
            v
        };
        assert_eq!(levels.len(), 3);
        assert_eq!(
            names(&levels[0]),
            sorted(&[
                "RASI",
                "LASI",
                "l hand",
                "r hand",
                "l MT5",
                "r MT5",
                "l knuckle",
                "r knuckle"
            ])
        );
        assert_eq!(
            names(&levels[1]),
            sorted(&[
                "C7",
                "CLAV",
                "l acromion",
                "r acromion",
                "l thigh",
                "r thigh",
                "l forearm",
                "r forearm",
                "l calcaneus",
                "r calcaneus"
            ])
        );
        assert_eq!(
            names(&levels[2]),
            sorted(&["l upper arm", "r upper arm", "l tibia", "r tibia"])
        );
    }
}
