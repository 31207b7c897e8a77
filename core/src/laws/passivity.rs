//! The passivity objective (4.6) as a live signal:
//! P(t) = ∫_{t₀}^{t} (ẋ_mᵀ F_H + ẋ_sᵀ F_E) dτ, which Theorems 2 and 4 bound below by −c² when
//! the assist is off (γ = 0). Integrated by the trapezoidal rule over the servo samples.

use nalgebra::SVector;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassivityIntegral {
    value: f64,
    min: f64,
    prev_power: Option<f64>,
}

impl PassivityIntegral {
    /// Adds the sample of tick k (h = time since the previous sample) and returns P(t_k).
    pub fn update<const N: usize>(
        &mut self,
        xd_m: &SVector<f64, N>,
        f_h: &SVector<f64, N>,
        xd_s: &SVector<f64, N>,
        f_e: &SVector<f64, N>,
        h: f64,
    ) -> f64 {
        let power = xd_m.dot(f_h) + xd_s.dot(f_e);
        if let Some(p) = self.prev_power {
            self.value += 0.5 * h * (p + power);
        }
        self.prev_power = Some(power);
        self.min = self.min.min(self.value);
        self.value
    }

    pub fn value(&self) -> f64 {
        self.value
    }

    /// The lowest value so far (the empirical −c² of (4.6)).
    pub fn min(&self) -> f64 {
        self.min
    }
}
