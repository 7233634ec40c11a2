//! `vmp check FILE…`: validate platform files and print a summary of each.

use std::path::PathBuf;
use std::process::ExitCode;

use vmp::config;

#[derive(clap::Args)]
pub struct CheckArgs {
    /// The platform file(s).
    #[arg(required = true)]
    files: Vec<PathBuf>,
}

/// Every file checked, each error printed; 2 if any file was not valid.
pub fn run(args: &CheckArgs) -> ExitCode {
    let mut failed = false;
    for f in &args.files {
        match config::load(f) {
            Ok(p) => {
                print!("{}", vmp::batch::check::summary(&p));
                println!(
                    "  server: the {} dialect, {} pacing",
                    p.server.dialect.name(),
                    p.server.pacing.name()
                );
                print!("{}", vmp::server::output_string::check_lines(&p));
            }
            Err(e) => {
                super::report_error(&e.into());
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::from(super::EXIT_ERROR)
    } else {
        ExitCode::SUCCESS
    }
}
