//! The `blindspots` binary: builds the pipeline of the study the config
//! names (the paper's, or `study = "feedback"`) and hands the command line
//! to `cli`. All behaviour lives in the library.

use std::process::ExitCode;

fn main() -> ExitCode {
    // Panics are bugs; the runner turns them into errors. Keep the report to
    // one line per panic instead of a backtrace per thread.
    // (writeln!, not eprintln!, which would panic again on a failing stderr.)
    std::panic::set_hook(Box::new(|info| {
        use std::io::Write as _;
        let _ = if std::env::var_os("RUST_BACKTRACE").is_some_and(|v| v == "full") {
            writeln!(
                std::io::stderr(),
                "{info}\n{}",
                std::backtrace::Backtrace::force_capture()
            )
        } else {
            writeln!(std::io::stderr(), "internal error: {info}")
        };
    }));
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let kind = match blindspots::byo::kind_of_args(&args) {
        Ok(kind) => kind,
        // Help and the version need no config.
        Err(_)
            if args
                .iter()
                .skip(1)
                .any(|a| ["-h", "--help", "-V", "--version", "help"].contains(&&*a.to_string_lossy())) =>
        {
            blindspots::byo::StudyKind::Paper
        }
        Err(e) => {
            blindspots::ui::to_stderr(&format!("error: {e}"));
            return blindspots::cli::Exit::Error.into();
        }
    };
    match kind {
        blindspots::byo::StudyKind::Feedback => {
            let mut extras = blindspots::byo::extras();
            extras.elsewhere = (
                commands(blindspots::study::pipeline(), &blindspots::study::extras()),
                "the paper's study (a config without `study = \"feedback\"`), not of this feedback study",
            );
            run(
                blindspots::byo::pipeline_with_data(blindspots::byo::default_data(&args)),
                blindspots::byo::ABOUT,
                &extras,
                args,
            )
        }
        blindspots::byo::StudyKind::Paper => {
            let mut extras = blindspots::study::extras();
            extras.elsewhere = (
                commands(blindspots::byo::pipeline(), &blindspots::byo::extras()),
                "a feedback study (a config with `study = \"feedback\"`, e.g. examples/icy-gridworld/study.toml), not of the paper's study",
            );
            run(
                blindspots::study::pipeline_with_data(blindspots::study::default_data(&args)),
                blindspots::study::ABOUT,
                &extras,
                args,
            )
        }
    }
}

/// A study's stage and extra command names, for a hint where the other
/// study is run.
fn commands<C: blindspots::pipeline::PipelineConfig>(
    pipeline: anyhow::Result<blindspots::pipeline::Pipeline<C>>,
    extras: &blindspots::cli::Extras<C>,
) -> Vec<String> {
    let stages = pipeline.map(|p| {
        p.stages()
            .iter()
            .map(|s| s.name().to_string())
            .collect::<Vec<_>>()
    });
    let mut names = stages.unwrap_or_default();
    names.extend(extras.predict.map(|_| "predict".to_string()));
    names.extend(extras.compare.map(|_| "compare".to_string()));
    names
}

/// Runs the command line on a study's pipeline (the config file's
/// `study = "..."` chose it).
fn run<C: blindspots::pipeline::PipelineConfig>(
    pipeline: anyhow::Result<blindspots::pipeline::Pipeline<C>>,
    about: &'static str,
    extras: &blindspots::cli::Extras<C>,
    args: Vec<std::ffi::OsString>,
) -> ExitCode {
    let pipeline = match pipeline {
        Ok(p) => p,
        Err(e) => {
            blindspots::ui::to_stderr(&format!("error: {e:#}"));
            return blindspots::cli::Exit::Error.into();
        }
    };
    blindspots::cli::main_with(&pipeline, about, extras, args).into()
}
