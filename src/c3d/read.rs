//! Reading a C3D file from bytes: header, parameters, point and analog data, events, subject.

use super::force_platform::read_force_platforms;
use super::parameters::{parse_parameters, trim_c3d, Parameters};
use super::processor::Processor;
use super::{Analog, C3d, C3dError, Event, Points, Storage, Subject};

const BLOCK: usize = 512;

fn truncated(what: &str, offset: usize, needed: usize, file_len: usize) -> C3dError {
    C3dError::Truncated {
        what: what.to_string(),
        offset,
        needed,
        file_len,
    }
}

fn param_err(name: &str, reason: impl Into<String>) -> C3dError {
    C3dError::Parameter {
        name: name.to_string(),
        reason: reason.into(),
    }
}

/// The fields of the 512-byte header this reader uses.
struct Header {
    points: u16,
    analog_per_frame: u16,
    first_frame: u16,
    last_frame: u16,
    scale: f32,
    data_start: u16,
    rate: f32,
    event_count: u16,
    event_times: [f32; 18],
    event_labels: [[u8; 4]; 18],
    has_4char_events: bool,
}

fn read_header(bytes: &[u8], p: Processor) -> Header {
    // Callers guarantee at least one 512-byte block.
    let w = |word: usize| p.u16([bytes[(word - 1) * 2], bytes[(word - 1) * 2 + 1]]);
    let f = |word: usize| {
        let i = (word - 1) * 2;
        p.f32([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]])
    };
    let mut event_times = [0.0f32; 18];
    let mut event_labels = [[0u8; 4]; 18];
    for k in 0..18 {
        event_times[k] = f(153 + 2 * k);
        let at = (199 - 1) * 2 + 4 * k;
        event_labels[k].copy_from_slice(&bytes[at..at + 4]);
    }
    Header {
        points: w(2),
        analog_per_frame: w(3),
        first_frame: w(4),
        last_frame: w(5),
        scale: f(7),
        data_start: w(9),
        rate: f(11),
        has_4char_events: w(150) == 12345,
        event_count: w(151),
        event_times,
        event_labels,
    }
}

/// A count parameter (u16 semantics for 16-bit words), if present and valid.
fn uint_param(params: &Parameters, group: &str, name: &str) -> Option<u64> {
    params.get(group, name)?.uints().first().copied().flatten()
}

fn float_param(params: &Parameters, group: &str, name: &str) -> Option<f64> {
    params.get(group, name)?.floats().first().copied()
}

/// TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD: two 16-bit words, low then high.
fn trial_field(params: &Parameters, name: &str) -> Option<u64> {
    let v = params.get("TRIAL", name)?.uints();
    match v.as_slice() {
        [Some(lo), Some(hi), ..] => Some(lo + (hi << 16)),
        [Some(lo)] => Some(*lo),
        _ => None,
    }
}

/// Read a C3D file from its bytes.
pub fn read(bytes: &[u8]) -> Result<C3d, C3dError> {
    let len = bytes.len();
    let key_ok = bytes.get(1) == Some(&0x50);
    let not_c3d = || {
        C3dError::NotC3d(format!(
            "byte 2 is 0x{:02x}, not the C3D key 0x50",
            bytes.get(1).copied().unwrap_or(0)
        ))
    };
    if len < BLOCK {
        if !key_ok {
            return Err(not_c3d());
        }
        return Err(truncated("the 512-byte header", 0, BLOCK, len));
    }
    let param_block = usize::from(bytes[0]);
    if param_block == 0 {
        return Err(C3dError::NotC3d(
            "byte 1 (the parameter section's block number) is 0".into(),
        ));
    }
    let param_start = (param_block - 1) * BLOCK;
    if param_start + 4 > len {
        if !key_ok {
            return Err(not_c3d());
        }
        return Err(truncated(
            &format!("the parameter section (block {param_block})"),
            param_start,
            4,
            len,
        ));
    }
    let processor = Processor::from_code(bytes[param_start + 3]).ok_or_else(|| {
        if !key_ok {
            return not_c3d();
        }
        C3dError::NotC3d(format!(
            "the processor byte at offset {} is {} (expected 84 Intel, 85 DEC or 86 MIPS)",
            param_start + 3,
            bytes[param_start + 3]
        ))
    })?;
    let mut warnings = Vec::new();
    if !key_ok {
        warnings.push(format!(
            "header byte 2 is 0x{:02x}, not the C3D key 0x50",
            bytes[1]
        ));
    }
    let header = read_header(bytes, processor);
    let declared_blocks = usize::from(bytes[param_start + 2]);
    // The parameter chain ends where the data begins (or, when the data comes first, where the
    // declared block count says); the block count alone is wrong in some files.
    let header_data_start = usize::from(header.data_start).saturating_sub(1) * BLOCK;
    let param_end = if header_data_start > param_start {
        header_data_start.min(len)
    } else if declared_blocks > 0 {
        (param_start + declared_blocks * BLOCK).min(len)
    } else {
        len
    };
    let params = parse_parameters(bytes, param_start, param_end, processor, &mut warnings)?;

    // --- Point block description -------------------------------------------------------
    let used = match uint_param(&params, "POINT", "USED") {
        Some(u) => {
            if u != u64::from(header.points) && u <= 65535 {
                warnings.push(format!(
                    "POINT:USED is {u} but the header says {} points; POINT:USED is used",
                    header.points
                ));
            }
            u as usize
        }
        None => usize::from(header.points),
    };
    let scale = match float_param(&params, "POINT", "SCALE") {
        Some(s) => s as f32,
        None => header.scale,
    };
    if !scale.is_finite() || scale == 0.0 {
        return Err(param_err(
            "POINT:SCALE",
            format!("is {scale}; it must be a finite, non-zero number (negative for float data)"),
        ));
    }
    let storage = if scale < 0.0 {
        Storage::Float
    } else {
        Storage::Int16
    };
    let rate = float_param(&params, "POINT", "RATE").unwrap_or(f64::from(header.rate));
    if !rate.is_finite() || rate <= 0.0 || rate > 1.0e6 {
        return Err(param_err(
            "POINT:RATE",
            format!("is {rate} Hz; a frame rate must be positive and finite"),
        ));
    }

    // Frame range: the header's 16-bit fields overflow beyond 65535 frames.
    let header_frames = if header.last_frame >= header.first_frame {
        usize::from(header.last_frame - header.first_frame) + 1
    } else {
        0
    };
    let mut first_frame = u32::from(header.first_frame);
    let mut frames = header_frames;
    match (
        trial_field(&params, "ACTUAL_START_FIELD"),
        trial_field(&params, "ACTUAL_END_FIELD"),
    ) {
        (Some(s), Some(e)) if e >= s && s >= 1 => {
            let n = (e - s + 1) as usize;
            if n != header_frames {
                warnings.push(format!(
                    "TRIAL:ACTUAL_START_FIELD..ACTUAL_END_FIELD give {n} frames, the header {header_frames}; TRIAL is used"
                ));
            }
            first_frame = s as u32;
            frames = n;
        }
        _ => {
            if let Some(n) = uint_param(&params, "POINT", "FRAMES") {
                let n = n as usize;
                if n > header_frames && header_frames <= 65535 {
                    warnings.push(format!(
                        "POINT:FRAMES is {n} but the header gives {header_frames} frames; POINT:FRAMES is used"
                    ));
                    frames = n;
                }
            }
        }
    }

    // --- Labels ------------------------------------------------------------------------
    let mut labels = params.strings_continued("POINT", "LABELS");
    if labels.len() < used {
        return Err(param_err(
            "POINT:LABELS",
            format!(
                "POINT:USED says {used} points but POINT:LABELS (with LABELS2…) holds only {} labels",
                labels.len()
            ),
        ));
    }
    labels.truncate(used);

    // --- Analog block description ------------------------------------------------------
    let channels = if params.has_group("ANALOG") {
        uint_param(&params, "ANALOG", "USED").unwrap_or(0) as usize
    } else {
        0
    };
    // Both counts are 16-bit words in a valid file; a larger value (a float parameter in a
    // hostile file) must not size anything.
    if used > 65535 {
        return Err(param_err(
            "POINT:USED",
            format!("is {used}; at most 65535 points fit a C3D file"),
        ));
    }
    if channels > 65535 {
        return Err(param_err(
            "ANALOG:USED",
            format!("is {channels}; at most 65535 channels fit a C3D file"),
        ));
    }
    let analog_rate_param = float_param(&params, "ANALOG", "RATE");
    let samples_per_frame = if let Some(from_header) =
        usize::from(header.analog_per_frame).checked_div(channels)
    {
        let from_rates = analog_rate_param
            .filter(|r| r.is_finite() && *r > 0.0)
            .map(|r| (r / rate).round() as usize);
        if usize::from(header.analog_per_frame) % channels == 0 && from_header > 0 {
            if let Some(fr) = from_rates {
                if fr != from_header {
                    warnings.push(format!(
                        "ANALOG:RATE / POINT:RATE gives {fr} analog samples per frame, the header {from_header}; the header is used"
                    ));
                }
            }
            from_header
        } else {
            match from_rates {
                Some(fr) if fr > 0 => {
                    warnings.push(format!(
                        "the header's {} analog samples per frame do not divide into {channels} channels; ANALOG:RATE gives {fr} per frame",
                        header.analog_per_frame
                    ));
                    fr
                }
                _ => {
                    return Err(param_err(
                        "ANALOG:USED",
                        format!(
                            "{channels} channels, but neither the header ({} samples per frame) nor ANALOG:RATE gives a whole number of samples per frame",
                            header.analog_per_frame
                        ),
                    ))
                }
            }
        }
    } else {
        0
    };
    let analog_rate = match analog_rate_param {
        Some(r) if r.is_finite() && r > 0.0 => r,
        _ => rate * samples_per_frame as f64,
    };

    // --- Where the data lives ----------------------------------------------------------
    let data_start_block = match uint_param(&params, "POINT", "DATA_START") {
        Some(p) if p != u64::from(header.data_start) => {
            warnings.push(format!(
                "POINT:DATA_START is {p} but the header says block {}; the header is used",
                header.data_start
            ));
            usize::from(header.data_start)
        }
        _ => usize::from(header.data_start),
    };
    if data_start_block == 0 {
        return Err(C3dError::Invalid(
            "the header's data section block number (word 9) is 0".into(),
        ));
    }
    let data_start = (data_start_block - 1) * BLOCK;
    if declared_blocks > 0
        && param_start + declared_blocks * BLOCK > data_start
        && data_start > param_start
    {
        warnings.push(format!(
            "the parameter section claims {declared_blocks} blocks, overlapping the data at block {data_start_block}"
        ));
    }
    let word = match storage {
        Storage::Int16 => 2usize,
        Storage::Float => 4,
    };
    let point_bytes = used
        .checked_mul(4 * word)
        .ok_or_else(|| param_err("POINT:USED", "is too large"))?;
    let analog_values = channels
        .checked_mul(samples_per_frame)
        .ok_or_else(|| param_err("ANALOG:USED", "is too large"))?;
    let frame_bytes = analog_values
        .checked_mul(word)
        .and_then(|a| a.checked_add(point_bytes))
        .ok_or_else(|| param_err("ANALOG:USED", "is too large"))?;
    let data_bytes = frames.checked_mul(frame_bytes).ok_or_else(|| {
        C3dError::Invalid(format!("{frames} frames of {frame_bytes} bytes overflow"))
    })?;
    if data_start
        .checked_add(data_bytes)
        .is_none_or(|end| end > len)
    {
        return Err(C3dError::Truncated {
            what: format!(
                "the data section ({frames} frames of {used} points and {analog_values} analog values, from block {data_start_block})"
            ),
            offset: data_start,
            needed: data_bytes,
            file_len: len,
        });
    }
    let data = &bytes[data_start..data_start + data_bytes];

    let mut descriptions = params.strings_continued("POINT", "DESCRIPTIONS");
    descriptions.resize(used, String::new());
    let units = params
        .get("POINT", "UNITS")
        .and_then(|p| p.string())
        .filter(|u| !u.is_empty())
        .unwrap_or_else(|| "mm".to_string());
    let x_screen = params.get("POINT", "X_SCREEN").and_then(|p| p.string());
    let y_screen = params.get("POINT", "Y_SCREEN").and_then(|p| p.string());

    // --- Analog scaling ----------------------------------------------------------------
    let mut analog_labels = params.strings_continued("ANALOG", "LABELS");
    if analog_labels.len() < channels {
        warnings.push(format!(
            "ANALOG:USED says {channels} channels but ANALOG:LABELS holds {}; the others are named Channel_N",
            analog_labels.len()
        ));
        for c in analog_labels.len()..channels {
            analog_labels.push(format!("Channel_{}", c + 1));
        }
    }
    analog_labels.truncate(channels);
    let mut analog_desc = params.strings_continued("ANALOG", "DESCRIPTIONS");
    analog_desc.resize(channels, String::new());
    let mut analog_units = params.strings_continued("ANALOG", "UNITS");
    analog_units.resize(channels, String::new());
    let gen_scale = float_param(&params, "ANALOG", "GEN_SCALE").unwrap_or(1.0);
    let per_channel = |name: &str, default: f64| -> Vec<f64> {
        let mut v = params
            .get("ANALOG", name)
            .map(|p| p.floats())
            .unwrap_or_default();
        if v.len() < channels && channels > 0 && params.get("ANALOG", name).is_some() {
            v.resize(channels, default);
        }
        v.resize(channels, default);
        v
    };
    let analog_scale = per_channel("SCALE", 1.0);
    let unsigned = params
        .get("ANALOG", "FORMAT")
        .and_then(|p| p.string())
        .is_some_and(|f| f.eq_ignore_ascii_case("UNSIGNED"));
    let offsets: Vec<f64> = match params.get("ANALOG", "OFFSET") {
        Some(p) if unsigned => p
            .uints()
            .into_iter()
            .map(|u| u.unwrap_or(0) as f64)
            .chain(std::iter::repeat(0.0))
            .take(channels)
            .collect(),
        _ => per_channel("OFFSET", 0.0),
    };
    if !gen_scale.is_finite() || analog_scale.iter().chain(&offsets).any(|v| !v.is_finite()) {
        return Err(param_err(
            "ANALOG:SCALE",
            "GEN_SCALE, SCALE or OFFSET holds a non-finite number",
        ));
    }
    let factor: Vec<f64> = analog_scale.iter().map(|s| s * gen_scale).collect();

    // --- Decode the data (sizes checked above) -------------------------------------------
    let n_samples = frames * used;
    let mut xyz = Vec::with_capacity(n_samples);
    let mut residual = Vec::with_capacity(n_samples);
    let mut cameras = Vec::with_capacity(n_samples);
    let mut values = Vec::with_capacity(frames * analog_values);
    let abs_scale = scale.abs();
    let mut non_finite = 0usize;
    for frame in data.chunks_exact(frame_bytes.max(1)).take(frames) {
        let (pts, ana) = frame.split_at(point_bytes);
        match storage {
            Storage::Int16 => {
                for s in pts.chunks_exact(8) {
                    let v = |i: usize| processor.i16([s[i], s[i + 1]]);
                    xyz.push([
                        f32::from(v(0)) * scale,
                        f32::from(v(2)) * scale,
                        f32::from(v(4)) * scale,
                    ]);
                    push_residual_word(i32::from(v(6)), abs_scale, &mut residual, &mut cameras);
                }
                for (k, s) in ana.chunks_exact(2).enumerate() {
                    let c = k % channels;
                    let raw = if unsigned {
                        f64::from(processor.u16([s[0], s[1]]))
                    } else {
                        f64::from(processor.i16([s[0], s[1]]))
                    };
                    values.push(((raw - offsets[c]) * factor[c]) as f32);
                }
            }
            Storage::Float => {
                for s in pts.chunks_exact(16) {
                    let v = |i: usize| processor.f32([s[i], s[i + 1], s[i + 2], s[i + 3]]);
                    let p = [v(0), v(4), v(8)];
                    if p.iter().any(|x| !x.is_finite()) {
                        non_finite += 1;
                    }
                    xyz.push(p);
                    let r = v(12);
                    let w = if r.is_finite() {
                        r.clamp(-32768.0, 32767.0) as i32
                    } else {
                        -1
                    };
                    push_residual_word(w, abs_scale, &mut residual, &mut cameras);
                }
                for (k, s) in ana.chunks_exact(4).enumerate() {
                    let c = k % channels;
                    let raw = f64::from(processor.f32([s[0], s[1], s[2], s[3]]));
                    values.push(((raw - offsets[c]) * factor[c]) as f32);
                }
            }
        }
    }
    if non_finite > 0 {
        warnings.push(format!(
            "{non_finite} point samples hold NaN or infinite coordinates"
        ));
    }

    let points = Points {
        labels,
        descriptions,
        units,
        scale,
        storage,
        rate,
        first_frame,
        frames,
        xyz,
        residual,
        cameras,
        x_screen,
        y_screen,
    };
    let analog = Analog {
        labels: analog_labels,
        descriptions: analog_desc,
        units: analog_units,
        rate: analog_rate,
        samples_per_frame,
        values,
    };
    let events = read_events(&params, &header, rate, &mut warnings);
    let subject = read_subject(&params);
    let force_platforms = read_force_platforms(&params, &points, &analog, &mut warnings)?;
    Ok(C3d {
        processor,
        parameters: params,
        points,
        analog,
        force_platforms,
        events,
        subject,
        warnings,
    })
}

/// Split a residual word: negative means invalid; otherwise the low byte is the residual in
/// units of |POINT:SCALE| and the high byte (7 bits) the camera mask.
fn push_residual_word(w: i32, abs_scale: f32, residual: &mut Vec<f32>, cameras: &mut Vec<u8>) {
    if w < 0 {
        residual.push(-1.0);
        cameras.push(0);
    } else {
        residual.push((w & 0xff) as f32 * abs_scale);
        cameras.push(((w >> 8) & 0x7f) as u8);
    }
}

fn frame_of(time: f64, rate: f64) -> i64 {
    ((time * rate).round() as i64).saturating_add(1)
}

fn read_events(
    params: &Parameters,
    header: &Header,
    rate: f64,
    warnings: &mut Vec<String>,
) -> Vec<Event> {
    let mut events = Vec::new();
    if params.has_group("EVENT") {
        let times = params
            .get("EVENT", "TIMES")
            .map(|p| p.floats())
            .unwrap_or_default();
        let n_times = times.len() / 2;
        let used = uint_param(params, "EVENT", "USED").map_or(n_times, |u| u as usize);
        if used > n_times {
            warnings.push(format!(
                "EVENT:USED is {used} but EVENT:TIMES holds {n_times} times"
            ));
        }
        let labels = params.strings_continued("EVENT", "LABELS");
        let contexts = params.strings_continued("EVENT", "CONTEXTS");
        let subjects = params.strings_continued("EVENT", "SUBJECTS");
        let descriptions = params.strings_continued("EVENT", "DESCRIPTIONS");
        let at = |v: &Vec<String>, i: usize| v.get(i).cloned().unwrap_or_default();
        for i in 0..used.min(n_times) {
            let time = times[2 * i] * 60.0 + times[2 * i + 1];
            if !time.is_finite() {
                continue;
            }
            events.push(Event {
                context: at(&contexts, i),
                label: at(&labels, i),
                time,
                frame: frame_of(time, rate),
                subject: at(&subjects, i),
                description: at(&descriptions, i),
            });
        }
    } else if header.has_4char_events && header.event_count <= 18 {
        for k in 0..usize::from(header.event_count) {
            let time = f64::from(header.event_times[k]);
            if !time.is_finite() {
                continue;
            }
            events.push(Event {
                context: String::new(),
                label: trim_c3d(&header.event_labels[k]),
                time,
                frame: frame_of(time, rate),
                subject: String::new(),
                description: "from the file header".into(),
            });
        }
    }
    events.sort_by(|a, b| a.time.total_cmp(&b.time));
    events
}

fn read_subject(params: &Parameters) -> Subject {
    let positive = |v: Option<f64>| v.filter(|x| x.is_finite() && *x > 0.0);
    let first_of = |names: &[(&str, &str)]| {
        names
            .iter()
            .find_map(|(g, n)| positive(float_param(params, g, n)))
    };
    // Vicon Nexus: PROCESSING:Bodymass / Height (mm); older Vicon and AMASS files: a SUBJECT
    // group with WEIGHT (kg) and HEIGHT (m); some Nexus files only keep $Bodymass.
    let mass_kg = first_of(&[
        ("PROCESSING", "Bodymass"),
        ("PROCESSING", "Mass"),
        ("SUBJECTS", "MASS"),
        ("SUBJECTS", "WEIGHT"),
        ("SUBJECT", "MASS"),
        ("SUBJECT", "WEIGHT"),
        ("PROCESSING", "$Bodymass"),
    ]);
    // Vicon stores height in mm; a value above 3 cannot be metres.
    let height_m = first_of(&[
        ("PROCESSING", "Height"),
        ("SUBJECTS", "HEIGHT"),
        ("SUBJECT", "HEIGHT"),
        ("PROCESSING", "$Height"),
    ])
    .map(|h| if h > 3.0 { h / 1000.0 } else { h });
    Subject {
        names: non_empty(params.strings_continued("SUBJECTS", "NAMES")),
        label_prefixes: non_empty(params.strings_continued("SUBJECTS", "LABEL_PREFIXES")),
        mass_kg,
        height_m,
        sex: read_sex(params),
    }
}

/// A GENDER or SEX parameter (Vicon's older SUBJECT group, some clinical exporters'
/// PROCESSING or PATIENT group): "M", "F", "male", "Female", … An empty or other value
/// (e.g. "U" for unknown) is no answer.
fn read_sex(params: &Parameters) -> Option<crate::model::deleva::Sex> {
    use crate::model::deleva::Sex;
    ["SUBJECT", "SUBJECTS", "PROCESSING", "PATIENT"]
        .iter()
        .flat_map(|g| ["GENDER", "SEX"].map(|n| (*g, n)))
        .find_map(|(g, n)| {
            let v = params.get(g, n)?.string()?;
            match v.trim().chars().next()?.to_ascii_uppercase() {
                'M' => Some(Sex::Male),
                'F' => Some(Sex::Female),
                _ => None,
            }
        })
}

fn non_empty(v: Vec<String>) -> Vec<String> {
    v.into_iter().filter(|s| !s.is_empty()).collect()
}
