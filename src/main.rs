//! The `vmp` command line: parse, dispatch to [`cli`], print an error with its whole chain,
//! exit with the command's status.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::dispatch(args) {
        Ok(code) => code,
        Err(e) => {
            cli::report_error(&e);
            ExitCode::from(cli::EXIT_ERROR)
        }
    }
}
