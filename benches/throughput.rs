//! Rays/s (closest hit, occlusion, camera rays) and samples/s on the Cornell box and the
//! large scene, per backend. `cargo bench` to run; these are measurements, never tests.

use clap::Parser;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fastpt::accel::{self, BackendKind, BuildOptions, Coherence};
use fastpt::bench::{camera_rays, incoherent_rays, intersect_all, occluded_all, shadow_segments};
use fastpt::cli::{prepare, Cli};
use fastpt::integrator::render;
use std::path::Path;

const SCENES: [&str; 2] = ["cornell-box/cornell-box.obj", "displaced-sphere/displaced-sphere.obj"];

fn backends() -> Vec<BackendKind> {
    let mut kinds = vec![BackendKind::Bvh];
    if cfg!(feature = "embree") {
        kinds.push(BackendKind::Embree);
    }
    kinds
}

fn throughput(c: &mut Criterion) {
    for rel in SCENES {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(rel);
        let name = rel.split('/').next().unwrap();
        let args = ["fastpt", path.to_str().unwrap(), "--width", "256", "--height", "256", "--spp", "4", "--quiet"];
        let options = Cli::try_parse_from(args).unwrap().render;
        let desc = fastpt::scene::load(&path).unwrap();
        let job = prepare(&options, &desc).unwrap();
        let incoherent = incoherent_rays(&job.scene, 1 << 18, 1);
        let camera = camera_rays(&job.camera);
        for kind in backends() {
            let backend = accel::build(kind, &job.scene.mesh(), BuildOptions::default()).unwrap();
            let hits = intersect_all(backend.as_ref(), &incoherent, Coherence::Incoherent);
            let shadows = shadow_segments(&incoherent, &hits);
            let mut group = c.benchmark_group(format!("{name}/{kind:?}"));
            group.sample_size(10);
            group.throughput(Throughput::Elements(incoherent.len() as u64));
            group.bench_function("closest-hit incoherent", |b| b.iter(|| intersect_all(backend.as_ref(), &incoherent, Coherence::Incoherent)));
            group.bench_function("occlusion incoherent", |b| b.iter(|| occluded_all(backend.as_ref(), &shadows)));
            group.throughput(Throughput::Elements(camera.len() as u64));
            group.bench_function("closest-hit camera", |b| b.iter(|| intersect_all(backend.as_ref(), &camera, Coherence::Coherent)));
            let samples = job.camera.width as u64 * job.camera.height as u64 * job.settings.spp as u64;
            group.throughput(Throughput::Elements(samples));
            group.bench_function("render samples", |b| b.iter(|| render(&job.scene, &job.camera, backend.as_ref(), &job.settings, &|_| {}).unwrap()));
            group.finish();
        }
    }
}

criterion_group!(benches, throughput);
criterion_main!(benches);
