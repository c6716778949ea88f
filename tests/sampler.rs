//! `--sampler sobol` against `independent` on the Cornell box, both against the Mitsuba
//! reference: fewer samples for the same error, and no bias.

use crate::common::{reference, render_bvh, scene_path};

#[test]
fn sobol_beats_independent_at_equal_spp_without_bias() {
    let r = reference("cornell-box-128.exr").halved();
    let scene = scene_path("cornell-box/cornell-box.obj");
    let render = |sampler: &str| render_bvh(&scene, &["--width", "64", "--height", "64", "--spp", "64", "--seed", "1", "--sampler", sampler]).0;
    let relmse = |film: &fastpt::film::Film| {
        film.mean.iter().zip(&r.mean).map(|(a, b)| ((*a - *b) * (*a - *b) / (*b * *b + 0.01)).element_sum() as f64 / 3.0).sum::<f64>()
            / r.mean.len() as f64
    };
    let (independent, sobol) = (render("independent"), render("sobol"));
    let (ri, rs) = (relmse(&independent), relmse(&sobol));
    eprintln!("relMSE at 64 spp: independent {ri:.3e}, sobol {rs:.3e} (ratio {:.3})", rs / ri);
    // Measured 0.56 at 128² over three seeds; 0.85 leaves room for one seed's noise.
    assert!(rs < 0.85 * ri, "sobol {rs:.3e} is not clearly below independent {ri:.3e}");
    // Unbiased: the image means agree within 3 standard errors. Sobol's own sample variance
    // overstates its error (its samples are negatively correlated), so the independent
    // render's standard errors bound it instead.
    let n = r.mean.len() as f64;
    for c in 0..3 {
        let diff = sobol.mean.iter().zip(&r.mean).map(|(a, b)| (a[c] - b[c]) as f64).sum::<f64>() / n;
        let var = independent.variance_of_mean.iter().zip(&r.stderr).map(|(v, s)| v[c] + (s[c] as f64).powi(2)).sum::<f64>() / (n * n);
        let z = diff / var.sqrt();
        eprintln!("channel {c}: image mean z {z:.2}");
        assert!(z.abs() < 3.0, "sobol's image mean is off by {z:.2} standard errors in channel {c}");
    }
}
