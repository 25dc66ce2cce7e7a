use super::*;
use crate::service::store::{JobKind, NewJob};

fn block_on<F: std::future::Future>(f: F) -> F::Output {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(f)
}

/// Primitives stored before the graph existed (no class) get their class and edges when
/// the registry loads; a second load finds them classified and adds nothing.
#[test]
fn primitives_stored_before_the_graph_get_their_edges_at_load() {
    let p: SynthesisProblem = serde_json::from_value(serde_json::json!({
        "model": "kinematic_car",
        "initial_set": {"type": "interval", "lower": [9.6, -0.02, -0.2, -0.2],
                                            "upper": [10.4, 0.02, 0.2, 0.2]},
        "input_set": {"type": "interval", "lower": [-9.81, -0.8], "upper": [9.81, 0.8]},
        "target": [10.0, 0.0, 10.0, 0.0],
        "time_horizon": 1.0, "steps": 2, "substeps": 4, "algorithm": "gsc",
        "options": {"reach_steps_per_substep": 4},
        "invariance": {"translation": [2, 3], "rotation": {"angle": 1, "position": [2, 3]}}
    }))
    .unwrap();
    let doc = crate::synth::problem::synthesize(&p).unwrap();
    assert!(doc.checks.valid);
    block_on(async {
        let store = Store::in_memory().await.unwrap();
        for k in 0..2 {
            let job = format!("j{k}");
            store
                .insert_job(&NewJob::plain(&job, JobKind::Synthesis, "{}"))
                .await
                .unwrap();
            let claimed = store
                .claim("w-test", std::time::Duration::from_secs(60), None)
                .await
                .unwrap()
                .unwrap();
            store
                .finish_with_primitive(
                    &claimed,
                    &format!("p{k}"),
                    &super::super::jobs::primitive_rows(&doc),
                )
                .await
                .unwrap();
        }
        let registry = Registry::load(&store).await.unwrap();
        assert_eq!(registry.len(), 2);
        // Straight at 10 m/s follows itself: both primitives follow each other.
        let mut edges: Vec<String> = Vec::new();
        for id in ["p0", "p1"] {
            for e in store.edges_from(id).await.unwrap() {
                edges.push(format!("{}→{}", e.from, e.to));
            }
        }
        edges.sort();
        assert_eq!(edges, ["p0→p0", "p0→p1", "p1→p0", "p1→p1"]);
        assert!(
            store
                .graph_rows()
                .await
                .unwrap()
                .iter()
                .all(|r| r.class.is_some())
        );
        let again = Registry::load(&store).await.unwrap();
        assert_eq!(again.len(), 2);
        assert_eq!(store.edges_from("p0").await.unwrap().len(), 2);
        // The index answers from the loaded graph.
        assert_eq!(again.containing(&[10.0, 0.0, 0.0, 0.0]).unwrap().len(), 2);
    });
}
