//! Which instruction set the CPU backend's f32 math runs on: the packed GEMM's microkernel and
//! the build of the elementwise loops (`simd`).
//!
//! Every path computes the same numbers. The portable path is the reference: each GEMM output
//! is one fused multiply-add chain over k in order (`f32::mul_add`, correctly rounded with or
//! without FMA hardware), started from the bias (or 0) plus the old output when accumulating,
//! and the elementwise loops are plain Rust (the compiler never fuses or reorders float
//! operations). The AVX-512 and AVX2 + FMA kernels do exactly that arithmetic on wider
//! registers, so an f32 run gives the same bits on any x86-64 CPU with AVX2 + FMA, whichever
//! path it takes. matrixmultiply sums in another order, so its numbers differ: it is what an
//! x86-64 CPU without AVX2 + FMA takes by default (there `mul_add` is a library call per
//! element, far slower; `HILEWM_CPU_PATH=portable` still gives the same numbers), and it is kept
//! to compare against. Off x86-64 the portable path runs (`mul_add` is an instruction there).

/// The environment variable that forces a path (`avx512`, `avx2`, `portable` or
/// `matrixmultiply`); unset, the best path this CPU runs.
pub const PATH_ENV: &str = "HILEWM_CPU_PATH";

/// The f32 kernel path of the CPU backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CpuPath {
    /// Packed 12 x 32 AVX-512F microkernel.
    Avx512,
    /// Packed 6 x 16 AVX2 + FMA microkernel on the same panels.
    Avx2,
    /// Packed panels, scalar `mul_add` chains: the reference arithmetic.
    Portable,
    /// matrixmultiply's sgemm on the unpacked weights (another summation order).
    Matrixmultiply,
}

/// The elementwise loops' build (`simd::multiversion!`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Baseline,
}

impl CpuPath {
    pub const ALL: [CpuPath; 4] = [CpuPath::Avx512, CpuPath::Avx2, CpuPath::Portable, CpuPath::Matrixmultiply];

    pub fn name(self) -> &'static str {
        match self {
            CpuPath::Avx512 => "avx512",
            CpuPath::Avx2 => "avx2",
            CpuPath::Portable => "portable",
            CpuPath::Matrixmultiply => "matrixmultiply",
        }
    }

    /// For reports: what runs the GEMMs.
    pub fn describe(self) -> &'static str {
        match self {
            CpuPath::Avx512 => "packed AVX-512 (hilewm)",
            CpuPath::Avx2 => "packed AVX2+FMA (hilewm)",
            CpuPath::Portable => "packed portable (hilewm)",
            CpuPath::Matrixmultiply => "matrixmultiply",
        }
    }

    /// Whether linear layers run on packed panels (every path but matrixmultiply).
    pub fn packed(self) -> bool {
        self != CpuPath::Matrixmultiply
    }

    /// Whether this CPU can run the path.
    pub fn runs_here(self) -> bool {
        match self {
            CpuPath::Avx512 => cpu_has("avx512f"),
            CpuPath::Avx2 => cpu_has("avx2") && cpu_has("fma"),
            CpuPath::Portable | CpuPath::Matrixmultiply => true,
        }
    }

    /// The fastest path this CPU runs: a packed vector kernel, else on x86-64 matrixmultiply
    /// (see the module's docs), elsewhere the portable one.
    pub fn best() -> Self {
        let fallback = if cfg!(target_arch = "x86_64") { CpuPath::Matrixmultiply } else { CpuPath::Portable };
        [CpuPath::Avx512, CpuPath::Avx2].into_iter().find(|p| p.runs_here()).unwrap_or(fallback)
    }

    /// The path a value of `HILEWM_CPU_PATH` asks for (None: unset), or why it cannot run here.
    pub fn resolve(requested: Option<&str>) -> Result<Self, String> {
        let Some(v) = requested else { return Ok(Self::best()) };
        let names: Vec<&str> = Self::ALL.iter().map(|p| p.name()).collect();
        let p = Self::ALL
            .into_iter()
            .find(|p| p.name() == v)
            .ok_or_else(|| format!("{PATH_ENV}={v:?} is not a CPU path; use one of {}", names.join(", ")))?;
        if !p.runs_here() {
            return Err(format!("{PATH_ENV}={v}: this CPU cannot run it ({}); unset it to take {}", cpu_summary(), Self::best().name()));
        }
        Ok(p)
    }

    /// The elementwise build that goes with the path: the path's own instruction set, and for
    /// matrixmultiply the best this CPU has (so that a comparison of the GEMMs compares only them).
    pub fn isa(self) -> Isa {
        match self {
            CpuPath::Avx512 => Isa::Avx512,
            CpuPath::Avx2 => Isa::Avx2,
            CpuPath::Portable => Isa::Baseline,
            CpuPath::Matrixmultiply if CpuPath::Avx512.runs_here() => Isa::Avx512,
            CpuPath::Matrixmultiply if CpuPath::Avx2.runs_here() => Isa::Avx2,
            CpuPath::Matrixmultiply => Isa::Baseline,
        }
    }
}

fn resolved() -> &'static Result<CpuPath, String> {
    static PATH: std::sync::OnceLock<Result<CpuPath, String>> = std::sync::OnceLock::new();
    PATH.get_or_init(|| CpuPath::resolve(std::env::var(PATH_ENV).ok().as_deref()))
}

/// This process's path, decided once. A `HILEWM_CPU_PATH` that cannot be used is reported by
/// `check` (the CPU backend calls it before building a model); until then the best path stands.
pub fn path() -> CpuPath {
    resolved().clone().unwrap_or_else(|_| CpuPath::best())
}

/// Ok unless `HILEWM_CPU_PATH` names a path that is unknown or that this CPU cannot run.
pub fn check() -> crate::Result<()> {
    resolved().clone().map(|_| ()).map_err(crate::Error::input)
}

/// The elementwise loops' build in this process.
pub fn isa() -> Isa {
    path().isa()
}

/// Whether the CPU has an x86 feature (by its `is_x86_feature_detected!` name); false off x86-64.
pub fn cpu_has(feature: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match feature {
            "avx512f" => std::is_x86_feature_detected!("avx512f"),
            "avx512vl" => std::is_x86_feature_detected!("avx512vl"),
            "avx512bf16" => std::is_x86_feature_detected!("avx512bf16"),
            "avx2" => std::is_x86_feature_detected!("avx2"),
            "fma" => std::is_x86_feature_detected!("fma"),
            _ => false,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = feature;
        false
    }
}

/// Whether the CPU has what the bf16 kernel needs (AVX512-F, -VL and -BF16).
pub fn has_bf16_kernel_features() -> bool {
    ["avx512f", "avx512vl", "avx512bf16"].into_iter().all(cpu_has)
}

/// The vector features the paths depend on, as this CPU has them.
pub fn cpu_summary() -> String {
    let have: Vec<&str> = ["avx512f", "avx2", "fma"].into_iter().filter(|f| cpu_has(f)).collect();
    if have.is_empty() {
        "this CPU has none of AVX-512F, AVX2, FMA".into()
    } else {
        format!("this CPU has {}", have.join(", "))
    }
}

/// The environment variable that turns a test suite's skip for a missing CPU feature into a
/// failure: a comma list of features (`avx512f,avx512_bf16,avx2,fma`, /proc/cpuinfo or Rust
/// spelling), for machines where those paths must be exercised.
pub const REQUIRE_ENV: &str = "HILEWM_REQUIRE_CPU_FEATURES";

/// The features tests know, in Rust's spelling.
const KNOWN: [&str; 5] = ["avx512f", "avx512vl", "avx512bf16", "avx2", "fma"];

/// The features `HILEWM_REQUIRE_CPU_FEATURES` lists, or the name it gives that is not one.
pub fn required_features() -> Result<Vec<String>, String> {
    let Ok(v) = std::env::var(REQUIRE_ENV) else { return Ok(Vec::new()) };
    v.split(',')
        .map(|f| f.trim())
        .filter(|f| !f.is_empty())
        .map(|f| {
            let rust = f.replace('_', "");
            if KNOWN.contains(&rust.as_str()) {
                Ok(rust)
            } else {
                Err(format!("{REQUIRE_ENV}: {f:?} is not a feature the tests know ({})", KNOWN.join(", ")))
            }
        })
        .collect()
}

/// For test suites: a test that cannot run because `feature` is missing (`why`: the CPU lacks
/// it, or the environment turned it off) calls this. It fails (panics) when
/// `HILEWM_REQUIRE_CPU_FEATURES` lists the feature or cannot be read; otherwise it says what was
/// skipped on the real stderr, past the test harness's capture, so every run shows it.
pub fn skip_unless_required(feature: &str, what: &str, why: &str) {
    match required_features() {
        Err(e) => panic!("{e}"),
        Ok(req) if req.iter().any(|r| *r == feature.replace('_', "")) => panic!("{what} needs {feature}: {why}, and {REQUIRE_ENV} requires it"),
        Ok(_) => {
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "\n*** SKIPPED {what}: needs {feature}: {why} ***");
        }
    }
}

/// Why a test of a missing x86 feature cannot run, for `skip_unless_required`.
pub fn lacking() -> String {
    format!("not on this CPU ({})", cpu_summary())
}

/// For test suites: the packed paths to compare, the portable reference first, then each vector
/// path this CPU runs; each one it lacks is reported as skipped by `what` (or fails when
/// required, `skip_unless_required`).
pub fn testable_paths(what: &str) -> Vec<CpuPath> {
    let mut paths = vec![CpuPath::Portable];
    for (p, feature) in [(CpuPath::Avx2, "avx2"), (CpuPath::Avx512, "avx512f")] {
        if p.runs_here() {
            paths.push(p);
        } else {
            skip_unless_required(feature, &format!("{what} on the {} path", p.name()), &lacking());
        }
    }
    paths
}

/// One line on the kernel paths: which this CPU runs, which not (their tests are skipped).
pub fn paths_summary() -> String {
    let mut ran = vec![];
    let mut skipped = vec![];
    for p in [CpuPath::Avx512, CpuPath::Avx2, CpuPath::Portable] {
        if p.runs_here() { ran.push(p.name()) } else { skipped.push(p.name()) }
    }
    if has_bf16_kernel_features() { ran.push("bf16") } else { skipped.push("bf16") }
    let none = if skipped.is_empty() { "none".to_string() } else { skipped.join(", ") };
    format!("CPU kernel paths this CPU runs: {}; not on this CPU (their tests skip): {none}", ran.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_resolve_to_a_path_or_say_why_not() {
        assert_eq!(CpuPath::resolve(None), Ok(CpuPath::best()));
        assert_eq!(CpuPath::resolve(Some("portable")), Ok(CpuPath::Portable));
        assert_eq!(CpuPath::resolve(Some("matrixmultiply")), Ok(CpuPath::Matrixmultiply));
        let e = CpuPath::resolve(Some("sse9")).unwrap_err();
        assert!(e.contains("\"sse9\" is not a CPU path") && e.contains("avx512, avx2, portable, matrixmultiply"), "{e}");
        for p in [CpuPath::Avx512, CpuPath::Avx2] {
            match CpuPath::resolve(Some(p.name())) {
                Ok(got) => assert!(got == p && p.runs_here()),
                Err(e) => assert!(!p.runs_here() && e.contains("this CPU cannot run it") && e.contains("this CPU has"), "{e}"),
            }
        }
    }

    /// The best path agrees with /proc/cpuinfo's flags where Linux provides them.
    #[test]
    fn best_path_follows_the_cpu_flags() {
        let Ok(info) = std::fs::read_to_string("/proc/cpuinfo") else { return };
        let Some(flags) = info.lines().find(|l| l.starts_with("flags")) else { return };
        let has = |f: &str| flags.split_whitespace().any(|w| w == f);
        let want = if has("avx512f") {
            CpuPath::Avx512
        } else if has("avx2") && has("fma") {
            CpuPath::Avx2
        } else {
            CpuPath::Matrixmultiply
        };
        assert_eq!(CpuPath::best(), want, "{flags}");
    }
}
