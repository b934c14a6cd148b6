//! The persisted operator state: atomic replacement, refusal of corrupt files, and no loss of
//! the old state when a write was cut short.

mod socket_common;

use std::path::{Path, PathBuf};

use filmcd::persist::{
    self, FORMAT, PersistError, PersistedAlarm, PersistedShelve, PersistedState,
};
use filmcd_core::control::ControllerKind;
use filmcd_core::zone::ZoneMode;

fn state(manual7: f64) -> PersistedState {
    let mut zone_modes = vec![ZoneMode::Auto; 49];
    zone_modes[6] = ZoneMode::Manual;
    let mut manual_pct = vec![40.0; 49];
    manual_pct[6] = manual7;
    PersistedState {
        format: FORMAT,
        line_id: "line-1".into(),
        zone_modes,
        manual_pct,
        controller: ControllerKind::Imc,
        sent_pct: (0..49).map(|z| 30.0 + z as f64 * 0.5).collect(),
        unacknowledged_alarms: vec![PersistedAlarm {
            name: "gauge-stale".into(),
            zone: None,
            first_raised_cycle: 1234,
            first_raised_unix_ms: 1_700_000_000_000,
        }],
        shelved_alarms: vec![PersistedShelve {
            name: "zone-unavailable".into(),
            zone: Some(7),
            until_unix_ms: 1_700_000_600_000,
        }],
        recipe: Some("edges-thin".into()),
    }
}

/// A state file in a folder of its own, removed when the test passes (kept when it fails).
struct StateFile(PathBuf);

impl std::ops::Deref for StateFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for StateFile {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for StateFile {
    fn drop(&mut self) {
        if let (Some(dir), false) = (self.0.parent(), std::thread::panicking()) {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

fn file() -> StateFile {
    StateFile(socket_common::temp_dir("persist").join("state.json"))
}

#[test]
fn atomic_write_round_trip() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    assert_eq!(persist::load(&f).unwrap(), Some(state(48.5)));
    persist::save(&f, &state(12.0)).unwrap();
    assert_eq!(persist::load(&f).unwrap(), Some(state(12.0)));
    assert!(
        !persist::temp_path(&f).exists(),
        "temporary file left after a good write"
    );
}

#[test]
fn file_from_before_shelving_loads_without_shelves() {
    let f = file();
    let mut v = serde_json::to_value(state(48.5)).unwrap();
    v.as_object_mut().unwrap().remove("shelved_alarms");
    v["unacknowledged_alarms"][0]
        .as_object_mut()
        .unwrap()
        .remove("zone");
    std::fs::write(&f, v.to_string()).unwrap();
    let s = persist::load(&f).unwrap().unwrap();
    assert!(s.shelved_alarms.is_empty());
    assert_eq!(s.unacknowledged_alarms[0].zone, None);
    assert_eq!(s.unacknowledged_alarms[0].name, "gauge-stale");
}

#[test]
fn missing_file_is_first_start() {
    assert_eq!(persist::load(&file()).unwrap(), None);
}

#[test]
fn corrupt_file_refused_naming_the_file() {
    let f = file();
    std::fs::write(&f, b"{\"format\": 1, \"line_id\": ").unwrap();
    let e = persist::load(&f).unwrap_err();
    assert!(matches!(e, PersistError::Corrupt { .. }), "{e}");
    assert!(e.to_string().contains(&f.display().to_string()), "{e}");
}

#[test]
fn out_of_range_or_inconsistent_values_refused() {
    let f = file();
    let mut s = state(48.5);
    s.manual_pct[3] = 150.0;
    std::fs::write(&f, serde_json::to_vec(&s).unwrap()).unwrap();
    let e = persist::load(&f).unwrap_err();
    assert!(e.to_string().contains("manual_pct[3]"), "{e}");

    let mut s = state(48.5);
    s.sent_pct.pop();
    std::fs::write(&f, serde_json::to_vec(&s).unwrap()).unwrap();
    assert!(
        persist::load(&f)
            .unwrap_err()
            .to_string()
            .contains("sent_pct")
    );

    let mut s = state(48.5);
    s.format = FORMAT + 1;
    std::fs::write(&f, serde_json::to_vec(&s).unwrap()).unwrap();
    assert!(matches!(
        persist::load(&f),
        Err(PersistError::Corrupt { .. })
    ));

    let mut v = serde_json::to_value(state(48.5)).unwrap();
    v["extra"] = serde_json::json!(1);
    std::fs::write(&f, v.to_string()).unwrap();
    assert!(matches!(
        persist::load(&f),
        Err(PersistError::Corrupt { .. })
    ));
}

#[test]
fn crash_mid_write_keeps_the_old_state() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    // A crash after the temporary file was partly written, before the rename.
    let half = serde_json::to_vec(&state(99.0)).unwrap();
    std::fs::write(persist::temp_path(&f), &half[..half.len() / 2]).unwrap();
    assert_eq!(persist::load(&f).unwrap(), Some(state(48.5)));
    // The next save replaces the leftover and lands.
    persist::save(&f, &state(60.0)).unwrap();
    assert_eq!(persist::load(&f).unwrap(), Some(state(60.0)));
}

#[test]
fn state_for_another_line_or_zone_count_does_not_fit() {
    let f = file();
    let s = state(48.5);
    assert!(s.fits(&f, "line-1", 49).is_ok());
    assert!(matches!(
        s.fits(&f, "line-2", 49),
        Err(PersistError::Mismatch { .. })
    ));
    assert!(matches!(
        s.fits(&f, "line-1", 48),
        Err(PersistError::Mismatch { .. })
    ));
}

/// 2023-11-14T22:13:20Z.
const NOW: u64 = 1_700_000_000;

fn aside(f: &Path) -> PathBuf {
    f.with_file_name("state.json.corrupt-20231114T221320Z")
}

#[test]
fn save_keeps_the_replaced_good_file_as_prev() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    assert!(
        !persist::prev_path(&f).exists(),
        "nothing to keep on the first save"
    );
    persist::save(&f, &state(12.0)).unwrap();
    assert_eq!(
        persist::load(&persist::prev_path(&f)).unwrap(),
        Some(state(48.5))
    );
    assert_eq!(persist::load(&f).unwrap(), Some(state(12.0)));
}

#[test]
fn corrupt_state_file_is_set_aside_and_the_previous_copy_restored() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    persist::save(&f, &state(12.0)).unwrap();
    std::fs::write(&f, b"{\"format\": 1, \"line_").unwrap();
    match persist::recover(&f, "line-1", 49, NOW) {
        persist::Recovered::Previous {
            state: s,
            set_aside,
            reason,
        } => {
            assert_eq!(s, state(48.5));
            assert_eq!(set_aside.as_deref(), Some(aside(&f).as_path()));
            assert!(reason.contains("corrupt"), "{reason}");
        }
        other => panic!("expected the previous copy, got {other:?}"),
    }
    assert_eq!(
        std::fs::read(aside(&f)).unwrap(),
        b"{\"format\": 1, \"line_",
        "the bad file is kept, byte for byte"
    );
    // The previous copy is the current file again: a second start finds it as it is.
    assert_eq!(
        persist::recover(&f, "line-1", 49, NOW + 1),
        persist::Recovered::Current(state(48.5))
    );
}

#[test]
fn unusable_state_and_previous_copy_are_set_aside_and_the_state_is_lost() {
    let f = file();
    std::fs::write(&f, b"not json").unwrap();
    std::fs::write(persist::prev_path(&f), b"{}").unwrap();
    match persist::recover(&f, "line-1", 49, NOW) {
        persist::Recovered::Lost { set_aside, reason } => {
            assert_eq!(set_aside.len(), 2, "{set_aside:?}");
            assert!(reason.contains("previous copy"), "{reason}");
        }
        other => panic!("expected lost, got {other:?}"),
    }
    assert!(!f.exists() && !persist::prev_path(&f).exists());
    assert!(aside(&f).exists());
    // Nothing left to trip over: the next start is a first start.
    assert_eq!(
        persist::recover(&f, "line-1", 49, NOW + 1),
        persist::Recovered::Nothing
    );
}

#[test]
fn state_of_another_line_is_set_aside_not_applied() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    assert!(matches!(
        persist::recover(&f, "line-2", 49, NOW),
        persist::Recovered::Lost { .. }
    ));
    assert!(aside(&f).exists() && !f.exists());
}

#[test]
fn a_write_cut_between_its_renames_is_recovered_from_prev() {
    let f = file();
    persist::save(&f, &state(48.5)).unwrap();
    persist::save(&f, &state(12.0)).unwrap();
    // The crash left the previous copy and no current file.
    std::fs::remove_file(&f).unwrap();
    assert!(matches!(
        persist::recover(&f, "line-1", 49, NOW),
        persist::Recovered::Previous {
            set_aside: None,
            ..
        }
    ));
    assert_eq!(persist::load(&f).unwrap(), Some(state(48.5)));
}
