//! Writing C3D files: Intel processor, float storage, one parameter section.
//!
//! The POINT, ANALOG and TRIAL parameters that describe the data are generated from the
//! [`C3d`]'s points and analog blocks; every other parameter (FORCE_PLATFORM, EVENT, SUBJECTS,
//! …) is copied from [`C3d::parameters`], so a file read and written again reads back the
//! same points, residuals, analog values, force platforms, events and subject.

use super::parameters::{char_data, ParamData, Parameters};
use super::processor::Processor;
use super::{Analog, C3d, C3dError, Points, Subject};

const BLOCK: usize = 512;
const P: Processor = Processor::Intel;

/// Parameters the writer derives from the data and therefore does not copy.
fn is_generated(group: &str, name: &str) -> bool {
    let g = group.to_ascii_uppercase();
    let n = name.to_ascii_uppercase();
    let base = n.trim_end_matches(|c: char| c.is_ascii_digit());
    match g.as_str() {
        "POINT" => {
            matches!(
                n.as_str(),
                "USED"
                    | "SCALE"
                    | "RATE"
                    | "DATA_START"
                    | "FRAMES"
                    | "UNITS"
                    | "X_SCREEN"
                    | "Y_SCREEN"
            ) || matches!(base, "LABELS" | "DESCRIPTIONS")
        }
        "ANALOG" => {
            matches!(
                n.as_str(),
                "USED" | "RATE" | "SCALE" | "OFFSET" | "GEN_SCALE" | "FORMAT"
            ) || matches!(base, "LABELS" | "DESCRIPTIONS" | "UNITS")
        }
        "TRIAL" => matches!(n.as_str(), "ACTUAL_START_FIELD" | "ACTUAL_END_FIELD"),
        "EVENT" => {
            matches!(n.as_str(), "USED" | "TIMES")
                || matches!(base, "LABELS" | "CONTEXTS" | "SUBJECTS" | "DESCRIPTIONS")
        }
        _ => false,
    }
}

fn invalid(msg: impl Into<String>) -> C3dError {
    C3dError::Invalid(msg.into())
}

/// `base`, `base2`, … holding at most 255 strings each.
fn set_string_list(params: &mut Parameters, group: &str, base: &str, values: &[String]) {
    let chunks: Vec<&[String]> = if values.is_empty() {
        vec![&[]]
    } else {
        values.chunks(255).collect()
    };
    for (k, chunk) in chunks.iter().enumerate() {
        let name = if k == 0 {
            base.to_string()
        } else {
            format!("{base}{}", k + 1)
        };
        let (dims, data) = char_data(chunk);
        params.set(group, &name, dims, data);
    }
}

fn u16_word(v: usize, what: &str) -> Result<i16, C3dError> {
    u16::try_from(v)
        .map(|u| u as i16)
        .map_err(|_| invalid(format!("{what} is {v}; a C3D file holds at most 65535")))
}

impl C3d {
    /// A C3D description of synthesised or edited data: the given points and analog channels,
    /// with no other parameters (add them to `parameters` before writing if needed).
    pub fn new(points: Points, analog: Analog) -> Self {
        C3d {
            processor: P,
            parameters: Parameters::default(),
            points,
            analog,
            force_platforms: Vec::new(),
            events: Vec::new(),
            subject: Subject::default(),
            warnings: Vec::new(),
        }
    }
}

/// Build the parameter set for writing (generated data parameters + copied others) and the
/// number of parameter blocks it needs, given the block where the data starts.
fn parameters_for(c: &C3d, data_start_block: usize) -> Result<Parameters, C3dError> {
    let pts = &c.points;
    let an = &c.analog;
    let mut params = Parameters::default();
    // Keep the group order of the source: POINT and ANALOG first, then the rest.
    for g in ["POINT", "ANALOG"] {
        params.set(g, "USED", vec![], ParamData::Int(vec![0]));
    }
    for src in &c.parameters.params {
        if src.group.is_empty() || is_generated(&src.group, &src.name) {
            continue;
        }
        if params.get(&src.group, &src.name).is_some() {
            continue; // duplicated in the source: the first one is the one readers use
        }
        params.set(&src.group, &src.name, src.dims.clone(), src.data.clone());
        if let Some(p) = params.params.last_mut() {
            p.description = src.description.clone();
            p.locked = src.locked;
        }
    }
    for g in &mut params.groups {
        if let Some(src) = c
            .parameters
            .groups
            .iter()
            .find(|s| s.name.eq_ignore_ascii_case(&g.name))
        {
            g.description = src.description.clone();
        }
    }
    let n = pts.count();
    params.set(
        "POINT",
        "USED",
        vec![],
        ParamData::Int(vec![u16_word(n, "POINT:USED")?]),
    );
    let scale = -pts.scale.abs();
    params.set("POINT", "SCALE", vec![], ParamData::Float(vec![scale]));
    params.set(
        "POINT",
        "RATE",
        vec![],
        ParamData::Float(vec![pts.rate as f32]),
    );
    params.set(
        "POINT",
        "DATA_START",
        vec![],
        ParamData::Int(vec![u16_word(data_start_block, "POINT:DATA_START")?]),
    );
    let frames_word = u16::try_from(pts.frames).unwrap_or(u16::MAX) as i16;
    params.set("POINT", "FRAMES", vec![], ParamData::Int(vec![frames_word]));
    let (d, v) = char_data(std::slice::from_ref(&pts.units));
    params.set("POINT", "UNITS", vec![d[0]], v);
    set_string_list(&mut params, "POINT", "LABELS", &pts.labels);
    set_string_list(&mut params, "POINT", "DESCRIPTIONS", &pts.descriptions);
    let ch = an.count();
    params.set(
        "ANALOG",
        "USED",
        vec![],
        ParamData::Int(vec![u16_word(ch, "ANALOG:USED")?]),
    );
    params.set(
        "ANALOG",
        "RATE",
        vec![],
        ParamData::Float(vec![an.rate as f32]),
    );
    params.set("ANALOG", "GEN_SCALE", vec![], ParamData::Float(vec![1.0]));
    params.set("ANALOG", "SCALE", vec![ch], ParamData::Float(vec![1.0; ch]));
    params.set("ANALOG", "OFFSET", vec![ch], ParamData::Int(vec![0; ch]));
    set_string_list(&mut params, "ANALOG", "LABELS", &an.labels);
    set_string_list(&mut params, "ANALOG", "DESCRIPTIONS", &an.descriptions);
    set_string_list(&mut params, "ANALOG", "UNITS", &an.units);
    for (name, axis) in [("X_SCREEN", &pts.x_screen), ("Y_SCREEN", &pts.y_screen)] {
        if let Some(axis) = axis {
            let (d, v) = char_data(std::slice::from_ref(axis));
            params.set("POINT", name, vec![d[0]], v);
        }
    }
    if !c.events.is_empty() {
        let ev = &c.events;
        params.set(
            "EVENT",
            "USED",
            vec![],
            ParamData::Int(vec![u16_word(ev.len(), "EVENT:USED")?]),
        );
        let mut times = Vec::with_capacity(2 * ev.len());
        for e in ev {
            let minutes = (e.time / 60.0).floor();
            times.push(minutes as f32);
            times.push((e.time - 60.0 * minutes) as f32);
        }
        params.set("EVENT", "TIMES", vec![2, ev.len()], ParamData::Float(times));
        let column =
            |f: fn(&super::Event) -> &String| ev.iter().map(|e| f(e).clone()).collect::<Vec<_>>();
        set_string_list(&mut params, "EVENT", "LABELS", &column(|e| &e.label));
        set_string_list(&mut params, "EVENT", "CONTEXTS", &column(|e| &e.context));
        set_string_list(&mut params, "EVENT", "SUBJECTS", &column(|e| &e.subject));
        set_string_list(
            &mut params,
            "EVENT",
            "DESCRIPTIONS",
            &column(|e| &e.description),
        );
    }
    let first = u64::from(pts.first_frame);
    let last = first + pts.frames as u64 - u64::from(pts.frames > 0);
    if last > 65535 {
        let words =
            |v: u64| ParamData::Int(vec![(v & 0xffff) as u16 as i16, (v >> 16) as u16 as i16]);
        params.set("TRIAL", "ACTUAL_START_FIELD", vec![2], words(first));
        params.set("TRIAL", "ACTUAL_END_FIELD", vec![2], words(last));
    }
    Ok(params)
}

fn encode_parameters(params: &Parameters) -> Result<Vec<u8>, C3dError> {
    let mut out = vec![1u8, 0x50, 0, P.code()];
    let name_bytes = |s: &str, what: &str| -> Result<Vec<u8>, C3dError> {
        let b = s.as_bytes().to_vec();
        if b.is_empty() || b.len() > 127 {
            return Err(invalid(format!(
                "{what} name '{s}' must have 1 to 127 bytes"
            )));
        }
        Ok(b)
    };
    let desc_bytes = |s: &str| -> Vec<u8> { s.as_bytes().iter().take(255).copied().collect() };
    let mut records: Vec<Vec<u8>> = Vec::new();
    for g in &params.groups {
        let name = name_bytes(&g.name, "group")?;
        let desc = desc_bytes(&g.description);
        let mut r = vec![name.len() as u8, (-(g.id as i8)) as u8];
        r.extend(&name);
        let body = 1 + desc.len();
        r.extend(P.i16_bytes((2 + body) as i16));
        r.push(desc.len() as u8);
        r.extend(desc);
        records.push(r);
    }
    for p in &params.params {
        let name = name_bytes(&p.name, "parameter")?;
        let desc = desc_bytes(&p.description);
        let mut body = vec![p.data.type_code() as u8, p.dims.len() as u8];
        if p.dims.len() > 7 || p.dims.iter().any(|&d| d > 255) {
            return Err(invalid(format!(
                "parameter {}: dimensions {:?} exceed 255",
                p.qualified_name(),
                p.dims
            )));
        }
        body.extend(p.dims.iter().map(|&d| d as u8));
        match &p.data {
            ParamData::Char(v) | ParamData::Byte(v) => body.extend(v),
            ParamData::Int(v) => v.iter().for_each(|&x| body.extend(P.i16_bytes(x))),
            ParamData::Float(v) => v.iter().for_each(|&x| body.extend(P.f32_bytes(x))),
        }
        body.push(desc.len() as u8);
        body.extend(desc);
        let next = i16::try_from(2 + body.len()).map_err(|_| {
            invalid(format!(
                "parameter {} is too large for one record",
                p.qualified_name()
            ))
        })?;
        let flag = if p.locked {
            -(name.len() as i8)
        } else {
            name.len() as i8
        };
        let mut r = vec![flag as u8, p.group_id];
        r.extend(&name);
        r.extend(P.i16_bytes(next));
        r.extend(body);
        records.push(r);
    }
    let last = records.len().saturating_sub(1);
    for (i, mut r) in records.into_iter().enumerate() {
        if i == last {
            // The last record's pointer is 0: the end of the chain.
            let at = 2 + usize::from((r[0] as i8).unsigned_abs());
            r[at] = 0;
            r[at + 1] = 0;
        }
        out.extend(r);
    }
    let blocks = out.len().div_ceil(BLOCK);
    if blocks > 255 {
        return Err(invalid("the parameter section needs more than 255 blocks"));
    }
    out[2] = blocks as u8;
    out.resize(blocks * BLOCK, 0);
    Ok(out)
}

/// Write a C3D file (Intel, float storage). Fails with a message when the data cannot be
/// represented (more than 65535 points, names longer than 127 bytes, mismatched sizes).
pub fn write(c: &C3d) -> Result<Vec<u8>, C3dError> {
    let pts = &c.points;
    let an = &c.analog;
    let n = pts.count();
    let samples = pts
        .frames
        .checked_mul(n)
        .ok_or_else(|| invalid("too many point samples"))?;
    if pts.xyz.len() != samples || pts.residual.len() != samples || pts.cameras.len() != samples {
        return Err(invalid(format!(
            "points: {} frames × {n} points need {samples} samples, got {} coordinates, {} residuals, {} camera masks",
            pts.frames,
            pts.xyz.len(),
            pts.residual.len(),
            pts.cameras.len()
        )));
    }
    if !(pts.rate.is_finite() && pts.rate > 0.0) {
        return Err(invalid(format!(
            "points: the frame rate {} Hz must be positive",
            pts.rate
        )));
    }
    if pts.descriptions.len() > n {
        return Err(invalid("points: more descriptions than labels"));
    }
    let ch = an.count();
    let analog_per_frame = ch * an.samples_per_frame;
    if an.values.len() != pts.frames * analog_per_frame {
        return Err(invalid(format!(
            "analog: {} frames × {} samples × {ch} channels need {} values, got {}",
            pts.frames,
            an.samples_per_frame,
            pts.frames * analog_per_frame,
            an.values.len()
        )));
    }
    let scale = if pts.scale.is_finite() && pts.scale != 0.0 {
        pts.scale.abs()
    } else {
        1.0
    };
    // The parameter section's size does not depend on DATA_START's value: encode twice.
    let probe = encode_parameters(&parameters_for(c, 2)?)?;
    let data_start_block = 2 + probe.len() / BLOCK;
    let params = encode_parameters(&parameters_for(c, data_start_block)?)?;

    let mut out = vec![0u8; BLOCK];
    out[0] = 2;
    out[1] = 0x50;
    let mut put_word = |word: usize, v: i16| {
        let b = P.i16_bytes(v);
        out[(word - 1) * 2] = b[0];
        out[(word - 1) * 2 + 1] = b[1];
    };
    put_word(2, u16_word(n, "the number of points")?);
    put_word(
        3,
        u16_word(analog_per_frame, "the analog values per frame")?,
    );
    put_word(4, u16::try_from(pts.first_frame).unwrap_or(u16::MAX) as i16);
    let last = (u64::from(pts.first_frame) + pts.frames as u64).saturating_sub(1);
    put_word(5, u16::try_from(last).unwrap_or(u16::MAX) as i16);
    put_word(6, 10);
    put_word(9, u16_word(data_start_block, "the data start block")?);
    put_word(
        10,
        u16_word(an.samples_per_frame, "the analog samples per frame")?,
    );
    put_word(150, 12345);
    let fb = P.f32_bytes(-scale);
    out[12..16].copy_from_slice(&fb);
    out[20..24].copy_from_slice(&P.f32_bytes(pts.rate as f32));
    out.extend(params);

    let mut data = Vec::with_capacity(pts.frames * (16 * n + 4 * analog_per_frame));
    for f in 0..pts.frames {
        for p in 0..n {
            let i = f * n + p;
            for v in pts.xyz[i] {
                data.extend(P.f32_bytes(v));
            }
            let word = if pts.residual[i] < 0.0 {
                -1.0f32
            } else {
                let r = (pts.residual[i] / scale).round().clamp(0.0, 255.0) as i32;
                f32::from((i32::from(pts.cameras[i] & 0x7f) << 8 | r) as i16)
            };
            data.extend(P.f32_bytes(word));
        }
        for v in &an.values[f * analog_per_frame..(f + 1) * analog_per_frame] {
            data.extend(P.f32_bytes(*v));
        }
    }
    out.extend(data);
    out.resize(out.len().div_ceil(BLOCK) * BLOCK, 0);
    Ok(out)
}
