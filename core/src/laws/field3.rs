//! Spatial velocity fields: the user-assist mechanism of (4.20) and (4.76)–(4.77) carried to a
//! three-dimensional task space (ξ_p ∈ ℝ³), over a contour in space.
//!
//! The planar field is φ = −K f ∇f + c R∇f: an approach term down the gradient of an implicit
//! curve f = 0, and a circulation term along the curve, R∇f being ∇f turned a quarter round the
//! plane's normal. In space a curve is the meeting of two surfaces and a surface is one, so:
//!
//! * **A circle in any plane** ([`SpatialContour::Circle`]): centre c, unit normal n, radius r₀.
//!   With d = ξ_p − c, the height h = n·d and the in-plane part ρ = d − h n, the two surfaces
//!   are the cylinder f₂ = ‖ρ‖² − r₀² (the thesis' f, (4.77), measured in the plane) and the
//!   plane f₁ = 2r₀ h (scaled by 2r₀ so that f₁ has the units of f₂, m², and ‖∇f₁‖ = 2r₀ is
//!   ‖∇f₂‖ on the circle: k₀, ε, c₀, μ keep their meaning and the approach is as fast across
//!   the plane as within it). Then
//!   φ = −K(f₂) f₂ ∇f₂ − K(f₁) f₁ ∇f₁ + c₀ e^{−μ(|f₁|+|f₂|)} (n × ∇f₂)/‖∇f₂‖,
//!   K(f) = k₀/(|f| ‖∇f‖ + ε). In the plane (f₁ = 0) this is (4.76) in the plane's
//!   coordinates, n × ∇f₂ being R∇f₂: the thesis' circle is this circle with n = e_z.
//! * **A sphere** ([`SpatialContour::Sphere`]): f = ‖d‖² − r₀², approach −K f ∇f, and a
//!   circulation c₀ e^{−μ|f|} (a × ∇f)/‖∇f‖ round the unit axis a: on the sphere ξ_p turns
//!   rigidly about a at c₀/r₀ rad/s, at speed c₀ sin θ (θ from the axis; still at the poles).
//! * **A path tube** ([`SpatialContour::Path`]): the spline through a list of points
//!   ([`super::path`]). With r = ξ_p − c(s*) from the nearest point of the path, f = 2ρ‖r‖ (the
//!   circle's f near its contour, with the tube radius ρ for r₀), so the approach
//!   −K f ∇f = −k₀ 4ρ² r / (4ρ²‖r‖ + ε) is linear within the tube at 4ρ²k₀/ε and saturates at
//!   k₀ far from it, and the flow c₀ e^{−μ f} t̂ runs along the unit tangent t̂ at s*, from the
//!   first point to the last (round and round on a closed path; on an open one it fades over
//!   the last half segment, so that the target comes to rest on the last point).
//!
//! As in [`super::field`], everything is generic over the scalar so that d/dt φ is exact
//! (dual numbers), and |f| is `abs`.

use super::field::{padded, AssistField};
use super::path::{PathPoints, Spline};
use nalgebra::{SVector, Vector3};
use num_dual::Dual64;
use serde::{Deserialize, Serialize};
use teleop_plants::Real;

/// A contour in space for the assist field. The path's points are held inline (about 400
/// bytes), not boxed: the field is `Copy`, as the target and the law it drives are.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpatialContour {
    /// The circle of `radius` about `centre` in the plane whose normal is `normal`
    /// (normalised here); the flow runs counter-clockwise seen from the normal's tip.
    Circle { centre: [f64; 3], normal: [f64; 3], radius: f64 },
    /// The sphere of `radius` about `centre`; the flow turns about `axis` (normalised here).
    Sphere { centre: [f64; 3], radius: f64, axis: [f64; 3] },
    /// A tube of `radius` about the spline through `points` (2 to 16), closed into a loop when
    /// `closed`; the flow runs from the first point toward the last.
    Path {
        points: PathPoints,
        #[serde(default)]
        closed: bool,
        radius: f64,
    },
}

fn unit(v: [f64; 3]) -> Vector3<f64> {
    Vector3::from(v).normalize()
}

fn lift<D: Real>(v: &Vector3<f64>) -> Vector3<D> {
    Vector3::new(D::from(v[0]), D::from(v[1]), D::from(v[2]))
}

fn cross<D: Real>(a: &Vector3<D>, b: &Vector3<D>) -> Vector3<D> {
    Vector3::new(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
}

fn norm2<D: Real>(v: &Vector3<D>) -> D {
    v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
}

impl SpatialContour {
    /// Why the contour cannot be used, if it cannot (named for the scenario's `field.contour`).
    pub fn validate(&self) -> Result<(), String> {
        // Every number, the radius, and the direction (and its name) a circle or sphere has.
        type Direction = Option<([f64; 3], &'static str)>;
        let (numbers, radius, dir): (Vec<f64>, f64, Direction) = match *self {
            SpatialContour::Circle { centre, normal, radius } => {
                ([&centre[..], &normal[..]].concat(), radius, Some((normal, "normal")))
            }
            SpatialContour::Sphere { centre, radius, axis } => {
                ([&centre[..], &axis[..]].concat(), radius, Some((axis, "axis")))
            }
            SpatialContour::Path { points, radius, .. } => {
                let p = points.points();
                if let Some(i) = (1..p.len()).find(|&i| (Vector3::from(p[i]) - Vector3::from(p[i - 1])).norm() < 1e-6) {
                    return Err(format!("field.contour.points: points {} and {i} coincide (a path must move)", i - 1));
                }
                (p.iter().flatten().copied().collect(), radius, None)
            }
        };
        if numbers.iter().any(|v| !v.is_finite()) {
            return Err("field.contour: every number must be finite".into());
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(format!("field.contour.radius must be > 0 (got {radius})"));
        }
        if let Some((dir, name)) = dir.filter(|(d, _)| Vector3::from(*d).norm() < 1e-9) {
            return Err(format!("field.contour.{name} must not be zero (got {dir:?})"));
        }
        Ok(())
    }

    /// The centre (a path's: the mean of its points).
    pub fn centre(&self) -> Vector3<f64> {
        match *self {
            SpatialContour::Circle { centre, .. } | SpatialContour::Sphere { centre, .. } => Vector3::from(centre),
            SpatialContour::Path { points, .. } => {
                let p = points.points();
                p.iter().fold(Vector3::zeros(), |a, q| a + Vector3::from(*q)) / p.len() as f64
            }
        }
    }

    /// Distance from `p` to the contour (exact: to the circle, or to the sphere's surface).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            SpatialContour::Circle { centre, normal, radius } => {
                let n = unit(normal);
                let d = p - Vector3::from(centre);
                let h = n.dot(&d);
                let rho = (d - n * h).norm();
                ((rho - radius).powi(2) + h * h).sqrt()
            }
            SpatialContour::Sphere { centre, radius, .. } => ((p - Vector3::from(centre)).norm() - radius).abs(),
            SpatialContour::Path { points, closed, .. } => {
                let sp = Spline::new(&points, closed);
                (sp.eval(sp.nearest(p))[0] - p).norm()
            }
        }
    }

    /// Points along the contour for drawing: the circle, or the sphere's equator about its axis.
    pub fn polyline(&self, n: usize) -> Vec<[f64; 3]> {
        let n = n.max(3);
        let (c, axis, r) = match *self {
            SpatialContour::Circle { centre, normal, radius } => (Vector3::from(centre), unit(normal), radius),
            SpatialContour::Sphere { centre, radius, axis } => (Vector3::from(centre), unit(axis), radius),
            SpatialContour::Path { points, closed, .. } => {
                let sp = Spline::new(&points, closed);
                return sp.polyline(n.div_ceil(sp.segments()));
            }
        };
        let (u, v) = teleop_plants::spatial::operator::plane_basis(&axis);
        (0..=n)
            .map(|i| {
                let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                (c + (u * a.cos() + v * a.sin()) * r).into()
            })
            .collect()
    }
}

/// A spatial assist field with the thesis' constants (see [`super::VelocityField`] for their
/// meaning; on the contour the flow's speed is c₀).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpatialField {
    pub contour: SpatialContour,
    pub k0: f64,
    pub eps: f64,
    pub c0: f64,
    pub mu: f64,
    /// Flow the other way round.
    #[serde(default)]
    pub clockwise: bool,
}

impl SpatialField {
    /// The thesis' constants (k₀ = 0.2, ε = 0.005, c₀ = 0.2, μ = 20) over `contour`.
    pub fn with_thesis_constants(contour: SpatialContour) -> Self {
        Self { contour, k0: 0.2, eps: 0.005, c0: 0.2, mu: 20.0, clockwise: false }
    }

    pub fn validate(&self) -> Result<(), String> {
        self.contour.validate()?;
        for (name, v) in [("k0", self.k0), ("eps", self.eps), ("c0", self.c0), ("mu", self.mu)] {
            if !v.is_finite() || v < 0.0 {
                return Err(format!("field.{name} must be finite and ≥ 0 (got {v})"));
            }
        }
        if self.eps == 0.0 {
            return Err("field.eps must be > 0: it keeps the approach gain finite on the contour".into());
        }
        Ok(())
    }

    fn approach<D: Real>(&self, f: D, g: &Vector3<D>, gn: D) -> Vector3<D> {
        let k = (f.abs() * gn + self.eps).recip() * self.k0;
        g * (-(k * f))
    }

    /// φ(ξ_p).
    pub fn phi<D: Real>(&self, p: &Vector3<D>) -> Vector3<D> {
        let sign = if self.clockwise { -1.0 } else { 1.0 };
        let zero = Vector3::new(D::from(0.0), D::from(0.0), D::from(0.0));
        match self.contour {
            SpatialContour::Circle { centre, normal, radius } => {
                let n = unit(normal);
                let d = p - lift::<D>(&Vector3::from(centre));
                let h = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                let rho = d - lift::<D>(&n) * h;
                let f1 = h * (2.0 * radius);
                let g1 = lift::<D>(&(n * (2.0 * radius)));
                let plane = self.approach(f1, &g1, D::from(2.0 * radius));
                let f2 = norm2(&rho) - radius * radius;
                let g2 = rho * D::from(2.0);
                let gn2 = norm2(&g2);
                if gn2.re() < 1e-24 {
                    // On the circle's axis ∇f₂ = 0: only the approach to the plane is defined.
                    return plane + zero * f2;
                }
                let gn = gn2.sqrt();
                let c = ((f1.abs() + f2.abs()) * (-self.mu)).exp() * self.c0 / gn;
                plane + self.approach(f2, &g2, gn) + cross(&lift::<D>(&n), &g2) * (c * sign)
            }
            SpatialContour::Sphere { centre, radius, axis } => {
                let a = unit(axis);
                let d = p - lift::<D>(&Vector3::from(centre));
                let f = norm2(&d) - radius * radius;
                let g = d * D::from(2.0);
                let gn2 = norm2(&g);
                if gn2.re() < 1e-24 {
                    return zero * f;
                }
                let gn = gn2.sqrt();
                let c = (f.abs() * (-self.mu)).exp() * self.c0 / gn;
                self.approach(f, &g, gn) + cross(&lift::<D>(&a), &g) * (c * sign)
            }
            SpatialContour::Path { points, closed, radius } => {
                let sp = Spline::new(&points, closed);
                let s = sp.nearest_dual(p);
                let [c, tangent, _] = sp.eval(s);
                let r = p - c;
                let d2 = norm2(&r);
                // ‖r‖ has no derivative on the path itself; there f∇f = 4ρ² r vanishes anyway.
                let d = if d2.re() < 1e-24 { D::from(0.0) * d2 } else { d2.sqrt() };
                let f = d * (2.0 * radius);
                let approach = r * (-(f * (2.0 * radius) + self.eps).recip() * (self.k0 * 4.0 * radius * radius));
                let t_norm = norm2(&tangent).sqrt();
                // An open path's flow fades over its last half segment (smoothstep, C¹), so
                // that the target comes to rest on the last point, not past it.
                let taper = if closed { D::from(1.0) } else { end_taper(D::from(sp.segments() as f64) - s) };
                let flow = tangent * ((f * (-self.mu)).exp() * taper * self.c0 * sign / t_norm);
                approach + flow
            }
        }
    }

    /// d/dt φ(ξ_p(t)) = (∂φ/∂ξ_p) ξ̇_p, exact.
    pub fn phi_dot(&self, p: &Vector3<f64>, pd: &Vector3<f64>) -> Vector3<f64> {
        let d = Vector3::new(Dual64::new(p[0], pd[0]), Dual64::new(p[1], pd[1]), Dual64::new(p[2], pd[2]));
        self.phi(&d).map(|v| v.eps)
    }
}

/// 1 more than half a segment before an open path's end, 0 at it: 3u² − 2u³ of u = 2 × the
/// parameter left (C¹, so that d/dt φ has no jump).
fn end_taper<D: Real>(left: D) -> D {
    let u = left * 2.0;
    if u.re() >= 1.0 {
        D::from(1.0)
    } else if u.re() <= 0.0 {
        D::from(0.0)
    } else {
        u * u * (D::from(3.0) - u * 2.0)
    }
}

impl<const K: usize> AssistField<K> for SpatialField {
    const DIM: usize = 3;
    fn phi_of(&self, xi: &SVector<f64, K>) -> SVector<f64, K> {
        padded(&self.phi(&Vector3::new(xi[0], xi[1], xi[2])))
    }
    fn phi_dot_of(&self, xi: &SVector<f64, K>, xd: &SVector<f64, K>) -> SVector<f64, K> {
        padded(&self.phi_dot(&Vector3::new(xi[0], xi[1], xi[2]), &Vector3::new(xd[0], xd[1], xd[2])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::VelocityField;
    use nalgebra::Vector2;

    fn circle(normal: [f64; 3]) -> SpatialField {
        SpatialField::with_thesis_constants(SpatialContour::Circle { centre: [0.5, -0.2, 0.3], normal, radius: 0.2 })
    }

    fn sphere() -> SpatialField {
        SpatialField::with_thesis_constants(SpatialContour::Sphere {
            centre: [0.4, 0.0, 0.3],
            radius: 0.15,
            axis: [0.0, 0.0, 1.0],
        })
    }

    /// Follows the field from `p` for `secs` (RK4 at 1 ms), as the target does with γ = 1.
    fn flow(f: &SpatialField, mut p: Vector3<f64>, secs: f64) -> Vector3<f64> {
        let h = 1e-3;
        for _ in 0..(secs / h) as usize {
            let k1 = f.phi(&p);
            let k2 = f.phi(&(p + k1 * (h / 2.0)));
            let k3 = f.phi(&(p + k2 * (h / 2.0)));
            let k4 = f.phi(&(p + k3 * h));
            p += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        p
    }

    #[test]
    fn in_the_xy_plane_the_circle_is_the_thesis_field() {
        let planar = VelocityField::thesis();
        let spatial = SpatialField::with_thesis_constants(SpatialContour::Circle {
            centre: [0.5, -0.2, 0.0],
            normal: [0.0, 0.0, 1.0],
            radius: 0.2,
        });
        for &(x, y) in &[(0.578, -0.1325), (0.3, -0.4), (0.71, -0.2), (0.9, 0.3)] {
            let want = planar.phi(&Vector2::new(x, y));
            let got = spatial.phi(&Vector3::new(x, y, 0.0));
            assert!((got - Vector3::new(want[0], want[1], 0.0)).norm() < 1e-14, "{got} vs {want}");
        }
    }

    #[test]
    fn a_tilted_circle_draws_points_onto_it_and_flows_along_it_at_c0() {
        let f = circle([0.3, -0.5, 1.0]);
        let SpatialContour::Circle { centre, normal, .. } = f.contour else { unreachable!() };
        let n = unit(normal);
        for start in [Vector3::new(0.55, -0.1, 0.45), Vector3::new(0.2, -0.5, 0.1), Vector3::new(0.5, -0.2, 0.31)] {
            let p = flow(&f, start, 12.0);
            assert!(f.contour.distance(&p) < 2e-4, "from {start}: {} m off", f.contour.distance(&p));
            // On it the flow is tangent, at c₀, counter-clockwise about n.
            let v = f.phi(&p);
            let r = p - Vector3::from(centre);
            assert!((v.norm() - 0.2).abs() < 2e-3, "speed {}", v.norm());
            assert!(v.dot(&n).abs() < 1e-3 && v.dot(&r).abs() < 1e-3 * r.norm());
            assert!(r.cross(&v).dot(&n) > 0.0, "turns the wrong way");
        }
    }

    #[test]
    fn the_sphere_field_settles_on_the_sphere_and_turns_about_its_axis() {
        let f = sphere();
        for start in [Vector3::new(0.7, 0.1, 0.45), Vector3::new(0.42, 0.05, 0.31), Vector3::new(0.3, -0.2, 0.1)] {
            let p = flow(&f, start, 10.0);
            assert!(f.contour.distance(&p) < 1e-4, "from {start}: {} m off", f.contour.distance(&p));
            let v = f.phi(&p);
            let d = p - f.contour.centre();
            let axis = Vector3::z();
            let sin_theta = d.cross(&axis).norm() / d.norm();
            assert!((v.norm() - 0.2 * sin_theta).abs() < 1e-3, "speed {} at sin θ {sin_theta}", v.norm());
            assert!(v.dot(&axis).abs() < 1e-4, "flow along the axis {}", v.dot(&axis));
        }
    }

    #[test]
    fn exact_derivatives_match_central_differences() {
        for f in
            [circle([0.3, -0.5, 1.0]), sphere(), SpatialField { clockwise: true, ..sphere() }, path(true), path(false)]
        {
            let p = Vector3::new(0.61, -0.05, 0.37);
            let pd = Vector3::new(0.1, -0.3, 0.2);
            let h = 1e-6;
            let fd = (f.phi(&(p + pd * h)) - f.phi(&(p - pd * h))) / (2.0 * h);
            let exact = f.phi_dot(&p, &pd);
            assert!((fd - exact).norm() < 1e-5 * (1.0 + fd.norm()), "{:?}: {fd} vs {exact}", f.contour);
        }
    }

    #[test]
    fn the_field_is_finite_on_the_circles_axis_and_at_the_spheres_centre() {
        let f = circle([0.0, 0.0, 1.0]);
        let on_axis = Vector3::<f64>::new(0.5, -0.2, 0.4);
        assert!(f.phi(&on_axis).iter().all(|v| v.is_finite()));
        assert!(f.phi(&on_axis)[2] < 0.0, "still approaches the plane");
        assert!(f.phi_dot(&on_axis, &Vector3::new(0.1, 0.2, 0.3)).iter().all(|v| v.is_finite()));
        let s = sphere();
        assert_eq!(s.phi(&s.contour.centre()), Vector3::zeros());
        assert!(s.phi_dot(&s.contour.centre(), &Vector3::new(0.1, 0.2, 0.3)).iter().all(|v| v.is_finite()));
    }

    fn path(closed: bool) -> SpatialField {
        let points = vec![[0.55, -0.05, 0.2], [0.62, 0.04, 0.24], [0.7, 0.0, 0.2], [0.66, -0.06, 0.17]];
        SpatialField::with_thesis_constants(SpatialContour::Path {
            points: points.try_into().unwrap(),
            closed,
            radius: 0.05,
        })
    }

    /// A closed path tube: from starts off it the flow ends within 1 mm of the spline (the
    /// approach, 0.4/s near the path, balances the tangent flow's drift off a curved path at
    /// a standing 0.26 mm here) and runs along it at c₀, the way its points are listed.
    #[test]
    fn a_path_tube_draws_points_onto_its_spline_and_along_it() {
        let f = path(true);
        let SpatialContour::Path { points, closed, .. } = f.contour else { unreachable!() };
        let sp = Spline::new(&points, closed);
        for start in [Vector3::new(0.6, 0.1, 0.3), Vector3::new(0.64, -0.02, 0.2)] {
            let p = flow(&f, start, 15.0);
            assert!(f.contour.distance(&p) < 1e-3, "from {start}: {} m off", f.contour.distance(&p));
            let v = f.phi(&p);
            assert!((v.norm() - 0.2).abs() < 5e-3, "speed {}", v.norm());
            let s0 = sp.nearest(&p);
            let ahead = sp.nearest(&(p + v * 0.01));
            let m = sp.segments() as f64;
            assert!((ahead - s0).rem_euclid(m) < 0.5 * m, "flows backwards: s {s0} → {ahead}");
        }
    }

    /// An open path: the flow fades at its end and the target comes to rest on the last point.
    #[test]
    fn an_open_path_brings_the_target_to_rest_on_its_last_point() {
        let f = path(false);
        let p = flow(&f, Vector3::new(0.56, -0.04, 0.21), 30.0);
        let end = Vector3::new(0.66, -0.06, 0.17);
        assert!((p - end).norm() < 1e-3, "rests {} m from the last point", (p - end).norm());
        assert!(f.phi(&p).norm() < 1e-3, "still moving at {}", f.phi(&p).norm());
    }

    #[test]
    fn bad_contours_are_named() {
        let bad = SpatialField::with_thesis_constants(SpatialContour::Circle {
            centre: [0.0; 3],
            normal: [0.0; 3],
            radius: 0.2,
        });
        assert_eq!(bad.validate().unwrap_err(), "field.contour.normal must not be zero (got [0.0, 0.0, 0.0])");
        let bad = SpatialField {
            contour: SpatialContour::Sphere { centre: [0.0; 3], radius: -1.0, axis: [0.0, 0.0, 1.0] },
            ..sphere()
        };
        assert!(bad.validate().unwrap_err().starts_with("field.contour.radius"));
        assert!(SpatialField { eps: 0.0, ..sphere() }.validate().unwrap_err().starts_with("field.eps"));
        let stuck =
            SpatialContour::Path { points: vec![[0.0; 3], [0.0; 3]].try_into().unwrap(), closed: false, radius: 0.05 };
        assert_eq!(stuck.validate().unwrap_err(), "field.contour.points: points 0 and 1 coincide (a path must move)");
    }
}
