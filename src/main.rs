//! The `markerspace` command line: batch work and checks on the same core as the browser app.

#[cfg(not(target_arch = "wasm32"))]
mod cli {
    use clap::{Parser, Subcommand};
    use markerspace::c3d;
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
            /// Print JSON instead of text.
            #[arg(long)]
            json: bool,
        },
        /// Export marker trajectories as CSV (millimetres; empty cells where invalid).
        Markers {
            /// The C3D file.
            file: PathBuf,
            /// Where to write the CSV.
            #[arg(long, value_name = "OUT.csv")]
            csv: PathBuf,
        },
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
        for (label, valid) in s.labels.iter().zip(&s.valid_frames) {
            let gaps = if *valid < s.frames {
                format!("  ({} invalid frames)", s.frames - valid)
            } else {
                String::new()
            };
            line(format!("  {label}{gaps}"));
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
            Command::Inspect { file, json } => {
                let c = read_c3d(&file)?;
                if json {
                    let s =
                        serde_json::to_string_pretty(&c.summary()).map_err(|e| e.to_string())?;
                    println!("{s}");
                } else {
                    print!("{}", inspect_text(&c));
                }
            }
            Command::Markers { file, csv } => {
                let c = read_c3d(&file)?;
                let f = std::fs::File::create(&csv)
                    .map_err(|e| format!("cannot create {}: {e}", csv.display()))?;
                let mut w = std::io::BufWriter::new(f);
                markerspace::export::write_markers_csv(&c.points, &mut w)
                    .and_then(|()| std::io::Write::flush(&mut w).map_err(Into::into))
                    .map_err(|e| format!("{}: {e}", csv.display()))?;
                eprintln!(
                    "wrote {} frames of {} markers to {}",
                    c.points.frames,
                    c.points.count(),
                    csv.display()
                );
            }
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
