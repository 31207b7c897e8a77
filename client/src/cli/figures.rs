//! Figures as people read them: round trips in µs to a tenth, lengths in mm to a hundredth.
//! Full precision is for `--json`.

/// The q-quantile (nearest rank) of sorted values; 0 for none.
pub fn percentile(sorted: &[i64], q: f64) -> i64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// Nanoseconds as µs with one decimal.
pub fn us(ns: i64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// Metres as mm with two decimals.
pub fn mm(m: f64) -> String {
    format!("{:.2}", m * 1e3)
}

/// ‖v‖ of a planar vector.
pub fn norm(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounded_for_people() {
        assert_eq!(us(996_613), "996.6");
        assert_eq!(us(22_049), "22.0");
        assert_eq!(mm(4.677_831_157_682_466_5e-4), "0.47");
        assert_eq!(mm(0.314_159), "314.16");
        let sorted = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
        assert_eq!([0.5, 0.9, 0.99, 1.0].map(|q| percentile(&sorted, q)), [5, 9, 10, 10]);
        assert_eq!(percentile(&[], 0.5), 0);
    }
}
