//! One f32 matrix product through gemm's f32 kernels (`gemm-f32`, AVX-512 picked at run time
//! via its `x86-v4` feature), on the calling thread. The trainer's layers and the dataset's
//! nearest-neighbour search both use it; it sits low in the module graph so neither imports the other.
use gemm_common::Parallelism;

/// `dst[m×n] = (acc ? dst : 0) + lhs[m×k] · rhs[k×n]`; each operand is `(slice, row stride, col
/// stride)`, dst has unit column stride. Bounds are checked before the unsafe call.
#[allow(clippy::too_many_arguments)]
pub fn matmul(
    (m, n, k): (usize, usize, usize),
    dst: &mut [f32],
    dst_rs: usize,
    acc: bool,
    (lhs, lhs_rs, lhs_cs): (&[f32], usize, usize),
    (rhs, rhs_rs, rhs_cs): (&[f32], usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let span = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs + 1;
    assert!(dst.len() >= span(m, n, dst_rs, 1), "matmul: dst too short");
    if k == 0 {
        if !acc {
            (0..m).for_each(|i| dst[i * dst_rs..i * dst_rs + n].fill(0.0));
        }
        return;
    }
    assert!(lhs.len() >= span(m, k, lhs_rs, lhs_cs), "matmul: lhs too short");
    assert!(rhs.len() >= span(k, n, rhs_rs, rhs_cs), "matmul: rhs too short");
    let kernel = gemm_f32::gemm::f32::get_gemm_fn();
    let (dst_p, lhs_p, rhs_p) = (dst.as_mut_ptr(), lhs.as_ptr(), rhs.as_ptr());
    let (dst_rs, lhs_rs, lhs_cs, rhs_rs, rhs_cs) =
        (dst_rs as isize, lhs_rs as isize, lhs_cs as isize, rhs_rs as isize, rhs_cs as isize);
    // SAFETY: every index gemm touches lies inside the spans asserted above (strides are positive).
    // As `gemm::gemm` does, a row-major dst is computed as its transpose (the kernels prefer a
    // column-major dst): dstᵀ = rhsᵀ · lhsᵀ, so the bits equal the umbrella crate's.
    unsafe {
        if 1 < dst_rs {
            kernel(
                n,
                m,
                k,
                dst_p,
                dst_rs,
                1,
                acc,
                rhs_p,
                rhs_rs,
                rhs_cs,
                lhs_p,
                lhs_rs,
                lhs_cs,
                1.0,
                1.0,
                false,
                false,
                false,
                Parallelism::None,
            )
        } else {
            kernel(
                m,
                n,
                k,
                dst_p,
                1,
                dst_rs,
                acc,
                lhs_p,
                lhs_cs,
                lhs_rs,
                rhs_p,
                rhs_cs,
                rhs_rs,
                1.0,
                1.0,
                false,
                false,
                false,
                Parallelism::None,
            )
        }
    }
}
