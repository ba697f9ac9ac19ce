//! Progress of a long command: a live bar on a terminal, plain periodic lines elsewhere.
//!
//! On a terminal (stderr is a TTY) an indicatif bar shows position / total, rate, ETA and the caller's
//! message. In CI or a log file a redrawn bar is noise, so a line like
//! `train: 40960/100000 (41%) 12s, 3413/s, return 187.2` goes to stderr every few seconds, plus one at the
//! end. The caller formats its own message (steps/s, mean return, ...); `set` is cheap to call every
//! update: a message is only built into the bar or a line a few times a second.
//!
//! `HIVE_PROGRESS_EVERY=S` sets the seconds between plain lines (default [`LINE_INTERVAL`]); it is an
//! environment variable so it also reaches the processes a command starts (learner roles, sweep trials).
//!
//! A process that forks (the supervisor of `hive bench`) must stay single-threaded: there
//! [`Progress::polled`] draws only when `set` is called, without indicatif's ticker thread.

use indicatif::{ProgressBar, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// How often a plain line is written when stderr is not a terminal (unless `HIVE_PROGRESS_EVERY` says).
pub const LINE_INTERVAL: Duration = Duration::from_secs(10);

/// The environment variable that overrides [`LINE_INTERVAL`], in seconds.
pub const LINE_INTERVAL_VAR: &str = "HIVE_PROGRESS_EVERY";

/// The bar is redrawn at most this often; messages in between are dropped, not copied.
const BAR_INTERVAL: Duration = Duration::from_millis(100);

pub struct Progress {
    total: u64,
    /// The last position `set`, for the final line.
    pos: u64,
    label: String,
    start: Instant,
    output: Output,
}

enum Output {
    Bar {
        bar: ProgressBar,
        last: Option<Instant>,
    },
    Lines {
        out: Box<dyn Write + Send>,
        every: Duration,
        last: Instant,
    },
}

impl Progress {
    /// A bar on stderr if it is a terminal, plain lines on stderr every [`LINE_INTERVAL`] if not.
    /// `total` 0 means unknown: a spinner, and lines without a percentage.
    pub fn new(total: u64, label: &str) -> Progress {
        Progress::on_stderr(total, label, true)
    }

    /// Like [`Progress::new`], but the bar is redrawn only from `set` (call it a few times a second):
    /// no ticker thread, for a process that forks children (a thread holding a lock at fork time
    /// deadlocks the child before exec).
    pub fn polled(total: u64, label: &str) -> Progress {
        Progress::on_stderr(total, label, false)
    }

    fn on_stderr(total: u64, label: &str, ticker: bool) -> Progress {
        if std::io::stderr().is_terminal() {
            Progress::bar(total, label, ticker)
        } else {
            Progress::lines(total, label, Box::new(std::io::stderr()), line_interval())
        }
    }

    /// Plain lines to `out`, at most one per `every` (and one at the end): for logs and tests.
    pub fn lines(total: u64, label: &str, out: Box<dyn Write + Send>, every: Duration) -> Progress {
        let start = Instant::now();
        Progress {
            total,
            pos: 0,
            label: label.to_string(),
            start,
            output: Output::Lines {
                out,
                every,
                last: start,
            },
        }
    }

    fn bar(total: u64, label: &str, ticker: bool) -> Progress {
        let bar = if total > 0 {
            ProgressBar::new(total)
        } else {
            ProgressBar::new_spinner()
        };
        style(&bar, total);
        bar.set_prefix(label.to_string());
        if ticker {
            // keeps elapsed time and the spinner moving between updates (a thread of indicatif's)
            bar.enable_steady_tick(Duration::from_millis(250));
        }
        Progress {
            total,
            pos: 0,
            label: label.to_string(),
            start: Instant::now(),
            output: Output::Bar { bar, last: None },
        }
    }

    /// Moves to `pos` (of `total`) with `msg` as the status text.
    pub fn set(&mut self, pos: u64, msg: &str) {
        self.pos = pos;
        let now = Instant::now();
        match &mut self.output {
            Output::Bar { bar, last } => {
                bar.set_position(pos);
                if last.is_none_or(|t| now.duration_since(t) >= BAR_INTERVAL) {
                    bar.set_message(msg.to_string());
                    *last = Some(now);
                }
            }
            Output::Lines { every, last, .. } => {
                if now.duration_since(*last) >= *every {
                    *last = now;
                    self.write_line(msg, "");
                }
            }
        }
    }

    /// Changes the total (work whose size becomes known, or better known, as it goes).
    pub fn set_total(&mut self, total: u64) {
        if let Output::Bar { bar, .. } = &self.output {
            bar.set_length(total);
            if (self.total > 0) != (total > 0) {
                style(bar, total); // a spinner becomes a bar once the total is known
            }
        }
        self.total = total;
    }

    /// Writes `line` as it is: above the bar on a terminal (so the bar stays intact), else to the lines.
    pub fn println(&mut self, line: &str) {
        match &mut self.output {
            Output::Bar { bar, .. } => bar.println(line),
            Output::Lines { out, .. } => {
                let _ = writeln!(out, "{line}").and_then(|_| out.flush());
            }
        }
    }

    /// Ends the display with a final message: the bar stays on screen; a last plain line is written.
    pub fn finish(self, msg: &str) {
        let pos = self.pos;
        self.finish_at(pos, msg);
    }

    /// [`Progress::finish`] at position `pos` (where the work really ended, past the last `set`).
    pub fn finish_at(mut self, pos: u64, msg: &str) {
        self.pos = pos;
        if let Output::Bar { bar, .. } = &self.output {
            bar.set_position(pos);
        }
        match &self.output {
            Output::Bar { bar, .. } => bar.finish_with_message(msg.to_string()),
            Output::Lines { .. } => self.write_line(msg, " done"),
        }
    }

    fn write_line(&mut self, msg: &str, done: &str) {
        let line = self.format_line(msg, done);
        if let Output::Lines { out, .. } = &mut self.output {
            // Progress is advisory: a closed stderr must not stop the work.
            let _ = out.write_all(line.as_bytes()).and_then(|_| out.flush());
        }
    }

    fn format_line(&self, msg: &str, done: &str) -> String {
        let pos = self.pos;
        let elapsed = self.start.elapsed().as_secs_f64();
        let of_total = if self.total > 0 {
            format!("/{} ({:.0}%)", self.total, 100.0 * pos as f64 / self.total as f64)
        } else {
            String::new()
        };
        // ETA from the rate so far, as the bar shows it; not once done or before any progress
        let eta = if self.total > pos && pos > 0 && done.is_empty() {
            let left = elapsed * (self.total - pos) as f64 / pos as f64;
            format!(" ETA {}", human_secs(left))
        } else {
            String::new()
        };
        let sep = if msg.is_empty() { "" } else { ", " };
        format!(
            "{}{done}: {pos}{of_total} {elapsed:.0}s{eta}{sep}{msg}\n",
            self.label
        )
    }
}

/// `42s`, `3m05s`, `2h07m`: a duration at the precision a person reads an ETA with.
fn human_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s}s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s % 3600 / 60),
    }
}

/// A bar with position / total, rate and ETA when the total is known, else a spinner.
fn style(bar: &ProgressBar, total: u64) {
    let template = if total > 0 {
        "{prefix} [{bar:30.cyan/blue}] {human_pos}/{human_len} {percent}% \
         {elapsed_precise} ETA {eta} {msg}"
    } else {
        "{prefix} {spinner} {human_pos} {elapsed_precise} {msg}"
    };
    // The templates are constants; a failure would be a bug here, so fall back to indicatif's default.
    if let Ok(style) = ProgressStyle::with_template(template) {
        bar.set_style(style.progress_chars("=> "));
    }
}

/// Seconds between plain lines: `HIVE_PROGRESS_EVERY` if it is a positive number, else [`LINE_INTERVAL`].
pub fn line_interval() -> Duration {
    match std::env::var(LINE_INTERVAL_VAR) {
        Err(_) => LINE_INTERVAL,
        Ok(v) => parse_interval(&v).unwrap_or_else(|e| {
            eprintln!("hive: {e}; using {} s", LINE_INTERVAL.as_secs());
            LINE_INTERVAL
        }),
    }
}

fn parse_interval(v: &str) -> Result<Duration, String> {
    v.trim()
        .parse::<f64>()
        .ok()
        .filter(|s| s.is_finite() && *s > 0.0)
        .map(Duration::from_secs_f64)
        .ok_or_else(|| format!("{LINE_INTERVAL_VAR}={v}: expected a positive number of seconds"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A `Write` whose bytes the test can read afterwards.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn plain_lines_are_periodic_and_end_with_a_final_line() {
        let sink = Shared::default();
        let mut progress = Progress::lines(1000, "train", Box::new(sink.clone()), Duration::from_millis(30));
        progress.set(10, "too early");
        std::thread::sleep(Duration::from_millis(40));
        progress.set(400, "return 12.5");
        progress.set(900, "throttled");
        progress.finish_at(1000, "return 99.0");
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].starts_with("train: 400/1000 (40%) ") && lines[0].ends_with(", return 12.5"));
        assert!(lines[0].contains(" ETA "), "{}", lines[0]);
        assert!(lines[1].starts_with("train done: 1000/1000 (100%) ") && lines[1].ends_with("return 99.0"));
    }

    #[test]
    fn the_line_interval_variable_takes_positive_seconds_only() {
        assert_eq!(parse_interval("0.5"), Ok(Duration::from_millis(500)));
        assert_eq!(parse_interval(" 2 "), Ok(Duration::from_secs(2)));
        for bad in ["0", "-1", "abc", "inf", ""] {
            let e = parse_interval(bad).unwrap_err();
            assert!(
                e.contains(LINE_INTERVAL_VAR) && e.contains("positive"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn eta_reads_like_a_person_would_write_it() {
        assert_eq!(human_secs(41.6), "42s");
        assert_eq!(human_secs(185.0), "3m05s");
        assert_eq!(human_secs(7620.0), "2h07m");
        assert_eq!(human_secs(-1.0), "0s");
    }

    #[test]
    fn printed_lines_pass_through_and_the_total_can_grow() {
        let sink = Shared::default();
        let mut progress = Progress::lines(4, "sweep", Box::new(sink.clone()), Duration::ZERO);
        progress.println("sweep: trial 1 -> 3.5");
        progress.set_total(6);
        progress.finish_at(6, "best 3.5");
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "sweep: trial 1 -> 3.5");
        assert!(lines[1].starts_with("sweep done: 6/6 (100%) "), "{text}");
    }

    #[test]
    fn unknown_total_has_no_percentage() {
        let sink = Shared::default();
        let progress = Progress::lines(0, "eval", Box::new(sink.clone()), Duration::ZERO);
        progress.finish("");
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        assert!(text.starts_with("eval done: 0 ") && !text.contains('%'), "{text}");
    }
}
