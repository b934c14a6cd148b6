//! Roles and the permission each grants, and the configured mapping of principals to roles.

use super::Identity;

/// What a principal may do, in increasing order: each role has the permissions of those below.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    /// Reads status, zones, profiles, statistics and alarms.
    Viewer,
    /// Also runs the line: zone modes, manual setpoints, controller choice, hold/resume,
    /// alarm acknowledgement.
    Operator,
    /// Also changes how the line is controlled (tuning, models: engineering requests).
    Engineer,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Viewer, Role::Operator, Role::Engineer];

    pub fn name(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Operator => "operator",
            Role::Engineer => "engineer",
        }
    }

    /// The least role that holds `p`.
    fn needed_for(p: Permission) -> Role {
        match p {
            Permission::Read => Role::Viewer,
            Permission::Operate => Role::Operator,
            Permission::Engineering => Role::Engineer,
        }
    }

    pub fn may(self, p: Permission) -> bool {
        self >= Role::needed_for(p)
    }
}

/// What a request needs; each front end classifies its requests into these.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Permission {
    Read,
    Operate,
    Engineering,
}

/// Uids and gids (primary or supplementary) of one role's members.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Members {
    pub uids: Vec<u32>,
    pub gids: Vec<u32>,
}

/// The configured members of each role. Local peers with a uid in `superusers` (root and the
/// runtime's own user) are engineers whatever the lists say: they can write the shared memory
/// directly anyway.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoleMap {
    pub viewers: Members,
    pub operators: Members,
    pub engineers: Members,
    pub superusers: Vec<u32>,
}

impl RoleMap {
    /// `superusers`: root and the effective uid of this process.
    pub fn new(viewers: Members, operators: Members, engineers: Members) -> Self {
        // SAFETY: geteuid cannot fail and touches no memory.
        let own = unsafe { libc::geteuid() };
        Self {
            viewers,
            operators,
            engineers,
            superusers: vec![0, own],
        }
    }

    /// The highest role the principal is a member of; `None` for one that may not connect.
    pub fn role_of(&self, who: &Identity) -> Option<Role> {
        match who {
            Identity::Local(p) => {
                if self.superusers.contains(&p.uid) || p.in_any(&self.engineers) {
                    Some(Role::Engineer)
                } else if p.in_any(&self.operators) {
                    Some(Role::Operator)
                } else if p.in_any(&self.viewers) {
                    Some(Role::Viewer)
                } else {
                    None
                }
            }
            // Users get their role from the front end that authenticated them (the HMI's users
            // file); a service never connects through a role map.
            Identity::User(_) | Identity::Service(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::identity::LocalPeer;

    fn local(uid: u32, gid: u32, groups: &[u32]) -> Identity {
        Identity::Local(LocalPeer {
            uid,
            gid,
            groups: groups.to_vec(),
            pid: Some(1),
        })
    }

    fn map() -> RoleMap {
        RoleMap {
            viewers: Members {
                uids: vec![1001],
                gids: vec![300],
            },
            operators: Members {
                uids: vec![1002],
                gids: vec![400],
            },
            engineers: Members {
                uids: vec![],
                gids: vec![500],
            },
            superusers: vec![0, 990],
        }
    }

    #[test]
    fn each_role_has_the_permissions_of_those_below() {
        use Permission::*;
        let table = [
            (Role::Viewer, [true, false, false]),
            (Role::Operator, [true, true, false]),
            (Role::Engineer, [true, true, true]),
        ];
        for (role, expect) in table {
            assert_eq!(
                [Read, Operate, Engineering].map(|p| role.may(p)),
                expect,
                "{role:?}"
            );
        }
    }

    #[test]
    fn the_highest_membership_wins() {
        let m = map();
        assert_eq!(m.role_of(&local(1001, 100, &[])), Some(Role::Viewer));
        assert_eq!(m.role_of(&local(1001, 400, &[])), Some(Role::Operator));
        assert_eq!(m.role_of(&local(1002, 100, &[300])), Some(Role::Operator));
        assert_eq!(
            m.role_of(&local(1003, 100, &[300, 500])),
            Some(Role::Engineer)
        );
    }

    #[test]
    fn supplementary_groups_count_like_the_primary_one() {
        let m = map();
        assert_eq!(m.role_of(&local(2000, 100, &[400])), Some(Role::Operator));
        assert_eq!(m.role_of(&local(2000, 400, &[])), Some(Role::Operator));
    }

    #[test]
    fn superusers_are_engineers_and_strangers_get_nothing() {
        let m = map();
        assert_eq!(m.role_of(&local(0, 0, &[])), Some(Role::Engineer));
        assert_eq!(m.role_of(&local(990, 990, &[])), Some(Role::Engineer));
        assert_eq!(m.role_of(&local(2000, 100, &[101, 102])), None);
    }
}
