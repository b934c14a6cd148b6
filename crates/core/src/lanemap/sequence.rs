//! Following the gauge's traverse counter through a restart or a jump.
//!
//! The mapper drops samples of traverses not newer than the last completed one (late or replayed
//! samples) and of traverses implausibly far ahead (a corrupt or foreign id). Left at that, a
//! gauge whose counter restarts (a reboot) or jumps would be dropped for ever. So every dropped
//! sample is also offered to a *candidate* sequence: ids that advance consistently (each a
//! little past the one before) while the accepted sequence makes no progress. Once the
//! candidate has completed `resync_traverses` traverses, the mapper adopts it. Any progress of
//! the accepted sequence clears the candidate, so late samples spread over a healthy run never
//! add up to a resynchronisation.

/// How the mapper follows the traverse counter (`[gauge]` keys `traverse_resync_count` and
/// `traverse_jump_max` in the runtime).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraverseGuard {
    /// Consistent traverses of a new sequence before the mapper adopts it (≥ 1).
    pub resync_traverses: u32,
    /// Largest step of the counter taken as the same sequence (missed traverses, a scan gap);
    /// a larger step forward is treated like a restart (≥ 1).
    pub jump_max: u32,
}

impl Default for TraverseGuard {
    fn default() -> Self {
        Self {
            resync_traverses: 3,
            jump_max: 1000,
        }
    }
}

/// The candidate sequence built from dropped samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Candidate {
    /// Newest traverse id of the candidate sequence.
    newest: Option<u32>,
    /// Traverses of the candidate completed so far (a newer one started after each).
    completed: u32,
}

impl Candidate {
    /// Offers the id of a dropped sample; true once the candidate has completed
    /// `guard.resync_traverses` traverses and should be adopted.
    pub(super) fn offer(&mut self, traverse: u32, guard: &TraverseGuard) -> bool {
        match self.newest {
            Some(n) if traverse == n => {}
            Some(n) if traverse > n && traverse - n <= guard.jump_max => {
                self.completed += 1;
                self.newest = Some(traverse);
            }
            // Not consistent with the candidate: start a new one here.
            _ => {
                *self = Self {
                    newest: Some(traverse),
                    completed: 0,
                }
            }
        }
        self.completed >= guard.resync_traverses
    }

    /// The dropped samples span more than one traverse in sequence: not a stray late sample.
    pub(super) fn suspected(&self) -> bool {
        self.completed >= 1
    }

    pub(super) fn newest(&self) -> Option<u32> {
        self.newest
    }

    pub(super) fn clear(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_candidate_is_adopted_after_the_configured_consistent_traverses() {
        let g = TraverseGuard {
            resync_traverses: 2,
            jump_max: 5,
        };
        let mut c = Candidate::default();
        assert!(!c.offer(0, &g));
        assert!(!c.offer(0, &g));
        assert!(!c.suspected());
        assert!(!c.offer(1, &g));
        assert!(c.suspected());
        assert!(c.offer(3, &g), "a step within jump_max is consistent");
        assert_eq!(c.newest(), Some(3));
    }

    #[test]
    fn an_inconsistent_id_starts_the_candidate_again() {
        let g = TraverseGuard {
            resync_traverses: 2,
            jump_max: 5,
        };
        let mut c = Candidate::default();
        c.offer(10, &g);
        c.offer(11, &g);
        assert!(!c.offer(100, &g), "too far ahead");
        assert!(!c.suspected());
        assert!(!c.offer(99, &g), "backwards");
        assert_eq!(c.newest(), Some(99));
    }
}
