//! Solvers and policies on analytic costs and stub models, the evaluation cell, e2e evals.
//! One test binary per area (each file below was its own binary): one build and link.
#[path = "../plan_stub/mod.rs"]
mod stub;
mod plan_cem;
mod plan_cpu;
mod plan_empirical;
mod plan_eval;
mod plan_eval_e2e;
mod plan_policy;
mod plan_protocol;
mod plan_discrete;
