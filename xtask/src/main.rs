//! Project tasks.
//!
//! - `cargo xtask verify [--quick] [--only A,B,C,D]`: the paper's problems
//!   against their references (BENCHMARKS.md); exits non-zero on a failure.

mod metrics;
mod verify;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use verify::Size;

#[derive(Parser)]
#[command(name = "xtask")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the paper's problems and check their tolerances.
    Verify {
        /// The reduced set (minutes on 2 cores; what CI runs).
        #[arg(long)]
        quick: bool,
        /// Only these problems (comma separated: A, B, C, D).
        #[arg(long, value_delimiter = ',')]
        only: Vec<String>,
    },
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Verify { quick, only } => {
            let size = if quick { Size::Quick } else { Size::Full };
            let want = |p: &str| only.is_empty() || only.iter().any(|o| o.eq_ignore_ascii_case(p));
            let mut rows = Vec::new();
            if want("A") {
                rows.extend(verify::problem_a(size));
            }
            if want("B") {
                let cases: &[(&str, f64)] = match size {
                    Size::Quick => &[("rayleigh-taylor-a0.47.ron", 0.4737)],
                    Size::Full => &[
                        ("rayleigh-taylor-a0.47.ron", 0.4737),
                        ("rayleigh-taylor-a0.29.ron", 0.2857),
                        ("rayleigh-taylor-a0.17.ron", 0.1667),
                        ("rayleigh-taylor-a0.5.ron", 0.5),
                    ],
                };
                for (file, atwood) in cases {
                    rows.extend(verify::problem_b(file, *atwood, size));
                }
            }
            if want("C") {
                rows.extend(verify::problem_c(size));
            }
            if want("D") {
                rows.extend(verify::problem_d(size));
            }
            if verify::report(&rows, size) {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
