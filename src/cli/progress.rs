//! Progress bars on the terminal for the library's [`Progress`] callbacks (indicatif; hidden when
//! stderr is not a terminal).

use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};
use unblock::model::Progress;

/// A bar that appears only once the work has run for a while, so quick jobs print nothing extra.
pub struct Bar {
    bar: Option<ProgressBar>,
    label: String,
    started: Instant,
    delay: Duration,
}

impl Bar {
    pub fn new(label: impl Into<String>, delay: Duration) -> Bar {
        Bar { bar: None, label: label.into(), started: Instant::now(), delay }
    }
}

impl Progress for Bar {
    fn advance(&mut self, done: usize, total: usize) -> bool {
        if self.bar.is_none() && self.started.elapsed() >= self.delay && done < total {
            let bar = ProgressBar::new(total as u64);
            bar.set_style(
                ProgressStyle::with_template("{msg} {wide_bar} {pos}/{len} [{elapsed_precise}<{eta_precise}]")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            bar.set_message(self.label.clone());
            self.bar = Some(bar);
        }
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        }
        true
    }

    fn message(&mut self, text: &str) {
        if let Some(bar) = &self.bar {
            bar.set_message(format!("{} {text}", self.label));
        }
    }

    fn warn(&mut self, text: &str) {
        match &self.bar {
            Some(bar) => bar.println(format!("warning: {text}")),
            None => eprintln!("warning: {text}"),
        }
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }
}
