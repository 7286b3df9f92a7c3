//! Progress bars of training runs (`mag learn`, `mag train`, the experiment's parallel runs),
//! drawn by indicatif on a terminal and hidden elsewhere. Every bar of the process belongs to
//! one [`MultiProgress`], and log lines go through [`LogWriter`], which lifts the bars while a
//! line is written: a log line never breaks a bar.

use std::sync::OnceLock;

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// The bars of this process.
pub fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// A training run's bar of `len` env steps, drawn with the process's other bars.
pub fn bar(len: u64) -> ProgressBar {
    bars().add(ProgressBar::new(len).with_style(style()))
}

/// A training run's bar: env steps done of the run's steps, and the latest update.
fn style() -> ProgressStyle {
    ProgressStyle::with_template("{prefix}[{bar:24}] {pos:>7}/{len} steps {msg} ({elapsed})")
        .expect("the progress template is valid")
        .progress_chars("#>-")
}

/// The bar's message after an update, under the metric names.
pub fn message(
    policy_version: u64,
    episodes: u64,
    episodic_return: f64,
    capture_rate: f64,
    sps: f64,
) -> String {
    format!(
        "| v{policy_version} | {episodes} episodes | episodic_return {episodic_return:.3} | capture_rate \
         {capture_rate:.2} | {sps:.0} sps"
    )
}

/// Standard error for log lines, written above the bars.
pub struct LogWriter;

impl std::io::Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        bars().suspend(|| std::io::stderr().write(buf))
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}
