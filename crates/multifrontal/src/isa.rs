//! femor's own loops compiled for the widest vector instructions the processor has.
//!
//! The crate is built for baseline x86-64, so without help its loops (the panel's column
//! passes, the pivot search, the assembly of fronts, the equilibration) use two-lane SSE2
//! while faer's kernels pick AVX-512 at run time. `multiversion!` compiles a function's
//! body three times — baseline, x86-64-v3 (AVX2, FMA) and x86-64-v4 (AVX-512) — and calls
//! the widest one the processor runs. These hot loops are where a build of everything
//! for the processor (`-C target-cpu=native`) differs from the baseline build (the
//! measurement: docs/performance-notes.md).
//!
//! (Rust 1.89 on: the AVX-512 target features and safe `#[target_feature]` functions.)
//!
//! Every version computes the same sums in the same order: Rust never fuses a · b + c
//! into one multiply-add nor reorders a sum or a maximum, whatever the instruction set,
//! so the factor is the same bit for bit on any x86-64 processor (tested on every level
//! the processor has for the panel's loops in `dense`, the equilibration's row maxima in
//! `dist` and a dot product below).

use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set level of x86-64.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// baseline x86-64 (SSE2), and every other architecture
    Base,
    /// x86-64-v3: AVX2, FMA, BMI1/2, LZCNT, POPCNT
    V3,
    /// x86-64-v4: v3 and AVX-512 F, VL, DQ, BW
    V4,
}

/// The level detected, cached (0: not yet).
static DETECTED: AtomicU8 = AtomicU8::new(0);

/// The widest level this processor runs.
pub fn level() -> Level {
    match DETECTED.load(Ordering::Relaxed) {
        1 => Level::Base,
        2 => Level::V3,
        3 => Level::V4,
        _ => {
            let l = detect();
            DETECTED.store(l as u8 + 1, Ordering::Relaxed);
            l
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn detect() -> Level {
    use std::arch::is_x86_feature_detected as has;
    let v3 = has!("avx2") && has!("fma") && has!("bmi1") && has!("bmi2") && has!("lzcnt") && has!("popcnt");
    let v4 = v3 && has!("avx512f") && has!("avx512vl") && has!("avx512dq") && has!("avx512bw");
    if v4 {
        Level::V4
    } else if v3 {
        Level::V3
    } else {
        Level::Base
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detect() -> Level {
    Level::Base
}

/// The levels this processor runs, narrowest first (for tests that compare them).
#[cfg(test)]
pub(crate) fn levels() -> Vec<Level> {
    [Level::Base, Level::V3, Level::V4].into_iter().filter(|&l| l <= level()).collect()
}

/// `multiversion! { fn name / name_at(args) -> T { body } }` defines `name(args)`, which
/// runs `body` compiled for the widest [`Level`] this processor has, and `name_at(level,
/// args)`, which runs it compiled for `level` (or for the widest one the processor has,
/// when it lacks `level`). No generics; callees of the body run at the level only where
/// they are inlined into it (`#[inline(always)]`).
macro_rules! multiversion {
    ($(#[$attr:meta])* $vis:vis fn $name:ident / $name_at:ident ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$attr])*
        #[inline]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            $name_at($crate::isa::level(), $($arg),*)
        }

        #[allow(dead_code)]
        $vis fn $name_at(level: $crate::isa::Level, $($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
                fn v4($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,popcnt")]
                fn v3($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                match level.min($crate::isa::level()) {
                    // SAFETY: the processor has every feature of this level (detected)
                    $crate::isa::Level::V4 => return unsafe { v4($($arg),*) },
                    // SAFETY: as above
                    $crate::isa::Level::V3 => return unsafe { v3($($arg),*) },
                    $crate::isa::Level::Base => {}
                }
            }
            let _ = level;
            body($($arg),*)
        }
    };
}

pub(crate) use multiversion;

#[cfg(test)]
mod tests {
    use super::*;

    /// What the module docs describe, run.
    #[test]
    fn the_module_example_runs() {
        // what this processor runs: AVX-512, AVX2 with FMA, or baseline x86-64 (SSE2)
        let l = level();
        assert!(matches!(l, Level::V4 | Level::V3 | Level::Base));
    }

    multiversion! {
        /// Σ xᵢ yᵢ in one chain: the order of the sum fixed
        fn dot / dot_at(x: &[f64], y: &[f64]) -> f64 {
            x.iter().zip(y).fold(0.0, |s, (a, b)| s + a * b)
        }
    }

    #[test]
    fn every_level_gives_the_same_bits() {
        let x: Vec<f64> = (0..1001).map(|i| ((i * 7919) % 1013) as f64 / 7.0 - 60.0).collect();
        let y: Vec<f64> = (0..1001).map(|i| 1.0 / (1.0 + i as f64)).collect();
        let base = dot_at(Level::Base, &x, &y);
        for l in levels() {
            assert_eq!(dot_at(l, &x, &y).to_bits(), base.to_bits(), "{l:?}");
        }
        assert_eq!(dot(&x, &y).to_bits(), base.to_bits());
    }

    #[test]
    fn the_level_is_detected_once_and_kept() {
        let l = level();
        assert_eq!(level(), l);
        assert_eq!(*levels().last().unwrap(), l);
    }
}
