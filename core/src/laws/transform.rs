//! The transformation S of (4.7)–(4.8) and the combined model (4.9)–(4.13).
//!
//! S = [I 0; I −I] is an involution (S⁻¹ = S), so S⁻ᵀ = Sᵀ and every combined quantity is a
//! cheap block operation:
//!
//! * x = S [x_m; x_s] = [x_m; x_m − x_s]                                    (4.7)
//! * M̄ = S⁻ᵀ diag(M₁, M₂) S⁻¹ = Sᵀ diag(M₁, M₂) S                           (4.10)
//! * M̄⁻¹ = S diag(M₁⁻¹, M₂⁻¹) Sᵀ   (no 2n×2n inversion)
//! * N̄ = Sᵀ [N₁; N₂],  T̄ = Sᵀ [T₁; T₂],  F̄ = Sᵀ [F_H; F_E]                 (4.11)–(4.13)
//! * [T₁; T₂] = (Sᵀ)⁻¹ T̄ = Sᵀ T̄.

use nalgebra::{SMatrix, SVector};

/// S v for v = [a; b]: [a; a − b].
pub fn s_mul<const N: usize, const N2: usize>(a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N2> {
    stack(a, &(a - b))
}

/// Sᵀ v for v = [a; b]: [a + b; −b].
pub fn st_mul<const N: usize, const N2: usize>(a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N2> {
    stack(&(a + b), &(-b))
}

/// Sᵀ applied to a stacked 2n-vector.
pub fn st_mul_stacked<const N: usize, const N2: usize>(v: &SVector<f64, N2>) -> SVector<f64, N2> {
    let (a, b) = split::<N, N2>(v);
    st_mul(&a, &b)
}

pub fn stack<const N: usize, const N2: usize>(a: &SVector<f64, N>, b: &SVector<f64, N>) -> SVector<f64, N2> {
    let () = super::Dims::<N, N2>::OK;
    SVector::from_fn(|i, _| if i < N { a[i] } else { b[i - N] })
}

pub fn split<const N: usize, const N2: usize>(v: &SVector<f64, N2>) -> (SVector<f64, N>, SVector<f64, N>) {
    let () = super::Dims::<N, N2>::OK;
    (SVector::from_fn(|i, _| v[i]), SVector::from_fn(|i, _| v[i + N]))
}

/// The matrix S itself (for tests and documentation; the laws use the block forms).
pub fn s_matrix<const N: usize, const N2: usize>() -> SMatrix<f64, N2, N2> {
    let () = super::Dims::<N, N2>::OK;
    SMatrix::from_fn(|r, c| {
        if r < N {
            if r == c {
                1.0
            } else {
                0.0
            }
        } else if c == r - N {
            1.0
        } else if c == r {
            -1.0
        } else {
            0.0
        }
    })
}

/// Sᵀ diag(A, B) S = [A + B, −B; −B, B], the congruence used by M̄ (4.10) and Ṁ̄.
pub fn congruence<const N: usize, const N2: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N2, N2> {
    let () = super::Dims::<N, N2>::OK;
    let mut m = SMatrix::<f64, N2, N2>::zeros();
    for r in 0..N {
        for c in 0..N {
            m[(r, c)] = a[(r, c)] + b[(r, c)];
            m[(r, c + N)] = -b[(r, c)];
            m[(r + N, c)] = -b[(r, c)];
            m[(r + N, c + N)] = b[(r, c)];
        }
    }
    m
}

/// S diag(A, B) Sᵀ = [A, A; A, A + B]: with A = M₁⁻¹, B = M₂⁻¹ this is M̄⁻¹.
pub fn inverse_congruence<const N: usize, const N2: usize>(
    a: &SMatrix<f64, N, N>,
    b: &SMatrix<f64, N, N>,
) -> SMatrix<f64, N2, N2> {
    let () = super::Dims::<N, N2>::OK;
    let mut m = SMatrix::<f64, N2, N2>::zeros();
    for r in 0..N {
        for c in 0..N {
            m[(r, c)] = a[(r, c)];
            m[(r, c + N)] = a[(r, c)];
            m[(r + N, c)] = a[(r, c)];
            m[(r + N, c + N)] = a[(r, c)] + b[(r, c)];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};
    use proptest::prelude::*;
    use teleop_plants::{Arm, ArmState, TaskModel, Wam2};

    #[test]
    fn s_is_an_involution() {
        let s = s_matrix::<2, 4>();
        assert_eq!(s * s, Matrix4::identity());
        let st = s.transpose();
        assert_eq!(st * st, Matrix4::identity());
    }

    proptest! {
        #[test]
        fn block_forms_equal_the_matrix_products(v in proptest::array::uniform4(-5.0..5.0f64)) {
            let s = s_matrix::<2, 4>();
            let (a, b) = (Vector2::new(v[0], v[1]), Vector2::new(v[2], v[3]));
            let stacked = Vector4::new(v[0], v[1], v[2], v[3]);
            prop_assert!((s_mul::<2, 4>(&a, &b) - s * stacked).norm() < 1e-12);
            prop_assert!((st_mul::<2, 4>(&a, &b) - s.transpose() * stacked).norm() < 1e-12);
        }

        /// M̄ of (4.10) is symmetric positive definite wherever the arms are away from their
        /// singularity, and the block inverse is its inverse.
        #[test]
        fn combined_inertia_is_spd(q1 in -3.0..3.0f64, q4 in 0.2..2.9f64, p1 in -3.0..3.0f64, p4 in -2.9..-0.2f64) {
            let arm = Wam2::thesis();
            let m1 = TaskModel::of(&arm, &ArmState::at_rest(Vector2::new(q1, q4))).unwrap().m_x;
            let m2 = TaskModel::of(&arm, &ArmState::at_rest(Vector2::new(p1, p4))).unwrap().m_x;
            let mbar: Matrix4<f64> = congruence(&m1, &m2);
            let s = s_matrix::<2, 4>();
            let mut d = Matrix4::zeros();
            d.fixed_view_mut::<2, 2>(0, 0).copy_from(&m1);
            d.fixed_view_mut::<2, 2>(2, 2).copy_from(&m2);
            prop_assert!((mbar - s.transpose() * d * s).norm() < 1e-9 * mbar.norm());
            prop_assert!((mbar - mbar.transpose()).norm() == 0.0);
            prop_assert!(mbar.symmetric_eigenvalues().min() > 0.0);
            let inv: Matrix4<f64> = inverse_congruence(&m1.try_inverse().unwrap(), &m2.try_inverse().unwrap());
            prop_assert!((mbar * inv - Matrix4::identity()).norm() < 1e-9);
        }
    }

    #[test]
    fn task_inertia_is_jinv_t_m_jinv() {
        let arm = Wam2::thesis();
        let s = ArmState::at_rest(Wam2::start_pose());
        let tm = TaskModel::of(&arm, &s).unwrap();
        let j = tm.jacobian;
        let back: Matrix2<f64> = j.transpose() * tm.m_x * j;
        assert!((back - arm.mass_matrix(&s.q)).norm() < 1e-12);
    }
}
