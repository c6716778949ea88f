//! The shading lanes' kernels against their scalar twins, per vertex: `cargo bench --bench
//! shading`. Both sides compute the same bits (the unit tests check it); these are
//! measurements, never tests.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fastpt::accel::Hit;
use fastpt::bsdf::{Bsdf, LambertianX8};
use fastpt::geometry::{ErrPoint, ErrPointX8, Frame, FrameX8};
use fastpt::sampling::{square_to_cosine_hemisphere, square_to_uniform_sphere, Rng};
use fastpt::scene::{ExtraLights, Scene};
use fastpt::simd::{f32x8, Vec3x8, LANES};
use glam::Vec3A;
use std::hint::black_box;
use std::path::Path;

/// Vertices per measured batch: a wavefront's worth.
const VERTICES: usize = 4096;

fn lanes_of(v: &[Vec3A]) -> Vec<Vec3x8> {
    v.chunks(LANES).map(|c| Vec3x8::from_lanes(c.try_into().unwrap())).collect()
}

fn floats_of(v: &[f32]) -> Vec<f32x8> {
    v.chunks(LANES).map(|c| f32x8::from(<[f32; LANES]>::try_from(c).unwrap())).collect()
}

fn shading(c: &mut Criterion) {
    let rng = Rng::new(1, 0, 0);
    let dirs = |offset: u32| -> Vec<Vec3A> { (0..VERTICES as u32).map(|i| square_to_uniform_sphere(rng.get2(2 * i + offset))).collect() };
    let (normals, wo, wi) = (dirs(0), dirs(1), dirs(2));
    let (u0, u1): (Vec<f32>, Vec<f32>) = (0..VERTICES as u32).map(|i| rng.get2(i + 3 * VERTICES as u32)).map(|[a, b]| (a, b)).unzip();
    let (normals_x8, wo_x8, wi_x8, u0_x8, u1_x8) = (lanes_of(&normals), lanes_of(&wo), lanes_of(&wi), floats_of(&u0), floats_of(&u1));
    let albedo = Vec3A::new(0.7, 0.5, 0.3);
    let (bsdf, lambertian) = (Bsdf::lambertian(albedo), LambertianX8 { albedo: Vec3x8::splat(albedo) });

    let mut group = c.benchmark_group("shading");
    group.throughput(Throughput::Elements(VERTICES as u64));
    group.bench_function("frame + to_local, scalar", |b| {
        b.iter(|| normals.iter().zip(&wo).map(|(&n, &w)| Frame::from_normal(n).to_local(w).z).sum::<f32>())
    });
    group.bench_function("frame + to_local, lanes", |b| {
        b.iter(|| normals_x8.iter().zip(&wo_x8).map(|(&n, &w)| FrameX8::from_normal(n).to_local(w).z).fold(f32x8::ZERO, |a, z| a + z))
    });
    group.bench_function("cosine direction, scalar", |b| {
        b.iter(|| u0.iter().zip(&u1).map(|(&a, &b)| square_to_cosine_hemisphere([a, b]).z).sum::<f32>())
    });
    group.bench_function("cosine direction, lanes", |b| {
        b.iter(|| u0_x8.iter().zip(&u1_x8).map(|(&a, &b)| fastpt::sampling::square_to_cosine_hemisphere_x8([a, b]).z).fold(f32x8::ZERO, |s, z| s + z))
    });
    group.bench_function("lambertian eval + pdf, scalar", |b| {
        b.iter(|| wo.iter().zip(&wi).map(|(&o, &i)| bsdf.eval(o, i).x + bsdf.pdf(o, i)).sum::<f32>())
    });
    group.bench_function("lambertian eval + pdf, lanes", |b| {
        b.iter(|| wo_x8.iter().zip(&wi_x8).map(|(&o, &i)| lambertian.eval_pdf(o, i)).fold(f32x8::ZERO, |s, (f, p)| s + f.x + p))
    });
    group.bench_function("lambertian sample, scalar", |b| {
        b.iter(|| wo.iter().zip(u0.iter().zip(&u1)).filter_map(|(&o, (&a, &b))| bsdf.sample(o, 0.0, [a, b])).map(|s| s.pdf.value()).sum::<f32>())
    });
    group.bench_function("lambertian sample, lanes", |b| {
        b.iter(|| wo_x8.iter().zip(u0_x8.iter().zip(&u1_x8)).map(|(&o, (&a, &b))| lambertian.sample(o, [a, b]).pdf).fold(f32x8::ZERO, |s, p| s + p))
    });
    let points: Vec<ErrPoint> = wo.iter().zip(&wi).map(|(&a, &b)| ErrPoint::from_barycentric(a * 100.0, b * 100.0, a + b, 0.2, 0.3, 0.5)).collect();
    let points_x8: Vec<ErrPointX8> = wo_x8
        .iter()
        .zip(&wi_x8)
        .map(|(&a, &b)| {
            let (s100, b0, b1, b2) = (f32x8::splat(100.0), f32x8::splat(0.2), f32x8::splat(0.3), f32x8::splat(0.5));
            ErrPointX8::from_barycentric(a.scale(s100), b.scale(s100), a + b, b0, b1, b2)
        })
        .collect();
    group.bench_function("ray origins, scalar", |b| b.iter(|| points.iter().zip(&normals).map(|(p, &n)| p.origins(n).towards(n).x).sum::<f32>()));
    group.bench_function("ray origins, lanes", |b| {
        b.iter(|| points_x8.iter().zip(&normals_x8).map(|(p, &n)| p.origins(n).towards(n).x).fold(f32x8::ZERO, |s, x| s + x))
    });

    // Hit reconstruction reads the scene: the displaced sphere's smooth normals, random hits.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/displaced-sphere/displaced-sphere.obj");
    let scene = Scene::compile(&fastpt::scene::load(&path).unwrap(), &ExtraLights::default(), Default::default());
    let triangles = scene.triangles.len() as f32;
    let hits: Vec<Hit> = (0..VERTICES as u32)
        .map(|i| {
            let [a, b] = rng.get2(i + 5 * VERTICES as u32);
            Hit { t: 1.0, prim: ((a * triangles) as u32).min(scene.triangles.len() as u32 - 1), u: 0.5 * b, v: 0.5 * (1.0 - b) }
        })
        .collect();
    group.bench_function("hit reconstruction, scalar", |b| {
        b.iter(|| hits.iter().zip(&wo).map(|(h, &w)| scene.interaction(black_box(h), w).ns.z).sum::<f32>())
    });
    group.bench_function("hit reconstruction, lanes", |b| {
        b.iter(|| {
            hits.chunks(LANES)
                .zip(&wo_x8)
                .map(|(h, &w)| scene.interactions_x8(black_box(h.try_into().unwrap()), w).ns.z)
                .fold(f32x8::ZERO, |s, z| s + z)
        })
    });
    group.finish();
}

criterion_group!(benches, shading);
criterion_main!(benches);
