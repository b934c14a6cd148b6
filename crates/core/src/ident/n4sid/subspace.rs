//! The subspace step: block-Hankel data matrices, their LQ factorisation, the N4SID/MOESP
//! weighting, the SVD, the model order and the extended observability matrix Γ_i.
//!
//! With i past and i future block rows and j = N − 2i + 1 columns, the stacked data matrix
//! [U_f; U_p; Y_p; Y_f] = L Qᵀ is factored by a QR decomposition of its transpose (L = Rᵀ), so the
//! j-column matrices never have to be multiplied out. With W_p = [U_p; Y_p]:
//! * N4SID: oblique projection Y_f /_{U_f} W_p = L32 L22⁺ W_p, whose SVD equals that of
//!   L32 L22⁺ [L21 L22] because [Q1 Q2] has orthonormal columns;
//! * MOESP: the same projection post-multiplied by Π⊥(U_f), which reduces to L32 Q2ᵀ, so the SVD of
//!   L32 alone.
//!
//! Either way the left singular vectors of the n dominant values span Γ_i = [C; CA; …; CA^(i−1)]
//! and Γ_i = U_1 S_1^(1/2) in one particular state basis.

use nalgebra::DMatrix;

use super::settings::{N4sidError, N4sidSettings, OrderSelection, Weighting};

/// Γ_i and the singular values it was cut from.
#[derive(Debug, Clone)]
pub(crate) struct Subspace {
    pub gamma: DMatrix<f64>,
    pub singular_values: Vec<f64>,
}

/// Samples needed for `block_rows` with m inputs and l outputs: the transposed data matrix must be
/// at least as tall as it is wide, j ≥ 2i(m + l).
pub(crate) fn samples_needed(block_rows: usize, inputs: usize, outputs: usize) -> usize {
    2 * block_rows * (inputs + outputs) + 2 * block_rows - 1
}

/// `u`, `y` are centred (inputs × N, outputs × N).
pub(crate) fn observability(
    u: &DMatrix<f64>,
    y: &DMatrix<f64>,
    settings: &N4sidSettings,
) -> Result<Subspace, N4sidError> {
    let i = settings.block_rows;
    let (m, l, n_samples) = (u.nrows(), y.nrows(), u.ncols());
    if i == 0 {
        return Err(N4sidError::BlockRows);
    }
    let needed = samples_needed(i, m, l);
    if n_samples < needed {
        return Err(N4sidError::TooFewSamples {
            samples: n_samples,
            block_rows: i,
            needed,
        });
    }
    let j = n_samples - 2 * i + 1;
    let (mi, li) = (m * i, l * i);
    let p = 2 * mi + 2 * li;
    let scale = 1.0 / (j as f64).sqrt();
    // Column blocks of Hᵀ: U_f | U_p | Y_p | Y_f, each block row r holding sample c + r (+ i).
    let ht = DMatrix::from_fn(j, p, |c, col| {
        if col < mi {
            u[(col % m, c + i + col / m)] * scale
        } else if col < 2 * mi {
            let q = col - mi;
            u[(q % m, c + q / m)] * scale
        } else if col < 2 * mi + li {
            let q = col - 2 * mi;
            y[(q % l, c + q / l)] * scale
        } else {
            let q = col - 2 * mi - li;
            y[(q % l, c + i + q / l)] * scale
        }
    });
    let lower = ht.qr().unpack_r().transpose();

    check_excitation(&lower, 2 * mi)?;

    let wp = mi..2 * mi + li;
    let l32 = lower
        .view((2 * mi + li, wp.start), (li, wp.len()))
        .into_owned();
    let projected = match settings.weighting {
        Weighting::Moesp => l32,
        Weighting::N4sid => {
            let l22 = lower
                .view((wp.start, wp.start), (wp.len(), wp.len()))
                .into_owned();
            let l2 = lower.view((wp.start, 0), (wp.len(), wp.end)).into_owned(); // [L21 L22]
            let svd22 = l22.svd(true, true);
            let tol = 1e-12 * svd22.singular_values.max().max(f64::MIN_POSITIVE);
            let l22_pinv = svd22.pseudo_inverse(tol).map_err(N4sidError::Numerical)?;
            l32 * l22_pinv * l2
        }
    };
    let svd = projected
        .try_svd(true, false, 1e-14, 10_000)
        .ok_or(N4sidError::Numerical(
            "SVD of the projected data did not converge",
        ))?;
    let mut order_idx: Vec<usize> = (0..svd.singular_values.len()).collect();
    order_idx.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let singular_values: Vec<f64> = order_idx.iter().map(|&k| svd.singular_values[k]).collect();
    let u_left = svd.u.ok_or(N4sidError::Numerical(
        "SVD returned no left singular vectors",
    ))?;

    // A from shift invariance needs l(i − 1) ≥ n rows.
    let available = (l * (i - 1)).min(singular_values.len());
    let n = choose_order(&singular_values, settings.order, available)?;
    let gamma = DMatrix::from_fn(li, n, |r, k| {
        u_left[(r, order_idx[k])] * singular_values[k].sqrt()
    });
    Ok(Subspace {
        gamma,
        singular_values,
    })
}

/// Persistent excitation of order 2i: the input block of L must be well conditioned.
fn check_excitation(lower: &DMatrix<f64>, input_rows: usize) -> Result<(), N4sidError> {
    let l11 = lower.view((0, 0), (input_rows, input_rows)).into_owned();
    let s = l11.singular_values();
    let (max, min) = (s.max(), s.min());
    let condition = if min > 0.0 { max / min } else { f64::INFINITY };
    if condition.is_nan() || condition >= 1e12 {
        return Err(N4sidError::NotExciting {
            order: input_rows,
            condition,
        });
    }
    Ok(())
}

/// Model order from the singular values (sorted descending).
pub(crate) fn choose_order(
    s: &[f64],
    rule: OrderSelection,
    available: usize,
) -> Result<usize, N4sidError> {
    let first = s.first().copied().unwrap_or(0.0);
    if first.is_nan() || first <= 0.0 {
        return Err(N4sidError::NoResponse);
    }
    match rule {
        OrderSelection::Fixed(n) => {
            if n == 0 || n > available {
                return Err(N4sidError::Order {
                    order: n,
                    available,
                });
            }
            Ok(n)
        }
        OrderSelection::Auto { max_order, floor } => {
            let top = max_order.min(available).max(1);
            let mut best = (1, 0.0_f64);
            for n in 1..=top {
                if s[n - 1] < floor * first {
                    break;
                }
                let next = s.get(n).copied().unwrap_or(0.0).max(floor * first);
                let gap = s[n - 1] / next;
                if gap > best.1 {
                    best = (n, gap);
                }
            }
            Ok(best.0)
        }
    }
}

/// A and C from Γ_i by shift invariance, Γ_up A = Γ_down, in least squares. With
/// `guarantee_stable` the shifted matrix gets a zero block row appended (Maciejowski 1995).
pub(crate) fn a_and_c(
    gamma: &DMatrix<f64>,
    outputs: usize,
    guarantee_stable: bool,
) -> Result<(DMatrix<f64>, DMatrix<f64>), N4sidError> {
    let (rows, n) = gamma.shape();
    let c = gamma.rows(0, outputs).into_owned();
    let (up, down) = if guarantee_stable {
        let mut down = DMatrix::zeros(rows, n);
        down.rows_mut(0, rows - outputs)
            .copy_from(&gamma.rows(outputs, rows - outputs));
        (gamma.clone(), down)
    } else {
        (
            gamma.rows(0, rows - outputs).into_owned(),
            gamma.rows(outputs, rows - outputs).into_owned(),
        )
    };
    let svd = up.svd(true, true);
    let tol = 1e-12 * svd.singular_values.max().max(f64::MIN_POSITIVE);
    let a = svd.solve(&down, tol).map_err(N4sidError::Numerical)?;
    Ok((a, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::state_space::spectral_radius;

    /// Γ_i of (A, C) for `blocks` block rows.
    fn gamma_of(a: &DMatrix<f64>, c: &DMatrix<f64>, blocks: usize) -> DMatrix<f64> {
        let (l, n) = c.shape();
        let mut g = DMatrix::zeros(l * blocks, n);
        let mut cak = c.clone();
        for k in 0..blocks {
            g.rows_mut(k * l, l).copy_from(&cak);
            cak = &cak * a;
        }
        g
    }

    #[test]
    fn maciejowski_zero_row_makes_an_unstable_estimate_stable() {
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.3, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        let g = gamma_of(&a, &c, 6);
        let (plain, c_est) = a_and_c(&g, 1, false).unwrap();
        assert!(
            (spectral_radius(&plain).unwrap() - 1.2).abs() < 1e-9,
            "shift invariance is exact"
        );
        assert_eq!(c_est, c);
        let (stable, _) = a_and_c(&g, 1, true).unwrap();
        assert!(spectral_radius(&stable).unwrap() < 1.0);
    }

    #[test]
    fn auto_order_takes_the_largest_gap_above_the_floor() {
        let s = [10.0, 8.0, 5.0, 0.01, 0.008, 0.007];
        assert_eq!(
            choose_order(
                &s,
                OrderSelection::Auto {
                    max_order: 5,
                    floor: 1e-10
                },
                5
            )
            .unwrap(),
            3
        );
        assert_eq!(
            choose_order(
                &s,
                OrderSelection::Auto {
                    max_order: 2,
                    floor: 1e-10
                },
                5
            )
            .unwrap(),
            2
        );
        assert_eq!(choose_order(&s, OrderSelection::Fixed(4), 5).unwrap(), 4);
        // A numerically zero tail is the largest gap of all (noise-free data of order 5).
        let exact = [10.0, 8.0, 5.0, 0.01, 0.008, 1e-17];
        assert_eq!(
            choose_order(
                &exact,
                OrderSelection::Auto {
                    max_order: 5,
                    floor: 1e-10
                },
                5
            )
            .unwrap(),
            5
        );
        assert!(choose_order(&[0.0, 0.0], OrderSelection::Fixed(1), 2).is_err());
    }
}
