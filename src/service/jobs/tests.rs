use super::*;
use crate::service::store::NewJob;

/// The submission-time estimate of a reach result's size against the stored bytes of real
/// runs (linear and nonlinear dynamics, low and high orders): never below the actual size
/// by more than 5 %, never above it by more than a factor 3 once the sets reach their order.
#[test]
fn result_size_estimates_track_real_results() {
    let cases = [
        (
            r#""model": "vanderpol", "initial_set": {"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.1, 0], [0, 0.1]]}, "input_set": {"type": "interval", "lower": [-0.2], "upper": [0.2]}"#,
            "lin",
            2,
            2000,
        ),
        (
            r#""model": "vanderpol", "initial_set": {"type": "zonotope", "center": [1.4, 2.4], "generators": [[0.1, 0], [0, 0.1]]}, "input_set": {"type": "interval", "lower": [-0.2], "upper": [0.2]}"#,
            "lin",
            20,
            400,
        ),
        (
            r#""model": {"builtin": "tanks", "n": 4}, "initial_set": {"type": "interval", "lower": [9, 9, 9, 9], "upper": [11, 11, 11, 11]}, "input_set": {"type": "interval", "lower": [0], "upper": [2]}"#,
            "auto",
            10,
            400,
        ),
    ];
    for (sets, algorithm, order, steps) in cases {
        let text = format!(
            r#"{{{sets}, "time_horizon": 1.0, "options": {{"algorithm": "{algorithm}", "time_step": {}, "zonotope_order": {order}}}}}"#,
            1.0 / steps as f64
        );
        let p: ReachProblem = serde_json::from_str(&text).unwrap();
        let plan = crate::reach::validate(&p).unwrap();
        let estimate = estimated_result_bytes(&p, &plan);
        let mut r = reach_monitored(&p, crate::monitor::Unmonitored).unwrap();
        let actual: usize = reach_rows(&mut r)
            .unwrap()
            .iter()
            .map(|s| s.set_json.len() + s.hull_json.len())
            .sum();
        let ratio = estimate / actual as f64;
        assert!(
            (0.95..=3.0).contains(&ratio),
            "{algorithm} order {order}: estimate {estimate:.0} B, actual {actual} B"
        );
    }
}

/// The trust-region iterations a job reports are stored with its progress, all of them
/// (also those whose own report fell inside the progress interval), grouped by feedback
/// step; a failed job keeps them.
#[test]
fn progress_carries_the_trust_region_history() {
    use crate::synth::records::TrustRegionIteration;
    let runner: Arc<JobRunner> = Arc::new(|_: &ClaimedJob, p: &dyn Progress, _: &Cancel| {
        for (step, k) in [(0, 1), (0, 2), (1, 1)] {
            let mut r = ProgressReport::phase("trust_region", step, 2);
            r.iteration = Some(k);
            r.cost = Some(1.0 / k as f64);
            r.trust_region = Some(TrustRegionIteration {
                iteration: k,
                cost_before: 1.0 / k as f64,
                predicted_cost: 0.4 / k as f64,
                cost_after: Some(0.5 / k as f64),
                predicted_decrease: 0.6 / k as f64,
                actual_decrease: Some(0.5 / k as f64),
                radius: 0.1 * k as f64,
                next_radius: 0.2 * k as f64,
                accepted: true,
                note: None,
            });
            p.report(&r);
        }
        // A phase change is always stored, with every iteration so far.
        p.report(&ProgressReport::phase("closed_loop", 1, 2));
        Err(JobError::Failed("stopped on purpose".into()))
    });
    let (jobs, _) = run_to_the_end(runner, &["a"]);
    let job = &jobs[0];
    assert_eq!(job.status, JobStatus::Failed);
    let p = job.progress.clone().unwrap();
    assert_eq!(p["phase"], "closed_loop");
    let h: TrustRegionHistory = serde_json::from_value(p["trust_region_history"].clone()).unwrap();
    let shape: Vec<(usize, Vec<usize>, Vec<f64>)> = h
        .steps
        .iter()
        .map(|s| {
            (
                s.step,
                s.iterations.iter().map(|i| i.iteration).collect(),
                s.iterations.iter().map(|i| i.radius).collect(),
            )
        })
        .collect();
    assert_eq!(
        shape,
        vec![(0, vec![1, 2], vec![0.1, 0.2]), (1, vec![1], vec![0.1])]
    );
    assert_eq!(h.dropped, 0);
}

/// A job whose computation panics fails with an error saying so; the worker survives and
/// runs the next job; `/healthz`'s numbers see it alive.
#[test]
fn a_panicking_job_fails_and_the_worker_goes_on() {
    let runner: Arc<JobRunner> = Arc::new(|job: &ClaimedJob, _: &dyn Progress, _: &Cancel| {
        if job.id == "a" {
            panic!("injected failure in job a");
        }
        Err(JobError::Failed("job b ran".into()))
    });
    let (jobs, [before, after]) = run_to_the_end(runner, &["a", "b"]);
    let (a, b) = (&jobs[0], &jobs[1]);
    assert_eq!(a.status, JobStatus::Failed);
    let message = a.error.clone().unwrap();
    assert!(
        message.starts_with("internal error") && message.contains("injected failure in job a"),
        "{message}"
    );
    assert_eq!(
        (b.status, b.error.as_deref()),
        (JobStatus::Failed, Some("job b ran"))
    );
    assert_eq!((before.workers, before.alive, before.busy), (1, 1, 0));
    assert_eq!(before.oldest_running_seconds, None);
    assert_eq!(after.alive, 0);
}

/// Runs the jobs `ids` (queued in this order) on one worker thread computing them with
/// `runner`; their records once all have ended, and the pool's health then and after it
/// stopped.
fn run_to_the_end(
    runner: Arc<JobRunner>,
    ids: &[&str],
) -> (Vec<super::super::store::JobRecord>, [WorkerHealth; 2]) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let store = rt.block_on(Store::in_memory()).unwrap();
    for id in ids {
        rt.block_on(store.insert_job(&NewJob::plain(id, JobKind::Synthesis, "{}")))
            .unwrap();
    }
    let pool = WorkerPool::with_runner(
        store.clone(),
        rt.handle().clone(),
        PoolSettings::default(),
        Arc::default(),
        Arc::default(),
        runner,
    );
    let threads = pool.start(1, 0);
    let jobs = ids
        .iter()
        .map(|id| {
            let start = Instant::now();
            loop {
                let j = rt.block_on(store.job(id)).unwrap().unwrap();
                if j.status.is_final() {
                    return j;
                }
                assert!(
                    start.elapsed() < Duration::from_secs(20),
                    "{id} stuck: {j:?}"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
        })
        .collect();
    let before = pool.health();
    pool.stop();
    for t in threads {
        t.join().unwrap();
    }
    (jobs, [before, pool.health()])
}
