//! A path through space for the spatial assist field: a uniform Catmull–Rom spline through up to
//! [`MAX_PATH_POINTS`] points, open or closed, and the nearest point of it to a position.
//!
//! The spline passes through every point, with the tangent at point i along p_{i+1} − p_{i−1}
//! (an open path's ends repeat their end points), so it is C¹. The nearest point is found in
//! f64 (samples, then Newton on the distance's stationarity g(s) = (c(s) − p)·c′(s) = 0); for
//! dual numbers one more Newton step is taken in dual arithmetic from the converged parameter,
//! which carries the exact derivative ∂s/∂p = c′ᵀ / (c′·c′ + (c − p)·c″) (the implicit function
//! theorem), so that d/dt φ stays exact (SPEC trap 4).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use teleop_plants::Real;

/// The most points a path may have (the field is `Copy`, as the target it drives is).
pub const MAX_PATH_POINTS: usize = 16;

/// Samples per segment of the nearest-point search before Newton refines it.
const SAMPLES: usize = 24;

/// A path's points, at most [`MAX_PATH_POINTS`] (in TOML: a list of `[x, y, z]`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<[f64; 3]>", into = "Vec<[f64; 3]>")]
pub struct PathPoints {
    n: usize,
    p: [[f64; 3]; MAX_PATH_POINTS],
}

impl TryFrom<Vec<[f64; 3]>> for PathPoints {
    type Error = String;
    fn try_from(v: Vec<[f64; 3]>) -> Result<Self, String> {
        if !(2..=MAX_PATH_POINTS).contains(&v.len()) {
            return Err(format!("a path takes 2 to {MAX_PATH_POINTS} points, got {}", v.len()));
        }
        let mut p = [[0.0; 3]; MAX_PATH_POINTS];
        p[..v.len()].copy_from_slice(&v);
        Ok(Self { n: v.len(), p })
    }
}

impl From<PathPoints> for Vec<[f64; 3]> {
    fn from(p: PathPoints) -> Self {
        p.points().to_vec()
    }
}

impl PathPoints {
    pub fn points(&self) -> &[[f64; 3]] {
        &self.p[..self.n]
    }
}

/// The spline through a path's points.
#[derive(Clone, Copy, Debug)]
pub struct Spline<'a> {
    points: &'a [[f64; 3]],
    closed: bool,
}

impl<'a> Spline<'a> {
    pub fn new(points: &'a PathPoints, closed: bool) -> Self {
        Self { points: points.points(), closed }
    }

    /// Segments: n − 1 open, n closed.
    pub fn segments(&self) -> usize {
        if self.closed {
            self.points.len()
        } else {
            self.points.len() - 1
        }
    }

    fn point(&self, i: isize) -> Vector3<f64> {
        let n = self.points.len() as isize;
        let i = if self.closed { i.rem_euclid(n) } else { i.clamp(0, n - 1) };
        Vector3::from(self.points[i as usize])
    }

    /// The four control points of segment `k` and its local parameter for a global `s`
    /// (s ∈ [0, segments], clamped on an open path, wrapped on a closed one).
    fn segment<D: Real>(&self, s: D) -> ([Vector3<f64>; 4], D) {
        let m = self.segments() as f64;
        let s = if self.closed { s - (s.re() / m).floor() * m } else { s };
        let k = (s.re().floor().max(0.0) as usize).min(self.segments() - 1);
        let k_i = k as isize;
        ([self.point(k_i - 1), self.point(k_i), self.point(k_i + 1), self.point(k_i + 2)], s - k as f64)
    }

    /// c(s), c′(s) and c″(s) (uniform Catmull–Rom).
    pub fn eval<D: Real>(&self, s: D) -> [Vector3<D>; 3] {
        let ([p0, p1, p2, p3], u) = self.segment(s);
        let lift = |v: Vector3<f64>| v.map(D::from);
        // c(u) = ½ [2p₁ + (−p₀ + p₂)u + (2p₀ − 5p₁ + 4p₂ − p₃)u² + (−p₀ + 3p₁ − 3p₂ + p₃)u³]
        let (a, b, c, d) = (p1 * 2.0, p2 - p0, p0 * 2.0 - p1 * 5.0 + p2 * 4.0 - p3, -p0 + p1 * 3.0 - p2 * 3.0 + p3);
        let (a, b, c, d) = (lift(a), lift(b), lift(c), lift(d));
        let u2 = u * u;
        let pos = (a + b * u + c * u2 + d * (u2 * u)) * D::from(0.5);
        let vel = (b + c * (u * 2.0) + d * (u2 * 3.0)) * D::from(0.5);
        let acc = (c * D::from(2.0) + d * (u * 6.0)) * D::from(0.5);
        [pos, vel, acc]
    }

    /// The parameter of the nearest point of the path to `p` (f64).
    pub fn nearest(&self, p: &Vector3<f64>) -> f64 {
        let total = self.segments() * SAMPLES;
        let mut best = (f64::INFINITY, 0.0);
        for i in 0..=total {
            let s = i as f64 / SAMPLES as f64;
            let d = (self.eval(s)[0] - p).norm_squared();
            if d < best.0 {
                best = (d, s);
            }
        }
        let (lo, hi) = (0.0, self.segments() as f64);
        let mut s = best.1;
        for _ in 0..8 {
            let [c, c1, c2] = self.eval(s);
            let g = (c - p).dot(&c1);
            let dg = c1.dot(&c1) + (c - p).dot(&c2);
            if dg <= 0.0 {
                break;
            }
            let next = s - g / dg;
            s = if self.closed { next } else { next.clamp(lo, hi) };
        }
        s
    }

    /// [`Self::nearest`] in dual arithmetic: the converged parameter and one Newton step at it,
    /// which carries ∂s/∂p. At an open path's clamped end the parameter is constant.
    pub fn nearest_dual<D: Real>(&self, p: &Vector3<D>) -> D {
        let re = Vector3::new(p[0].re(), p[1].re(), p[2].re());
        let s = self.nearest(&re);
        let at_end = !self.closed && (s <= 0.0 || s >= self.segments() as f64);
        let [c, c1, c2] = self.eval(D::from(s));
        let r = c - p;
        let g = r.dot(&c1);
        let dg = c1.dot(&c1) + r.dot(&c2);
        if at_end || dg.re() <= 0.0 {
            return D::from(s);
        }
        D::from(s) - g / dg
    }

    /// Points along the path for drawing.
    pub fn polyline(&self, per_segment: usize) -> Vec<[f64; 3]> {
        let per = per_segment.max(1);
        (0..=self.segments() * per).map(|i| self.eval(i as f64 / per as f64)[0].into()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use num_dual::Dual64;

    fn pts(v: &[[f64; 3]]) -> PathPoints {
        PathPoints::try_from(v.to_vec()).unwrap()
    }

    #[test]
    fn the_spline_passes_through_its_points_with_continuous_tangents() {
        let p = pts(&[[0.0, 0.0, 0.0], [0.1, 0.05, 0.0], [0.2, 0.0, 0.05], [0.3, -0.05, 0.0]]);
        for closed in [false, true] {
            let sp = Spline::new(&p, closed);
            for (i, q) in p.points().iter().enumerate() {
                assert!((sp.eval(i as f64)[0] - Vector3::from(*q)).norm() < 1e-15, "point {i}");
            }
            for k in 1..sp.segments() {
                let (a, b) = (sp.eval(k as f64 - 1e-9)[1], sp.eval(k as f64 + 1e-9)[1]);
                assert!((a - b).norm() < 1e-6, "tangent jumps at {k}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn the_nearest_point_is_nearest_and_its_derivative_exact() {
        let p = pts(&[[0.0, 0.0, 0.0], [0.1, 0.05, 0.0], [0.2, 0.0, 0.05], [0.3, -0.05, 0.0]]);
        let sp = Spline::new(&p, false);
        let x = Vector3::new(0.13, 0.02, 0.04);
        let s = sp.nearest(&x);
        let d = (sp.eval(s)[0] - x).norm();
        let brute = (0..=30_000).map(|i| (sp.eval(i as f64 / 10_000.0)[0] - x).norm()).fold(f64::INFINITY, f64::min);
        assert!(d <= brute + 1e-12, "nearest {d} vs brute force {brute}");
        let v = Vector3::new(0.3, -0.2, 0.1);
        let h = 1e-6;
        let fd = (sp.nearest(&(x + v * h)) - sp.nearest(&(x - v * h))) / (2.0 * h);
        let dual =
            sp.nearest_dual(&Vector3::new(Dual64::new(x[0], v[0]), Dual64::new(x[1], v[1]), Dual64::new(x[2], v[2])));
        assert!((dual.re - s).abs() < 1e-12 && (dual.eps - fd).abs() < 1e-5 * (1.0 + fd.abs()), "{dual:?} vs {fd}");
    }

    #[test]
    fn a_path_takes_two_to_sixteen_points() {
        assert!(PathPoints::try_from(vec![[0.0; 3]]).unwrap_err().contains("2 to 16"));
        assert!(PathPoints::try_from(vec![[0.0; 3]; 17]).is_err());
        let back: Vec<[f64; 3]> = pts(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]).into();
        assert_eq!(back, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }
}
