//! SSIM (Wang, Bovik, Sheikh and Simoncelli 2004), the perceptual metric `compare` and
//! `converge` report beside relMSE: a denoiser can lower relMSE while blurring edges and
//! texture, which SSIM's structure term sees. It is computed as a viewer shows the image:
//! on the sRGB-encoded luminance, clamped to [0, 1], with the paper's 11×11 Gaussian window
//! (σ = 1.5), K1 = 0.01, K2 = 0.03, averaged over the windows that lie inside the image.

use crate::material::linear_to_srgb;
use glam::Vec3A;

const RADIUS: usize = 5;
const SIGMA: f64 = 1.5;
const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// The side an image needs for one window.
pub const WINDOW: usize = 2 * RADIUS + 1;

/// What a viewer shows of a linear RGB pixel: its sRGB-encoded luminance in [0, 1].
fn displayed(p: Vec3A) -> f64 {
    let y = 0.2126 * p.x + 0.7152 * p.y + 0.0722 * p.z;
    // NaN fails both comparisons of clamp's argument order; treat it as black, like PNG output.
    linear_to_srgb(if y.is_nan() { 0.0 } else { y.clamp(0.0, 1.0) }) as f64
}

fn window() -> [f64; WINDOW] {
    let w: [f64; WINDOW] = std::array::from_fn(|i| (-((i as f64 - RADIUS as f64).powi(2)) / (2.0 * SIGMA * SIGMA)).exp());
    let sum: f64 = w.iter().sum();
    w.map(|v| v / sum)
}

/// Filters `values` (`width` per row) with the window along rows and then columns, keeping
/// only the positions where the whole window fits.
fn filtered(values: &[f64], width: usize, height: usize) -> Vec<f64> {
    let w = window();
    let inner = width - 2 * RADIUS;
    let rows: Vec<f64> = (0..height)
        .flat_map(|y| (0..inner).map(move |x| (y, x)))
        .map(|(y, x)| w.iter().enumerate().map(|(k, wk)| wk * values[y * width + x + k]).sum())
        .collect();
    (0..height - 2 * RADIUS)
        .flat_map(|y| (0..inner).map(move |x| (y, x)))
        .map(|(y, x)| w.iter().enumerate().map(|(k, wk)| wk * rows[(y + k) * inner + x]).sum())
        .collect()
}

/// The mean SSIM of `image` against `reference` (`width`×`height`, row-major), 1 for equal
/// images; `None` when the image is smaller than one window.
pub fn ssim(image: &[Vec3A], reference: &[Vec3A], width: usize, height: usize) -> Option<f64> {
    assert!(image.len() == width * height && reference.len() == width * height, "both images are width×height");
    if width < WINDOW || height < WINDOW {
        return None;
    }
    let x: Vec<f64> = image.iter().map(|&p| displayed(p)).collect();
    let y: Vec<f64> = reference.iter().map(|&p| displayed(p)).collect();
    let product = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).collect::<Vec<f64>>();
    let (mx, my) = (filtered(&x, width, height), filtered(&y, width, height));
    let (xx, yy, xy) =
        (filtered(&product(&x, &x), width, height), filtered(&product(&y, &y), width, height), filtered(&product(&x, &y), width, height));
    let n = mx.len();
    let sum: f64 = (0..n)
        .map(|i| {
            let (vx, vy, cxy) = (xx[i] - mx[i] * mx[i], yy[i] - my[i] * my[i], xy[i] - mx[i] * my[i]);
            (2.0 * mx[i] * my[i] + C1) * (2.0 * cxy + C2) / ((mx[i] * mx[i] + my[i] * my[i] + C1) * (vx + vy + C2))
        })
        .sum();
    Some(sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SSIM at one window position, summed over the 2-D window directly from the paper's
    /// definition: no separable filtering, no shared sums.
    fn direct(x: &[f64], y: &[f64], width: usize, cx: usize, cy: usize) -> f64 {
        let g = |d: f64| (-(d * d) / (2.0 * SIGMA * SIGMA)).exp();
        let offsets = || (0..WINDOW).flat_map(|j| (0..WINDOW).map(move |i| (i, j)));
        let weight = |i: usize, j: usize| g(i as f64 - RADIUS as f64) * g(j as f64 - RADIUS as f64);
        let total: f64 = offsets().map(|(i, j)| weight(i, j)).sum();
        let at = |v: &[f64], i: usize, j: usize| v[(cy + j - RADIUS) * width + cx + i - RADIUS];
        let mean = |v: &[f64]| offsets().map(|(i, j)| weight(i, j) * at(v, i, j)).sum::<f64>() / total;
        let (mx, my) = (mean(x), mean(y));
        let moment = |f: &dyn Fn(usize, usize) -> f64| offsets().map(|(i, j)| weight(i, j) * f(i, j)).sum::<f64>() / total;
        let vx = moment(&|i, j| (at(x, i, j) - mx).powi(2));
        let vy = moment(&|i, j| (at(y, i, j) - my).powi(2));
        let cxy = moment(&|i, j| (at(x, i, j) - mx) * (at(y, i, j) - my));
        (2.0 * mx * my + C1) * (2.0 * cxy + C2) / ((mx * mx + my * my + C1) * (vx + vy + C2))
    }

    fn noisy(width: usize, height: usize, seed: u32, amplitude: f32) -> Vec<Vec3A> {
        (0..width * height)
            .map(|i| {
                let h = (i as u32 ^ seed).wrapping_mul(0x9E37_79B9).rotate_left(13).wrapping_mul(0x85EB_CA6B);
                let ramp = (i % width) as f32 / width as f32;
                Vec3A::splat(ramp * 0.6 + amplitude * (h as f32 / u32::MAX as f32))
            })
            .collect()
    }

    #[test]
    fn equal_images_score_one_and_small_ones_none() {
        let a = noisy(16, 12, 1, 0.3);
        assert!((ssim(&a, &a, 16, 12).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(ssim(&a[..10 * 12], &a[..10 * 12], 10, 12), None);
    }

    #[test]
    fn flat_images_score_the_luminance_term() {
        // No variance anywhere: SSIM is (2ab + C1)/(a² + b² + C1) for the displayed values.
        let (a, b) = (Vec3A::splat(0.2), Vec3A::splat(0.5));
        let (da, db) = (linear_to_srgb(0.2) as f64, linear_to_srgb(0.5) as f64);
        let want = (2.0 * da * db + C1) / (da * da + db * db + C1);
        let got = ssim(&vec![a; 13 * 13], &vec![b; 13 * 13], 13, 13).unwrap();
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    }

    #[test]
    fn the_separable_filter_agrees_with_the_direct_window_sum() {
        let (w, h) = (19, 14);
        let (a, b) = (noisy(w, h, 3, 0.5), noisy(w, h, 7, 0.2));
        let (x, y): (Vec<f64>, Vec<f64>) = (a.iter().map(|&p| displayed(p)).collect(), b.iter().map(|&p| displayed(p)).collect());
        let positions: Vec<(usize, usize)> = (RADIUS..h - RADIUS).flat_map(|cy| (RADIUS..w - RADIUS).map(move |cx| (cx, cy))).collect();
        let want = positions.iter().map(|&(cx, cy)| direct(&x, &y, w, cx, cy)).sum::<f64>() / positions.len() as f64;
        let got = ssim(&a, &b, w, h).unwrap();
        assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        assert!(got < 0.9, "independent noise is dissimilar: {got}");
    }

    /// An independent implementation: scikit-image 0.26 with the paper's settings,
    /// `structural_similarity(srgb(a), srgb(b), gaussian_weights=True, sigma=1.5,
    /// use_sample_covariance=False, data_range=1.0, K1=0.01, K2=0.03)`, on two grey images
    /// (luminance = the grey value): the formulas below over
    /// `x, y = np.meshgrid(np.arange(17), np.arange(13))`, times 0.001 where x < 9, so that C1
    /// decides the luminance term in the dark half. `srgb` is the sRGB encoding.
    #[test]
    fn agrees_with_scikit_image() {
        let (w, h) = (17, 13);
        let grey = |f: fn(usize, usize) -> f32| -> Vec<Vec3A> {
            (0..w * h).map(|i| (i % w, i / w)).map(|(x, y)| Vec3A::splat(f(x, y) * if x < 9 { 0.001 } else { 1.0 })).collect()
        };
        let a = grey(|x, y| ((x * 7 + y * 13) % 17) as f32 / 16.0);
        let b = grey(|x, y| ((x * 5 + y * 3) % 11) as f32 / 10.0 * 0.8 + 0.1 * (x as f32 / 16.0));
        let want = 0.771_894_633_955_786_8;
        let got = ssim(&a, &b, w, h).unwrap();
        // The displayed values are f32 here and f64 there: 1.5e-8 apart on x86-64.
        assert!((got - want).abs() < 1e-6, "{got} vs scikit-image's {want}");
    }

    #[test]
    fn more_noise_scores_lower_and_displayed_values_clamp() {
        let clean = noisy(32, 32, 5, 0.0);
        let scores: Vec<f64> = [0.05, 0.2, 0.5].iter().map(|&a| ssim(&noisy(32, 32, 9, a), &clean, 32, 32).unwrap()).collect();
        assert!(scores[0] > scores[1] && scores[1] > scores[2], "{scores:?}");
        let (white, brighter) = (vec![Vec3A::splat(1.0); 121], vec![Vec3A::splat(50.0); 121]);
        assert_eq!(ssim(&white, &brighter, 11, 11), Some(1.0), "a viewer shows both as white");
        assert_eq!(displayed(Vec3A::splat(f32::NAN)), 0.0);
    }
}
