//! Force platforms (FORCE_PLATFORM group, TYPE 1–4): ground reaction force, centre of pressure
//! and free moment in the lab frame, in SI units.

use super::parameters::Parameters;
use super::{length_unit_to_metres, Analog, C3d, C3dError, Points};
use serde::Serialize;

/// One force platform as the file describes it, lengths converted to metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForcePlatform {
    /// FORCE_PLATFORM:TYPE (1: Fx Fy Fz Px Py Tz; 2: Fx Fy Fz Mx My Mz; 3: Kistler 8
    /// channels; 4: type 2 with a 6 × 6 calibration matrix).
    pub kind: i64,
    /// The four surface corners in the lab frame (m), numbered as the C3D manual does: corner 1
    /// in the plate's (+x, +y) quadrant, then (−x, +y), (−x, −y), (+x, −y).
    pub corners: [[f64; 3]; 4],
    /// FORCE_PLATFORM:ORIGIN in the plate frame (m): for types 1, 2 and 4 the vector from the
    /// transducer origin to the surface centre (stored z ≤ 0; files with z > 0 are negated, as
    /// ezc3d and BTK do); for type 3 the Kistler sensor offsets (a, b, az0).
    pub origin: [f64; 3],
    /// Analog channel indices (0-based) of the plate's outputs, in TYPE order.
    pub channels: Vec<usize>,
    /// FORCE_PLATFORM:CAL_MATRIX for this plate (type 4), row-major.
    pub cal_matrix: Option<[[f64; 6]; 6]>,
    /// FORCE_PLATFORM:ZERO: the 1-based frame range whose mean is each channel's baseline,
    /// subtracted before use; `None` when the file asks for no correction (e.g. `[1, 0]`).
    pub zero_frames: Option<(usize, usize)>,
}

/// A platform's outputs per analog sample, in the lab frame and SI units.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlatformData {
    /// Analog sample rate (Hz).
    pub rate: f64,
    /// Ground reaction force (N): the plate's channels rotated into the lab frame. Plates store
    /// the reaction on the subject (upward while stepped on), as ezc3d and BTK read them.
    pub force: Vec<[f64; 3]>,
    /// Moment about the surface centre (N·m), same convention as `force`.
    pub moment: Vec<[f64; 3]>,
    /// Centre of pressure on the surface (m); NaN while the normal force is below `min_force`.
    pub cop: Vec<[f64; 3]>,
    /// Free moment about the plate normal (N·m, plate z); NaN like `cop`.
    pub free_moment: Vec<f64>,
    /// What was assumed (e.g. moment channels labelled N·m that hold N·mm).
    pub warnings: Vec<String>,
}

/// Normal force (N) below which the centre of pressure is undefined (reported as NaN).
pub const MIN_FORCE_FOR_COP: f64 = 10.0;

type V3 = [f64; 3];
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: V3) -> Option<V3> {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    (n > 1e-12 && n.is_finite()).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

fn moment_unit_to_newton_metres(unit: &str) -> f64 {
    let u: String = unit
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect::<String>()
        .to_ascii_lowercase();
    // "Nmm", "N.mm", "ntmm" (old AMASS files), "N m", "Nm", …
    if u.ends_with("mm") {
        1e-3
    } else if u.ends_with("cm") {
        1e-2
    } else {
        1.0
    }
}

/// Read the FORCE_PLATFORM group. Plates whose description is incomplete are skipped with a
/// warning rather than making the whole file unreadable.
pub(crate) fn read_force_platforms(
    params: &Parameters,
    points: &Points,
    analog: &Analog,
    warnings: &mut Vec<String>,
) -> Result<Vec<ForcePlatform>, C3dError> {
    let Some(used) = params
        .get("FORCE_PLATFORM", "USED")
        .and_then(|p| p.uints().first().copied().flatten())
    else {
        return Ok(Vec::new());
    };
    let used = used as usize;
    if used == 0 {
        return Ok(Vec::new());
    }
    let Some(to_m) = length_unit_to_metres(&points.units) else {
        warnings.push(format!(
            "force platforms ignored: POINT:UNITS '{}' is not a known length unit",
            points.units
        ));
        return Ok(Vec::new());
    };
    let floats = |name: &str| {
        params
            .get("FORCE_PLATFORM", name)
            .map(|p| p.floats())
            .unwrap_or_default()
    };
    let types = params
        .get("FORCE_PLATFORM", "TYPE")
        .map(|p| p.ints())
        .unwrap_or_default();
    let corners = floats("CORNERS");
    let origins = floats("ORIGIN");
    let channel_param = params.get("FORCE_PLATFORM", "CHANNEL");
    let per_plate = channel_param
        .and_then(|p| p.dims.first().copied())
        .unwrap_or(6);
    let channel_ints = channel_param.map(|p| p.ints()).unwrap_or_default();
    let cal = params.get("FORCE_PLATFORM", "CAL_MATRIX");
    let zero_frames = params
        .get("FORCE_PLATFORM", "ZERO")
        .map(|p| p.ints())
        .and_then(|z| match z.as_slice() {
            [a, b, ..] if *b >= 1 && *b >= *a && *a >= 0 => {
                let first = (*a).max(1) as usize;
                let last = (*b as usize).min(points.frames);
                (first <= last).then_some((first, last))
            }
            _ => None,
        });
    let mut out = Vec::new();
    for i in 0..used {
        let skip = |why: String, warnings: &mut Vec<String>| {
            warnings.push(format!("force platform {}: {why}; it is skipped", i + 1));
        };
        let Some(&kind) = types.get(i) else {
            skip("FORCE_PLATFORM:TYPE has no entry".into(), warnings);
            continue;
        };
        let n_channels = match kind {
            1 | 2 | 4 => 6,
            3 => 8,
            other => {
                skip(format!("TYPE {other} is not supported (1–4 are)"), warnings);
                continue;
            }
        };
        let Some(c) = corners.get(12 * i..12 * i + 12) else {
            skip("FORCE_PLATFORM:CORNERS has no entry".into(), warnings);
            continue;
        };
        let mut cs = [[0.0; 3]; 4];
        for (k, corner) in cs.iter_mut().enumerate() {
            *corner = [c[3 * k] * to_m, c[3 * k + 1] * to_m, c[3 * k + 2] * to_m];
        }
        let mut origin = match origins.get(3 * i..3 * i + 3) {
            Some(o) => [o[0] * to_m, o[1] * to_m, o[2] * to_m],
            None => [0.0; 3],
        };
        if kind != 3 && origin[2] > 0.0 {
            origin = [-origin[0], -origin[1], -origin[2]];
        }
        if kind == 3 && origin[2] > 0.0 {
            origin[2] = -origin[2];
        }
        if kind == 1 {
            origin[0] = 0.0;
            origin[1] = 0.0;
        }
        let Some(chs) = channel_ints.get(per_plate * i..per_plate * i + n_channels) else {
            skip(
                format!("FORCE_PLATFORM:CHANNEL does not list its {n_channels} channels"),
                warnings,
            );
            continue;
        };
        if per_plate < n_channels {
            skip(
                format!(
                    "FORCE_PLATFORM:CHANNEL has {per_plate} rows, TYPE {kind} needs {n_channels}"
                ),
                warnings,
            );
            continue;
        }
        if let Some(bad) = chs.iter().find(|&&c| c < 1 || c as usize > analog.count()) {
            skip(
                format!(
                    "channel {bad} is not one of the {} analog channels",
                    analog.count()
                ),
                warnings,
            );
            continue;
        }
        let channels: Vec<usize> = chs.iter().map(|&c| c as usize - 1).collect();
        let cal_matrix = cal.and_then(|p| {
            if p.dims.len() < 2 || p.dims[0] < 6 || p.dims[1] < 6 {
                return None;
            }
            let v = p.floats();
            let stride = p.dims[0] * p.dims[1];
            let block = v.get(stride * i..stride * i + stride)?;
            if block.iter().all(|&x| x == 0.0) {
                return None;
            }
            let mut m = [[0.0; 6]; 6];
            for (r, row) in m.iter_mut().enumerate() {
                for (c, x) in row.iter_mut().enumerate() {
                    *x = block[c * p.dims[0] + r];
                }
            }
            Some(m)
        });
        if kind == 4 && cal_matrix.is_none() {
            skip("TYPE 4 needs FORCE_PLATFORM:CAL_MATRIX".into(), warnings);
            continue;
        }
        out.push(ForcePlatform {
            kind,
            corners: cs,
            origin,
            channels,
            cal_matrix,
            zero_frames,
        });
    }
    Ok(out)
}

impl ForcePlatform {
    /// Rotation lab-from-plate (columns: plate x, y, z in the lab) and the surface centre.
    fn frame(&self) -> Result<([V3; 3], V3), C3dError> {
        let c = &self.corners;
        let bad = || C3dError::Invalid("force platform corners are degenerate".into());
        let x = unit(sub(c[0], c[1])).ok_or_else(bad)?;
        let y0 = sub(c[0], c[3]);
        let z = unit(cross(x, y0)).ok_or_else(bad)?;
        let y = cross(z, x);
        let mut centre = [0.0; 3];
        for corner in c {
            for k in 0..3 {
                centre[k] += corner[k] / 4.0;
            }
        }
        Ok(([x, y, z], centre))
    }
}

impl C3d {
    /// Force, moment, centre of pressure and free moment of force platform `index` per analog
    /// sample, in the lab frame and SI units.
    ///
    /// Old files label moment channels "Nm" while storing N·mm; when the centre of pressure
    /// computed with the declared units falls outside the plate for most loaded samples and
    /// N·mm puts it inside, N·mm is used and `warnings` says so.
    pub fn force_platform_data(&self, index: usize) -> Result<PlatformData, C3dError> {
        let fp = self.force_platforms.get(index).ok_or_else(|| {
            C3dError::Invalid(format!(
                "force platform {} does not exist ({} described)",
                index + 1,
                self.force_platforms.len()
            ))
        })?;
        let declared = self.platform_outputs(fp, None)?;
        if fp.kind == 3 || fp.kind == 1 {
            return Ok(declared);
        }
        let (inside, loaded) = cop_inside(fp, &declared);
        if loaded > 0 && inside * 2 < loaded {
            let mut rescaled = self.platform_outputs(fp, Some(1e-3))?;
            let (inside_mm, _) = cop_inside(fp, &rescaled);
            if inside_mm * 10 >= loaded * 9 {
                rescaled.warnings.push(format!(
                    "force platform {}: its moment channels are labelled N·m but only N·mm puts the centre of pressure on the plate ({inside} of {loaded} loaded samples inside with N·m, {inside_mm} with N·mm); N·mm is used",
                    index + 1
                ));
                return Ok(rescaled);
            }
        }
        Ok(declared)
    }

    fn platform_outputs(
        &self,
        fp: &ForcePlatform,
        moment_scale: Option<f64>,
    ) -> Result<PlatformData, C3dError> {
        let ([ax, ay, az], centre) = fp.frame()?;
        let to_lab = |v: V3| -> V3 {
            [
                ax[0] * v[0] + ay[0] * v[1] + az[0] * v[2],
                ax[1] * v[0] + ay[1] * v[1] + az[1] * v[2],
                ax[2] * v[0] + ay[2] * v[1] + az[2] * v[2],
            ]
        };
        let to_m = length_unit_to_metres(&self.points.units).unwrap_or(1e-3);
        let units = &self.analog.units;
        let unit_of = |k: usize| units.get(fp.channels[k]).map(String::as_str).unwrap_or("");
        let n = self.analog.samples();
        let nc = self.analog.count();
        let spf = self.analog.samples_per_frame;
        let baseline: Vec<f64> = fp
            .channels
            .iter()
            .map(|&c| match fp.zero_frames {
                Some((a, b)) if spf > 0 => {
                    let range = (a - 1) * spf..(b * spf).min(n);
                    let count = range.len().max(1) as f64;
                    range
                        .map(|s| f64::from(self.analog.values[s * nc + c]))
                        .sum::<f64>()
                        / count
                }
                _ => 0.0,
            })
            .collect();
        let mut out = PlatformData {
            rate: self.analog.rate,
            force: Vec::with_capacity(n),
            moment: Vec::with_capacity(n),
            cop: Vec::with_capacity(n),
            free_moment: Vec::with_capacity(n),
            warnings: Vec::new(),
        };
        for s in 0..n {
            let ch =
                |k: usize| f64::from(self.analog.values[s * nc + fp.channels[k]]) - baseline[k];
            // Load on the plate in the plate frame (N, N·m about the surface centre) and,
            // for type 1, the centre of pressure it reports.
            let (f, m_c, cop_given): (V3, V3, Option<(V3, f64)>) = match fp.kind {
                1 => {
                    let len_scale = length_unit_to_metres(unit_of(3)).unwrap_or(to_m);
                    let f = [ch(0), ch(1), ch(2)];
                    let cop = [ch(3) * len_scale, ch(4) * len_scale, 0.0];
                    let tz = ch(5) * moment_unit_to_newton_metres(unit_of(5));
                    let m = cross(cop, f);
                    (f, [m[0], m[1], m[2] + tz], Some((cop, tz)))
                }
                3 => {
                    let [a, b, az0] = fp.origin;
                    let f = [ch(0) + ch(1), ch(2) + ch(3), ch(4) + ch(5) + ch(6) + ch(7)];
                    let m = [
                        b * (ch(4) + ch(5) - ch(6) - ch(7)),
                        a * (-ch(4) + ch(5) + ch(6) - ch(7)),
                        b * (-ch(0) + ch(1)) + a * (ch(2) - ch(3)),
                    ];
                    let shift = cross(f, [0.0, 0.0, az0]);
                    (f, [m[0] + shift[0], m[1] + shift[1], m[2] + shift[2]], None)
                }
                _ => {
                    let mut raw = [ch(0), ch(1), ch(2), ch(3), ch(4), ch(5)];
                    if let (4, Some(cal)) = (fp.kind, &fp.cal_matrix) {
                        let mut out = [0.0; 6];
                        for (r, o) in out.iter_mut().enumerate() {
                            *o = (0..6).map(|c| cal[r][c] * raw[c]).sum();
                        }
                        raw = out;
                    }
                    let ms = [3, 4, 5].map(|k| {
                        moment_scale.unwrap_or_else(|| moment_unit_to_newton_metres(unit_of(k)))
                    });
                    let f = [raw[0], raw[1], raw[2]];
                    let m = [raw[3] * ms[0], raw[4] * ms[1], raw[5] * ms[2]];
                    let shift = cross(f, fp.origin);
                    (f, [m[0] + shift[0], m[1] + shift[1], m[2] + shift[2]], None)
                }
            };
            let (cop, tz) = match cop_given {
                Some(c) => c,
                None if f[2].abs() >= MIN_FORCE_FOR_COP => {
                    let cop = [-m_c[1] / f[2], m_c[0] / f[2], 0.0];
                    let tz = m_c[2] - (cop[0] * f[1] - cop[1] * f[0]);
                    (cop, tz)
                }
                None => ([f64::NAN; 3], f64::NAN),
            };
            let defined = f[2].abs() >= MIN_FORCE_FOR_COP;
            let fl = to_lab(f);
            let ml = to_lab(m_c);
            out.force.push(fl);
            out.moment.push(ml);
            if defined {
                let cl = to_lab(cop);
                out.cop
                    .push([cl[0] + centre[0], cl[1] + centre[1], cl[2] + centre[2]]);
                out.free_moment.push(tz);
            } else {
                out.cop.push([f64::NAN; 3]);
                out.free_moment.push(f64::NAN);
            }
        }
        Ok(out)
    }
}

/// Samples with a normal force above 50 N, and how many of them have the centre of pressure
/// within 5 cm of the plate's outline (in the plate's surface coordinates).
fn cop_inside(fp: &ForcePlatform, d: &PlatformData) -> (usize, usize) {
    let Ok(([ax, ay, _], centre)) = fp.frame() else {
        return (0, 0);
    };
    let local = |p: V3| {
        let r = sub(p, centre);
        [
            r[0] * ax[0] + r[1] * ax[1] + r[2] * ax[2],
            r[0] * ay[0] + r[1] * ay[1] + r[2] * ay[2],
        ]
    };
    let half = fp.corners.iter().fold([0.0f64; 2], |h, &c| {
        let l = local(c);
        [h[0].max(l[0].abs()), h[1].max(l[1].abs())]
    });
    let normal = |f: &V3| {
        let z = cross(ax, ay);
        (f[0] * z[0] + f[1] * z[1] + f[2] * z[2]).abs()
    };
    let mut loaded = 0;
    let mut inside = 0;
    for (f, c) in d.force.iter().zip(&d.cop) {
        if normal(f) > 50.0 && c[0].is_finite() {
            loaded += 1;
            let l = local(*c);
            if l[0].abs() <= half[0] + 0.05 && l[1].abs() <= half[1] + 0.05 {
                inside += 1;
            }
        }
    }
    (inside, loaded)
}
