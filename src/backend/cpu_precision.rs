//! Which precisions the CPU backend runs: f32 only, for now. A bf16 path wants AMX-BF16
//! (`tdpbf16ps`) or AVX512-BF16 (`vdpbf16ps`); neither the development nor the CI machine has
//! either, so no bf16 kernel is built (one that no machine here can run would be untested).
//! The refusal says what this CPU has, from runtime detection.
use super::precision::Precision;
use crate::{Error, Result};

/// The bf16 matrix instructions this CPU offers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Bf16Support {
    /// AMX-BF16 (cpuid leaf 7, EDX bit 22). Linux also asks a process to request the tile
    /// state (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`) before using it.
    pub amx_bf16: bool,
    /// AVX512-BF16 (`vdpbf16ps`).
    pub avx512_bf16: bool,
}

impl Bf16Support {
    /// This CPU's, detected at run time.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{__cpuid, __cpuid_count};
            // Leaf 7 exists only when the highest basic leaf (leaf 0's EAX) reaches it.
            #[allow(unused_unsafe)]
            let amx_bf16 = unsafe { __cpuid(0).eax >= 7 && (__cpuid_count(7, 0).edx >> 22) & 1 == 1 };
            Bf16Support { amx_bf16, avx512_bf16: std::arch::is_x86_feature_detected!("avx512bf16") }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Bf16Support::default()
        }
    }

    /// "neither AMX-BF16 nor AVX512-BF16", or what it has.
    pub fn describe(&self) -> String {
        match (self.amx_bf16, self.avx512_bf16) {
            (false, false) => "this CPU has neither AMX-BF16 nor AVX512-BF16".into(),
            (true, true) => "this CPU has AMX-BF16 and AVX512-BF16, but no kernel for them is built yet".into(),
            (true, false) => "this CPU has AMX-BF16, but no kernel for it is built yet".into(),
            (false, true) => "this CPU has AVX512-BF16, but no kernel for it is built yet".into(),
        }
    }
}

/// Ok for f32; otherwise the reason the CPU backend cannot run `p`, naming what this CPU has.
pub fn check(p: Precision, cpu: Bf16Support) -> Result<()> {
    match p {
        Precision::F32 => Ok(()),
        Precision::Bf16 => Err(Error::input(format!(
            "--precision bf16: the CPU backend's bf16 path is not built yet; {} (it runs f32 only)",
            cpu.describe()
        ))),
        Precision::F16 => Err(Error::input(
            "--precision f16: the CPU backend runs f32 only; f16 is the GPU backend's (--backend gpu, on an adapter with shader-f16)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_f32_runs_and_refusals_say_what_the_cpu_lacks() {
        let none = Bf16Support::default();
        assert!(check(Precision::F32, none).is_ok());
        let e = check(Precision::Bf16, none).unwrap_err().to_string();
        assert!(e.contains("bf16 path is not built yet") && e.contains("neither AMX-BF16 nor AVX512-BF16"), "{e}");
        let amx = Bf16Support { amx_bf16: true, avx512_bf16: false };
        let e = check(Precision::Bf16, amx).unwrap_err().to_string();
        assert!(e.contains("has AMX-BF16, but no kernel"), "{e}");
        let e = check(Precision::F16, none).unwrap_err().to_string();
        assert!(e.contains("f32 only") && e.contains("--backend gpu") && e.contains("shader-f16"), "{e}");
    }

    /// The detection agrees with /proc/cpuinfo's flags where Linux provides them.
    #[test]
    fn detection_matches_proc_cpuinfo() {
        let Ok(info) = std::fs::read_to_string("/proc/cpuinfo") else { return };
        let Some(flags) = info.lines().find(|l| l.starts_with("flags")) else { return };
        let has = |f: &str| flags.split_whitespace().any(|w| w == f);
        let d = Bf16Support::detect();
        assert_eq!(d.avx512_bf16, has("avx512_bf16"), "{flags}");
        assert_eq!(d.amx_bf16, has("amx_bf16"), "{flags}");
    }
}
