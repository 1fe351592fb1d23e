//! Runtime dispatch of the elementwise loops (norms, modulation, GELU, attention) to AVX-512 and
//! AVX2 builds of the same code. The crate is compiled for baseline x86-64 (SSE2) so that it
//! runs on any x86-64 machine; these loops then run 4 lanes wide and, beside the packed GEMM,
//! took a fifth of a rollout. The body is written once: `multiversion!` compiles it three times
//! and picks the build of this process's CPU path (`cpu_path::isa`). Vectorised or not, the
//! operations and their order are the same (Rust never fuses or reassociates float operations,
//! also where FMA is enabled), so the results are identical.

/// `multiversion! { pub fn name(args) -> R { body } }`: `body` is inlined into an `avx512f`
/// function, an `avx2,fma` one and a plain one. Helpers the body calls should be `#[inline]` so
/// they are compiled into the fast versions too.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                match $crate::model::cpu_path::isa() {
                    // SAFETY: `isa` names an instruction set this CPU has (`CpuPath::runs_here`).
                    $crate::model::cpu_path::Isa::Avx512 => return unsafe { avx512($($arg),*) },
                    $crate::model::cpu_path::Isa::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::model::cpu_path::Isa::Baseline => {}
                }
            }
            body($($arg),*)
        }
    };
}
