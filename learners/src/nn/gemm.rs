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

#[cfg(target_arch = "x86_64")]
use std::{any::TypeId, cell::RefCell};

use ndarray::linalg::general_mat_mul;
use ndarray::{ArrayView2, ArrayViewMut2};

use super::real::Real;
#[cfg(target_arch = "x86_64")]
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

#[cfg(target_arch = "x86_64")]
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

    /// C (+)= A B on AVX-512, in tiles of up to 12 rows x 32 columns.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
    pub(super) unsafe fn gemm_avx512(
        mkn: [usize; 3],
        a: (*const f32, usize, usize),
        b: (*const f32, usize),
        c: (*mut f32, usize),
        accumulate: bool,
    ) {
        gemm::<Avx512>(mkn, a, b, c, accumulate)
    }

    /// C (+)= A B on AVX2 with FMA, in tiles of up to 6 rows x 16 columns.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(
        mkn: [usize; 3],
        a: (*const f32, usize, usize),
        b: (*const f32, usize),
        c: (*mut f32, usize),
        accumulate: bool,
    ) {
        gemm::<Avx2>(mkn, a, b, c, accumulate)
    }

    /// One vector extension's registers and the instructions the kernel
    /// uses. Every method is inlined into the `#[target_feature]` entry
    /// points above, which is where the instructions are allowed.
    trait Lanes {
        /// A register of `WIDTH` f32.
        type V: Copy;
        /// Which lanes of a register belong to C.
        type Mask: Copy;
        const WIDTH: usize;
        /// Rows of A per tile: 2 ROWS accumulators leave registers for B
        /// and the broadcast (24 of AVX-512's 32, 12 of AVX2's 16).
        const ROWS: usize;
        unsafe fn zero() -> Self::V;
        unsafe fn splat(x: f32) -> Self::V;
        /// a b + c, rounded once.
        unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
        unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
        /// The first `lanes` lanes.
        unsafe fn mask(lanes: usize) -> Self::Mask;
        /// A whole register when `full`, else the mask's lanes (zero in
        /// the others): masked moves are slow on some CPUs, the AVX2
        /// masked store microcoded on AMD's.
        unsafe fn load(p: *const f32, mask: Self::Mask, full: bool) -> Self::V;
        unsafe fn store(p: *mut f32, v: Self::V, mask: Self::Mask, full: bool);
    }

    struct Avx512;

    impl Lanes for Avx512 {
        type V = __m512;
        type Mask = u16;
        const WIDTH: usize = 16;
        const ROWS: usize = 12;
        #[inline(always)]
        unsafe fn zero() -> __m512 {
            _mm512_setzero_ps()
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m512 {
            _mm512_set1_ps(x)
        }
        #[inline(always)]
        unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
            _mm512_fmadd_ps(a, b, c)
        }
        #[inline(always)]
        unsafe fn add(a: __m512, b: __m512) -> __m512 {
            _mm512_add_ps(a, b)
        }
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> u16 {
            ((1u32 << lanes.min(16)) - 1) as u16
        }
        #[inline(always)]
        unsafe fn load(p: *const f32, mask: u16, full: bool) -> __m512 {
            if full {
                _mm512_loadu_ps(p)
            } else {
                _mm512_maskz_loadu_ps(mask, p)
            }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m512, mask: u16, full: bool) {
            if full {
                _mm512_storeu_ps(p, v)
            } else {
                _mm512_mask_storeu_ps(p, mask, v)
            }
        }
    }

    struct Avx2;

    impl Lanes for Avx2 {
        type V = __m256;
        type Mask = __m256i;
        const WIDTH: usize = 8;
        const ROWS: usize = 6;
        #[inline(always)]
        unsafe fn zero() -> __m256 {
            _mm256_setzero_ps()
        }
        #[inline(always)]
        unsafe fn splat(x: f32) -> __m256 {
            _mm256_set1_ps(x)
        }
        #[inline(always)]
        unsafe fn fma(a: __m256, b: __m256, c: __m256) -> __m256 {
            _mm256_fmadd_ps(a, b, c)
        }
        #[inline(always)]
        unsafe fn add(a: __m256, b: __m256) -> __m256 {
            _mm256_add_ps(a, b)
        }
        #[inline(always)]
        unsafe fn mask(lanes: usize) -> __m256i {
            // -1 (lane on) in the first `lanes` of eight.
            let on = |i: i32| -((i < lanes as i32) as i32);
            _mm256_setr_epi32(on(0), on(1), on(2), on(3), on(4), on(5), on(6), on(7))
        }
        #[inline(always)]
        unsafe fn load(p: *const f32, mask: __m256i, full: bool) -> __m256 {
            if full {
                _mm256_loadu_ps(p)
            } else {
                _mm256_maskload_ps(p, mask)
            }
        }
        #[inline(always)]
        unsafe fn store(p: *mut f32, v: __m256, mask: __m256i, full: bool) {
            if full {
                _mm256_storeu_ps(p, v)
            } else {
                _mm256_maskstore_ps(p, mask, v)
            }
        }
    }

    /// The tiles of C in turn: k in blocks of `KC`, then columns in tiles
    /// of two registers, then rows in tiles of `L::ROWS`.
    #[inline(always)]
    unsafe fn gemm<L: Lanes>(
        [m, k, n]: [usize; 3],
        (a, rsa, csa): (*const f32, usize, usize),
        (b, ldb): (*const f32, usize),
        (c, ldc): (*mut f32, usize),
        accumulate: bool,
    ) {
        let w = L::WIDTH;
        let mut k0 = 0;
        while k0 < k {
            let kc = KC.min(k - k0);
            let add = accumulate || k0 > 0;
            let mut j0 = 0;
            while j0 < n {
                let nr = (2 * w).min(n - j0);
                let masks = (L::mask(nr.min(w)), L::mask(nr.saturating_sub(w)));
                let mut i0 = 0;
                while i0 < m {
                    let mr = L::ROWS.min(m - i0);
                    let t = Tile::<L> {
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
                    if nr == 2 * w {
                        t.run_rows::<2, true>(mr)
                    } else if nr > w {
                        t.run_rows::<2, false>(mr)
                    } else {
                        t.run_rows::<1, false>(mr)
                    }
                    i0 += mr;
                }
                j0 += nr;
            }
            k0 += kc;
        }
    }

    /// One tile of C and where its operands lie.
    struct Tile<L: Lanes> {
        kc: usize,
        a: *const f32,
        rsa: usize,
        csa: usize,
        b: *const f32,
        ldb: usize,
        c: *mut f32,
        ldc: usize,
        masks: (L::Mask, L::Mask),
        add: bool,
    }

    impl<L: Lanes> Tile<L> {
        /// A tile of `rows` rows (at most `L::ROWS`, 12).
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
                11 => self.run::<11, V, FULL>(),
                _ => self.run::<12, V, FULL>(),
            }
        }

        /// R rows x V registers of columns: acc = fma(A[i, k], B[k, :],
        /// acc) for k in order, then C = acc or C = C + acc. FULL: every
        /// lane is C's.
        #[inline(always)]
        unsafe fn run<const R: usize, const V: usize, const FULL: bool>(&self) {
            let (m0, m1) = self.masks;
            let lanes = |v: usize| if v == 0 { (m0, 0) } else { (m1, L::WIDTH) };
            let mut acc = [[L::zero(); V]; R];
            for kk in 0..self.kc {
                let bp = self.b.add(kk * self.ldb);
                let mut bv = [L::zero(); V];
                for (v, b) in bv.iter_mut().enumerate() {
                    let (mask, offset) = lanes(v);
                    *b = L::load(bp.add(offset), mask, FULL);
                }
                let ap = self.a.add(kk * self.csa);
                for (r, acc) in acc.iter_mut().enumerate() {
                    let av = L::splat(*ap.add(r * self.rsa));
                    for v in 0..V {
                        acc[v] = L::fma(av, bv[v], acc[v]);
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let cp = self.c.add(r * self.ldc);
                for (v, &sum) in acc.iter().enumerate() {
                    let (mask, offset) = lanes(v);
                    let p = cp.add(offset);
                    let value = if self.add {
                        L::add(L::load(p, mask, FULL), sum)
                    } else {
                        sum
                    };
                    L::store(p, value, mask, FULL);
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
        simd::on_every_path(|| {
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
                    }
                }
            }
        });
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
