//! The three views of a document ([`super::View`]): the plane of two states, one state over
//! time, one input over time.

use super::*;

pub(super) fn plane(
    doc: &PlotDocument,
    dims: (usize, usize),
    splits: usize,
    samples: Option<&Samples>,
    names: &[String],
) -> Result<Figure, PlotError> {
    let (intervals, points) = doc.sets();
    let ps = problem_sets(doc);
    let region = |s: &Set, what: &str, clip: Option<Rect>| {
        project::outer_region(s, dims, splits, clip).map_err(set_error(what))
    };
    let mut layers = Vec::new();

    let range = time_range(if intervals.is_empty() {
        points
    } else {
        intervals
    });
    let mut tis = time_interval_layer(range);
    for (k, s) in intervals.iter().enumerate() {
        let mut item = Item::new(Shape::Region(region(
            &s.set,
            &format!("time_interval_sets[{k}]"),
            None,
        )?))
        .with("t", time_attr(&s.t));
        item.color = Some(Color::viridis(time_fraction(s.t[0], range)));
        tis.items.push(item);
    }
    let mut tps = Layer::new(
        "time-point-sets",
        "time-point sets",
        Style::outline(Color(40, 40, 40), 0.8),
    );
    for (k, s) in points.iter().enumerate() {
        tps.items.push(
            Item::new(Shape::Region(region(
                &s.set,
                &format!("time_point_sets[{k}]"),
                None,
            )?))
            .with("t", time_attr(&s.t)),
        );
    }
    let mut context = Vec::new();
    if let Some(s) = ps.initial {
        let mut l = Layer::new(
            "initial-set",
            "initial set X(0)",
            Style::outline(Color::BLUE, 2.0),
        );
        l.items.push(Item::new(Shape::Region(region(
            s,
            "problem.initial_set",
            None,
        )?)));
        context.push(l);
    }
    if let Some(s) = ps.reached {
        let mut l = Layer::new(
            "reached-set",
            "reached final set",
            Style::outline(Color::ORANGE, 2.0),
        );
        l.items
            .push(Item::new(Shape::Region(region(s, "final_set", None)?)));
        context.push(l);
    }
    if let Some(s) = ps.final_set {
        let mut l = Layer::new(
            "final-set",
            "final set X_f",
            Style::outline(Color::GREEN, 2.0).dashed(),
        );
        l.items.push(Item::new(Shape::Region(region(
            s,
            "problem.final_set",
            None,
        )?)));
        context.push(l);
    }
    if let Some(x) = ps.target.filter(|x| x.len() > dims.0.max(dims.1)) {
        context.push(target_layer([x[dims.0], x[dims.1]]));
    }
    if let Some(sm) = samples {
        let mut l = samples_layer(sm.states.len());
        for run in &sm.states {
            l.items.push(
                Item::new(Shape::Line(
                    run.iter().map(|(_, x)| [x[dims.0], x[dims.1]]).collect(),
                ))
                .with(
                    "times",
                    run.iter()
                        .map(|(t, _)| t.to_string())
                        .collect::<Vec<_>>()
                        .join(" "),
                ),
            );
        }
        context.push(l);
    }
    if !intervals.is_empty() {
        layers.push(tis);
    }
    if !points.is_empty() {
        layers.push(tps);
    }
    layers.extend(context);
    let mut fig = Figure {
        title: title_of(doc),
        x_label: names[dims.0].clone(),
        y_label: names[dims.1].clone(),
        layers,
        width: 0,
        height: 0,
    };
    if let Some(x) = ps.state_constraints {
        // Drawn below everything, clipped to the view of the rest.
        let view = fig.view();
        let mut l = Layer::new(
            "state-constraints",
            "state constraints X",
            Style::filled(Color::GREY, 0.12).dashed(),
        );
        l.frames_view = false;
        l.items.push(Item::new(Shape::Region(region(
            x,
            "problem.state_constraints",
            Some(view),
        )?)));
        fig.layers.insert(0, l);
    }
    Ok(fig)
}

pub(super) fn over_time(
    doc: &PlotDocument,
    dim: usize,
    splits: usize,
    samples: Option<&Samples>,
    names: &[String],
) -> Result<Figure, PlotError> {
    let (intervals, points) = doc.sets();
    let ps = problem_sets(doc);
    let interval =
        |s: &Set, what: &str| project::outer_interval(s, dim, splits).map_err(set_error(what));
    let range = time_range(if intervals.is_empty() {
        points
    } else {
        intervals
    });
    let band = |t0: f64, t1: f64, [lo, hi]: [f64; 2]| {
        Shape::Region(Region {
            polygons: vec![
                Rect {
                    x: [t0, t1],
                    y: [lo, hi],
                }
                .polygon(),
            ],
        })
    };
    let mut layers = Vec::new();
    let mut tis = time_interval_layer(range);
    for (k, s) in intervals.iter().enumerate() {
        let t1 = *s.t.last().unwrap_or(&s.t[0]);
        let mut item = Item::new(band(
            s.t[0],
            t1,
            interval(&s.set, &format!("time_interval_sets[{k}]"))?,
        ))
        .with("t", time_attr(&s.t));
        item.color = Some(Color::viridis(time_fraction(s.t[0], range)));
        tis.items.push(item);
    }
    if !intervals.is_empty() {
        layers.push(tis);
    }
    let mut tps = Layer::new(
        "time-point-sets",
        "time-point sets",
        Style::outline(Color(40, 40, 40), 1.2),
    );
    for (k, s) in points.iter().enumerate() {
        let [lo, hi] = interval(&s.set, &format!("time_point_sets[{k}]"))?;
        tps.items.push(
            Item::new(Shape::Region(Region {
                polygons: vec![vec![[s.t[0], lo], [s.t[0], hi]]],
            }))
            .with("t", time_attr(&s.t)),
        );
    }
    if !points.is_empty() {
        layers.push(tps);
    }
    let t_end = ps.horizon.unwrap_or(range[1]);
    if let Some(s) = ps.initial {
        let [lo, hi] = interval(s, "problem.initial_set")?;
        let mut l = Layer::new(
            "initial-set",
            "initial set X(0)",
            Style::outline(Color::BLUE, 3.0),
        );
        l.items.push(Item::new(Shape::Region(Region {
            polygons: vec![vec![[range[0], lo], [range[0], hi]]],
        })));
        layers.push(l);
    }
    if let Some(s) = ps.final_set {
        let [lo, hi] = interval(s, "problem.final_set")?;
        let mut l = Layer::new(
            "final-set",
            "final set X_f",
            Style::outline(Color::GREEN, 3.0),
        );
        l.items.push(Item::new(Shape::Region(Region {
            polygons: vec![vec![[t_end, lo], [t_end, hi]]],
        })));
        layers.push(l);
    }
    if let Some(&v) = ps.target.and_then(|x| x.get(dim)) {
        layers.push(target_layer([t_end, v]));
    }
    if let Some(sm) = samples {
        let mut l = samples_layer(sm.states.len());
        for run in &sm.states {
            l.items.push(Item::new(Shape::Line(
                run.iter().map(|(t, x)| [*t, x[dim]]).collect(),
            )));
        }
        layers.push(l);
    }
    let mut fig = Figure {
        title: title_of(doc),
        x_label: "time t".into(),
        y_label: names[dim].clone(),
        layers,
        width: 0,
        height: 0,
    };
    if let Some(x) = ps.state_constraints {
        let [lo, hi] = interval(x, "problem.state_constraints")?;
        let view = fig.view();
        let mut l = Layer::new(
            "state-constraints",
            "state constraints X",
            Style::filled(Color::GREY, 0.12).dashed(),
        );
        l.frames_view = false;
        l.items.push(Item::new(band(
            view.x[0],
            view.x[1],
            [lo.max(view.y[0] - 1.0), hi.min(view.y[1] + 1.0)],
        )));
        fig.layers.insert(0, l);
    }
    Ok(fig)
}

pub(super) fn inputs(
    doc: &PlotDocument,
    input: usize,
    samples: Option<&Samples>,
) -> Result<Figure, PlotError> {
    let PlotDocument::Controller(d) = doc else {
        return Err(PlotError::Settings(
            "inputs: only a controller document has inputs".into(),
        ));
    };
    let c = &d.controller;
    let t_end = c.step_duration * c.steps as f64;
    let mut layers = Vec::new();
    let [ulo, uhi] = project::outer_interval(&d.problem.input_set, input, 0)
        .map_err(set_error("problem.input_set"))?;
    let mut bounds = Layer::new(
        "input-set",
        "input set U",
        Style::filled(Color::GREY, 0.15).dashed(),
    );
    bounds.items.push(Item::new(Shape::Region(Region {
        polygons: vec![
            Rect {
                x: [0.0, t_end],
                y: [ulo, uhi],
            }
            .polygon(),
        ],
    })));
    layers.push(bounds);
    let names = d
        .problem
        .model
        .spec()
        .ok()
        .map(|s| s.inputs)
        .filter(|v| v.len() == d.problem.input_set.dim())
        .unwrap_or_else(|| {
            (0..d.problem.input_set.dim())
                .map(|k| format!("u{k}"))
                .collect()
        });
    if c.continuous_feedback.is_none() {
        let mut applied = Layer::new(
            "applied-input-sets",
            "inputs the law applies",
            Style::filled(Color::PURPLE, 0.35),
        );
        for (i, step) in c.feedback_steps.iter().enumerate() {
            for (j, params) in step.parameters.iter().enumerate() {
                let t0 = i as f64 * c.step_duration + j as f64 * c.substep_duration;
                let [lo, hi] = applied_input_interval(d, params, input).map_err(|e| {
                    PlotError::Document(format!("controller.feedback_steps[{i}]: {e}"))
                })?;
                applied.items.push(
                    Item::new(Shape::Region(Region {
                        polygons: vec![
                            Rect {
                                x: [t0, t0 + c.substep_duration],
                                y: [lo, hi],
                            }
                            .polygon(),
                        ],
                    }))
                    .with("t", format!("{t0} {}", t0 + c.substep_duration)),
                );
            }
        }
        layers.push(applied);
    }
    if let Some(sm) = samples {
        let mut st = Style::filled(Color(20, 20, 20), 0.8);
        st.marker = 1.6;
        let mut l = Layer::new(
            "sampled-inputs",
            format!("inputs of {} sampled runs", sm.inputs.len()),
            st,
        );
        for run in &sm.inputs {
            l.items.push(Item::new(Shape::Points(
                run.iter().map(|(t, u)| [*t, u[input]]).collect(),
            )));
        }
        layers.push(l);
    }
    Ok(Figure {
        title: title_of(doc),
        x_label: "time t".into(),
        y_label: names[input].clone(),
        layers,
        width: 0,
        height: 0,
    })
}

/// Why a substep's law parameters do not fit the document's template.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(super) enum LawShapeError {
    #[error("input_scaling has too few rows")]
    ScalingRows,
    #[error("too few parameter rows")]
    ParameterRows,
    #[error("{parameters} parameters per row, but {monomials} monomials")]
    RowLength { parameters: usize, monomials: usize },
}

/// The interval of input `k` over `β ∈ [−1, 1]ⁿ` of one substep's law
/// `u = c_Ū + G_Ū P β^E` (api/controller.md): constant monomials exactly, monomials with only
/// even exponents over `[0, 1]`, the others over `[−1, 1]` (thesis Prop. 4.4). The verified
/// states of a step have `β ∈ [−1, 1]ⁿ`, so every input the law applies lies in it.
pub(super) fn applied_input_interval(
    d: &ControllerDocument,
    params: &[Vec<f64>],
    k: usize,
) -> Result<[f64; 2], LawShapeError> {
    let c = &d.controller;
    let n = d.problem.initial_set.dim();
    let affine: Vec<Vec<u32>>;
    let exponents = match &c.exponents {
        Some(e) => e,
        None => {
            affine = (0..=n)
                .map(|m| (0..n).map(|i| u32::from(m == i + 1)).collect())
                .collect();
            &affine
        }
    };
    // Row k of G_Ū P (or of P without a scaling), and the constant c_Ū[k].
    let (offset, row): (f64, Vec<f64>) = match &c.input_scaling {
        Some(s) => {
            let g = s.generators.get(k).ok_or(LawShapeError::ScalingRows)?;
            let mut row = vec![0.0; exponents.len()];
            for (r, gr) in g.iter().enumerate() {
                let p = params.get(r).ok_or(LawShapeError::ParameterRows)?;
                for (m, v) in p.iter().enumerate() {
                    if m < row.len() {
                        row[m] += gr * v;
                    }
                }
            }
            (s.center[k], row)
        }
        None => (
            0.0,
            params.get(k).ok_or(LawShapeError::ParameterRows)?.clone(),
        ),
    };
    if row.len() != exponents.len() {
        return Err(LawShapeError::RowLength {
            parameters: row.len(),
            monomials: exponents.len(),
        });
    }
    let (mut lo, mut hi) = (offset, offset);
    for (coef, e) in row.iter().zip(exponents) {
        if e.iter().all(|&p| p == 0) {
            lo += coef;
            hi += coef;
        } else if e.iter().all(|&p| p % 2 == 0) {
            lo += coef.min(0.0);
            hi += coef.max(0.0);
        } else {
            lo -= coef.abs();
            hi += coef.abs();
        }
    }
    Ok([lo, hi])
}
