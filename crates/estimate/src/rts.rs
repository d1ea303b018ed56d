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
/// `None` when P_p is singular. The IMU filter's 15 error states go through fixed-size
/// matrices, whose factor and solves compile to unrolled code (nalgebra's dynamic ones are
/// generic loops, and the heaviest part of the smoother).
fn smoother_gain<S>(node: &SmootherNode<S>, next: &SmootherNode<S>) -> Option<DMatrix<f64>> {
    use crate::eskf::CORE_DIM;
    type Core = nalgebra::SMatrix<f64, CORE_DIM, CORE_DIM>;
    let phi_pf = &next.phi * &node.p_filtered;
    let gain = if phi_pf.nrows() == CORE_DIM {
        Core::from_column_slice(next.p_predicted.as_slice())
            .cholesky()
            .map(|chol| {
                let ct = chol.solve(&Core::from_column_slice(phi_pf.as_slice()));
                DMatrix::from_column_slice(CORE_DIM, CORE_DIM, ct.transpose().as_slice())
            })
    } else {
        next.p_predicted
            .clone()
            .cholesky()
            .map(|chol| chol.solve(&phi_pf).transpose())
    };
    gain.or_else(|| Some(phi_pf.transpose() * next.p_predicted.clone().try_inverse()?))
}
