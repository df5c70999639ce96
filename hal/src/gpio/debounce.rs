//! A pure software debouncer for inputs whose backend has no kernel debounce.
//!
//! Rule: a new level is accepted once the raw line has stayed at it for `period`
//! without interruption; shorter excursions (bounces, glitches) produce nothing. The
//! reported timestamp is when the raw line *first* reached the accepted level in its
//! final stable run (the physical moment of the change), not when the debouncer
//! confirmed it (`timestamp + period`). A zero period accepts every change at once.
//!
//! The debouncer is fed raw transitions (or samples) with [`Debouncer::input`] and asked
//! to confirm a pending level with [`Debouncer::poll`]; [`Debouncer::deadline`] says when
//! polling next can confirm something. It never allocates and never reads a clock.

use super::Edge;
use std::time::Duration;

/// A debounced edge: which edge, and when the raw line made it (see the module rule).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Debounced {
    /// The logical edge.
    pub edge: Edge,
    /// When the raw line reached the new level for good.
    pub at: Duration,
}

/// Software debounce state for one line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Debouncer {
    period: Duration,
    stable: bool,
    pending: Option<(bool, Duration)>,
}

impl Debouncer {
    /// A debouncer whose accepted level starts at `initial`.
    pub fn new(period: Duration, initial: bool) -> Self {
        Self {
            period,
            stable: initial,
            pending: None,
        }
    }

    /// The accepted (debounced) level.
    pub fn level(&self) -> bool {
        self.stable
    }

    /// When a call to [`Debouncer::poll`] would confirm the pending level, if any.
    pub fn deadline(&self) -> Option<Duration> {
        self.pending.map(|(_, since)| since + self.period)
    }

    /// Feeds the raw level `level` seen at time `t` (times must not go backwards). A
    /// pending level that had been stable for the full period before `t` is confirmed
    /// first; the returned edge, if any, is that one or (zero period) this change.
    pub fn input(&mut self, level: bool, t: Duration) -> Option<Debounced> {
        let confirmed = self.poll(t);
        let candidate = self.pending.map_or(self.stable, |(l, _)| l);
        if level != candidate {
            if level == self.stable {
                // Bounced back before the period ran out: forget it.
                self.pending = None;
            } else {
                self.pending = Some((level, t));
            }
        }
        if self.period.is_zero() {
            // With no period, a change is confirmed at once (at most one edge per call,
            // since nothing can be pending from before).
            if let Some(e) = self.poll(t) {
                return Some(e);
            }
        }
        confirmed
    }

    /// Confirms the pending level if it has been stable for the period at time `t`.
    pub fn poll(&mut self, t: Duration) -> Option<Debounced> {
        let (level, since) = self.pending?;
        if t >= since + self.period {
            self.pending = None;
            self.stable = level;
            Some(Debounced {
                edge: if level { Edge::Rising } else { Edge::Falling },
                at: since,
            })
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn bounces_shorter_than_the_period_produce_nothing() {
        let mut d = Debouncer::new(ms(5), false);
        // A 2 ms glitch high, back low.
        assert_eq!(d.input(true, ms(10)), None);
        assert_eq!(d.input(false, ms(12)), None);
        assert_eq!(d.deadline(), None);
        assert_eq!(d.poll(ms(100)), None);
        assert!(!d.level());
    }

    #[test]
    fn a_bouncing_press_gives_one_rising_edge_stamped_at_the_last_bounce() {
        let mut d = Debouncer::new(ms(5), false);
        for (lvl, t) in [(true, 10), (false, 11), (true, 12), (false, 13), (true, 14)] {
            assert_eq!(d.input(lvl, ms(t)), None);
        }
        assert_eq!(d.deadline(), Some(ms(19)));
        assert_eq!(d.poll(ms(18)), None);
        assert_eq!(
            d.poll(ms(19)),
            Some(Debounced {
                edge: Edge::Rising,
                at: ms(14)
            })
        );
        assert!(d.level());
        // Repeated samples at the same level are not changes.
        assert_eq!(d.input(true, ms(30)), None);
        assert_eq!(d.deadline(), None);
    }

    #[test]
    fn a_later_change_confirms_the_pending_level_first() {
        let mut d = Debouncer::new(ms(5), false);
        assert_eq!(d.input(true, ms(0)), None);
        // Nobody polled; the release at 20 ms first confirms the press at 0 ms.
        assert_eq!(
            d.input(false, ms(20)),
            Some(Debounced {
                edge: Edge::Rising,
                at: ms(0)
            })
        );
        assert_eq!(
            d.poll(ms(25)),
            Some(Debounced {
                edge: Edge::Falling,
                at: ms(20)
            })
        );
        assert!(!d.level());
    }

    #[test]
    fn zero_period_reports_every_change_at_once() {
        let mut d = Debouncer::new(Duration::ZERO, true);
        assert_eq!(
            d.input(false, ms(3)),
            Some(Debounced {
                edge: Edge::Falling,
                at: ms(3)
            })
        );
        assert_eq!(d.input(false, ms(4)), None);
        assert_eq!(d.input(true, ms(4)).map(|e| e.edge), Some(Edge::Rising));
    }
}
