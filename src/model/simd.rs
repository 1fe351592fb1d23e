//! Runtime dispatch of the elementwise loops (norms, modulation, GELU, attention) to an
//! AVX-512 build of the same code. The crate is compiled for baseline x86-64 (SSE2) so that it
//! runs on any x86-64 machine; these loops then run 4 lanes wide and, beside the AVX-512 GEMM,
//! took a fifth of a rollout. The body is written once: `multiversion!` compiles it twice and
//! picks at run time (the same switch as the GEMM, `gemm::available`). Vectorised or not, the
//! operations and their order are the same, so the results are identical.

/// `multiversion! { pub fn name(args) -> R { body } }`: `body` is inlined into an
/// `avx512f` function used when the CPU has it, and into a plain one otherwise. Helpers the
/// body calls should be `#[inline]` so they are compiled into the fast version too.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn fast($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if $crate::model::gemm::available() {
                    // SAFETY: `available` checked that this CPU has AVX-512F.
                    return unsafe { fast($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
