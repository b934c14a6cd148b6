//! The users file of the front ends that log users in (the web HMI, the OPC UA server): one
//! `[[user]]` table per person, with a role and an argon2id password hash (PHC string), never a
//! password. `filmcd hmi-user` writes it; the runtime reads it at start. Why passwords rather
//! than client certificates: docs/hmi.md.

use std::path::{Path, PathBuf};

use argon2::Argon2;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use serde::{Deserialize, Serialize};

use super::Role;

/// The file as written.
#[derive(Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawUsers {
    #[serde(default, rename = "user")]
    pub users: Vec<RawUser>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawUser {
    pub name: String,
    /// `viewer`, `operator` or `engineer`.
    pub role: String,
    /// argon2id PHC string (`$argon2id$v=19$m=…`).
    pub password_hash: String,
}

#[derive(Debug, thiserror::Error)]
pub enum UsersError {
    #[error("{file}: cannot read: {reason}")]
    Read { file: PathBuf, reason: String },
    #[error("{file}: {key}: {reason}")]
    Invalid {
        file: PathBuf,
        key: String,
        reason: String,
    },
    #[error("{file}: cannot write: {reason}")]
    Write { file: PathBuf, reason: String },
    #[error("hashing the password: {0}")]
    Hash(String),
}

/// One user as the HMI checks them.
#[derive(Debug, Clone)]
pub struct User {
    pub name: String,
    pub role: Role,
    hash: String,
}

/// The validated users file.
#[derive(Debug, Clone, Default)]
pub struct Users {
    users: Vec<User>,
}

pub fn parse_role(s: &str) -> Option<Role> {
    Role::ALL.into_iter().find(|r| r.name() == s)
}

fn valid_name(n: &str) -> bool {
    !n.is_empty()
        && n.len() <= 64
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

impl Users {
    pub fn load(file: &Path) -> Result<Self, UsersError> {
        let text = std::fs::read_to_string(file).map_err(|e| UsersError::Read {
            file: file.to_path_buf(),
            reason: e.to_string(),
        })?;
        Self::parse(file, &text)
    }

    pub fn parse(file: &Path, text: &str) -> Result<Self, UsersError> {
        let invalid = |key: String, reason: String| UsersError::Invalid {
            file: file.to_path_buf(),
            key,
            reason,
        };
        let raw: RawUsers =
            toml::from_str(text).map_err(|e| invalid(String::new(), e.message().to_string()))?;
        let mut users: Vec<User> = Vec::with_capacity(raw.users.len());
        for (i, u) in raw.users.into_iter().enumerate() {
            let key = |k: &str| format!("user[{i}].{k}");
            if !valid_name(&u.name) {
                return Err(invalid(
                    key("name"),
                    format!("must be 1-64 of A-Z a-z 0-9 - _ ., got {:?}", u.name),
                ));
            }
            if users.iter().any(|x| x.name == u.name) {
                return Err(invalid(key("name"), format!("{:?} appears twice", u.name)));
            }
            let role = parse_role(&u.role).ok_or_else(|| {
                invalid(
                    key("role"),
                    format!("must be viewer, operator or engineer, got {:?}", u.role),
                )
            })?;
            match PasswordHash::new(&u.password_hash) {
                Ok(h) if h.algorithm.as_str() == "argon2id" => {}
                _ => {
                    return Err(invalid(
                        key("password_hash"),
                        "must be an argon2id PHC string as `filmcd hmi-user` writes it".into(),
                    ));
                }
            }
            users.push(User {
                name: u.name,
                role,
                hash: u.password_hash,
            });
        }
        Ok(Self { users })
    }

    pub fn len(&self) -> usize {
        self.users.len()
    }

    pub fn is_empty(&self) -> bool {
        self.users.is_empty()
    }

    /// The user of that name, whatever their password (a front end that has already checked it).
    pub fn get(&self, name: &str) -> Option<&User> {
        self.users.iter().find(|u| u.name == name)
    }

    /// The user, when the name exists and the password matches its hash. Costly by design
    /// (argon2id): call it off the async threads.
    pub fn verify(&self, name: &str, password: &str) -> Option<&User> {
        let u = self.users.iter().find(|u| u.name == name)?;
        let hash = PasswordHash::new(&u.hash).ok()?;
        Argon2::default()
            .verify_password(password.as_bytes(), &hash)
            .ok()
            .map(|_| u)
    }
}

/// An argon2id PHC string for `password`, with a fresh random salt.
pub fn hash_password(password: &str) -> Result<String, UsersError> {
    let mut bytes = [0u8; 16];
    rand::Rng::fill(&mut rand::rng(), &mut bytes);
    let salt = SaltString::encode_b64(&bytes).map_err(|e| UsersError::Hash(e.to_string()))?;
    Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|e| UsersError::Hash(e.to_string()))
}

/// Adds or replaces `name` in the users file (created if absent), written atomically with mode
/// 0600: the hashes are not secrets, but there is no reason to let others try them offline.
pub fn set_user(file: &Path, name: &str, role: Role, password: &str) -> Result<(), UsersError> {
    if !valid_name(name) {
        return Err(UsersError::Invalid {
            file: file.to_path_buf(),
            key: "name".into(),
            reason: format!("must be 1-64 of A-Z a-z 0-9 - _ ., got {name:?}"),
        });
    }
    let mut raw: RawUsers = match std::fs::read_to_string(file) {
        Ok(text) => {
            // Validate what is there first, so a broken file is reported, not overwritten.
            Users::parse(file, &text)?;
            toml::from_str(&text).map_err(|e| UsersError::Invalid {
                file: file.to_path_buf(),
                key: String::new(),
                reason: e.message().to_string(),
            })?
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => RawUsers::default(),
        Err(e) => {
            return Err(UsersError::Read {
                file: file.to_path_buf(),
                reason: e.to_string(),
            });
        }
    };
    let entry = RawUser {
        name: name.into(),
        role: role.name().into(),
        password_hash: hash_password(password)?,
    };
    match raw.users.iter_mut().find(|u| u.name == name) {
        Some(u) => *u = entry,
        None => raw.users.push(entry),
    }
    let write = |e: std::io::Error| UsersError::Write {
        file: file.to_path_buf(),
        reason: e.to_string(),
    };
    let text = toml::to_string(&raw).map_err(|e| UsersError::Write {
        file: file.to_path_buf(),
        reason: e.to_string(),
    })?;
    let tmp = file.with_extension("toml.tmp");
    {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(write)?;
        f.write_all(text.as_bytes()).map_err(write)?;
        f.sync_all().map_err(write)?;
    }
    std::fs::rename(&tmp, file).map_err(write)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_user_verifies_with_its_password_only() {
        let dir = std::env::temp_dir().join(format!("filmcd-users-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("users.toml");
        set_user(&f, "ana", Role::Operator, "s3cret pass").unwrap();
        set_user(&f, "vic", Role::Viewer, "other").unwrap();
        let u = Users::load(&f).unwrap();
        assert_eq!(u.len(), 2);
        assert_eq!(
            u.verify("ana", "s3cret pass").map(|x| x.role),
            Some(Role::Operator)
        );
        assert!(u.verify("ana", "s3cret").is_none());
        assert!(u.verify("nobody", "s3cret pass").is_none());
        let text = std::fs::read_to_string(&f).unwrap();
        assert!(!text.contains("s3cret"), "the file holds hashes only");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_plain_password_in_the_file_is_refused_by_key() {
        let text = "[[user]]\nname = \"ana\"\nrole = \"operator\"\npassword_hash = \"hunter2\"\n";
        let e = Users::parse(Path::new("/x/users.toml"), text).unwrap_err();
        assert!(e.to_string().contains("user[0].password_hash"), "{e}");
    }

    #[test]
    fn an_unknown_role_is_refused_by_key() {
        let h = hash_password("x").unwrap();
        let text = format!("[[user]]\nname = \"ana\"\nrole = \"admin\"\npassword_hash = \"{h}\"\n");
        let e = Users::parse(Path::new("/x/users.toml"), &text).unwrap_err();
        assert!(e.to_string().contains("user[0].role"), "{e}");
    }
}
