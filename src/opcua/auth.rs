//! Who may open a session: users of the shared users file by name and password (argon2id,
//! checked off the async threads), and anonymous sessions only with `opcua.anonymous_read`.
//! Viewers and anonymous sessions see every node read-only. A session is admitted when it logs
//! in only while the sessions open leave its role's share free (`SessionGate`): the slots
//! reserved for operators and engineers stay theirs.

use std::sync::atomic::Ordering;
use std::sync::{Arc, OnceLock, Weak};
use std::time::Duration;

use async_trait::async_trait;
use ua::nodes::AccessLevel;
use ua::server::authenticator::{AuthManager, Password, UserToken, user_pass_security_policy_id};
use ua::server::{ServerEndpoint, ServerInfo};
use ua::types::{
    Error, NodeId, StatusCode, UAString, UserTokenPolicy, UserTokenType, VariableId, Variant,
};

use super::Health;
use crate::identity::users::Users;
use crate::identity::{self, ConnectionLimits, Identity, Permission, Role, UserPeer};

/// The anonymous token's policy id, as the server checks it (the crate keeps its own private).
const POLICY_ID_ANONYMOUS: &str = "anonymous";

/// A refused login waits this long before its answer: slows a password-guessing client down
/// without holding anything shared.
const REFUSAL_DELAY: Duration = Duration::from_millis(300);

pub struct UsersAuth {
    pub users: Arc<Users>,
    pub anonymous_read: bool,
    pub health: Arc<Health>,
    pub gate: SessionGate,
}

/// Sessions per role. The crate caps sessions at `limits.max` when they are created, before
/// anyone has logged in; here, at login, a role is admitted only while the sessions open (its
/// own included, activated or not) are within its share. Abandoned sessions free their slot at
/// the session timeout.
pub struct SessionGate {
    pub limits: ConnectionLimits,
    /// The running server's, for its session count; set once it is built (weak: the server
    /// holds this authenticator).
    pub server: OnceLock<Weak<ServerInfo>>,
}

impl SessionGate {
    pub fn new(limits: ConnectionLimits) -> Self {
        Self {
            limits,
            server: OnceLock::new(),
        }
    }

    /// Sessions open now, from the server's diagnostics; `None` before it runs.
    fn open(&self) -> Option<usize> {
        let info = self.server.get()?.upgrade()?;
        let v = info.diagnostics.get(
            VariableId::Server_ServerDiagnostics_ServerDiagnosticsSummary_CurrentSessionCount,
        )?;
        match v.value {
            Some(Variant::UInt32(n)) => Some(n as usize),
            _ => None,
        }
    }

    /// Whether a session of `role` (`None`: anonymous, a viewer's share) may log in now. Without
    /// a count (not running yet) the crate's own cap is all there is.
    pub fn admits(&self, role: Option<Role>) -> bool {
        within_share(&self.limits, self.open(), role)
    }
}

fn within_share(limits: &ConnectionLimits, open: Option<usize>, role: Option<Role>) -> bool {
    let share = limits.share(role.unwrap_or(Role::Viewer));
    open.is_none_or(|n| n <= share)
}

pub fn identity(name: &str) -> Identity {
    Identity::User(UserPeer {
        name: name.to_string(),
        front_end: "opcua",
        remote: None,
    })
}

impl UsersAuth {
    /// Refuses a login that would take a slot kept for a higher role.
    fn check_share(&self, who: &Identity, role: Option<Role>) -> Result<(), Error> {
        if self.gate.admits(role) {
            return Ok(());
        }
        self.health.refused_sessions.fetch_add(1, Ordering::Relaxed);
        let share = self.gate.limits.share(role.unwrap_or(Role::Viewer));
        let reason = format!(
            "the sessions a {} may hold ({share} of {}) are taken",
            role.map_or("session without a user", Role::name),
            self.gate.limits.max
        );
        identity::refused_connection(who, &reason);
        Err(Error::new(StatusCode::BadTooManySessions, reason))
    }

    /// The role of a session's user; `None` for an anonymous session or a user who has left
    /// the file (it is read at start, so that cannot happen while the server runs).
    pub fn role(&self, token: &UserToken) -> Option<Role> {
        if token.is_anonymous() {
            return None;
        }
        self.users.get(&token.0).map(|u| u.role)
    }
}

#[async_trait]
impl AuthManager for UsersAuth {
    async fn authenticate_anonymous_token(&self, _endpoint: &ServerEndpoint) -> Result<(), Error> {
        if self.anonymous_read {
            return self.check_share(&Identity::Service("opcua-anonymous"), None);
        }
        self.health.refused_logins.fetch_add(1, Ordering::Relaxed);
        identity::refused_connection(
            &Identity::Service("opcua-anonymous"),
            "anonymous sessions are off (opcua.anonymous_read)",
        );
        Err(Error::new(
            StatusCode::BadIdentityTokenRejected,
            "anonymous sessions are not allowed; log in as a user",
        ))
    }

    async fn authenticate_username_identity_token(
        &self,
        _endpoint: &ServerEndpoint,
        username: &str,
        password: &Password,
    ) -> Result<UserToken, Error> {
        let (users, name, pw) = (
            self.users.clone(),
            username.to_string(),
            password.get().to_string(),
        );
        // argon2id is slow on purpose: off the async threads.
        let found =
            tokio::task::spawn_blocking(move || users.verify(&name, &pw).map(|u| u.name.clone()))
                .await
                .ok()
                .flatten();
        match found {
            Some(name) => {
                let role = self.users.get(&name).map(|u| u.role);
                self.check_share(&identity(&name), role)?;
                tracing::info!(target: "filmcd::audit", user = %name, front_end = "opcua", "login");
                Ok(UserToken(name))
            }
            None => {
                self.health.refused_logins.fetch_add(1, Ordering::Relaxed);
                identity::refused_connection(&identity(username), "unknown user or wrong password");
                tokio::time::sleep(REFUSAL_DELAY).await;
                Err(Error::new(
                    StatusCode::BadUserAccessDenied,
                    "unknown user or wrong password",
                ))
            }
        }
    }

    fn effective_user_access_level(
        &self,
        token: &UserToken,
        user_access_level: AccessLevel,
        _node_id: &NodeId,
    ) -> AccessLevel {
        if self.role(token).is_some_and(|r| r.may(Permission::Operate)) {
            user_access_level
        } else {
            user_access_level - AccessLevel::CURRENT_WRITE
        }
    }

    fn user_token_policies(&self, endpoint: &ServerEndpoint) -> Vec<UserTokenPolicy> {
        let mut p = Vec::with_capacity(2);
        if self.anonymous_read {
            p.push(UserTokenPolicy {
                policy_id: UAString::from(POLICY_ID_ANONYMOUS),
                token_type: UserTokenType::Anonymous,
                issued_token_type: UAString::null(),
                issuer_endpoint_url: UAString::null(),
                security_policy_uri: UAString::null(),
            });
        }
        // No policy URI of its own: the password is encrypted with the channel's policy, to the
        // server's certificate, inside a channel that is encrypted too.
        p.push(UserTokenPolicy {
            policy_id: user_pass_security_policy_id(endpoint),
            token_type: UserTokenType::UserName,
            issued_token_type: UAString::null(),
            issuer_endpoint_url: UAString::null(),
            security_policy_uri: UAString::null(),
        });
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ua::crypto::SecurityPolicy;
    use ua::server::ANONYMOUS_USER_TOKEN_ID;
    use ua::types::MessageSecurityMode;

    fn auth(anonymous_read: bool) -> UsersAuth {
        let h = crate::identity::users::hash_password("operator-pass").unwrap();
        let text = format!(
            "[[user]]\nname = \"ana\"\nrole = \"operator\"\npassword_hash = \"{h}\"\n\
             [[user]]\nname = \"vic\"\nrole = \"viewer\"\npassword_hash = \"{h}\"\n"
        );
        UsersAuth {
            users: Arc::new(Users::parse(std::path::Path::new("/u.toml"), &text).unwrap()),
            anonymous_read,
            health: Arc::new(Health::default()),
            gate: SessionGate::new(ConnectionLimits::new(4, 1, 1).unwrap()),
        }
    }

    fn endpoint() -> ServerEndpoint {
        (
            "/",
            SecurityPolicy::Basic256Sha256,
            MessageSecurityMode::SignAndEncrypt,
            &[] as &[&str],
        )
            .into()
    }

    #[test]
    fn anonymous_is_offered_only_when_configured() {
        let types = |a: &UsersAuth| -> Vec<UserTokenType> {
            a.user_token_policies(&endpoint())
                .iter()
                .map(|p| p.token_type)
                .collect()
        };
        assert_eq!(types(&auth(false)), vec![UserTokenType::UserName]);
        assert_eq!(
            types(&auth(true)),
            vec![UserTokenType::Anonymous, UserTokenType::UserName]
        );
    }

    #[test]
    fn only_operators_and_engineers_keep_write_access() {
        let a = auth(true);
        let rw = AccessLevel::CURRENT_READ | AccessLevel::CURRENT_WRITE;
        let id = NodeId::new(2, "x".to_string());
        // AccessLevel has no PartialEq: compare its bits.
        let level = |who: &str| {
            a.effective_user_access_level(&UserToken(who.into()), rw, &id)
                .bits()
        };
        let (rw, ro) = (rw.bits(), AccessLevel::CURRENT_READ.bits());
        assert_eq!(level("ana"), rw);
        assert_eq!(level("vic"), ro);
        assert_eq!(level(ANONYMOUS_USER_TOKEN_ID), ro);
        assert_eq!(level("nobody"), ro);
        assert_eq!(a.role(&UserToken("vic".into())), Some(Role::Viewer));
    }

    #[test]
    fn a_viewer_is_refused_the_slots_kept_for_operators_and_engineers() {
        // 4 sessions, 1 kept for operators and engineers, 1 more for engineers alone; `open`
        // counts the session logging in.
        let l = ConnectionLimits::new(4, 1, 1).unwrap();
        let ok = |open, role| within_share(&l, Some(open), role);
        assert!(ok(2, None) && ok(2, Some(Role::Viewer)));
        assert!(!ok(3, None) && !ok(3, Some(Role::Viewer)));
        assert!(ok(3, Some(Role::Operator)) && !ok(4, Some(Role::Operator)));
        assert!(ok(4, Some(Role::Engineer)));
        assert!(
            within_share(&l, None, None),
            "no count yet: the crate's cap"
        );
    }
}
