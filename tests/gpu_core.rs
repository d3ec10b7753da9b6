//! The compute core: device, tensors, allocator accounting, bindings.
mod common;

use davggt::gpu::{DType, Tensor};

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
