//! A plan in the world plane: the drivable area, the obstacles (at one time or all of their
//! occupancies), every step's occupancy and the goal.
//!
//! The obstacles and the drivable area are drawn by the convex polygons the planner checks
//! against ([`Obstacle::timed_polygons`], [`ObstacleShape::enclosing_polygon`]: circles by
//! their circumscribed polygon), the occupancies as the answer states them (already outer
//! approximations of the vehicle's body, api/planner.md), the goal set by
//! [`super::project::outer_region`] on the goal's two coordinates.

use crate::planner::obstacles::{Obstacle, Shape as ObstacleShape};
use crate::planner::plan::{PlanAnswer, PlanRequest};

use super::figure::{Color, Figure, Item, Layer, Shape, Style};
use super::project::{self, Region};
use super::{PlotError, set_error, time_fraction};

/// Draws `answer` over the world of `request`. With `time`, the obstacles are drawn where
/// they are at that time and the occupancies covering it are emphasised; without, every
/// timed obstacle polygon is drawn (translucent, so the sweep darkens where it lingers) and
/// every occupancy, coloured by its start time.
pub fn plan_figure(
    answer: &PlanAnswer,
    request: &PlanRequest,
    positions: Option<[usize; 2]>,
    time: Option<f64>,
    splits: usize,
) -> Result<Figure, PlotError> {
    let start = request.start_time;
    let end = answer.end_time.unwrap_or(start).max(
        answer
            .steps
            .iter()
            .map(|s| s.end_time)
            .fold(start, f64::max),
    );
    let span = [start, end];
    let mut layers = Vec::new();

    let mut area = Layer::new(
        "drivable-area",
        "drivable area",
        Style::filled(Color(120, 170, 120), 0.15),
    );
    for (k, shape) in request.drivable_area.iter().enumerate() {
        area.items.push(Item::new(Shape::Region(polygon_of(
            shape,
            &format!("drivable_area[{k}]"),
        )?)));
    }
    if !area.items.is_empty() {
        layers.push(area);
    }

    let mut fixed = Layer::new(
        "static-obstacles",
        "static obstacles",
        Style::filled(Color::RED, 0.5),
    );
    let mut moving = Layer::new(
        "dynamic-obstacles",
        match time {
            Some(t) => format!("moving obstacles, t = {t}"),
            None => "moving obstacles, all t".into(),
        },
        Style::filled(Color::RED, if time.is_some() { 0.35 } else { 0.1 }),
    );
    for (k, obstacle) in request.obstacles.iter().enumerate() {
        let pieces = obstacle.timed_polygons().map_err(|e| {
            PlotError::Document(format!("request.obstacles[{k}].{}: {}", e.field, e.message))
        })?;
        for piece in pieces {
            let region = Region {
                polygons: vec![piece.polygon.vertices().to_vec()],
            };
            let item = Item::new(Shape::Region(region)).with("obstacle", k.to_string());
            if matches!(obstacle, Obstacle::Static { .. }) {
                fixed.items.push(item);
                continue;
            }
            let item = item.with("t", format!("{} {}", piece.t[0], piece.t[1]));
            match time {
                Some(t) if piece.t[0] <= t && t <= piece.t[1] => moving.items.push(item),
                Some(_) => {}
                None => moving.items.push(item),
            }
        }
    }

    let mut occupancy = Layer::new(
        "occupancy",
        match time {
            Some(_) => "occupancy, other times",
            None => "occupancy of each step",
        },
        match time {
            // Hundreds of overlapping outlines would hide the fill's translucency.
            Some(_) => Style {
                stroke: None,
                ..Style::filled(Color::BLUE, 0.025)
            },
            None => Style::filled(Color::BLUE, 0.35),
        },
    );
    if time.is_none() {
        occupancy.time_range = Some(span);
    }
    let mut current = Layer::new("occupancy-now", "", Style::filled(Color::ORANGE, 0.8));
    for (k, step) in answer.steps.iter().enumerate() {
        for occ in &step.occupancy {
            let item = Item::new(Shape::Region(Region {
                polygons: vec![occ.polygon.vertices().to_vec()],
            }))
            .with("t", format!("{} {}", occ.t[0], occ.t[1]))
            .with("step", k.to_string());
            match time {
                Some(t) if occ.t[0] <= t && t <= occ.t[1] => current.items.push(item),
                Some(_) => occupancy.items.push(item),
                None => {
                    let mut item = item;
                    item.color = Some(Color::viridis(time_fraction(occ.t[0], span)));
                    occupancy.items.push(item);
                }
            }
        }
    }
    layers.push(occupancy);
    if time.is_some() {
        layers.push(current);
    }
    layers.push(fixed);
    layers.push(moving);

    if let Some([px, py]) = positions {
        let mut finals = Layer::new(
            "step-final-sets",
            "final set of each step",
            Style::outline(Color(40, 40, 40), 1.0),
        );
        for (k, step) in answer.steps.iter().enumerate() {
            finals.items.push(
                Item::new(Shape::Region(
                    project::outer_region(&step.final_set, (px, py), splits, None)
                        .map_err(set_error(format!("steps[{k}].final_set")))?,
                ))
                .with("step", k.to_string())
                .with("t", format!("{} {}", step.end_time, step.end_time)),
            );
        }
        layers.push(finals);
    }
    // The goal on the world plane: its two coordinates, or the position among its states.
    let goal = &request.goal;
    let goal_dims = if goal.states.len() == 2 {
        Some((0, 1))
    } else {
        positions.and_then(|[px, py]| {
            let at = |s: usize| goal.states.iter().position(|&g| g == s);
            Some((at(px)?, at(py)?))
        })
    };
    if let Some(dims) = goal_dims.filter(|_| goal.set.dim() == goal.states.len()) {
        let mut l = Layer::new(
            "goal",
            "goal region",
            Style::outline(Color::GREEN, 2.0).dashed(),
        );
        l.items.push(Item::new(Shape::Region(
            project::outer_region(&goal.set, dims, splits, None)
                .map_err(set_error("request.goal.set"))?,
        )));
        layers.push(l);
    }
    layers.retain(|l| !l.items.is_empty() || l.id == "occupancy");
    let steps = answer.steps.len();
    Ok(Figure {
        title: match answer.end_time {
            Some(e) => format!(
                "plan over {}: {steps} steps, t = {start} … {e}",
                answer.library
            ),
            None => format!("no plan over {} ({:?})", answer.library, answer.reason),
        },
        x_label: "x (world)".into(),
        y_label: "y (world)".into(),
        layers,
        width: 0,
        height: 0,
    })
}

fn polygon_of(shape: &ObstacleShape, what: &str) -> Result<Region, PlotError> {
    let p = shape
        .enclosing_polygon()
        .map_err(|e| PlotError::Document(format!("request.{what}: {e}")))?;
    Ok(Region {
        polygons: vec![p.vertices().to_vec()],
    })
}
