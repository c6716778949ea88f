//! MIS with delta components: on `scenes/delta-mix` (point, spot, directional and area
//! lights; mirror, glass and diffuse+mirror surfaces), uniform and power light selection
//! estimate the same image, over the whole image and over every 16×16 block.

use crate::common::{block_z, image_mean, render_bvh, scene_path};

#[test]
fn uniform_and_power_light_selection_agree_with_delta_components() {
    let scene = scene_path("delta-mix/delta-mix.obj");
    let base = ["--width", "48", "--height", "48", "--spp", "256"];
    let (uniform, su) = render_bvh(&scene, &[&base[..], &["--light-select", "uniform", "--seed", "1"]].concat());
    let (power, sp) = render_bvh(&scene, &[&base[..], &["--light-select", "power", "--seed", "2"]].concat());
    assert_eq!(su.non_finite + sp.non_finite, 0);
    for (c, ((a, sa), (b, sb))) in image_mean(&uniform).into_iter().zip(image_mean(&power)).enumerate() {
        let z = (a - b) / (sa * sa + sb * sb).sqrt();
        println!("channel {c}: uniform {a:.5} ± {sa:.1e}, power {b:.5} ± {sb:.1e}, z = {z:.2}");
        // Three channels: |z| < 4 has a false-alarm rate below 2e-4.
        assert!(z.abs() < 4.0, "channel {c}: z = {z}");
    }
    // Nine blocks × three channels, Šidák-corrected to a 10⁻³ false-alarm rate.
    let (worst, bound) = block_z(&uniform, &power, 16, 1e-3);
    println!("worst 16×16 block |z| {worst:.2} of {bound:.2}");
    assert!(worst <= bound, "a 16×16 block mean is off by {worst:.2} standard errors (bound {bound:.2})");
}
