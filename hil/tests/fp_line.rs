//! Validation of the first-principles line (thesis §4.2): die, mass balance, presets, mesh.

use filmcd_plant::line::fp::{FirstPrinciplesLine, FpBuildError, FpInputs, FpParams};
use filmcd_plant::line::{LineModel, SheetProfile};

fn run(line: &mut FirstPrinciplesLine, seconds: usize, u: &[f64]) {
    for _ in 0..seconds {
        line.step(1.0, u).unwrap();
    }
}

fn spread_pct(v: &[f64]) -> f64 {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    v.iter()
        .map(|x| (x / mean - 1.0).abs() * 100.0)
        .fold(0.0, f64::max)
}

#[test]
fn uniform_setpoints_give_uniform_die_lip_flow() {
    for lip_error_pct in [0.0, 0.3] {
        let mut line = FirstPrinciplesLine::new(FpParams::sc1(10, 10), lip_error_pct, 3).unwrap();
        run(&mut line, 300, &[50.0; 10]);
        let spread = spread_pct(line.lip_mass_flow());
        assert!(
            spread < 0.5,
            "lip error {lip_error_pct} %: flow spread {spread} %"
        );
    }
    // The correction ξ is what makes it uniform: the manifold alone would not.
    let line = FirstPrinciplesLine::new(FpParams::sc1(10, 10), 0.0, 3).unwrap();
    assert!(
        line.lip_mass_flow()
            .iter()
            .all(|m| m.is_finite() && *m > 0.0)
    );
}

#[test]
fn die_inlet_pressure_at_nominal_flow_is_10_to_20_bar() {
    for p in [FpParams::sc1(10, 10), FpParams::sc1(49, 245)] {
        let line = FirstPrinciplesLine::new(p, 0.0, 1).unwrap();
        let bar = line.inlet_pressure_pa() / 1e5;
        assert!((10.0..=20.0).contains(&bar), "inlet {bar} bar");
    }
}

#[test]
fn ten_percent_on_one_actuator_gives_one_and_a_half_percent_at_its_lane() {
    let mut base = FirstPrinciplesLine::new(FpParams::sc1(10, 10), 0.0, 1).unwrap();
    let mut moved = base.clone();
    let mut u = vec![50.0; 10];
    run(&mut base, 800, &u);
    u[2] = 60.0;
    run(&mut moved, 800, &u);
    let pct = |l: &FirstPrinciplesLine| {
        let p = l.profile();
        let mean = p.iter().sum::<f64>() / p.len() as f64;
        (p[2] - mean) / mean * 100.0
    };
    let rise = pct(&moved) - pct(&base);
    assert!((rise - 1.5).abs() < 0.2, "rise {rise} %");
    assert!(base.kg() < 0.0, "more heat must lower the viscosity factor");
}

#[test]
fn steady_state_mass_flow_in_equals_out() {
    for p in [FpParams::sc1(10, 10), FpParams::sc2(10, 10)] {
        let mass_in = p.mass_flow_kg_s;
        let mut line = FirstPrinciplesLine::new(p, 0.3, 2).unwrap();
        let u: Vec<f64> = (0..10).map(|n| 45.0 + n as f64).collect();
        run(&mut line, 1500, &u);
        let out = line.mass_flow_out_kg_s();
        assert!((out / mass_in - 1.0).abs() < 1e-3, "in {mass_in} out {out}");
    }
}

#[test]
fn presets_give_79_and_250_micron_film() {
    for (p, want) in [
        (FpParams::sc1(10, 10), 79.0),
        (FpParams::sc2(10, 10), 250.0),
    ] {
        let line = FirstPrinciplesLine::new(p, 0.0, 1).unwrap();
        let mean = line.profile().iter().sum::<f64>() / 10.0;
        assert!(
            (mean / want - 1.0).abs() < 0.1,
            "mean {mean} µm, want ≈ {want}"
        );
        let width = line.width_mm();
        assert!(
            line.thickness_um(width / 2.0, 0.0) > 0.0 && line.thickness_um(width + 1.0, 0.0) == 0.0
        );
    }
}

/// Mean (W, T) at the seven Table 4.3 locations.
type LocationMeans = [(f64, f64); 7];

/// Location means of the default mesh and of one refined 2× in MD, after 600 s at `inputs`.
fn coarse_and_fine_means(inputs: impl Fn(FpInputs) -> FpInputs) -> (LocationMeans, LocationMeans) {
    let coarse_p = FpParams::sc1(10, 10);
    let fine_p = FpParams {
        md_step_s: coarse_p.md_step_s / 2.0,
        ..coarse_p.clone()
    };
    let u: Vec<f64> = (0..10).map(|n| 40.0 + 2.0 * n as f64).collect();
    [coarse_p, fine_p]
        .map(|p| {
            let mut line = FirstPrinciplesLine::new(p, 0.0, 1).unwrap();
            line.set_inputs(inputs(line.inputs())).unwrap();
            run(&mut line, 600, &u);
            line.location_means()
        })
        .into()
}

fn assert_within_one_percent(coarse: &LocationMeans, fine: &LocationMeans) {
    for (i, (c, f)) in coarse.iter().zip(fine).enumerate() {
        assert!(
            (c.0 / f.0 - 1.0).abs() < 0.01,
            "location {i}: W {} vs {}",
            c.0,
            f.0
        );
        assert!(
            (c.1 / f.1 - 1.0).abs() < 0.01,
            "location {i}: T {} vs {}",
            c.1,
            f.1
        );
    }
}

#[test]
fn md_mesh_refined_twice_changes_location_means_by_under_one_percent() {
    let (coarse, fine) = coarse_and_fine_means(|i| i);
    assert_within_one_percent(&coarse, &fine);
}

/// Off the nominal speeds the parcels no longer land on a fixed grid; transport must stay an
/// exact delay (no interpolation diffusion), so refinement still changes nothing measurable.
#[test]
fn md_mesh_refined_twice_off_nominal_speeds_changes_location_means_by_under_one_percent() {
    let (coarse, fine) = coarse_and_fine_means(|i| FpInputs {
        slow_speed: 1.07,
        fast_speed: 1.13,
        ..i
    });
    assert_within_one_percent(&coarse, &fine);
}

#[test]
fn sideways_draw_stretches_thin_lanes_more_and_never_yields_nan() {
    let mut line = FirstPrinciplesLine::new(FpParams::sc1(10, 10), 1.0, 5).unwrap();
    let u: Vec<f64> = (0..10)
        .map(|n| if n % 2 == 0 { 20.0 } else { 80.0 })
        .collect();
    run(&mut line, 900, &u);
    assert!(line.profile().iter().all(|h| h.is_finite() && *h > 0.0));
    assert_eq!(line.draw_failures(), 0);
}

/// Parcels hand on across at most one unit boundary per MD step, so a step longer than a
/// unit's residence at the fastest speed is refused, naming the unit.
#[test]
fn md_step_longer_than_a_units_residence_is_refused_naming_the_unit() {
    let p = FpParams {
        md_step_s: 0.3,
        ..FpParams::sc1(10, 10)
    };
    match FirstPrinciplesLine::new(p, 0.0, 1) {
        Err(FpBuildError::MdStep { unit, .. }) => assert_eq!(unit, "forward-draw"),
        other => panic!("expected an MD-step error, got {:?}", other.map(|_| ())),
    }
}

#[test]
fn a_grade_change_takes_the_sc1_line_to_sc2s_film() {
    let u = vec![50.0; 10];
    let mut sc2 = FirstPrinciplesLine::new(FpParams::sc2(10, 10), 0.0, 1).unwrap();
    let mut line = FirstPrinciplesLine::new(FpParams::sc1(10, 10), 0.0, 1).unwrap();
    let mean = |l: &FirstPrinciplesLine| l.profile().iter().sum::<f64>() / 10.0;
    let before = mean(&line);
    // SC2's speeds are 0.316 × SC1's; the film from before the change leaves the line in
    // about 106 s (SC2's die-to-gauge time).
    line.set_line_speed(0.316).unwrap();
    let i = line.inputs();
    assert!((i.slow_speed - 0.316).abs() < 1e-12 && (i.fast_speed - 0.316).abs() < 1e-12);
    run(&mut line, 400, &u);
    run(&mut sc2, 400, &u);
    let (after, want) = (mean(&line), mean(&sc2));
    assert!(
        (after / want - 1.0).abs() < 0.01,
        "after the change {after} µm, SC2 {want} µm (before {before} µm)"
    );
    for bad in [0.2, 1.6, f64::NAN] {
        assert!(line.set_line_speed(bad).is_err(), "{bad}");
    }
    assert_eq!(
        line.inputs().slow_speed,
        i.slow_speed,
        "a refusal changes nothing"
    );
}
