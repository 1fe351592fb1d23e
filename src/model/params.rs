//! Looking up loaded tensors by upstream name while building modules. Names were validated
//! against `names::expected_tensors` at load, so a miss here is a programming error.
use super::gemm_bf16::Operands;
use super::ops::{LayerNorm, Linear};
use crate::tensor::Tensor;
use std::collections::HashMap;

pub struct Params<'a> {
    pub map: &'a HashMap<String, Tensor>,
    pub prefix: String,
    /// The operand type of every Linear built from here.
    pub operands: Operands,
}

impl<'a> Params<'a> {
    pub fn new(map: &'a HashMap<String, Tensor>, prefix: &str) -> Self {
        Self::with_operands(map, prefix, Operands::F32)
    }
    pub fn with_operands(map: &'a HashMap<String, Tensor>, prefix: &str, operands: Operands) -> Self {
        Params { map, prefix: prefix.to_string(), operands }
    }
    pub fn sub(&self, name: &str) -> Params<'a> {
        Params { map: self.map, prefix: self.key(name), operands: self.operands }
    }
    fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) }
    }
    pub fn t(&self, name: &str) -> &'a Tensor {
        let k = self.key(name);
        self.map.get(&k).unwrap_or_else(|| panic!("validated weights lack '{k}'"))
    }
    /// A tensor the module may lack (a Linear's bias).
    pub fn get(&self, name: &str) -> Option<&'a Tensor> {
        self.map.get(&self.key(name))
    }
    pub fn linear(&self, name: &str) -> Linear {
        let p = self.sub(name);
        Linear::new_with(p.t("weight"), p.get("bias"), self.operands)
    }
    /// A Linear of weights laid out by the caller (convolutions, fused projections), with this
    /// tree's operand type.
    pub fn linear_from(&self, w: Vec<f32>, b: Option<Vec<f32>>, din: usize, dout: usize) -> Linear {
        Linear::from_parts_with(w, b, din, dout, self.operands)
    }
    pub fn layernorm(&self, name: &str, eps: f32) -> LayerNorm {
        let p = self.sub(name);
        LayerNorm::affine(p.t("weight"), p.t("bias"), eps)
    }
}
