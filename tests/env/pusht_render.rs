//! Renderer: colours at known points of the 512 scene, resized frames, golden PNGs.
//! Re-bless the goldens with `HILEWM_BLESS=1 cargo test --test env pusht_render` after an
//! intended change, and look at them.
use hilewm::env::pusht::render::*;
use hilewm::env::pusht::{render_scene, Renderer, State};

fn px(scene: &[u8], x: usize, y: usize) -> [u8; 3] {
    let i = (y * SCENE + x) * 3;
    [scene[i], scene[i + 1], scene[i + 2]]
}

const S1: State = State([120.0, 400.0, 330.0, 150.0, 0.0, 0.0, 0.0]);

#[test]
fn scene_colours_at_known_points() {
    let sc = render_scene(&S1);
    assert_eq!(sc.len(), 512 * 512 * 3);
    assert_eq!(px(&sc, 100, 100), WHITE);
    // Walls: segments at x = 5 / 506 and y = 5 / 506, 4 px thick.
    assert_eq!(px(&sc, 5, 300), WALL_COLOR);
    assert_eq!(px(&sc, 300, 506), WALL_COLOR);
    assert_eq!(px(&sc, 9, 300), WHITE);
    // Goal T at (256, 256, pi/4): the middle of its bar, 15 px down its local y axis.
    let (gx, gy) = (256.0 - 15.0 * (std::f64::consts::FRAC_PI_4).sin(), 256.0 + 15.0 * (std::f64::consts::FRAC_PI_4).cos());
    assert_eq!(px(&sc, gx as usize, gy as usize), GOAL_COLOR);
    // Agent: inner disc at its centre, outer ring 13 px out.
    assert_eq!(px(&sc, 120, 400), AGENT_INNER_COLOR);
    assert_eq!(px(&sc, 133, 400), AGENT_COLOR);
    assert_eq!(px(&sc, 137, 400), WHITE);
    // Block at (330, 150), angle 0: fill inside the stem, edge along the bar's top (y = 150).
    assert_eq!(px(&sc, 330, 220), BLOCK_FILL);
    assert_eq!(px(&sc, 300, 150), BLOCK_EDGE);
    assert_eq!(px(&sc, 300, 146), WHITE);
    assert_eq!(px(&sc, 360, 200), WHITE, "beside the stem, below the bar");
}

#[test]
fn block_is_drawn_over_the_agent_and_goal() {
    let s = State([256.0, 256.0, 256.0, 240.0, 0.0, 0.0, 0.0]);
    let sc = render_scene(&s);
    assert_eq!(px(&sc, 256, 256), BLOCK_FILL);
}

#[test]
fn resized_frames_match_the_scene_at_full_size_and_are_deterministic() {
    let r = Renderer::new(512).unwrap();
    assert_eq!(r.render(&S1), render_scene(&S1));
    let r = Renderer::new(224).unwrap();
    let a = r.render_batch(&[S1, S1, State([300.0, 300.0, 200.0, 200.0, 2.0, 0.0, 0.0])]);
    assert_eq!(a.len(), 3 * 224 * 224 * 3);
    let n = 224 * 224 * 3;
    assert_eq!(&a[..n], &a[n..2 * n]);
    assert_eq!(&a[..n], r.render(&S1).as_slice(), "the scratch canvas is restored between frames");
    let e = Renderer::new(0).err().unwrap().to_string();
    assert!(e.contains("render size 0 (expected 1..=4096)"), "{e}");
}

#[test]
fn bilinear_resize_blends_neighbours() {
    // At 256 px each output pixel averages a 2x2 block of the scene (taps at 2o, 2o+1, w = 0.5).
    let r = Renderer::new(256).unwrap();
    let sc = render_scene(&S1);
    let f = r.render(&S1);
    for (ox, oy) in [(60, 200), (66, 200), (165, 75), (2, 150)] {
        for c in 0..3 {
            let sum: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)].iter().map(|(dx, dy)| px(&sc, 2 * ox + dx, 2 * oy + dy)[c] as u32).sum();
            let want = (sum as f32 / 4.0 + 0.5) as u8;
            assert!((f[(oy * 256 + ox) * 3 + c] as i32 - want as i32).abs() <= 1, "pixel ({ox},{oy})");
        }
    }
}

/// Whether to rewrite the golden images, from the values of `HILEWM_BLESS` and `CI`: only
/// `HILEWM_BLESS=1` blesses (a `0` or `false` that blessed would turn the comparison into one with
/// the file just written), and never under `CI=true`, where a golden must be compared, not made.
fn bless_mode(bless: Option<&str>, ci: Option<&str>) -> Result<bool, String> {
    match (bless, ci) {
        (None, _) => Ok(false),
        (Some("1"), Some("true")) => Err("HILEWM_BLESS=1 is refused under CI=true: CI compares the golden images, it never rewrites them".into()),
        (Some("1"), _) => Ok(true),
        (Some(v), _) => Err(format!("HILEWM_BLESS={v:?}: only HILEWM_BLESS=1 rewrites the golden images (unset it to compare)")),
    }
}

fn golden(name: &str, size: usize, s: State) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(name);
    let frame = Renderer::new(size).unwrap().render(&s);
    let var = |k: &str| std::env::var(k).ok();
    if bless_mode(var("HILEWM_BLESS").as_deref(), var("CI").as_deref()).unwrap_or_else(|e| panic!("{e}")) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        image::save_buffer(&path, &frame, size as u32, size as u32, image::ExtendedColorType::Rgb8).unwrap();
        eprintln!("blessed {}: this run compares it with itself; review the new image", path.display());
    }
    let want = image::open(&path).unwrap_or_else(|e| panic!("{}: {e} (bless with HILEWM_BLESS=1)", path.display())).to_rgb8();
    assert_eq!(want.dimensions(), (size as u32, size as u32));
    assert!(want.as_raw() == &frame, "{name}: frame differs from the golden image");
}

#[test]
fn only_bless_1_outside_ci_rewrites_the_goldens() {
    assert_eq!(bless_mode(None, None), Ok(false));
    assert_eq!(bless_mode(None, Some("true")), Ok(false));
    assert_eq!(bless_mode(Some("1"), None), Ok(true));
    assert_eq!(bless_mode(Some("1"), Some("false")), Ok(true));
    for v in ["0", "", "yes", "true"] {
        let e = bless_mode(Some(v), None).unwrap_err();
        assert!(e.contains(&format!("HILEWM_BLESS={v:?}")) && e.contains("only HILEWM_BLESS=1"), "{e}");
    }
    assert!(bless_mode(Some("1"), Some("true")).unwrap_err().contains("refused under CI=true"));
}

#[test]
fn golden_images() {
    golden("pusht_64_a.png", 64, S1);
    golden("pusht_64_b.png", 64, State([256.0, 420.0, 256.0, 300.0, 2.5, 0.0, 0.0]));
    golden("pusht_96_c.png", 96, State([60.0, 60.0, 420.0, 400.0, 5.0, 0.0, 0.0]));
}
