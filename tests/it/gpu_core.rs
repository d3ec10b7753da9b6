//! The compute core: device, tensors, allocator accounting, bindings.

use davggt::gpu::{DType, Tensor};

use crate::common;

#[test]
fn upload_download_roundtrip_and_views() {
    let Some(gpu) = common::gpu() else { return };
    let data = common::rand_vec(1001, 1);
    let t = Tensor::from_f32(&gpu, &data, &[7, 143]).unwrap();
    assert_eq!(t.to_vec(&gpu).unwrap(), data);
    let v = t.narrow0(3, 2).unwrap();
    assert_eq!(v.to_vec(&gpu).unwrap(), data[3 * 143..5 * 143].to_vec());
    let b = v.bind(&gpu).unwrap();
    assert_eq!(b.byte_offset % gpu.limits.storage_offset_alignment, 0);
    assert_eq!(b.byte_offset / 4 + b.elem_shift as u64, 3 * 143);
    if gpu.has_f16() {
        let h = Tensor::from_f32_as_f16(&gpu, &data, &[1001]).unwrap();
        assert_eq!(h.dtype(), DType::F16);
        let back = h.to_vec(&gpu).unwrap();
        for (a, b) in back.iter().zip(&data) {
            assert_eq!(*a, half::f16::from_f32(*b).to_f32());
        }
    }
}

#[test]
fn allocator_reuses_and_returns_buffers() {
    let Some(gpu) = common::gpu() else { return };
    let before = gpu.memory();
    {
        let _a = Tensor::empty(&gpu, &[1000], DType::F32).unwrap();
        let _b = Tensor::empty(&gpu, &[1000], DType::F32).unwrap();
        assert_eq!(gpu.memory().live_buffers, before.live_buffers + 2);
    }
    assert_eq!(
        gpu.memory().live_buffers,
        before.live_buffers,
        "buffers returned on drop"
    );
    assert_eq!(gpu.memory().live_bytes, before.live_bytes);
    let allocs = gpu.memory().allocations;
    let _c = Tensor::empty(&gpu, &[990], DType::F32).unwrap();
    assert_eq!(
        gpu.memory().allocations,
        allocs,
        "a same-class request reuses a pooled buffer"
    );
    assert!(gpu.memory().peak_live_bytes >= 2 * 4000);
}

#[test]
fn oversized_buffer_is_a_clear_error() {
    let Some(gpu) = common::gpu() else { return };
    let n = (gpu.limits.max_buffer_size / 4 + 16) as usize;
    let err = Tensor::empty(&gpu, &[n], DType::F32)
        .unwrap_err()
        .to_string();
    assert!(err.contains("max_buffer_size"), "{err}");
}

#[test]
fn binding_over_the_limit_is_refused() {
    let Some(gpu) = common::gpu_with(davggt::GpuOptions {
        max_binding_override: Some(1 << 16),
        ..Default::default()
    }) else {
        return;
    };
    let t = Tensor::empty(&gpu, &[1 << 15], DType::F32).unwrap();
    assert!(t.bind(&gpu).is_err());
    assert!(t.bind_elems(&gpu, 0, 1000).is_ok());
}

/// A memory budget: allocations past it fail with an error that names the budget, idle pooled
/// buffers are freed before giving up, and freeing a tensor makes room again.
#[test]
fn memory_budget_is_enforced_with_a_clear_error() {
    let Some(gpu) = common::gpu_with(davggt::GpuOptions {
        memory_budget: Some(1 << 20),
        ..Default::default()
    }) else {
        return;
    };
    assert_eq!(gpu.alloc.budget(), Some(1 << 20));
    let quarter = vec![0.5f32; (1 << 18) / 4]; // 256 KiB
    let a = Tensor::from_f32(&gpu, &quarter, &[quarter.len()]).unwrap();
    let b = Tensor::from_f32(&gpu, &quarter, &[quarter.len()]).unwrap();
    let c = Tensor::from_f32(&gpu, &quarter, &[quarter.len()]).unwrap();
    let half = vec![0.5f32; (1 << 19) / 4]; // 512 KiB: 768 KiB are live
    let err = Tensor::from_f32(&gpu, &half, &[half.len()]).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("out of GPU memory") && msg.contains("1048576"),
        "{msg}"
    );
    drop(a);
    drop(b);
    // 256 KiB live and 512 KiB pooled: the pool is freed so the new 512 KiB class fits.
    let d = Tensor::from_f32(&gpu, &half, &[half.len()]).unwrap();
    assert!(gpu.memory().device_bytes <= 1 << 20);
    // Readback staging is host memory on discrete GPUs: outside the budget.
    assert_eq!(d.to_vec(&gpu).unwrap()[7], 0.5);
    drop(c);
    gpu.alloc.set_budget(None);
    assert!(Tensor::from_f32(&gpu, &vec![0.0; 1 << 19], &[1 << 19]).is_ok());
}

#[test]
fn byte_sizes_parse() {
    use davggt::gpu::parse_bytes;
    assert_eq!(parse_bytes("8000000000"), Ok(8_000_000_000));
    assert_eq!(parse_bytes("6GiB"), Ok(6 << 30));
    assert_eq!(parse_bytes("1.5 gib"), Ok(3 << 29));
    assert_eq!(parse_bytes("512M"), Ok(512_000_000));
    assert!(parse_bytes("six").is_err());
    assert!(parse_bytes("6 parsecs").is_err());
}
