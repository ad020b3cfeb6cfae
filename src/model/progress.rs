//! Progress of long work and the way to stop it: the library reports progress through a
//! callback and never prints; the callback's answer can stop the work between sampler steps.

/// Receives progress; returning `false` stops the work, which then fails with [`Cancelled`].
pub trait Progress {
    /// `done` of `total` units (sampler steps over the whole shot, training steps) are finished.
    fn advance(&mut self, done: usize, total: usize) -> bool;
    /// A short status (e.g. the current loss).
    fn message(&mut self, _text: &str) {}
    /// Something the user should know that does not stop the work.
    fn warn(&mut self, _text: &str) {}
}

/// Progress nobody watches.
pub struct Silent;

impl Progress for Silent {
    fn advance(&mut self, _done: usize, _total: usize) -> bool {
        true
    }
}

impl<F: FnMut(usize, usize) -> bool> Progress for F {
    fn advance(&mut self, done: usize, total: usize) -> bool {
        self(done, total)
    }
}

/// The work was stopped through its [`Progress`] callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;
