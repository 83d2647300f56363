//! Messages and progress bars on stderr, at the verbosity the user chose.
//!
//! Progress bars show only when stderr is a terminal and the user did not ask
//! for quiet; messages go to stderr so stdout stays clean for `status --json`
//! and `dag`. Nothing here affects what the pipeline computes.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verbosity {
    Quiet,
    Normal,
    Verbose,
}

pub struct Ui {
    pub verbosity: Verbosity,
    bars: bool,
}

impl Ui {
    pub fn new(verbosity: Verbosity) -> Self {
        Ui {
            verbosity,
            bars: verbosity > Verbosity::Quiet && std::io::stderr().is_terminal(),
        }
    }

    /// A silent interface, for tests and library use.
    pub fn silent() -> Self {
        Ui {
            verbosity: Verbosity::Quiet,
            bars: false,
        }
    }

    /// A progress message (shown unless `-q`).
    pub fn info(&self, msg: &str) {
        if self.verbosity >= Verbosity::Normal {
            eprintln!("{msg}");
        }
    }

    /// A detail (shown with `-v`).
    pub fn detail(&self, msg: &str) {
        if self.verbosity >= Verbosity::Verbose {
            eprintln!("{msg}");
        }
    }

    /// A warning (always shown).
    pub fn warn(&self, msg: &str) {
        eprintln!("warning: {msg}");
    }

    /// A progress bar over `len` units of work; hidden when not on a terminal.
    pub fn bar(&self, len: u64, msg: &str) -> ProgressBar {
        if !self.bars {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template("{msg:>24} [{bar:30}] {pos}/{len} {elapsed} eta {eta}")
                .expect("static template")
                .progress_chars("=> "),
        );
        bar.set_message(msg.to_string());
        bar
    }
}

/// `text` cut to `width` characters, with `…` where it was cut (for one
/// line of a message).
pub fn clip(text: &str, width: usize) -> String {
    if text.chars().count() <= width {
        return text.to_string();
    }
    let mut out: String = text.chars().take(width.saturating_sub(1)).collect();
    out.push('…');
    out
}
