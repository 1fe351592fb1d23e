//! Which precisions the CPU backend runs: f32 everywhere; bf16 GEMM operands where the CPU has
//! AVX512-BF16 (`model::gemm_bf16`). AMX-BF16 (`tdpbf16ps`) has no kernel: no machine this
//! project runs on has it, and a kernel none of them can run would be untested. A refusal says
//! what this CPU has, from runtime detection.
use super::precision::Precision;
use crate::model::gemm_bf16;
use crate::{Error, Result};

/// The bf16 matrix instructions this CPU offers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Bf16Support {
    /// AMX-BF16 (cpuid leaf 7, EDX bit 22). Linux also asks a process to request the tile
    /// state (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`) before using it.
    pub amx_bf16: bool,
    /// AVX512-BF16 (`vdpbf16ps`), with the AVX512-F and -VL the kernel also uses.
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
            Bf16Support { amx_bf16, avx512_bf16: gemm_bf16::cpu_has_avx512_bf16() }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Bf16Support::default()
        }
    }

    /// What this CPU has, for a refusal.
    pub fn describe(&self) -> String {
        match (self.amx_bf16, self.avx512_bf16) {
            (false, false) => "this CPU has neither AVX512-BF16 nor AMX-BF16".into(),
            (true, true) => "this CPU has AVX512-BF16 and AMX-BF16".into(),
            (true, false) => "this CPU has AMX-BF16 but not AVX512-BF16, and hilewm's AMX kernel is not built".into(),
            (false, true) => "this CPU has AVX512-BF16".into(),
        }
    }
}

/// The CPU GEMMs' operand type at precision `p` (f16 has none: `check` refuses it).
pub fn operands(p: Precision) -> gemm_bf16::Operands {
    if p == Precision::Bf16 { gemm_bf16::Operands::Bf16 } else { gemm_bf16::Operands::F32 }
}

/// Ok where the CPU backend runs `p` on a CPU with `cpu`; otherwise why not.
pub fn check(p: Precision, cpu: Bf16Support) -> Result<()> {
    match p {
        Precision::F32 => Ok(()),
        Precision::Bf16 if cpu.avx512_bf16 && gemm_bf16::available() => Ok(()),
        Precision::Bf16 if cpu.avx512_bf16 => Err(Error::input(format!(
            "--precision bf16: {}=off turns the CPU backend's bf16 kernel off; unset it, or use --precision f32",
            gemm_bf16::BF16_ENV
        ))),
        Precision::Bf16 => Err(Error::input(format!(
            "--precision bf16: the CPU backend's bf16 kernel needs AVX512-BF16 (vdpbf16ps); {}; use --precision f32",
            cpu.describe()
        ))),
        Precision::F16 => Err(Error::input(
            "--precision f16: the CPU backend runs f32 and bf16; f16 is the GPU backend's (--backend gpu, on an adapter with shader-f16)",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bf16_runs_with_avx512_bf16_and_refusals_say_what_the_cpu_lacks() {
        let none = Bf16Support::default();
        assert!(check(Precision::F32, none).is_ok());
        let e = check(Precision::Bf16, none).unwrap_err().to_string();
        assert!(e.contains("needs AVX512-BF16") && e.contains("neither AVX512-BF16 nor AMX-BF16"), "{e}");
        let amx = Bf16Support { amx_bf16: true, avx512_bf16: false };
        let e = check(Precision::Bf16, amx).unwrap_err().to_string();
        assert!(e.contains("AMX kernel is not built"), "{e}");
        let avx = Bf16Support { amx_bf16: false, avx512_bf16: true };
        assert_eq!(check(Precision::Bf16, avx).is_ok(), gemm_bf16::available());
        let e = check(Precision::F16, none).unwrap_err().to_string();
        assert!(e.contains("f32 and bf16") && e.contains("--backend gpu") && e.contains("shader-f16"), "{e}");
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
