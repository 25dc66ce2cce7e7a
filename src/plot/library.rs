//! A library of primitives on two state coordinates: every valid primitive's time-interval
//! sets (faint, one colour per primitive), its initial and final sets on top — what chains
//! (a final set inside a moved initial set) can be read from.

use crate::planner::library::LibraryDocument;

use super::figure::{Color, Figure, Item, Layer, Shape, Style};
use super::project;
use super::{PlotError, set_error};

/// A palette of ten distinguishable colours (matplotlib's `tab10`).
const PALETTE: [Color; 10] = [
    Color(31, 119, 180),
    Color(255, 127, 14),
    Color(44, 160, 44),
    Color(214, 39, 40),
    Color(148, 103, 189),
    Color(140, 86, 75),
    Color(227, 119, 194),
    Color(127, 127, 127),
    Color(188, 189, 34),
    Color(23, 190, 207),
];

/// Draws the valid primitives of `lib` on state coordinates `dims` (checked by the caller).
pub fn library_figure(
    lib: &LibraryDocument,
    dims: (usize, usize),
    splits: usize,
    names: &[String],
) -> Result<Figure, PlotError> {
    let mut sets = Layer::new(
        "time-interval-sets",
        "sets, a colour per primitive",
        Style::filled(Color::BLUE, 0.12),
    );
    let mut initial = Layer::new(
        "initial-sets",
        "initial sets",
        Style::outline(Color(40, 40, 40), 1.2).dashed(),
    );
    let mut finals = Layer::new(
        "final-sets",
        "final sets",
        Style::outline(Color::BLACK, 1.6),
    );
    let valid: Vec<_> = lib.primitives.iter().filter(|p| p.valid).collect();
    if valid.is_empty() {
        return Err(PlotError::Empty(
            "the library has no valid primitive".into(),
        ));
    }
    for (k, p) in valid.iter().enumerate() {
        let color = PALETTE[k % PALETTE.len()];
        let d = &p.document;
        for (j, s) in d.time_interval_sets.iter().enumerate() {
            let region = project::outer_region(&s.set, dims, splits, None).map_err(set_error(
                format!("primitives[{}].time_interval_sets[{j}]", p.id),
            ))?;
            let mut item = Item::new(Shape::Region(region))
                .with("primitive", p.id.clone())
                .with("t", format!("{} {}", s.t[0], s.t.last().unwrap_or(&s.t[0])));
            item.color = Some(color);
            sets.items.push(item);
        }
        let region = |s, what: &str| {
            project::outer_region(s, dims, splits, None)
                .map_err(set_error(format!("primitives[{}].{what}", p.id)))
        };
        initial.items.push(
            Item::new(Shape::Region(region(
                &d.problem.initial_set,
                "initial_set",
            )?))
            .with("primitive", p.id.clone()),
        );
        let mut fin = Item::new(Shape::Region(region(&d.final_set, "final_set")?))
            .with("primitive", p.id.clone());
        fin.color = Some(color);
        finals.items.push(fin);
    }
    Ok(Figure {
        title: format!(
            "library {}: {} valid primitives",
            lib.spec.name,
            valid.len()
        ),
        x_label: names[dims.0].clone(),
        y_label: names[dims.1].clone(),
        layers: vec![sets, initial, finals],
        width: 0,
        height: 0,
    })
}
