//! Kinematics speed: forward kinematics, the Jacobian, and IK over 1000 random reachable targets
//! from a cold start (the home pose).

use armsight::robot::{IkOptions, Kinematics, RobotDescription};
use criterion::{Criterion, criterion_main};
use nalgebra::{Point3, Vector3};
use std::hint::black_box;

fn targets(k: &Kinematics, n: usize) -> Vec<Point3<f64>> {
    let mut state = 12345u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let limits = k.limits();
    (0..n)
        .map(|_| {
            let q: Vec<f64> = limits
                .iter()
                .map(|&(lo, hi)| lo + (hi - lo) * next())
                .collect();
            k.end_effector(&q)
        })
        .collect()
}

fn kinematics(c: &mut Criterion) {
    let k = Kinematics::new(&RobotDescription::default_robot());
    let q = [0.3, -0.4, 0.7, 1.1];
    c.bench_function("fk_all_frames", |b| b.iter(|| k.forward(black_box(&q))));
    let mut columns = vec![Vector3::zeros(); 4];
    c.bench_function("end_effector_and_jacobian", |b| {
        b.iter(|| k.point_and_jacobian(black_box(&q), k.end_effector_point(), &mut columns))
    });
    let goals = targets(&k, 1000);
    let mut group = c.benchmark_group("ik");
    group.throughput(criterion::Throughput::Elements(goals.len() as u64));
    // The default tolerance (1e-9 m), and the bar (1e-6 m).
    for (name, tolerance) in [
        (
            "1000_random_reachable_cold_start",
            IkOptions::default().tolerance,
        ),
        ("1000_random_reachable_cold_start_tol_1e-6", 1e-6),
    ] {
        let options = IkOptions {
            tolerance,
            ..IkOptions::default()
        };
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut converged = 0;
                for g in &goals {
                    converged += k.solve_ik(black_box(g), &[0.0; 4], &options).converged as usize;
                }
                assert_eq!(converged, goals.len());
            })
        });
    }
    group.finish();
}

/// Criterion's group, in a module of its own: its macro writes an undocumented public function.
mod group {
    criterion::criterion_group!(benches, super::kinematics);
}
criterion_main!(group::benches);
