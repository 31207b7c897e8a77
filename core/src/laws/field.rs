//! Velocity fields for the user-assist mechanism, (4.76)–(4.77), over a pluggable contour.
//!
//! A contour is an implicit planar curve f(ξ_p) = 0 with its gradient ∇f. The field of
//! (4.76)–(4.77), written for any such contour, is
//!
//! φ(ξ_p) = −K(ξ_p) f(ξ_p) ∇f(ξ_p) + c(ξ_p) R ∇f(ξ_p),   R = [0 −1; 1 0]
//! K = k₀ / (|f| ‖∇f‖ + ε),   c = c₀ exp(−μ|f|) / ‖∇f‖.
//!
//! For the circle f = (ξ_x − r_x)² + (ξ_y − r_y)² − r₀², ∇f = 2(ξ_p − r), this is (4.76)
//! term for term. The first term pulls ξ_p onto the contour at a speed that saturates at k₀
//! far away; the second circulates along it at speed c₀ on the contour, fading as
//! exp(−μ|f|) away from it. ε (units of |f|‖∇f‖) keeps K finite on the contour.
//!
//! Contours and the field are written generically over the scalar type, so that ∂φ/∂ξ and
//! d/dt φ are evaluated exactly with dual numbers (SPEC trap 4). |f| is evaluated as `abs`,
//! whose derivative sgn(f) is defined everywhere (√(f²) would give 0/0 on the contour).

use nalgebra::{Matrix2, SVector, Vector2};
use num_dual::Dual64;
use serde::{Deserialize, Serialize};
use teleop_plants::Real;

/// An implicit planar curve. `Ellipse` and `Line` are scaled so that their f has the units
/// of the circle's (m² and m), so that the thesis' k₀, ε, c₀, μ keep their meaning.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Contour {
    /// f = ‖ξ − centre‖² − radius²  (the thesis' contour, (4.77)).
    Circle { centre: [f64; 2], radius: f64 },
    /// f = a b ((dx/a)² + (dy/b)² − 1) in the frame of the ellipse's axes (rotated by `angle`
    /// rad); for a = b = r it is the circle.
    Ellipse {
        centre: [f64; 2],
        semi_axes: [f64; 2],
        #[serde(default)]
        angle: f64,
    },
    /// f = n · (ξ − point) with n the unit normal of `direction`: a straight guide.
    Line { point: [f64; 2], direction: [f64; 2] },
}

impl Contour {
    pub fn value<D: Real>(&self, p: &Vector2<D>) -> D {
        match *self {
            Contour::Circle { centre, radius } => {
                let dx = p[0] - centre[0];
                let dy = p[1] - centre[1];
                dx * dx + dy * dy - radius * radius
            }
            Contour::Ellipse { centre, semi_axes: [a, b], angle } => {
                let (u, v) = ellipse_frame(p, centre, angle);
                (u * u / (a * a) + v * v / (b * b) - 1.0) * (a * b)
            }
            Contour::Line { point, direction } => {
                let n = line_normal(direction);
                (p[0] - point[0]) * n[0] + (p[1] - point[1]) * n[1]
            }
        }
    }

    pub fn gradient<D: Real>(&self, p: &Vector2<D>) -> Vector2<D> {
        match *self {
            Contour::Circle { centre, .. } => Vector2::new((p[0] - centre[0]) * 2.0, (p[1] - centre[1]) * 2.0),
            Contour::Ellipse { centre, semi_axes: [a, b], angle } => {
                let (u, v) = ellipse_frame(p, centre, angle);
                let gu = u * (2.0 * b / a);
                let gv = v * (2.0 * a / b);
                let (c, s) = (angle.cos(), angle.sin());
                // Back from the axes' frame: ∇ = Rᵀ-transposed rotation of (gu, gv).
                Vector2::new(gu * c - gv * s, gu * s + gv * c)
            }
            Contour::Line { direction, .. } => {
                let n = line_normal(direction);
                Vector2::new(D::from(n[0]), D::from(n[1]))
            }
        }
    }

    /// First-order distance from `p` to the curve, |f| / ‖∇f‖ (exact for a line, and for a
    /// circle near it); infinite where ∇f = 0.
    pub fn distance_estimate(&self, p: &Vector2<f64>) -> f64 {
        let g = self.gradient(p).norm();
        if g < 1e-12 {
            return f64::INFINITY;
        }
        self.value(p).abs() / g
    }

    /// Points along the contour for drawing (a segment of ±1 m for a line).
    pub fn polyline(&self, n: usize) -> Vec<[f64; 2]> {
        let n = n.max(2);
        match *self {
            Contour::Circle { centre, radius } => (0..=n)
                .map(|i| {
                    let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                    [centre[0] + radius * a.cos(), centre[1] + radius * a.sin()]
                })
                .collect(),
            Contour::Ellipse { centre, semi_axes: [a, b], angle } => (0..=n)
                .map(|i| {
                    let t = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                    let (u, v) = (a * t.cos(), b * t.sin());
                    let (c, s) = (angle.cos(), angle.sin());
                    [centre[0] + u * c - v * s, centre[1] + u * s + v * c]
                })
                .collect(),
            Contour::Line { point, direction } => {
                let d = Vector2::from(direction).normalize();
                vec![[point[0] - d[0], point[1] - d[1]], [point[0] + d[0], point[1] + d[1]]]
            }
        }
    }

    /// Centre of a closed contour (None for a line).
    pub fn centre(&self) -> Option<[f64; 2]> {
        match *self {
            Contour::Circle { centre, .. } | Contour::Ellipse { centre, .. } => Some(centre),
            Contour::Line { .. } => None,
        }
    }
}

fn ellipse_frame<D: Real>(p: &Vector2<D>, centre: [f64; 2], angle: f64) -> (D, D) {
    let dx = p[0] - centre[0];
    let dy = p[1] - centre[1];
    let (c, s) = (angle.cos(), angle.sin());
    (dx * c + dy * s, dy * c - dx * s)
}

fn line_normal(direction: [f64; 2]) -> [f64; 2] {
    let n = (direction[0] * direction[0] + direction[1] * direction[1]).sqrt();
    // Chosen so that R∇f = direction: the field runs along the line's direction.
    [direction[1] / n, -direction[0] / n]
}

/// A velocity field as the target systems (4.20) and (4.48) use it: φ of the position part of
/// a K-dimensional ξ (its first [`DIM`](Self::DIM) components), padded with zeros to K, and
/// its exact time derivative along ξ̇.
pub trait AssistField<const K: usize>: Copy + std::fmt::Debug + PartialEq {
    /// The components of ξ it acts on: 2 for a planar field, 3 for a spatial one.
    const DIM: usize;
    /// [φ(ξ_p); 0].
    fn phi_of(&self, xi: &SVector<f64, K>) -> SVector<f64, K>;
    /// [d/dt φ(ξ_p); 0] along ξ̇ (exact).
    fn phi_dot_of(&self, xi: &SVector<f64, K>, xi_dot: &SVector<f64, K>) -> SVector<f64, K>;
}

/// Pads a field's value to the target's dimension.
pub(crate) fn padded<const P: usize, const K: usize>(v: &SVector<f64, P>) -> SVector<f64, K> {
    let mut o = SVector::<f64, K>::zeros();
    o.fixed_rows_mut::<P>(0).copy_from(v);
    o
}

impl<const K: usize> AssistField<K> for VelocityField {
    const DIM: usize = 2;
    fn phi_of(&self, xi: &SVector<f64, K>) -> SVector<f64, K> {
        padded(&self.phi(&Vector2::new(xi[0], xi[1])))
    }
    fn phi_dot_of(&self, xi: &SVector<f64, K>, xd: &SVector<f64, K>) -> SVector<f64, K> {
        padded(&self.phi_dot(&Vector2::new(xi[0], xi[1]), &Vector2::new(xd[0], xd[1])))
    }
}

/// The velocity field (4.76)–(4.77) with its constants.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityField {
    pub contour: Contour,
    /// k₀ (m/s): approach speed far from the contour.
    pub k0: f64,
    /// ε (m³ for the circle): keeps K finite on the contour.
    pub eps: f64,
    /// c₀ (m/s): circulation speed on the contour.
    pub c0: f64,
    /// μ (1/m² for the circle's f): how fast circulation fades away from the contour.
    pub mu: f64,
    /// Circulate clockwise instead of counter-clockwise (the thesis' R = [0 −1; 1 0]).
    #[serde(default)]
    pub clockwise: bool,
}

impl VelocityField {
    /// The thesis' field: circle centre (0.5, −0.2) m, r₀ = 0.2 m, k₀ = 0.2, ε = 0.005,
    /// c₀ = 0.2, μ = 20.
    pub fn thesis() -> Self {
        Self {
            contour: Contour::Circle { centre: [0.5, -0.2], radius: 0.2 },
            k0: 0.2,
            eps: 0.005,
            c0: 0.2,
            mu: 20.0,
            clockwise: false,
        }
    }

    /// φ(ξ_p), (4.76).
    pub fn phi<D: Real>(&self, p: &Vector2<D>) -> Vector2<D> {
        let f = self.contour.value(p);
        let g = self.contour.gradient(p);
        let gn2 = g[0] * g[0] + g[1] * g[1];
        let fa = f.abs();
        if gn2.re() < 1e-24 {
            // At the centre of a closed contour ∇f = 0: the approach term vanishes there and the
            // circulation direction is undefined (√ of a dual zero would give a NaN derivative).
            return Vector2::new(D::from(0.0) * fa, D::from(0.0) * fa);
        }
        let gn = gn2.sqrt();
        let k = (fa * gn + self.eps).recip() * self.k0;
        let approach = g * (-(k * f));
        let c = (fa * (-self.mu)).exp() * self.c0 / gn;
        let sign = if self.clockwise { -1.0 } else { 1.0 };
        let rot = Vector2::new(-g[1], g[0]) * (c * sign);
        approach + rot
    }

    /// ∂φ/∂ξ_p, exact (two dual-number evaluations).
    pub fn jacobian(&self, p: &Vector2<f64>) -> Matrix2<f64> {
        let mut j = Matrix2::zeros();
        for k in 0..2 {
            let mut d = Vector2::<Dual64>::new(Dual64::from_re(p[0]), Dual64::from_re(p[1]));
            d[k].eps = 1.0;
            let v = self.phi(&d);
            j[(0, k)] = v[0].eps;
            j[(1, k)] = v[1].eps;
        }
        j
    }

    /// d/dt φ(ξ_p(t)) = (∂φ/∂ξ_p) ξ̇_p, exact.
    pub fn phi_dot(&self, p: &Vector2<f64>, pd: &Vector2<f64>) -> Vector2<f64> {
        let d = Vector2::new(Dual64::new(p[0], pd[0]), Dual64::new(p[1], pd[1]));
        self.phi(&d).map(|v| v.eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_field_is_the_thesis_4_76_term_by_term() {
        let f = VelocityField::thesis();
        let (rx, ry, r0) = (0.5, -0.2, 0.2);
        for &(x, y) in &[(0.578, -0.1325), (0.3, -0.4), (0.71, -0.2), (0.9, 0.3)] {
            let fv: f64 = (x - rx) * (x - rx) + (y - ry) * (y - ry) - r0 * r0;
            let grad_norm = 2.0 * ((x - rx) * (x - rx) + (y - ry) * (y - ry)).sqrt();
            let k = 0.2 / ((fv * fv).sqrt() * grad_norm + 0.005);
            let c = 0.2 * (-20.0 * (fv * fv).sqrt()).exp() / grad_norm;
            let want = Vector2::new(
                -2.0 * k * fv * (x - rx) + 2.0 * c * (-(y - ry)),
                -2.0 * k * fv * (y - ry) + 2.0 * c * (x - rx),
            );
            let got = f.phi(&Vector2::new(x, y));
            assert!((got - want).norm() < 1e-14, "{got} vs {want}");
        }
    }

    #[test]
    fn on_the_circle_the_field_is_tangent_at_speed_c0() {
        let f = VelocityField::thesis();
        for i in 0..12 {
            let a = i as f64 * 0.5;
            let p = Vector2::new(0.5 + 0.2 * a.cos(), -0.2 + 0.2 * a.sin());
            let v = f.phi(&p);
            assert!((v.norm() - 0.2).abs() < 1e-9);
            assert!(v.dot(&(p - Vector2::new(0.5, -0.2))).abs() < 1e-9);
        }
    }

    #[test]
    fn exact_derivatives_match_central_differences() {
        for field in [
            VelocityField::thesis(),
            VelocityField {
                contour: Contour::Ellipse { centre: [0.5, -0.2], semi_axes: [0.25, 0.15], angle: 0.4 },
                ..VelocityField::thesis()
            },
            VelocityField {
                contour: Contour::Line { point: [0.5, -0.2], direction: [1.0, 1.0] },
                ..VelocityField::thesis()
            },
        ] {
            let p = Vector2::new(0.61, -0.05);
            let j = field.jacobian(&p);
            let h = 1e-6;
            for k in 0..2 {
                let mut dp = Vector2::zeros();
                dp[k] = h;
                let fd = (field.phi(&(p + dp)) - field.phi(&(p - dp))) / (2.0 * h);
                assert!(
                    (fd - j.column(k)).norm() < 1e-5 * (1.0 + fd.norm()),
                    "{:?}: {fd} vs {}",
                    field.contour,
                    j.column(k)
                );
            }
        }
    }

    #[test]
    fn field_and_its_derivatives_are_finite_at_the_centre() {
        let f = VelocityField::thesis();
        let c = Vector2::new(0.5, -0.2);
        assert_eq!(f.phi(&c), Vector2::zeros());
        assert!(f.jacobian(&c).iter().all(|v| v.is_finite()));
        assert!(f.phi_dot(&c, &Vector2::new(0.1, 0.2)).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn ellipse_with_equal_axes_is_the_circle() {
        let c = Contour::Circle { centre: [0.5, -0.2], radius: 0.2 };
        let e = Contour::Ellipse { centre: [0.5, -0.2], semi_axes: [0.2, 0.2], angle: 0.7 };
        let p = Vector2::<f64>::new(0.63, -0.31);
        assert!((c.value(&p) - e.value(&p)).abs() < 1e-14);
        assert!((c.gradient(&p) - e.gradient(&p)).norm() < 1e-14);
    }

    #[test]
    fn line_field_converges_onto_and_along_the_line() {
        let field = VelocityField {
            contour: Contour::Line { point: [0.0, 0.0], direction: [1.0, 0.0] },
            ..VelocityField::thesis()
        };
        let mut p = Vector2::<f64>::new(0.0, 0.3);
        for _ in 0..20_000 {
            p += field.phi(&p) * 1e-3;
        }
        assert!(p[1].abs() < 1e-3 && p[0] > 1.0, "{p}");
    }
}
