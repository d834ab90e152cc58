//! A progress line on stderr for the long commands (`chart`, `modes`):
//! one line per unit of work, `LABEL [k/N] WHAT (T s)`, with T the wall
//! time since the start. Shown when stderr is a terminal (the line is then
//! rewritten in place) or when asked for with `--progress` (then one line
//! each, for logs); silent otherwise, so scripts that read stderr see only
//! the summary.

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// The progress of `total` units of work.
pub struct Progress {
    label: &'static str,
    total: usize,
    done: usize,
    start: Instant,
    /// Print at all (terminal or `--progress`).
    on: bool,
    /// Rewrite one line in place (stderr is a terminal).
    tty: bool,
}

impl Progress {
    /// `forced`: `--progress` (print even when stderr is not a terminal).
    pub fn new(label: &'static str, total: usize, forced: bool) -> Progress {
        let tty = std::io::stderr().is_terminal();
        Progress {
            label,
            total,
            done: 0,
            start: Instant::now(),
            on: forced || tty,
            tty,
        }
    }

    /// The next unit starts: `what` it is.
    pub fn next(&mut self, what: &str) {
        self.done += 1;
        if !self.on {
            return;
        }
        let line = format!(
            "{} [{}/{}] {what} ({:.1} s)",
            self.label,
            self.done,
            self.total,
            self.start.elapsed().as_secs_f64()
        );
        let mut e = std::io::stderr().lock();
        let _ = if self.tty {
            write!(e, "\r\x1b[K{line}")
        } else {
            writeln!(e, "{line}")
        };
        let _ = e.flush();
    }

    /// All done: end the rewritten line (terminal).
    pub fn finish(&mut self) {
        if self.on && self.tty {
            eprintln!();
        }
    }
}
