//! Where a training run's time goes: wall time per part of an update (env stepping, acting
//! forward passes, loss + backward, the optimiser, replay sampling), for `ocirl bench train`.
//!
//! The counters are process-wide and off by default: [`Timing::start`] switches them on and
//! zeroes them, [`Timing::stop`] reads them. A [`span`] costs two `Instant::now` calls when on
//! (~50 ns, against updates of a few ms) and one thread-local read when off. Spans nest: time in an
//! inner span (acting inside a rollout) is counted there and subtracted from the outer one, so
//! the parts add up to at most the wall time and "other" is the rest.
//!
//! Spans are counted on the thread that started the timing only: the training thread. Work a
//! learner hands to another thread (A2CfDoC's Expert acts on its own) overlaps the training
//! thread's; the training thread's wait for it, if any, is "other".

use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

/// A part of an update.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// `VecEnv::step` and reading its observations back into network-input rows.
    Env,
    /// Acting forward passes (actions, values, bootstrap and final values), without gradient.
    Act,
    /// The loss's forward pass and `backward`.
    LossBackward,
    /// Zeroing, measuring and clipping gradients, and the parameter update.
    Optim,
    /// Sampling the prioritized replay, building its mini-batch, and writing priorities back.
    Replay,
}

const PARTS: usize = 5;

impl Part {
    const ALL: [Part; PARTS] = [
        Part::Env,
        Part::Act,
        Part::LossBackward,
        Part::Optim,
        Part::Replay,
    ];

    fn index(self) -> usize {
        self as usize
    }
}

static NANOS: [AtomicU64; PARTS] = [const { AtomicU64::new(0) }; PARTS];

thread_local! {
    /// Whether this thread is the timed one.
    static ON: Cell<bool> = const { Cell::new(false) };
    /// Nanoseconds spent in spans nested inside the innermost open span of this thread.
    static INNER: Cell<u64> = const { Cell::new(0) };
}

/// An open span; its time is added to its part when dropped.
#[must_use = "a span measures until it is dropped"]
pub struct Span {
    open: Option<(Part, Instant, u64)>,
}

/// Opens a span of `part` (a no-op unless timing is on).
#[inline]
pub fn span(part: Part) -> Span {
    if !ON.with(Cell::get) {
        return Span { open: None };
    }
    let outer_inner = INNER.with(|c| c.replace(0));
    Span {
        open: Some((part, Instant::now(), outer_inner)),
    }
}

impl Drop for Span {
    fn drop(&mut self) {
        let Some((part, start, outer_inner)) = self.open.take() else {
            return;
        };
        let total = start.elapsed().as_nanos() as u64;
        let nested = INNER.with(|c| c.replace(outer_inner + total));
        NANOS[part.index()].fetch_add(total.saturating_sub(nested), Ordering::Relaxed);
    }
}

/// Seconds per part of a timed stretch of training, and its wall time.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct TimeSplit {
    /// Wall seconds of the stretch.
    pub wall_s: f64,
    /// [`Part::Env`].
    pub env_s: f64,
    /// [`Part::Act`].
    pub act_s: f64,
    /// [`Part::LossBackward`].
    pub loss_backward_s: f64,
    /// [`Part::Optim`].
    pub optim_s: f64,
    /// [`Part::Replay`].
    pub replay_s: f64,
    /// The rest: returns and advantages, bookkeeping, logging, checkpoints.
    pub other_s: f64,
}

impl TimeSplit {
    /// `(name, seconds)` of each part, "other" last.
    pub fn parts(&self) -> [(&'static str, f64); 6] {
        [
            ("env stepping", self.env_s),
            ("acting forward", self.act_s),
            ("loss + backward", self.loss_backward_s),
            ("optimiser", self.optim_s),
            ("replay sampling", self.replay_s),
            ("other", self.other_s),
        ]
    }
}

/// A timed stretch (see the [module documentation](self)).
pub struct Timing {
    start: Instant,
}

impl Timing {
    /// Zeroes the counters and switches timing on.
    pub fn start() -> Self {
        for n in &NANOS {
            n.store(0, Ordering::Relaxed);
        }
        INNER.with(|c| c.set(0));
        ON.with(|on| on.set(true));
        Timing {
            start: Instant::now(),
        }
    }

    /// Switches timing off and returns the split since [`Timing::start`].
    pub fn stop(self) -> TimeSplit {
        let wall = self.start.elapsed();
        ON.with(|on| on.set(false));
        let s =
            |p: Part| Duration::from_nanos(NANOS[p.index()].load(Ordering::Relaxed)).as_secs_f64();
        let [env_s, act_s, loss_backward_s, optim_s, replay_s] = Part::ALL.map(s);
        let wall_s = wall.as_secs_f64();
        // Never negative when spans nest properly (they are subtracted from their outer span).
        let other_s = wall_s - env_s - act_s - loss_backward_s - optim_s - replay_s;
        TimeSplit {
            wall_s,
            env_s,
            act_s,
            loss_backward_s,
            optim_s,
            replay_s,
            other_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn busy(d: Duration) {
        let t = Instant::now();
        while t.elapsed() < d {
            std::hint::spin_loop();
        }
    }

    #[test]
    fn nested_spans_are_counted_once() {
        let p = Timing::start();
        {
            let _outer = span(Part::Env);
            busy(Duration::from_millis(20));
            {
                let _inner = span(Part::Act);
                busy(Duration::from_millis(30));
            }
        }
        let s = p.stop();
        // Each part holds at least its own busy time, and together they fit in the wall time:
        // the inner 30 ms counted in the outer span too would not (no upper bounds on a part
        // alone: a loaded machine may preempt the thread inside a span).
        assert!(s.env_s >= 0.0195 && s.act_s >= 0.0295, "{s:?}");
        assert!(s.env_s + s.act_s <= s.wall_s + 1e-9, "{s:?}");
        assert!(s.env_s < 0.0295 + (s.wall_s - 0.05), "{s:?}");
        // Off, and on other threads: nothing is counted.
        drop(span(Part::Optim));
        let again = Timing::start();
        std::thread::spawn(|| {
            let _s = span(Part::Optim);
            busy(Duration::from_millis(5));
        })
        .join()
        .unwrap();
        assert_eq!(again.stop().optim_s, 0.0);
    }
}
