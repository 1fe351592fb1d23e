//! Looking up loaded tensors by upstream name while building modules. Names were validated
//! against `names::expected_tensors` at load, so a miss here is a programming error.
use super::ops::{LayerNorm, Linear};
use crate::tensor::Tensor;
use std::collections::HashMap;

pub struct Params<'a> {
    pub map: &'a HashMap<String, Tensor>,
    pub prefix: String,
}

impl<'a> Params<'a> {
    pub fn new(map: &'a HashMap<String, Tensor>, prefix: &str) -> Self {
        Params { map, prefix: prefix.to_string() }
    }
    pub fn sub(&self, name: &str) -> Params<'a> {
        Params { map: self.map, prefix: self.key(name) }
    }
    fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() { name.to_string() } else { format!("{}.{name}", self.prefix) }
    }
    pub fn t(&self, name: &str) -> &'a Tensor {
        let k = self.key(name);
        self.map.get(&k).unwrap_or_else(|| panic!("validated weights lack '{k}'"))
    }
    pub fn linear(&self, name: &str) -> Linear {
        let p = self.sub(name);
        let b = p.map.get(&p.key("bias"));
        Linear::new(p.t("weight"), b)
    }
    pub fn layernorm(&self, name: &str, eps: f32) -> LayerNorm {
        let p = self.sub(name);
        LayerNorm::affine(p.t("weight"), p.t("bias"), eps)
    }
}
