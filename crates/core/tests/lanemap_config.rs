//! LaneMapConfig validation: every bad value is named by its key path.

use filmcd_core::lanemap::{EdgeTrim, LaneMapConfig, LaneMapConfigRaw, ZoneMap};

fn err(raw: LaneMapConfigRaw) -> String {
    LaneMapConfig::from_raw(&raw).unwrap_err().to_string()
}

#[test]
fn default_config_is_valid_and_linear() {
    let c = LaneMapConfig::from_raw(&LaneMapConfigRaw::default()).unwrap();
    assert_eq!((c.lanes, c.zones), (245, 49));
    assert!(matches!(c.zone_map, ZoneMap::Linear { .. }));
    assert_eq!(c.edge_trim, EdgeTrim::Lanes(0.0));
}

#[test]
fn bad_values_name_their_key_and_reason() {
    let d = LaneMapConfigRaw::default;
    assert_eq!(
        err(LaneMapConfigRaw { lanes: 1, ..d() }),
        "lanemap.lanes: must be in 2..=100000, got 1"
    );
    assert!(err(LaneMapConfigRaw { zones: 300, ..d() }).starts_with("lanemap.zones:"));
    assert_eq!(
        err(LaneMapConfigRaw {
            filter_alpha: f64::NAN,
            ..d()
        }),
        "lanemap.filter_alpha: must be a number in 0..=0.99, got NaN"
    );
    assert!(
        err(LaneMapConfigRaw {
            spike_window: 4,
            ..d()
        })
        .starts_with("lanemap.spike_window:")
    );
    assert!(
        err(LaneMapConfigRaw {
            edge_detection: "laser".into(),
            ..d()
        })
        .starts_with("lanemap.edge_detection:")
    );
    assert!(
        err(LaneMapConfigRaw {
            edge_trim_mm: Some(5.0),
            ..d()
        })
        .contains("not both")
    );
    assert!(
        err(LaneMapConfigRaw {
            invalid_fraction_max: 1.5,
            ..d()
        })
        .starts_with("lanemap.invalid_fraction_max:")
    );
    assert!(
        err(LaneMapConfigRaw {
            max_samples_per_traverse: 10,
            ..d()
        })
        .starts_with("lanemap.max_samples_per_traverse:")
    );
}

#[test]
fn zone_table_must_have_one_increasing_centre_per_zone() {
    let d = || LaneMapConfigRaw {
        lanes: 10,
        zones: 3,
        max_samples_per_traverse: 100,
        edge_trim_lanes: None,
        max_hole_lanes: 1,
        ..Default::default()
    };
    assert!(
        LaneMapConfig::from_raw(&LaneMapConfigRaw {
            zone_centre_lanes: Some(vec![1.0, 4.5, 8.0]),
            ..d()
        })
        .is_ok()
    );
    assert!(
        err(LaneMapConfigRaw {
            zone_centre_lanes: Some(vec![1.0, 4.5]),
            ..d()
        })
        .starts_with("lanemap.zone_centre_lanes:")
    );
    assert!(
        err(LaneMapConfigRaw {
            zone_centre_lanes: Some(vec![1.0, 4.5, 4.0]),
            ..d()
        })
        .starts_with("lanemap.zone_centre_lanes[2]: must increase")
    );
    assert!(
        err(LaneMapConfigRaw {
            zone_centre_lanes: Some(vec![1.0, 4.5, 9.5]),
            ..d()
        })
        .starts_with("lanemap.zone_centre_lanes[2]:")
    );
}
