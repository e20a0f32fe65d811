//! `pneumarm-console`: the operator console. View logic lives in plain functions testable on the
//! host; the eframe app and its wasm entry point build only for wasm32.

/// The arm-to-screen scale: pixels per metre that fit a chain of `reach_m` into `size_px`.
pub fn fit_scale(reach_m: f64, size_px: f64) -> f64 {
    if reach_m > 0.0 {
        0.45 * size_px / reach_m
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn scale_fits_reach() {
        assert!((super::fit_scale(0.6, 600.0) - 450.0).abs() < 1e-9);
    }
}
