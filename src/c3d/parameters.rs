//! The C3D parameter section: groups and parameters of every type and dimension.

use super::processor::Processor;
use super::C3dError;
use serde::Serialize;

/// The values of a parameter, as stored (column-major: the first dimension varies fastest).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", content = "values", rename_all = "lowercase")]
pub enum ParamData {
    /// Type −1: characters (strings are the first dimension).
    Char(Vec<u8>),
    /// Type 1: bytes (read unsigned: counts and block numbers above 127 occur).
    Byte(Vec<u8>),
    /// Type 2: 16-bit integers (signed as stored; counts use [`Parameter::uints`]).
    Int(Vec<i16>),
    /// Type 4: 32-bit reals.
    Float(Vec<f32>),
}

impl ParamData {
    /// The C3D type code (−1, 1, 2, 4).
    pub fn type_code(&self) -> i8 {
        match self {
            Self::Char(_) => -1,
            Self::Byte(_) => 1,
            Self::Int(_) => 2,
            Self::Float(_) => 4,
        }
    }

    /// Number of stored elements.
    pub fn len(&self) -> usize {
        match self {
            Self::Char(v) | Self::Byte(v) => v.len(),
            Self::Int(v) => v.len(),
            Self::Float(v) => v.len(),
        }
    }

    /// Whether no element is stored.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A parameter group (POINT, ANALOG, FORCE_PLATFORM, …).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Group number (1–127) that parameters refer to.
    pub id: u8,
    /// Name as stored, trimmed.
    pub name: String,
    /// Description, trimmed.
    pub description: String,
    /// Whether the record is locked (negative name length).
    pub locked: bool,
}

/// One parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Parameter {
    /// Name of its group (empty when the group number has no group record).
    pub group: String,
    /// Group number as stored.
    pub group_id: u8,
    /// Parameter name, trimmed.
    pub name: String,
    /// Description, trimmed.
    pub description: String,
    /// Whether the record is locked.
    pub locked: bool,
    /// Dimensions (empty for a scalar).
    pub dims: Vec<usize>,
    /// The values.
    pub data: ParamData,
}

/// Trim the blanks and NUL padding writers put around C3D strings.
pub(crate) fn trim_c3d(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes)
        .trim_matches(|c: char| c == '\0' || c.is_whitespace())
        .to_string()
}

impl Parameter {
    /// `GROUP:NAME`, for messages.
    pub fn qualified_name(&self) -> String {
        format!("{}:{}", self.group, self.name)
    }

    /// The values as strings: a character parameter of dimensions `[len, n…]` holds
    /// `n…` strings of `len` characters (one string when it has fewer than two dimensions).
    /// Each is trimmed of blanks and NUL padding. Non-character parameters give an empty list.
    pub fn strings(&self) -> Vec<String> {
        let ParamData::Char(bytes) = &self.data else {
            return Vec::new();
        };
        if self.dims.len() < 2 {
            return vec![trim_c3d(bytes)];
        }
        let len = self.dims[0];
        if len == 0 {
            // Zero-length strings: nothing is stored, so nothing is returned (a count taken
            // from the other dimensions could be astronomically large in a hostile file).
            return Vec::new();
        }
        bytes.chunks(len).map(trim_c3d).collect()
    }

    /// The first string, if any.
    pub fn string(&self) -> Option<String> {
        self.strings().into_iter().next()
    }

    /// The values as reals (integers signed as stored, bytes unsigned).
    pub fn floats(&self) -> Vec<f64> {
        match &self.data {
            ParamData::Float(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Int(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Byte(v) => v.iter().map(|&x| f64::from(x)).collect(),
            ParamData::Char(_) => Vec::new(),
        }
    }

    /// The values as signed integers (reals rounded; non-finite reals are skipped).
    pub fn ints(&self) -> Vec<i64> {
        match &self.data {
            ParamData::Int(v) => v.iter().map(|&x| i64::from(x)).collect(),
            ParamData::Byte(v) => v.iter().map(|&x| i64::from(x)).collect(),
            ParamData::Float(v) => v
                .iter()
                .filter(|x| x.is_finite())
                .map(|&x| x.round() as i64)
                .collect(),
            ParamData::Char(_) => Vec::new(),
        }
    }

    /// The values as unsigned counts: 16-bit integers read as u16 (C3D stores counts such as
    /// POINT:USED, POINT:FRAMES and DATA_START in signed words that overflow past 32767),
    /// reals rounded. Negative or non-finite reals give `None` for that element.
    pub fn uints(&self) -> Vec<Option<u64>> {
        match &self.data {
            ParamData::Int(v) => v.iter().map(|&x| Some(u64::from(x as u16))).collect(),
            ParamData::Byte(v) => v.iter().map(|&x| Some(u64::from(x))).collect(),
            ParamData::Float(v) => v
                .iter()
                .map(|&x| (x.is_finite() && x >= 0.0).then(|| x.round() as u64))
                .collect(),
            ParamData::Char(_) => Vec::new(),
        }
    }
}

/// All groups and parameters of a file, in file order.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Parameters {
    /// Group records.
    pub groups: Vec<Group>,
    /// Parameter records.
    pub params: Vec<Parameter>,
}

impl Parameters {
    /// The first parameter `group:name` (case-insensitive). Files with duplicated groups or
    /// parameters exist; the first occurrence wins, as in the file order.
    pub fn get(&self, group: &str, name: &str) -> Option<&Parameter> {
        self.params
            .iter()
            .find(|p| p.group.eq_ignore_ascii_case(group) && p.name.eq_ignore_ascii_case(name))
    }

    /// Whether a group of that name exists.
    pub fn has_group(&self, group: &str) -> bool {
        self.groups
            .iter()
            .any(|g| g.name.eq_ignore_ascii_case(group))
    }

    /// Strings of `group:base`, then `base2`, `base3`, … (POINT:LABELS, LABELS2, …) appended
    /// in order.
    pub fn strings_continued(&self, group: &str, base: &str) -> Vec<String> {
        let mut out = self
            .get(group, base)
            .map(Parameter::strings)
            .unwrap_or_default();
        for k in 2.. {
            match self.get(group, &format!("{base}{k}")) {
                Some(p) => out.extend(p.strings()),
                None => break,
            }
        }
        out
    }

    /// Add or replace a parameter holding strings ([`char_data`]; at most 255 of them, as a
    /// C3D dimension allows — the rest are dropped).
    pub fn set_strings(&mut self, group: &str, name: &str, values: &[String]) {
        let (dims, data) = char_data(&values[..values.len().min(255)]);
        self.set(group, name, dims, data);
    }

    /// Add or replace a parameter (used by the writer and by tests).
    pub fn set(&mut self, group: &str, name: &str, dims: Vec<usize>, data: ParamData) {
        let group_id = match self
            .groups
            .iter()
            .find(|g| g.name.eq_ignore_ascii_case(group))
        {
            Some(g) => g.id,
            None => {
                let id = self.groups.iter().map(|g| g.id).max().unwrap_or(0) + 1;
                self.groups.push(Group {
                    id,
                    name: group.to_ascii_uppercase(),
                    description: String::new(),
                    locked: false,
                });
                id
            }
        };
        let param = Parameter {
            group: group.to_ascii_uppercase(),
            group_id,
            name: name.to_ascii_uppercase(),
            description: String::new(),
            locked: false,
            dims,
            data,
        };
        match self
            .params
            .iter_mut()
            .find(|p| p.group.eq_ignore_ascii_case(group) && p.name.eq_ignore_ascii_case(name))
        {
            Some(p) => *p = param,
            None => self.params.push(param),
        }
    }
}

/// A character parameter's dimensions `[length, count]` and data for `values`: each string
/// padded with blanks to the longest, which is at most 255 bytes (a dimension is one byte;
/// longer strings are cut).
pub(crate) fn char_data(values: &[String]) -> (Vec<usize>, ParamData) {
    let len = values
        .iter()
        .map(|s| s.len())
        .max()
        .unwrap_or(0)
        .clamp(1, 255);
    let mut bytes = Vec::with_capacity(len * values.len());
    for s in values {
        let mut b: Vec<u8> = s.bytes().take(len).collect();
        b.resize(len, b' ');
        bytes.extend(b);
    }
    (vec![len, values.len()], ParamData::Char(bytes))
}

/// Bounds-checked reading of the section.
struct Cursor<'a> {
    bytes: &'a [u8],
}

impl Cursor<'_> {
    fn slice(&self, at: usize, len: usize, what: &str) -> Result<&[u8], C3dError> {
        at.checked_add(len)
            .and_then(|end| self.bytes.get(at..end))
            .ok_or_else(|| C3dError::Truncated {
                what: what.to_string(),
                offset: at,
                needed: len,
                file_len: self.bytes.len(),
            })
    }

    fn byte(&self, at: usize, what: &str) -> Result<u8, C3dError> {
        Ok(self.slice(at, 1, what)?[0])
    }
}

/// Parse the parameter section that starts at byte `start` (its 4-byte header included) and
/// may not reach past byte `end` (some writers leave the last pointer non-zero, pointing into
/// the data).
/// Follows the chain of record pointers; stops at a zero pointer, a zero name length, or the
/// end of the file. Every length is checked against the file, so hostile input cannot make it
/// read out of bounds or allocate more than the file holds; pointers only move forward, so it
/// always ends.
pub(crate) fn parse_parameters(
    bytes: &[u8],
    start: usize,
    end: usize,
    processor: Processor,
    warnings: &mut Vec<String>,
) -> Result<Parameters, C3dError> {
    let cur = Cursor { bytes };
    let mut groups = Vec::new();
    let mut raw: Vec<(u8, Parameter)> = Vec::new();
    let mut pos = start + 4;
    loop {
        if pos + 2 > end {
            if end < bytes.len() {
                break;
            }
            warnings.push(format!(
                "the parameter section runs to the end of the file (byte {}) without an end marker",
                bytes.len()
            ));
            break;
        }
        let name_len_raw = cur.byte(pos, "a parameter record")? as i8;
        let id = cur.byte(pos + 1, "a parameter record")? as i8;
        if name_len_raw == 0 {
            break;
        }
        let locked = name_len_raw < 0;
        let name_len = usize::from(name_len_raw.unsigned_abs());
        let name_bytes = cur.slice(pos + 2, name_len, "a parameter name")?;
        let name = trim_c3d(name_bytes);
        let ptr_at = pos + 2 + name_len;
        let ptr = processor.i16(
            cur.slice(ptr_at, 2, "a parameter record pointer")?
                .try_into()
                .unwrap_or([0; 2]),
        );
        let body = ptr_at + 2;
        if id == 0 {
            warnings.push(format!(
                "parameter record '{name}' at byte {pos} has group number 0; the parameter section is read up to it"
            ));
            break;
        }
        if id < 0 {
            let desc_len = usize::from(cur.byte(body, "a group description length")?);
            let desc = trim_c3d(cur.slice(body + 1, desc_len, "a group description")?);
            groups.push(Group {
                id: id.unsigned_abs(),
                name,
                description: desc,
                locked,
            });
        } else {
            let what = format!("parameter '{name}' (record at byte {pos})");
            let type_code = cur.byte(body, &what)? as i8;
            let elem = match type_code {
                -1 | 1 => 1usize,
                2 => 2,
                4 => 4,
                other => {
                    return Err(C3dError::Parameter {
                        name: name.clone(),
                        reason: format!("unknown data type {other} in the record at byte {pos}"),
                    })
                }
            };
            let ndims = usize::from(cur.byte(body + 1, &what)?);
            let dims: Vec<usize> = cur
                .slice(body + 2, ndims, &what)?
                .iter()
                .map(|&d| usize::from(d))
                .collect();
            // At most 255^7 · 4: overflow is impossible on 64-bit but checked for wasm32.
            let count = dims
                .iter()
                .try_fold(1usize, |acc, &d| acc.checked_mul(d))
                .and_then(|c| c.checked_mul(elem))
                .ok_or_else(|| C3dError::Parameter {
                    name: name.clone(),
                    reason: format!("dimensions {dims:?} are too large"),
                })?;
            let data_at = body + 2 + ndims;
            let data = cur.slice(data_at, count, &what)?;
            let data = match type_code {
                -1 => ParamData::Char(data.to_vec()),
                1 => ParamData::Byte(data.to_vec()),
                2 => ParamData::Int(
                    data.chunks_exact(2)
                        .map(|c| processor.i16([c[0], c[1]]))
                        .collect(),
                ),
                _ => ParamData::Float(
                    data.chunks_exact(4)
                        .map(|c| processor.f32([c[0], c[1], c[2], c[3]]))
                        .collect(),
                ),
            };
            let desc_at = data_at + count;
            // Some writers omit the description of the very last record.
            let description = match cur.byte(desc_at, &what) {
                Ok(len) => cur
                    .slice(desc_at + 1, usize::from(len), &what)
                    .map(trim_c3d)
                    .unwrap_or_default(),
                Err(_) => String::new(),
            };
            raw.push((
                id as u8,
                Parameter {
                    group: String::new(),
                    group_id: id as u8,
                    name,
                    description,
                    locked,
                    dims,
                    data,
                },
            ));
        }
        if ptr == 0 {
            break;
        }
        if ptr < 0 {
            warnings.push(format!(
                "parameter record at byte {pos} points backwards ({ptr}); the parameter section is read up to it"
            ));
            break;
        }
        pos = ptr_at + ptr as usize;
    }
    let mut params = Vec::with_capacity(raw.len());
    let mut orphans: Vec<(u8, Vec<String>)> = Vec::new();
    for (id, mut p) in raw {
        match groups.iter().find(|g: &&Group| g.id == id) {
            Some(g) => p.group = g.name.clone(),
            None => match orphans.iter_mut().find(|(g, _)| *g == id) {
                Some((_, names)) => names.push(p.name.clone()),
                None => orphans.push((id, vec![p.name.clone()])),
            },
        }
        params.push(p);
    }
    for (id, names) in orphans {
        warnings.push(format!(
            "{} parameters ({}) belong to group number {id}, which has no group record; they are ignored",
            names.len(),
            names.join(", ")
        ));
    }
    let mut seen = std::collections::HashSet::new();
    for p in &params {
        let key = (p.group.to_ascii_uppercase(), p.name.to_ascii_uppercase());
        if !seen.insert(key) {
            warnings.push(format!(
                "parameter {} appears more than once; the first is used",
                p.qualified_name()
            ));
        }
    }
    Ok(Parameters { groups, params })
}
