//! Eval cells with the discrete high-level solver on a VQ model (tests/fixtures/tiny-vq): over
//! a Gaussian preset by `--set high.solver.kind=discrete`, from the codebook and from the bank's
//! code sequences (which the cell builds as for hilewm-c), and refused on a continuous model;
//! the forecast diagnostic over the bank's code sequences.
use super::reliability::{hilewm, setup};

const DISCRETE: [&str; 8] = [
    "--set", "high.solver.kind=discrete", "--set", "high.solver.samples=12", "--set", "high.solver.iterations=2", "--set", "high.solver.topk=3",
];

fn discrete_eval(weights: &str, extra: &[&str]) -> (bool, String) {
    let s = setup();
    let base = [
        "eval", "--weights", weights, "--dataset", &s.dataset, "--variant", "hilewm", "--preset", "pusht-d25-staged", "--episodes", "2", "--threads", "1",
        "--set", "low.cem.samples=8", "--set", "low.cem.iterations=1", "--set", "low.cem.topk=2",
    ];
    hilewm(&[&base[..], &DISCRETE[..], extra].concat())
}

fn vq_model() -> String {
    format!("{}/tests/fixtures/tiny-vq/model.safetensors", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn a_vq_model_plans_staged_over_its_codebook_and_over_the_banks_code_sequences() {
    for source in ["codebook", "bank"] {
        let set = format!("high.solver.source={source}");
        let (ok, text) = discrete_eval(&vq_model(), &["--set", &set, "--set", "high.solver.bank_size=32"]);
        assert!(ok, "{source}: {text}");
        assert!(text.contains("hilewm staged, high discrete 12x2 k3"), "{source}: {text}");
        assert!(text.contains("(0/2)") || text.contains("(1/2)") || text.contains("(2/2)"), "{source}: {text}");
    }
}

#[test]
fn the_discrete_solver_on_a_continuous_model_names_the_missing_codebook() {
    let (ok, text) = discrete_eval(&setup().model, &[]);
    assert!(!ok, "{text}");
    assert!(text.contains("plans over a VQ codebook"), "{text}");
}

#[test]
fn the_forecast_diagnostic_plans_over_the_banks_code_sequences() {
    // The diagnostic's open-loop CEM column needs the bank the discrete solver draws from, as an
    // eval cell builds it; without it the command failed asking for a bank.
    let s = setup();
    let out = s.dir.join("diag-vq-bank.json");
    let (model, out_arg) = (vq_model(), out.to_str().unwrap().to_string());
    let args = [
        &["diagnose", "--weights", &model, "--dataset", &s.dataset, "--variant", "hilewm", "--d", "50", "--h-h", "2", "--pairs", "4", "--threads", "1"][..],
        &["--out", &out_arg, "--set", "high.solver.source=bank", "--set", "high.solver.bank_size=32"],
        &DISCRETE[..],
    ]
    .concat();
    let (ok, text) = hilewm(&args);
    assert!(ok, "{text}");
    assert!(text.contains("discrete high-level CEM"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let cem: Vec<f64> = v["open_loop_cem"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(cem.len(), 2);
    assert!(cem.iter().all(|x| x.is_finite() && *x >= 0.0), "{cem:?}");
}
