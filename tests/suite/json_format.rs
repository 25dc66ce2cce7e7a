//! The JSON set format: round trips, the documented examples, and rejection of malformed input.

use nalgebra::{DMatrix, DVector};
use reachsynth::rng::SplitMix64;
use reachsynth::sets::{Ellipsoid, HPolytope, IntervalBox, PolyZonotope, Set, Zonotope};

/// Every ```json block of a markdown file.
fn json_blocks(markdown: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    for line in markdown.lines() {
        match (&mut current, line.trim_start()) {
            (None, l) if l.starts_with("```json") => current = Some(String::new()),
            (Some(_), l) if l.starts_with("```") => out.push(current.take().unwrap()),
            (Some(buf), _) => {
                buf.push_str(line);
                buf.push('\n');
            }
            _ => {}
        }
    }
    out
}

#[test]
fn every_example_in_api_sets_md_parses_and_round_trips() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/sets.md")).unwrap();
    let blocks = json_blocks(&doc);
    assert!(
        blocks.len() >= 6,
        "expected an example per type, found {}",
        blocks.len()
    );
    let mut types = std::collections::BTreeSet::new();
    for b in blocks {
        let s = Set::from_json(&b).unwrap_or_else(|e| panic!("example does not parse: {e}\n{b}"));
        types.insert(s.type_name());
        assert_eq!(Set::from_json(&s.to_json()).unwrap(), s);
    }
    assert_eq!(types.len(), 5, "one example per set type: {types:?}");
}

#[test]
fn random_sets_round_trip_exactly() {
    let mut rng = SplitMix64::new(11);
    for _ in 0..50 {
        let n = 1 + rng.below(4);
        let m = rng.below(5);
        let v = |rng: &mut SplitMix64| DVector::from_fn(n, |_, _| rng.normal() * 1e3);
        let z = Zonotope::new(v(&mut rng), DMatrix::from_fn(n, m, |_, _| rng.normal())).unwrap();
        let lo = v(&mut rng);
        let b = IntervalBox::new(lo.clone(), lo.map(|x| x + 1.0)).unwrap();
        let l = DMatrix::from_fn(n, n, |_, _| rng.normal());
        let e = Ellipsoid::new(v(&mut rng), &l * l.transpose()).unwrap();
        let h = HPolytope::new(
            DMatrix::from_fn(m + 1, n, |_, _| rng.normal()),
            DVector::from_fn(m + 1, |_, _| rng.normal()),
        )
        .unwrap();
        let p = 1 + rng.below(3);
        let pz = PolyZonotope::new(
            v(&mut rng),
            DMatrix::from_fn(n, m, |_, _| rng.normal()),
            DMatrix::from_fn(n, 1, |_, _| rng.normal()),
            DMatrix::from_fn(p, m, |_, _| rng.below(4) as u32),
            reachsynth::sets::polyzonotope::fresh_ids(p),
        )
        .unwrap();
        for s in [
            Set::from(z),
            Set::from(b),
            Set::from(e),
            Set::from(h),
            Set::from(pz),
        ] {
            let text = s.to_json();
            assert_eq!(Set::from_json(&text).unwrap(), s, "{text}");
        }
    }
}

#[test]
fn typed_deserialisation_checks_the_type() {
    let z: Zonotope = serde_json::from_str(r#"{"type":"zonotope","center":[0]}"#).unwrap();
    assert_eq!(z.num_generators(), 0);
    let e = serde_json::from_str::<Zonotope>(r#"{"type":"interval","lower":[0],"upper":[1]}"#)
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("expected a set of type \"zonotope\""),
        "{e}"
    );
}

#[test]
fn malformed_input_is_rejected_with_the_field_named() {
    let cases: &[(&str, &str)] = &[
        (r#"{"center":[0]}"#, "type"),
        (r#"{"type":"zonotope"}"#, "center"),
        (r#"{"type":"zonotope","center":[]}"#, "dimension"),
        (
            r#"{"type":"zonotope","center":[0,0],"generators":[[1,2,3]]}"#,
            "generators[0]",
        ),
        (
            r#"{"type":"zonotope","center":[0],"generators":[[1e999]]}"#,
            "number out of range",
        ),
        (r#"{"type":"zonotope","center":["a"]}"#, "invalid type"),
        (r#"{"type":"zonotope","center":[0],"extra":1}"#, "extra"),
        (
            r#"{"type":"interval","lower":[0,1],"upper":[1,0]}"#,
            "lower[1]",
        ),
        (r#"{"type":"hpolytope","a":[],"b":[]}"#, "dim"),
        (r#"{"type":"hpolytope","a":[[1,0],[1]],"b":[0,0]}"#, "a[1]"),
        (
            r#"{"type":"hpolytope","dim":3,"a":[[1,0]],"b":[0]}"#,
            "dim is 3",
        ),
        (
            r#"{"type":"ellipsoid","center":[0,0],"shape":[[1,0]]}"#,
            "shape has 1 rows",
        ),
        (
            r#"{"type":"ellipsoid","center":[0,0],"shape":[[1,2],[0,1]]}"#,
            "symmetric",
        ),
        (
            r#"{"type":"polyzonotope","center":[0],"generators":[[1]],"ids":[1]}"#,
            "exponents has 0",
        ),
        (
            r#"{"type":"polyzonotope","center":[0],"generators":[[1]],"exponents":[[65]],"ids":[1]}"#,
            "exponent 65",
        ),
        (
            r#"{"type":"polyzonotope","center":[0],"generators":[[1]],"exponents":[[-1]],"ids":[1]}"#,
            "invalid value",
        ),
        (
            r#"{"type":"polyzonotope","center":[0,0],"independent":[[1]]}"#,
            "independent[0]",
        ),
    ];
    for (text, needle) in cases {
        let e = Set::from_json(text).unwrap_err().to_string();
        assert!(
            e.contains(needle),
            "{text}: error {e:?} does not mention {needle:?}"
        );
    }
}

#[test]
fn oversized_input_is_rejected() {
    let center = vec![0.0; 1001];
    let text = serde_json::json!({"type": "zonotope", "center": center}).to_string();
    let e = Set::from_json(&text).unwrap_err().to_string();
    assert!(e.contains("cap"), "{e}");
    let ids: Vec<u64> = (0..10_001).collect();
    let text = serde_json::json!({"type": "polyzonotope", "center": [0.0], "ids": ids}).to_string();
    assert!(
        Set::from_json(&text)
            .unwrap_err()
            .to_string()
            .contains("ids")
    );
}

#[test]
fn huge_magnitudes_are_rejected_and_never_panic() {
    let e =
        Set::from_json(r#"{"type":"zonotope","center":[1e200],"generators":[[1]]}"#).unwrap_err();
    assert!(
        e.to_string().contains("center[0]") && e.to_string().contains("magnitude"),
        "{e}"
    );
    // Near the cap, the box hull and conversions stay finite.
    let s =
        Set::from_json(r#"{"type":"zonotope","center":[1e150],"generators":[[1e150],[1e150]]}"#)
            .unwrap();
    let h = s.interval_hull().unwrap();
    assert!(h.upper()[0].is_finite() && h.upper()[0] >= 2.99e150);
}
