//! The `blindspots` binary: builds the study's pipeline and hands the command
//! line to `cli`. All behaviour lives in the library.

use std::process::ExitCode;

fn main() -> ExitCode {
    // Panics are bugs; the runner turns them into errors. Keep the report to
    // one line per panic instead of a backtrace per thread.
    std::panic::set_hook(Box::new(|info| {
        if std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v == "full") {
            eprintln!("{info}\n{}", std::backtrace::Backtrace::force_capture());
        } else {
            eprintln!("internal error: {info}");
        }
    }));
    let pipeline = match blindspots::study::pipeline() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e:#}");
            return blindspots::cli::Exit::Error.into();
        }
    };
    blindspots::cli::main_with(
        &pipeline,
        blindspots::study::ABOUT,
        &blindspots::study::extras(),
        std::env::args_os(),
    )
    .into()
}
