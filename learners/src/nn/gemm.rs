//! The matrix product every layer runs: C = A B or C += A B.
//!
//! For f32 on a CPU with AVX-512 or AVX2 and FMA, the product runs on our
//! own kernel; otherwise (f64 gradient checks, other CPUs, unusual strides)
//! on ndarray's `general_mat_mul`, which calls matrixmultiply.
//!
//! **Why a kernel of our own.** matrixmultiply copies ("packs") both
//! operands into panels before every product, which pays for itself on
//! large matrices. The networks here are small (a batch of 256 rows, 64
//! hidden units), and the packing took a quarter of the products' time:
//! most of it the strided gather of a transposed operand (W^T in the
//! forward pass, dy^T in the weight gradient). Our kernel reads A where it
//! lies, one element at a time broadcast into a vector, and B row by row,
//! so only a B that is transposed (W^T in `x W^T`) is copied, once per
//! product and small.
//!
//! **Same bits as matrixmultiply.** Each element of C is accumulated the
//! way matrixmultiply's AVX-512 and FMA kernels do it: one fused
//! multiply-add per k, in the order of k, from zero, in blocks of 256 (its
//! `kc`), each block's sum added to C (the first block written over C
//! where C is not accumulated). So switching kernels changed no training
//! result; the tests compare the bits for every layout the layers use and
//! for ragged shapes.

use std::any::TypeId;
use std::cell::RefCell;

use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2};

use super::real::Real;
use super::simd::{self, vectorised, Path};

/// matrixmultiply's k blocking for f32 (`S_KC`): the sums are split at the
/// same places so that the rounding is the same.
const KC: usize = 256;

/// Whether the product is written over C or added to it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    /// C = A B.
    Overwrite,
    /// C += A B.
    Accumulate,
}

/// C = A B or C += A B, for `a: [m, k]`, `b: [k, n]`, `c: [m, n]`.
pub fn matmul<T: Real>(a: ArrayView2<T>, b: ArrayView2<T>, mut c: ArrayViewMut2<T>, out: Output) {
    assert!(
        a.ncols() == b.nrows() && c.nrows() == a.nrows() && c.ncols() == b.ncols(),
        "matmul: [{}, {}] x [{}, {}] into [{}, {}]",
        a.nrows(),
        a.ncols(),
        b.nrows(),
        b.ncols(),
        c.nrows(),
        c.ncols()
    );
    #[cfg(target_arch = "x86_64")]
    if TypeId::of::<T>() == TypeId::of::<f32>() {
        let path = simd::current();
        let dims = [a.nrows(), a.ncols(), b.ncols()];
        let strides = [a.strides(), b.strides(), c.strides()];
        if let (true, Some(plan)) = (path != Path::Baseline, Plan::new(dims, strides)) {
            // SAFETY: T is f32 (checked above), so the pointers are to f32;
            // the plan's strides are the views' own; `current` returned a
            // path this CPU has.
            unsafe {
                plan.run(
                    path,
                    a.as_ptr() as *const f32,
                    b.as_ptr() as *const f32,
                    c.as_mut_ptr() as *mut f32,
                    out,
                )
            };
            return;
        }
    }
    let beta = match out {
        Output::Overwrite => T::zero(),
        Output::Accumulate => T::one(),
    };
    general_mat_mul(T::one(), &a, &b, beta, &mut c);
}

#[cfg(target_arch = "x86_64")]
thread_local! {
    /// Scratch for a transposed B, reused across products.
    static TRANSPOSED: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

#[cfg(target_arch = "x86_64")]
/// A product our kernel can run: A with any non-negative strides, B with
/// its rows or its columns contiguous, C with its rows contiguous.
struct Plan {
    m: usize,
    k: usize,
    n: usize,
    /// A[i, k] at a + i rsa + k csa.
    rsa: usize,
    csa: usize,
    /// B[k, j] at b + k ldb + j, or at b + k + j ldb where `b_transposed`.
    ldb: usize,
    b_transposed: bool,
    /// C[i, j] at c + i ldc + j.
    ldc: usize,
}

#[cfg(target_arch = "x86_64")]
impl Plan {
    fn new([m, k, n]: [usize; 3], [sa, sb, sc]: [&[isize]; 3]) -> Option<Self> {
        if sa.iter().chain(sb).chain(sc).any(|&s| s < 0) {
            return None;
        }
        let u = |s: isize| s as usize;
        // A stride along an axis of length 1 is never used; ndarray may
        // report anything there.
        let ldc = if m > 1 { u(sc[0]) } else { n };
        if sc[1] != 1 && n > 1 {
            return None;
        }
        let (ldb, b_transposed) = if sb[1] == 1 || n == 1 {
            (if k > 1 { u(sb[0]) } else { n }, false)
        } else if sb[0] == 1 || k == 1 {
            (u(sb[1]), true)
        } else {
            return None;
        };
        Some(Self {
            m,
            k,
            n,
            rsa: u(sa[0]),
            csa: u(sa[1]),
            ldb,
            b_transposed,
            ldc,
        })
    }

    /// Runs on AVX-512 where `path` says so, else on AVX2.
    ///
    /// # Safety
    /// The pointers must be to views of the shapes and strides the plan
    /// was made from; the CPU must have `path`'s features.
    #[cfg(target_arch = "x86_64")]
    unsafe fn run(&self, path: Path, a: *const f32, b: *const f32, c: *mut f32, out: Output) {
        let (m, k, n) = (self.m, self.k, self.n);
        if m == 0 || n == 0 {
            return;
        }
        if k == 0 {
            if out == Output::Overwrite {
                for i in 0..m {
                    std::ptr::write_bytes(c.add(i * self.ldc), 0, n);
                }
            }
            return;
        }
        let accumulate = out == Output::Accumulate;
        let kernel = |b: *const f32, ldb: usize| {
            let (a, c) = ((a, self.rsa, self.csa), (c, self.ldc));
            if path == Path::Avx512 {
                x86::gemm_avx512([m, k, n], a, (b, ldb), c, accumulate)
            } else {
                x86::gemm_avx2([m, k, n], a, (b, ldb), c, accumulate)
            }
        };
        if !self.b_transposed {
            kernel(b, self.ldb);
            return;
        }
        // B is a transposed matrix (W^T in x W^T): copy it row-major.
        TRANSPOSED.with(|t| {
            let mut t = t.borrow_mut();
            t.resize(k * n, 0.0);
            // B's column j is row j of the matrix it transposes.
            let source = std::slice::from_raw_parts(b, (n - 1) * self.ldb + k);
            transpose(source, self.ldb, &mut t[..k * n], n);
            kernel(t.as_ptr(), n);
        });
    }
}

vectorised! {
    /// dst[kk * n + j] = src[j * ld + kk]: the `n` rows of `src` (each `ld`
    /// apart, `dst.len() / n` long) become the columns of the row-major
    /// `dst`. In tiles of 8 x 8 held in registers, so that both sides are
    /// read and written a vector at a time.
    fn transpose<T: Real>(src: &[T], ld: usize, dst: &mut [T], n: usize) {
        let k = dst.len() / n;
        let (n8, k8) = (n - n % 8, k - k % 8);
        for j0 in (0..n8).step_by(8) {
            for k0 in (0..k8).step_by(8) {
                let mut tile = [[T::zero(); 8]; 8];
                for (r, row) in tile.iter_mut().enumerate() {
                    row.copy_from_slice(&src[(j0 + r) * ld + k0..][..8]);
                }
                for c in 0..8 {
                    let out = &mut dst[(k0 + c) * n + j0..][..8];
                    for r in 0..8 {
                        out[r] = tile[r][c];
                    }
                }
            }
        }
        for j in 0..n {
            let from = if j < n8 { k8 } else { 0 };
            for kk in from..k {
                dst[kk * n + j] = src[j * ld + kk];
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::KC;

    /// Rows of A per tile: 12 rows x 2 vectors of accumulators, 24 of the
    /// 32 zmm registers.
    const MR_512: usize = 12;

    /// C (+)= A B on AVX-512, in tiles of up to 12 rows x 32 columns.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
    pub(super) unsafe fn gemm_avx512(
        [m, k, n]: [usize; 3],
        (a, rsa, csa): (*const f32, usize, usize),
        (b, ldb): (*const f32, usize),
        (c, ldc): (*mut f32, usize),
        accumulate: bool,
    ) {
        let mut k0 = 0;
        while k0 < k {
            let kc = KC.min(k - k0);
            let add = accumulate || k0 > 0;
            let mut j0 = 0;
            while j0 < n {
                let nr = 32.min(n - j0);
                let mask = |lanes: usize| ((1u32 << lanes.min(16)) - 1) as u16;
                let (m0, m1) = (mask(nr), mask(nr.saturating_sub(16)));
                let mut i0 = 0;
                while i0 < m {
                    let mr = MR_512.min(m - i0);
                    let t = Tile512 {
                        kc,
                        a: a.add(i0 * rsa + k0 * csa),
                        rsa,
                        csa,
                        b: b.add(k0 * ldb + j0),
                        ldb,
                        c: c.add(i0 * ldc + j0),
                        ldc,
                        masks: (m0, m1),
                        add,
                    };
                    match (mr, nr) {
                        (12, 32) => t.run::<12, 2, true>(),
                        (12, 17..) => t.run::<12, 2, false>(),
                        (12, _) => t.run::<12, 1, false>(),
                        (r, 32) => t.run_rows::<2, true>(r),
                        (r, 17..) => t.run_rows::<2, false>(r),
                        (r, _) => t.run_rows::<1, false>(r),
                    }
                    i0 += mr;
                }
                j0 += nr;
            }
            k0 += kc;
        }
    }

    /// One tile of C and where its operands lie.
    struct Tile512 {
        kc: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        masks: (u16, u16),
        add: bool,
    }

    impl Tile512 {
        /// A tile of fewer than 12 rows.
        #[inline(always)]
        unsafe fn run_rows<const V: usize, const FULL: bool>(&self, rows: usize) {
            match rows {
                1 => self.run::<1, V, FULL>(),
                2 => self.run::<2, V, FULL>(),
                3 => self.run::<3, V, FULL>(),
                4 => self.run::<4, V, FULL>(),
                5 => self.run::<5, V, FULL>(),
                6 => self.run::<6, V, FULL>(),
                7 => self.run::<7, V, FULL>(),
                8 => self.run::<8, V, FULL>(),
                9 => self.run::<9, V, FULL>(),
                10 => self.run::<10, V, FULL>(),
                _ => self.run::<11, V, FULL>(),
            }
        }

        /// R rows x V vectors of 16 columns: acc = fma(A[i, k], B[k, :],
        /// acc) for k in order, then C = acc or C = C + acc. FULL: all 32
        /// columns are C's (plain loads and stores).
        #[inline(always)]
        unsafe fn run<const R: usize, const V: usize, const FULL: bool>(&self) {
            let (m0, m1) = self.masks;
            let load = |p: *const f32, mask| {
                if FULL {
                    _mm512_loadu_ps(p)
                } else {
                    _mm512_maskz_loadu_ps(mask, p)
                }
            };
            let mut acc = [[_mm512_setzero_ps(); V]; R];
            for kk in 0..self.kc {
                let bp = self.b.add(kk * self.ldb);
                let mut bv = [_mm512_setzero_ps(); V];
                bv[0] = load(bp, m0);
                if V == 2 {
                    bv[V - 1] = load(bp.add(16), m1);
                }
                let ap = self.a.add(kk * self.csa);
                for (r, acc) in acc.iter_mut().enumerate() {
                    let av = _mm512_set1_ps(*ap.add(r * self.rsa));
                    for v in 0..V {
                        acc[v] = _mm512_fmadd_ps(av, bv[v], acc[v]);
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let cp = self.c.add(r * self.ldc);
                for (v, &sum) in acc.iter().enumerate() {
                    let (mask, p) = if v == 0 { (m0, cp) } else { (m1, cp.add(16)) };
                    let value = if self.add {
                        _mm512_add_ps(load(p, mask), sum)
                    } else {
                        sum
                    };
                    if FULL {
                        _mm512_storeu_ps(p, value);
                    } else {
                        _mm512_mask_storeu_ps(p, mask, value);
                    }
                }
            }
        }
    }

    /// Rows of A per tile on AVX2: 6 rows x 2 vectors, 12 of the 16 ymm
    /// registers.
    const MR_256: usize = 6;

    /// C (+)= A B on AVX2 with FMA, in tiles of up to 6 rows x 16 columns.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(
        [m, k, n]: [usize; 3],
        (a, rsa, csa): (*const f32, usize, usize),
        (b, ldb): (*const f32, usize),
        (c, ldc): (*mut f32, usize),
        accumulate: bool,
    ) {
        let mut k0 = 0;
        while k0 < k {
            let kc = KC.min(k - k0);
            let add = accumulate || k0 > 0;
            let mut j0 = 0;
            while j0 < n {
                let nr = 16.min(n - j0);
                let lane = |l: usize| {
                    _mm256_setr_epi32(
                        mask_bit(l, 0),
                        mask_bit(l, 1),
                        mask_bit(l, 2),
                        mask_bit(l, 3),
                        mask_bit(l, 4),
                        mask_bit(l, 5),
                        mask_bit(l, 6),
                        mask_bit(l, 7),
                    )
                };
                let masks = (lane(nr.min(8)), lane(nr.saturating_sub(8)));
                let mut i0 = 0;
                while i0 < m {
                    let mr = MR_256.min(m - i0);
                    let t = Tile256 {
                        kc,
                        a: a.add(i0 * rsa + k0 * csa),
                        rsa,
                        csa,
                        b: b.add(k0 * ldb + j0),
                        ldb,
                        c: c.add(i0 * ldc + j0),
                        ldc,
                        masks,
                        add,
                    };
                    match (mr, nr) {
                        (6, 16) => t.run::<6, 2, true>(),
                        (6, 9..) => t.run::<6, 2, false>(),
                        (6, _) => t.run::<6, 1, false>(),
                        (r, 16) => t.run_rows::<2, true>(r),
                        (r, 9..) => t.run_rows::<2, false>(r),
                        (r, _) => t.run_rows::<1, false>(r),
                    }
                    i0 += mr;
                }
                j0 += nr;
            }
            k0 += kc;
        }
    }

    /// -1 (lane on) where lane `i` is below `lanes`.
    fn mask_bit(lanes: usize, i: usize) -> i32 {
        if i < lanes {
            -1
        } else {
            0
        }
    }

    struct Tile256 {
        kc: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        masks: (__m256i, __m256i),
        add: bool,
    }

    impl Tile256 {
        #[inline(always)]
        unsafe fn run_rows<const V: usize, const FULL: bool>(&self, rows: usize) {
            match rows {
                1 => self.run::<1, V, FULL>(),
                2 => self.run::<2, V, FULL>(),
                3 => self.run::<3, V, FULL>(),
                4 => self.run::<4, V, FULL>(),
                _ => self.run::<5, V, FULL>(),
            }
        }

        /// R rows x V vectors of 8 columns; FULL: all 16 columns are C's
        /// (plain loads and stores; masked ones are slow on some CPUs, a
        /// masked store microcoded on AMD's).
        #[inline(always)]
        unsafe fn run<const R: usize, const V: usize, const FULL: bool>(&self) {
            let (m0, m1) = self.masks;
            let load = |p: *const f32, mask| {
                if FULL {
                    _mm256_loadu_ps(p)
                } else {
                    _mm256_maskload_ps(p, mask)
                }
            };
            let mut acc = [[_mm256_setzero_ps(); V]; R];
            for kk in 0..self.kc {
                let bp = self.b.add(kk * self.ldb);
                let mut bv = [_mm256_setzero_ps(); V];
                bv[0] = load(bp, m0);
                if V == 2 {
                    bv[V - 1] = load(bp.add(8), m1);
                }
                let ap = self.a.add(kk * self.csa);
                for (r, acc) in acc.iter_mut().enumerate() {
                    let av = _mm256_set1_ps(*ap.add(r * self.rsa));
                    for v in 0..V {
                        acc[v] = _mm256_fmadd_ps(av, bv[v], acc[v]);
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let cp = self.c.add(r * self.ldc);
                for (v, &sum) in acc.iter().enumerate() {
                    let (mask, p) = if v == 0 { (m0, cp) } else { (m1, cp.add(8)) };
                    let value = if self.add {
                        _mm256_add_ps(load(p, mask), sum)
                    } else {
                        sum
                    };
                    if FULL {
                        _mm256_storeu_ps(p, value);
                    } else {
                        _mm256_maskstore_ps(p, mask, value);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, ShapeBuilder};

    fn filled(shape: (usize, usize), seed: u64, column_major: bool) -> Array2<f32> {
        let mut rng = env_core::rng::SplitMix64::new(seed);
        Array2::from_shape_fn(shape.set_f(column_major), |_| rng.range(-1.0, 1.0) as f32)
    }

    fn reference(
        a: &ArrayView2<f32>,
        b: &ArrayView2<f32>,
        c: &Array2<f32>,
        out: Output,
    ) -> Array2<f32> {
        let mut r = c.clone();
        let beta = if out == Output::Accumulate { 1.0 } else { 0.0 };
        general_mat_mul(1.0, a, b, beta, &mut r);
        r
    }

    /// Every layout the layers use (x W^T, dy W, dy^T x), ragged shapes
    /// around the tiles' edges, k past one block of 256, both outputs, on
    /// every path this CPU has: the bits of matrixmultiply's product.
    #[test]
    fn the_kernel_gives_matrixmultiplys_bits() {
        let shapes = [
            (256, 64, 192),
            (256, 41, 64),
            (256, 64, 1),
            (256, 64, 2),
            (256, 64, 6),
            (192, 256, 64),
            (1, 64, 64),
            (13, 7, 33),
            (25, 300, 17),
            (12, 600, 40),
            (7, 1, 9),
        ];
        let runs = simd::on_every_path(|| {
            let mut all = Vec::new();
            for (s, &(m, k, n)) in shapes.iter().enumerate() {
                for layout in 0..3 {
                    let seed = 10 * s as u64 + layout;
                    // 0: A B; 1: A W^T with W [n, k]; 2: D^T X with D [k, m].
                    let (a, b) = match layout {
                        0 => (filled((m, k), seed, false), filled((k, n), seed + 1, false)),
                        1 => (filled((m, k), seed, false), filled((k, n), seed + 1, true)),
                        _ => (filled((m, k), seed, true), filled((k, n), seed + 1, false)),
                    };
                    for out in [Output::Overwrite, Output::Accumulate] {
                        let c0 = filled((m, n), seed + 2, false);
                        let mut c = c0.clone();
                        matmul(a.view(), b.view(), c.view_mut(), out);
                        let want = reference(&a.view(), &b.view(), &c0, out);
                        let same = c.iter().zip(&want).all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(same, "({m}, {k}, {n}), layout {layout}, {out:?}");
                        all.push(c);
                    }
                }
            }
            all
        });
        assert!(!runs.is_empty());
    }

    #[test]
    fn transpose_turns_rows_into_columns_around_the_tiles_edges() {
        for (n, k, ld) in [(16, 16, 16), (19, 11, 13), (3, 20, 25), (8, 9, 9)] {
            let src: Vec<f32> = (0..(n - 1) * ld + k).map(|v| v as f32).collect();
            let mut dst = vec![f32::NAN; k * n];
            transpose(&src, ld, &mut dst, n);
            for kk in 0..k {
                for j in 0..n {
                    assert_eq!(dst[kk * n + j], src[j * ld + kk], "({n}, {k}, {ld})");
                }
            }
        }
    }

    #[test]
    fn f64_and_strided_views_fall_back_to_ndarray() {
        let a = Array2::from_shape_fn((5, 4), |(i, j)| (i * 4 + j) as f64);
        let b = Array2::from_shape_fn((4, 3), |(i, j)| (i + 2 * j) as f64 - 1.0);
        let mut c = Array2::zeros((5, 3));
        matmul(a.view(), b.view(), c.view_mut(), Output::Overwrite);
        assert_eq!(c, a.dot(&b));
        // Every other column of a wider f32 matrix: B's rows not contiguous.
        let wide = filled((4, 6), 3, false);
        let strided = wide.slice(ndarray::s![.., ..;2]);
        let a32 = filled((5, 4), 4, false);
        let mut c32 = Array2::zeros((5, 3));
        matmul(a32.view(), strided, c32.view_mut(), Output::Overwrite);
        let want = reference(
            &a32.view(),
            &strided,
            &Array2::zeros((5, 3)),
            Output::Overwrite,
        );
        assert_eq!(c32, want);
    }
}
