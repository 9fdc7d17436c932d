//! Elementwise loops compiled for the CPU's widest vector extension.
//!
//! The crate is built for baseline x86-64 (SSE2), so that one binary runs
//! on every machine. matrixmultiply picks its AVX2 or AVX-512 kernel at run
//! time, but our own loops (the GRU's gates, bias adds, Adam) ran at four
//! lanes, and on an AVX-512 machine they took as long as the products. A
//! function declared through `vectorised!` is compiled three times, for
//! AVX-512, for AVX2 and for the baseline, and each call runs the widest
//! variant the CPU has.
//!
//! **Results do not depend on the variant.** The loops are plain IEEE
//! arithmetic (add, multiply, divide, square root, compare, select), which
//! every vector width rounds alike, and Rust never fuses a multiply and an
//! add into an FMA on its own, so enabling `fma` changes no value; sums
//! whose order matters stay sequential. Tests run the kernels and a whole
//! training run on every variant the machine has and compare the bits.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::OnceLock;

/// Which compiled variant of a `vectorised!` function runs, narrowest
/// first (the order `available` compares in).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Path {
    /// The crate's baseline build (SSE2 on x86-64).
    Baseline,
    /// AVX2 and FMA: eight f32 lanes.
    Avx2,
    /// AVX-512 (F, BW, DQ, VL): sixteen f32 lanes.
    Avx512,
}

impl Path {
    /// The widest variant this CPU runs (detected once).
    pub fn best() -> Self {
        static BEST: OnceLock<Path> = OnceLock::new();
        *BEST.get_or_init(detect)
    }

    /// Whether this CPU runs `self`.
    pub fn available(self) -> bool {
        self <= Path::best()
    }

    /// The variant's name, as `concomm bench-update` reports it.
    pub fn name(self) -> &'static str {
        match self {
            Path::Baseline => "baseline",
            Path::Avx2 => "avx2",
            Path::Avx512 => "avx512",
        }
    }
}

fn detect() -> Path {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx512bw") && has!("avx512dq") && has!("avx512vl") {
            return Path::Avx512;
        }
        if has!("avx2") && has!("fma") {
            return Path::Avx2;
        }
    }
    Path::Baseline
}

/// 0: no override; otherwise 1 + the forced path's discriminant.
static FORCED: AtomicU8 = AtomicU8::new(0);

/// The variant that `vectorised!` functions run now: the forced one (see
/// [`force`]) where this CPU has it, else the best.
#[inline]
pub fn current() -> Path {
    match FORCED.load(Ordering::Relaxed) {
        1 => Path::Baseline,
        2 if Path::Avx2.available() => Path::Avx2,
        3 if Path::Avx512.available() => Path::Avx512,
        _ => Path::best(),
    }
}

/// Makes every thread run `path` (where the CPU has it; `None` restores the
/// best). For the tests that compare the variants' bits and for
/// benchmarks: results are the same whichever runs.
pub fn force(path: Option<Path>) {
    FORCED.store(path.map_or(0, |p| 1 + p as u8), Ordering::Relaxed);
}

/// Declares `fn name<T: Real>(args) -> R { body }` compiled three times
/// (AVX-512, AVX2, baseline); a call runs [`current`]'s variant. Keep the
/// loops in the body itself or in `#[inline(always)]` functions it calls:
/// code behind a call that is not inlined keeps the baseline width.
macro_rules! vectorised {
    ($(#[$attr:meta])* $vis:vis fn $name:ident<T: Real>($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$attr])*
        $vis fn $name<T: Real>($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn kernel<T: Real>($($arg: $ty),*) $(-> $ret)? $body

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn avx512<T: Real>($($arg: $ty),*) $(-> $ret)? {
                kernel($($arg),*)
            }

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn avx2<T: Real>($($arg: $ty),*) $(-> $ret)? {
                kernel($($arg),*)
            }

            match $crate::nn::simd::current() {
                // SAFETY: `current` returns a variant only where the CPU
                // has its features.
                #[cfg(target_arch = "x86_64")]
                $crate::nn::simd::Path::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                $crate::nn::simd::Path::Avx2 => unsafe { avx2($($arg),*) },
                _ => kernel($($arg),*),
            }
        }
    };
}
pub(crate) use vectorised;

/// Serialises the tests that force a variant (the override is global).
#[cfg(test)]
pub(crate) static TEST_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `f` on every variant this CPU has and returns the results, the
/// baseline first.
#[cfg(test)]
pub(crate) fn on_every_path<R>(mut f: impl FnMut() -> R) -> Vec<(Path, R)> {
    let _guard = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut out = Vec::new();
    for path in [Path::Baseline, Path::Avx2, Path::Avx512] {
        if path.available() {
            force(Some(path));
            out.push((path, f()));
        }
    }
    force(None);
    out
}

#[cfg(test)]
mod tests {
    use super::super::real::{fast_exp_f32, Real};
    use super::*;

    vectorised! {
        fn squash<T: Real>(x: &[T], y: &mut [T]) {
            for (y, &x) in y.iter_mut().zip(x) {
                *y = (T::one() / (T::one() + (-x).fast_exp())).sqrt() * x + x;
            }
        }
    }

    #[test]
    fn every_variant_gives_the_baseline_bits() {
        let x: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.013).collect();
        let runs = on_every_path(|| {
            let mut y = vec![0.0f32; x.len()];
            squash(&x, &mut y);
            y
        });
        let base = &runs[0].1;
        assert!(base
            .iter()
            .zip(&x)
            .all(|(&y, &x)| y == (1.0 / (1.0 + fast_exp_f32(-x))).sqrt() * x + x));
        for (path, y) in &runs[1..] {
            let same = base.iter().zip(y).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{path:?} differs from the baseline");
        }
    }

    #[test]
    fn the_best_variant_is_available_and_ordered() {
        assert!(Path::best().available());
        assert!(Path::Baseline.available());
        assert!(Path::Baseline < Path::Avx2 && Path::Avx2 < Path::Avx512);
    }
}
