//! Which controller computes the setpoints: one definition for the config, the controller
//! worker, shared memory (a `u8` code) and the control socket (a lowercase name).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum ControllerKind {
    /// Thesis §5.1.1 (Eq. 5.3–5.7).
    Industrial = 0,
    /// Thesis §5.1.2 (Eq. 5.8) with a constrained QP.
    Imc = 1,
    /// Thesis §5.2: the observer-based IMC (eigenstructure-assigned gain, Eq. 5.38–5.39).
    Observer = 2,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 3] = [
        ControllerKind::Industrial,
        ControllerKind::Imc,
        ControllerKind::Observer,
    ];

    /// The value carried in `Command::value` and `Setpoints::controller`.
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.code() == c)
    }

    /// A code carried as an `f64` (a command's value): only an exact code is one.
    pub fn from_value(v: f64) -> Option<Self> {
        Self::ALL.into_iter().find(|k| f64::from(k.code()) == v)
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Industrial => "industrial",
            Self::Imc => "imc",
            Self::Observer => "observer",
        }
    }

    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_values_and_names_round_trip() {
        for k in ControllerKind::ALL {
            assert_eq!(ControllerKind::from_code(k.code()), Some(k));
            assert_eq!(ControllerKind::from_value(f64::from(k.code())), Some(k));
            assert_eq!(ControllerKind::from_name(k.name()), Some(k));
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
        }
        assert_eq!(ControllerKind::from_value(0.5), None);
        assert_eq!(ControllerKind::from_value(f64::NAN), None);
        assert_eq!(ControllerKind::from_code(9), None);
    }
}
