//! Small numeric helpers shared by the models.

use nalgebra::{SMatrix, SVector};
use num_dual::Dual64;

/// Signum with sgn(0) = 0, as the vector signum of the thesis ((4.34), (4.61), (4.71)).
/// `f64::signum` returns ±1 at ±0, which would inject a full Coulomb or β step at rest.
#[inline]
pub fn sgn(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Element-wise [`sgn`].
#[inline]
pub fn sgn_vec<const N: usize>(v: &SVector<f64, N>) -> SVector<f64, N> {
    v.map(sgn)
}

/// Seeds `q` with the direction `dir` as dual numbers: evaluating a function on the result
/// gives its value in `.re` and its directional derivative (d/dt along q̇, or ∂/∂q_k) in `.eps`.
#[inline]
pub fn seed<const N: usize>(q: &SVector<f64, N>, dir: &SVector<f64, N>) -> SVector<Dual64, N> {
    SVector::<Dual64, N>::from_fn(|i, _| Dual64::new(q[i], dir[i]))
}

/// Inverse of a symmetric positive-definite matrix by Cholesky (stack-only for static sizes).
#[inline]
pub fn spd_inverse<const N: usize>(m: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    nalgebra::Cholesky::new(*m).map(|c| c.inverse())
}

/// Symmetric part ½(A + Aᵀ).
#[inline]
pub fn sym<const N: usize>(m: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    (m + m.transpose()) * 0.5
}

/// Solves A x = b by Gaussian elimination with partial pivoting, on the stack, for any static
/// size (nalgebra's LU needs type-level dimension bounds a const-generic caller cannot state).
pub fn solve<const N: usize>(a: &SMatrix<f64, N, N>, b: &SVector<f64, N>) -> Option<SVector<f64, N>> {
    let mut a = *a;
    let mut x = *b;
    for col in 0..N {
        let (piv, max) =
            (col..N)
                .map(|r| (r, a[(r, col)].abs()))
                .fold((col, -1.0), |best, cur| if cur.1 > best.1 { cur } else { best });
        if max.is_nan() || max <= 1e-300 {
            return None;
        }
        if piv != col {
            a.swap_rows(piv, col);
            x.swap_rows(piv, col);
        }
        for r in col + 1..N {
            let f = a[(r, col)] / a[(col, col)];
            if f != 0.0 {
                for c in col..N {
                    a[(r, c)] -= f * a[(col, c)];
                }
                x[r] -= f * x[col];
            }
        }
    }
    for col in (0..N).rev() {
        let mut s = x[col];
        for c in col + 1..N {
            s -= a[(col, c)] * x[c];
        }
        x[col] = s / a[(col, col)];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sgn_is_zero_at_zero() {
        assert_eq!(sgn(0.0), 0.0);
        assert_eq!(sgn(-0.0), 0.0);
        assert_eq!(sgn(1e-300), 1.0);
        assert_eq!(sgn(-3.0), -1.0);
    }
}
