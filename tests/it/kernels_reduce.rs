//! mean1, l2_normalize and gram on the GPU against their CPU twins, on odd shapes, on split
//! bindings, and the similarity at d = 1024, N = 3000.

use davggt::GpuOptions;
use davggt::gpu::kernels::reduce;
use davggt::ops::Backend;
use davggt::ops::cpu::{Cpu, CpuTensor};
use davggt::partition::{self, Descriptors, Similarity};

use crate::common;

fn cpu_run(
    f: impl Fn(&Cpu, &CpuTensor) -> davggt::ops::Result<CpuTensor>,
    data: &[f32],
    shape: &[usize],
) -> Vec<f32> {
    let x = Cpu.upload(data, shape).unwrap();
    Cpu.download(&f(&Cpu, &x).unwrap()).unwrap()
}

#[test]
fn mean1_matches_cpu_on_odd_shapes() {
    let Some(gpu) = common::gpu() else { return };
    for (i, shape) in [[1, 1, 1], [3, 7, 5], [2, 37, 129], [5, 1, 33], [1, 300, 1]]
        .iter()
        .enumerate()
    {
        let data = common::rand_vec(shape.iter().product(), 10 + i as u64);
        let want = cpu_run(|b, x| b.mean1(x), &data, shape);
        let x = gpu.upload(&data, shape).unwrap();
        let y = gpu.mean1(&x).unwrap();
        assert_eq!(y.shape(), &[shape[0], shape[2]]);
        common::assert_close(
            &format!("mean1 {shape:?}"),
            &gpu.download(&y).unwrap(),
            &want,
            1e-6,
            1e-5,
        );
    }
    let bad = gpu.upload(&[1.0; 6], &[2, 3]).unwrap();
    assert!(gpu.mean1(&bad).is_err());
}

#[test]
fn l2_normalize_matches_cpu_on_odd_shapes() {
    let Some(gpu) = common::gpu() else { return };
    for (i, shape) in [
        vec![1, 1],
        vec![7, 13],
        vec![3, 1025],
        vec![1, 64],
        vec![2, 3, 5],
    ]
    .iter()
    .enumerate()
    {
        let mut data = common::rand_vec(shape.iter().product(), 20 + i as u64);
        if i == 1 {
            // A zero row: F.normalize divides by the 1e-12 floor and returns zeros.
            data[..13].fill(0.0);
        }
        let want = cpu_run(|b, x| b.l2_normalize(x), &data, shape);
        let x = gpu.upload(&data, shape).unwrap();
        let y = gpu.l2_normalize(&x).unwrap();
        common::assert_close(
            &format!("l2 {shape:?}"),
            &gpu.download(&y).unwrap(),
            &want,
            1e-6,
            1e-5,
        );
    }
}

#[test]
fn gram_matches_cpu_on_odd_shapes() {
    let Some(gpu) = common::gpu() else { return };
    for (i, &(n, d)) in [(1, 1), (1, 7), (5, 3), (129, 17), (130, 1024), (17, 1023)]
        .iter()
        .enumerate()
    {
        let data = common::rand_vec(n * d, 30 + i as u64);
        let want = cpu_run(|b, x| b.gram(x), &data, &[n, d]);
        let x = gpu.upload(&data, &[n, d]).unwrap();
        let y = gpu.gram(&x).unwrap();
        assert_eq!(y.shape(), &[n, n]);
        let tol = 1e-5 * (d as f32).sqrt();
        common::assert_close(
            &format!("gram {n}x{d}"),
            &gpu.download(&y).unwrap(),
            &want,
            tol,
            1e-5,
        );
    }
}

/// Bindings capped at 64 KiB force every launcher onto its split paths (frames, rows and row
/// blocks of several bindings).
#[test]
fn reductions_split_over_small_bindings() {
    let Some(gpu) = common::gpu_with(GpuOptions {
        max_binding_override: Some(64 << 10),
        ..Default::default()
    }) else {
        return;
    };
    let shape = [9, 301, 41]; // 111 k values: several frames per binding, 4 bindings
    let data = common::rand_vec(shape.iter().product(), 40);
    let want = cpu_run(|b, x| b.mean1(x), &data, &shape);
    let got = gpu
        .download(&gpu.mean1(&gpu.upload(&data, &shape).unwrap()).unwrap())
        .unwrap();
    common::assert_close("mean1 split", &got, &want, 1e-6, 1e-5);

    let (n, d) = (300, 77); // 23 k values of x, a 90 k-value output
    let data = common::rand_vec(n * d, 41);
    let want = cpu_run(|b, x| b.l2_normalize(x), &data, &[n, d]);
    let x = gpu.upload(&data, &[n, d]).unwrap();
    let got = gpu.download(&gpu.l2_normalize(&x).unwrap()).unwrap();
    common::assert_close("l2 split", &got, &want, 1e-6, 1e-5);
    let want = cpu_run(|b, x| b.gram(x), &data, &[n, d]);
    let got = gpu.download(&gpu.gram(&x).unwrap()).unwrap();
    common::assert_close("gram split", &got, &want, 1e-4, 1e-5);

    // A block of columns that starts mid-matrix.
    let out = davggt::Tensor::empty(&gpu, &[7, 101], davggt::gpu::DType::F32).unwrap();
    reduce::gram_block(&gpu, &x, 13, 7, 199, 101, &out).unwrap();
    let got = gpu.download(&out).unwrap();
    let want: Vec<f32> = (0..7)
        .flat_map(|i| (0..101).map(move |j| (i, j)))
        .map(|(i, j)| {
            let (a, b) = (
                &data[(13 + i) * d..(14 + i) * d],
                &data[(199 + j) * d..(200 + j) * d],
            );
            a.iter()
                .zip(b)
                .map(|(p, q)| (*p as f64) * (*q as f64))
                .sum::<f64>() as f32
        })
        .collect();
    common::assert_close("gram block", &got, &want, 1e-4, 1e-5);
}

/// N = 3000 at d = 1024: 256 vec4 trips per invocation, a 36 MB result streamed to the host in
/// row blocks of the upper triangle; checked against the float64 host similarity everywhere (the
/// last rows and columns are where a truncated loop or a wrong block offset would show).
#[test]
fn similarity_n3000_d1024_matches_host() {
    let Some(gpu) = common::gpu() else { return };
    let (n, d) = (3000, 1024);
    let raw = common::rand_vec(n * d, 50);
    // A shared component keeps similarities away from zero, like DINO descriptors.
    let raw: Vec<f32> = raw
        .iter()
        .enumerate()
        .map(|(i, v)| v + 0.3 * ((i % d) as f32 / d as f32))
        .collect();
    let desc = Descriptors::new(raw, n, d).unwrap();
    let host = Similarity::from_descriptors(desc.clone());
    let s = partition::similarity_host(&gpu, &desc).unwrap();
    common::assert_close("similarity 3000x1024", &s, host.matrix(), 2e-6, 1e-5);
}
