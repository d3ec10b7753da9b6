// Reductions for the partitioner: token mean (mean1), row L2 normalisation (l2_normalize) and
// the Gram matrix x·xᵀ of descriptors (gram), all f32.
//
// gram follows the rows-per-lane design that suits lavapipe (wgpu-lavapipe.md §3.1): no workgroup
// memory, each lane owns 16 rows, each workgroup a block of 16 columns chosen from workgroup_id
// only, so the column loads are at uniform addresses. A dispatch covers one k range of at most
// 64k values (16k loop trips), far below Mesa 22.3's 65,535-iteration cap; the launcher splits
// longer reductions and accumulates.
//
// This file is generated unrolled (16×16 accumulators per lane); the loads of row r and the 16
// dots that use it are written out so each a_r is live only briefly.

struct GramParams {
    rows: u32,      // output rows in this launch
    cols: u32,      // output columns in this launch
    d: u32,         // row length of x
    ldc: u32,       // row stride of the output
    a_shift: u32,   // element shift of the A (rows) binding
    b_shift: u32,   // element shift of the B (columns) binding
    c_shift: u32,   // element shift of the output binding
    k0: u32,        // k range of this launch
    k1: u32,
    accumulate: u32, // 1: add to the output instead of overwriting it
    col_groups: u32, // workgroups along the columns (linear workgroup index → tile)
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> ga: array<f32>;
@group(0) @binding(1) var<storage, read> gb: array<f32>;
@group(0) @binding(2) var<storage, read_write> gc: array<f32>;
@group(0) @binding(3) var<uniform> gp: GramParams;

@compute @workgroup_size(8)
fn gram(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lane: u32) {
    let g = wid.x + wid.y * nwg.x;
    let col_base = (g % gp.col_groups) * 16u;
    let row_base = (g / gp.col_groups) * 128u + lane * 16u;
    if (row_base >= gp.rows || col_base >= gp.cols) { return; }
    let ra0 = gp.a_shift + min(row_base + 0u, gp.rows - 1u) * gp.d;
    let ra1 = gp.a_shift + min(row_base + 1u, gp.rows - 1u) * gp.d;
    let ra2 = gp.a_shift + min(row_base + 2u, gp.rows - 1u) * gp.d;
    let ra3 = gp.a_shift + min(row_base + 3u, gp.rows - 1u) * gp.d;
    let ra4 = gp.a_shift + min(row_base + 4u, gp.rows - 1u) * gp.d;
    let ra5 = gp.a_shift + min(row_base + 5u, gp.rows - 1u) * gp.d;
    let ra6 = gp.a_shift + min(row_base + 6u, gp.rows - 1u) * gp.d;
    let ra7 = gp.a_shift + min(row_base + 7u, gp.rows - 1u) * gp.d;
    let ra8 = gp.a_shift + min(row_base + 8u, gp.rows - 1u) * gp.d;
    let ra9 = gp.a_shift + min(row_base + 9u, gp.rows - 1u) * gp.d;
    let ra10 = gp.a_shift + min(row_base + 10u, gp.rows - 1u) * gp.d;
    let ra11 = gp.a_shift + min(row_base + 11u, gp.rows - 1u) * gp.d;
    let ra12 = gp.a_shift + min(row_base + 12u, gp.rows - 1u) * gp.d;
    let ra13 = gp.a_shift + min(row_base + 13u, gp.rows - 1u) * gp.d;
    let ra14 = gp.a_shift + min(row_base + 14u, gp.rows - 1u) * gp.d;
    let ra15 = gp.a_shift + min(row_base + 15u, gp.rows - 1u) * gp.d;
    let rb0 = gp.b_shift + min(col_base + 0u, gp.cols - 1u) * gp.d;
    let rb1 = gp.b_shift + min(col_base + 1u, gp.cols - 1u) * gp.d;
    let rb2 = gp.b_shift + min(col_base + 2u, gp.cols - 1u) * gp.d;
    let rb3 = gp.b_shift + min(col_base + 3u, gp.cols - 1u) * gp.d;
    let rb4 = gp.b_shift + min(col_base + 4u, gp.cols - 1u) * gp.d;
    let rb5 = gp.b_shift + min(col_base + 5u, gp.cols - 1u) * gp.d;
    let rb6 = gp.b_shift + min(col_base + 6u, gp.cols - 1u) * gp.d;
    let rb7 = gp.b_shift + min(col_base + 7u, gp.cols - 1u) * gp.d;
    let rb8 = gp.b_shift + min(col_base + 8u, gp.cols - 1u) * gp.d;
    let rb9 = gp.b_shift + min(col_base + 9u, gp.cols - 1u) * gp.d;
    let rb10 = gp.b_shift + min(col_base + 10u, gp.cols - 1u) * gp.d;
    let rb11 = gp.b_shift + min(col_base + 11u, gp.cols - 1u) * gp.d;
    let rb12 = gp.b_shift + min(col_base + 12u, gp.cols - 1u) * gp.d;
    let rb13 = gp.b_shift + min(col_base + 13u, gp.cols - 1u) * gp.d;
    let rb14 = gp.b_shift + min(col_base + 14u, gp.cols - 1u) * gp.d;
    let rb15 = gp.b_shift + min(col_base + 15u, gp.cols - 1u) * gp.d;
    var c0_0 = 0.0; var c0_1 = 0.0; var c0_2 = 0.0; var c0_3 = 0.0; var c0_4 = 0.0; var c0_5 = 0.0; var c0_6 = 0.0; var c0_7 = 0.0; var c0_8 = 0.0; var c0_9 = 0.0; var c0_10 = 0.0; var c0_11 = 0.0; var c0_12 = 0.0; var c0_13 = 0.0; var c0_14 = 0.0; var c0_15 = 0.0;
    var c1_0 = 0.0; var c1_1 = 0.0; var c1_2 = 0.0; var c1_3 = 0.0; var c1_4 = 0.0; var c1_5 = 0.0; var c1_6 = 0.0; var c1_7 = 0.0; var c1_8 = 0.0; var c1_9 = 0.0; var c1_10 = 0.0; var c1_11 = 0.0; var c1_12 = 0.0; var c1_13 = 0.0; var c1_14 = 0.0; var c1_15 = 0.0;
    var c2_0 = 0.0; var c2_1 = 0.0; var c2_2 = 0.0; var c2_3 = 0.0; var c2_4 = 0.0; var c2_5 = 0.0; var c2_6 = 0.0; var c2_7 = 0.0; var c2_8 = 0.0; var c2_9 = 0.0; var c2_10 = 0.0; var c2_11 = 0.0; var c2_12 = 0.0; var c2_13 = 0.0; var c2_14 = 0.0; var c2_15 = 0.0;
    var c3_0 = 0.0; var c3_1 = 0.0; var c3_2 = 0.0; var c3_3 = 0.0; var c3_4 = 0.0; var c3_5 = 0.0; var c3_6 = 0.0; var c3_7 = 0.0; var c3_8 = 0.0; var c3_9 = 0.0; var c3_10 = 0.0; var c3_11 = 0.0; var c3_12 = 0.0; var c3_13 = 0.0; var c3_14 = 0.0; var c3_15 = 0.0;
    var c4_0 = 0.0; var c4_1 = 0.0; var c4_2 = 0.0; var c4_3 = 0.0; var c4_4 = 0.0; var c4_5 = 0.0; var c4_6 = 0.0; var c4_7 = 0.0; var c4_8 = 0.0; var c4_9 = 0.0; var c4_10 = 0.0; var c4_11 = 0.0; var c4_12 = 0.0; var c4_13 = 0.0; var c4_14 = 0.0; var c4_15 = 0.0;
    var c5_0 = 0.0; var c5_1 = 0.0; var c5_2 = 0.0; var c5_3 = 0.0; var c5_4 = 0.0; var c5_5 = 0.0; var c5_6 = 0.0; var c5_7 = 0.0; var c5_8 = 0.0; var c5_9 = 0.0; var c5_10 = 0.0; var c5_11 = 0.0; var c5_12 = 0.0; var c5_13 = 0.0; var c5_14 = 0.0; var c5_15 = 0.0;
    var c6_0 = 0.0; var c6_1 = 0.0; var c6_2 = 0.0; var c6_3 = 0.0; var c6_4 = 0.0; var c6_5 = 0.0; var c6_6 = 0.0; var c6_7 = 0.0; var c6_8 = 0.0; var c6_9 = 0.0; var c6_10 = 0.0; var c6_11 = 0.0; var c6_12 = 0.0; var c6_13 = 0.0; var c6_14 = 0.0; var c6_15 = 0.0;
    var c7_0 = 0.0; var c7_1 = 0.0; var c7_2 = 0.0; var c7_3 = 0.0; var c7_4 = 0.0; var c7_5 = 0.0; var c7_6 = 0.0; var c7_7 = 0.0; var c7_8 = 0.0; var c7_9 = 0.0; var c7_10 = 0.0; var c7_11 = 0.0; var c7_12 = 0.0; var c7_13 = 0.0; var c7_14 = 0.0; var c7_15 = 0.0;
    var c8_0 = 0.0; var c8_1 = 0.0; var c8_2 = 0.0; var c8_3 = 0.0; var c8_4 = 0.0; var c8_5 = 0.0; var c8_6 = 0.0; var c8_7 = 0.0; var c8_8 = 0.0; var c8_9 = 0.0; var c8_10 = 0.0; var c8_11 = 0.0; var c8_12 = 0.0; var c8_13 = 0.0; var c8_14 = 0.0; var c8_15 = 0.0;
    var c9_0 = 0.0; var c9_1 = 0.0; var c9_2 = 0.0; var c9_3 = 0.0; var c9_4 = 0.0; var c9_5 = 0.0; var c9_6 = 0.0; var c9_7 = 0.0; var c9_8 = 0.0; var c9_9 = 0.0; var c9_10 = 0.0; var c9_11 = 0.0; var c9_12 = 0.0; var c9_13 = 0.0; var c9_14 = 0.0; var c9_15 = 0.0;
    var c10_0 = 0.0; var c10_1 = 0.0; var c10_2 = 0.0; var c10_3 = 0.0; var c10_4 = 0.0; var c10_5 = 0.0; var c10_6 = 0.0; var c10_7 = 0.0; var c10_8 = 0.0; var c10_9 = 0.0; var c10_10 = 0.0; var c10_11 = 0.0; var c10_12 = 0.0; var c10_13 = 0.0; var c10_14 = 0.0; var c10_15 = 0.0;
    var c11_0 = 0.0; var c11_1 = 0.0; var c11_2 = 0.0; var c11_3 = 0.0; var c11_4 = 0.0; var c11_5 = 0.0; var c11_6 = 0.0; var c11_7 = 0.0; var c11_8 = 0.0; var c11_9 = 0.0; var c11_10 = 0.0; var c11_11 = 0.0; var c11_12 = 0.0; var c11_13 = 0.0; var c11_14 = 0.0; var c11_15 = 0.0;
    var c12_0 = 0.0; var c12_1 = 0.0; var c12_2 = 0.0; var c12_3 = 0.0; var c12_4 = 0.0; var c12_5 = 0.0; var c12_6 = 0.0; var c12_7 = 0.0; var c12_8 = 0.0; var c12_9 = 0.0; var c12_10 = 0.0; var c12_11 = 0.0; var c12_12 = 0.0; var c12_13 = 0.0; var c12_14 = 0.0; var c12_15 = 0.0;
    var c13_0 = 0.0; var c13_1 = 0.0; var c13_2 = 0.0; var c13_3 = 0.0; var c13_4 = 0.0; var c13_5 = 0.0; var c13_6 = 0.0; var c13_7 = 0.0; var c13_8 = 0.0; var c13_9 = 0.0; var c13_10 = 0.0; var c13_11 = 0.0; var c13_12 = 0.0; var c13_13 = 0.0; var c13_14 = 0.0; var c13_15 = 0.0;
    var c14_0 = 0.0; var c14_1 = 0.0; var c14_2 = 0.0; var c14_3 = 0.0; var c14_4 = 0.0; var c14_5 = 0.0; var c14_6 = 0.0; var c14_7 = 0.0; var c14_8 = 0.0; var c14_9 = 0.0; var c14_10 = 0.0; var c14_11 = 0.0; var c14_12 = 0.0; var c14_13 = 0.0; var c14_14 = 0.0; var c14_15 = 0.0;
    var c15_0 = 0.0; var c15_1 = 0.0; var c15_2 = 0.0; var c15_3 = 0.0; var c15_4 = 0.0; var c15_5 = 0.0; var c15_6 = 0.0; var c15_7 = 0.0; var c15_8 = 0.0; var c15_9 = 0.0; var c15_10 = 0.0; var c15_11 = 0.0; var c15_12 = 0.0; var c15_13 = 0.0; var c15_14 = 0.0; var c15_15 = 0.0;
    let k4 = gp.k0 + ((gp.k1 - gp.k0) / 4u) * 4u;
    for (var k = gp.k0; k < k4; k += 4u) {
        let b0 = vec4<f32>(gb[rb0 + k], gb[rb0 + k + 1u], gb[rb0 + k + 2u], gb[rb0 + k + 3u]);
        let b1 = vec4<f32>(gb[rb1 + k], gb[rb1 + k + 1u], gb[rb1 + k + 2u], gb[rb1 + k + 3u]);
        let b2 = vec4<f32>(gb[rb2 + k], gb[rb2 + k + 1u], gb[rb2 + k + 2u], gb[rb2 + k + 3u]);
        let b3 = vec4<f32>(gb[rb3 + k], gb[rb3 + k + 1u], gb[rb3 + k + 2u], gb[rb3 + k + 3u]);
        let b4 = vec4<f32>(gb[rb4 + k], gb[rb4 + k + 1u], gb[rb4 + k + 2u], gb[rb4 + k + 3u]);
        let b5 = vec4<f32>(gb[rb5 + k], gb[rb5 + k + 1u], gb[rb5 + k + 2u], gb[rb5 + k + 3u]);
        let b6 = vec4<f32>(gb[rb6 + k], gb[rb6 + k + 1u], gb[rb6 + k + 2u], gb[rb6 + k + 3u]);
        let b7 = vec4<f32>(gb[rb7 + k], gb[rb7 + k + 1u], gb[rb7 + k + 2u], gb[rb7 + k + 3u]);
        let b8 = vec4<f32>(gb[rb8 + k], gb[rb8 + k + 1u], gb[rb8 + k + 2u], gb[rb8 + k + 3u]);
        let b9 = vec4<f32>(gb[rb9 + k], gb[rb9 + k + 1u], gb[rb9 + k + 2u], gb[rb9 + k + 3u]);
        let b10 = vec4<f32>(gb[rb10 + k], gb[rb10 + k + 1u], gb[rb10 + k + 2u], gb[rb10 + k + 3u]);
        let b11 = vec4<f32>(gb[rb11 + k], gb[rb11 + k + 1u], gb[rb11 + k + 2u], gb[rb11 + k + 3u]);
        let b12 = vec4<f32>(gb[rb12 + k], gb[rb12 + k + 1u], gb[rb12 + k + 2u], gb[rb12 + k + 3u]);
        let b13 = vec4<f32>(gb[rb13 + k], gb[rb13 + k + 1u], gb[rb13 + k + 2u], gb[rb13 + k + 3u]);
        let b14 = vec4<f32>(gb[rb14 + k], gb[rb14 + k + 1u], gb[rb14 + k + 2u], gb[rb14 + k + 3u]);
        let b15 = vec4<f32>(gb[rb15 + k], gb[rb15 + k + 1u], gb[rb15 + k + 2u], gb[rb15 + k + 3u]);
        {
            let a = vec4<f32>(ga[ra0 + k], ga[ra0 + k + 1u], ga[ra0 + k + 2u], ga[ra0 + k + 3u]);
            c0_0 += dot(a, b0); c0_1 += dot(a, b1); c0_2 += dot(a, b2); c0_3 += dot(a, b3); c0_4 += dot(a, b4); c0_5 += dot(a, b5); c0_6 += dot(a, b6); c0_7 += dot(a, b7); c0_8 += dot(a, b8); c0_9 += dot(a, b9); c0_10 += dot(a, b10); c0_11 += dot(a, b11); c0_12 += dot(a, b12); c0_13 += dot(a, b13); c0_14 += dot(a, b14); c0_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra1 + k], ga[ra1 + k + 1u], ga[ra1 + k + 2u], ga[ra1 + k + 3u]);
            c1_0 += dot(a, b0); c1_1 += dot(a, b1); c1_2 += dot(a, b2); c1_3 += dot(a, b3); c1_4 += dot(a, b4); c1_5 += dot(a, b5); c1_6 += dot(a, b6); c1_7 += dot(a, b7); c1_8 += dot(a, b8); c1_9 += dot(a, b9); c1_10 += dot(a, b10); c1_11 += dot(a, b11); c1_12 += dot(a, b12); c1_13 += dot(a, b13); c1_14 += dot(a, b14); c1_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra2 + k], ga[ra2 + k + 1u], ga[ra2 + k + 2u], ga[ra2 + k + 3u]);
            c2_0 += dot(a, b0); c2_1 += dot(a, b1); c2_2 += dot(a, b2); c2_3 += dot(a, b3); c2_4 += dot(a, b4); c2_5 += dot(a, b5); c2_6 += dot(a, b6); c2_7 += dot(a, b7); c2_8 += dot(a, b8); c2_9 += dot(a, b9); c2_10 += dot(a, b10); c2_11 += dot(a, b11); c2_12 += dot(a, b12); c2_13 += dot(a, b13); c2_14 += dot(a, b14); c2_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra3 + k], ga[ra3 + k + 1u], ga[ra3 + k + 2u], ga[ra3 + k + 3u]);
            c3_0 += dot(a, b0); c3_1 += dot(a, b1); c3_2 += dot(a, b2); c3_3 += dot(a, b3); c3_4 += dot(a, b4); c3_5 += dot(a, b5); c3_6 += dot(a, b6); c3_7 += dot(a, b7); c3_8 += dot(a, b8); c3_9 += dot(a, b9); c3_10 += dot(a, b10); c3_11 += dot(a, b11); c3_12 += dot(a, b12); c3_13 += dot(a, b13); c3_14 += dot(a, b14); c3_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra4 + k], ga[ra4 + k + 1u], ga[ra4 + k + 2u], ga[ra4 + k + 3u]);
            c4_0 += dot(a, b0); c4_1 += dot(a, b1); c4_2 += dot(a, b2); c4_3 += dot(a, b3); c4_4 += dot(a, b4); c4_5 += dot(a, b5); c4_6 += dot(a, b6); c4_7 += dot(a, b7); c4_8 += dot(a, b8); c4_9 += dot(a, b9); c4_10 += dot(a, b10); c4_11 += dot(a, b11); c4_12 += dot(a, b12); c4_13 += dot(a, b13); c4_14 += dot(a, b14); c4_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra5 + k], ga[ra5 + k + 1u], ga[ra5 + k + 2u], ga[ra5 + k + 3u]);
            c5_0 += dot(a, b0); c5_1 += dot(a, b1); c5_2 += dot(a, b2); c5_3 += dot(a, b3); c5_4 += dot(a, b4); c5_5 += dot(a, b5); c5_6 += dot(a, b6); c5_7 += dot(a, b7); c5_8 += dot(a, b8); c5_9 += dot(a, b9); c5_10 += dot(a, b10); c5_11 += dot(a, b11); c5_12 += dot(a, b12); c5_13 += dot(a, b13); c5_14 += dot(a, b14); c5_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra6 + k], ga[ra6 + k + 1u], ga[ra6 + k + 2u], ga[ra6 + k + 3u]);
            c6_0 += dot(a, b0); c6_1 += dot(a, b1); c6_2 += dot(a, b2); c6_3 += dot(a, b3); c6_4 += dot(a, b4); c6_5 += dot(a, b5); c6_6 += dot(a, b6); c6_7 += dot(a, b7); c6_8 += dot(a, b8); c6_9 += dot(a, b9); c6_10 += dot(a, b10); c6_11 += dot(a, b11); c6_12 += dot(a, b12); c6_13 += dot(a, b13); c6_14 += dot(a, b14); c6_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra7 + k], ga[ra7 + k + 1u], ga[ra7 + k + 2u], ga[ra7 + k + 3u]);
            c7_0 += dot(a, b0); c7_1 += dot(a, b1); c7_2 += dot(a, b2); c7_3 += dot(a, b3); c7_4 += dot(a, b4); c7_5 += dot(a, b5); c7_6 += dot(a, b6); c7_7 += dot(a, b7); c7_8 += dot(a, b8); c7_9 += dot(a, b9); c7_10 += dot(a, b10); c7_11 += dot(a, b11); c7_12 += dot(a, b12); c7_13 += dot(a, b13); c7_14 += dot(a, b14); c7_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra8 + k], ga[ra8 + k + 1u], ga[ra8 + k + 2u], ga[ra8 + k + 3u]);
            c8_0 += dot(a, b0); c8_1 += dot(a, b1); c8_2 += dot(a, b2); c8_3 += dot(a, b3); c8_4 += dot(a, b4); c8_5 += dot(a, b5); c8_6 += dot(a, b6); c8_7 += dot(a, b7); c8_8 += dot(a, b8); c8_9 += dot(a, b9); c8_10 += dot(a, b10); c8_11 += dot(a, b11); c8_12 += dot(a, b12); c8_13 += dot(a, b13); c8_14 += dot(a, b14); c8_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra9 + k], ga[ra9 + k + 1u], ga[ra9 + k + 2u], ga[ra9 + k + 3u]);
            c9_0 += dot(a, b0); c9_1 += dot(a, b1); c9_2 += dot(a, b2); c9_3 += dot(a, b3); c9_4 += dot(a, b4); c9_5 += dot(a, b5); c9_6 += dot(a, b6); c9_7 += dot(a, b7); c9_8 += dot(a, b8); c9_9 += dot(a, b9); c9_10 += dot(a, b10); c9_11 += dot(a, b11); c9_12 += dot(a, b12); c9_13 += dot(a, b13); c9_14 += dot(a, b14); c9_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra10 + k], ga[ra10 + k + 1u], ga[ra10 + k + 2u], ga[ra10 + k + 3u]);
            c10_0 += dot(a, b0); c10_1 += dot(a, b1); c10_2 += dot(a, b2); c10_3 += dot(a, b3); c10_4 += dot(a, b4); c10_5 += dot(a, b5); c10_6 += dot(a, b6); c10_7 += dot(a, b7); c10_8 += dot(a, b8); c10_9 += dot(a, b9); c10_10 += dot(a, b10); c10_11 += dot(a, b11); c10_12 += dot(a, b12); c10_13 += dot(a, b13); c10_14 += dot(a, b14); c10_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra11 + k], ga[ra11 + k + 1u], ga[ra11 + k + 2u], ga[ra11 + k + 3u]);
            c11_0 += dot(a, b0); c11_1 += dot(a, b1); c11_2 += dot(a, b2); c11_3 += dot(a, b3); c11_4 += dot(a, b4); c11_5 += dot(a, b5); c11_6 += dot(a, b6); c11_7 += dot(a, b7); c11_8 += dot(a, b8); c11_9 += dot(a, b9); c11_10 += dot(a, b10); c11_11 += dot(a, b11); c11_12 += dot(a, b12); c11_13 += dot(a, b13); c11_14 += dot(a, b14); c11_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra12 + k], ga[ra12 + k + 1u], ga[ra12 + k + 2u], ga[ra12 + k + 3u]);
            c12_0 += dot(a, b0); c12_1 += dot(a, b1); c12_2 += dot(a, b2); c12_3 += dot(a, b3); c12_4 += dot(a, b4); c12_5 += dot(a, b5); c12_6 += dot(a, b6); c12_7 += dot(a, b7); c12_8 += dot(a, b8); c12_9 += dot(a, b9); c12_10 += dot(a, b10); c12_11 += dot(a, b11); c12_12 += dot(a, b12); c12_13 += dot(a, b13); c12_14 += dot(a, b14); c12_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra13 + k], ga[ra13 + k + 1u], ga[ra13 + k + 2u], ga[ra13 + k + 3u]);
            c13_0 += dot(a, b0); c13_1 += dot(a, b1); c13_2 += dot(a, b2); c13_3 += dot(a, b3); c13_4 += dot(a, b4); c13_5 += dot(a, b5); c13_6 += dot(a, b6); c13_7 += dot(a, b7); c13_8 += dot(a, b8); c13_9 += dot(a, b9); c13_10 += dot(a, b10); c13_11 += dot(a, b11); c13_12 += dot(a, b12); c13_13 += dot(a, b13); c13_14 += dot(a, b14); c13_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra14 + k], ga[ra14 + k + 1u], ga[ra14 + k + 2u], ga[ra14 + k + 3u]);
            c14_0 += dot(a, b0); c14_1 += dot(a, b1); c14_2 += dot(a, b2); c14_3 += dot(a, b3); c14_4 += dot(a, b4); c14_5 += dot(a, b5); c14_6 += dot(a, b6); c14_7 += dot(a, b7); c14_8 += dot(a, b8); c14_9 += dot(a, b9); c14_10 += dot(a, b10); c14_11 += dot(a, b11); c14_12 += dot(a, b12); c14_13 += dot(a, b13); c14_14 += dot(a, b14); c14_15 += dot(a, b15);
        }
        {
            let a = vec4<f32>(ga[ra15 + k], ga[ra15 + k + 1u], ga[ra15 + k + 2u], ga[ra15 + k + 3u]);
            c15_0 += dot(a, b0); c15_1 += dot(a, b1); c15_2 += dot(a, b2); c15_3 += dot(a, b3); c15_4 += dot(a, b4); c15_5 += dot(a, b5); c15_6 += dot(a, b6); c15_7 += dot(a, b7); c15_8 += dot(a, b8); c15_9 += dot(a, b9); c15_10 += dot(a, b10); c15_11 += dot(a, b11); c15_12 += dot(a, b12); c15_13 += dot(a, b13); c15_14 += dot(a, b14); c15_15 += dot(a, b15);
        }
    }
    for (var k = k4; k < gp.k1; k += 1u) {
        let b0 = gb[rb0 + k];
        let b1 = gb[rb1 + k];
        let b2 = gb[rb2 + k];
        let b3 = gb[rb3 + k];
        let b4 = gb[rb4 + k];
        let b5 = gb[rb5 + k];
        let b6 = gb[rb6 + k];
        let b7 = gb[rb7 + k];
        let b8 = gb[rb8 + k];
        let b9 = gb[rb9 + k];
        let b10 = gb[rb10 + k];
        let b11 = gb[rb11 + k];
        let b12 = gb[rb12 + k];
        let b13 = gb[rb13 + k];
        let b14 = gb[rb14 + k];
        let b15 = gb[rb15 + k];
        {
            let a = ga[ra0 + k];
            c0_0 += a * b0; c0_1 += a * b1; c0_2 += a * b2; c0_3 += a * b3; c0_4 += a * b4; c0_5 += a * b5; c0_6 += a * b6; c0_7 += a * b7; c0_8 += a * b8; c0_9 += a * b9; c0_10 += a * b10; c0_11 += a * b11; c0_12 += a * b12; c0_13 += a * b13; c0_14 += a * b14; c0_15 += a * b15;
        }
        {
            let a = ga[ra1 + k];
            c1_0 += a * b0; c1_1 += a * b1; c1_2 += a * b2; c1_3 += a * b3; c1_4 += a * b4; c1_5 += a * b5; c1_6 += a * b6; c1_7 += a * b7; c1_8 += a * b8; c1_9 += a * b9; c1_10 += a * b10; c1_11 += a * b11; c1_12 += a * b12; c1_13 += a * b13; c1_14 += a * b14; c1_15 += a * b15;
        }
        {
            let a = ga[ra2 + k];
            c2_0 += a * b0; c2_1 += a * b1; c2_2 += a * b2; c2_3 += a * b3; c2_4 += a * b4; c2_5 += a * b5; c2_6 += a * b6; c2_7 += a * b7; c2_8 += a * b8; c2_9 += a * b9; c2_10 += a * b10; c2_11 += a * b11; c2_12 += a * b12; c2_13 += a * b13; c2_14 += a * b14; c2_15 += a * b15;
        }
        {
            let a = ga[ra3 + k];
            c3_0 += a * b0; c3_1 += a * b1; c3_2 += a * b2; c3_3 += a * b3; c3_4 += a * b4; c3_5 += a * b5; c3_6 += a * b6; c3_7 += a * b7; c3_8 += a * b8; c3_9 += a * b9; c3_10 += a * b10; c3_11 += a * b11; c3_12 += a * b12; c3_13 += a * b13; c3_14 += a * b14; c3_15 += a * b15;
        }
        {
            let a = ga[ra4 + k];
            c4_0 += a * b0; c4_1 += a * b1; c4_2 += a * b2; c4_3 += a * b3; c4_4 += a * b4; c4_5 += a * b5; c4_6 += a * b6; c4_7 += a * b7; c4_8 += a * b8; c4_9 += a * b9; c4_10 += a * b10; c4_11 += a * b11; c4_12 += a * b12; c4_13 += a * b13; c4_14 += a * b14; c4_15 += a * b15;
        }
        {
            let a = ga[ra5 + k];
            c5_0 += a * b0; c5_1 += a * b1; c5_2 += a * b2; c5_3 += a * b3; c5_4 += a * b4; c5_5 += a * b5; c5_6 += a * b6; c5_7 += a * b7; c5_8 += a * b8; c5_9 += a * b9; c5_10 += a * b10; c5_11 += a * b11; c5_12 += a * b12; c5_13 += a * b13; c5_14 += a * b14; c5_15 += a * b15;
        }
        {
            let a = ga[ra6 + k];
            c6_0 += a * b0; c6_1 += a * b1; c6_2 += a * b2; c6_3 += a * b3; c6_4 += a * b4; c6_5 += a * b5; c6_6 += a * b6; c6_7 += a * b7; c6_8 += a * b8; c6_9 += a * b9; c6_10 += a * b10; c6_11 += a * b11; c6_12 += a * b12; c6_13 += a * b13; c6_14 += a * b14; c6_15 += a * b15;
        }
        {
            let a = ga[ra7 + k];
            c7_0 += a * b0; c7_1 += a * b1; c7_2 += a * b2; c7_3 += a * b3; c7_4 += a * b4; c7_5 += a * b5; c7_6 += a * b6; c7_7 += a * b7; c7_8 += a * b8; c7_9 += a * b9; c7_10 += a * b10; c7_11 += a * b11; c7_12 += a * b12; c7_13 += a * b13; c7_14 += a * b14; c7_15 += a * b15;
        }
        {
            let a = ga[ra8 + k];
            c8_0 += a * b0; c8_1 += a * b1; c8_2 += a * b2; c8_3 += a * b3; c8_4 += a * b4; c8_5 += a * b5; c8_6 += a * b6; c8_7 += a * b7; c8_8 += a * b8; c8_9 += a * b9; c8_10 += a * b10; c8_11 += a * b11; c8_12 += a * b12; c8_13 += a * b13; c8_14 += a * b14; c8_15 += a * b15;
        }
        {
            let a = ga[ra9 + k];
            c9_0 += a * b0; c9_1 += a * b1; c9_2 += a * b2; c9_3 += a * b3; c9_4 += a * b4; c9_5 += a * b5; c9_6 += a * b6; c9_7 += a * b7; c9_8 += a * b8; c9_9 += a * b9; c9_10 += a * b10; c9_11 += a * b11; c9_12 += a * b12; c9_13 += a * b13; c9_14 += a * b14; c9_15 += a * b15;
        }
        {
            let a = ga[ra10 + k];
            c10_0 += a * b0; c10_1 += a * b1; c10_2 += a * b2; c10_3 += a * b3; c10_4 += a * b4; c10_5 += a * b5; c10_6 += a * b6; c10_7 += a * b7; c10_8 += a * b8; c10_9 += a * b9; c10_10 += a * b10; c10_11 += a * b11; c10_12 += a * b12; c10_13 += a * b13; c10_14 += a * b14; c10_15 += a * b15;
        }
        {
            let a = ga[ra11 + k];
            c11_0 += a * b0; c11_1 += a * b1; c11_2 += a * b2; c11_3 += a * b3; c11_4 += a * b4; c11_5 += a * b5; c11_6 += a * b6; c11_7 += a * b7; c11_8 += a * b8; c11_9 += a * b9; c11_10 += a * b10; c11_11 += a * b11; c11_12 += a * b12; c11_13 += a * b13; c11_14 += a * b14; c11_15 += a * b15;
        }
        {
            let a = ga[ra12 + k];
            c12_0 += a * b0; c12_1 += a * b1; c12_2 += a * b2; c12_3 += a * b3; c12_4 += a * b4; c12_5 += a * b5; c12_6 += a * b6; c12_7 += a * b7; c12_8 += a * b8; c12_9 += a * b9; c12_10 += a * b10; c12_11 += a * b11; c12_12 += a * b12; c12_13 += a * b13; c12_14 += a * b14; c12_15 += a * b15;
        }
        {
            let a = ga[ra13 + k];
            c13_0 += a * b0; c13_1 += a * b1; c13_2 += a * b2; c13_3 += a * b3; c13_4 += a * b4; c13_5 += a * b5; c13_6 += a * b6; c13_7 += a * b7; c13_8 += a * b8; c13_9 += a * b9; c13_10 += a * b10; c13_11 += a * b11; c13_12 += a * b12; c13_13 += a * b13; c13_14 += a * b14; c13_15 += a * b15;
        }
        {
            let a = ga[ra14 + k];
            c14_0 += a * b0; c14_1 += a * b1; c14_2 += a * b2; c14_3 += a * b3; c14_4 += a * b4; c14_5 += a * b5; c14_6 += a * b6; c14_7 += a * b7; c14_8 += a * b8; c14_9 += a * b9; c14_10 += a * b10; c14_11 += a * b11; c14_12 += a * b12; c14_13 += a * b13; c14_14 += a * b14; c14_15 += a * b15;
        }
        {
            let a = ga[ra15 + k];
            c15_0 += a * b0; c15_1 += a * b1; c15_2 += a * b2; c15_3 += a * b3; c15_4 += a * b4; c15_5 += a * b5; c15_6 += a * b6; c15_7 += a * b7; c15_8 += a * b8; c15_9 += a * b9; c15_10 += a * b10; c15_11 += a * b11; c15_12 += a * b12; c15_13 += a * b13; c15_14 += a * b14; c15_15 += a * b15;
        }
    }
    if (row_base + 0u < gp.rows) {
        let o = gp.c_shift + (row_base + 0u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c0_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c0_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c0_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c0_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c0_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c0_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c0_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c0_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c0_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c0_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c0_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c0_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c0_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c0_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c0_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c0_15; }
    }
    if (row_base + 1u < gp.rows) {
        let o = gp.c_shift + (row_base + 1u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c1_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c1_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c1_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c1_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c1_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c1_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c1_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c1_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c1_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c1_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c1_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c1_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c1_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c1_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c1_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c1_15; }
    }
    if (row_base + 2u < gp.rows) {
        let o = gp.c_shift + (row_base + 2u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c2_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c2_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c2_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c2_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c2_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c2_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c2_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c2_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c2_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c2_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c2_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c2_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c2_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c2_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c2_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c2_15; }
    }
    if (row_base + 3u < gp.rows) {
        let o = gp.c_shift + (row_base + 3u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c3_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c3_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c3_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c3_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c3_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c3_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c3_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c3_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c3_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c3_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c3_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c3_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c3_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c3_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c3_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c3_15; }
    }
    if (row_base + 4u < gp.rows) {
        let o = gp.c_shift + (row_base + 4u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c4_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c4_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c4_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c4_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c4_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c4_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c4_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c4_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c4_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c4_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c4_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c4_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c4_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c4_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c4_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c4_15; }
    }
    if (row_base + 5u < gp.rows) {
        let o = gp.c_shift + (row_base + 5u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c5_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c5_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c5_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c5_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c5_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c5_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c5_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c5_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c5_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c5_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c5_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c5_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c5_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c5_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c5_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c5_15; }
    }
    if (row_base + 6u < gp.rows) {
        let o = gp.c_shift + (row_base + 6u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c6_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c6_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c6_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c6_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c6_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c6_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c6_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c6_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c6_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c6_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c6_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c6_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c6_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c6_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c6_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c6_15; }
    }
    if (row_base + 7u < gp.rows) {
        let o = gp.c_shift + (row_base + 7u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c7_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c7_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c7_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c7_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c7_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c7_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c7_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c7_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c7_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c7_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c7_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c7_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c7_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c7_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c7_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c7_15; }
    }
    if (row_base + 8u < gp.rows) {
        let o = gp.c_shift + (row_base + 8u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c8_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c8_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c8_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c8_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c8_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c8_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c8_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c8_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c8_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c8_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c8_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c8_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c8_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c8_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c8_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c8_15; }
    }
    if (row_base + 9u < gp.rows) {
        let o = gp.c_shift + (row_base + 9u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c9_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c9_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c9_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c9_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c9_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c9_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c9_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c9_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c9_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c9_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c9_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c9_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c9_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c9_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c9_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c9_15; }
    }
    if (row_base + 10u < gp.rows) {
        let o = gp.c_shift + (row_base + 10u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c10_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c10_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c10_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c10_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c10_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c10_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c10_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c10_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c10_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c10_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c10_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c10_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c10_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c10_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c10_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c10_15; }
    }
    if (row_base + 11u < gp.rows) {
        let o = gp.c_shift + (row_base + 11u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c11_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c11_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c11_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c11_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c11_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c11_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c11_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c11_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c11_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c11_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c11_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c11_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c11_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c11_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c11_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c11_15; }
    }
    if (row_base + 12u < gp.rows) {
        let o = gp.c_shift + (row_base + 12u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c12_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c12_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c12_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c12_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c12_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c12_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c12_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c12_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c12_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c12_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c12_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c12_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c12_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c12_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c12_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c12_15; }
    }
    if (row_base + 13u < gp.rows) {
        let o = gp.c_shift + (row_base + 13u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c13_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c13_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c13_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c13_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c13_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c13_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c13_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c13_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c13_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c13_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c13_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c13_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c13_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c13_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c13_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c13_15; }
    }
    if (row_base + 14u < gp.rows) {
        let o = gp.c_shift + (row_base + 14u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c14_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c14_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c14_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c14_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c14_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c14_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c14_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c14_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c14_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c14_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c14_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c14_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c14_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c14_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c14_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c14_15; }
    }
    if (row_base + 15u < gp.rows) {
        let o = gp.c_shift + (row_base + 15u) * gp.ldc + col_base;
        if (col_base + 0u < gp.cols) { gc[o + 0u] = select(0.0, gc[o + 0u], gp.accumulate == 1u) + c15_0; }
        if (col_base + 1u < gp.cols) { gc[o + 1u] = select(0.0, gc[o + 1u], gp.accumulate == 1u) + c15_1; }
        if (col_base + 2u < gp.cols) { gc[o + 2u] = select(0.0, gc[o + 2u], gp.accumulate == 1u) + c15_2; }
        if (col_base + 3u < gp.cols) { gc[o + 3u] = select(0.0, gc[o + 3u], gp.accumulate == 1u) + c15_3; }
        if (col_base + 4u < gp.cols) { gc[o + 4u] = select(0.0, gc[o + 4u], gp.accumulate == 1u) + c15_4; }
        if (col_base + 5u < gp.cols) { gc[o + 5u] = select(0.0, gc[o + 5u], gp.accumulate == 1u) + c15_5; }
        if (col_base + 6u < gp.cols) { gc[o + 6u] = select(0.0, gc[o + 6u], gp.accumulate == 1u) + c15_6; }
        if (col_base + 7u < gp.cols) { gc[o + 7u] = select(0.0, gc[o + 7u], gp.accumulate == 1u) + c15_7; }
        if (col_base + 8u < gp.cols) { gc[o + 8u] = select(0.0, gc[o + 8u], gp.accumulate == 1u) + c15_8; }
        if (col_base + 9u < gp.cols) { gc[o + 9u] = select(0.0, gc[o + 9u], gp.accumulate == 1u) + c15_9; }
        if (col_base + 10u < gp.cols) { gc[o + 10u] = select(0.0, gc[o + 10u], gp.accumulate == 1u) + c15_10; }
        if (col_base + 11u < gp.cols) { gc[o + 11u] = select(0.0, gc[o + 11u], gp.accumulate == 1u) + c15_11; }
        if (col_base + 12u < gp.cols) { gc[o + 12u] = select(0.0, gc[o + 12u], gp.accumulate == 1u) + c15_12; }
        if (col_base + 13u < gp.cols) { gc[o + 13u] = select(0.0, gc[o + 13u], gp.accumulate == 1u) + c15_13; }
        if (col_base + 14u < gp.cols) { gc[o + 14u] = select(0.0, gc[o + 14u], gp.accumulate == 1u) + c15_14; }
        if (col_base + 15u < gp.cols) { gc[o + 15u] = select(0.0, gc[o + 15u], gp.accumulate == 1u) + c15_15; }
    }
}

struct MeanParams {
    frames: u32,     // frames (axis 0) in this launch
    len: u32,        // B: the full length of the reduced axis
    channels: u32,   // C
    x_shift: u32,
    out_shift: u32,
    b0: u32,         // the part of axis 1 this launch sums
    b1: u32,
    accumulate: u32,
    inv_len: f32,    // 1 / B
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> mx: array<f32>;
@group(0) @binding(1) var<storage, read_write> mout: array<f32>;
@group(0) @binding(2) var<uniform> mp: MeanParams;

// One output element per invocation; consecutive invocations take consecutive channels, so the
// loads of one b are contiguous across a workgroup.
@compute @workgroup_size(64)
fn mean1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lane: u32) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lane;
    if (i >= mp.frames * mp.channels) { return; }
    let f = i / mp.channels;
    let c = i % mp.channels;
    // The binding starts at this launch's first summed row, b0, of frame 0.
    let base = mp.x_shift + f * mp.len * mp.channels + c;
    var s = 0.0;
    for (var b = 0u; b < mp.b1 - mp.b0; b += 1u) {
        s += mx[base + b * mp.channels];
    }
    let o = mp.out_shift + i;
    mout[o] = select(0.0, mout[o], mp.accumulate == 1u) + s * mp.inv_len;
}

struct NormParams {
    rows: u32,
    cols: u32,
    x_shift: u32,
    out_shift: u32,
}

@group(0) @binding(0) var<storage, read> nx: array<f32>;
@group(0) @binding(1) var<storage, read_write> nout: array<f32>;
@group(0) @binding(2) var<uniform> np: NormParams;

var<workgroup> partial: array<f32, 64>;

// One workgroup per row: strided sum of squares, a tree reduction, then x / max(‖x‖, 1e-12).
@compute @workgroup_size(64)
fn l2_normalize(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lane: u32) {
    let row = wid.x + wid.y * nwg.x;
    let valid = row < np.rows;
    let r = min(row, np.rows - 1u);
    let xb = np.x_shift + r * np.cols;
    var s = 0.0;
    for (var k = lane; k < np.cols; k += 64u) {
        let v = nx[xb + k];
        s += v * v;
    }
    partial[lane] = s;
    workgroupBarrier();
    for (var h = 32u; h > 0u; h = h / 2u) {
        if (lane < h) {
            partial[lane] += partial[lane + h];
        }
        workgroupBarrier();
    }
    let inv = 1.0 / max(sqrt(partial[0]), 1e-12);
    if (!valid) { return; }
    let ob = np.out_shift + r * np.cols;
    for (var k = lane; k < np.cols; k += 64u) {
        nout[ob + k] = nx[xb + k] * inv;
    }
}
