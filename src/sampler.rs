//! Where a path's random numbers come from: a closed set of samplers (as pbrt's), each giving
//! a per-sample stream of values in [0, 1) indexed by dimension.
//!
//! Every stream is a pure function of (pixel key, sample index, dimension): no state, no
//! sample count known in advance, so progressive renders may stop anywhere and farm shards may
//! render any range of sample indices.

use crate::sampling::{mix64, Rng, GOLDEN};
use serde::Deserialize;

/// The sampler kinds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampler {
    /// Independent uniform numbers, each a hash of (seed, pixel, sample, dimension).
    #[default]
    Independent,
    /// Sobol-Burley (Cycles' default): Owen-scrambled Sobol points, shuffled per pixel and
    /// dimension, so the first 2^k samples of each 2-D draw are stratified.
    Sobol,
}

/// The key of one pixel's streams, for every sampler.
#[inline]
pub fn pixel_key(seed: u64, pixel: u64) -> u64 {
    Rng::pixel_key(seed, pixel)
}

impl Sampler {
    /// The values of sample `sample` of the pixel with key `pixel_key`.
    #[inline]
    pub fn stream(self, pixel_key: u64, sample: u32) -> SampleStream {
        SampleStream(match self {
            Sampler::Independent => Stream::Independent(Rng::for_sample(pixel_key, sample as u64)),
            Sampler::Sobol => Stream::Sobol { pixel_key, reversed_index: sample.reverse_bits() },
        })
    }
}

/// One sample's values: `get(dim)` and `get2(dim)` in [0, 1), never 1. A 2-D draw at `dim`
/// takes dimensions `dim` and `dim + 1`.
#[derive(Clone, Copy, Debug)]
pub struct SampleStream(Stream);

#[derive(Clone, Copy, Debug)]
enum Stream {
    Independent(Rng),
    /// The sample index is kept bit-reversed: the index shuffle works in that order.
    Sobol {
        pixel_key: u64,
        reversed_index: u32,
    },
}

impl SampleStream {
    #[inline]
    pub fn get(&self, dim: u32) -> f32 {
        match self.0 {
            Stream::Independent(rng) => rng.get(dim),
            Stream::Sobol { pixel_key, reversed_index } => {
                let h = mix64(dim_key(pixel_key, dim));
                let index = shuffled_index(reversed_index, h as u32);
                // Sobol dimension 0 is the index's bit reversal: in reversed order, the index.
                unit(owen_reversed(index, (h >> 32) as u32).reverse_bits())
            }
        }
    }

    #[inline]
    pub fn get2(&self, dim: u32) -> [f32; 2] {
        match self.0 {
            Stream::Independent(rng) => rng.get2(dim),
            Stream::Sobol { pixel_key, reversed_index } => {
                let key = dim_key(pixel_key, dim);
                // Three independent 32-bit scramble seeds: the index's and each coordinate's.
                let (h, h_y) = (mix64(key), mix64(key ^ SEED_Y));
                let index = shuffled_index(reversed_index, h as u32);
                let x = owen_reversed(index, (h >> 32) as u32);
                let y = owen_reversed(sobol1_reversed(index), h_y as u32);
                [unit(x.reverse_bits()), unit(y.reverse_bits())]
            }
        }
    }
}

/// Distinguishes the y seed's hash input from every dimension's key.
const SEED_Y: u64 = 0x5851_f42d_4c95_7f2d;

/// One hash input per (pixel, dimension): a draw's scrambles must not be shared with any
/// other draw's, or the two would be correlated.
#[inline]
fn dim_key(pixel_key: u64, dim: u32) -> u64 {
    pixel_key.wrapping_add((dim as u64 + 1).wrapping_mul(GOLDEN))
}

/// The sample index after a nested uniform scramble (Burley 2020): samples 0..2^k map, in a
/// scrambled order, to an aligned block of 2^k Sobol indices, which keeps the first 2^k
/// samples a (0, k, 2)-net while decorrelating this draw from every other. Bit-reversed input,
/// natural output.
#[inline]
fn shuffled_index(reversed_index: u32, seed: u32) -> u32 {
    owen_reversed(reversed_index, seed).reverse_bits()
}

/// A hashed nested uniform (Owen) scramble in bit-reversed order (Laine and Karras's
/// construction, with Vegdahl's steps and constants): every step changes bit j only as a
/// function of the bits below j and the seed, and is a bijection. Reversed, each binary digit
/// of a value in [0, 1) is thus flipped by a function of the digits above it: Owen scrambling.
#[inline]
fn owen_reversed(mut x: u32, seed: u32) -> u32 {
    x ^= x.wrapping_mul(0x3d20_adea);
    x = x.wrapping_add(seed);
    x = x.wrapping_mul((seed >> 16) | 1);
    x ^= x.wrapping_mul(0x0552_6c56);
    x ^= x.wrapping_mul(0x53a2_2864);
    x
}

/// Sobol dimension 1 of `index`, bit-reversed. Its generator matrix is Pascal's triangle mod 2:
/// output digit r (value 2^-(r+1)) is the XOR of the index bits k with binomial(k, r) odd,
/// that is (Lucas) with r a bit-subset of k. Five butterflies compute that superset XOR.
#[inline]
fn sobol1_reversed(index: u32) -> u32 {
    let mut x = index;
    x ^= (x >> 1) & 0x5555_5555;
    x ^= (x >> 2) & 0x3333_3333;
    x ^= (x >> 4) & 0x0f0f_0f0f;
    x ^= (x >> 8) & 0x00ff_00ff;
    x ^= (x >> 16) & 0x0000_ffff;
    x
}

/// The top 24 bits as a float in [0, 1): every value is exact, and never 1.
#[inline]
fn unit(bits: u32) -> f32 {
    (bits >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::wavefront::{
        CAMERA_DIMS, DIMS_PER_VERTEX, DIM_BSDF_DIR, DIM_BSDF_LOBE, DIM_JITTER, DIM_LIGHT_POINT, DIM_LIGHT_SELECT, DIM_ROULETTE,
    };
    use crate::testing::{chi2_discrete, sidak_alpha, DEFAULT_ALPHA};

    const SAMPLERS: [Sampler; 2] = [Sampler::Independent, Sampler::Sobol];

    /// A draw the wavefront makes: what it is for, at which vertex (0 for the camera), its
    /// dimension and whether it is 2-D.
    #[derive(Clone, Copy, Debug)]
    struct Draw {
        name: &'static str,
        depth: u32,
        dim: u32,
        two_d: bool,
    }

    /// Every draw of a path's camera ray and first two vertices.
    fn draws() -> Vec<Draw> {
        let mut draws = vec![Draw { name: "jitter", depth: 0, dim: DIM_JITTER, two_d: true }];
        for depth in 1..=2 {
            let base = CAMERA_DIMS + (depth - 1) * DIMS_PER_VERTEX;
            let draw = |name, offset, two_d| Draw { name, depth, dim: base + offset, two_d };
            draws.extend([
                draw("light select", DIM_LIGHT_SELECT, false),
                draw("light point", DIM_LIGHT_POINT, true),
                draw("bsdf lobe", DIM_BSDF_LOBE, false),
                draw("bsdf dir", DIM_BSDF_DIR, true),
                draw("roulette", DIM_ROULETTE, false),
            ]);
        }
        draws
    }

    /// A draw's values, 2-D or not (then the second is 0).
    fn value(stream: &SampleStream, draw: Draw) -> [f32; 2] {
        if draw.two_d {
            stream.get2(draw.dim)
        } else {
            [stream.get(draw.dim), 0.0]
        }
    }

    fn in_unit_interval(v: [f32; 2]) -> bool {
        v.iter().all(|x| (0.0..1.0).contains(x))
    }

    #[test]
    fn every_sample_of_every_draw_is_uniform_over_pixels() {
        // Unbiasedness needs each sample, by itself, to be uniform: so one histogram per
        // (sampler, draw, sample index), over many pixels, early and late indices alike.
        let indices = [0u32, 1, 2, 5, 64, 1000, u32::MAX];
        let (pixels, bins) = (1u64 << 15, 16usize);
        let tests = SAMPLERS.len() * draws().len() * indices.len();
        let alpha = sidak_alpha(DEFAULT_ALPHA, tests);
        for sampler in SAMPLERS {
            for draw in draws() {
                let cells = if draw.two_d { bins * bins } else { bins };
                for sample in indices {
                    let mut counts = vec![0u64; cells];
                    for pixel in 0..pixels {
                        let v = value(&sampler.stream(pixel_key(3, pixel), sample), draw);
                        assert!(in_unit_interval(v), "{sampler:?} {draw:?}: {v:?}");
                        let [x, y] = v.map(|c| (c * bins as f32) as usize);
                        counts[y * bins + x] += 1;
                    }
                    let outcome = chi2_discrete(&counts, &vec![1.0 / cells as f64; cells], pixels);
                    assert!(outcome.passes(alpha), "{sampler:?} {draw:?} sample {sample}: {outcome:?}");
                }
            }
        }
    }

    #[test]
    fn distinct_draws_are_independent() {
        // Pairs a path reads together: a scramble shared by two draws makes them correlated,
        // within a pixel (many samples each) or across pixels. One coordinate of each draw.
        let find = |name: &str, depth: u32| *draws().iter().find(|d| d.name == name && d.depth == depth).unwrap();
        let pairs = [
            ((find("jitter", 0), 0), (find("light select", 1), 0)),
            ((find("jitter", 0), 1), (find("bsdf dir", 1), 0)),
            ((find("bsdf dir", 1), 0), (find("bsdf dir", 2), 0)),
            ((find("bsdf dir", 1), 1), (find("bsdf dir", 2), 1)),
            ((find("roulette", 1), 0), (find("light point", 1), 0)),
            ((find("roulette", 1), 0), (find("light point", 1), 1)),
            ((find("light point", 1), 1), (find("bsdf lobe", 1), 0)),
            ((find("light select", 1), 0), (find("light select", 2), 0)),
            ((find("light point", 1), 0), (find("bsdf dir", 1), 0)),
        ];
        let (pixels, samples, bins) = (512u64, 512u32, 16usize);
        let alpha = sidak_alpha(DEFAULT_ALPHA, SAMPLERS.len() * pairs.len());
        for sampler in SAMPLERS {
            for ((a, ca), (b, cb)) in pairs {
                let mut counts = vec![0u64; bins * bins];
                for pixel in 0..pixels {
                    let key = pixel_key(5, pixel);
                    for sample in 0..samples {
                        let stream = sampler.stream(key, sample);
                        let (x, y) = (value(&stream, a)[ca], value(&stream, b)[cb]);
                        counts[(y * bins as f32) as usize * bins + (x * bins as f32) as usize] += 1;
                    }
                }
                let n = pixels * samples as u64;
                let outcome = chi2_discrete(&counts, &vec![1.0 / (bins * bins) as f64; bins * bins], n);
                assert!(outcome.passes(alpha), "{sampler:?}: {a:?}[{ca}] vs {b:?}[{cb}]: {outcome:?}");
            }
        }
    }

    #[test]
    fn sobol_blocks_of_two_to_the_k_samples_are_nets() {
        // Every aligned block of 2^k samples of a 2-D draw (the first, or a farm shard's) is a
        // (0, k, 2)-net: each elementary interval of area 2^-k holds exactly one point; of a
        // 1-D draw, one point per interval of length 2^-k.
        for pixel in [0u64, 1, 77, 1 << 20] {
            let key = pixel_key(11, pixel);
            for draw in draws() {
                for k in 0..=10u32 {
                    for block in [0u32, 1, 3, 1000] {
                        let points: Vec<[f32; 2]> = (0..1u32 << k).map(|i| value(&Sampler::Sobol.stream(key, (block << k) + i), draw)).collect();
                        let shapes = if draw.two_d { 0..=k } else { k..=k };
                        for a in shapes {
                            let (nx, ny) = (1usize << a, 1usize << (k - a));
                            let mut seen = vec![false; nx * ny];
                            for p in &points {
                                // Exact: scaling by a power of two.
                                let cell = (p[1] * ny as f32) as usize * nx + (p[0] * nx as f32) as usize;
                                assert!(!seen[cell], "pixel {pixel} {draw:?} k={k} block {block}: two points in a {nx}×{ny} cell");
                                seen[cell] = true;
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn streams_are_pure_functions_of_seed_pixel_sample_and_dimension() {
        for sampler in SAMPLERS {
            for (seed, pixel, sample) in [(0, 0, 0), (7, 12345, 3), (u64::MAX, 1 << 40, u32::MAX)] {
                let (a, b) = (sampler.stream(pixel_key(seed, pixel), sample), sampler.stream(pixel_key(seed, pixel), sample));
                for dim in [0, 3, 40] {
                    assert_eq!((a.get(dim).to_bits(), a.get2(dim).map(f32::to_bits)), (b.get(dim).to_bits(), b.get2(dim).map(f32::to_bits)));
                }
            }
            // Another seed gives another sequence: no value of 64 samples × 11 draws repeats
            // (each repeat is a 2⁻²⁴ coincidence: about 1 in 24 000 for all 704).
            let (one, other) = (pixel_key(1, 42), pixel_key(2, 42));
            let same = (0..64)
                .flat_map(|s| draws().into_iter().map(move |d| (s, d)))
                .filter(|&(s, d)| value(&sampler.stream(one, s), d)[0] == value(&sampler.stream(other, s), d)[0])
                .count();
            assert_eq!(same, 0, "{sampler:?}");
        }
    }

    #[test]
    fn independent_streams_are_the_rng_bit_for_bit() {
        for (key, sample) in [(0, 0), (pixel_key(7, 99), 5), (u64::MAX, u32::MAX)] {
            let (stream, rng) = (Sampler::Independent.stream(key, sample), Rng::for_sample(key, sample as u64));
            for dim in 0..30 {
                assert_eq!(stream.get(dim).to_bits(), rng.get(dim).to_bits());
                assert_eq!(stream.get2(dim).map(f32::to_bits), rng.get2(dim).map(f32::to_bits));
            }
        }
    }

    #[test]
    fn sobol_dimension_one_matches_its_direction_numbers() {
        // Dimension 1's direction numbers (primitive polynomial x + 1, initial number 1):
        // v₀ = 1/2 and v_k = v_{k−1} ⊕ v_{k−1}/2, as 32-bit fractions.
        let mut v = [0u32; 32];
        v[0] = 1 << 31;
        for k in 1..32 {
            v[k] = v[k - 1] ^ (v[k - 1] >> 1);
        }
        assert_eq!(v[..5], [0x8000_0000, 0xc000_0000, 0xa000_0000, 0xf000_0000, 0x8800_0000]);
        let mut rng = crate::testing::Pcg32::new(1);
        let indices = (0..1024).chain((0..4096).map(|_| rng.next_u32())).chain([u32::MAX]);
        for index in indices {
            let want = (0..32).filter(|k| index >> k & 1 == 1).fold(0, |acc, k| acc ^ v[k]);
            assert_eq!(sobol1_reversed(index).reverse_bits(), want, "index {index:#x}");
        }
    }

    #[test]
    fn the_owen_scramble_is_nested() {
        // Values sharing their top d digits (bits, in natural order) still share them after
        // the scramble, and the digit below is flipped for both or neither: a tree of flips.
        let mut rng = crate::testing::Pcg32::new(2);
        let scramble = |v: u32, seed: u32| owen_reversed(v.reverse_bits(), seed).reverse_bits();
        for _ in 0..10_000 {
            let (seed, x, d) = (rng.next_u32(), rng.next_u32(), rng.next_u32() % 32);
            let (top, below) = (!(u32::MAX >> d), 1u32 << (31 - d));
            let y = (x & top) | (rng.next_u32() & !top);
            let (sx, sy) = (scramble(x, seed), scramble(y, seed));
            assert_eq!(sx & top, sy & top, "d={d}");
            assert_eq!((sx ^ x) & below, (sy ^ y) & below, "d={d}");
        }
    }

    #[test]
    fn unit_values_stay_below_one() {
        assert_eq!(unit(0), 0.0);
        assert!(unit(u32::MAX) < 1.0);
    }
}
