//! The first-principles line's forward-draw neck-in follows the draw (thesis Eq. 3.40 with η
//! depending on the draw ratio, `line::fp` setup): a slower fast nip draws less, the sheet
//! necks in less, its edges thicken less and the outer zones' responses move inwards on the
//! gauge's lanes.

use filmcd_plant::line::fp::params::Deformation;
use filmcd_plant::line::fp::{FirstPrinciplesLine, FpInputs, FpParams};
use filmcd_plant::line::{LineModel, SheetProfile};

/// Depth of a free edge's neck-in at draw ratio `dr`: 1 − DR^(−1/2).
fn depth(dr: f64) -> f64 {
    1.0 - dr.powf(-0.5)
}

fn slower(line: &mut FirstPrinciplesLine, fast: f64) {
    let inputs = FpInputs {
        fast_speed: fast,
        ..line.inputs()
    };
    line.set_inputs(inputs).unwrap();
    // One MD step carries the new widths to the gauge (the sheet width follows the draws'
    // latest solution, `line::fp` module docs).
    let u = vec![line.reference_pct(); line.zones()];
    line.step(line.params().md_step_s, &u).unwrap();
}

/// The preset with the forward draw's edge neck-in set to `edge`.
fn with_draw_edge(zones: usize, lanes: usize, edge: f64, reach: f64) -> FpParams {
    let mut p = FpParams::sc1(zones, lanes);
    p.draw_neck_in_reach = reach;
    for u in p.units.iter_mut() {
        if let Deformation::ForwardDraw { edge_extra, .. } = &mut u.deformation {
            *edge_extra = edge;
        }
    }
    p
}

/// The edge lane's thickness above the middle's in the settled final profile, % of mean.
fn edge_excess(l: &FirstPrinciplesLine) -> f64 {
    let d = l.true_disturbance_pct();
    d[0] - d[d.len() / 2]
}

#[test]
fn a_slower_fast_nip_thickens_the_edges_less_by_the_edge_law() {
    let p = FpParams::sc1(49, 245);
    let nominal_draw = p.fast_speed_m_s / p.slow_speed_m_s;
    let draw_edge = with_draw_edge(49, 245, 0.05, p.draw_neck_in_reach);
    let no_draw_edge = with_draw_edge(49, 245, 0.0, p.draw_neck_in_reach);
    // The draw's share of the edge thickening, at the preset's speed and 0.8 × its fast nip
    // (the casting's own neck-in, the rest, does not follow the draw).
    let share = |fast: f64| {
        let mut with = FirstPrinciplesLine::new(draw_edge.clone(), 0.0, 1).unwrap();
        let mut without = FirstPrinciplesLine::new(no_draw_edge.clone(), 0.0, 1).unwrap();
        slower(&mut with, fast);
        slower(&mut without, fast);
        assert!((with.draw_ratio() - fast * nominal_draw).abs() < 1e-9);
        edge_excess(&with) - edge_excess(&without)
    };
    let (at_nominal, at_slower) = (share(1.0), share(0.8));
    let law = depth(0.8 * nominal_draw) / depth(nominal_draw);
    let got = at_slower / at_nominal;
    println!(
        "draw's edge thickening {at_nominal:.4} % → {at_slower:.4} %: {got:.4} (law {law:.4})"
    );
    assert!(
        at_nominal > 1.0,
        "the draw's edge neck-in thickens the edge: {at_nominal} %"
    );
    assert!(
        (got - law).abs() < 0.03,
        "the draw's edge thickening scales by {got}, the law by {law}"
    );
    // The shipped preset's width does not move with the speed: the edges give up what the
    // middle keeps.
    let mut line = FirstPrinciplesLine::new(p, 0.0, 1).unwrap();
    slower(&mut line, 1.0);
    let width = line.width_mm();
    slower(&mut line, 0.8);
    assert!((line.width_mm() / width - 1.0).abs() < 1e-3);
}

#[test]
fn the_zone_centres_on_the_gauge_lanes_move_with_the_fast_nip_speed() {
    // A line whose draw necks in deeper and further (draw_edge_neck_in, draw_neck_in_reach):
    // 10 zones keep the 2N settles cheap.
    let p = with_draw_edge(10, 50, 0.2, 0.08);
    let mut line = FirstPrinciplesLine::new(p, 0.0, 1).unwrap();
    let nominal = line.gauge_zone_centres(1.0);
    slower(&mut line, 0.8);
    let slow = line.gauge_zone_centres(1.0);
    println!("zone centres on the gauge's lanes: nominal {nominal:.3?}\nslower {slow:.3?}");
    // Less neck-in: the edge lanes, narrowed less, take more of the gauge's width, so the
    // outer zones' peaks sit further in on the gauge's lanes; the middle stays.
    let last = nominal.len() - 1;
    assert!(
        slow[1] > nominal[1] + 0.05 && slow[last - 1] < nominal[last - 1] - 0.05,
        "nominal {nominal:?}\nslower {slow:?}"
    );
    assert!(slow[0] > nominal[0] && slow[last] < nominal[last]);
    let mid = nominal.len() / 2;
    assert!((slow[mid] - nominal[mid]).abs() < (slow[1] - nominal[1]).abs());
}
