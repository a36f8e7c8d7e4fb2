//! Segment inertial parameters of de Leva (1996), "Adjustments to Zatsiorsky–Seluyanov's
//! segment inertia parameters", *J. Biomech.* 29(9):1223–1230, Table 4: mass as a fraction of
//! body mass, centre of mass as a fraction of segment length from the proximal end, radii of
//! gyration as fractions of segment length (sagittal = about the antero-posterior axis,
//! transverse = about the medio-lateral axis, longitudinal = about the long axis), and the
//! mean segment lengths of the reference subjects (male stature 1.741 m, female 1.735 m).

use serde::Serialize;

/// Sex of the anthropometric table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Sex {
    /// de Leva's male table.
    Male,
    /// de Leva's female table.
    Female,
}

/// One segment of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Mass / body mass.
    pub mass: f64,
    /// Centre of mass from the proximal end / length.
    pub com: f64,
    /// Radii of gyration / length: sagittal, transverse, longitudinal.
    pub radii: [f64; 3],
    /// Mean segment length of the reference subjects (m).
    pub length: f64,
}

const fn seg(mass_pct: f64, com_pct: f64, rs: f64, rt: f64, rl: f64, length_mm: f64) -> Segment {
    Segment {
        mass: mass_pct / 100.0,
        com: com_pct / 100.0,
        radii: [rs / 100.0, rt / 100.0, rl / 100.0],
        length: length_mm / 1000.0,
    }
}

/// The segments the model uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// Reference stature (m).
    pub stature: f64,
    /// Head (vertex to mid-gonion).
    pub head: Segment,
    /// Upper trunk (suprasternale to xiphoid).
    pub upper_trunk: Segment,
    /// Middle trunk (xiphoid to omphalion).
    pub middle_trunk: Segment,
    /// Lower trunk (omphalion to mid hip joint centres).
    pub lower_trunk: Segment,
    /// Upper arm (shoulder to elbow joint centre).
    pub upper_arm: Segment,
    /// Forearm (elbow to wrist joint centre).
    pub forearm: Segment,
    /// Hand (wrist joint centre to 3rd metacarpale).
    pub hand: Segment,
    /// Thigh (hip to knee joint centre).
    pub thigh: Segment,
    /// Shank (knee joint centre to lateral malleolus).
    pub shank: Segment,
    /// Foot (heel to toe tip).
    pub foot: Segment,
}

/// de Leva's table for a sex.
pub fn table(sex: Sex) -> Table {
    match sex {
        Sex::Male => Table {
            stature: 1.741,
            head: seg(6.94, 59.76, 36.2, 37.6, 31.2, 203.3),
            upper_trunk: seg(15.96, 29.99, 50.5, 32.0, 46.5, 170.7),
            middle_trunk: seg(16.33, 45.02, 48.2, 38.3, 46.8, 215.5),
            lower_trunk: seg(11.17, 61.15, 61.5, 55.1, 58.7, 145.7),
            upper_arm: seg(2.71, 57.72, 28.5, 26.9, 15.8, 281.7),
            forearm: seg(1.62, 45.74, 27.6, 26.5, 12.1, 268.9),
            hand: seg(0.61, 79.00, 62.8, 51.3, 40.1, 86.2),
            thigh: seg(14.16, 40.95, 32.9, 32.9, 14.9, 422.2),
            shank: seg(4.33, 44.59, 25.5, 24.9, 10.3, 434.0),
            foot: seg(1.37, 44.15, 25.7, 24.5, 12.4, 258.1),
        },
        Sex::Female => Table {
            stature: 1.735,
            head: seg(6.68, 58.94, 33.0, 35.9, 31.8, 200.2),
            upper_trunk: seg(15.45, 20.77, 74.6, 50.2, 71.8, 142.5),
            middle_trunk: seg(14.65, 45.12, 43.3, 35.4, 41.5, 205.3),
            lower_trunk: seg(12.47, 49.20, 43.3, 40.2, 44.4, 181.5),
            upper_arm: seg(2.55, 57.54, 27.8, 26.0, 14.8, 275.1),
            forearm: seg(1.38, 45.59, 26.1, 25.7, 9.4, 264.3),
            hand: seg(0.56, 74.74, 53.1, 45.4, 33.5, 78.0),
            thigh: seg(14.78, 36.12, 36.9, 36.4, 16.2, 368.5),
            shank: seg(4.81, 44.16, 27.1, 26.7, 9.3, 432.3),
            foot: seg(1.29, 40.14, 29.9, 27.9, 13.9, 228.3),
        },
    }
}

impl Table {
    /// Mass fractions of all segments (both sides counted) sum to one.
    pub fn total_mass_fraction(&self) -> f64 {
        self.head.mass
            + self.upper_trunk.mass
            + self.middle_trunk.mass
            + self.lower_trunk.mass
            + 2.0
                * (self.upper_arm.mass
                    + self.forearm.mass
                    + self.hand.mass
                    + self.thigh.mass
                    + self.shank.mass
                    + self.foot.mass)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_fractions_add_up_to_the_whole_body() {
        for sex in [Sex::Male, Sex::Female] {
            let f = table(sex).total_mass_fraction();
            assert!((f - 1.0).abs() < 2e-3, "{sex:?}: {f}");
        }
    }
}
