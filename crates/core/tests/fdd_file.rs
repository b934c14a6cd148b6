//! The FDD design file: a design survives TOML bit for bit, and bad files are refused with the
//! key that is wrong.

mod fdd_common;

use fdd_common::*;
use filmcd_core::fdd::{
    DesignSettings, FddDesign, FddFile, FddFileError, Target, Threshold, design_lanes, design_modal,
};

fn through_toml(f: &FddFile) -> FddFile {
    toml::from_str(&toml::to_string(f).unwrap()).unwrap()
}

fn modal_design() -> FddDesign {
    let mut d = design_modal(
        &line_modal(12),
        &Target::all(12),
        &DesignSettings::default(),
    )
    .unwrap();
    let th: Vec<Threshold> = (0..13)
        .map(|g| Threshold {
            centre: 1e-3 * g as f64,
            limit: 0.2 + 0.01 * g as f64,
        })
        .collect();
    d.set_thresholds(&th).unwrap();
    d
}

#[test]
fn designs_round_trip_through_toml_bit_for_bit() {
    let d = modal_design();
    assert_eq!(FddDesign::from_file(through_toml(&d.to_file())).unwrap(), d);
    let lanes = design_lanes(&thesis_model(), &Target::all(8), &DesignSettings::default()).unwrap();
    assert_eq!(
        FddDesign::from_file(through_toml(&lanes.to_file())).unwrap(),
        lanes
    );
}

fn key_of(e: FddFileError) -> String {
    match e {
        FddFileError::Invalid { key, .. } => key,
        FddFileError::Version { .. } => "version".into(),
    }
}

#[test]
fn bad_files_are_refused_naming_the_key() {
    let good = modal_design().to_file();
    let refuse = |f: FddFile| key_of(FddDesign::from_file(f).unwrap_err());

    let mut f = good.clone();
    f.version = 2;
    assert_eq!(refuse(f), "version");
    let mut f = good.clone();
    f.generators[3].p.pop();
    assert_eq!(refuse(f), "generators[3].p");
    let mut f = good.clone();
    f.generators[2].h[0] = f64::NAN;
    assert_eq!(refuse(f), "generators[2].p / h");
    let mut f = good.clone();
    f.generators[1].zone = Some(12);
    assert_eq!(refuse(f), "generators[1].zone");
    let mut f = good.clone();
    f.generators[4].limit = None;
    assert_eq!(refuse(f), "generators[4].centre / limit");
    let mut f = good.clone();
    f.generators[5].limit = Some(-1.0);
    assert_eq!(refuse(f), "generators[5].threshold");
    let mut f = good.clone();
    f.generators[0].p.iter_mut().for_each(|v| *v *= 2.0);
    assert_eq!(refuse(f), "generators[0].p");
    let mut f = good.clone();
    if let Some(m) = &mut f.output_modes {
        m[0][0] += 0.5;
    }
    assert_eq!(refuse(f), "output_modes");
    let mut f = good.clone();
    f.coordinates = "lanes".into();
    assert_eq!(refuse(f), "output_modes / input_modes");
    let mut f = good.clone();
    f.model_hash = "xyz".into();
    assert_eq!(refuse(f), "model_hash");

    // Unknown keys and NaN literals are stopped by the parser or the validation.
    let text = toml::to_string(&good).unwrap();
    assert!(toml::from_str::<FddFile>(&format!("extra = 1\n{text}")).is_err());
    let nan = text.replacen("j1 = ", "j1 = nan #", 1);
    let parsed: FddFile = toml::from_str(&nan).unwrap();
    assert_eq!(refuse(parsed), "generators[0].j1");
}
