//! The condensed QP against independent dense solves of Eq. 5.8 built from `ControlModel::gr`
//! with nalgebra: a closed form where only the mean constrains u, and the KKT conditions where
//! the box, the bending limit and held zones are active.

use nalgebra::{DMatrix, DVector};

use super::*;

fn model() -> ControlModel {
    ControlModel::thesis_49(0.5, 2)
}

/// A smooth disturbance large enough to push zones onto their move limits.
fn dhat(lanes: usize, amp: f64) -> Vec<f64> {
    (0..lanes)
        .map(|i| amp * ((i as f64 / 23.0).sin() + 0.4 * (i as f64 / 7.3 + 1.0).sin()))
        .collect()
}

/// `H = kp² GrᵀWGr + ρI` and `f = kp GrᵀWd̂ − ρ u_ref`, dense.
fn dense_objective(m: &ControlModel, d: &QpData) -> (DMatrix<f64>, DVector<f64>) {
    let kgr = m.gr() * m.kp;
    let w = DMatrix::from_diagonal(&DVector::from_column_slice(d.weights));
    let h = kgr.transpose() * &w * &kgr + DMatrix::identity(m.zones, m.zones) * RHO;
    let f = kgr.transpose() * (&w * DVector::from_column_slice(d.dhat))
        - DVector::from_column_slice(d.u_ref) * RHO;
    (h, f)
}

#[test]
fn mean_constrained_solve_matches_the_dense_closed_form() {
    let m = model();
    let (n, l) = (m.zones, m.lanes);
    let mut qp = CdQp::new(&m, None, 100, 10.0).unwrap();
    qp.set_roles(&vec![ZoneState::Auto; n]).unwrap();
    // Some lanes invalid, a box too wide to touch: only the mean equality constrains u.
    let weights: Vec<f64> = (0..l)
        .map(|i| if i % 17 == 3 { 0.0 } else { 1.0 })
        .collect();
    let dhat = dhat(l, 2.0);
    let u_ref: Vec<f64> = (0..n).map(|j| 50.0 + (j as f64 / 5.0).cos()).collect();
    let (lo, hi) = (vec![-1e3; n], vec![1e3; n]);
    let d = QpData {
        weights: &weights,
        dhat: &dhat,
        lo: &lo,
        hi: &hi,
        u_ref: &u_ref,
        mean: 48.0,
    };
    let u = qp.solve(&d).unwrap().to_vec();

    // [H 1/N; 1ᵀ/N 0] [u; λ] = [−f; mean]
    let (h, f) = dense_objective(&m, &d);
    let mut kkt = DMatrix::zeros(n + 1, n + 1);
    kkt.view_mut((0, 0), (n, n)).copy_from(&h);
    for j in 0..n {
        kkt[(j, n)] = 1.0 / n as f64;
        kkt[(n, j)] = 1.0 / n as f64;
    }
    let mut rhs = DVector::zeros(n + 1);
    rhs.rows_mut(0, n).copy_from(&(-&f));
    rhs[n] = d.mean;
    let exact = kkt.lu().solve(&rhs).unwrap();
    let worst = (0..n).map(|j| (u[j] - exact[j]).abs()).fold(0.0, f64::max);
    assert!(worst < 1e-7, "max |u − u_exact| = {worst:e} %");
}

#[test]
fn constrained_solve_satisfies_the_kkt_conditions() {
    let m = model();
    let (n, l) = (m.zones, m.lanes);
    let bend = 1.0;
    let mut roles = vec![ZoneState::Auto; n];
    roles[0] = ZoneState::Edge;
    roles[n - 1] = ZoneState::Edge;
    roles[n / 3] = ZoneState::Manual;
    let mut qp = CdQp::new(&m, Some(bend), 100, 10.0).unwrap();
    qp.set_roles(&roles).unwrap();
    let weights: Vec<f64> = (0..l)
        .map(|i| f64::from(u8::from((5..l - 5).contains(&i))))
        .collect();
    let dhat = dhat(l, 8.0);
    let mut u_ref = vec![50.0; n];
    u_ref[n / 3] = 47.0;
    let (mut lo, mut hi) = (vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        let half = if roles[j].is_held() {
            HELD_BAND_PCT
        } else {
            3.0
        };
        (lo[j], hi[j]) = (u_ref[j] - half, u_ref[j] + half);
    }
    let n_auto = roles.iter().filter(|r| !r.is_held()).count() as f64;
    let mean = 50.3;
    let d = QpData {
        weights: &weights,
        dhat: &dhat,
        lo: &lo,
        hi: &hi,
        u_ref: &u_ref,
        mean,
    };
    let u = DVector::from_column_slice(qp.solve(&d).unwrap());
    // Duals of the rows after `s − μᵀu = 0`, which the condensed form has eliminated.
    let z = &qp.solver.solution.z[1..];

    // The same constraints in u alone, in the solver's row order: mean, box, bending.
    let mut rows: Vec<(DVector<f64>, f64)> = Vec::new();
    let auto = DVector::from_iterator(n, roles.iter().map(|r| f64::from(u8::from(!r.is_held()))));
    rows.push((auto / n_auto, mean));
    for j in 0..n {
        let e = DVector::from_fn(n, |i, _| f64::from(u8::from(i == j)));
        rows.push((e.clone(), hi[j]));
        rows.push((-e, -lo[j]));
    }
    for i in 1..n - 1 {
        let mut a = DVector::zeros(n);
        (a[i - 1], a[i], a[i + 1]) = (1.0, -2.0, 1.0);
        let rhs = if roles[i - 1..=i + 1].iter().any(|r| !r.is_held()) {
            bend
        } else {
            RELAXED_PCT
        };
        rows.push((a.clone(), rhs));
        rows.push((-a, rhs));
    }
    assert_eq!(rows.len(), z.len());

    let (h, f) = dense_objective(&m, &d);
    let mut stationarity = &h * &u + &f;
    let (mut box_active, mut bend_active) = (0, 0);
    for (k, ((a, b), &zk)) in rows.iter().zip(z).enumerate() {
        stationarity += a * zk;
        let slack = b - a.dot(&u);
        if k == 0 {
            assert!(slack.abs() < 1e-7, "mean off by {slack:e}");
            continue;
        }
        assert!(slack > -1e-6, "row {k} violated by {:e}", -slack);
        assert!(zk > -1e-9, "row {k}: negative dual {zk:e}");
        assert!(
            (zk * slack).abs() < 1e-6,
            "row {k}: z·slack = {:e}",
            zk * slack
        );
        if zk > 1e-4 {
            let zone = (k - 1) / 2;
            if k <= 2 * n && !roles[zone].is_held() {
                box_active += 1;
            } else if k > 2 * n {
                bend_active += 1;
            }
        }
    }
    let worst = stationarity.amax();
    assert!(worst < 1e-7, "‖Hu + f + Aᵀz‖∞ = {worst:e}");
    // The case exercises what it claims to.
    assert!(
        box_active > 0 && bend_active > 0,
        "{box_active} box, {bend_active} bending active"
    );
}
