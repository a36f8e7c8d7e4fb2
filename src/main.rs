//! The `markerspace` command line: batch work and checks on the same core as the browser app.

#[cfg(not(target_arch = "wasm32"))]
mod cli {
    use clap::{Args, Parser, Subcommand, ValueEnum};
    use markerspace::c3d;
    use markerspace::export::LengthUnit;
    use markerspace::signal::{self, axes::Axis, mapping, ConditionSpec, FilterSpec};
    use markerspace::{dynamics, model};
    use std::path::{Path, PathBuf};
    use std::process::ExitCode;

    #[derive(Parser)]
    #[command(
        name = "markerspace",
        version,
        about = "Motion dynamics from motion-capture markers"
    )]
    struct Cli {
        #[command(subcommand)]
        command: Command,
    }

    #[derive(Subcommand)]
    enum Command {
        /// Describe this build of the core.
        Info {
            /// Print JSON instead of text.
            #[arg(long)]
            json: bool,
        },
        /// Summarise a C3D file: rates, frames, labels, analog channels, force platforms,
        /// events, subject, and anything odd found while reading.
        Inspect {
            /// The C3D file.
            file: PathBuf,
            /// Print JSON instead of text (with the conditioning report: gaps, mapping, up_axis).
            #[arg(long)]
            json: bool,
            /// Map a model marker to a C3D label, overriding the automatic mapping
            /// (repeatable), e.g. `--map LASI=L_ASIS`.
            #[arg(long = "map", value_name = "MARKER=LABEL")]
            map: Vec<String>,
            #[command(flatten)]
            condition: ConditionArgs,
        },
        /// Export marker trajectories as CSV (empty cells where invalid). Without --filter and
        /// --fill-gaps the samples are exported as stored.
        Markers {
            /// The C3D file.
            file: PathBuf,
            /// Where to write the CSV.
            #[arg(long, value_name = "OUT.csv")]
            csv: PathBuf,
            /// Coordinate unit of the CSV.
            #[arg(long, value_enum, default_value = "mm")]
            units: Units,
            /// Add a `<label>_state` column (measured / filled) per marker.
            #[arg(long)]
            with_state: bool,
            #[command(flatten)]
            condition: ConditionArgs,
        },
        /// Synthesise a capture with ground truth: the default model through a scripted motion,
        /// Plug-in Gait markers at 120 Hz written as C3D.
        Synth {
            /// The motion.
            #[arg(long, value_enum, default_value = "throw")]
            motion: MotionArg,
            /// Where to write the trial.
            #[arg(long, value_name = "TRIAL.c3d")]
            out: PathBuf,
            /// Where to write a static trial of the same subject.
            #[arg(long, value_name = "STATIC.c3d")]
            static_out: Option<PathBuf>,
            /// Where to write the truth (q, q̇, q̈, inverse-dynamics torques per frame).
            #[arg(long, value_name = "TRUTH.json")]
            truth: Option<PathBuf>,
            /// Marker noise (mm, Gaussian, per coordinate).
            #[arg(long, value_name = "σ", default_value_t = 0.0)]
            noise_mm: f64,
            /// Number of gaps (3–8 frames, random markers).
            #[arg(long, value_name = "N", default_value_t = 0)]
            gaps: usize,
            /// Random seed.
            #[arg(long, value_name = "S", default_value_t = 1)]
            seed: u64,
            /// Trial length (s); longer than the motion repeats it, returning to the first
            /// pose in 1 s between repetitions.
            #[arg(long, value_name = "SECONDS")]
            duration: Option<f64>,
            /// The truth's trunk bends at a thoracic joint too (the throw moves it).
            #[arg(long)]
            thoracic: bool,
            /// Hide markers over a span of the trial: `LABEL[,LABEL…]@FROM-TO` (seconds from
            /// the first frame, TO excluded), e.g. `RTIB,RANK,RHEE,RTOE@1.0-1.4` for a
            /// hidden shank and foot; repeatable.
            #[arg(long, value_name = "LABELS@FROM-TO")]
            hide: Vec<String>,
        },
        /// Benchmark: reconstruct the synthetic throw (default and paper models) on one thread
        /// and print real-time factors and the per-step cost breakdown, then one control
        /// step of the fast law against the dense reference.
        Bench {
            /// Length of the synthetic throw (s).
            #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
            duration: f64,
            /// Runs of each configuration; the fastest is reported (on a shared machine the
            /// minimum is the least disturbed estimate).
            #[arg(long, value_name = "N", default_value_t = 3)]
            repeat: usize,
            /// Print JSON instead of text.
            #[arg(long)]
            json: bool,
        },
        /// Reconstruct a trial's motion dynamics by marker-space control of the scaled model.
        Reconstruct {
            /// The trial.
            trial: PathBuf,
            #[command(flatten)]
            run: RunArgs,
            /// Output folder.
            #[arg(long, value_name = "DIR", default_value = "reconstruction")]
            out: PathBuf,
            /// Threads (default: all cores). The simulation steps one after the other on
            /// one; the output files are written in parallel.
            #[arg(long, value_name = "N")]
            threads: Option<usize>,
        },
        /// Reconstruct many trials in parallel: each FILE.c3d, every .c3d in each folder, or
        /// every .c3d a pattern matches (`'data/*.c3d'`, quoted or not; trials named
        /// *static*/*cal* are taken as static trials for the others in their folder; of
        /// several, each trial gets the one whose name begins like its own). One failure does
        /// not stop the others; a table follows.
        Batch {
            /// Trials, folders or patterns (`*`, `?`, `[…]`).
            #[arg(required = true)]
            inputs: Vec<PathBuf>,
            #[command(flatten)]
            run: RunArgs,
            /// Output folder (one subfolder per trial).
            #[arg(long, value_name = "DIR", default_value = "batch")]
            out: PathBuf,
            /// Worker threads (default: all cores).
            #[arg(long, value_name = "N")]
            threads: Option<usize>,
        },
        /// Build the model (generic, scaled to mass and height) and write it as MJCF and/or JSON.
        Model {
            #[command(flatten)]
            model: ModelArgs,
            /// Write the model as MJCF.
            #[arg(long, value_name = "OUT.xml")]
            mjcf: Option<PathBuf>,
            /// Write the model description as JSON.
            #[arg(long, value_name = "OUT.json")]
            json: Option<PathBuf>,
        },
        /// Evaluate the dynamics at given states: writes, per state, the mass matrix, the bias
        /// forces b + g and the marker (site) positions, and the model as MJCF for comparison.
        Dynamics {
            #[command(flatten)]
            model: ModelArgs,
            /// Where to write the model as MJCF (the states use its qpos/qvel order).
            #[arg(long, value_name = "OUT.xml")]
            mjcf: PathBuf,
            /// JSON list of states: `[{"qpos": [...], "qvel": [...]}, ...]`.
            #[arg(long, value_name = "STATES.json")]
            states: PathBuf,
            /// Where to write the results.
            #[arg(long, value_name = "RESULT.json")]
            out: PathBuf,
        },
    }

    #[derive(Args)]
    struct RunArgs {
        /// A static trial to scale the model to (else the trial's first 50 ms).
        #[arg(long = "static", value_name = "STATIC.c3d")]
        static_trial: Option<PathBuf>,
        /// Body mass (kg), overriding the files'.
        #[arg(long, value_name = "KG")]
        mass: Option<f64>,
        /// Height (m), overriding the files'.
        #[arg(long, value_name = "M")]
        height: Option<f64>,
        /// Skeleton variant.
        #[arg(long, value_enum, default_value = "default")]
        variant: VariantArg,
        /// Anthropometric table (de Leva 1996); default: the file's GENDER, else male.
        #[arg(long, value_enum)]
        sex: Option<SexArg>,
        /// Marker levels as JSON: `{"levels": [["LASI", …], …]}`.
        #[arg(long, value_name = "FILE.json")]
        hierarchy: Option<PathBuf>,
        /// The automatic marker levels: `root-first` (the pelvis markers, then every other
        /// marker in one level; the default model's default) or `paper` (the seed paper's
        /// rule: the pelvis and the leaves first, then the segments between; the paper
        /// model's default). A --hierarchy file wins.
        #[arg(long, value_enum)]
        levels: Option<LevelsArg>,
        /// Control steps per frame, fixed (default: per frame, enough that its fastest marker
        /// moves at most --max-step-mm per step).
        #[arg(long, value_name = "N")]
        substeps: Option<usize>,
        /// Largest marker travel per control step (mm), when --substeps is not given.
        #[arg(long, value_name = "MM", default_value_t = 10.0)]
        max_step_mm: f64,
        /// A marker appearing after the start (hidden longer than the gap filler fills, or
        /// first seen late) is taken in from where the model carries it over this long (s),
        /// so that its target does not jump; 0: at once.
        #[arg(long, value_name = "S", default_value_t = markerspace::reconstruct::APPEARANCE_BLEND_S)]
        appearance_blend: f64,
        /// Low-pass cut-off (Hz) of the markers' zero-lag 4th-order Butterworth [default: 15]:
        /// the highest cut-off residual analysis gives a marker, or with --fixed-cutoff every
        /// marker's.
        #[arg(long, value_name = "HZ", allow_hyphen_values = true)]
        cutoff: Option<f64>,
        /// Filter every marker at --cutoff, instead of choosing each marker's cut-off from its
        /// own data by Winter's residual analysis (where the residual meets the noise line's
        /// intercept, at most --cutoff).
        #[arg(long)]
        fixed_cutoff: bool,
        /// Residual analysis, the default since it became cheap; accepted so that earlier
        /// command lines keep working.
        #[arg(long, hide = true, conflicts_with = "fixed_cutoff")]
        residual_analysis: bool,
        /// Keep each marker's residual-analysis cut-off through the whole trial, instead of
        /// raising it where a burst (a throw's release, an impact) needs less smoothing: the
        /// time-varying low-pass, by the intersection-of-confidence-intervals rule.
        #[arg(long, conflicts_with = "fixed_cutoff")]
        steady_cutoff: bool,
        /// Pad each run as SciPy's filtfilt does (odd reflection) instead of continuing its
        /// ends by their curvature (docs/decisions.md).
        #[arg(long)]
        odd_padding: bool,
        /// Two-rate control: the task structure (rows, projections, damped inverses) is
        /// formed again once a tracked model marker has moved this far (mm) since it was
        /// formed; 0 forms it every step.
        #[arg(long, value_name = "MM", default_value_t = 20.0)]
        refresh_mm: f64,
        /// Marker stiffness kp (1/s²) for every level (critically damped).
        #[arg(long, value_name = "KP")]
        kp: Option<f64>,
        /// Gains per marker level, comma-separated, each KP (critically damped) or KP:KV
        /// (1/s², 1/s); the last is reused for deeper levels. E.g. `--gains 4900,2500,900:40`.
        #[arg(long, value_name = "LIST", conflicts_with = "kp")]
        gains: Option<String>,
        /// Gains of the posture task (toward the initial pose, below every marker), KP or
        /// KP:KV [default: 5, critically damped].
        #[arg(long, value_name = "KP[:KV]")]
        posture: Option<String>,
        /// Singularity-robust inverse: damp task directions whose eigenvalue of J̃A⁻¹J̃ᵀ is
        /// below this fraction of the first level's reference (its largest per-body mean
        /// diagonal: the inverse effective mass of its most mobile markers). Default: 1e-3
        /// with the automatic root-first levels, 1e-2 with the paper's or a hierarchy given
        #[arg(long, value_name = "EPS")]
        singular_threshold: Option<f64>,
        /// Hold the joints 0.05 rad inside their ranges of motion with a top-priority task (by
        /// default they are stopped 0.5 rad past them; costs marker error: docs/decisions.md).
        #[arg(long, conflicts_with = "no_joint_limits")]
        joint_limits: bool,
        /// No joint-limit task at all: by default coordinates are stopped 0.5 rad (29°) past
        /// their ranges of motion (a backstop against a wrist turned a full revolution or a
        /// forearm turned round; docs/decisions.md).
        #[arg(long)]
        no_joint_limits: bool,
        /// Solve the first level's pelvis markers with the damped inverse, together with the
        /// rest of that level, instead of exactly ahead of it (with the paper's levels the
        /// root then gives a little to the leaves; slower; docs/decisions.md).
        #[arg(long)]
        no_root_first: bool,
        /// Keep the markers where the static trial placed them instead of refining their
        /// placement on this trial (docs/decisions.md).
        #[arg(long)]
        no_refine_markers: bool,
        /// Keep the samples as labelled: do not look for label swaps by the distances
        /// between markers on one segment (docs/decisions.md).
        #[arg(long)]
        no_swap_check: bool,
        /// Track only the model's own markers: do not attach the trial's other markers
        /// (clusters, medial markers) to the segments that carry them.
        #[arg(long)]
        no_extra_markers: bool,
        /// Ignore the trial's force platforms: joint torques without the ground reactions
        /// (the root's residual then carries them).
        #[arg(long)]
        no_force_plates: bool,
        /// Map a model marker to a C3D label, overriding the automatic mapping
        /// (repeatable), e.g. `--map CLAV=STER`: for scaling, levels and tracking alike.
        #[arg(long = "map", value_name = "MARKER=LABEL")]
        map: Vec<String>,
        /// The default model's trunk: an abdomen and a thorax with a thoracic joint between
        /// them where the trial's trunk markers reject one rigid trunk (`auto`), always
        /// (`thoracic`), or never (`rigid`); docs/decisions.md.
        #[arg(long, value_enum, default_value = "auto")]
        spine: SpineArg,
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum SpineArg {
        Auto,
        Rigid,
        Thoracic,
    }

    #[derive(Args)]
    struct ModelArgs {
        /// Skeleton variant.
        #[arg(long, value_enum, default_value = "default")]
        variant: VariantArg,
        /// Body mass (kg; default 75, or the static trial's).
        #[arg(long, value_name = "KG")]
        mass: Option<f64>,
        /// Height (m; default 1.75, or the static trial's, or measured from its markers).
        #[arg(long, value_name = "M")]
        height: Option<f64>,
        /// Anthropometric table (de Leva 1996); default: the static trial's GENDER, else male.
        #[arg(long, value_enum)]
        sex: Option<SexArg>,
        /// Load this model description (JSON) instead of generating one.
        #[arg(long, value_name = "MODEL.json")]
        description: Option<PathBuf>,
        /// Scale to the subject of this static trial (all its frames) and place the markers.
        #[arg(long = "static", value_name = "STATIC.c3d")]
        static_trial: Option<PathBuf>,
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum MotionArg {
        Throw,
        Gait,
        Reach,
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum VariantArg {
        Default,
        Paper,
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum LevelsArg {
        RootFirst,
        Paper,
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum SexArg {
        Male,
        Female,
    }

    impl SexArg {
        fn table(a: Option<SexArg>) -> Option<model::deleva::Sex> {
            a.map(|a| match a {
                SexArg::Male => model::deleva::Sex::Male,
                SexArg::Female => model::deleva::Sex::Female,
            })
        }
    }

    impl ModelArgs {
        fn variant(&self) -> model::default::Variant {
            match self.variant {
                VariantArg::Default => model::default::Variant::Default,
                VariantArg::Paper => model::default::Variant::Paper,
            }
        }

        /// Scale to the static trial given with --static; `mass`/`height` are used only when
        /// given on the command line (`explicit`), else the file's.
        fn scale(
            &self,
            explicit: (Option<f64>, Option<f64>),
        ) -> Result<Option<model::scale::Scaled>, String> {
            let Some(path) = &self.static_trial else {
                return Ok(None);
            };
            let c = read_c3d(path)?;
            let (traj, _) = signal::condition(&c, &ConditionSpec::default())
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let opts = model::scale::ScaleOptions {
                variant: self.variant(),
                mass_kg: explicit.0,
                height_m: explicit.1,
                sex: SexArg::table(self.sex),
                mapping: Default::default(),
                spine: Default::default(),
            };
            let mut scaled = model::scale::scale_to_static(&c, &traj, 0..traj.frames, &opts)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            // As `reconstruct` does: the standing foot is the subtalar's zero.
            model::scale::zero_at_static(&mut scaled).map_err(|e| e.0)?;
            Ok(Some(scaled))
        }

        /// The model: scaled to --static when given (printing the fit if `report`), else
        /// loaded from --description or generated.
        fn model(&self, report: bool) -> Result<model::Model, String> {
            match self.scale((self.mass, self.height))? {
                Some(scaled) => {
                    if report {
                        print_fit(&scaled);
                    }
                    model::Model::build(&scaled.description).map_err(|e| e.to_string())
                }
                None => self.build(),
            }
        }

        fn build(&self) -> Result<model::Model, String> {
            let desc = match &self.description {
                Some(p) => {
                    let text = std::fs::read_to_string(p)
                        .map_err(|e| format!("cannot read {}: {e}", p.display()))?;
                    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))?
                }
                None => {
                    let (mass, height) = (self.mass.unwrap_or(75.0), self.height.unwrap_or(1.75));
                    if !(mass.is_finite() && (1.0..=500.0).contains(&mass)) {
                        return Err(format!("--mass {mass}: expected 1 to 500 kg"));
                    }
                    if !(height.is_finite() && (0.3..=2.8).contains(&height)) {
                        return Err(format!("--height {height}: expected 0.3 to 2.8 m"));
                    }
                    let variant = match self.variant {
                        VariantArg::Default => model::default::Variant::Default,
                        VariantArg::Paper => model::default::Variant::Paper,
                    };
                    let subject = model::default::Subject {
                        mass_kg: mass,
                        height_m: height,
                        sex: SexArg::table(self.sex).unwrap_or(model::deleva::Sex::Male),
                    };
                    model::default::generic(variant, &subject)
                }
            };
            model::Model::build(&desc).map_err(|e| e.to_string())
        }
    }

    #[derive(Clone, Copy, ValueEnum)]
    enum Units {
        Mm,
        M,
    }

    #[derive(Args)]
    struct ConditionArgs {
        /// Low-pass cut-off (Hz) of the zero-lag Butterworth filter (default for `inspect`: 15).
        #[arg(long, value_name = "HZ")]
        filter: Option<f64>,
        /// Zero-lag filter order (even): 4 = a 2nd-order design run forward and backward.
        #[arg(long, value_name = "N", default_value_t = 4)]
        order: usize,
        /// Apply Winter's cut-off correction (−3 dB stays at the cut-off after two passes).
        #[arg(long)]
        winter: bool,
        /// Pad each run as SciPy's filtfilt does (odd reflection) instead of continuing its
        /// ends by their curvature: SciPy's samples, the ends' acceleration pulled to zero.
        #[arg(long)]
        odd_padding: bool,
        /// Choose each marker's cut-off by Winter's residual analysis, at most the filter's
        /// (the report gives each marker's cut-off and noise estimate).
        #[arg(long)]
        residual_analysis: bool,
        /// With --residual-analysis, keep each marker's cut-off through the whole trial
        /// instead of raising it through bursts (the time-varying low-pass).
        #[arg(long)]
        steady_cutoff: bool,
        /// Fill gaps up to this many frames with a cubic spline (default: 10 at 120 Hz, scaled).
        #[arg(long, value_name = "FRAMES")]
        fill_gaps: Option<usize>,
        /// The lab's up axis (+X … -Z), overriding Y_SCREEN and the data.
        #[arg(long, value_name = "AXIS", allow_hyphen_values = true)]
        up: Option<String>,
    }

    impl ConditionArgs {
        /// The spec, with the filter on by default (`inspect`) or only when asked (`markers`).
        fn spec(&self, filter_by_default: bool) -> Result<ConditionSpec, String> {
            let up = match &self.up {
                Some(s) => Some(
                    Axis::parse(s)
                        .ok_or_else(|| format!("--up {s}: expected +X, -X, +Y, -Y, +Z or -Z"))?,
                ),
                None => None,
            };
            let filter = match (self.filter, filter_by_default) {
                (Some(hz), _) => Some(FilterSpec {
                    cutoff_hz: hz,
                    order: self.order,
                    winter_correction: self.winter,
                    odd_padding: self.odd_padding,
                    residual_analysis: self.residual_analysis,
                    time_varying: !self.steady_cutoff,
                }),
                (None, true) => Some(FilterSpec {
                    order: self.order,
                    winter_correction: self.winter,
                    odd_padding: self.odd_padding,
                    residual_analysis: self.residual_analysis,
                    time_varying: !self.steady_cutoff,
                    ..FilterSpec::default()
                }),
                (None, false) => None,
            };
            Ok(ConditionSpec {
                filter,
                max_gap_frames: self.fill_gaps,
                up,
            })
        }

        fn conditions(&self) -> bool {
            self.filter.is_some() || self.fill_gaps.is_some()
        }
    }

    fn read_c3d(path: &Path) -> Result<c3d::C3d, String> {
        let bytes =
            std::fs::read(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        c3d::read(&bytes).map_err(|e| format!("{}: {e}", path.display()))
    }

    fn inspect_text(c: &c3d::C3d) -> String {
        let s = c.summary();
        let mut out = String::new();
        let mut line = |l: String| {
            out.push_str(&l);
            out.push('\n');
        };
        line(format!(
            "processor {:?}, {:?} storage (POINT:SCALE {}), units {}",
            s.processor, s.storage, s.scale, s.units
        ));
        line(format!(
            "points: {} at {} Hz, frames {}–{} ({} frames, {:.3} s)",
            s.labels.len(),
            s.point_rate,
            s.first_frame,
            s.last_frame,
            s.frames,
            s.duration_s
        ));
        if let (Some(x), Some(y)) = (&s.x_screen, &s.y_screen) {
            line(format!("screen axes: X_SCREEN {x}, Y_SCREEN {y}"));
        }
        for (k, (label, valid)) in s.labels.iter().zip(&s.valid_frames).enumerate() {
            let gaps = if *valid < s.frames {
                format!("  ({} invalid frames)", s.frames - valid)
            } else {
                String::new()
            };
            // POINT:DESCRIPTIONS, which the mapping reads where a label names no marker.
            let described = match c.points.descriptions.get(k).map(|d| d.trim()) {
                Some(d)
                    if d.chars().any(|c| c.is_alphanumeric())
                        && d != label.trim()
                        && !d.eq_ignore_ascii_case("unknown") =>
                {
                    format!("  \"{d}\"")
                }
                _ => String::new(),
            };
            line(format!("  {label}{described}{gaps}"));
        }
        line(format!(
            "analog: {} channels at {} Hz",
            s.analog_labels.len(),
            s.analog_rate
        ));
        if !s.analog_labels.is_empty() {
            line(format!("  {}", s.analog_labels.join(", ")));
        }
        line(format!(
            "force platforms: {} (types {:?})",
            s.force_platforms.count, s.force_platforms.types
        ));
        line(format!("events: {}", s.events.len()));
        for e in &s.events {
            line(format!(
                "  {:.3} s (frame {})  {} {}",
                e.time, e.frame, e.context, e.label
            ));
        }
        let sub = &s.subject;
        line(format!(
            "subject: {}{}{}",
            if sub.names.is_empty() {
                "unnamed".into()
            } else {
                sub.names.join(", ")
            },
            sub.mass_kg
                .map(|m| format!(", {m:.1} kg"))
                .unwrap_or_default(),
            sub.height_m
                .map(|h| format!(", {h:.3} m"))
                .unwrap_or_default()
        ));
        for w in &s.warnings {
            line(format!("warning: {w}"));
        }
        out
    }

    fn to_json<T: serde::Serialize>(v: &T) -> Result<serde_json::Value, String> {
        serde_json::to_value(v).map_err(|e| e.to_string())
    }

    /// `--map MARKER=LABEL` arguments as mapping overrides.
    fn parse_map(map: &[String]) -> Result<std::collections::BTreeMap<String, String>, String> {
        let mut overrides = std::collections::BTreeMap::new();
        for m in map {
            let (marker, label) = m
                .split_once('=')
                .filter(|(a, b)| !a.trim().is_empty() && !b.trim().is_empty())
                .ok_or_else(|| format!("--map {m}: expected MARKER=LABEL"))?;
            overrides.insert(marker.trim().to_string(), label.trim().to_string());
        }
        Ok(overrides)
    }

    fn inspect(
        file: &Path,
        json: bool,
        map: &[String],
        condition: &ConditionArgs,
    ) -> Result<(), String> {
        let overrides = parse_map(map)?;
        let c = read_c3d(file)?;
        let spec = condition.spec(true)?;
        let (_, report) =
            signal::condition(&c, &spec).map_err(|e| format!("{}: {e}", file.display()))?;
        let map = mapping::map_labels(
            &c.points.labels,
            &c.points.descriptions,
            &c.subject.label_prefixes,
            mapping::PLUG_IN_GAIT,
            &overrides,
        );
        // Residual analysis's choice per point, when asked for.
        let chosen: Vec<(&signal::MarkerReport, f64, f64)> = report
            .markers
            .iter()
            .filter_map(|m| Some((m, m.cutoff_hz?, m.noise_mm?)))
            .collect();
        let pairs: Vec<(f64, f64)> = chosen.iter().map(|c| (c.1, c.2)).collect();
        if json {
            let mut v = to_json(&c.summary())?;
            if condition.residual_analysis {
                v["residual_analysis"] = chosen
                    .iter()
                    .map(|(m, c, n)| {
                        let mut e =
                            serde_json::json!({"label": m.label, "cutoff_hz": c, "noise_mm": n});
                        if let Some(r) = m.raised {
                            e["raised"] = serde_json::json!(r);
                        }
                        e
                    })
                    .collect();
            }
            let gaps: Vec<_> = report
                .markers
                .iter()
                .filter(|m| !(m.filled.is_empty() && m.gaps.is_empty() && m.dropped.is_empty()))
                .collect();
            v["gaps"] = to_json(&gaps)?;
            v["no_data"] = to_json(&report.no_data)?;
            v["filter"] = to_json(&report.filter)?;
            v["mapping"] = to_json(&map)?;
            v["up_axis"] = to_json(&report.up_axis)?;
            v["conditioning_warnings"] = to_json(&report.warnings)?;
            let s = serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?;
            println!("{s}");
        } else {
            print!("{}", inspect_text(&c));
            let up = &report.up_axis;
            println!("up axis: {} (from {})", up.axis, up.source);
            let missing = if map.missing.is_empty() {
                String::new()
            } else {
                format!("; missing {}", map.missing.join(" "))
            };
            println!(
                "Plug-in Gait markers: {} of {} mapped{missing}",
                map.mapped.len(),
                mapping::PLUG_IN_GAIT.len()
            );
            // A trial of clusters alone: what `reconstruct` will scale from.
            let clusters = markerspace::model::clusters::Clusters::of(
                &c.points.labels,
                &c.subject.label_prefixes,
            );
            if markerspace::reconstruct::scales_from_clusters(&c, &clusters) {
                println!(
                    "technical clusters: {} (no pelvis landmarks: reconstruct scales the model from the clusters' motion)",
                    markerspace::model::clusters::describe(&clusters, &c.points.labels)
                );
            }
            // What reconstruct leaves out of the clusters (a ghost or mislabel drifting off).
            if let Ok(to_m) = c.points.unit_to_metres() {
                use markerspace::signal::rigid::{
                    drop_samples_off_their_cluster, off_cluster_warnings,
                };
                if let Some((_, off)) =
                    drop_samples_off_their_cluster(&c.points, to_m, &clusters.rigid_sets())
                {
                    for w in off_cluster_warnings(&off, &c.points.labels, c.points.first_frame) {
                        println!("{w}");
                    }
                }
            }
            if let Some(text) = markerspace::signal::residual::describe_choices(&pairs) {
                println!("residual analysis: {text} ({} points)", pairs.len());
            }
            let raised: Vec<String> = chosen
                .iter()
                .filter_map(|(m, c, _)| {
                    let r = m.raised?;
                    Some(format!(
                        "{} {c:.1}→{:.1} Hz ({} frames)",
                        m.label, r.max_cutoff_hz, r.frames
                    ))
                })
                .collect();
            if !raised.is_empty() {
                println!("raised through bursts: {}", raised.join(", "));
            }
            let from_neighbours: Vec<String> = report
                .markers
                .iter()
                .flat_map(|m| {
                    m.filled_from_neighbours.iter().map(move |g| {
                        format!(
                            "{} frames {}–{} (from {})",
                            m.label,
                            g.gap.frame,
                            g.gap.frame as usize + g.gap.len - 1,
                            g.from.join(", ")
                        )
                    })
                })
                .collect();
            if !from_neighbours.is_empty() {
                println!(
                    "gaps filled from rigid neighbours: {}",
                    from_neighbours.join("; ")
                );
            }
            for w in &report.warnings {
                println!("conditioning: {w}");
            }
        }
        Ok(())
    }

    fn markers(
        file: &Path,
        csv: &Path,
        units: Units,
        with_state: bool,
        condition: &ConditionArgs,
    ) -> Result<(), String> {
        let c = read_c3d(file)?;
        let f = std::fs::File::create(csv)
            .map_err(|e| format!("cannot create {}: {e}", csv.display()))?;
        let mut w = std::io::BufWriter::new(f);
        let unit = match units {
            Units::Mm => LengthUnit::Mm,
            Units::M => LengthUnit::M,
        };
        let written = if condition.conditions() || with_state || matches!(units, Units::M) {
            let spec = condition.spec(false)?;
            let (t, report) =
                signal::condition(&c, &spec).map_err(|e| format!("{}: {e}", file.display()))?;
            for warning in &report.warnings {
                eprintln!("warning: {warning}");
            }
            markerspace::export::write_trajectories_csv(&t, unit, with_state, &mut w)
                .and_then(|()| std::io::Write::flush(&mut w))
                .map_err(|e| e.to_string())
        } else {
            markerspace::export::write_markers_csv(&c.points, &mut w)
                .and_then(|()| std::io::Write::flush(&mut w).map_err(Into::into))
                .map_err(|e| e.to_string())
        };
        written.map_err(|e| format!("{}: {e}", csv.display()))?;
        eprintln!(
            "wrote {} frames of {} markers to {}",
            c.points.frames,
            c.points.count(),
            csv.display()
        );
        Ok(())
    }

    fn print_fit(s: &model::scale::Scaled) {
        eprintln!(
            "scaled to {:.1} kg ({}), {:.3} m ({}), {:?} table ({}): thigh {:.3} m, shank {:.3} m, upper arm {:.3} m, forearm {:.3} m",
            s.mass_kg,
            s.mass_source,
            s.height_m,
            s.height_source,
            s.sex,
            s.sex_source,
            s.dimensions.thigh,
            s.dimensions.shank,
            s.dimensions.upper_arm,
            s.dimensions.forearm
        );
        eprintln!(
            "static fit: RMS {:.2} mm, max {:.2} mm over {} placed markers",
            s.rms_mm,
            s.max_mm,
            s.markers.len()
        );
        for m in &s.markers {
            eprintln!(
                "  {:5} ({:10}) RMS {:5.2} mm, max {:5.2} mm, moved {:5.1} mm from the generic model",
                m.name, m.label, m.rms_mm, m.max_mm, m.moved_mm
            );
        }
        if !s.unplaced.is_empty() {
            eprintln!(
                "not in the trial (generic positions kept): {}",
                s.unplaced.join(" ")
            );
        }
        for w in &s.warnings {
            eprintln!("warning: {w}");
        }
    }

    impl RunArgs {
        fn settings(&self) -> Result<markerspace::reconstruct::Settings, String> {
            let mut settings = markerspace::reconstruct::Settings {
                variant: match self.variant {
                    VariantArg::Default => model::default::Variant::Default,
                    VariantArg::Paper => model::default::Variant::Paper,
                },
                sex: SexArg::table(self.sex),
                mass_kg: self.mass,
                height_m: self.height,
                substeps: self.substeps,
                max_step_mm: self.max_step_mm,
                appearance_blend_s: self.appearance_blend,
                ..Default::default()
            };
            if !(self.appearance_blend.is_finite() && (0.0..=2.0).contains(&self.appearance_blend))
            {
                return Err(format!(
                    "--appearance-blend {}: expected 0 to 2 s",
                    self.appearance_blend
                ));
            }
            if let Some(n) = self.substeps {
                let most = markerspace::reconstruct::MAX_SUBSTEPS;
                if !(1..=most).contains(&n) {
                    return Err(format!(
                        "--substeps {n}: expected 1 to {most} (control steps per frame)"
                    ));
                }
            }
            if !(self.max_step_mm.is_finite() && (0.1..=1000.0).contains(&self.max_step_mm)) {
                return Err(format!(
                    "--max-step-mm {}: expected 0.1 to 1000",
                    self.max_step_mm
                ));
            }
            if !(self.refresh_mm.is_finite() && (0.0..=1000.0).contains(&self.refresh_mm)) {
                return Err(format!(
                    "--refresh-mm {}: expected 0 to 1000",
                    self.refresh_mm
                ));
            }
            settings.control.refresh_m = self.refresh_mm / 1000.0;
            if let Some(f) = settings.condition.filter.as_mut() {
                if let Some(hz) = self.cutoff {
                    if !(hz.is_finite() && hz > 0.0) {
                        return Err(format!("--cutoff {hz}: expected a positive frequency (Hz)"));
                    }
                    f.cutoff_hz = hz;
                }
                f.residual_analysis = !self.fixed_cutoff;
                f.time_varying = !self.steady_cutoff;
                f.odd_padding = self.odd_padding;
            }
            if let Some(kp) = self.kp {
                if !(kp.is_finite() && kp > 0.0 && kp < 1e6) {
                    return Err(format!(
                        "--kp {kp}: expected a positive stiffness below 1e6"
                    ));
                }
                settings.control.levels = vec![markerspace::control::Gains::critical(kp)];
            }
            if let Some(g) = &self.gains {
                settings.control.levels =
                    markerspace::control::Gains::parse_levels(g).map_err(|e| format!("--{e}"))?;
            }
            if let Some(p) = &self.posture {
                settings.control.posture =
                    markerspace::control::Gains::parse(p).map_err(|e| format!("--posture: {e}"))?;
            }
            if self.joint_limits {
                settings.control.limit_margin = Some(0.05);
            }
            if self.no_joint_limits {
                settings.control.limit_margin = None;
            }
            settings.control.root_first = !self.no_root_first;
            settings.refine_markers = !self.no_refine_markers;
            settings.spine = match self.spine {
                SpineArg::Auto => model::scale::Spine::Auto,
                SpineArg::Rigid => model::scale::Spine::Rigid,
                SpineArg::Thoracic => model::scale::Spine::Thoracic,
            };
            settings.check_swaps = !self.no_swap_check;
            settings.extra_markers = !self.no_extra_markers;
            settings.force_plates = !self.no_force_plates;
            settings.mapping = parse_map(&self.map)?;
            if let Some(eps) = self.singular_threshold {
                if !(eps.is_finite() && eps > 0.0 && eps < 1.0) {
                    return Err(format!(
                        "--singular-threshold {eps}: expected between 0 and 1"
                    ));
                }
                settings.singular_threshold = Some(eps);
            }
            settings.level_rule = self.levels.map(|l| match l {
                LevelsArg::RootFirst => markerspace::control::hierarchy::LevelRule::RootFirst,
                LevelsArg::Paper => markerspace::control::hierarchy::LevelRule::Paper,
            });
            if let Some(h) = &self.hierarchy {
                let text = std::fs::read_to_string(h)
                    .map_err(|e| format!("cannot read {}: {e}", h.display()))?;
                settings.hierarchy =
                    Some(serde_json::from_str(&text).map_err(|e| format!("{}: {e}", h.display()))?);
            }
            if let Some(m) = self.mass {
                if !(m.is_finite() && (1.0..=500.0).contains(&m)) {
                    return Err(format!("--mass {m}: expected 1 to 500 kg"));
                }
            }
            if let Some(h) = self.height {
                if !(h.is_finite() && (0.3..=2.8).contains(&h)) {
                    return Err(format!("--height {h}: expected 0.3 to 2.8 m"));
                }
            }
            Ok(settings)
        }
    }

    /// Reconstruct one trial into `out`; returns its summary.
    fn reconstruct_one(
        trial: &Path,
        static_trial: Option<&c3d::C3d>,
        settings: &markerspace::reconstruct::Settings,
        out: &Path,
        bar: Option<&indicatif::ProgressBar>,
    ) -> Result<markerspace::reconstruct::Summary, String> {
        let c = read_c3d(trial)?;
        let start = std::time::Instant::now();
        let r = markerspace::reconstruct::reconstruct(
            &c,
            static_trial,
            settings,
            &mut |done, total| {
                if let Some(b) = bar {
                    b.set_length(total as u64);
                    b.set_position(done as u64);
                }
                true
            },
            &|| start.elapsed().as_secs_f64(),
        )
        .map_err(|e| format!("{}: {e}", trial.display()))?;
        std::fs::create_dir_all(out)
            .map_err(|e| format!("cannot create {}: {e}", out.display()))?;
        write_outputs(&r, &c, trial, out)?;
        Ok(r.summary)
    }

    /// A pool of `threads` workers (all cores when `None`); 0 is refused.
    fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, String> {
        if threads == Some(0) {
            return Err("--threads 0: expected at least 1".into());
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads.unwrap_or(0))
            .build()
            .map_err(|e| format!("--threads: {e}"))
    }

    fn is_static_name(p: &Path) -> bool {
        let n = p
            .file_stem()
            .map(|s| s.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        n.contains("static") || n.contains("cal")
    }

    /// The static trial for `trial` among a folder's `statics`: the only one; or, of several
    /// (trials of different subjects in one folder), the one whose name shares the longest
    /// start with the trial's, at least 3 characters (`pig_gait` → `pig_static`); else none
    /// (the trial is then scaled to its own first 50 ms).
    fn static_for(trial: &Path, statics: &[&PathBuf]) -> Option<PathBuf> {
        if statics.len() == 1 {
            return Some(statics[0].clone());
        }
        let stem = |p: &Path| {
            p.file_stem()
                .map(|s| s.to_string_lossy().to_lowercase())
                .unwrap_or_default()
        };
        let t = stem(trial);
        statics
            .iter()
            .map(|s| {
                let common = stem(s)
                    .chars()
                    .zip(t.chars())
                    .take_while(|(a, b)| a == b)
                    .count();
                (common, *s)
            })
            .filter(|&(common, _)| common >= 3)
            .max_by_key(|&(common, _)| common)
            .map(|(_, s)| s.clone())
    }

    fn batch(
        inputs: &[PathBuf],
        run: &RunArgs,
        out: &Path,
        threads: Option<usize>,
    ) -> Result<(), String> {
        use rayon::prelude::*;
        let settings = run.settings()?;
        // (trial, its static trial)
        let mut jobs: Vec<(PathBuf, Option<PathBuf>)> = Vec::new();
        let is_c3d = |p: &Path| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("c3d"));
        let c3ds_in = |dir: &Path| -> Result<Vec<PathBuf>, String> {
            let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
                .map_err(|e| format!("cannot read {}: {e}", dir.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| is_c3d(p))
                .collect();
            files.sort();
            Ok(files)
        };
        // A folder's .c3d files, or a pattern's (`'data/*.c3d'`, `'S01/walk_??.c3d'`: a shell
        // that does not expand it, or a quoted one, passes it as written): each trial takes a
        // static trial of its own folder (for a pattern, matched or not: the pattern picks the
        // trials, the folder holds the subject's static).
        let mut statics_in: std::collections::HashMap<PathBuf, Vec<PathBuf>> = Default::default();
        let mut pair = |files: Vec<PathBuf>, jobs: &mut Vec<(PathBuf, Option<PathBuf>)>| {
            for f in files.into_iter().filter(|p| !is_static_name(p)) {
                let dir = f.parent().filter(|d| !d.as_os_str().is_empty());
                let statics = statics_in
                    .entry(dir.unwrap_or(Path::new(".")).to_path_buf())
                    .or_insert_with_key(|d| {
                        let all = c3ds_in(d).unwrap_or_default();
                        all.into_iter().filter(|p| is_static_name(p)).collect()
                    });
                let st = run
                    .static_trial
                    .clone()
                    .or_else(|| static_for(&f, &statics.iter().collect::<Vec<_>>()));
                jobs.push((f, st));
            }
        };
        for input in inputs {
            let text = input.to_string_lossy();
            if input.is_dir() {
                pair(c3ds_in(input)?, &mut jobs);
            } else if !input.exists() && text.contains(['*', '?', '[']) {
                let matches =
                    glob::glob(&text).map_err(|e| format!("{text}: not a valid pattern: {e}"))?;
                let mut files = Vec::new();
                for m in matches {
                    let m = m.map_err(|e| format!("{text}: {e}"))?;
                    if m.is_file() && is_c3d(&m) {
                        files.push(m);
                    }
                }
                if files.is_empty() {
                    return Err(format!("{text}: no .c3d file matches this pattern"));
                }
                files.sort();
                pair(files, &mut jobs);
            } else {
                jobs.push((input.clone(), run.static_trial.clone()));
            }
        }
        if jobs.is_empty() {
            return Err("no trials found".into());
        }
        let pool = thread_pool(threads)?;
        let results: Vec<(PathBuf, Result<markerspace::reconstruct::Summary, String>)> = pool
            .install(|| {
                jobs.par_iter()
                    .map(|(trial, st)| {
                        let stem = trial
                            .file_stem()
                            .map(|s| s.to_string_lossy().into_owned())
                            .unwrap_or_default();
                        let res = (|| {
                            let st = match st {
                                Some(p) => Some(read_c3d(p)?),
                                None => None,
                            };
                            reconstruct_one(trial, st.as_ref(), &settings, &out.join(&stem), None)
                        })();
                        (trial.clone(), res)
                    })
                    .collect()
            });
        // Beside each trial's errors, its worst marker (by its largest error, with its RMS
        // and max) and its segment with the highest rigid floor: what no rigid model beats.
        println!(
            "{:30} {:>7} {:>9} {:>9} {:>9}  {:24} {:20}  status",
            "trial",
            "frames",
            "RMS mm",
            "max mm",
            "× real",
            "worst marker (RMS/max)",
            "rigid floor (RMS)"
        );
        let mut failed = 0;
        for (trial, r) in &results {
            let name = trial
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            match r {
                Ok(s) => {
                    let worst = s
                        .markers
                        .iter()
                        .max_by(|a, b| a.1.max_mm.total_cmp(&b.1.max_mm))
                        .map_or("-".to_string(), |(n, m)| {
                            format!("{n} {:.1}/{:.1}", m.rms_mm, m.max_mm)
                        });
                    let floor = s
                        .rigid_floor
                        .first()
                        .map_or("-".to_string(), |f| format!("{} {:.1}", f.body, f.rms_mm));
                    println!(
                        "{name:30} {:>7} {:>9.2} {:>9.2} {:>9.1}  {worst:24} {floor:20}  ok",
                        s.frames, s.rms_mm, s.max_mm, s.realtime_factor
                    )
                }
                Err(e) => {
                    failed += 1;
                    println!(
                        "{name:30} {:>7} {:>9} {:>9} {:>9}  {:24} {:20}  {e}",
                        "-", "-", "-", "-", "-", "-"
                    );
                }
            }
        }
        if failed == results.len() {
            return Err(format!("all {failed} trials failed"));
        }
        Ok(())
    }

    /// The reconstruction's files (`trial`: the file `c` was read from, for the messages),
    /// each written by a task of its own on the current thread pool (`--threads`).
    fn write_outputs(
        r: &markerspace::reconstruct::Reconstruction,
        c: &c3d::C3d,
        trial: &Path,
        dir: &Path,
    ) -> Result<(), String> {
        use markerspace::export;
        use rayon::prelude::*;
        type Writer<'a> = Box<dyn Fn(&mut Vec<u8>) -> Result<(), String> + Sync + 'a>;
        let io = |f: fn(
            &markerspace::reconstruct::Reconstruction,
            &mut Vec<u8>,
        ) -> std::io::Result<()>|
         -> Writer<'_> { Box::new(move |b| f(r, b).map_err(|e| e.to_string())) };
        let dofs = |what: export::DofQuantity| -> Writer<'_> {
            Box::new(move |b| export::write_dof_csv(r, what, b).map_err(|e| e.to_string()))
        };
        let text = |t: String, b: &mut Vec<u8>| {
            b.extend_from_slice(t.as_bytes());
            Ok(())
        };
        let files: Vec<(&str, Writer<'_>)> = vec![
            (
                "summary.json",
                Box::new(move |b| {
                    text(
                        serde_json::to_string_pretty(&r.summary).map_err(|e| e.to_string())?,
                        b,
                    )
                }),
            ),
            ("qpos.csv", io(export::write_qpos_csv)),
            ("qvel.csv", dofs(export::DofQuantity::Velocity)),
            ("qacc.csv", dofs(export::DofQuantity::Acceleration)),
            ("qfrc_applied.csv", dofs(export::DofQuantity::Force)),
            ("joint_angles.mot", io(export::write_mot)),
            (
                "joint_velocities.mot",
                Box::new(move |b| export::write_rates_mot(r, false, b).map_err(|e| e.to_string())),
            ),
            (
                "joint_accelerations.mot",
                Box::new(move |b| export::write_rates_mot(r, true, b).map_err(|e| e.to_string())),
            ),
            ("joint_torques.sto", io(export::write_sto)),
            ("joint_powers.sto", io(export::write_powers_sto)),
            ("gait_cycles.csv", io(export::write_gait_cycles_csv)),
            ("grf.mot", io(export::write_grf_mot)),
            ("external_loads.xml", io(export::write_external_loads_xml)),
            (
                "markers.trc",
                Box::new(move |b| {
                    export::write_trc(r, "markers.trc", b).map_err(|e| e.to_string())
                }),
            ),
            ("bodies.csv", io(export::write_bodies_csv)),
            (
                "skeleton.json",
                Box::new(move |b| text(export::skeleton_json(r), b)),
            ),
            (
                "model.xml",
                Box::new(move |b| text(model::mjcf::to_mjcf(&r.model, r.trajectories.gravity), b)),
            ),
            // The trial's own C3D with the results added as points.
            (
                "results.c3d",
                Box::new(move |b| {
                    let bytes = export::write_results_c3d(r, c)
                        .map_err(|e| format!("{}: results.c3d: {e}", trial.display()))?;
                    b.extend_from_slice(&bytes);
                    Ok(())
                }),
            ),
        ];
        // As the page's bundle: the strides and the ground reactions only where the trial has
        // them (an external_loads.xml without loads would give OpenSim's inverse dynamics no
        // ground reactions without a word), and none left from an earlier run in this folder.
        let has_strides = !r.summary.gait_cycles.is_empty();
        let has_loads = !r.summary.ground_reactions.is_empty();
        let (files, absent): (Vec<_>, Vec<_>) =
            files.into_iter().partition(|(name, _)| match *name {
                "gait_cycles.csv" => has_strides,
                "grf.mot" | "external_loads.xml" => has_loads,
                _ => true,
            });
        for (name, _) in &absent {
            let path = dir.join(name);
            if path.is_file() {
                std::fs::remove_file(&path)
                    .map_err(|e| format!("cannot remove the earlier {}: {e}", path.display()))?;
            }
        }
        files.par_iter().try_for_each(|(name, write)| {
            let mut buf = Vec::new();
            write(&mut buf)?;
            std::fs::write(dir.join(name), buf)
                .map_err(|e| format!("cannot write {}: {e}", dir.join(name).display()))
        })
    }

    const GRAVITY: [f64; 3] = [0.0, 0.0, -markerspace::signal::GRAVITY];

    fn write_file(path: &Path, text: &str) -> Result<(), String> {
        std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
    }

    #[derive(serde::Deserialize)]
    struct State {
        qpos: Vec<f64>,
        qvel: Vec<f64>,
    }

    fn dynamics_at_states(
        m: &model::Model,
        mjcf: &Path,
        states: &Path,
        out: &Path,
    ) -> Result<(), String> {
        write_file(mjcf, &model::mjcf::to_mjcf(m, GRAVITY))?;
        let text = std::fs::read_to_string(states)
            .map_err(|e| format!("cannot read {}: {e}", states.display()))?;
        let states: Vec<State> =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", states.display()))?;
        let mut data = dynamics::Data::new(m);
        let mut results = Vec::with_capacity(states.len());
        for (i, s) in states.iter().enumerate() {
            if s.qpos.len() != m.nq || s.qvel.len() != m.nv {
                return Err(format!(
                    "state {i}: {} qpos and {} qvel given, the model has nq {} and nv {}",
                    s.qpos.len(),
                    s.qvel.len(),
                    m.nq,
                    m.nv
                ));
            }
            data.qpos.copy_from_slice(&s.qpos);
            data.qvel.copy_from_slice(&s.qvel);
            dynamics::kinematics(m, &mut data);
            dynamics::velocities(m, &mut data);
            dynamics::bias_forces(m, &mut data);
            dynamics::crba(m, &mut data);
            let nv = m.nv;
            let mass: Vec<&[f64]> = data.mass_matrix.chunks(nv).collect();
            let sites: serde_json::Map<String, serde_json::Value> = m
                .marker_name
                .iter()
                .zip(&data.marker_pos)
                .map(|(n, p)| (n.clone(), serde_json::json!([p.x, p.y, p.z])))
                .collect();
            results.push(serde_json::json!({
                "mass_matrix": mass,
                "bias": data.bias,
                "sites": sites,
            }));
        }
        let s = serde_json::to_string(&results).map_err(|e| e.to_string())?;
        write_file(out, &s)
    }

    fn run(cli: Cli) -> Result<(), String> {
        match cli.command {
            Command::Info { json } => {
                let info = markerspace::core_info();
                if json {
                    let s = serde_json::to_string_pretty(&info).map_err(|e| e.to_string())?;
                    println!("{s}");
                } else {
                    let build = if info.release { "release" } else { "debug" };
                    println!("{} {} ({}, {build})", info.name, info.version, info.arch);
                }
            }
            Command::Inspect {
                file,
                json,
                map,
                condition,
            } => inspect(&file, json, &map, &condition)?,
            Command::Markers {
                file,
                csv,
                units,
                with_state,
                condition,
            } => markers(&file, &csv, units, with_state, &condition)?,
            Command::Synth {
                motion,
                out,
                static_out,
                truth,
                noise_mm,
                gaps,
                seed,
                duration,
                thoracic,
                hide,
            } => {
                let spec = markerspace::synth::SynthSpec {
                    motion: match motion {
                        MotionArg::Throw => markerspace::synth::Motion::Throw,
                        MotionArg::Gait => markerspace::synth::Motion::Gait,
                        MotionArg::Reach => markerspace::synth::Motion::Reach,
                    },
                    noise_mm,
                    gaps,
                    seed,
                    duration_s: duration,
                    thoracic,
                    ..Default::default()
                };
                let mut s = markerspace::synth::synthesize(&spec)?;
                for h in &hide {
                    let (labels, span) = h.split_once('@').ok_or_else(|| {
                        format!("--hide {h}: expected LABEL[,LABEL…]@FROM-TO (seconds)")
                    })?;
                    let secs = span.split_once('-').and_then(|(a, b)| {
                        Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?))
                    });
                    let p = &mut s.trial.points;
                    let frames = match secs {
                        Some((a, b)) if a.is_finite() && b.is_finite() && a >= 0.0 && b > a => {
                            let at = |t: f64| ((t * p.rate).round() as usize).min(p.frames);
                            at(a)..at(b)
                        }
                        _ => {
                            return Err(format!(
                                "--hide {h}: expected FROM-TO in seconds, FROM ≥ 0 and TO > FROM"
                            ))
                        }
                    };
                    let labels: Vec<&str> = labels.split(',').map(str::trim).collect();
                    markerspace::synth::occlude(p, &labels, frames)
                        .map_err(|e| format!("--hide {h}: {e}"))?;
                }
                let write_c3d = |c: &c3d::C3d, p: &Path| -> Result<(), String> {
                    let bytes = c3d::write(c).map_err(|e| e.to_string())?;
                    std::fs::write(p, bytes)
                        .map_err(|e| format!("cannot write {}: {e}", p.display()))
                };
                write_c3d(&s.trial, &out)?;
                if let Some(p) = static_out {
                    write_c3d(&s.static_trial, &p)?;
                }
                if let Some(p) = truth {
                    write_file(
                        &p,
                        &serde_json::to_string(&s.truth).map_err(|e| e.to_string())?,
                    )?;
                }
                eprintln!(
                    "wrote {} frames of {} markers ({:.1} s at {} Hz) to {}",
                    s.trial.points.frames,
                    s.trial.points.count(),
                    s.trial.points.frames as f64 / s.trial.points.rate,
                    s.trial.points.rate,
                    out.display()
                );
            }
            Command::Bench {
                duration,
                repeat,
                json,
            } => super::bench_throw(duration, repeat, json)?,
            Command::Reconstruct {
                trial,
                run,
                out,
                threads,
            } => {
                let pool = thread_pool(threads)?;
                let settings = run.settings()?;
                let st = match &run.static_trial {
                    Some(p) => Some(read_c3d(p)?),
                    None => None,
                };
                let bar = indicatif::ProgressBar::new(0);
                if !std::io::IsTerminal::is_terminal(&std::io::stderr()) {
                    bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
                }
                bar.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{bar:40} {pos}/{len} frames, {per_sec}, ETA {eta}",
                    )
                    .map_err(|e| e.to_string())?,
                );
                let s = pool.install(|| {
                    reconstruct_one(&trial, st.as_ref(), &settings, &out, Some(&bar))
                })?;
                bar.finish_and_clear();
                let c = &s.step_cost;
                eprintln!(
                    "set-up {:.1} ms ({}); per control step: kinematics + bias {:.1} µs, mass-matrix factor {:.1} µs, markers' J̇q̇ {:.1} µs, control law {:.1} µs ({:.1} µs forming the task structure, at {} of {} steps; {:.1} µs solving the one formed before), integration {:.1} µs, the rest (sampling, recording) {:.1} µs",
                    c.setup_ms, super::setup_breakdown(&c.setup), c.kinematics_us, c.factor_us, c.marker_bias_us, c.control_us, c.control_formed_us, c.formations, c.steps, c.control_reused_us, c.integration_us, c.other_us
                );
                eprintln!(
                    "{} frames ({:.2} s) in {:.2} s: {:.1}× real time, {} substeps; marker RMS {:.2} mm, max {:.2} mm, {} frames over 20 mm",
                    s.frames, s.duration_s, s.wall_s, s.realtime_factor, s.substeps, s.rms_mm, s.max_mm, s.frames_over_20mm
                );
                if !s.ground_reactions.is_empty() {
                    let list: Vec<String> = s
                        .ground_reactions
                        .iter()
                        .map(|c| {
                            format!(
                                "plate {} on {} frames {}–{} (peak {:.0} N{})",
                                c.platform,
                                c.body,
                                c.frames[0],
                                c.frames[1],
                                c.peak_n,
                                c.cutoff_hz.map_or(String::new(), |f| format!(
                                    ", low-passed at {f:.1} Hz"
                                ))
                            )
                        })
                        .collect();
                    let supported = s.root_residual.single_support.map_or(String::new(), |r| {
                        format!(
                            ", {:.0} % over the {} frames of single support on the plates",
                            r.force_rms_percent_weight, r.frames
                        )
                    });
                    eprintln!(
                        "ground reactions applied: {}; pelvis residual force {:.0} % of the weight (RMS){supported}",
                        list.join(", "),
                        s.root_residual.force_rms_percent_weight
                    );
                }
            }
            Command::Batch {
                inputs,
                run,
                out,
                threads,
            } => batch(&inputs, &run, &out, threads)?,
            Command::Model { model, mjcf, json } => {
                let m = model.model(true)?;
                if let Some(p) = mjcf {
                    write_file(&p, &model::mjcf::to_mjcf(&m, GRAVITY))?;
                }
                if let Some(p) = json {
                    let s =
                        serde_json::to_string_pretty(&m.description).map_err(|e| e.to_string())?;
                    write_file(&p, &s)?;
                }
                eprintln!(
                    "model {}: {} bodies, nq {}, nv {}, {} markers, {:.2} kg",
                    m.name,
                    m.nbody,
                    m.nq,
                    m.nv,
                    m.marker_name.len(),
                    m.total_mass()
                );
            }
            Command::Dynamics {
                model,
                mjcf,
                states,
                out,
            } => dynamics_at_states(&model.model(false)?, &mjcf, &states, &out)?,
        }

        Ok(())
    }

    pub fn main() -> ExitCode {
        match run(Cli::parse()) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        }
    }
}

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

/// The CLI is native only; the wasm build of this target does nothing.
#[cfg(target_arch = "wasm32")]
fn main() {}

/// `markerspace bench`.
#[cfg(not(target_arch = "wasm32"))]
fn bench_throw(duration: f64, repeat: usize, json: bool) -> Result<(), String> {
    if !(1..=100).contains(&repeat) {
        return Err(format!("--repeat {repeat}: between 1 and 100 runs"));
    }
    use markerspace::model::default::Variant;
    let t0 = std::time::Instant::now();
    let clock = move || t0.elapsed().as_secs_f64();
    let mut rows = Vec::new();
    // The default; the task structure formed at every step (one rate); the root inside
    // level 1's solve; the paper's model.
    // The runs of the configurations alternate, so that a machine whose speed drifts
    // (a shared one) slows them alike.
    let configs = [
        (Variant::Default, true, None),
        (Variant::Default, true, Some(0.0)),
        (Variant::Default, false, None),
        (Variant::Paper, true, None),
    ];
    let mut best: Vec<Option<markerspace::reconstruct::Summary>> = vec![None; configs.len()];
    // The order rotates from one round to the next, so that no configuration always runs
    // right after the same one (the default's set-up measured twice the others' when it
    // always followed the paper's run).
    for round in 0..repeat {
        for k in 0..configs.len() {
            let i = (k + round) % configs.len();
            let (v, root_first, refresh) = configs[i];
            let s =
                markerspace::reconstruct::benchmark_throw(duration, v, root_first, refresh, &clock)
                    .map_err(|e| e.to_string())?;
            if best[i].as_ref().is_none_or(|b| s.wall_s < b.wall_s) {
                best[i] = Some(s);
            }
        }
    }
    for (&(v, root_first, refresh), b) in configs.iter().zip(best) {
        rows.push((v, root_first, refresh, b.expect("at least one run")));
    }
    let (fast_us, solve_us, dense_us) = control_step_costs();
    if json {
        let out: Vec<serde_json::Value> = rows
            .iter()
            .map(|(v, root_first, refresh, s)| {
                serde_json::json!({
                    "variant": v,
                    "root_first": root_first,
                    "formed_every_step": refresh.is_some(),
                    "duration_s": s.duration_s,
                    "wall_s": s.wall_s,
                    "realtime_factor": s.realtime_factor,
                    "rms_mm": s.rms_mm,
                    "max_mm": s.max_mm,
                    "step_cost": s.step_cost,
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "throw": out,
                "control_step_us": { "fast": fast_us, "solve_formed": solve_us, "dense_reference": dense_us },
            })
        );
        return Ok(());
    }
    println!(
        "Synthetic throw, {duration} s at 120 Hz, 40 markers, one thread (conditioning + scaling + simulation), fastest of {repeat} runs:"
    );
    println!("model                DOF  wall s  real time  set-up ms  steps  µs/step: kin  factor  J̇q̇  control (formed / solved, formed at %)  integ  rest  | RMS mm  max mm");
    for (v, root_first, refresh, s) in &rows {
        let c = &s.step_cost;
        let dof = markerspace::model::Model::build(&markerspace::model::default::generic(
            *v,
            &markerspace::model::default::Subject::default(),
        ))
        .map(|m| m.nv)
        .unwrap_or(0);
        println!(
            "{:20} {:3} {:7.3} {:8.1}×  {:9.1}  {:5}  {:12.1} {:7.1} {:4.1} {:8.1} ({:5.1} / {:4.1}, {:3.0} %)  {:21.1} {:5.1}  | {:6.2} {:7.2}",
            format!(
                "{v:?}{}{}",
                if *root_first { "" } else { " no root 1st" },
                if refresh.is_some() { " every step" } else { "" }
            )
            .to_lowercase(),
            dof,
            s.wall_s,
            s.realtime_factor,
            c.setup_ms,
            c.steps,
            c.kinematics_us,
            c.factor_us,
            c.marker_bias_us,
            c.control_us,
            c.control_formed_us,
            c.control_reused_us,
            100.0 * c.formations as f64 / c.steps.max(1) as f64,
            c.integration_us,
            c.other_us,
            s.rms_mm,
            s.max_mm
        );
    }
    if let Some((_, _, _, s)) = rows.first() {
        println!(
            "Set-up of the default: {}",
            setup_breakdown(&s.step_cost.setup)
        );
    }
    println!(
        "One control step, default model, automatic hierarchy (root first): fast law {fast_us:.1} µs (of which solving the formed task structure {solve_us:.1} µs: a step between formations), dense reference (n×n projectors, eigen-decompositions) {dense_us:.1} µs: {:.1}× faster",
        dense_us / fast_us
    );
    Ok(())
}

/// The set-up's stages in words (ms).
#[cfg(not(target_arch = "wasm32"))]
fn setup_breakdown(c: &markerspace::reconstruct::SetupCost) -> String {
    let prepared =
        c.conditioning_ms + c.scaling_ms + c.extra_markers_ms + c.refinement_ms + c.joint_fits_ms;
    if prepared == 0.0 {
        // A second pass (at the force platforms' mass) reuses the first pass's preparation.
        return format!(
            "hierarchy and initial pose {:.1}; conditioning, scaling and fits reused from the first pass",
            c.initial_pose_ms
        );
    }
    format!(
        "conditioning {:.1} ms, scaling {:.1}, extra markers {:.1}, placement refinement {:.1}, ankle and shoulder fits {:.1}, hierarchy and initial pose {:.1}",
        c.conditioning_ms,
        c.scaling_ms,
        c.extra_markers_ms,
        c.refinement_ms,
        c.joint_fits_ms,
        c.initial_pose_ms
    )
}

/// One control step of the fast law (forming its task structure) and of the dense reference
/// at the neutral pose of the default model with every marker in its automatic hierarchy
/// (the root first),
/// and the fast law's solve alone of the structure formed (µs, best of 5 runs).
#[cfg(not(target_arch = "wasm32"))]
fn control_step_costs() -> (f64, f64, f64) {
    use markerspace::control::dense::{marker_space_step_dense, DenseControlData};
    use markerspace::control::hierarchy::{levels_by_rule, LevelRule};
    use markerspace::control::{marker_space_step, ControlData};
    use markerspace::control::{ControlSettings, MarkerTarget};
    use markerspace::dynamics::{self, Data};
    use markerspace::model::default::{generic, Subject, Variant};
    let Ok(m) = markerspace::model::Model::build(&generic(Variant::Default, &Subject::default()))
    else {
        return (f64::NAN, f64::NAN, f64::NAN);
    };
    let mut d = Data::new(&m);
    d.qpos[2] = 1.0;
    for (k, w) in d.qvel.iter_mut().enumerate() {
        *w = 0.3 * ((k as f64) * 0.9).cos();
    }
    let q_ref = d.qpos.clone();
    dynamics::state_for_control(&m, &mut d);
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let targets: Vec<Vec<MarkerTarget>> = levels_by_rule(&m, &all, LevelRule::RootFirst)
        .iter()
        .map(|l| {
            l.iter()
                .map(|&mk| {
                    let p = d.marker_pos[mk];
                    MarkerTarget {
                        marker: mk,
                        x: [[p.x + 0.005, p.y, p.z], [0.1, 0.0, 0.0], [0.0, 0.0, 1.0]],
                    }
                })
                .collect()
        })
        .collect();
    let every = ControlSettings {
        refresh_m: 0.0,
        ..ControlSettings::default()
    };
    let s = ControlSettings::default();
    let time = |iters: usize, f: &mut dyn FnMut()| {
        let mut best = f64::MAX;
        for _ in 0..5 {
            let t = std::time::Instant::now();
            for _ in 0..iters {
                f();
            }
            best = best.min(t.elapsed().as_secs_f64() / iters as f64 * 1e6);
        }
        best
    };
    let mut cd = ControlData::new(&m);
    let fast = time(500, &mut || {
        marker_space_step(
            &m,
            &d,
            &mut cd,
            &every,
            std::hint::black_box(&targets),
            &q_ref,
        )
    });
    // The same state again: the structure formed holds.
    let solve = time(500, &mut || {
        marker_space_step(&m, &d, &mut cd, &s, std::hint::black_box(&targets), &q_ref)
    });
    let mut dd = DenseControlData::new(&m);
    let dense = time(50, &mut || {
        marker_space_step_dense(&m, &d, &mut dd, &s, std::hint::black_box(&targets), &q_ref)
    });
    (fast, solve, dense)
}
