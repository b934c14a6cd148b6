//! Logged-in sessions: a random token in an HttpOnly, SameSite=Strict cookie, and per session a
//! second random token the page must echo in the `X-CSRF-Token` header of every change. A
//! forged cross-site request carries the cookie at most, never the header.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use crate::identity::Role;

/// Sessions kept at most; the least recently used goes first.
const MAX_SESSIONS: usize = 1024;

pub const COOKIE: &str = "filmcd_session";

#[derive(Debug, Clone)]
pub struct Session {
    pub user: String,
    pub role: Role,
    pub csrf: String,
    last_used: Instant,
}

#[derive(Clone)]
pub struct Sessions {
    inner: Arc<Mutex<HashMap<String, Session>>>,
    idle: Duration,
}

/// 32 random bytes as hex, from the thread's CSPRNG (seeded from the OS).
fn token() -> String {
    let mut b = [0u8; 32];
    rand::Rng::fill(&mut rand::rng(), &mut b);
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// Compares without an early exit, so the time taken does not tell how much matched.
pub fn same_secret(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

impl Sessions {
    pub fn new(idle: Duration) -> Self {
        Self {
            inner: Arc::default(),
            idle,
        }
    }

    /// A new session for a user who just proved their password; returns (token, session).
    pub fn open(&self, user: &str, role: Role) -> (String, Session) {
        let mut m = self.inner.lock().unwrap_or_else(PoisonError::into_inner);
        let now = Instant::now();
        m.retain(|_, s| now.duration_since(s.last_used) < self.idle);
        if m.len() >= MAX_SESSIONS
            && let Some(oldest) = m
                .iter()
                .min_by_key(|(_, s)| s.last_used)
                .map(|(k, _)| k.clone())
        {
            m.remove(&oldest);
        }
        let s = Session {
            user: user.into(),
            role,
            csrf: token(),
            last_used: now,
        };
        let t = token();
        m.insert(t.clone(), s.clone());
        (t, s)
    }

    /// The live session of a cookie token, refreshed.
    pub fn get(&self, token: &str) -> Option<Session> {
        let mut m = self.inner.lock().unwrap_or_else(PoisonError::into_inner);
        let now = Instant::now();
        let s = m.get_mut(token)?;
        if now.duration_since(s.last_used) >= self.idle {
            m.remove(token);
            return None;
        }
        s.last_used = now;
        Some(s.clone())
    }

    pub fn close(&self, token: &str) {
        self.inner
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(token);
    }
}

/// The session token in a `Cookie` header value, if any.
pub fn token_in_cookies(header: &str) -> Option<&str> {
    header.split(';').find_map(|kv| {
        let (k, v) = kv.trim().split_once('=')?;
        (k == COOKIE).then_some(v)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_ends_when_idle_and_when_closed() {
        let s = Sessions::new(Duration::from_millis(50));
        let (t, sess) = s.open("ana", Role::Operator);
        assert_eq!(s.get(&t).map(|x| x.csrf), Some(sess.csrf));
        std::thread::sleep(Duration::from_millis(80));
        assert!(s.get(&t).is_none());
        let (t, _) = s.open("ana", Role::Operator);
        s.close(&t);
        assert!(s.get(&t).is_none());
    }

    #[test]
    fn the_cookie_is_found_among_others() {
        assert_eq!(
            token_in_cookies("a=1; filmcd_session=abc; b=2"),
            Some("abc")
        );
        assert_eq!(token_in_cookies("a=1"), None);
    }

    #[test]
    fn secrets_compare_in_full() {
        assert!(same_secret("abcd", "abcd"));
        assert!(!same_secret("abcd", "abce"));
        assert!(!same_secret("abc", "abcd"));
    }
}
