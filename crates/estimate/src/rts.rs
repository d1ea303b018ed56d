//! The Rauch-Tung-Striebel smoother over a stored forward pass, for vector and manifold
//! (error-state) filters alike.
//!
//! The forward pass stores one [`SmootherNode`] per filter epoch: the filtered state and
//! covariance, and the prediction that led to it from the previous node (state, covariance
//! and transition matrix). Between two nodes there is prediction only, so memory is linear in
//! the number of epochs. Backwards, with C_i = P_f(i) Phi_{i+1}^T P_p(i+1)^-1:
//! delta_i = C_i (x_s(i+1) [-] x_p(i+1)), x_s(i) = x_f(i) [+] delta_i,
//! P_s(i) = P_f(i) + C_i (P_s(i+1) - P_p(i+1)) C_i^T.

use nalgebra::{DMatrix, DVector};

use crate::eskf::CORE_DIM;

/// A state with a box-plus / box-minus pair (plain + and - for vector states).
pub trait ErrorState: Clone {
    /// x [+] d.
    fn boxplus(&self, d: &DVector<f64>) -> Self;
    /// x [-] y, the error that takes y to x.
    fn boxminus(&self, y: &Self) -> DVector<f64>;
}

impl ErrorState for DVector<f64> {
    fn boxplus(&self, d: &DVector<f64>) -> Self {
        self + d
    }
    fn boxminus(&self, y: &Self) -> DVector<f64> {
        self - y
    }
}

/// One stored epoch of a forward pass.
#[derive(Debug, Clone, PartialEq)]
pub struct SmootherNode<S> {
    /// Time of the epoch, s.
    pub t_s: f64,
    /// Filtered state.
    pub filtered: S,
    /// Filtered covariance.
    pub p_filtered: DMatrix<f64>,
    /// State predicted from the previous node (the first node's is its own filtered state).
    pub predicted: S,
    /// Predicted covariance.
    pub p_predicted: DMatrix<f64>,
    /// Transition matrix of the error from the previous node to this one.
    pub phi: DMatrix<f64>,
}

/// Smoothed states and covariances, one per node.
pub fn rts_smooth<S: ErrorState>(nodes: &[SmootherNode<S>]) -> Vec<(S, DMatrix<f64>)> {
    let n = nodes.len();
    let mut out: Vec<(S, DMatrix<f64>)> = Vec::with_capacity(n);
    if n == 0 {
        return out;
    }
    out.push((
        nodes[n - 1].filtered.clone(),
        nodes[n - 1].p_filtered.clone(),
    ));
    for i in (0..n - 1).rev() {
        let (node, next) = (&nodes[i], &nodes[i + 1]);
        let (next_s, next_p) = out.last().expect("one smoothed node");
        let Some(c) = smoother_gain(node, next) else {
            out.push((node.filtered.clone(), node.p_filtered.clone()));
            continue;
        };
        let delta = &c * next_s.boxminus(&next.predicted);
        let x = node.filtered.boxplus(&delta);
        let mut p = &node.p_filtered + &c * (next_p - &next.p_predicted) * c.transpose();
        p = (&p + p.transpose()) * 0.5;
        out.push((x, p));
    }
    out.reverse();
    out
}

/// C = P_f Phi^T P_p^-1 from `node` to `next`: C^T = P_p^-1 (Phi P_f) through the Cholesky
/// factor of the (symmetric) predicted covariance, by its inverse where that factor fails;
/// `None` when P_p is singular. The IMU filter's 15 error states take [`core_gain`].
fn smoother_gain<S>(node: &SmootherNode<S>, next: &SmootherNode<S>) -> Option<DMatrix<f64>> {
    let phi_pf = &next.phi * &node.p_filtered;
    let gain = if phi_pf.nrows() == CORE_DIM {
        core_gain(&next.p_predicted, &phi_pf)
    } else {
        next.p_predicted
            .clone()
            .cholesky()
            .map(|chol| chol.solve(&phi_pf).transpose())
    };
    gain.or_else(|| Some(phi_pf.transpose() * next.p_predicted.clone().try_inverse()?))
}

/// C = B^T P_p^-1 for the 15 x 15 B = Phi P_f, through the Cholesky factor L of P_p:
/// L Y = B, then L^T X = Y, X = C^T. Solved row by row over all 15 right-hand sides at once
/// in fixed-size arrays, so that each step is one vectorized row operation (nalgebra's
/// triangular solves go column by column through generic loops, and were the smoother's
/// heaviest part). `None` when P_p is not positive definite.
fn core_gain(p_predicted: &DMatrix<f64>, phi_pf: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    type Core = nalgebra::SMatrix<f64, CORE_DIM, CORE_DIM>;
    let chol = Core::from_column_slice(p_predicted.as_slice()).cholesky()?;
    let l = chol.l_dirty();
    // rows[j] is row j of Y, then of X
    let mut rows = [[0.0; CORE_DIM]; CORE_DIM];
    for j in 0..CORE_DIM {
        let mut row: [f64; CORE_DIM] = std::array::from_fn(|c| phi_pf[(j, c)]);
        for (k, done) in rows.iter().enumerate().take(j) {
            subtract_scaled(&mut row, l[(j, k)], done);
        }
        rows[j] = row.map(|v| v / l[(j, j)]);
    }
    for j in (0..CORE_DIM).rev() {
        let mut row = rows[j];
        for (k, done) in rows.iter().enumerate().skip(j + 1) {
            subtract_scaled(&mut row, l[(k, j)], done);
        }
        rows[j] = row.map(|v| v / l[(j, j)]);
    }
    // row j of C^T is column j of C: the rows laid end to end are C in column-major order
    Some(DMatrix::from_column_slice(
        CORE_DIM,
        CORE_DIM,
        rows.as_flattened(),
    ))
}

/// row -= s * other.
fn subtract_scaled(row: &mut [f64; CORE_DIM], s: f64, other: &[f64; CORE_DIM]) {
    for (r, o) in row.iter_mut().zip(other) {
        *r -= s * o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_gain_is_b_transposed_times_the_inverse() {
        // a well-conditioned symmetric positive definite P_p and an arbitrary B
        let a = DMatrix::from_fn(CORE_DIM, CORE_DIM, |i, j| {
            ((i * 7 + j * 3) % 11) as f64 - 5.0
        });
        let p_p = &a * a.transpose() + DMatrix::identity(CORE_DIM, CORE_DIM) * 2.0;
        let b = DMatrix::from_fn(CORE_DIM, CORE_DIM, |i, j| (i as f64 - 2.0 * j as f64).sin());
        let gain = core_gain(&p_p, &b).expect("positive definite");
        let expected = b.transpose() * p_p.clone().try_inverse().expect("invertible");
        assert!((&gain - &expected).amax() < 1e-9 * expected.amax());
        // C P_p = B^T
        assert!((gain * &p_p - b.transpose()).amax() < 1e-9 * b.amax());
    }

    #[test]
    fn core_gain_refuses_a_matrix_that_is_not_positive_definite() {
        let mut p_p = DMatrix::identity(CORE_DIM, CORE_DIM);
        p_p[(4, 4)] = -1.0;
        assert!(core_gain(&p_p, &DMatrix::identity(CORE_DIM, CORE_DIM)).is_none());
    }
}
