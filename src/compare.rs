//! How far an image is from a reference: RMSE, relMSE untrimmed and trimmed, MAE and
//! max |a−b|, per channel and over all channels.

use glam::Vec3A;

/// The offset in relMSE's denominator, b² + 0.01, that keeps black reference pixels from
/// dividing by zero (Rousselle et al. 2011).
const REL_EPSILON: f64 = 0.01;

fn relative_squared_error(a: f64, b: f64) -> f64 {
    (a - b) * (a - b) / (b * b + REL_EPSILON)
}

/// How many of `n` terms the trimmed relMSE drops: the top 0.1%, ⌈n/1000⌉, but never all.
pub fn trimmed_count(n: usize) -> usize {
    n.div_ceil(1000).min(n.saturating_sub(1))
}

/// Error statistics of an image's values against a reference's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// √mean (a−b)²
    pub rmse: f64,
    /// mean (a−b)²/(b²+0.01)
    pub rel_mse: f64,
    /// `rel_mse` without its largest `trimmed_count(n)` terms.
    pub rel_mse_trimmed: f64,
    /// mean |a−b|
    pub mae: f64,
    /// max |a−b|
    pub max_abs: f64,
}

impl Metrics {
    fn of(pairs: impl Iterator<Item = (f32, f32)>) -> Metrics {
        let (mut squared, mut abs, mut max_abs) = (0.0, 0.0, 0.0f64);
        let mut relative = Vec::with_capacity(pairs.size_hint().0);
        for (a, b) in pairs {
            let (a, b) = (a as f64, b as f64);
            squared += (a - b) * (a - b);
            abs += (a - b).abs();
            max_abs = max_abs.max((a - b).abs());
            relative.push(relative_squared_error(a, b));
        }
        let n = relative.len() as f64;
        let rel_mse = relative.iter().sum::<f64>() / n;
        let keep = relative.len() - trimmed_count(relative.len());
        if keep < relative.len() {
            // Only which terms are the largest matters, so a selection rather than a sort.
            relative.select_nth_unstable_by(keep, f64::total_cmp);
        }
        let rel_mse_trimmed = relative[..keep].iter().sum::<f64>() / keep as f64;
        Metrics { rmse: (squared / n).sqrt(), rel_mse, rel_mse_trimmed, mae: abs / n, max_abs }
    }
}

/// Metrics per channel and over all channels pooled.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub channels: Vec<Metrics>,
    pub overall: Metrics,
}

/// Compares planar channels, `image[c][pixel]` against `reference[c][pixel]`.
///
/// Panics unless both have the same number of channels, at least one, and every channel the
/// same non-zero number of pixels.
pub fn compare_channels(image: &[&[f32]], reference: &[&[f32]]) -> Comparison {
    assert!(!image.is_empty() && image.len() == reference.len(), "the same channels in image and reference");
    let n = reference[0].len();
    assert!(n > 0 && image.iter().chain(reference).all(|c| c.len() == n), "the same number of pixels in every channel");
    let pairs = |c: usize| image[c].iter().copied().zip(reference[c].iter().copied());
    Comparison {
        channels: (0..image.len()).map(|c| Metrics::of(pairs(c))).collect(),
        overall: Metrics::of((0..image.len()).flat_map(pairs)),
    }
}

/// Compares an RGB image with a reference of as many pixels: `compare_channels` on R, G, B.
pub fn compare_rgb(image: &[Vec3A], reference: &[Vec3A]) -> Comparison {
    let planar = |pixels: &[Vec3A]| -> [Vec<f32>; 3] { std::array::from_fn(|c| pixels.iter().map(|p| p[c]).collect()) };
    let (a, b) = (planar(image), planar(reference));
    compare_channels(&a.each_ref().map(Vec::as_slice), &b.each_ref().map(Vec::as_slice))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal to a few ulps: the answers below are computed by hand, not by the code.
    fn close(got: f64, want: f64) -> bool {
        (got - want).abs() <= 1e-12 * want.abs().max(1e-300)
    }

    fn assert_metrics(got: Metrics, want: [f64; 5], what: &str) {
        let got_array = [got.rmse, got.rel_mse, got.rel_mse_trimmed, got.mae, got.max_abs];
        let names = ["rmse", "rel_mse", "rel_mse_trimmed", "mae", "max_abs"];
        for ((g, w), name) in got_array.iter().zip(want).zip(names) {
            assert!(close(*g, w), "{what} {name}: got {g}, want {w}");
        }
    }

    #[test]
    fn trimming_drops_the_top_tenth_of_a_percent_rounded_up() {
        for (n, dropped) in [(1, 0), (2, 1), (9, 1), (999, 1), (1000, 1), (1001, 2), (2000, 2), (512 * 512 * 3, 787)] {
            assert_eq!(trimmed_count(n), dropped, "n = {n}");
        }
    }

    #[test]
    fn rgb_2x2_per_channel_metrics() {
        // R agrees everywhere; G is off by +0.5 and -0.5 in two pixels; B is 0 where the
        // reference is 2, so the largest difference is negative.
        let reference = [Vec3A::new(0.5, 1.0, 2.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 1.0, 1.0)];
        let image = [Vec3A::new(0.5, 1.5, 0.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 0.5, 1.0), Vec3A::new(0.5, 1.0, 1.0)];
        let c = compare_rgb(&image, &reference);
        assert_eq!(c.channels.len(), 3);
        assert_metrics(c.channels[0], [0.0; 5], "R");
        // G: squared differences 0.25, 0, 0.25, 0 over b² + 0.01 = 1.01; 4 terms, 1 trimmed.
        assert_metrics(c.channels[1], [0.125f64.sqrt(), 0.5 / 1.01 / 4.0, 0.25 / 1.01 / 3.0, 1.0 / 4.0, 0.5], "G");
        // B: one squared difference 4 over 2² + 0.01; trimming drops it.
        assert_metrics(c.channels[2], [1.0, 4.0 / 4.01 / 4.0, 0.0, 2.0 / 4.0, 2.0], "B");
        // All 12 values: the one B term is the largest, so it is the one trimmed.
        let all = [(4.5f64 / 12.0).sqrt(), (0.5 / 1.01 + 4.0 / 4.01) / 12.0, 0.5 / 1.01 / 11.0, 3.0 / 12.0, 2.0];
        assert_metrics(c.overall, all, "all");
    }

    #[test]
    fn single_channel_3x3_with_an_outlier_and_a_black_reference_pixel() {
        let reference = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let image = [0.125, 1.25, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 9.0];
        let c = compare_channels(&[&image], &[&reference]);
        // Terms: 0.125²/0.01 = 1.5625 (b = 0: only the 0.01 keeps it finite), 0.25²/1.01,
        // 8²/1.01; ⌈9/1000⌉ = 1 trimmed, the outlier.
        let want = [
            ((0.015625 + 0.0625 + 64.0) / 9.0f64).sqrt(),
            (1.5625 + 0.0625 / 1.01 + 64.0 / 1.01) / 9.0,
            (1.5625 + 0.0625 / 1.01) / 8.0,
            (0.125 + 0.25 + 8.0) / 9.0,
            8.0,
        ];
        assert_metrics(c.channels[0], want, "Y");
        assert_metrics(c.overall, want, "all");
    }
}
