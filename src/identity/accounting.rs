//! Connections open per role, with slots reserved for operators and engineers: however many
//! viewers connect (an idle dashboard per screen, a leaking script), an operator can still get
//! in to hold the line.

use std::sync::{Arc, Mutex, PoisonError};

use super::Role;

/// The connection limit and the slots within it that lower roles may not take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConnectionLimits {
    /// All connections at once.
    pub max: usize,
    /// Slots only operators and engineers may take.
    pub reserved_operator: usize,
    /// Slots only engineers may take.
    pub reserved_engineer: usize,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LimitsError {
    #[error("the connection limit must be at least 1")]
    NoConnections,
    #[error(
        "{reserved} reserved slots (operators {operator}, engineers {engineer}) exceed the limit of {max} connections"
    )]
    OverReserved {
        reserved: usize,
        operator: usize,
        engineer: usize,
        max: usize,
    },
}

impl ConnectionLimits {
    pub fn new(
        max: usize,
        reserved_operator: usize,
        reserved_engineer: usize,
    ) -> Result<Self, LimitsError> {
        if max == 0 {
            return Err(LimitsError::NoConnections);
        }
        let reserved = reserved_operator.saturating_add(reserved_engineer);
        if reserved > max {
            return Err(LimitsError::OverReserved {
                reserved,
                operator: reserved_operator,
                engineer: reserved_engineer,
                max,
            });
        }
        Ok(Self {
            max,
            reserved_operator,
            reserved_engineer,
        })
    }

    /// How many connections `role` and the roles below it may hold together: the limit less
    /// the slots reserved for roles above it.
    pub fn share(&self, role: Role) -> usize {
        match role {
            Role::Viewer => self.max - self.reserved_operator - self.reserved_engineer,
            Role::Operator => self.max - self.reserved_engineer,
            Role::Engineer => self.max,
        }
    }
}

/// Why a connection was not admitted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AdmitError {
    #[error("all {max} connections are in use")]
    Full { max: usize },
    #[error(
        "the {share} connections open to {name}s are in use (the rest are kept for higher roles)",
        name = .role.name()
    )]
    RoleShareUsed { role: Role, share: usize },
}

/// Open connections per role, shared by the front ends (thread-safe, so a front end on another
/// thread can share the limit).
#[derive(Debug, Clone)]
pub struct Accounting {
    limits: ConnectionLimits,
    open: Arc<Mutex<[usize; 3]>>,
}

/// One admitted connection; dropping it frees the slot.
#[derive(Debug)]
pub struct Slot {
    role: Role,
    open: Arc<Mutex<[usize; 3]>>,
}

fn index(r: Role) -> usize {
    r as usize
}

impl Accounting {
    pub fn new(limits: ConnectionLimits) -> Self {
        Self {
            limits,
            open: Arc::new(Mutex::new([0; 3])),
        }
    }

    pub fn limits(&self) -> ConnectionLimits {
        self.limits
    }

    /// Admits a connection of `role` if it fits both the limit and the share of `role` and
    /// the roles below it (so each role's reservation stays free for the roles above).
    pub fn admit(&self, role: Role) -> Result<Slot, AdmitError> {
        // The counts stay consistent whatever panicked while holding the lock.
        let mut open = self.open.lock().unwrap_or_else(PoisonError::into_inner);
        let total: usize = open.iter().sum();
        if total >= self.limits.max {
            return Err(AdmitError::Full {
                max: self.limits.max,
            });
        }
        let at_or_below: usize = open[..=index(role)].iter().sum();
        let share = self.limits.share(role);
        if at_or_below >= share {
            return Err(AdmitError::RoleShareUsed { role, share });
        }
        open[index(role)] += 1;
        Ok(Slot {
            role,
            open: self.open.clone(),
        })
    }

    /// Open connections of `role`.
    pub fn open(&self, role: Role) -> usize {
        self.open.lock().unwrap_or_else(PoisonError::into_inner)[index(role)]
    }
}

impl Slot {
    pub fn role(&self) -> Role {
        self.role
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut open = self.open.lock().unwrap_or_else(PoisonError::into_inner);
        open[index(self.role)] -= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acct(max: usize, op: usize, eng: usize) -> Accounting {
        Accounting::new(ConnectionLimits::new(max, op, eng).unwrap())
    }

    #[test]
    fn viewers_cannot_take_the_reserved_slots() {
        let a = acct(5, 2, 1);
        let viewers: Vec<Slot> = (0..2).map(|_| a.admit(Role::Viewer).unwrap()).collect();
        assert_eq!(
            a.admit(Role::Viewer).unwrap_err(),
            AdmitError::RoleShareUsed {
                role: Role::Viewer,
                share: 2
            }
        );
        let ops: Vec<Slot> = (0..2).map(|_| a.admit(Role::Operator).unwrap()).collect();
        assert!(matches!(
            a.admit(Role::Operator),
            Err(AdmitError::RoleShareUsed { share: 4, .. })
        ));
        let eng = a.admit(Role::Engineer).unwrap();
        assert_eq!(
            a.admit(Role::Engineer).unwrap_err(),
            AdmitError::Full { max: 5 }
        );
        assert_eq!(
            (
                a.open(Role::Viewer),
                a.open(Role::Operator),
                a.open(Role::Engineer)
            ),
            (2, 2, 1)
        );
        drop((viewers, ops, eng));
        assert_eq!(Role::ALL.map(|r| a.open(r)), [0, 0, 0]);
    }

    #[test]
    fn higher_roles_may_use_lower_slots_but_never_exceed_the_limit() {
        let a = acct(3, 1, 1);
        let slots: Vec<Slot> = (0..3).map(|_| a.admit(Role::Engineer).unwrap()).collect();
        for r in Role::ALL {
            assert_eq!(
                a.admit(r).unwrap_err(),
                AdmitError::Full { max: 3 },
                "{r:?}"
            );
        }
        drop(slots);
        // An operator and a viewer leave the engineers' slot free for them.
        let _op = a.admit(Role::Operator).unwrap();
        let _v = a.admit(Role::Viewer).unwrap();
        assert!(a.admit(Role::Viewer).is_err());
        assert!(a.admit(Role::Operator).is_err());
        assert!(a.admit(Role::Engineer).is_ok());
    }

    #[test]
    fn a_dropped_slot_is_free_again() {
        let a = acct(1, 0, 0);
        let s = a.admit(Role::Viewer).unwrap();
        assert_eq!(s.role(), Role::Viewer);
        assert!(a.admit(Role::Engineer).is_err());
        drop(s);
        assert!(a.admit(Role::Engineer).is_ok());
    }

    #[test]
    fn limits_are_validated() {
        assert_eq!(
            ConnectionLimits::new(0, 0, 0),
            Err(LimitsError::NoConnections)
        );
        assert!(matches!(
            ConnectionLimits::new(3, 2, 2),
            Err(LimitsError::OverReserved { reserved: 4, .. })
        ));
        let l = ConnectionLimits::new(16, 2, 1).unwrap();
        assert_eq!(Role::ALL.map(|r| l.share(r)), [13, 15, 16]);
    }
}
