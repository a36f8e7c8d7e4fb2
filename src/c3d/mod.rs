//! C3D files: read from a byte slice (Intel, DEC and MIPS; integer and float data; parameters,
//! analog channels, force platforms, events) and write Intel-float files.
//!
//! The reader reports samples as stored (in POINT:UNITS, with the residual word's sign telling
//! validity); conversion to SI happens in [`Points::unit_to_metres`] and the force-platform
//! computations. Every offset and length read from the file is checked against the file's
//! size before use, so malformed input yields a [`C3dError`] and never a panic, an allocation
//! larger than the file justifies, or a hang.

mod force_platform;
mod parameters;
mod processor;
mod read;
mod write;

pub use force_platform::{ForcePlatform, PlatformData};
pub use parameters::{Group, ParamData, Parameter, Parameters};
pub use processor::Processor;
pub use read::read;
pub use write::write;

use serde::Serialize;

/// What can go wrong reading or writing a C3D file. Each message names the problem and where.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum C3dError {
    /// The file ends before something it declares.
    #[error("the file ends at byte {file_len} but {what} needs bytes {offset}..{end} — is the file complete?", end = .offset.saturating_add(*.needed))]
    Truncated {
        /// What was being read.
        what: String,
        /// Where it starts.
        offset: usize,
        /// How many bytes it needs.
        needed: usize,
        /// The file's size.
        file_len: usize,
    },
    /// Not a C3D file at all.
    #[error("not a C3D file: {0}")]
    NotC3d(String),
    /// A parameter is missing, malformed or absurd.
    #[error("parameter {name}: {reason}")]
    Parameter {
        /// `GROUP:NAME` (or the record's name).
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Something the file describes is inconsistent or out of range.
    #[error("{0}")]
    Invalid(String),
}

/// How point (and analog) samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Storage {
    /// 16-bit integers scaled by POINT:SCALE (> 0).
    Int16,
    /// 32-bit reals (POINT:SCALE < 0).
    Float,
}

/// The 3D point block: coordinates as stored, in [`Points::units`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Points {
    /// Labels in file order (LABELS, then LABELS2, …), cut at POINT:USED, trimmed.
    pub labels: Vec<String>,
    /// POINT:DESCRIPTIONS (…2, …), cut at POINT:USED (empty strings where missing).
    pub descriptions: Vec<String>,
    /// POINT:UNITS, trimmed of blanks and NULs (`mm` when the file has none).
    pub units: String,
    /// POINT:SCALE as stored (negative: float storage; its magnitude scales residuals).
    pub scale: f32,
    /// Storage of the samples.
    pub storage: Storage,
    /// Frame rate in Hz.
    pub rate: f64,
    /// Number of the first frame (1-based, as in the file).
    pub first_frame: u32,
    /// Number of frames.
    pub frames: usize,
    /// Coordinates, frame-major (`frame * labels.len() + point`), in `units`.
    pub xyz: Vec<[f32; 3]>,
    /// Residuals (in `units`); negative where the sample is invalid, as the residual word says.
    pub residual: Vec<f32>,
    /// Camera contribution masks (bit i: camera i + 1), from the residual word's high byte.
    pub cameras: Vec<u8>,
    /// POINT:X_SCREEN and Y_SCREEN (`+X`, `-Z`, …) when present.
    pub x_screen: Option<String>,
    /// See `x_screen`.
    pub y_screen: Option<String>,
}

impl Points {
    /// Float-stored points in `units`, frame-major samples (`frames · labels.len()` each):
    /// negative residuals mark invalid samples; no descriptions, cameras or screen axes.
    pub fn from_samples(
        labels: Vec<String>,
        units: &str,
        rate: f64,
        frames: usize,
        xyz: Vec<[f32; 3]>,
        residual: Vec<f32>,
    ) -> Points {
        let n = labels.len();
        Points {
            descriptions: vec![String::new(); n],
            labels,
            units: units.into(),
            scale: -1.0,
            storage: Storage::Float,
            rate,
            first_frame: 1,
            frames,
            cameras: vec![0; xyz.len()],
            xyz,
            residual,
            x_screen: None,
            y_screen: None,
        }
    }

    /// Number of points.
    pub fn count(&self) -> usize {
        self.labels.len()
    }

    /// The points at `keep` (indices into these, in that order), every frame's samples.
    pub fn select(&self, keep: &[usize]) -> Points {
        let n = self.count();
        let pick = |f: usize, i: usize| f * n + i;
        let mut xyz = Vec::with_capacity(self.frames * keep.len());
        let mut residual = Vec::with_capacity(self.frames * keep.len());
        let mut cameras = Vec::with_capacity(self.frames * keep.len());
        for f in 0..self.frames {
            for &i in keep {
                let k = pick(f, i);
                xyz.push(self.xyz.get(k).copied().unwrap_or([0.0; 3]));
                residual.push(self.residual.get(k).copied().unwrap_or(-1.0));
                cameras.push(self.cameras.get(k).copied().unwrap_or(0));
            }
        }
        Points {
            labels: keep.iter().map(|&i| self.labels[i].clone()).collect(),
            descriptions: keep
                .iter()
                .map(|&i| self.descriptions.get(i).cloned().unwrap_or_default())
                .collect(),
            units: self.units.clone(),
            scale: self.scale,
            storage: self.storage,
            rate: self.rate,
            first_frame: self.first_frame,
            frames: self.frames,
            xyz,
            residual,
            cameras,
            x_screen: self.x_screen.clone(),
            y_screen: self.y_screen.clone(),
        }
    }

    /// Number of the last frame.
    pub fn last_frame(&self) -> u32 {
        (u64::from(self.first_frame) + self.frames as u64).saturating_sub(1) as u32
    }

    /// The sample of `point` at 0-based `frame` in file units, or `None` where invalid
    /// (negative residual) or out of range.
    pub fn get(&self, frame: usize, point: usize) -> Option<[f32; 3]> {
        if frame >= self.frames || point >= self.count() {
            return None;
        }
        let i = frame * self.count() + point;
        (self.residual[i] >= 0.0).then(|| self.xyz[i])
    }

    /// Number of frames in which `point` is valid.
    pub fn valid_frames(&self, point: usize) -> usize {
        let n = self.count();
        (0..self.frames)
            .filter(|&f| self.residual[f * n + point] >= 0.0)
            .count()
    }

    /// Index of a label (exact, after trimming).
    pub fn index_of(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }

    /// Metres per unit of POINT:UNITS (`mm`, `cm`, `m`, `in`), or an error naming the unit.
    pub fn unit_to_metres(&self) -> Result<f64, C3dError> {
        length_unit_to_metres(&self.units).ok_or_else(|| C3dError::Parameter {
            name: "POINT:UNITS".into(),
            reason: format!(
                "unknown length unit '{}' (expected mm, cm, m or in)",
                self.units
            ),
        })
    }
}

/// Metres per unit of a length unit name, case-insensitive.
pub fn length_unit_to_metres(unit: &str) -> Option<f64> {
    match unit.trim().to_ascii_lowercase().as_str() {
        "mm" | "millimeter" | "millimeters" | "millimetre" | "millimetres" => Some(1e-3),
        "cm" | "centimeter" | "centimeters" => Some(1e-2),
        "m" | "meter" | "meters" | "metre" | "metres" => Some(1.0),
        "in" | "inch" | "inches" => Some(0.0254),
        _ => None,
    }
}

/// Analog channels, scaled: value = (raw − OFFSET) · GEN_SCALE · SCALE, in ANALOG:UNITS.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analog {
    /// Labels (LABELS, LABELS2, …), cut at ANALOG:USED.
    pub labels: Vec<String>,
    /// Descriptions, cut at ANALOG:USED.
    pub descriptions: Vec<String>,
    /// Units per channel (empty where missing).
    pub units: Vec<String>,
    /// Sample rate in Hz.
    pub rate: f64,
    /// Analog samples per point frame.
    pub samples_per_frame: usize,
    /// Values, sample-major (`sample * labels.len() + channel`); `frames · samples_per_frame` samples.
    pub values: Vec<f32>,
}

impl Analog {
    /// No analog channels (the rate is the point rate).
    pub fn none(rate: f64) -> Analog {
        Analog {
            labels: Vec::new(),
            descriptions: Vec::new(),
            units: Vec::new(),
            rate,
            samples_per_frame: 0,
            values: Vec::new(),
        }
    }

    /// Number of channels.
    pub fn count(&self) -> usize {
        self.labels.len()
    }

    /// Number of samples per channel.
    pub fn samples(&self) -> usize {
        self.values.len().checked_div(self.count()).unwrap_or(0)
    }

    /// One channel's samples.
    pub fn channel(&self, c: usize) -> Vec<f32> {
        let n = self.count();
        if c >= n {
            return Vec::new();
        }
        self.values.iter().skip(c).step_by(n).copied().collect()
    }
}

/// An event (EVENT group, or the header's event block in older files).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// EVENT:CONTEXTS (`Left`, `Right`, `General`, …).
    pub context: String,
    /// EVENT:LABELS (`Foot Strike`, `Foot Off`, …).
    pub label: String,
    /// Time in seconds (EVENT:TIMES minutes · 60 + seconds).
    pub time: f64,
    /// Point frame number nearest to the time (1-based, like the file's frame numbers).
    pub frame: i64,
    /// EVENT:SUBJECTS, where given.
    pub subject: String,
    /// EVENT:DESCRIPTIONS, where given.
    pub description: String,
}

/// The subject as the file describes it (SUBJECTS, PROCESSING).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Subject {
    /// SUBJECTS:NAMES.
    pub names: Vec<String>,
    /// SUBJECTS:LABEL_PREFIXES (`Name:`), used to strip marker labels.
    pub label_prefixes: Vec<String>,
    /// Body mass in kg (PROCESSING:Bodymass and the like), when present and positive.
    pub mass_kg: Option<f64>,
    /// Height in m (PROCESSING:Height, read as mm when above 3), when present and positive.
    pub height_m: Option<f64>,
    /// Sex (a GENDER or SEX parameter in SUBJECT, SUBJECTS, PROCESSING or PATIENT whose
    /// value starts with M or F), which selects the anthropometric table.
    pub sex: Option<crate::model::deleva::Sex>,
}

/// A C3D file, read.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct C3d {
    /// The processor type (byte order and real format).
    pub processor: Processor,
    /// Every group and parameter.
    #[serde(skip)]
    pub parameters: Parameters,
    /// The 3D points.
    pub points: Points,
    /// The analog channels.
    pub analog: Analog,
    /// Force-platform descriptions (FORCE_PLATFORM group), in SI units.
    pub force_platforms: Vec<ForcePlatform>,
    /// Events, sorted by time.
    pub events: Vec<Event>,
    /// The subject.
    pub subject: Subject,
    /// What was odd but readable (duplicate parameters, disagreeing counts, …).
    pub warnings: Vec<String>,
}

impl C3d {
    /// A parameter's strings, or an empty list.
    pub fn strings(&self, group: &str, name: &str) -> Vec<String> {
        self.parameters
            .get(group, name)
            .map(Parameter::strings)
            .unwrap_or_default()
    }
}

/// What `markerspace inspect --json` prints and the page's trial panel shows.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Processor type.
    pub processor: Processor,
    /// Point storage.
    pub storage: Storage,
    /// Frame rate (Hz).
    pub point_rate: f64,
    /// First frame number.
    pub first_frame: u32,
    /// Last frame number.
    pub last_frame: u32,
    /// Number of frames.
    pub frames: usize,
    /// Duration (s): frames / rate.
    pub duration_s: f64,
    /// Point labels in file order, trimmed.
    pub labels: Vec<String>,
    /// Valid frames per point, in label order.
    pub valid_frames: Vec<usize>,
    /// POINT:UNITS.
    pub units: String,
    /// POINT:SCALE.
    pub scale: f32,
    /// POINT:X_SCREEN, Y_SCREEN.
    pub x_screen: Option<String>,
    /// See `x_screen`.
    pub y_screen: Option<String>,
    /// Analog sample rate (Hz); 0 without analog channels.
    pub analog_rate: f64,
    /// Analog labels.
    pub analog_labels: Vec<String>,
    /// Force platforms.
    pub force_platforms: ForcePlatformSummary,
    /// Events, by time.
    pub events: Vec<Event>,
    /// EVENT_CONTEXT:LABELS (the contexts events may use: `Left`, `Right`, `General`).
    pub event_contexts: Vec<String>,
    /// Subject.
    pub subject: Subject,
    /// Warnings from reading.
    pub warnings: Vec<String>,
}

/// Count and types of the force platforms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForcePlatformSummary {
    /// Number of platforms described.
    pub count: usize,
    /// FORCE_PLATFORM:TYPE of each.
    pub types: Vec<i64>,
    /// Each one's surface corners (m, lab axes), in order round its outline.
    pub corners: Vec<[[f64; 3]; 4]>,
}

impl C3d {
    /// A summary of the file for people and the UI.
    pub fn summary(&self) -> Summary {
        let p = &self.points;
        Summary {
            processor: self.processor,
            storage: p.storage,
            point_rate: p.rate,
            first_frame: p.first_frame,
            last_frame: p.last_frame(),
            frames: p.frames,
            duration_s: p.frames as f64 / p.rate,
            labels: p.labels.clone(),
            valid_frames: (0..p.count()).map(|i| p.valid_frames(i)).collect(),
            units: p.units.clone(),
            scale: p.scale,
            x_screen: p.x_screen.clone(),
            y_screen: p.y_screen.clone(),
            analog_rate: if self.analog.count() > 0 {
                self.analog.rate
            } else {
                0.0
            },
            analog_labels: self.analog.labels.clone(),
            force_platforms: ForcePlatformSummary {
                count: self.force_platforms.len(),
                types: self.force_platforms.iter().map(|f| f.kind).collect(),
                corners: self.force_platforms.iter().map(|f| f.corners).collect(),
            },
            events: self.events.clone(),
            event_contexts: self
                .parameters
                .strings_continued("EVENT_CONTEXT", "LABELS")
                .into_iter()
                .filter(|s| !s.is_empty())
                .collect(),
            subject: self.subject.clone(),
            warnings: self.warnings.clone(),
        }
    }
}
