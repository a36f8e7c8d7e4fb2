//! The `markerspace` command line: batch work and checks on the same core as the browser app.

#[cfg(not(target_arch = "wasm32"))]
mod cli {
    use clap::{Parser, Subcommand};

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
    }

    pub fn main() -> std::process::ExitCode {
        let cli = Cli::parse();
        match cli.command {
            Command::Info { json } => {
                let info = markerspace::core_info();
                if json {
                    match serde_json::to_string_pretty(&info) {
                        Ok(s) => println!("{s}"),
                        Err(e) => {
                            eprintln!("error: {e}");
                            return std::process::ExitCode::FAILURE;
                        }
                    }
                } else {
                    let build = if info.release { "release" } else { "debug" };
                    println!("{} {} ({}, {build})", info.name, info.version, info.arch);
                }
            }
        }
        std::process::ExitCode::SUCCESS
    }
}

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

/// The CLI is native only; the wasm build of this target does nothing.
#[cfg(target_arch = "wasm32")]
fn main() {}
