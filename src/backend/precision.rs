//! The precision a backend runs the model's GEMMs and attention in (`--precision`). f32 is
//! the reference; the reduced precisions store the GEMM and attention operands narrower and
//! accumulate in f32, while norms, softmax, residuals, activations and costs stay f32.
//! Which backend offers which: docs/gpu.md.
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Precision {
    #[default]
    #[serde(rename = "f32")]
    F32,
    #[serde(rename = "bf16")]
    Bf16,
    #[serde(rename = "f16")]
    F16,
}

impl Precision {
    pub const ALL: [Precision; 3] = [Precision::F32, Precision::Bf16, Precision::F16];

    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
            Precision::F16 => "f16",
        }
    }

    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| Error::config(format!("unknown precision '{s}' (known: f32, bf16, f16)")))
    }

    /// For `skip_serializing_if`: f32 cells keep the hashes they had before precisions existed.
    pub fn is_f32(&self) -> bool {
        *self == Precision::F32
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_refused() {
        for p in Precision::ALL {
            assert_eq!(Precision::parse(p.name()).unwrap(), p);
            assert_eq!(serde_json::to_string(&p).unwrap(), format!("\"{p}\""));
        }
        let e = Precision::parse("fp8").unwrap_err().to_string();
        assert!(e.contains("fp8") && e.contains("f32, bf16, f16"), "{e}");
        assert_eq!(Precision::default(), Precision::F32);
    }
}
